"""Structured-config schemas (dataclasses) for every Hydra config group, and their registration.

Every parameter has exactly one home:

* group parameters (``dataset``, ``detector``, ``trainer``, ``runtime``) have their default in the dataclass
  field below; the option YAML files under ``configs/<group>/`` only select a schema and set what makes that
  option different (e.g. ``detector/yolo_person_tiny.yaml`` sets ``variant: yolov4-tiny``);
* the root keys (``seed``, ``split``, ``work_dir``, ``data_root``) are typed here and valued in
  ``configs/config.yaml`` (the root is only ever built by Hydra composition);
* derived values (``TANetPedConfig.floor_z``, ``.anchor_z_centre``, ``.grid_size``,
  ``YoloPersonConfig.num_classes``) are properties, never stored.

Nothing happens at import time: the schemas enter Hydra's ConfigStore only when :func:`register_configs` is
called (the entry points and :func:`configs.compose_config` do that). The dataclasses import without Hydra.

Type and key checks (unknown key, wrong type, bad enum value) are done by OmegaConf at compose time; the
semantic checks in the ``__post_init__`` methods run when the config becomes dataclasses
(:func:`configs.to_dataclass`, called by :func:`configs.compose_config` unless ``validate=False``) or when a
dataclass is constructed directly. Every error message names the full key, e.g. ``detector.voxel_size``.

Units: metres, seconds, radians unless the field name says otherwise (``_deg``); frames as in
:mod:`runtime.boxes` (LiDAR frame, x forward, y left, z up, origin at the sensor).
"""
import math
import re
from dataclasses import dataclass, field
from enum import Enum
from types import SimpleNamespace
from typing import Any, ClassVar, Dict, List, Mapping, Optional, Sequence

try:  # OmegaConf's marker for a mandatory value is the literal string "???"
    from omegaconf import MISSING
except ImportError:  # pragma: no cover - the dataclasses stay importable without omegaconf
    MISSING: Any = "???"

__all__ = [
    "KITTI_LIDAR_HEIGHT", "TRACKER_METRICS", "TRACKER_MATCHERS", "TRACKER_MODES", "TRACKER_KALMAN_PRESETS",
    "TRACKER_ORIENTATION_FLIPS", "YOLO_VARIANTS",
    "Split", "DatasetKind",
    "KittiConfig", "DatasetConfig", "apply_overrides",
    "DetectorConfig", "AnchorConfig", "TANetArchConfig", "TANetLossConfig", "TANetAugmentConfig",
    "TANetPedConfig", "YoloAugmentConfig", "YoloLossConfig", "YoloPersonConfig",
    "ToyConfig",
    "OneCycleConfig", "TrainerConfig",
    "OnnxConfig", "FusionConfig", "ConversionConfig", "TrackerClassConfig", "TrackerConfig", "PipelineConfig",
    "RuntimeConfig",
    "Int8Config", "ExportConfig", "EvalConfig",
    "Config", "register_configs",
]

#: Height of the KITTI Velodyne HDL-64E above the road (m); a fact of the KITTI rig, not a parameter.
KITTI_LIDAR_HEIGHT = 1.73
#: Allowed values of the string-typed choice fields (checked in ``__post_init__``).
YOLO_VARIANTS = ("yolov4", "yolov4-tiny")
TRACKER_METRICS = ("iou_2d", "iou_3d", "giou_2d", "giou_3d", "dist_2d", "dist_3d")
TRACKER_MATCHERS = ("hungarian", "greedy")
TRACKER_MODES = ("2d", "3d")
#: Names of ``runtime.kalman.NOISE_PRESETS`` (a test keeps the two in step).
TRACKER_KALMAN_PRESETS = ("ab3dmot", "ab3dmot_r10")
TRACKER_ORIENTATION_FLIPS = ("detection", "track")
#: ``runtime.onnx_meta.VARIANTS``: model precisions an export can hold (a test keeps the two in step).
MODEL_VARIANTS = ("fp32", "int8", "fp16")

_DEVICE_RE = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


class _StrEnum(str, Enum):
    """A str-valued enum: ``Split.test == "test"`` and ``f"{Split.test}" == "test"``.

    OmegaConf validates an enum field at compose time against the member *names* (here equal to the values),
    so ``split=tset`` fails naming the key and listing the valid values.
    """

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class Split(_StrEnum):
    train = "train"
    val = "val"
    test = "test"


class DatasetKind(_StrEnum):
    sim = "sim"              # simulated sequences (numpy only, the embedded default)
    kitti_agv = "kitti_agv"  # KITTI object data shifted / rotated to look like the Jackal's sensor
    robot = "robot"          # recordings from the Jackal (rosbags)


def _fail(key: str, value: Any, why: str) -> None:
    raise ValueError(f"{key}={value!r}: {why}")


def _check_choice(key: str, value: Any, choices: Sequence[str]) -> None:
    if value not in choices:
        _fail(key, value, f"expected one of {list(choices)}")


def _check_len(key: str, value: Sequence[Any], n: int) -> None:
    if len(value) != n:
        _fail(key, list(value), f"expected {n} values, got {len(value)}")


