"""``dataset``: which data (simulator, KITTI moved to the robot's view, robot recordings) and how it is read.
"""
from dataclasses import dataclass, field
from typing import Any, ClassVar, Dict, List, Mapping

from .common import MISSING, DatasetKind
from runtime.schema_checks import check_range, fail

__all__ = ["KittiConfig", "DatasetConfig", "apply_overrides"]


@dataclass
class KittiConfig:
    """How KITTI object data is turned into Jackal-like training data (used by ``kind: kitti_agv``)."""

    KEY: ClassVar[str] = "dataset.kitti"

    #: Raw KITTI object-detection root (``training/velodyne``, ``label_2``, ``calib``).
    root: str = "${data_root}/kitti"
    #: Metres added to KITTI point and box z so the road lands at the Jackal floor:
    #: ``KITTI_LIDAR_HEIGHT - detector.lidar_height`` = 1.73 - 0.50 (checked in :class:`Config`).
    height_shift: float = 1.23
    #: Extra copies of every frame rotated about z by these angles (degrees) to fill the 360 deg field of
    #: view from KITTI's front-camera-only labels.
    rotations_deg: List[float] = field(default_factory=lambda: [72.0, 144.0, 216.0, 288.0])
    #: Fraction of the KITTI training frames held out for validation.
    val_fraction: float = 0.5
    #: Seed of the train/val split (independent of the root ``seed`` so the split never moves).
    seed: int = 0

    def __post_init__(self) -> None:
        check_range(f"{self.KEY}.val_fraction", self.val_fraction, 0.0, 1.0, lo_open=True, hi_open=True)
        for a in self.rotations_deg:
            check_range(f"{self.KEY}.rotations_deg", a, -360.0, 360.0)


def apply_overrides(obj: Any, overrides: Any, key: str) -> Any:
    """A copy of dataclass ``obj`` with the nested ``overrides`` (a mapping) applied; ``obj`` is not modified.

    Strict: an unknown field or a value of the wrong kind raises ``ValueError`` naming the full key
    (``key.field.subfield``). Nested dataclasses take nested mappings; dicts (e.g. the simulator's
    ``generation.splits``) update their entries field by field (a new entry needs every field of the entries'
    dataclass); tuples take lists of the same length (lists of tuples, e.g. colour palettes, any number of
    entries); bools, ints, floats and strings must keep their kind (an int is fine for a float). Used for
    ``dataset.sim`` (the simulator's :class:`datasets.sim.config.SimConfig`, its single home of parameters).
    """
    import dataclasses

    if not dataclasses.is_dataclass(obj):
        raise TypeError(f"{key}: apply_overrides needs a dataclass instance, got {type(obj).__name__}")
    if not isinstance(overrides, Mapping):
        fail(key, overrides, "expected a mapping of field -> value")
    names = [f.name for f in dataclasses.fields(obj)]
    changes = {}
    for name, value in overrides.items():
        k = f"{key}.{name}"
        if name not in names:
            fail(k, value, f"unknown key (valid keys of {key}: {', '.join(names)})")
        changes[name] = _override_value(getattr(obj, name), value, k)
    return dataclasses.replace(obj, **changes)


