"""The ``runtime`` section's schema: the one home of every runtime parameter's default, documentation and checks.

The robot's runtime reads these dataclasses (no Hydra, no OmegaConf: stdlib only) and so does training's Hydra
configuration, which re-exports them from :mod:`configs.schema.runtime`. ``export.py`` writes the resolved section
as ``runtime.json``; :func:`load_runtime_config` reads one back through the same schema.
"""

import dataclasses
import json
import logging
import typing
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar, Dict, List, Mapping, Optional

from .schema_checks import check_choice, check_len, check_range, fail

__all__ = ["OnnxConfig", "FusionConfig", "ConversionConfig", "TrackerClassConfig", "TrackerConfig", "PipelineConfig", "RuntimeConfig", "TRACKER_METRICS", "TRACKER_MATCHERS", "TRACKER_MODES", "TRACKER_KALMAN_PRESETS", "TRACKER_ORIENTATION_FLIPS", "MODEL_VARIANTS",
           "RuntimeConfigError", "runtime_config_from_dict", "runtime_config_dict", "load_runtime_config"]

#: Allowed values of the string-typed choice fields (checked in ``__post_init__``).
TRACKER_METRICS = ("iou_2d", "iou_3d", "giou_2d", "giou_3d", "dist_2d", "dist_3d", "mahalanobis_2d", "mahalanobis_3d")
TRACKER_MATCHERS = ("hungarian", "greedy")
TRACKER_MODES = ("2d", "3d")
#: Names of ``runtime.kalman.NOISE_PRESETS`` (a test keeps the two in step).
TRACKER_KALMAN_PRESETS = ("ab3dmot", "ab3dmot_r10")
TRACKER_ORIENTATION_FLIPS = ("detection", "track")
#: ``runtime.onnx_meta.VARIANTS``: model precisions an export can hold (a test keeps the two in step).
MODEL_VARIANTS = ("fp32", "int8", "fp16")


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
        check_range(f"{self.KEY}.intra_op_threads", self.intra_op_threads, 0)
        check_range(f"{self.KEY}.inter_op_threads", self.inter_op_threads, 0)
        check_range(f"{self.KEY}.camera_intra_op_threads", self.camera_intra_op_threads, 0)
        check_choice(f"{self.KEY}.variant_lidar", self.variant_lidar, MODEL_VARIANTS)
        check_choice(f"{self.KEY}.variant_camera", self.variant_camera, MODEL_VARIANTS)
        if not self.providers:
            fail(f"{self.KEY}.providers", list(self.providers), "needs at least one execution provider")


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
        check_range(f"{k}.thresh_vol", self.thresh_vol, 0.0, 1.0)
        check_range(f"{k}.r_dist", self.r_dist, 0.0)
        check_len(f"{k}.lidar_range", self.lidar_range, 2)
        if not 0.0 <= self.lidar_range[0] < self.lidar_range[1]:
            fail(f"{k}.lidar_range", list(self.lidar_range), "expected 0 <= min < max")
        check_range(f"{k}.thresh_lidar", self.thresh_lidar, 0.0, 1.0)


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
        check_range(f"{k}.bins", self.bins, 1)
        if not 0.0 <= self.depth_min < self.depth_max:
            fail(f"{k}.depth_max", self.depth_max, f"expected 0 <= depth_min ({self.depth_min}) < depth_max")
        for n in ("h_fix", "l_fix", "range_max", "min_line_frac", "max_line_slope"):
            check_range(f"{k}.{n}", getattr(self, n), 0.0, lo_open=True)
        for n in ("depth_tolerance", "max_gap_frac"):
            check_range(f"{k}.{n}", getattr(self, n), 0.0)
        for n in ("hist_threshold", "min_line_score"):
            check_range(f"{k}.{n}", getattr(self, n), 0.0, 1.0)
        if self.naive_window < 1 or self.naive_window % 2 == 0:
            fail(f"{k}.naive_window", self.naive_window, "expected an odd number of pixels >= 1")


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
    confirm_score: Optional[float] = None
    two_stage_score: Optional[float] = None
    birth_score: Optional[float] = None
    lost_max_age_s: Optional[float] = None
    lost_gate_m: Optional[float] = None
    lost_gate_speed: Optional[float] = None
    noise_p0: Optional[List[float]] = None
    noise_q: Optional[List[float]] = None
    noise_r: Optional[List[float]] = None
    max_age_s: Optional[float] = None
    reset_gap_s: Optional[float] = None
    fallback_dist_m: Optional[float] = None
    birth_min_dist_m: Optional[float] = None