def _check_range(key: str, value: float, lo: Optional[float] = None, hi: Optional[float] = None,
                 lo_open: bool = False, hi_open: bool = False) -> None:
    if lo is not None and (value < lo or (lo_open and value == lo)):
        _fail(key, value, f"must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        _fail(key, value, f"must be {'<' if hi_open else '<='} {hi}")


# ----------------------------------------------------------------------------------------------- dataset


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
        _check_range(f"{self.KEY}.val_fraction", self.val_fraction, 0.0, 1.0, lo_open=True, hi_open=True)
        for a in self.rotations_deg:
            _check_range(f"{self.KEY}.rotations_deg", a, -360.0, 360.0)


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
        _fail(key, overrides, "expected a mapping of field -> value")
    names = [f.name for f in dataclasses.fields(obj)]
    changes = {}
    for name, value in overrides.items():
        k = f"{key}.{name}"
        if name not in names:
            _fail(k, value, f"unknown key (valid keys of {key}: {', '.join(names)})")
        changes[name] = _override_value(getattr(obj, name), value, k)
    return dataclasses.replace(obj, **changes)


def _override_value(current: Any, value: Any, key: str) -> Any:
    """``value`` checked against (and shaped like) the default ``current``; see :func:`apply_overrides`."""
    import dataclasses

    if dataclasses.is_dataclass(current):
        return apply_overrides(current, value, key)
    if isinstance(current, dict):
        if not isinstance(value, Mapping):
            _fail(key, value, "expected a mapping")
        out = dict(current)
        template = next((v for v in current.values() if dataclasses.is_dataclass(v)), None)
        for name, v in value.items():
            k = f"{key}.{name}"
            if name in out:
                out[name] = _override_value(out[name], v, k)
            elif template is not None:
                if not isinstance(v, Mapping):
                    _fail(k, v, f"expected a mapping of the fields of {type(template).__name__}")
                fields_ = [f.name for f in dataclasses.fields(template)]
                missing = [f for f in fields_ if f not in v]
                if missing:
                    _fail(k, dict(v), f"a new entry needs every field of {type(template).__name__}, missing {missing}")
                out[name] = apply_overrides(template, v, k)
            else:
                out[name] = v
        return out
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            _fail(key, value, f"expected a list like {list(current)}")
        nested = bool(current) and isinstance(current[0], tuple)
        if nested:
            return tuple(_override_value(current[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(current):
            _fail(key, list(value), f"expected {len(current)} values like {list(current)}")
        return tuple(_override_value(c, v, f"{key}[{i}]") for i, (c, v) in enumerate(zip(current, value)))
    if isinstance(current, bool):
        if not isinstance(value, bool):
            _fail(key, value, "expected true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(key, value, "expected an integer")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(key, value, "expected a number")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            _fail(key, value, "expected a string")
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
        _check_range(f"{self.KEY}.hard_negative_weight", self.hard_negative_weight, 0.0)
        if self.kind == DatasetKind.sim and isinstance(self.root, str) and self.root != MISSING:
            self.simulator_config()  # raises naming the key on a bad override or root

    def simulator_config(self) -> Any:
        """The simulator's :class:`datasets.sim.config.SimConfig`: its defaults, ``sim`` applied, and
        ``generation.data_root`` the parent of ``root`` (so the cache is ``<root>/<config hash>/``)."""
        from pathlib import PurePath

        from datasets.sim.config import SimConfig

        gen = self.sim.get("generation") if isinstance(self.sim, Mapping) else None
        if isinstance(gen, Mapping) and "data_root" in gen:
            _fail(f"{self.KEY}.sim.generation.data_root", gen["data_root"],
                  f"set {self.KEY}.root instead (the simulator caches under <root>/<config hash>)")
        root = PurePath(self.root)
        if root.name != "sim":
            _fail(f"{self.KEY}.root", self.root, "for kind sim the folder must be named 'sim' (the simulator "
                  "writes to <data_root>/sim/<config hash>); e.g. /mnt/data/sim")
        cfg = apply_overrides(SimConfig(), dict(self.sim), f"{self.KEY}.sim")
        cfg.generation.data_root = str(root.parent)
        return cfg


# ---------------------------------------------------------------------------------------------- detector


@dataclass
class DetectorConfig:
    """Base of every detector schema; ``name`` is the option name (``detector=<name>``)."""

    KEY: ClassVar[str] = "detector"

    name: str = MISSING


@dataclass
class AnchorConfig:
    """The single pedestrian anchor of TANet-ped (box size in metres, yaw in radians)."""

    KEY: ClassVar[str] = "detector.anchor"

    l: float = 0.8
    w: float = 0.6
    h: float = 1.73
    rotations: List[float] = field(default_factory=lambda: [0.0, 1.5707963])

    def __post_init__(self) -> None:
        for k in ("l", "w", "h"):
            _check_range(f"{self.KEY}.{k}", getattr(self, k), 0.0, lo_open=True)
        if not self.rotations:
            _fail(f"{self.KEY}.rotations", list(self.rotations), "needs at least one rotation")


@dataclass
class TANetArchConfig:
    """Overrides of the network shape, :class:`models.tanet.arch.TANetArch` (the home of the defaults: the TANet
    paper's pillar widths). ``None`` keeps the paper value; only the fields set are replaced
    (``dataclasses.replace``). ``num_dir_bins`` is ``detector.num_dir_bins``; the decorated input width is fixed
    by ``runtime.voxelize.decorate``."""

    KEY: ClassVar[str] = "detector.arch"

    ta_boost_channels: Optional[int] = None
    ta_reduction: Optional[int] = None
    pillar_channels: Optional[int] = None
    layer_nums: Optional[List[int]] = None
    layer_strides: Optional[List[int]] = None
    num_filters: Optional[List[int]] = None
    upsample_strides: Optional[List[int]] = None
    upsample_filters: Optional[int] = None
    psa_reduce_channels: Optional[int] = None
    bn_eps: Optional[float] = None
    bn_momentum: Optional[float] = None
    cls_prior: Optional[float] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set (lists as tuples), ready for ``dataclasses.replace(TANetArch(), ...)``."""
        import dataclasses

        return {f.name: tuple(v) if isinstance(v, (list, tuple)) else v
                for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not None}

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("layer_nums", "layer_strides", "num_filters", "upsample_strides"):
            v = getattr(self, n)
            if v is not None:
                _check_len(f"{k}.{n}", v, 3)
                for x in v:
                    _check_range(f"{k}.{n}", x, 0 if n == "layer_nums" else 1)
        for n in ("ta_boost_channels", "ta_reduction", "pillar_channels", "upsample_filters", "psa_reduce_channels"):
            if getattr(self, n) is not None:
                _check_range(f"{k}.{n}", getattr(self, n), 1)
        if self.cls_prior is not None:
            _check_range(f"{k}.cls_prior", self.cls_prior, 0.0, 1.0, lo_open=True, hi_open=True)


@dataclass
class TANetLossConfig:
    """Overrides of the loss weights, :class:`models.tanet.loss.TANetLoss` (the home of the defaults: the thesis
    values focal alpha 0.25, gamma 2, smooth-L1 sigma 3, weights cls 1 / box 2 / dir 0.2, fine stage 1).
    ``None`` keeps that default."""

    KEY: ClassVar[str] = "detector.loss"

    focal_alpha: Optional[float] = None
    focal_gamma: Optional[float] = None
    smooth_l1_sigma: Optional[float] = None
    cls_weight: Optional[float] = None
    box_weight: Optional[float] = None
    dir_weight: Optional[float] = None
    fine_weight: Optional[float] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set, as ``TANetLoss`` keyword arguments."""
        import dataclasses

        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}

    def __post_init__(self) -> None:
        for n, v in self.overrides().items():
            if n == "focal_alpha":
                _check_range(f"{self.KEY}.{n}", v, 0.0, 1.0)
            else:
                _check_range(f"{self.KEY}.{n}", v, 0.0, lo_open=n == "smooth_l1_sigma")


@dataclass
class TANetAugmentConfig:
    """Overrides of the training augmentation, :class:`datasets.augment.AugmentConfig` (the home of the
    defaults: the thesis values; see its docstring for each field). ``None`` keeps that default. Ranges are
    ``[lo, hi]``, standard deviations ``[sx, sy, sz]`` (m, rad)."""

    KEY: ClassVar[str] = "detector.augment"

    gt_sample_prob: Optional[float] = None
    gt_sample_num: Optional[int] = None
    gt_sample_fill: Optional[bool] = None
    gt_sample_margin: Optional[float] = None
    gt_sample_random_position: Optional[bool] = None
    gt_sample_radius_range: Optional[List[float]] = None
    gt_sample_max_tries: Optional[int] = None
    gt_min_points: Optional[int] = None
    obj_noise_prob: Optional[float] = None
    obj_noise_translation_std: Optional[List[float]] = None
    obj_noise_rotation_range: Optional[List[float]] = None
    obj_noise_max_tries: Optional[int] = None
    obj_noise_margin: Optional[float] = None
    flip_prob: Optional[float] = None
    rotation_prob: Optional[float] = None
    rotation_range: Optional[List[float]] = None
    scaling_prob: Optional[float] = None
    scaling_range: Optional[List[float]] = None
    translation_prob: Optional[float] = None
    translation_std: Optional[List[float]] = None

    def overrides(self) -> Dict[str, Any]:
        """The fields that are set, for ``datasets.augment.AugmentConfig.from_dict``."""
        import dataclasses

        return {f.name: list(v) if isinstance(v, (list, tuple)) else v
                for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not None}

    def build(self) -> Any:
        """The :class:`datasets.augment.AugmentConfig` (its defaults, these overrides applied); a bad value raises
        ``ValueError`` naming ``detector.augment.<field>``."""
        from datasets.augment import AugmentConfig

        try:
            return AugmentConfig.from_dict(self.overrides())
        except ValueError as e:
            msg = str(e)
            raise ValueError(f"detector.{msg}" if msg.startswith("augment.") else f"{self.KEY}: {msg}") from None

    def __post_init__(self) -> None:
        self.build()


@dataclass
class TANetPedConfig(DetectorConfig):
    """TANet (pillar-based) pedestrian detector on the Ouster OS1-64 point cloud.

    The LiDAR sits ``lidar_height`` above the floor, so the floor is at ``z = -lidar_height`` in the LiDAR
    frame; the z slab of ``point_cloud_range`` (3.0 m, one pillar layer) spans from just below the floor to
    above head height. The anchor z centre is derived (:attr:`anchor_z_centre`), never configured.
    """

    name: str = "tanet_ped"
    #: Sensor height above the floor (m).
    lidar_height: float = 0.5
    #: Pillar size (x, y, z) in metres.
    voxel_size: List[float] = field(default_factory=lambda: [0.2, 0.2, 3.0])
    #: (x_min, y_min, z_min, x_max, y_max, z_max) in metres, LiDAR frame.
    point_cloud_range: List[float] = field(default_factory=lambda: [-10.0, -10.0, -0.6, 10.0, 10.0, 2.4])
    max_points_per_pillar: int = 100
    max_pillars: int = 12000
    anchor: AnchorConfig = field(default_factory=AnchorConfig)
    #: Anchor/ground-truth BEV IoU at or above which an anchor is positive.
    matched_threshold: float = 0.5
    #: ... and below which it is negative (in between: ignored).
    unmatched_threshold: float = 0.35
    #: Detections below this score are dropped before NMS (train-side post-processing and evaluation).
    score_threshold: float = 0.5
    #: BEV IoU of the rotated NMS.
    nms_iou: float = 0.5
    #: Score threshold of the detections that enter the AP computation (low, so the whole precision/recall
    #: curve is seen); precision and recall are reported at ``score_threshold``.
    eval_score_threshold: float = 0.05
    #: At most this many best-scored candidates enter the NMS ...
    pre_nms_top_k: int = 1000
    #: ... and at most this many boxes per frame come out of it.
    max_detections: int = 100
    #: Start of direction bin 0 (rad), shared by the training targets and the decoding.
    dir_offset: float = 0.7853981633974483
    #: Direction-classifier bins (2: heading and heading + pi); also the width of the direction heads.
    num_dir_bins: int = 2
    #: Network widths (None: the paper's, models/tanet/arch.py).
    arch: TANetArchConfig = field(default_factory=TANetArchConfig)
    #: Loss weights (None: TANetLoss's defaults, models/tanet/loss.py).
    loss: TANetLossConfig = field(default_factory=TANetLossConfig)
    #: Training augmentation (None: AugmentConfig's defaults, datasets/augment.py).
    augment: TANetAugmentConfig = field(default_factory=TANetAugmentConfig)
    #: Paste pedestrians from a ground-truth database built once from the training split (GT sampling);
    #: false skips the database and that augmentation step.
    gt_database: bool = True

    @property
    def floor_z(self) -> float:
        """z of the floor in the LiDAR frame (m)."""
        return -self.lidar_height

    @property
    def anchor_z_centre(self) -> float:
        """z of the anchor box centre (m): a person standing on the floor."""
        return self.floor_z + self.anchor.h / 2.0

    @property
    def grid_size(self) -> List[int]:
        """Number of pillars along x, y, z (an exact division, checked)."""
        return [int(round((self.point_cloud_range[i + 3] - self.point_cloud_range[i]) / self.voxel_size[i]))
                for i in range(3)]

    def __post_init__(self) -> None:
        k = self.KEY
        _check_range(f"{k}.lidar_height", self.lidar_height, 0.0, lo_open=True)
        _check_len(f"{k}.voxel_size", self.voxel_size, 3)
        _check_len(f"{k}.point_cloud_range", self.point_cloud_range, 6)
        for v in self.voxel_size:
            _check_range(f"{k}.voxel_size", v, 0.0, lo_open=True)
        pcr = self.point_cloud_range
        for i, axis in enumerate("xyz"):
            extent = pcr[i + 3] - pcr[i]
            if extent <= 0:
                _fail(f"{k}.point_cloud_range", list(pcr), f"{axis}_max must exceed {axis}_min")
            n = extent / self.voxel_size[i]
            if abs(n - round(n)) > 1e-6:
                _fail(f"{k}.voxel_size", list(self.voxel_size),
                      f"the {axis} extent {extent:g} m of point_cloud_range is not a multiple of "
                      f"{self.voxel_size[i]:g}")
        if not pcr[2] <= self.floor_z < pcr[5]:
            _fail(f"{k}.point_cloud_range", list(pcr),
                  f"the z slab must contain the floor at z={self.floor_z:g} (lidar_height={self.lidar_height:g})")
        if self.anchor_z_centre + self.anchor.h / 2.0 > pcr[5]:
            _fail(f"{k}.point_cloud_range", list(pcr),
                  f"z_max is below the anchor top ({self.floor_z + self.anchor.h:g})")
        _check_range(f"{k}.max_points_per_pillar", self.max_points_per_pillar, 1)
        _check_range(f"{k}.max_pillars", self.max_pillars, 1)
        for t in ("matched_threshold", "unmatched_threshold", "score_threshold", "nms_iou", "eval_score_threshold"):
            _check_range(f"{k}.{t}", getattr(self, t), 0.0, 1.0)
        _check_range(f"{k}.pre_nms_top_k", self.pre_nms_top_k, 1)
        _check_range(f"{k}.max_detections", self.max_detections, 1)
        _check_range(f"{k}.num_dir_bins", self.num_dir_bins, 1)
        if not math.isfinite(self.dir_offset):
            _fail(f"{k}.dir_offset", self.dir_offset, "must be finite")
        if self.unmatched_threshold > self.matched_threshold:
            _fail(f"{k}.unmatched_threshold", self.unmatched_threshold,
                  f"must not exceed matched_threshold ({self.matched_threshold})")


@dataclass
class YoloAugmentConfig:
    """Training augmentation of the YOLO person detector (:mod:`datasets.yolo_augment`); validation images are
    only letterboxed. Pixel sizes are network-input pixels."""

    KEY: ClassVar[str] = "detector.augment"

    #: Probability that a training sample is a 4-image mosaic (else one letterboxed image).
    mosaic_prob: float = 0.5
    #: Each mosaic tile is scaled by its letterbox scale times a factor drawn uniformly from this range.
    mosaic_scale: List[float] = field(default_factory=lambda: [0.6, 1.2])
    #: Probability of a horizontal flip.
    flip_prob: float = 0.5
    #: HSV jitter gains (YOLOv5's): hue +- hsv_h of the circle, saturation and value scaled by 1 +- hsv_s / hsv_v.
    hsv_h: float = 0.015
    hsv_s: float = 0.7
    hsv_v: float = 0.4
    #: A box narrower or lower than this after augmentation (px) stops being a positive ...
    min_box_px: float = 2.0
    #: ... as does one keeping less than this fraction of its area after a mosaic crop; both become ignore regions.
    min_visible_frac: float = 0.25

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("mosaic_prob", "flip_prob", "min_visible_frac"):
            _check_range(f"{k}.{n}", getattr(self, n), 0.0, 1.0)
        _check_len(f"{k}.mosaic_scale", self.mosaic_scale, 2)
        if not 0.0 < self.mosaic_scale[0] <= self.mosaic_scale[1]:
            _fail(f"{k}.mosaic_scale", list(self.mosaic_scale), "expected 0 < low <= high")
        _check_range(f"{k}.hsv_h", self.hsv_h, 0.0, 0.5)
        _check_range(f"{k}.hsv_s", self.hsv_s, 0.0, 1.0)
        _check_range(f"{k}.hsv_v", self.hsv_v, 0.0, 1.0)
        _check_range(f"{k}.min_box_px", self.min_box_px, 0.0)


@dataclass
class YoloLossConfig:
    """YOLOv4 training loss (:mod:`models.yolo.loss`): CIoU box + BCE objectness + BCE class."""

    KEY: ClassVar[str] = "detector.loss"

    #: A ground truth is assigned to its best anchor and to every anchor whose shape IoU exceeds this
    #: (yolov4.cfg ``iou_thresh``).
    iou_t: float = 0.213
    #: No objectness loss for a non-assigned prediction whose box IoU with a ground truth exceeds this
    #: (Darknet ``ignore_thresh``).
    ignore_thresh: float = 0.7
    #: Weights of the three terms (YOLOv5's box / obj / cls gains; each term is a mean, see models/yolo/loss.py).
    box_weight: float = 0.05
    obj_weight: float = 1.0
    cls_weight: float = 0.5

    def __post_init__(self) -> None:
        k = self.KEY
        _check_range(f"{k}.iou_t", self.iou_t, 0.0, 1.0)
        _check_range(f"{k}.ignore_thresh", self.ignore_thresh, 0.0, 1.0)
        for n in ("box_weight", "obj_weight", "cls_weight"):
            _check_range(f"{k}.{n}", getattr(self, n), 0.0)


@dataclass
class YoloPersonConfig(DetectorConfig):
    """YOLOv4 / YOLOv4-tiny restricted to the COCO ``person`` class, on the RGB images.

    Training data are COCO jsons (``train_json`` / ``val_json``; empty: the simulator's COCO export of its
    ``train`` / ``val`` split, ``<dataset.root>/<sim config hash>/<split>/coco.json``, generated when missing;
    needs ``dataset.kind: sim``).
    """

    name: str = "yolo_person"
    variant: str = "yolov4"
    #: Square network input (pixels), a multiple of 32.
    input_size: int = 416
    class_names: List[str] = field(default_factory=lambda: ["person"])
    #: Anchors ``w0, h0, w1, h1, ...`` in network-input pixels, flat as in a Darknet cfg, as many as the variant
    #: has (yolov4: 9, yolov4-tiny: 6 pairs, in its cfg order); empty: the cfg's COCO anchors. Person-shaped ones:
    #: ``python -m datasets.yolo_anchors``.
    anchors: List[float] = field(default_factory=list)
    #: Objectness x class score below which a box is dropped (Darknet's default detection threshold).
    conf_threshold: float = 0.25
    #: IoU of the per-class NMS (Darknet's default).
    nms_iou: float = 0.45
    #: Score threshold of the evaluation's detections (low, as Darknet's ``map``: AP needs the whole ranking);
    #: ``conf_threshold`` stays the deployment / TensorBoard threshold.
    eval_conf_threshold: float = 0.001
    #: Darknet ``.weights`` of the 80-class COCO model of ``variant`` to start from (sliced to ``person``);
    #: empty: random initialisation.
    init_weights: str = ""
    #: The backbone receives no gradient during the first this many training steps (useful with init_weights).
    freeze_backbone_steps: int = 0
    #: COCO json of the training / validation images; empty: the simulator's ``train`` / ``val`` export.
    train_json: str = ""
    val_json: str = ""
    #: Folder the jsons' ``file_name`` s are relative to; empty: the json's folder.
    train_images: str = ""
    val_images: str = ""
    #: Keep up to this many GiB of decoded training images in memory, per DataLoader process (YOLOv5's
    #: ``--cache ram``); 0: decode every image each time it is drawn. Not part of the run hash (same results).
    cache_images_gb: float = 0.0
    augment: YoloAugmentConfig = field(default_factory=YoloAugmentConfig)
    loss: YoloLossConfig = field(default_factory=YoloLossConfig)

    @property
    def num_classes(self) -> int:
        """Number of classes = ``len(class_names)`` (derived, so the two can never disagree)."""
        return len(self.class_names)

    def __post_init__(self) -> None:
        k = self.KEY
        _check_choice(f"{k}.variant", self.variant, YOLO_VARIANTS)
        if self.input_size <= 0 or self.input_size % 32:
            _fail(f"{k}.input_size", self.input_size, "must be a positive multiple of 32")
        if not self.class_names:
            _fail(f"{k}.class_names", list(self.class_names), "needs at least one class")
        _check_range(f"{k}.conf_threshold", self.conf_threshold, 0.0, 1.0)
        _check_range(f"{k}.nms_iou", self.nms_iou, 0.0, 1.0)
        _check_range(f"{k}.eval_conf_threshold", self.eval_conf_threshold, 0.0, 1.0)
        _check_range(f"{k}.freeze_backbone_steps", self.freeze_backbone_steps, 0)
        _check_range(f"{k}.cache_images_gb", self.cache_images_gb, 0.0)
        if self.anchors:
            from runtime.yolo_post import YoloParams  # the variants' anchor lists live in the runtime

            _check_len(f"{k}.anchors", self.anchors, 2 * len(YoloParams.for_variant(self.variant).anchors))
            if not all(math.isfinite(v) and v > 0 for v in self.anchors):
                _fail(f"{k}.anchors", list(self.anchors), "anchor sizes must be positive")

    def params_overrides(self) -> Dict[str, Any]:
        """Keyword overrides of ``runtime.yolo_post.YoloParams.for_variant`` this config sets (input size, NMS IoU,
        anchors when given; the score threshold is the caller's: training and deployment use different ones)."""
        out: Dict[str, Any] = {"num_classes": self.num_classes, "input_size": self.input_size, "nms_iou": self.nms_iou}
        if self.anchors:
            a = [float(v) for v in self.anchors]
            out["anchors"] = tuple(zip(a[0::2], a[1::2]))
        return out


@dataclass
class ToyConfig(DetectorConfig):
    """Not a detector: a tiny MLP regression on synthetic data (``training/toy_task.py``) that runs
    ``train.py`` and the trainer end to end in seconds (tests, CI). Registered as ``detector=toy`` by
    ``train.py`` only (:func:`training.toy_task.register_toy_config`), so it is not a YAML option."""

    name: str = "toy"
    in_features: int = 8
    hidden: int = 32
    dropout: float = 0.1
    n_train: int = 256
    n_val: int = 64
    #: Standard deviation of the label noise (fixed per sample) and of the input jitter (drawn per access).
    noise: float = 0.1
    #: Seconds slept in every training step (to make a run slow enough to interrupt in a test).
    step_delay: float = 0.0
    #: Seed of the synthetic data (independent of the root ``seed``).
    data_seed: int = 0

    def __post_init__(self) -> None:
        k = self.KEY
        for n in ("in_features", "hidden", "n_train", "n_val"):
            _check_range(f"{k}.{n}", getattr(self, n), 1)
        _check_range(f"{k}.dropout", self.dropout, 0.0, 1.0, hi_open=True)
        _check_range(f"{k}.noise", self.noise, 0.0)
        _check_range(f"{k}.step_delay", self.step_delay, 0.0)


# ----------------------------------------------------------------------------------------------- trainer


@dataclass
class OneCycleConfig:
    """One-cycle schedule, parameters as in ``torch.optim.lr_scheduler.OneCycleLR`` (peak = ``trainer.lr``)."""

    KEY: ClassVar[str] = "trainer.one_cycle"

    #: Fraction of the steps spent increasing the learning rate.
    pct_start: float = 0.4
    #: Initial LR = lr / div_factor.
    div_factor: float = 10.0
    #: Final LR = initial LR / final_div_factor.
    final_div_factor: float = 1.0e4
    #: Momentum (Adam beta1) cycles inversely between these.
    base_momentum: float = 0.85
    max_momentum: float = 0.95

    def __post_init__(self) -> None:
        _check_range(f"{self.KEY}.pct_start", self.pct_start, 0.0, 1.0, lo_open=True, hi_open=True)
        _check_range(f"{self.KEY}.div_factor", self.div_factor, 0.0, lo_open=True)
        _check_range(f"{self.KEY}.final_div_factor", self.final_div_factor, 0.0, lo_open=True)
        if self.base_momentum > self.max_momentum:
            _fail(f"{self.KEY}.base_momentum", self.base_momentum,
                  f"must not exceed max_momentum ({self.max_momentum})")


@dataclass
class TrainerConfig:
    """Optimisation loop (AdamW + one-cycle); intervals count optimiser steps."""

    KEY: ClassVar[str] = "trainer"

    steps: int = 50000
    batch_size: int = 2
    #: Peak learning rate of the one-cycle schedule.
    lr: float = 3.0e-3
    weight_decay: float = 0.01
    one_cycle: OneCycleConfig = field(default_factory=OneCycleConfig)
    #: Gradient-norm clip; 0 disables clipping.
    grad_clip_norm: float = 10.0
    eval_every: int = 5000
    ckpt_every: int = 5000
    log_every: int = 50
    #: DataLoader worker processes; 0 loads in the main process.
    num_workers: int = 4
    #: torch intra-op threads of the training process (``torch.set_num_threads``); 0 keeps torch's default
    #: (one per core). On a small CPU shared with DataLoader workers, 1 avoids OpenMP threads spinning against
    #: the workers. Set here rather than by ``OMP_NUM_THREADS``, which only counts if set before torch loads.
    num_threads: int = 0
    #: ``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``. Under torchrun every
    #: process uses ``cuda:LOCAL_RANK`` (or the CPU with the gloo backend).
    device: str = "auto"
    #: Run folder name under ``${work_dir}/train/<detector.name>/``; empty: ``<trainer option>-<config hash>``,
    #: so rerunning the same command finds the same folder (and resumes).
    run_name: str = ""
    #: Continue from ``<run folder>/last.pt`` when it exists; false starts from step 0 and overwrites it.
    resume: bool = True
    #: Write TensorBoard event files (``<run folder>/tb``).
    tensorboard: bool = True
    #: Mixed precision (float16 autocast + gradient scaling) on CUDA; ignored on the CPU.
    amp: bool = False
    #: bfloat16 autocast of the training forward on the CPU (no gradient scaling); 2-3x faster on CPUs with
    #: AMX / AVX512-BF16 (a warning on others, where it is slower); ignored on CUDA. Evaluation stays float32.
    cpu_bf16: bool = False
    #: Keep the model's 4-D weights in channels-last memory format (NHWC), oneDNN's fast layout for image
    #: convolutions on the CPU (YOLOv4-tiny, batch 8 at 416 px with ``cpu_bf16``: forward + backward 447 -> 312 ms).
    #: No effect on what is learnt; checkpoints load either way.
    channels_last: bool = False
    #: Exponential moving average of the weights (:mod:`training.ema`), which is then what evaluation,
    #: ``best.pt`` selection and export use: its asymptotic decay in [0, 1) (the average spans about
    #: ``1 / (1 - ema_decay)`` steps); 0 turns it off (the raw weights are evaluated and exported).
    ema_decay: float = 0.0
    #: Steps over which the EMA's decay ramps up, ``ema_decay * (1 - exp(-step / ema_ramp_steps))`` (YOLOv5's
    #: ``tau``), so the random initial weights are forgotten quickly.
    ema_ramp_steps: int = 2000

    def __post_init__(self) -> None:
        k = self.KEY
        if self.run_name and not re.match(r"^[A-Za-z0-9][A-Za-z0-9._-]*$", self.run_name):
            _fail(f"{k}.run_name", self.run_name, "expected a folder name of letters, digits, '.', '_', '-'")
        for n in ("steps", "batch_size", "eval_every", "ckpt_every", "log_every"):
            _check_range(f"{k}.{n}", getattr(self, n), 1)
        _check_range(f"{k}.lr", self.lr, 0.0, lo_open=True)
        _check_range(f"{k}.weight_decay", self.weight_decay, 0.0)
        _check_range(f"{k}.grad_clip_norm", self.grad_clip_norm, 0.0)
        _check_range(f"{k}.num_workers", self.num_workers, 0)
        _check_range(f"{k}.num_threads", self.num_threads, 0)
        _check_range(f"{k}.ema_decay", self.ema_decay, 0.0, 1.0, hi_open=True)
        _check_range(f"{k}.ema_ramp_steps", self.ema_ramp_steps, 1)
        if not _DEVICE_RE.match(self.device):
            _fail(f"{k}.device", self.device, "expected auto, cpu, cuda or cuda:N")


# ----------------------------------------------------------------------------------------------- runtime


@dataclass
class OnnxConfig:
    """onnxruntime session options of the torch-free runtime."""

    KEY: ClassVar[str] = "runtime.onnx"

    #: Threads inside one operator; 0 lets onnxruntime choose (one per physical core).
    intra_op_threads: int = 0
    #: Threads across operators (only used with parallel execution); 0 lets onnxruntime choose.
    inter_op_threads: int = 0
    providers: List[str] = field(default_factory=lambda: ["CPUExecutionProvider"])
    #: Intra-op threads of the camera model alone; 0: ``intra_op_threads`` (e.g. 1 for the LiDAR model and 2 for
    #: the camera model, whose asynchronous worker can use the LiDAR core while that one waits for a sweep).
    camera_intra_op_threads: int = 0
    #: Idle onnxruntime threads busy-wait for the next operator (its default); ``false`` lets them sleep, which the
    #: other session needs when the two share the cores.
    allow_spinning: bool = True
    #: Precision of the LiDAR model the runtime loads: ``fp32`` (``tanet_ped.onnx``), ``int8`` / ``fp16``
    #: (``tanet_ped.int8.onnx`` ..., written by ``export.py export.quantize=...``).
    variant_lidar: str = "fp32"
    #: Precision of the camera model (``yolo_person.onnx`` / ``yolo_person.int8.onnx`` ...).
    variant_camera: str = "fp32"

    def __post_init__(self) -> None:
        _check_range(f"{self.KEY}.intra_op_threads", self.intra_op_threads, 0)
        _check_range(f"{self.KEY}.inter_op_threads", self.inter_op_threads, 0)
        _check_range(f"{self.KEY}.camera_intra_op_threads", self.camera_intra_op_threads, 0)
        _check_choice(f"{self.KEY}.variant_lidar", self.variant_lidar, MODEL_VARIANTS)
        _check_choice(f"{self.KEY}.variant_camera", self.variant_camera, MODEL_VARIANTS)
        if not self.providers:
            _fail(f"{self.KEY}.providers", list(self.providers), "needs at least one execution provider")


@dataclass
class FusionConfig:
    """Late fusion of TANet-ped (LiDAR) boxes with camera boxes lifted to 3D."""

    KEY: ClassVar[str] = "runtime.fusion"

    #: Rule (a): two camera boxes whose intersection is more than this fraction of either's volume are one
    #: person lifted twice (the smaller is dropped).
    thresh_vol: float = 0.25
    #: Rules (b), (c): BEV centre distance (m) below which two boxes are the same person.
    r_dist: float = 0.40
    #: Half-open range ``[min, max)`` of horizontal distance (m) in which LiDAR detections are trusted.
    lidar_range: List[float] = field(default_factory=lambda: [3.0, 10.0])
    #: Rule (c): LiDAR boxes need a score strictly above this.
    thresh_lidar: float = 0.5
    #: Switches of the four rules of ``runtime.fusion.fuse`` (thesis Algorithm 1): drop the smaller of two
    #: overlapping camera boxes (``thresh_vol``), drop the lower-scored of two camera boxes closer than
    #: ``r_dist``, keep LiDAR boxes only inside ``lidar_range``, drop camera boxes within ``r_dist`` of a
    #: kept LiDAR box.
    enable_duplicates: bool = True
    enable_collisions: bool = True
    enable_lidar_range: bool = True
    enable_camera_suppression: bool = True

    def __post_init__(self) -> None:
        k = self.KEY
        _check_range(f"{k}.thresh_vol", self.thresh_vol, 0.0, 1.0)
        _check_range(f"{k}.r_dist", self.r_dist, 0.0)
        _check_len(f"{k}.lidar_range", self.lidar_range, 2)
        if not 0.0 <= self.lidar_range[0] < self.lidar_range[1]:
            _fail(f"{k}.lidar_range", list(self.lidar_range), "expected 0 <= min < max")
        _check_range(f"{k}.thresh_lidar", self.thresh_lidar, 0.0, 1.0)


@dataclass
class ConversionConfig:
    """Lifting a 2D person box to a 3D box with the depth image (depth histogram inside the box)."""

    KEY: ClassVar[str] = "runtime.conversion"

    #: Bins of the depth histogram over ``[depth_min, depth_max]`` (m).
    bins: int = 100
    depth_min: float = 0.0
    depth_max: float = 5.0
    #: Added to the histogram-peak depth to reach the person's centre (m).
    l_offset: float = 0.2
    #: Fixed height (m) of a lifted box.
    h_fix: float = 1.8
    #: Fixed length and width (m) of a lifted box.
    l_fix: float = 0.4
    #: Camera boxes whose estimated distance exceeds this (m) are discarded.
    range_max: float = 5.0
    #: The u-depth and v-depth estimates are averaged when they differ by at most this (m), else the closer wins.
    depth_tolerance: float = 0.3
    #: Put the lifted box's bottom on the floor (z = -lidar_height) instead of centring it on the back-projected
    #: 2D box centre.
    floor_snap: bool = False
    #: Histogram the horizontal distance from the camera (m) instead of the raw z-depth (corrects the tilt).
    horizontal_depth: bool = True
    #: A histogram cell (fraction of its row / column within +-1 depth bin) at or above this is a Hough pixel.
    hist_threshold: float = 0.1
    #: Hough lines shorter than this fraction of the box height (v-depth) / width (u-depth) are ignored.
    min_line_frac: float = 0.3
    #: Largest gap inside one Hough line, as a fraction of the box height / width.
    max_gap_frac: float = 0.1
    #: Hough lines whose histogram mass (fraction of the box's pixels on the line) is below this are ignored.
    min_line_score: float = 0.1
    #: Hough lines whose depth changes by more than this per metre of extent are ignored (floor, oblique walls).
    max_line_slope: float = 0.5
    #: Side (px, odd) of the median window of the ``naive`` centre-pixel depth estimator.
    naive_window: int = 5

    def __post_init__(self) -> None:
        k = self.KEY
        _check_range(f"{k}.bins", self.bins, 1)
        if not 0.0 <= self.depth_min < self.depth_max:
            _fail(f"{k}.depth_max", self.depth_max, f"expected 0 <= depth_min ({self.depth_min}) < depth_max")
        for n in ("h_fix", "l_fix", "range_max", "min_line_frac", "max_line_slope"):
            _check_range(f"{k}.{n}", getattr(self, n), 0.0, lo_open=True)
        for n in ("depth_tolerance", "max_gap_frac"):
            _check_range(f"{k}.{n}", getattr(self, n), 0.0)
        for n in ("hist_threshold", "min_line_score"):
            _check_range(f"{k}.{n}", getattr(self, n), 0.0, 1.0)
        if self.naive_window < 1 or self.naive_window % 2 == 0:
            _fail(f"{k}.naive_window", self.naive_window, "expected an odd number of pixels >= 1")


@dataclass
class TrackerClassConfig:
    """Per-class overrides of :class:`TrackerConfig` (``runtime.tracker.per_class.<class>``).

    A field left at ``None`` takes the value of the ``runtime.tracker`` field of the same name; the merged
    setting of each class is checked like :class:`TrackerConfig` itself.
    """

    KEY: ClassVar[str] = "runtime.tracker.per_class"

    n_init: Optional[int] = None
    n_term: Optional[int] = None
    iou_threshold: Optional[float] = None
    metric: Optional[str] = None
    matcher: Optional[str] = None
    mode: Optional[str] = None
    kalman: Optional[str] = None
    orientation_flip: Optional[str] = None
    dt_nominal: Optional[float] = None


def _check_tracker(k: str, t: Any) -> None:
    """Semantic checks of one (merged) tracker setting ``t`` (a TrackerConfig or a per-class merge)."""
    _check_range(f"{k}.n_init", t.n_init, 1)
    _check_range(f"{k}.n_term", t.n_term, 1)
    _check_choice(f"{k}.metric", t.metric, TRACKER_METRICS)
    _check_choice(f"{k}.matcher", t.matcher, TRACKER_MATCHERS)
    _check_choice(f"{k}.mode", t.mode, TRACKER_MODES)
    _check_choice(f"{k}.kalman", t.kalman, TRACKER_KALMAN_PRESETS)
    _check_choice(f"{k}.orientation_flip", t.orientation_flip, TRACKER_ORIENTATION_FLIPS)
    _check_range(f"{k}.dt_nominal", t.dt_nominal, 0.0, lo_open=True)
    if t.metric.endswith(("_2d", "_3d")) and t.metric[-2:] != t.mode:
        _fail(f"{k}.metric", t.metric, f"does not match mode={t.mode!r}")
    if t.metric.startswith(("iou", "giou")):
        _check_range(f"{k}.iou_threshold", t.iou_threshold, -1.0 if t.metric.startswith("giou") else 0.0, 1.0)
    else:
        _check_range(f"{k}.iou_threshold", t.iou_threshold, 0.0, lo_open=True)


@dataclass
class TrackerConfig:
    """AB3DMOT tracker (constant-velocity Kalman filter + data association), ``runtime.tracker.Tracker``.

    The defaults are the thesis setting (section 5.5): Hungarian matching on 3D IoU >= 0.25, ``n_init`` 3,
    ``n_term`` 3, AB3DMOT's Kalman noise. ``runtime.tracker.TrackerParams`` mirrors these fields (without
    defaults); see docs/tracker.md for the presets.
    """

    KEY: ClassVar[str] = "runtime.tracker"

    #: Matched frames (hits, the birth detection included) before a track is reported (AB3DMOT ``min_hits``);
    #: during the first ``n_init`` frames of a run every track is reported.
    n_init: int = 3
    #: Consecutive missed frames after which a track is deleted (AB3DMOT ``max_age``).
    n_term: int = 3
    #: Association gate on ``metric``: a match needs IoU / GIoU >= this, or a centre distance <= this (m).
    iou_threshold: float = 0.25
    metric: str = "iou_3d"
    matcher: str = "hungarian"
    #: ``3d``: boxes tracked in 3D (state x, y, z, yaw, l, w, h + 3D velocity); ``2d``: on the ground plane
    #: (state x, y, yaw, l, w + planar velocity; z and h are running means of the matched detections).
    mode: str = "3d"
    #: Kalman noise preset (``runtime.kalman.NOISE_PRESETS``), given per frame of ``dt_nominal`` seconds.
    kalman: str = "ab3dmot"
    #: Orientation correction when a matched detection's yaw is more than 90 deg off the prediction:
    #: ``detection`` turns the detection by pi (the track keeps its heading); ``track`` turns the track's
    #: predicted yaw by pi (AB3DMOT's code). Positions, velocities and matches are identical either way.
    orientation_flip: str = "detection"
    #: Frame period (s) the per-frame Kalman noise refers to (10 Hz LiDAR); the filter itself uses the real
    #: time between steps.
    dt_nominal: float = 0.1
    #: Per-class overrides, e.g. ``{Pedestrian: {n_term: 5}}``; classes not listed use the fields above.
    per_class: Dict[str, TrackerClassConfig] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_tracker(self.KEY, self)
        for name, over in self.per_class.items():
            values = over if isinstance(over, dict) else {f: getattr(over, f) for f in _TRACKER_CLASS_FIELDS}
            unknown = sorted(set(values) - set(_TRACKER_CLASS_FIELDS))
            if unknown:
                _fail(f"{self.KEY}.per_class.{name}.{unknown[0]}", values[unknown[0]], "unknown key")
            merged = {f: getattr(self, f) if values.get(f) is None else values[f] for f in _TRACKER_CLASS_FIELDS}
            _check_tracker(f"{self.KEY}.per_class.{name}", SimpleNamespace(**merged))


_TRACKER_CLASS_FIELDS = ("n_init", "n_term", "iou_threshold", "metric", "matcher", "mode", "kalman",
                         "orientation_flip", "dt_nominal")


@dataclass
class PipelineConfig:
    """``runtime.pipeline.Pipeline``: which branches run and how (see docs/pipeline.md)."""

    KEY: ClassVar[str] = "runtime.pipeline"

    #: Run the LiDAR detector (TANet-ped); ``false``: camera-only.
    enable_lidar: bool = True
    #: Run the camera detector (YOLO) and the 2D-to-3D conversion; ``false``: LiDAR-only.
    enable_camera: bool = True
    #: Run the two detectors concurrently on a 2-thread pool (onnxruntime releases the GIL).
    parallel: bool = True
    #: Steps kept for the per-module latency statistics.
    latency_window: int = 1000
    #: Depth estimator of the 2D-to-3D conversion: ``uv_hough`` (thesis) or ``naive`` (centre-pixel median).
    depth_method: str = "uv_hough"
    #: ``sync``: the camera branch runs inside each step (deterministic; eval.py); ``async``: on its own worker
    #: thread with a bounded queue, never waited for by the LiDAR branch (real time on the robot).
    camera_mode: str = "sync"
    #: async: the oldest camera result (s, sweep time minus image time) a sweep still fuses; default one sweep.
    camera_max_age: float = 0.1
    #: ``all``: every camera with an image and a depth image, each camera cycle; ``round_robin``:
    #: ``cameras_per_sweep`` cameras per sweep, in turn.
    camera_policy: str = "all"
    #: round_robin: cameras run per sweep.
    cameras_per_sweep: int = 1
    #: async: camera jobs waiting for the worker; a new one replaces the oldest when full (counted as dropped).
    camera_queue_size: int = 1
    #: A sweep that fuses no camera result (no images, every camera skipped, async with none fresh) is fused as
    #: the LiDAR-only pipeline (the lower bound of ``fusion.lidar_range`` taken as 0: no camera saw the near range).
    camera_gap_lidar_only: bool = True

    def __post_init__(self) -> None:
        _check_range(f"{self.KEY}.latency_window", self.latency_window, 1)
        _check_choice(f"{self.KEY}.depth_method", self.depth_method, ("uv_hough", "naive"))
        _check_choice(f"{self.KEY}.camera_mode", self.camera_mode, ("sync", "async"))
        _check_range(f"{self.KEY}.camera_max_age", self.camera_max_age, 0.0)
        _check_choice(f"{self.KEY}.camera_policy", self.camera_policy, ("all", "round_robin"))
        _check_range(f"{self.KEY}.cameras_per_sweep", self.cameras_per_sweep, 1)
        _check_range(f"{self.KEY}.camera_queue_size", self.camera_queue_size, 1)


@dataclass
class RuntimeConfig:
    """The torch-free robot pipeline (what ``export.py`` writes next to the ONNX models)."""

    KEY: ClassVar[str] = "runtime"

    onnx: OnnxConfig = field(default_factory=OnnxConfig)
    #: TANet-ped boxes below this score are dropped by the runtime before fusion.
    lidar_score_threshold: float = 0.5
    #: YOLO person boxes below this confidence are dropped by the runtime before the 2D-to-3D conversion.
    camera_score_threshold: float = 0.25
    fusion: FusionConfig = field(default_factory=FusionConfig)
    conversion: ConversionConfig = field(default_factory=ConversionConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)

    def __post_init__(self) -> None:
        _check_range(f"{self.KEY}.lidar_score_threshold", self.lidar_score_threshold, 0.0, 1.0)
        _check_range(f"{self.KEY}.camera_score_threshold", self.camera_score_threshold, 0.0, 1.0)


# ------------------------------------------------------------------------------------------------ export


@dataclass
class Int8Config:
    """``export.int8``: the static INT8 quantisation of ``export.quantize=int8`` (deploy/quantize.py)."""

    KEY: ClassVar[str] = "export.int8"

    #: Activation range calibrator: ``minmax``, ``entropy`` or ``percentile`` (ONNX Runtime's).
    calibration: str = "minmax"
    #: Val LiDAR sweeps (TANet-ped) and val camera images (YOLO) the activations are calibrated on.
    calibration_frames: int = 64
    #: Operator types quantised; the others (attention products, activations, resizes, transposed convs) stay
    #: FP32. Conv only: with ConvTranspose / MatMul / Gemm in INT8 as well the narrow TANet-ped ran slower still.
    op_types: List[str] = field(default_factory=lambda: ["Conv"])
    #: Per-output-channel weight scales (else one per tensor).
    per_channel: bool = True
    #: TANet-ped nodes kept FP32 (node-name prefixes): the pillar feature net, whose inputs mix +-10 m coordinates
    #: with centimetre offsets in one tensor (one INT8 scale cannot hold both).
    tanet_fp32_nodes: List[str] = field(default_factory=lambda: ["/model/pillar_net/"])
    #: YOLO nodes kept FP32 (node-name prefixes).
    yolo_fp32_nodes: List[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        _check_choice(f"{self.KEY}.calibration", self.calibration, ("minmax", "entropy", "percentile"))
        _check_range(f"{self.KEY}.calibration_frames", self.calibration_frames, 1)
        if not self.op_types:
            _fail(f"{self.KEY}.op_types", list(self.op_types), "needs at least one operator type")


@dataclass
class ExportConfig:
    """``export.py``: checkpoints -> ONNX models + ``runtime.json`` + a parity report (see deploy/)."""

    KEY: ClassVar[str] = "export"

    #: TANet-ped checkpoint to export; empty: the newest ``${work_dir}/train/tanet_ped/*/last.pt``.
    tanet_ckpt: str = ""
    #: YOLO person checkpoint; empty: the newest ``last.pt`` under ``${work_dir}/train/yolo_person*/``.
    yolo_ckpt: str = ""
    #: Folder of ``tanet_ped.onnx``, ``yolo_person.onnx``, ``runtime.json`` and ``export_report.json``.
    out_dir: str = "${work_dir}/export"
    #: ONNX opset of the exported graphs (pinned: the runtime is tested against it).
    opset: int = 18
    #: The export fails when ONNX Runtime and PyTorch differ by more than this (raw outputs, decoded scores and
    #: boxes; absolute below magnitude 1, else relative to the value, a box's largest coordinate, a raw output's
    #: largest value: deploy/parity.py).
    parity_tolerance: float = 1.0e-3
    #: LiDAR sweeps / camera frames of the parity check, simulated in memory from the first sequence of the
    #: simulator's ``val`` split (the checkpoint's ``dataset.sim`` overrides applied); 0 skips the check.
    parity_samples: int = 3
    #: Reduced-precision variants written beside the FP32 files: ``none``, ``int8``, ``fp16`` or ``int8+fp16``
    #: (``tanet_ped.int8.onnx`` ...; ``quantize_report.json`` compares their accuracy and speed with FP32).
    quantize: str = "none"
    #: Val frames of that report (LiDAR sweeps and camera images, evenly spread); 0: the whole val split.
    accuracy_frames: int = 0
    int8: Int8Config = field(default_factory=Int8Config)

    def __post_init__(self) -> None:
        k = self.KEY
        parts = [p.strip() for p in str(self.quantize).lower().replace(",", "+").split("+")]
        if parts != ["none"] and not all(p in MODEL_VARIANTS[1:] for p in parts):
            _fail(f"{k}.quantize", self.quantize, f"expected none, or a '+' list of {list(MODEL_VARIANTS[1:])}")
        _check_range(f"{k}.accuracy_frames", self.accuracy_frames, 0)
        _check_range(f"{k}.opset", self.opset, 18, 18)
        _check_range(f"{k}.parity_tolerance", self.parity_tolerance, 0.0, lo_open=True)
        _check_range(f"{k}.parity_samples", self.parity_samples, 0)


# -------------------------------------------------------------------------------------------------- eval


@dataclass
class EvalConfig:
    """``eval.py``: the exported pipeline run frame by frame over ``split``, metrics, ablation, report
    (library code: :mod:`evaluation.run_eval`)."""

    KEY: ClassVar[str] = "eval"

    #: Folder of ``runtime.json``, ``tanet_ped.onnx`` and (optional) ``yolo_person.onnx`` (``export.py``'s output).
    export_dir: str = "${work_dir}/export"
    #: A robot-format sequence folder, or a folder of them, evaluated instead of the dataset's ``split``; empty:
    #: the dataset's split (``kind: sim``: the simulator's split, ``kind: robot``: ``<dataset.root>/<split>``).
    data_dir: str = ""
    #: Names of the sequences to evaluate; empty: all of them.
    sequences: List[str] = field(default_factory=list)
    #: LiDAR frames per sequence (the first ones); 0: all.
    max_frames: int = 0
    #: Camera-based rows (RGB-D, fused, 2D AP) are evaluated on the frames with camera images (the simulator
    #: renders them every k-th sweep); ``k > 0`` also keeps only every k-th frame's images. Frames without
    #: images are LiDAR-only input.
    camera_every: int = 0
    #: On frames without camera input, fuse like the LiDAR-only pipeline (lower bound of
    #: ``runtime.fusion.lidar_range`` taken as 0); false: the runtime's range on every frame.
    camera_gap_lidar_only: bool = True
    #: Score threshold of the detectors themselves during evaluation (lowered so AP3D / COCO AP see the whole
    #: ranking; the pipeline still drops boxes below ``runtime.*_score_threshold``); negative: the exported ones.
    ap_score_floor: float = 0.05
    #: onnxruntime intra-op threads of both detectors; 0: as in ``runtime.json``.
    onnx_threads: int = 0
    #: Model precision evaluated, ``fp32`` / ``int8`` / ``fp16`` for both detectors; empty: ``runtime.onnx.variant_*``
    #: of the export's ``runtime.json``.
    variant: str = ""
    #: Also evaluate the ablation rows (modalities, tracker n_term x mode, fusion rules off) from the cached
    #: detector outputs.
    ablation: bool = True
    #: Write the PNG figures.
    figures: bool = True
    #: Output folder: ``metrics.json``, ``report.md``, ``*.png``.
    out_dir: str = "${work_dir}/eval/${split}"

    def __post_init__(self) -> None:
        k = self.KEY
        _check_range(f"{k}.max_frames", self.max_frames, 0)
        _check_range(f"{k}.camera_every", self.camera_every, 0)
        _check_range(f"{k}.ap_score_floor", self.ap_score_floor, hi=1.0)
        _check_range(f"{k}.onnx_threads", self.onnx_threads, 0)
        if self.variant:
            _check_choice(f"{k}.variant", self.variant, MODEL_VARIANTS)


# -------------------------------------------------------------------------------------------------- root


@dataclass
class Config:
    """The root. Scalars are valued in ``configs/config.yaml``; the groups come from the defaults list."""

    #: Seed of the training RNGs (torch, numpy, python); the dataset splits have their own seeds.
    seed: int = MISSING
    split: Split = MISSING
    #: Root of all run outputs (Hydra run directories, checkpoints, exports, reports).
    work_dir: str = MISSING
    #: Root of the downloaded / generated / cached data.
    data_root: str = MISSING
    dataset: DatasetConfig = MISSING
    detector: DetectorConfig = MISSING
    trainer: TrainerConfig = MISSING
    runtime: RuntimeConfig = MISSING
    #: ``export.py`` settings (not a group: always present).
    export: ExportConfig = field(default_factory=ExportConfig)
    #: ``eval.py`` settings (not a group: always present).
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.dataset, DatasetConfig):  # built by hand, groups left MISSING
            return
        lidar_height = getattr(self.detector, "lidar_height", None)
        if self.dataset.kind == DatasetKind.kitti_agv and lidar_height is not None:
            expected = KITTI_LIDAR_HEIGHT - lidar_height
            if not math.isclose(self.dataset.kitti.height_shift, expected, abs_tol=1e-6):
                _fail("dataset.kitti.height_shift", self.dataset.kitti.height_shift,
                      f"KITTI data shifted by this would not put the floor at detector.lidar_height={lidar_height:g}"
                      f" below the sensor; expected {KITTI_LIDAR_HEIGHT:g} - {lidar_height:g} = {expected:g}")


# ---------------------------------------------------------------------------------------------- registry

#: ConfigStore entries: (group, name, node). Option YAMLs extend them with ``- /schema/<group>/<name>@_here_``.
_SCHEMAS = (
    (None, "base_config", Config),
    ("schema/dataset", "base", DatasetConfig),
    ("schema/detector", "tanet_ped", TANetPedConfig),
    ("schema/detector", "yolo_person", YoloPersonConfig),
    ("schema/trainer", "base", TrainerConfig),
    ("schema/runtime", "base", RuntimeConfig),
)


def register_configs(cs: Any = None) -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent: storing again overwrites the same entries).

    Call it once before ``@hydra.main`` runs (``if __name__ == "__main__": register_configs(); main()``) or
    use :func:`configs.compose_config`, which calls it.
    """
    if cs is None:
        from hydra.core.config_store import ConfigStore

        cs = ConfigStore.instance()
    for group, name, node in _SCHEMAS:
        cs.store(group=group, name=name, node=node)