def _override_value(current: Any, value: Any, key: str) -> Any:
    """``value`` checked against (and shaped like) the default ``current``; see :func:`apply_overrides`."""
    import dataclasses

    if dataclasses.is_dataclass(current):
        return apply_overrides(current, value, key)
    if isinstance(current, dict):
        if not isinstance(value, Mapping):
            fail(key, value, "expected a mapping")
        out = dict(current)
        template = next((v for v in current.values() if dataclasses.is_dataclass(v)), None)
        for name, v in value.items():
            k = f"{key}.{name}"
            if name in out:
                out[name] = _override_value(out[name], v, k)
            elif template is not None:
                if not isinstance(v, Mapping):
                    fail(k, v, f"expected a mapping of the fields of {type(template).__name__}")
                fields_ = [f.name for f in dataclasses.fields(template)]
                missing = [f for f in fields_ if f not in v]
                if missing:
                    fail(k, dict(v), f"a new entry needs every field of {type(template).__name__}, missing {missing}")
                out[name] = apply_overrides(template, v, k)
            else:
                out[name] = v
        return out
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            fail(key, value, f"expected a list like {list(current)}")
        nested = bool(current) and isinstance(current[0], tuple)
        if nested:
            return tuple(_override_value(current[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(current):
            fail(key, list(value), f"expected {len(current)} values like {list(current)}")
        return tuple(_override_value(c, v, f"{key}[{i}]") for i, (c, v) in enumerate(zip(current, value)))
    if isinstance(current, bool):
        if not isinstance(value, bool):
            fail(key, value, "expected true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            fail(key, value, "expected an integer")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(key, value, "expected a number")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            fail(key, value, "expected a string")
        return value
    return value


@dataclass
class DatasetConfig:
    """One dataset; ``name``, ``kind`` and ``root`` are set by the option file (``dataset/<name>.yaml``).

    ``kind: sim`` reads the simulator's splits ``train`` / ``val`` (generated on first use, cached under
    ``<root>/<sim config hash>/``); ``kind: kitti_agv`` a folder written by ``python -m datasets.kitti_agv``
    (``<root>/train``, ``<root>/val``) or, when ``<root>/<split>`` is missing, raw KITTI at ``kitti.root`` moved
    on the fly; ``kind: robot`` robot-format sequence folders under ``<root>/train`` and ``<root>/val``.
    """

    KEY: ClassVar[str] = "dataset"

    name: str = MISSING
    kind: DatasetKind = MISSING
    #: Where this dataset's frames (or its prepared cache) live. ``kind: sim``: the folder holding the
    #: simulator's ``<config hash>/`` caches; it must be named ``sim`` (the simulator writes to
    #: ``<generation.data_root>/sim/<hash>``, and ``generation.data_root`` is set to its parent).
    root: str = MISSING
    #: Sampling weight of hard-negative training frames (no pedestrian inside ``detector.point_cloud_range``):
    #: each such frame appears this many times per epoch on average (deterministic: 0.5 keeps every second
    #: one, 2 repeats each twice); 1.0 = like any other frame, 0 drops them.
    hard_negative_weight: float = 1.0
    kitti: KittiConfig = field(default_factory=KittiConfig)
    #: Overrides of the simulator's own parameters (:class:`datasets.sim.config.SimConfig`, their single home),
    #: nested like it, e.g. ``{crowd: {count: [2, 8]}, generation: {splits: {train: {sequences: 4}}}}``; empty:
    #: the simulator's defaults. Checked strictly (:func:`apply_overrides`); ``generation.data_root`` comes
    #: from ``root``. From the command line add keys with ``+``: ``+dataset.sim.crowd.count=[2,8]``.
    sim: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_range(f"{self.KEY}.hard_negative_weight", self.hard_negative_weight, 0.0)
        if self.kind == DatasetKind.sim and isinstance(self.root, str) and self.root != MISSING:
            self.simulator_config()  # raises naming the key on a bad override or root

    def simulator_config(self) -> Any:
        """The simulator's :class:`datasets.sim.config.SimConfig`: its defaults, ``sim`` applied, and
        ``generation.data_root`` the parent of ``root`` (so the cache is ``<root>/<config hash>/``)."""
        from pathlib import PurePath

        from datasets.sim.config import SimConfig

        gen = self.sim.get("generation") if isinstance(self.sim, Mapping) else None
        if isinstance(gen, Mapping) and "data_root" in gen:
            fail(f"{self.KEY}.sim.generation.data_root", gen["data_root"],
                  f"set {self.KEY}.root instead (the simulator caches under <root>/<config hash>)")
        root = PurePath(self.root)
        if root.name != "sim":
            fail(f"{self.KEY}.root", self.root, "for kind sim the folder must be named 'sim' (the simulator "
                  "writes to <data_root>/sim/<config hash>); e.g. /mnt/data/sim")
        cfg = apply_overrides(SimConfig(), dict(self.sim), f"{self.KEY}.sim")
        cfg.generation.data_root = str(root.parent)
        return cfg
