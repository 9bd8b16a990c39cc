"""The robot's per-frame pipeline: detectors -> 2D-to-3D conversion -> fusion -> world frame -> tracker.

One :meth:`Pipeline.step` per LiDAR sweep (:class:`Frame`):

1. **LiDAR**: :func:`runtime.points.clean_points` (NaN / inf / zero returns dropped), then ``det3d(points)``
   -> boxes ``(M, 7)`` in the LiDAR frame; boxes scoring below ``lidar_score_threshold`` are dropped.
2. **Cameras**: ``det2d(images)`` on the cameras that have both an image and a depth image (all of them, or
   ``cameras_per_sweep`` of them in turn with ``camera_policy: round_robin``) -> ``(x1, y1, x2, y2)`` pixel
   boxes; boxes below ``camera_score_threshold`` are dropped; the rest become ``(u, v, w, h)`` and are lifted to
   3D LiDAR-frame boxes by :func:`runtime.conversion.convert_all_cameras` with the aligned depth images.
   ``camera_mode: sync``: in the same step, concurrently with 1 on a persistent 2-worker thread pool
   (``parallel``; ONNX Runtime releases the GIL). ``camera_mode: async``: on a
   :class:`runtime.camera_worker.CameraWorker` thread with a bounded queue; the LiDAR branch never waits: each
   sweep fuses the newest finished camera result not fused before and not older than ``camera_max_age`` (s,
   sensor time; 1 ms tolerance), moved from the images' pose to the sweep's pose. Older results are counted as
   late, replaced jobs as dropped (:meth:`Pipeline.camera_stats`).
3. **Fusion** (:func:`runtime.fusion.fuse`) in the LiDAR frame; the fused boxes are moved to the world frame
   with the frame's pose ``T_world_from_lidar``.
4. **Tracking** (:class:`runtime.tracker.Tracker`) of the world-frame boxes at the frame's timestamp.

Frames and units: points and detector boxes in the LiDAR frame (x forward, y left, z up, metres, boxes
``(x, y, z, l, w, h, yaw)`` with z at the box centre); ``Frame.pose`` is ``T_world_from_lidar`` (4 x 4 SE(3),
the same convention as the robot format's ``poses.txt`` and ``Sample.T_world_from_lidar``); tracks in the world
frame, velocities in m/s, timestamps in seconds, latencies in milliseconds.

Bad input never stops the pipeline: a missing or malformed point cloud skips the LiDAR branch, a missing image
or depth, an image of the wrong size or a depth image of the wrong size / dtype skips that camera (a warning
names it), a detector that raises skips its branch; every skip is counted in :attr:`Pipeline.skips`. A frame
whose timestamp goes backwards is ignored with a warning and the current tracks are returned. A pose that is
not rigid, or a non-finite timestamp, raises ``ValueError`` (the caller's bug, not a sensor dropout).

LiDAR-only mode (cameras disabled): the lower bound of ``fusion.lidar_range`` exists because the cameras cover
the near range; without cameras it is set to 0 so near people are not lost (the upper bound is kept). The same
holds for a single sweep without a camera result (``camera_gap_lidar_only``, default on): a sweep without images,
with every camera skipped, or (async) with no fresh result is fused as LiDAR-only.
"""
from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import Counter, deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .boxes import BOX_DIM, transform_boxes
from .calib import RigCalib, default_jackal_rig
from .config import PipelineConfig, load_runtime_config, runtime_config_dict
from .camera_worker import CameraJob, CameraResult, CameraWorker
from .conversion import (METHODS, STATUS_BAD_DEPTH, STATUS_MISSING_DEPTH, STATUS_OK, ConversionParams,
                         ConversionResult, convert_all_cameras)
from .fusion import FusionParams, FusionResult, fuse, lidar_only_fusion
from .ratelimit import RateLimitedLog
from .points import MISSING_INTENSITY, clean_points, with_intensity
from .tracker import TRACK_DTYPE, Tracker
from .transforms import check_rigid, invert_se3
from .voxelize import _fields_from_dict, _to_jsonable

__all__ = ["MODULES", "DEFAULT_PIPELINE", "Frame", "PipelineParams", "StepResult", "Pipeline", "format_latency"]

logger = logging.getLogger(__name__)

#: Modules timed by :meth:`Pipeline.latency` (``det3d`` / ``det2d``: the detector call and its score threshold;
#: ``total``: the whole step, input checks and point cleaning included).
MODULES = ("det3d", "det2d", "conversion", "fusion", "tracking", "total")
#: ``runtime.pipeline``'s defaults (``runtime.config.PipelineConfig``), which the validating loader fills in for
#: the keys a runtime config lacks.
DEFAULT_PIPELINE: dict[str, Any] = asdict(PipelineConfig())
#: ``runtime.pipeline.camera_mode`` / ``camera_policy`` choices.
CAMERA_MODES = ("sync", "async")
CAMERA_POLICIES = ("all", "round_robin")
#: Slack on ``camera_max_age`` (s): a result exactly one sweep old is still fresh despite float rounding.
AGE_TOLERANCE = 1e-3

Det3D = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Det2D = Callable[[list[np.ndarray]], list[tuple[np.ndarray, np.ndarray]]]