def _check_tracker(k: str, t: Any) -> None:
    """Semantic checks of one (merged) tracker setting ``t`` (a TrackerConfig or a per-class merge)."""
    check_range(f"{k}.n_init", t.n_init, 1)
    check_range(f"{k}.n_term", t.n_term, 1)
    check_choice(f"{k}.metric", t.metric, TRACKER_METRICS)
    check_choice(f"{k}.matcher", t.matcher, TRACKER_MATCHERS)
    check_choice(f"{k}.mode", t.mode, TRACKER_MODES)
    check_choice(f"{k}.kalman", t.kalman, TRACKER_KALMAN_PRESETS)
    check_choice(f"{k}.orientation_flip", t.orientation_flip, TRACKER_ORIENTATION_FLIPS)
    check_range(f"{k}.dt_nominal", t.dt_nominal, 0.0, lo_open=True)
    if t.metric.endswith(("_2d", "_3d")) and t.metric[-2:] != t.mode:
        fail(f"{k}.metric", t.metric, f"does not match mode={t.mode!r}")
    if t.metric.startswith(("iou", "giou")):
        check_range(f"{k}.iou_threshold", t.iou_threshold, -1.0 if t.metric.startswith("giou") else 0.0, 1.0)
    else:
        check_range(f"{k}.iou_threshold", t.iou_threshold, 0.0, lo_open=True)
    for n in ("lost_max_age_s", "lost_gate_m", "lost_gate_speed", "reset_gap_s", "fallback_dist_m",
              "birth_min_dist_m"):
        check_range(f"{k}.{n}", getattr(t, n), 0.0)
    if t.max_age_s is not None:
        check_range(f"{k}.max_age_s", t.max_age_s, 0.0, lo_open=True)
    for n, size in (("noise_p0", 10), ("noise_q", 10), ("noise_r", 7)):
        v = getattr(t, n)
        if v is not None and len(v) not in (size, size * size):
            fail(f"{k}.{n}", list(v), f"expected {size} values (a diagonal) or {size * size} (a row-major matrix)")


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
    #: Score-aware confirmation: a track matched with a detection scoring >= this is reported at once, whatever
    #: its hit count; ``null``: confirmed after ``n_init`` hits only.
    confirm_score: Optional[float] = None
    #: Two-stage association (ByteTrack): detections scoring >= this are matched first, the others then with the
    #: tracks still unmatched (same metric and gate); ``null``: one association of all detections.
    two_stage_score: Optional[float] = None
    #: Only unmatched detections scoring >= this start a track; ``null``: every unmatched detection does.
    birth_score: Optional[float] = None
    #: Lost-track pool: seconds a track that missed ``n_term`` steps keeps predicting (not reported) and can be
    #: recovered, with its id, by a detection near its prediction; 0 deletes it at once (AB3DMOT).
    lost_max_age_s: float = 0.0
    #: BEV centre-distance gate (m) of recovering a lost track, growing by ``lost_gate_speed`` (m/s) with the time
    #: since its last match.
    lost_gate_m: float = 1.0
    lost_gate_speed: float = 1.0
    #: Kalman noise replacing the ``kalman`` preset's P0 / Q / R, in its per-frame units (velocities in m per frame
    #: of ``dt_nominal``; state order x, y, z, yaw, l, w, h, vx, vy, vz, measurement x, y, z, yaw, l, w, h): a
    #: diagonal (10 / 10 / 7 values) or a row-major matrix (100 / 100 / 49); ``null`` keeps the preset's.
    #: ``python -m evaluation.fit_tracker_noise`` fits them from labelled tracks.
    noise_p0: Optional[List[float]] = None
    noise_q: Optional[List[float]] = None
    noise_r: Optional[List[float]] = None
    #: Ageing in time: a track unmatched for longer than this (s) counts as having missed ``n_term`` sweeps (not
    #: reported; deleted, or moved to the lost pool) however few sweeps came, so a sensor gap cannot leave a stale
    #: track reported; ``null``: ``n_term * dt_nominal`` (0.3 s for the presets; with sweeps at ``dt_nominal``
    #: the sweep rule and the time rule agree exactly).
    max_age_s: Optional[float] = None
    #: A gap between two sweeps longer than this (s) drops every track (ids continue), with a warning, and the
    #: tracker starts over (its first ``n_init`` sweeps report every track, as AB3DMOT's start); 0: never.
    reset_gap_s: float = 2.0
    #: Centre-distance fallback: after the main association, the detections and the active tracks it left
    #: unmatched are matched by BEV centre distance within this gate (m; Hungarian). A person's box changes shape
    #: and heading between sweeps (gait, yaw noise), so its IoU with the prediction can miss the gate while its
    #: centre is where the track expects it; 0: off.
    fallback_dist_m: float = 0.0
    #: Birth suppression: an unmatched detection whose BEV centre is within this distance (m) of an active
    #: track's does not start a track (it is a second box of a person already tracked); 0: off.
    birth_min_dist_m: float = 0.0
    #: Per-class overrides, e.g. ``{Pedestrian: {n_term: 5}}``; classes not listed use the fields above.
    per_class: Dict[str, TrackerClassConfig] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_tracker(self.KEY, self)
        for name, over in self.per_class.items():
            values = over if isinstance(over, dict) else {f: getattr(over, f) for f in _TRACKER_CLASS_FIELDS}
            unknown = sorted(set(values) - set(_TRACKER_CLASS_FIELDS))
            if unknown:
                fail(f"{self.KEY}.per_class.{name}.{unknown[0]}", values[unknown[0]], "unknown key")
            merged = {f: getattr(self, f) if values.get(f) is None else values[f] for f in _TRACKER_CLASS_FIELDS}
            _check_tracker(f"{self.KEY}.per_class.{name}", SimpleNamespace(**merged))


