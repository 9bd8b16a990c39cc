"""Tracker parameters (:class:`TrackerParams`), the names of its options and the published presets.

The fields are those of ``runtime.config.TrackerConfig`` (the schema is their one home and documents each);
this module checks them again so a ``runtime.json`` read on the robot cannot build an invalid tracker.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np

from ..kalman import NOISE_PRESETS, KalmanNoise

__all__ = ["ANY_CLASS", "METRICS", "MATCHERS", "MODES", "ORIENTATION_FLIPS", "TrackerParams", "params_from_config"]

#: Key of a per-class mapping that applies to every class not listed (and to detections given without class).
ANY_CLASS = "*"
#: ``mahalanobis_*``: distance of the detection from the track's prediction under the innovation covariance
#: ``S = H P H^T + R`` of the Kalman filter (Chiu et al. 2020).
METRICS = ("iou_2d", "iou_3d", "giou_2d", "giou_3d", "dist_2d", "dist_3d", "mahalanobis_2d", "mahalanobis_3d")
MATCHERS = ("hungarian", "greedy")
MODES = ("2d", "3d")
ORIENTATION_FLIPS = ("detection", "track")
_NOISE_SIZES = {"noise_p0": 10, "noise_q": 10, "noise_r": 7}


def _score_or_none(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of one tracked class; the fields are those of ``runtime.config.TrackerConfig``.

    There are no defaults here: the schema is their one home. Build from a config dict with
    :meth:`from_dict` (or :func:`params_from_config` for the per-class form), or use a published preset:
    :meth:`thesis` or :meth:`ab3dmot_pedestrian` (both with every option below off).

    Attributes:
        n_init: hits (matched steps, birth included) before a track is reported (AB3DMOT ``min_hits``).
        n_term: consecutive missed steps after which a track is deleted, or moved to the lost pool.
        iou_threshold: association gate: similarity >= this for IoU / GIoU metrics, distance <= this for
            ``dist_*`` (m) and ``mahalanobis_*`` (unitless).
        metric: one of :data:`METRICS`; its suffix matches ``mode``.
        matcher: ``hungarian`` (optimal assignment, then gated, as AB3DMOT) | ``greedy``.
        mode: ``3d`` (10-state filter) | ``2d`` (ground plane: 7-state filter, z and h running means).
        kalman: a :data:`runtime.kalman.NOISE_PRESETS` name.
        orientation_flip: ``detection`` | ``track``: which yaw turns by pi when a matched detection is more than
            90 deg off the prediction.
        dt_nominal: frame period (s) of the per-frame Kalman noise.
        confirm_score: a track matched with a detection scoring >= this is confirmed at once (reported
            whatever its hit count); None: confirmation by ``n_init`` hits only.
        two_stage_score: detections scoring >= this are associated first; the others are then associated with
            the tracks still unmatched (ByteTrack); None: one association of all detections.
        birth_score: only unmatched detections scoring >= this start a track; None: every one does.
        lost_max_age_s: seconds a track that missed ``n_term`` steps stays in the lost pool (predicting, not
            reported) where it can be recovered with its id; 0: such tracks are deleted (AB3DMOT).
        lost_gate_m: BEV centre-distance gate (m) of recovering a lost track right after it was lost.
        lost_gate_speed: growth (m/s) of that gate with the time since the track's last match.
        noise_p0, noise_q, noise_r: custom Kalman noise replacing the ``kalman`` preset's matrix (per-frame
            units of :class:`runtime.kalman.KalmanNoise`): a diagonal (10, 10, 7 values) or a full matrix,
            row-major (100, 100, 49 values); None keeps the preset's.
        max_age_s: a track unmatched for longer than this (s) is treated as having missed ``n_term`` steps
            (deleted, or lost), however few sweeps came; None: ``n_term * dt_nominal`` (at the nominal rate the
            step rule and the time rule agree exactly).
        reset_gap_s: a gap between two sweeps longer than this (s) drops every track (ids continue) with a
            warning, and the tracker starts over (AB3DMOT's start rule for the next ``n_init`` sweeps); 0: never.
        fallback_dist_m: after the main association, the detections and active tracks it left unmatched are
            matched by BEV centre distance within this gate (m); 0: off.
        birth_min_dist_m: an unmatched detection whose BEV centre is within this distance (m) of an active
            track's does not start a track (a second box of a person already tracked); 0: off.
    """

    n_init: int
    n_term: int
    iou_threshold: float
    metric: str
    matcher: str
    mode: str
    kalman: str
    orientation_flip: str
    dt_nominal: float
    confirm_score: Optional[float]
    two_stage_score: Optional[float]
    birth_score: Optional[float]
    lost_max_age_s: float
    lost_gate_m: float
    lost_gate_speed: float
    noise_p0: Optional[tuple]
    noise_q: Optional[tuple]
    noise_r: Optional[tuple]
    max_age_s: Optional[float]
    reset_gap_s: float
    fallback_dist_m: float
    birth_min_dist_m: float

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"TrackerParams.{name}={getattr(self, name)!r}: {why}")

        for name in ("n_init", "n_term"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise bad(name, "expected an integer >= 1")
        for name, choices in (("metric", METRICS), ("matcher", MATCHERS), ("mode", MODES),
                              ("orientation_flip", ORIENTATION_FLIPS), ("kalman", tuple(NOISE_PRESETS))):
            if getattr(self, name) not in choices:
                raise bad(name, f"expected one of {list(choices)}")
        if self.metric[-2:] != self.mode:
            raise bad("metric", f"does not match mode={self.mode!r}")
        if not (isinstance(self.dt_nominal, (int, float)) and self.dt_nominal > 0):
            raise bad("dt_nominal", "expected seconds > 0")
        thr = self.iou_threshold
        if not isinstance(thr, (int, float)) or not math.isfinite(thr):
            raise bad("iou_threshold", "expected a finite number")
        lo = -1.0 if self.metric.startswith("giou") else 0.0
        if self.metric.startswith(("dist", "mahalanobis")) and thr <= 0:
            raise bad("iou_threshold", "a distance gate must be > 0")
        if self.metric.startswith(("iou", "giou")) and not lo <= thr <= 1.0:
            raise bad("iou_threshold", f"expected a value in [{lo:g}, 1]")
        for name in ("confirm_score", "two_stage_score", "birth_score"):
            if not _score_or_none(getattr(self, name)):
                raise bad(name, "expected a finite score or None")
        if self.max_age_s is not None and not (isinstance(self.max_age_s, (int, float)) and self.max_age_s > 0
                                                and math.isfinite(self.max_age_s)):
            raise bad("max_age_s", "expected seconds > 0 or None")
        for name in ("lost_max_age_s", "lost_gate_m", "lost_gate_speed", "reset_gap_s", "fallback_dist_m",
                     "birth_min_dist_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise bad(name, "expected a finite value >= 0")
        for name, n in _NOISE_SIZES.items():
            v = getattr(self, name)
            if v is None:
                continue
            v = tuple(float(a) for a in np.asarray(v, dtype=np.float64).reshape(-1))
            if len(v) not in (n, n * n) or not all(math.isfinite(a) for a in v):
                raise bad(name, f"expected {n} (diagonal) or {n * n} (row-major matrix) finite values")
            object.__setattr__(self, name, v)
        self.noise()  # symmetric, right shapes

    @property
    def max_age(self) -> float:
        """Seconds without a match after which a track counts as missed out (see ``max_age_s``)."""
        return float(self.max_age_s) if self.max_age_s is not None else self.n_term * self.dt_nominal

    # ------------------------------------------------------------------------------------------- noise
    def noise(self) -> KalmanNoise:
        """The Kalman noise: the ``kalman`` preset with ``noise_p0 / noise_q / noise_r`` put in."""
        base = NOISE_PRESETS[self.kalman]
        if all(getattr(self, n) is None for n in _NOISE_SIZES):
            return base
        mats = {}
        for name, n in _NOISE_SIZES.items():
            v = getattr(self, name)
            attr = name[len("noise_"):]
            if v is None:
                mats[attr] = getattr(base, attr)
            else:
                a = np.asarray(v, dtype=np.float64)
                mats[attr] = np.diag(a) if len(a) == n else a.reshape(n, n)
        try:
            return KalmanNoise(mats["p0"], mats["q"], mats["r"], base.description + " with custom matrices")
        except ValueError as e:
            raise ValueError(f"TrackerParams noise_*: {e}") from None

    # ------------------------------------------------------------------------------------------- dict form
    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (the keys of ``runtime.tracker`` without ``per_class``); matrices as lists."""
        d = dataclasses.asdict(self)
        for name in _NOISE_SIZES:
            if d[name] is not None:
                d[name] = list(d[name])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TrackerParams":
        """Build from a dict with exactly the fields (e.g. :meth:`to_dict`, or a ``runtime.tracker`` dict without
        ``per_class``); an unknown or missing key raises ``ValueError`` naming it."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            hint = " (use params_from_config for a config with per_class)" if "per_class" in unknown else ""
            raise ValueError(f"TrackerParams: unknown key(s) {unknown}{hint}")
        missing = [n for n in names if n not in d]
        if missing:
            raise ValueError(f"TrackerParams: missing key(s) {missing}")
        return cls(**{n: d[n] for n in names})

    def replace(self, **changes: Any) -> "TrackerParams":
        """A copy with ``changes`` applied (checked again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------------------------------ presets
    @classmethod
    def _published(cls, **fields: Any) -> "TrackerParams":
        off = dict(confirm_score=None, two_stage_score=None, birth_score=None, lost_max_age_s=0.0,
                   lost_gate_m=1.0, lost_gate_speed=1.0, noise_p0=None, noise_q=None, noise_r=None,
                   max_age_s=None, reset_gap_s=2.0, fallback_dist_m=0.0, birth_min_dist_m=0.0)
        return cls(**{**off, **fields})

    @classmethod
    def thesis(cls, **changes: Any) -> "TrackerParams":
        """The thesis setting (section 5.5): Hungarian on 3D IoU >= 0.25, ``n_init`` 3, ``n_term`` 3 (the thesis
        also reports 5 and 7: ``thesis(n_term=5)``), AB3DMOT's noise, 10 Hz. Equal to the schema defaults."""
        return cls._published(n_init=3, n_term=3, iou_threshold=0.25, metric="iou_3d", matcher="hungarian",
                              mode="3d", kalman="ab3dmot", orientation_flip="detection",
                              dt_nominal=0.1).replace(**changes)

    @classmethod
    def ab3dmot_pedestrian(cls, **changes: Any) -> "TrackerParams":
        """AB3DMOT's own current KITTI pedestrian setting (PointRCNN detections): greedy on 3D GIoU >= -0.4,
        ``min_hits`` 1, ``max_age`` 4, AB3DMOT's noise, AB3DMOT's orientation correction (the track's yaw
        turns), 10 Hz."""
        return cls._published(n_init=1, n_term=4, iou_threshold=-0.4, metric="giou_3d", matcher="greedy",
                              mode="3d", kalman="ab3dmot", orientation_flip="track",
                              dt_nominal=0.1).replace(**changes)


def params_from_config(cfg: Mapping[str, Any]) -> dict[str, TrackerParams]:
    """``runtime.tracker`` as a dict (fields of ``TrackerConfig``, ``per_class`` optional) -> per-class params.

    Returns ``{ANY_CLASS: base, <class>: base with that class's non-None overrides, ...}``.
    """
    cfg = dict(cfg)
    per_class = cfg.pop("per_class", None) or {}
    base = TrackerParams.from_dict(cfg)
    out = {ANY_CLASS: base}
    for name, over in per_class.items():
        over = over if isinstance(over, Mapping) else dataclasses.asdict(over)
        out[str(name)] = base.replace(**{k: v for k, v in over.items() if v is not None})
    return out