@dataclass
class Frame:
    """One synchronised sensor frame.

    Attributes:
        timestamp: LiDAR sweep time (s).
        points: ``(N, 4)`` ``x, y, z, intensity`` in the LiDAR frame (m), or ``None`` (no sweep); ``(N, 3)`` gets
            :data:`runtime.points.MISSING_INTENSITY` (counted ``no_intensity``), columns past the fourth are ignored.
        images: one ``(H, W, 3)`` uint8 **RGB** image per rig camera (rig order), entries ``None`` when missing;
            ``None``: no camera data at all.
        depths: one ``(H, W)`` uint16 depth image (mm, 0 = invalid) aligned to the colour image per camera,
            entries ``None`` when missing; ``None``: none at all.
        pose: ``T_world_from_lidar`` (4 x 4 SE(3)): LiDAR-frame points -> world frame; ``None``: the last pose
            given (counted ``pose_missing``), or identity when no frame ever had one (a static rig).
    """

    timestamp: float
    points: np.ndarray | None = None
    images: list[np.ndarray | None] | None = None
    depths: list[np.ndarray | None] | None = None
    pose: np.ndarray | None = None

    @classmethod
    def from_sample(cls, sample: Any) -> "Frame":
        """From a ``datasets.sample.Sample`` (duck-typed: ``timestamp``, ``points``, ``cameras[i].image`` /
        ``.depth_mm``, ``T_world_from_lidar``); a sample without camera frames (no camera, or none with an image
        or a depth image this sweep) gives ``images = depths = None``."""
        cams = list(getattr(sample, "cameras", []) or [])
        images = [c.image for c in cams]
        depths = [c.depth_mm for c in cams]
        if all(i is None for i in images) and all(d is None for d in depths):  # a sweep without camera frames
            images = depths = None
        return cls(timestamp=float(sample.timestamp), points=sample.points, images=images or None,
                   depths=depths or None, pose=sample.T_world_from_lidar)


@dataclass(frozen=True)
class PipelineParams:
    """``runtime.pipeline`` (no defaults here: their home is ``runtime.config.PipelineConfig``).

    Attributes:
        enable_lidar: run the LiDAR detector (``False``: camera-only).
        enable_camera: run the camera detector and the conversion (``False``: LiDAR-only).
        parallel: run the two detectors concurrently on a 2-thread pool (``False``: one after the other).
        latency_window: steps kept for :meth:`Pipeline.latency` (>= 1).
        depth_method: conversion depth estimator, ``uv_hough`` (thesis) or ``naive``.
        camera_mode: ``sync`` (cameras in the same step) or ``async`` (own worker thread, never waited for).
        camera_max_age: async: oldest camera result (s, sweep time minus image time) still fused.
        camera_policy: ``all`` (every camera with input, each camera cycle) or ``round_robin``
            (``cameras_per_sweep`` cameras per sweep, in turn).
        cameras_per_sweep: round_robin: cameras per sweep (>= 1).
        camera_queue_size: async: pending camera jobs kept (>= 1); a full queue drops the oldest.
        camera_gap_lidar_only: a sweep that fuses no camera result (no images, all cameras skipped, or async with
            no fresh result) is fused as the LiDAR-only pipeline (lower bound of ``fusion.lidar_range`` 0); one
            that fuses some cameras only (round robin) applies that lower bound only to the LiDAR boxes those
            cameras looked at (box centre inside one of their images).
        depth_scale: metres per depth-image unit (0.001: uint16 millimetres).
        depth_plausible_m: ``[min, max]`` (m) of a depth frame's median valid depth; outside: camera skipped.
        max_points: clouds with more points are subsampled uniformly to this many.
        intensity_scale: the intensity column is divided by this (255: Ouster 8-bit reflectivity) to give 0..1.
    """

    enable_lidar: bool
    enable_camera: bool
    parallel: bool
    latency_window: int
    depth_method: str
    camera_mode: str
    camera_max_age: float
    camera_policy: str
    cameras_per_sweep: int
    camera_queue_size: int
    camera_gap_lidar_only: bool
    depth_scale: float
    depth_plausible_m: tuple
    max_points: int
    intensity_scale: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth_plausible_m", tuple(float(v) for v in self.depth_plausible_m))
        lo, hi = self.depth_plausible_m if len(self.depth_plausible_m) == 2 else (1.0, 0.0)
        if not 0.0 <= lo < hi:
            raise ValueError(f"PipelineParams.depth_plausible_m must be [min, max] m with 0 <= min < max, got "
                             f"{list(self.depth_plausible_m)}")
        if not (isinstance(self.depth_scale, (int, float)) and math.isfinite(self.depth_scale)
                and self.depth_scale > 0):
            raise ValueError(f"PipelineParams.depth_scale must be a number > 0 (m per unit), got {self.depth_scale!r}")
        if not (isinstance(self.intensity_scale, (int, float)) and math.isfinite(self.intensity_scale)
                and self.intensity_scale > 0):
            raise ValueError(f"PipelineParams.intensity_scale must be a number > 0, got {self.intensity_scale!r}")
        for name in ("enable_lidar", "enable_camera", "parallel", "camera_gap_lidar_only"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"PipelineParams.{name} must be a bool, got {getattr(self, name)!r}")
        if isinstance(self.latency_window, bool) or int(self.latency_window) < 1:
            raise ValueError(f"PipelineParams.latency_window must be an integer >= 1, got {self.latency_window!r}")
        if self.depth_method not in METHODS:
            raise ValueError(f"PipelineParams.depth_method must be one of {list(METHODS)}, got {self.depth_method!r}")
        if self.camera_mode not in CAMERA_MODES:
            raise ValueError(f"PipelineParams.camera_mode must be one of {list(CAMERA_MODES)}, got "
                             f"{self.camera_mode!r}")
        if self.camera_policy not in CAMERA_POLICIES:
            raise ValueError(f"PipelineParams.camera_policy must be one of {list(CAMERA_POLICIES)}, got "
                             f"{self.camera_policy!r}")
        age = self.camera_max_age
        if isinstance(age, bool) or not isinstance(age, (int, float)) or not (math.isfinite(age) and age >= 0):
            raise ValueError(f"PipelineParams.camera_max_age must be a finite number >= 0 (s), got {age!r}")
        for name in ("cameras_per_sweep", "camera_queue_size", "max_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"PipelineParams.{name} must be an integer >= 1, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        return _to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PipelineParams":
        """From ``runtime.pipeline`` as a dict; missing or unknown keys raise ValueError."""
        return cls(**_fields_from_dict(cls, d))


@dataclass
class StepResult:
    """Intermediate results of the last step (for visualisation and debugging).

    Attributes:
        lidar_boxes, lidar_scores: LiDAR detections after the score threshold (LiDAR frame).
        conversion: the lifted camera boxes (LiDAR frame), or ``None`` when the camera branch did not run.
        fusion: the fused boxes (``boxes`` LiDAR frame, ``boxes_world`` world frame).
        tracks: the reported tracks (:data:`runtime.tracker.TRACK_DTYPE`, world frame).
        latency_ms: module -> milliseconds of this step (modules that did not run are absent).
    """

    lidar_boxes: np.ndarray
    lidar_scores: np.ndarray
    conversion: ConversionResult | None
    fusion: FusionResult
    tracks: np.ndarray
    latency_ms: dict[str, float] = field(default_factory=dict)
    #: camera index -> ``((K, 4) u, v, w, h px, (K,) scores)`` of the camera detector this step (sync mode; async:
    #: empty, the detections belong to the worker's frames).
    boxes2d: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _empty_boxes() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, BOX_DIM)), np.zeros(0)


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """``(fn(*args), elapsed ms)``."""
    t0 = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - t0) * 1e3