_TRACKER_CLASS_FIELDS = ("n_init", "n_term", "iou_threshold", "metric", "matcher", "mode", "kalman",
                         "orientation_flip", "dt_nominal", "confirm_score", "two_stage_score", "birth_score",
                         "lost_max_age_s", "lost_gate_m", "lost_gate_speed", "noise_p0", "noise_q", "noise_r",
                         "max_age_s", "reset_gap_s", "fallback_dist_m", "birth_min_dist_m")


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
    #: Metres per unit of the depth images (RealSense's default 0.001: uint16 millimetres; 0.0001 for its
    #: 0.1 mm setting; 1.0 for float metres). Images are converted to millimetres before the conversion.
    depth_scale: float = 0.001
    #: A camera whose depth frame has its median valid depth (m, after ``depth_scale``) outside this range is
    #: skipped this frame (counted ``implausible_depth``, a warning naming the camera and the likely unit): the
    #: D455 measures 0.4-6 m well, a room rarely gives a median outside 0.2-15 m.
    depth_plausible_m: List[float] = field(default_factory=lambda: [0.2, 15.0])
    #: Clouds with more points than this (merged or accumulated clouds) are subsampled uniformly to it (counted
    #: ``too_many_points``, warned); an OS1-64 sweep has at most 131,072 points (2048 x 64 mode).
    max_points: int = 300000
    #: The cloud's intensity column is divided by this, so the detector sees 0..1 (its training unit: KITTI's
    #: reflectance, the simulator's): 1.0 for drivers that give 0..1, 255 for Ouster's 8-bit reflectivity,
    #: 65535 for its 16-bit mode. A sweep whose 99th-percentile intensity is still above 1.5 is counted
    #: ``intensity_out_of_range`` and warned (the likely scale is named) and its intensity clipped to 0..1.
    intensity_scale: float = 1.0

    def __post_init__(self) -> None:
        check_range(f"{self.KEY}.latency_window", self.latency_window, 1)
        check_range(f"{self.KEY}.depth_scale", self.depth_scale, 0.0, lo_open=True)
        check_len(f"{self.KEY}.depth_plausible_m", self.depth_plausible_m, 2)
        if not 0.0 <= self.depth_plausible_m[0] < self.depth_plausible_m[1]:
            fail(f"{self.KEY}.depth_plausible_m", list(self.depth_plausible_m), "expected 0 <= min < max (m)")
        check_range(f"{self.KEY}.max_points", self.max_points, 1)
        check_range(f"{self.KEY}.intensity_scale", self.intensity_scale, 0.0, lo_open=True)
        check_choice(f"{self.KEY}.depth_method", self.depth_method, ("uv_hough", "naive"))
        check_choice(f"{self.KEY}.camera_mode", self.camera_mode, ("sync", "async"))
        check_range(f"{self.KEY}.camera_max_age", self.camera_max_age, 0.0)
        check_choice(f"{self.KEY}.camera_policy", self.camera_policy, ("all", "round_robin"))
        check_range(f"{self.KEY}.cameras_per_sweep", self.cameras_per_sweep, 1)
        check_range(f"{self.KEY}.camera_queue_size", self.camera_queue_size, 1)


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
        check_range(f"{self.KEY}.lidar_score_threshold", self.lidar_score_threshold, 0.0, 1.0)
        check_range(f"{self.KEY}.camera_score_threshold", self.camera_score_threshold, 0.0, 1.0)


