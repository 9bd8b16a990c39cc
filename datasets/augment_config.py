"""The parameters of the LiDAR augmentation pipeline (:mod:`datasets.augment`) and of GT sampling
(:mod:`datasets.gt_database`): one dataclass both import, so neither imports the other."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

__all__ = ["AugmentConfig"]


@dataclass(frozen=True)
class AugmentConfig:
    """Every probability, range and count of the augmentation pipeline (the thesis values are the defaults).

    GT sampling (:func:`gt_sample`):
        gt_sample_prob: probability of the step per scene.
        gt_sample_num: candidates drawn per scene ("up to N extra pedestrians"; collisions reject some).
        gt_sample_fill: if True draw ``max(0, gt_sample_num - positives in the scene)`` instead (OpenPCDet's
            "fill the scene up to N" semantics).
        gt_sample_margin: metres of clearance between a pasted box and any other (0: BEV IoU > 0 rejects).
        gt_sample_random_position: move each object to a random free spot of the floor ring instead of
            pasting it where it was labelled.
        gt_sample_radius_range: ``(r_min, r_max)`` metres from the sensor of that ring; ``None`` keeps each
            object's own range (only the azimuth changes: LiDAR-consistent density).
        gt_sample_max_tries: random positions tried per object before giving up on it.
        gt_min_points: minimum points inside a box to enter the database
            (:func:`datasets.gt_database.build_gt_database`).
    Per-object noise (:func:`object_noise`):
        obj_noise_prob: probability of the step per scene.
        obj_noise_translation_std: ``(sx, sy, sz)`` metres, Gaussian.
        obj_noise_rotation_range: ``(lo, hi)`` radians, uniform yaw about the box centre.
        obj_noise_max_tries: draws per box before it is left unmoved.
        obj_noise_margin: metres of clearance to the other boxes.
    Global (LiDAR frame, about the sensor):
        flip_prob: probability of the y-flip.
        rotation_prob, rotation_range: ``(lo, hi)`` radians, uniform.
        scaling_prob, scaling_range: ``(lo, hi)`` factor, uniform.
        translation_prob, translation_std: ``(sx, sy, sz)`` metres, Gaussian. The thesis' ~0.2 m is used in
            x and y; z defaults to 0 because the pillar z slab (``point_cloud_range`` z from -0.6 m, floor at
            -0.5 m) leaves 0.1 m below the floor: a vertical shift would crop feet and floor.
    """

    gt_sample_prob: float = 1.0
    gt_sample_num: int = 10
    gt_sample_fill: bool = False
    gt_sample_margin: float = 0.0
    gt_sample_random_position: bool = False
    gt_sample_radius_range: tuple[float, float] | None = None
    gt_sample_max_tries: int = 10
    gt_min_points: int = 5

    obj_noise_prob: float = 1.0
    obj_noise_translation_std: tuple[float, float, float] = (0.25, 0.25, 0.05)
    obj_noise_rotation_range: tuple[float, float] = (-math.pi / 20, math.pi / 20)
    obj_noise_max_tries: int = 10
    obj_noise_margin: float = 0.0

    flip_prob: float = 0.5
    rotation_prob: float = 1.0
    rotation_range: tuple[float, float] = (-math.pi / 4, math.pi / 4)
    scaling_prob: float = 1.0
    scaling_range: tuple[float, float] = (0.95, 1.05)
    translation_prob: float = 1.0
    translation_std: tuple[float, float, float] = (0.2, 0.2, 0.0)

    def __post_init__(self) -> None:
        def fail(name: str, msg: str) -> None:
            raise ValueError(f"augment.{name}={getattr(self, name)!r}: {msg}")

        def tup(name: str, n: int) -> tuple[float, ...]:
            value = getattr(self, name)
            try:
                t = tuple(float(v) for v in value)
            except TypeError:
                fail(name, f"expected {n} numbers")
            if len(t) != n or not all(math.isfinite(v) for v in t):
                fail(name, f"expected {n} finite numbers")
            object.__setattr__(self, name, t)  # lists (YAML) -> tuples, keeps the dataclass hashable
            return t

        for name in ("gt_sample_prob", "obj_noise_prob", "flip_prob", "rotation_prob", "scaling_prob",
                     "translation_prob"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                fail(name, "a probability must be in [0, 1]")
        for name in ("gt_sample_num", "gt_sample_max_tries", "gt_min_points", "obj_noise_max_tries"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 0:
                fail(name, "expected a non-negative integer")
        for name in ("gt_sample_margin", "obj_noise_margin"):
            if not float(getattr(self, name)) >= 0.0:
                fail(name, "expected a non-negative margin (m)")
        for name in ("obj_noise_translation_std", "translation_std"):
            if min(tup(name, 3)) < 0:
                fail(name, "standard deviations must be >= 0")
        for name in ("obj_noise_rotation_range", "rotation_range", "scaling_range"):
            lo, hi = tup(name, 2)
            if lo > hi:
                fail(name, "expected (lo, hi) with lo <= hi")
        if self.scaling_range[0] <= 0:
            fail("scaling_range", "scale factors must be > 0")
        if self.gt_sample_radius_range is not None:
            lo, hi = tup("gt_sample_radius_range", 2)
            if not 0 <= lo <= hi:
                fail("gt_sample_radius_range", "expected (r_min, r_max) with 0 <= r_min <= r_max")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (tuples as lists), e.g. for logging next to a checkpoint."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AugmentConfig":
        """Build from a mapping (e.g. a YAML section); unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"augment: unknown keys {unknown} (known: {sorted(known)})")
        return cls(**dict(d))


# ------------------------------------------------------------------------------------------------- helpers