def _percentile_stats(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std()), "p50": float(np.median(a)),
            "p95": float(np.percentile(a, 95)), "n": int(a.size)}


def format_latency(stats: Mapping[str, Mapping[str, float]]) -> str:
    """:meth:`Pipeline.latency` as a fixed-width text table (ms)."""
    lines = [f"{'module':<11} {'mean ms':>9} {'std ms':>9} {'p50 ms':>9} {'p95 ms':>9} {'n':>6}"]
    for name, s in stats.items():
        lines.append(f"{name:<11} {s['mean']:9.2f} {s['std']:9.2f} {s['p50']:9.2f} {s['p95']:9.2f} {int(s['n']):6d}")
    return "\n".join(lines)


class Pipeline:
    """Detectors + conversion + fusion + tracker for one robot (see the module docstring).

    Args:
        det3d: LiDAR detector, ``det3d(points (N, 4) float32) -> (boxes (M, 7) LiDAR frame, scores (M,))``, e.g.
            ``runtime.detector3d.Detector3D``; ``None``: no LiDAR branch.
        det2d: camera detector, ``det2d([RGB (H, W, 3) uint8, ...]) -> [(boxes (K, 4) x1 y1 x2 y2 px, scores (K,)),
            ...]`` one entry per image, e.g. ``runtime.detector2d.Detector2D``; ``None``: no camera branch.
        rig: the sensor rig (camera order = ``Frame.images`` order).
        conversion, fusion: the conversion and fusion parameters.
        tracker: the tracker (its boxes are world-frame boxes).
        lidar_score_threshold, camera_score_threshold: detections scoring below these are dropped first.
        params: ``runtime.pipeline``; a branch runs when it is enabled there *and* has a detector.
    """

    def __init__(self, det3d: Det3D | None, det2d: Det2D | None, rig: RigCalib, conversion: ConversionParams,
                 fusion: FusionParams, tracker: Tracker, lidar_score_threshold: float,
                 camera_score_threshold: float, params: PipelineParams) -> None:
        self.det3d, self.det2d, self.rig, self.params = det3d, det2d, rig, params
        self.conversion, self.tracker = conversion, tracker
        self.lidar_score_threshold = float(lidar_score_threshold)
        self.camera_score_threshold = float(camera_score_threshold)
        self.lidar_on = self._branch_on("LiDAR", params.enable_lidar, det3d, "det3d")
        self.camera_on = self._branch_on("camera", params.enable_camera, det2d, "det2d")
        if not (self.lidar_on or self.camera_on):
            raise ValueError("Pipeline: both the LiDAR and the camera branch are off (disabled or no detector)")
        if not self.camera_on and fusion.enable_lidar_range and fusion.lidar_range[0] > 0.0:
            logger.info("pipeline: LiDAR-only: fusion.lidar_range lower bound %.2f m -> 0 (no cameras for the "
                        "near range)", fusion.lidar_range[0])
            fusion = lidar_only_fusion(fusion)
        self.fusion = fusion
        self._lock = threading.Lock()  # skips, error kinds and latency deques are written by the camera worker too
        self.skips: Counter[str] = Counter()
        self.camera_skips: dict[str, Counter[str]] = {c.name: Counter() for c in rig.cameras}
        self._error_kinds: Counter[tuple[str, str]] = Counter()
        self._warn = RateLimitedLog(logger)
        self._lat: dict[str, deque[float]] = {m: deque(maxlen=int(params.latency_window)) for m in MODULES}
        self._ages: deque[float] = deque(maxlen=int(params.latency_window))
        self._cam_counts: Counter[str] = Counter()
        self._rr = 0  # round-robin: the next camera to look at
        is_async = params.camera_mode == "async" and self.camera_on
        both = params.parallel and self.lidar_on and self.camera_on and not is_async
        self._pool = ThreadPoolExecutor(2, thread_name_prefix="pipeline") if both else None
        self._worker = (CameraWorker(self._camera_job, params.camera_queue_size, name="pipeline-camera")
                        if is_async else None)
        self.last: StepResult | None = None
        self._tracks = np.zeros(0, TRACK_DTYPE)
        self._last_pose: np.ndarray | None = None

    @staticmethod
    def _branch_on(what: str, enabled: bool, det: Any, name: str) -> bool:
        if enabled and det is None:
            logger.warning("pipeline: the %s branch is enabled but no %s was given: it is off", what, name)
        return bool(enabled and det is not None)

    # ------------------------------------------------------------------------------------------ builders
    @classmethod
    def from_config(cls, runtime_cfg: Mapping[str, Any], rig: RigCalib, det3d: Det3D | None = None,
                    det2d: Det2D | None = None, enable_lidar: bool | None = None,
                    enable_camera: bool | None = None, source: str = "runtime config") -> "Pipeline":
        """From the ``runtime`` config section as a dict (``dataclasses.asdict(RuntimeConfig())`` or an export's
        ``runtime.json``), validated by :func:`runtime.config.runtime_config_dict` (errors name ``source`` and
        the dotted key); ``enable_*`` override ``runtime.pipeline.enable_*`` when not ``None``."""
        cfg = runtime_config_dict(runtime_cfg, source)  # types, ranges, defaults of the keys it lacks
        pipe = dict(cfg["pipeline"])
        if enable_lidar is not None:
            pipe["enable_lidar"] = bool(enable_lidar)
        if enable_camera is not None:
            pipe["enable_camera"] = bool(enable_camera)
        return cls(det3d, det2d, rig, ConversionParams.from_dict(cfg["conversion"]),
                   FusionParams.from_dict(cfg["fusion"]), Tracker.from_config(cfg["tracker"]),
                   cfg["lidar_score_threshold"], cfg["camera_score_threshold"], PipelineParams.from_dict(pipe))

    @classmethod
    def from_export(cls, export_dir: str | Path, rig: RigCalib | str | Path | None = None,
                    enable_lidar: bool | None = None, enable_camera: bool | None = None,
                    variant: str | None = None, overrides: Mapping[str, Any] | None = None) -> "Pipeline":
        """From ``export.py``'s output: ``runtime.json`` and the ONNX models of the enabled branches.

        Args:
            rig: a :class:`RigCalib`, a rig JSON path, or ``None`` (:func:`runtime.calib.default_jackal_rig`).
            enable_lidar, enable_camera: override ``runtime.pipeline.enable_*`` when not ``None``.
            variant: model precision for both detectors, ``fp32`` / ``int8`` / ``fp16``
                (:data:`runtime.onnx_meta.VARIANTS`); ``None``: ``runtime.onnx.variant_lidar`` /
                ``variant_camera`` of ``runtime.json`` (``fp32`` when absent). ``tanet_ped.onnx`` is the FP32
                file, ``tanet_ped.int8.onnx`` its INT8 variant (``export.py export.quantize=int8``).
            overrides: nested ``runtime`` keys merged over ``runtime.json``, e.g.
                ``{"pipeline": {"camera_mode": "async"}, "onnx": {"intra_op_threads": 1}}``.
        Only the ONNX files of the enabled branches are loaded.
        """
        from .onnx_meta import KIND_TANET, KIND_YOLO, model_files, session_kwargs

        d = Path(export_dir)
        rt = d / "runtime.json"
        if not rt.is_file():
            raise FileNotFoundError(f"{rt}: missing (export.py writes it next to the ONNX models)")
        cfg = asdict(load_runtime_config(rt))  # validated, every key present; errors name the file
        source = str(rt)
        if overrides:
            source = f"{rt} with overrides {dict(overrides)}"
            cfg = runtime_config_dict(_merge(cfg, overrides), source)
        if rig is None:
            rig = default_jackal_rig()
        elif not isinstance(rig, RigCalib):
            rig = RigCalib.load(rig)
        pipe = cfg["pipeline"]
        lidar = pipe["enable_lidar"] if enable_lidar is None else enable_lidar
        camera = pipe["enable_camera"] if enable_camera is None else enable_camera
        onnx = cfg["onnx"]
        files = model_files(d, onnx, variant)
        det3d = det2d = None
        if lidar:
            from .detector3d import Detector3D  # the detectors pull in onnxruntime: load only what is used
            det3d = Detector3D.from_onnx(_require(files[KIND_TANET]), **session_kwargs(onnx, KIND_TANET))
        if camera:
            from .detector2d import Detector2D
            det2d = Detector2D.from_onnx(_require(files[KIND_YOLO]), **session_kwargs(onnx, KIND_YOLO))
        return cls.from_config(cfg, rig, det3d, det2d, enable_lidar=lidar, enable_camera=camera, source=source)

    # ------------------------------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop the detector thread pool and the camera worker (the pipeline can still step, serially, with the
        camera branch in the step)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def __enter__(self) -> "Pipeline":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def reset(self) -> None:
        """Forget tracks, time, skip counts and latency statistics."""
        self.tracker.reset()
        self._tracks = np.zeros(0, TRACK_DTYPE)
        if self._worker is not None:
            self._worker.wait_idle(5.0)
            self._worker.take_newest()
            self._worker.stats.clear()
            self._worker.error_kinds.clear()
        with self._lock:
            self.skips.clear()
            for c in self.camera_skips.values():
                c.clear()
            for q in self._lat.values():
                q.clear()
            self._ages.clear()
            self._cam_counts.clear()
            self._error_kinds.clear()
        self._warn.reset()
        self._last_pose = None
        self._rr = 0
        self.last = None

    @property
    def tracks(self) -> np.ndarray:
        """The tracks reported by the last accepted step (world frame, :data:`runtime.tracker.TRACK_DTYPE`)."""
        return self._tracks.copy()

    def latency(self) -> dict[str, dict[str, float]]:
        """Per module (:data:`MODULES`, those that ran): ``mean``, ``std``, ``p50``, ``p95`` (ms) and ``n`` over
        the last ``latency_window`` steps that ran it."""
        with self._lock:
            return {m: _percentile_stats(list(q)) for m, q in self._lat.items() if len(q)}

    def camera_stats(self) -> dict[str, Any]:
        """The camera branch's counters: ``mode``; ``submitted`` / ``dropped`` (replaced in the queue before they
        ran) / ``completed`` / ``superseded`` (finished but a newer one was fused) / ``errors`` jobs and
        ``error_kinds`` (async only); ``fused`` and ``late`` (older than ``camera_max_age`` when taken) results;
        ``age_ms`` (sweep time minus image time of the fused results: p50, p95, max)."""
        with self._lock:
            out: dict[str, Any] = {"mode": self.params.camera_mode, "fused": self._cam_counts["fused"],
                                   "late": self._cam_counts["late"]}
            ages = list(self._ages)
        if self._worker is not None:
            out.update(dict(self._worker.stats))
            out["error_kinds"] = dict(self._worker.error_kinds)
        if ages:
            a = np.asarray(ages) * 1e3
            out["age_ms"] = {"p50": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}
        return out

    # ------------------------------------------------------------------------------------------ step
    def step(self, frame: Frame) -> np.ndarray:
        """Process one frame; returns the reported tracks (:data:`runtime.tracker.TRACK_DTYPE`, world frame:
        ``id``, ``box`` (x, y, z, l, w, h, yaw) m / rad, ``velocity`` (vx, vy, vz) m/s, ``confidence`` ...).

        Raises:
            ValueError: a non-finite timestamp, a pose that is not a rigid 4 x 4 transform, or ``images`` /
                ``depths`` lists whose length is not the rig's camera count.
        """
        t0 = time.perf_counter()
        t, pose = self._check_frame(frame)
        last = self.tracker.last_timestamp
        if last is not None and t < last:
            self._skip("timestamp_backwards", f"frame at {t:.6f} s is before the previous one ({last:.6f} s): "
                                              "ignored, tracks kept")
            return self.tracks
        lat: dict[str, float] = {}
        points = self._lidar_input(frame) if self.lidar_on else None
        cam_depths = self._camera_input(frame) if self.camera_on else {}
        cams = self._schedule(sorted(cam_depths))
        images = [frame.images[i] for i in cams] if cams else []  # type: ignore[index]
        depths = [cam_depths[i] for i in cams]
        conv, dets = None, []
        if self._worker is not None:  # async: hand the images over, never wait for them
            if cams:
                self._worker.submit(CameraJob(t, pose, cams, images, depths))
            (lb, ls), _ = self._detect(points, [], lat)
            conv = self._fresh_camera_result(t, pose)
        else:
            (lb, ls), dets = self._detect(points, images, lat)
            if self.camera_on:
                conv, lat["conversion"] = _timed(self._convert, cams, dets, depths)
        fusion, covered = self.fusion, None
        if self.camera_on and self.params.camera_gap_lidar_only:
            ran = _cameras_ran(conv)
            if not ran:
                fusion = lidar_only_fusion(fusion)  # no camera looked at the near range this sweep
            elif len(ran) < len(self.rig.cameras):
                covered = self._seen_by(ran, lb)  # some cameras: the near rule only where they looked
        fused, lat["fusion"] = _timed(fuse, lb, ls, None if conv is None else conv.boxes,
                                      None if conv is None else conv.scores, fusion, pose, covered)
        if fused.dropped.get("invalid"):
            self._skip("nonfinite_boxes", f"fusion dropped {fused.dropped['invalid']} detection(s) with non-finite "
                                          f"values (a detector or the conversion produced NaN / inf)")
        tracks, lat["tracking"] = _timed(self.tracker.step, fused.boxes_world, fused.scores, t)
        self._tracks = tracks
        lat["total"] = (time.perf_counter() - t0) * 1e3
        self._record(lat)
        self.last = StepResult(lb, ls, conv, fused, tracks.copy(), lat, dict(zip(cams, dets)) if dets else {})
        return tracks

    def _check_frame(self, frame: Frame) -> tuple[float, np.ndarray]:
        """``(timestamp s, T_world_from_lidar)`` or ValueError."""
        t = float(frame.timestamp)
        if not math.isfinite(t):
            raise ValueError(f"Frame.timestamp={frame.timestamp!r}: must be finite (seconds)")
        if frame.pose is not None:
            pose = check_rigid(frame.pose, "Frame.pose (T_world_from_lidar)")
            self._last_pose = pose
        elif self._last_pose is not None:  # a dropped pose message on a moving robot: hold the last one
            pose = self._last_pose
            self._skip("pose_missing", "no pose this frame: the last pose is used")
        else:
            pose = np.eye(4)  # never any pose: a static rig, the LiDAR frame is the world frame
        n = len(self.rig.cameras)
        for name in ("images", "depths"):
            items = getattr(frame, name)
            if items is not None and len(items) != n:
                raise ValueError(f"Frame.{name}: the rig has {n} cameras {self.rig.names}, got {len(items)} entries")
        return t, pose

    def _record(self, lat: Mapping[str, float]) -> None:
        with self._lock:
            for m, v in lat.items():
                self._lat[m].append(v)

    def _skip(self, reason: str, msg: str, camera: str | None = None) -> None:
        """Count a skip; warn on its first occurrence (per camera) and every 100th after
        (:class:`runtime.ratelimit.RateLimitedLog`)."""
        with self._lock:
            self.skips[reason] += 1
            if camera is not None:
                self.camera_skips[camera][reason] += 1
        self._warn.log((reason, camera), "pipeline: %s", msg, name=reason)

    def _error(self, branch: str, what: str) -> None:
        """Count ``<branch>_error`` for the exception being handled; the traceback is logged the first time per
        exception type, a one-line warning every 100th time after."""
        kind = type(sys.exc_info()[1]).__name__
        with self._lock:
            self.skips[f"{branch}_error"] += 1
            self._error_kinds[(branch, kind)] += 1
            n = self._error_kinds[(branch, kind)]
        if n == 1:
            logger.exception("pipeline: %s failed (%s): %s (traceback once per kind, counted in skips)", branch,
                             kind, what)
        elif n % 100 == 0:
            logger.warning("pipeline: %s failed (%s) %d times: %s", branch, kind, n, what)

    def _seen_by(self, cameras: set[str], boxes: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: the centre of each LiDAR-frame box projects into the image of one of ``cameras``."""
        seen = np.zeros(len(boxes), dtype=bool)
        for cam in self.rig.cameras:
            if cam.name in cameras and len(boxes):
                uv, z = cam.project_lidar(boxes[:, :3])
                inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
                seen |= (z > 0) & inside
        return seen

    def _schedule(self, cams: list[int]) -> list[int]:
        """The cameras to run this sweep: all of ``cams`` (policy ``all``) or the next ``cameras_per_sweep`` of
        them in rig order after the last one run (``round_robin``), ascending."""
        if self.params.camera_policy != "round_robin" or not cams:
            return cams
        n, avail, picked = len(self.rig.cameras), set(cams), []
        for j in range(n):
            i = (self._rr + j) % n
            if i in avail:
                picked.append(i)
                if len(picked) == self.params.cameras_per_sweep:
                    break
        self._rr = (picked[-1] + 1) % n
        return sorted(picked)

    def _camera_job(self, job: CameraJob) -> CameraResult:
        """The camera branch of one job, on the camera worker's thread (async mode)."""
        dets, det_ms = _timed(self._camera_boxes, job.images)
        conv, conv_ms = _timed(self._convert, job.cams, dets, job.depths)
        lat = {"det2d": det_ms, "conversion": conv_ms}
        self._record(lat)
        return CameraResult(job.timestamp, job.pose, conv, lat)

    def _fresh_camera_result(self, t: float, pose: np.ndarray) -> ConversionResult:
        """Async: the newest finished camera result, moved to the sweep's LiDAR frame, when it is at most
        ``camera_max_age`` old (else counted ``late``); an empty result when there is none."""
        res = self._worker.take_newest() if self._worker is not None else None
        if res is not None:
            age = t - res.timestamp
            with self._lock:
                fresh = -AGE_TOLERANCE <= age <= self.params.camera_max_age + AGE_TOLERANCE
                self._cam_counts["fused" if fresh else "late"] += 1
                if fresh:
                    self._ages.append(age)
            if fresh:
                conv = res.conversion
                if len(conv.boxes) and not np.array_equal(res.pose, pose):
                    conv = replace(conv, boxes=transform_boxes(invert_se3(pose) @ res.pose, conv.boxes))
                return conv
        return self._convert([], [], [])

    def _lidar_input(self, frame: Frame) -> np.ndarray | None:
        """The cleaned ``(N, 4)`` float32 cloud, or ``None`` (counted skip) when missing, malformed or empty; a
        cloud of more than ``max_points`` points is subsampled uniformly (every k-th point) first."""
        if frame.points is None:
            self._skip("missing_points", "no point cloud this frame: LiDAR branch skipped")
            return None
        raw = frame.points
        cap = self.params.max_points
        if isinstance(raw, np.ndarray) and raw.ndim == 2 and len(raw) > cap:
            k = -(-len(raw) // cap)
            self._skip("too_many_points", f"point cloud of {len(raw)} points (runtime.pipeline.max_points={cap}): "
                                          f"every {k}-th point used")
            raw = raw[::k]
        try:
            pts, _ = clean_points(raw, source="Frame.points")
        except ValueError as exc:
            self._skip("bad_points", f"{exc}: LiDAR branch skipped")
            return None
        if len(pts) == 0:
            self._skip("empty_points", "point cloud empty after removing NaN / zero returns: LiDAR branch skipped")
            return None
        pts, padded = with_intensity(pts)
        if padded:
            self._skip("no_intensity", f"point cloud {np.shape(frame.points)} has no intensity column: intensity "
                       f"{MISSING_INTENSITY} used (detections may be weaker)")
            return pts
        return self._normalised_intensity(pts)

    def _normalised_intensity(self, pts: np.ndarray) -> np.ndarray:
        """``pts`` with the intensity divided by ``intensity_scale``; a sweep still above 0..1 (99th percentile
        > 1.5, on an every-k-th-point subsample) is counted ``intensity_out_of_range``, warned with the likely scale, and clipped."""
        scale = self.params.intensity_scale
        if scale != 1.0:
            pts = pts.copy()  # never the caller's array
            pts[:, 3] /= np.float32(scale)
        sub = pts[::max(1, len(pts) // 2048), 3]  # the check on ~2k points: ~0.05 ms a sweep
        p99 = float(np.percentile(sub, 99)) if len(sub) else 0.0
        if p99 > 1.5:
            guess = next((g for g in (255.0, 65535.0) if p99 <= 1.5 * g), None)
            hint = f"; it looks like 0-{guess:g} (set runtime.pipeline.intensity_scale={guess:g})" if guess else ""
            self._skip("intensity_out_of_range", f"point intensity up to {p99:.4g} (99th percentile, after "
                       f"runtime.pipeline.intensity_scale={scale:g}) where the detector expects 0..1{hint}: clipped")
            pts = pts.copy()
            np.clip(pts[:, 3], 0.0, 1.0, out=pts[:, 3])
        return pts

    def _camera_input(self, frame: Frame) -> dict[int, np.ndarray]:
        """``{camera index: depth image in uint16 mm}`` of the cameras with a well-formed image and a plausible
        depth image (``depth_scale`` applied); the others are counted skips."""
        used: dict[int, np.ndarray] = {}
        if frame.images is None and frame.depths is None:  # a sweep without camera data (cameras slower than
            self._skip("no_camera_data", "no camera data this sweep (images = depths = None): LiDAR only")
            return used                                    # the LiDAR, or a camera driver down): one count
        for i, cam in enumerate(self.rig.cameras):
            img = None if frame.images is None else frame.images[i]
            depth = None if frame.depths is None else frame.depths[i]
            if img is None:
                self._skip("missing_image", f"camera {cam.name!r}: no colour image: skipped", cam.name)
            elif depth is None:
                self._skip("missing_depth", f"camera {cam.name!r}: no depth image: skipped", cam.name)
            elif not (isinstance(img, np.ndarray) and img.dtype == np.uint8
                      and img.shape == (cam.height, cam.width, 3)):
                shape = getattr(img, "shape", None)
                self._skip("bad_image", f"camera {cam.name!r}: image {shape} {getattr(img, 'dtype', '')} is not "
                           f"({cam.height}, {cam.width}, 3) uint8 RGB as calibrated: skipped", cam.name)
            else:
                mm = self._depth_mm(depth, cam.name)
                if mm is not None:
                    used[i] = mm
        return used

    def _depth_mm(self, depth: Any, name: str) -> np.ndarray | None:
        """One camera's depth image in uint16 millimetres (``depth_scale`` applied), or ``None`` (counted skip
        ``implausible_depth``) when its median valid depth is outside ``depth_plausible_m``. Malformed images
        are passed on unchanged for the conversion to report (``bad_depth``)."""
        d = np.asarray(depth)
        if d.ndim != 2 or not (np.issubdtype(d.dtype, np.integer) or np.issubdtype(d.dtype, np.floating)):
            return depth
        scale = self.params.depth_scale
        if d.dtype != np.uint16 or scale != 0.001:
            mm = d.astype(np.float32) * np.float32(scale * 1000.0)
            mm[~np.isfinite(mm)] = 0.0
            d = np.clip(np.rint(mm), 0, 65535).astype(np.uint16)
        sample = d[::4, ::4]
        valid = sample[sample > 0]
        if len(valid) < 0.01 * sample.size:  # (almost) no measurement: nothing to judge, the conversion finds none
            return d
        med = float(np.median(valid)) * 1e-3
        lo, hi = self.params.depth_plausible_m
        if lo <= med <= hi:
            return d
        raw = med / scale  # the median in the image's own units
        hints = [u for u in (1.0, 0.01, 0.001, 0.0001) if lo <= raw * u <= hi and u != scale]
        hint = (f"; it looks like units of {hints[0]:g} m (set runtime.pipeline.depth_scale={hints[0]:g})" if hints
                else "")
        self._skip("implausible_depth", f"camera {name!r}: median valid depth {raw:.4g} units x depth_scale "
                                        f"{scale:g} = {med:.3g} m, outside the plausible {lo:g}-{hi:g} m: skipped"
                                        f"{hint}", name)
        return None

    def _detect(self, points: np.ndarray | None, images: list[np.ndarray],
                lat: dict[str, float]) -> tuple[tuple[np.ndarray, np.ndarray], list[tuple[np.ndarray, np.ndarray]]]:
        """Both detectors (concurrently when a pool exists); a detector that raises gives no detections."""
        run3, run2 = points is not None, bool(images)
        lidar, dets = _empty_boxes(), []
        if self._pool is not None and run3 and run2:
            f3: Future = self._pool.submit(_timed, self._lidar_boxes, points)
            f2: Future = self._pool.submit(_timed, self._camera_boxes, images)
            (lidar, lat["det3d"]), (dets, lat["det2d"]) = f3.result(), f2.result()
            return lidar, dets
        if run3:
            lidar, lat["det3d"] = _timed(self._lidar_boxes, points)
        if run2:
            dets, lat["det2d"] = _timed(self._camera_boxes, images)
        return lidar, dets

    def _lidar_boxes(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``det3d`` + score threshold; an exception is logged and counted (no boxes)."""
        try:
            boxes, scores = self.det3d(points)  # type: ignore[misc]
            boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_DIM)
            scores = np.asarray(scores, dtype=np.float64).reshape(-1)
            if len(scores) != len(boxes):
                raise ValueError(f"det3d returned {len(boxes)} boxes but {len(scores)} scores")
        except Exception:  # a detector failure must not stop the robot: the camera branch goes on
            self._error("det3d", "LiDAR branch skipped this frame")
            return _empty_boxes()
        dropped = int(getattr(self.det3d, "last_pillars_dropped", 0) or 0)
        if dropped:
            self._skip("pillars_saturated", f"the sweep has {dropped} more non-empty pillars than the model's "
                                            "max_pillars: those were dropped (far / dense parts may be missed)")
        keep = scores >= self.lidar_score_threshold
        return boxes[keep], scores[keep]

    def _camera_boxes(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """``det2d`` + score threshold -> per image ``((K, 4) u, v, w, h px, (K,) scores)``; on an exception none."""
        try:
            out = self.det2d(images)  # type: ignore[misc]
            if len(out) != len(images):
                raise ValueError(f"det2d returned {len(out)} results for {len(images)} images")
            res = []
            for boxes, scores in out:
                b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
                s = np.asarray(scores, dtype=np.float64).reshape(-1)
                keep = s >= self.camera_score_threshold
                b = b[keep]
                res.append((np.column_stack([b[:, :2], b[:, 2:] - b[:, :2]]), s[keep]))
            return res
        except Exception:  # see _lidar_boxes
            self._error("det2d", "camera branch skipped this frame")
            return [_empty_boxes() for _ in images]

    def _convert(self, cams: list[int], dets: list[tuple[np.ndarray, np.ndarray]],
                 depths: list[np.ndarray | None]) -> ConversionResult:
        """Lift the boxes of the used cameras (``depths``: one per entry of ``cams``); ``camera_index`` refers to
        ``rig.cameras``."""
        sub = RigCalib(cameras=[self.rig.cameras[i] for i in cams], lidar_height=self.rig.lidar_height)
        res = convert_all_cameras(dets, list(depths), sub, self.conversion, self.params.depth_method,
                                  log_level=logging.DEBUG)  # warned below, rate-limited
        res.camera_index = np.asarray(cams, dtype=np.int64)[res.camera_index] if cams else res.camera_index
        for name, status in res.status.items():
            if status in (STATUS_BAD_DEPTH, STATUS_MISSING_DEPTH):  # the message names the camera
                self._skip(status, res.messages.get(name, f"camera {name!r}: {status}"), name)
        return res


def _cameras_ran(conv: ConversionResult | None) -> set[str]:
    """Names of the cameras whose detections were lifted into ``conv`` (status OK)."""
    return set() if conv is None else {name for name, st in conv.status.items() if st == STATUS_OK}


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the nested mapping ``over`` merged in (dicts merged key by key, other values replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def _require(path: Path) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (run export.py, or disable that branch)")
    return path