# ------------------------------------------------------------------------------------------------ loading
_log = logging.getLogger(__name__)


class RuntimeConfigError(ValueError):
    """A ``runtime`` config (``runtime.json``) that does not fit the schema; the message names the file and the
    dotted key."""


def _convert(tp: Any, value: Any, key: str) -> Any:
    """``value`` checked against the annotation ``tp`` (JSON types; ints accepted for floats)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin is typing.Union:  # Optional[X]
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(inner, value, key)
    if dataclasses.is_dataclass(tp):
        return _from_dict(tp, value, key)
    if origin in (list, List):
        if not isinstance(value, (list, tuple)):
            fail(key, value, f"expected a list, got {type(value).__name__}")
        return [_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, Dict):
        if not isinstance(value, Mapping):
            fail(key, value, f"expected a mapping, got {type(value).__name__}")
        return {str(k): _convert(args[1], v, f"{key}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            fail(key, value, "expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(key, value, f"expected an integer, got {type(value).__name__}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(key, value, f"expected a number, got {type(value).__name__}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            fail(key, value, f"expected a string, got {type(value).__name__}")
        return value
    return value


def _from_dict(cls: Any, data: Any, key: str, missing: list[str] | None = None) -> Any:
    if not isinstance(data, Mapping):
        fail(key, data, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - set(names))
    if unknown:
        fail(f"{key}.{unknown[0]}", data[unknown[0]], f"unknown key (known: {names})")
    if missing is not None:
        missing.extend(f"{key}.{n}" for n in names if n not in data)
    values = {}
    for n in names:
        if n not in data:
            continue
        tp = hints[n]
        values[n] = (_from_dict(tp, data[n], f"{key}.{n}", missing) if dataclasses.is_dataclass(tp)
                     else _convert(tp, data[n], f"{key}.{n}"))
    return cls(**values)


def runtime_config_from_dict(data: Mapping[str, Any], source: str = "runtime config") -> RuntimeConfig:
    """The ``runtime`` section as a dict -> a validated :class:`RuntimeConfig`.

    Types and ranges are checked with the schema (the same checks as training's config); keys the dict lacks take
    the schema defaults (a ``runtime.json`` of an older version loads with the options added since then off),
    an unknown key is an error. Raises :class:`RuntimeConfigError` naming ``source`` and the dotted key.
    """
    missing: list[str] = []
    try:
        cfg = _from_dict(RuntimeConfig, data, RuntimeConfig.KEY, missing)
    except ValueError as e:
        raise RuntimeConfigError(f"{source}: {e}") from None
    if missing:
        _log.info("%s: %d key(s) not given, schema defaults used (an older export?): %s", source, len(missing),
                  ", ".join(missing[:12]) + (" ..." if len(missing) > 12 else ""))
    return cfg


def load_runtime_config(path: str | Path) -> RuntimeConfig:
    """Read and validate an export's ``runtime.json`` (see :func:`runtime_config_from_dict`)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise RuntimeConfigError(f"{p}: cannot be read ({e.strerror or e})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise RuntimeConfigError(f"{p}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}); "
                                 "truncated or corrupt? Run export.py again") from None
    return runtime_config_from_dict(data, str(p))


def runtime_config_dict(data: Mapping[str, Any], source: str = "runtime config") -> Dict[str, Any]:
    """:func:`runtime_config_from_dict` as a plain dict (every section and key present)."""
    return dataclasses.asdict(runtime_config_from_dict(data, source))
