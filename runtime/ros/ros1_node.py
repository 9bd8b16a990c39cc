"""ROS 1 node: a LiDAR ``PointCloud2`` + five colour / aligned-depth ``Image`` pairs + TF -> ``Pipeline.step`` ->
``visualization_msgs/MarkerArray`` + ``geometry_msgs/PoseArray`` of the tracks (see docs/robot.md, "ROS 1 node").

Per sweep (the LiDAR is the trigger): the cloud is decoded (:func:`runtime.ros.convert.cloud_to_points`); for each
camera the colour and the depth image nearest to the sweep's stamp within ``sync_tolerance`` s are taken (waiting
at most ``camera_wait`` s after the sweep arrived while a better image may still come: none at or after the
sweep's stamp yet, and the topic's period says the next one could be within the tolerance); the pose
``T_world_from_lidar`` is looked up in TF (``world_frame`` <- the cloud's frame, at the sweep's stamp, at most
``tf_timeout`` s after arrival); then ``Pipeline.step`` and one MarkerArray and one PoseArray, stamped with the
sweep's stamp in ``world_frame``. Sweeps are processed in order on one worker thread; a sweep arriving while
``queue_size`` wait is dropped (the oldest waiting one, counted ``sweep_dropped``).

Bad input never stops the node: an undecodable cloud (the sweep runs without points), an image in another
encoding or of inconsistent size (that camera skipped), a missing TF (pose ``None``: the pipeline holds the last
one), a step that raises: each counted in :attr:`NodeCore.skips` and logged rate-limited (first time and every
100th). Handled variants (no intensity, big-endian clouds, ``bgr8`` / ``32FC1`` images) are counted in
:attr:`NodeCore.notes`.

:class:`NodeCore` is the logic without rospy (messages duck-typed; a pose lookup and a publish callable
injected), :class:`Ros1Node` wires it to rospy and tf2_ros. ``python -m runtime.ros.ros1_node --export-dir DIR``
runs it on an export (``Pipeline.from_export``).
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..pipeline import Frame, Pipeline
from ..ratelimit import RateLimitedLog
from ..transforms import pose_to_se3
from .convert import (MARKER_DELETEALL, ConversionError, MarkerSpec, cloud_to_points, image_to_depth, image_to_rgb,
                      stamp_to_sec, track_markers, track_poses)

__all__ = ["Ros1NodeConfig", "config_from_params", "NodeCore", "Ros1Node", "main"]

logger = logging.getLogger("runtime.ros.ros1_node")  # also when run as __main__

LookupPose = Callable[[str, Any, float], np.ndarray]
Publish = Callable[[np.ndarray, Any], None]


@dataclass
class Ros1NodeConfig:
    """Topics, frames and synchronisation of the node (rosparams ``~<name>`` and ``--<name>`` override).

    Attributes:
        lidar_topic: ``sensor_msgs/PointCloud2`` of the LiDAR (x forward, y left, z up, m).
        camera_topics: ``[[colour, depth], ...]`` ``sensor_msgs/Image`` topics in rig order; ``None``:
            ``/<camera name>/color/image_raw`` and ``/<camera name>/aligned_depth_to_color/image_raw``.
        world_frame: TF frame of the tracks (the frame the pose ``T_world_from_lidar`` maps into).
        lidar_frame: TF frame of the cloud; ``""``: the cloud's ``header.frame_id``.
        markers_topic, poses_topic: outputs (``visualization_msgs/MarkerArray``, ``geometry_msgs/PoseArray``).
        marker_ns: marker namespace prefix (``<ns>/boxes``, ``<ns>/velocity``, ``<ns>/ids``).
        sync_tolerance: largest |image stamp - sweep stamp| (s) of an image used for a sweep.
        camera_wait: longest wait (s after the sweep arrived) for images at or after the sweep's stamp (not
            waited for: a topic whose next image, by its period, would be outside the tolerance, or silent 1 s).
        tf_timeout: longest wait (s after the sweep arrived) for the sweep's TF.
        queue_size: sweeps waiting for the worker; more arriving: the oldest dropped.
        image_buffer: messages kept per image topic.
        enable_cameras: subscribe to the cameras (also off when the pipeline's camera branch is off).
    """

    lidar_topic: str = "/ouster/points"
    camera_topics: list | None = None
    world_frame: str = "odom"
    lidar_frame: str = ""
    markers_topic: str = "tracks/markers"
    poses_topic: str = "tracks/poses"
    marker_ns: str = "pedestrians"
    sync_tolerance: float = 0.05
    camera_wait: float = 0.05
    tf_timeout: float = 0.05
    queue_size: int = 2
    image_buffer: int = 8
    enable_cameras: bool = True

    def __post_init__(self) -> None:
        for name in ("sync_tolerance", "camera_wait", "tf_timeout"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) >= 0):
                raise ValueError(f"Ros1NodeConfig.{name} must be a number >= 0 (s), got {getattr(self, name)!r}")
        for name in ("queue_size", "image_buffer"):
            if isinstance(getattr(self, name), bool) or not isinstance(getattr(self, name), int) \
                    or getattr(self, name) < 1:
                raise ValueError(f"Ros1NodeConfig.{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if self.camera_topics is not None and not all(
                isinstance(p, (list, tuple)) and len(p) == 2 and all(isinstance(s, str) for s in p)
                for p in self.camera_topics):
            raise ValueError(f"Ros1NodeConfig.camera_topics must be [[colour, depth], ...] topic names, got "
                             f"{self.camera_topics!r}")

    def resolved_camera_topics(self, camera_names: Sequence[str]) -> list[tuple[str, str]]:
        """``(colour, depth)`` topic per rig camera; ValueError when ``camera_topics`` has another length."""
        if self.camera_topics is None:
            return [(f"/{n}/color/image_raw", f"/{n}/aligned_depth_to_color/image_raw") for n in camera_names]
        if len(self.camera_topics) != len(camera_names):
            raise ValueError(f"Ros1NodeConfig.camera_topics has {len(self.camera_topics)} pairs, the rig "
                             f"{len(camera_names)} cameras ({list(camera_names)})")
        return [(str(c), str(d)) for c, d in self.camera_topics]


def _coerce(name: str, default: Any, value: Any) -> Any:
    """``value`` (a rosparam or a CLI string) as the type of the field's default."""
    if name == "camera_topics":
        return json.loads(value) if isinstance(value, str) else value
    if isinstance(default, bool):
        if isinstance(value, str) and value.lower() in ("true", "1", "false", "0"):
            return value.lower() in ("true", "1")
        if not isinstance(value, bool):
            raise ValueError(f"Ros1NodeConfig.{name}: expected a bool, got {value!r}")
        return value
    try:
        return type(default)(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Ros1NodeConfig.{name}: expected {type(default).__name__}, got {value!r}") from exc


def config_from_params(params: Mapping[str, Any], base: Ros1NodeConfig | None = None) -> Ros1NodeConfig:
    """``base`` (default: the defaults) with ``params`` (field name -> value, strings converted) applied;
    ValueError naming an unknown key or a value of the wrong type."""
    base = base or Ros1NodeConfig()
    names = {f.name for f in dataclasses.fields(Ros1NodeConfig)}
    unknown = sorted(set(params) - names)
    if unknown:
        raise ValueError(f"Ros1NodeConfig: unknown key(s) {unknown}; known: {sorted(names)}")
    return dataclasses.replace(base, **{k: _coerce(k, getattr(base, k), v) for k, v in params.items()})


class _NoteLog(RateLimitedLog):
    """Like :class:`RateLimitedLog` but at INFO: for input the node handles (no intensity, big-endian ...)."""

    def level(self, n: int) -> int:
        return logging.INFO if n == 1 or n % self.every == 0 else logging.DEBUG


@dataclass
class _Sweep:
    msg: Any
    arrived: float  # time.monotonic() at the callback


#: An image topic silent this long (s) before a sweep, or never heard from since the first sweep this long ago, is
#: not waited for.
SILENT_S = 1.0


@dataclass
class _Buffer:
    """One image topic's recent messages, ``(stamp s, msg)`` oldest first, and its last stamps (for the period)."""

    items: deque = field(default_factory=deque)
    stamps: deque = field(default_factory=lambda: deque(maxlen=8))

    def add(self, t: float, msg: Any) -> None:
        self.items.append((t, msg))
        self.stamps.append(t)

    def period(self) -> float | None:
        """Median time between the last messages (s); ``None`` before three."""
        return float(np.median(np.diff(self.stamps))) if len(self.stamps) >= 3 else None

    def settled(self, t: float, tol: float, silent: bool) -> bool:
        """No better image for a sweep at ``t`` is to come: one at or after ``t`` is here, or the next expected one
        (newest + 0.75 period) is past ``t + tol`` (a camera slower than the LiDAR), or the topic is silent
        (``silent``: never heard from since the first sweep, :data:`SILENT_S` ago; or nothing for SILENT_S)."""
        if not self.stamps:
            return silent
        newest, p = self.stamps[-1], self.period()
        return newest >= t or (p is not None and newest + 0.75 * p > t + tol) or t - newest > SILENT_S

    def take(self, t: float, tol: float) -> Any | None:
        """The message nearest to ``t`` within ``tol`` (it and everything older removed), else ``None``; messages
        older than ``t - tol`` are dropped either way (later sweeps are later still)."""
        best = min(range(len(self.items)), key=lambda k: abs(self.items[k][0] - t), default=None)
        if best is not None and abs(self.items[best][0] - t) <= tol:
            msg = self.items[best][1]
            for _ in range(best + 1):
                self.items.popleft()
            return msg
        while self.items and self.items[0][0] < t - tol:
            self.items.popleft()
        return None


class NodeCore:
    """The node without rospy: message callbacks, synchronisation, pose lookup, ``Pipeline.step``, publishing.

    Args:
        pipeline: the pipeline stepped once per sweep (not closed by the node).
        config: topics are not used here, only synchronisation and frames.
        lookup_pose: ``(lidar_frame, stamp, timeout_s) -> T_world_from_lidar`` (4 x 4); raises ``LookupError``.
        publish: ``(tracks, stamp)``: the tracker's array (world frame) and the sweep's header stamp.
        n_cameras: image pairs synchronised (0: LiDAR only; else the rig's camera count).
    """

    def __init__(self, pipeline: Pipeline, config: Ros1NodeConfig, lookup_pose: LookupPose, publish: Publish,
                 n_cameras: int) -> None:
        self.pipeline, self.config = pipeline, config
        self._lookup_pose, self._publish = lookup_pose, publish
        self.n_cameras = int(n_cameras)
        self.depth_scale = float(pipeline.params.depth_scale)
        self.skips: Counter[str] = Counter()
        self.notes: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self._warn, self._note = RateLimitedLog(logger), _NoteLog(logger)
        self._cv = threading.Condition()
        self._sweeps: deque[_Sweep] = deque()
        self._t_first: float | None = None  # arrival of the first sweep (monotonic s)
        self._images = [[_Buffer(deque(maxlen=config.image_buffer)) for _ in range(2)]
                        for _ in range(self.n_cameras)]
        self._latency_ms: deque[float] = deque(maxlen=1000)
        self._stop = False
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------------------------------ callbacks
    def on_cloud(self, msg: Any) -> None:
        """A ``PointCloud2`` arrived: queue it for the worker (the oldest waiting one dropped when full)."""
        with self._cv:
            self.counts["received"] += 1
            if len(self._sweeps) >= self.config.queue_size:
                old = self._sweeps.popleft()
                self._skip("sweep_dropped", "sweep at %.3f s dropped: the worker is %d sweeps behind",
                           stamp_to_sec(old.msg.header.stamp), self.config.queue_size)
            now = time.monotonic()
            self._t_first = now if self._t_first is None else self._t_first
            self._sweeps.append(_Sweep(msg, now))
            self._cv.notify_all()

    def on_image(self, camera: int, kind: int, msg: Any) -> None:
        """An ``Image`` of ``camera`` (rig index) arrived; ``kind`` 0 colour, 1 depth."""
        with self._cv:
            self._images[camera][kind].add(stamp_to_sec(msg.header.stamp), msg)
            self._cv.notify_all()

    # ------------------------------------------------------------------------------------------ worker
    def start(self) -> None:
        """Start the worker thread (idempotent)."""
        if self._thread is None:
            self._stop = False
            self._thread = threading.Thread(target=self._run, name="ros1-node", daemon=True)
            self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker (the sweep being processed finishes; waiting ones are discarded)."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def process_pending(self) -> int:
        """Process the queued sweeps in the calling thread (a driver without the worker, tests); returns how many."""
        n = 0
        while True:
            with self._cv:
                if not self._sweeps:
                    return n
                sweep = self._sweeps.popleft()
            self.process(sweep)
            n += 1

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._sweeps or self._stop)
                if self._stop:
                    return
                sweep = self._sweeps.popleft()
            self.process(sweep)

    def process(self, sweep: _Sweep) -> np.ndarray | None:
        """One sweep: frame assembly, ``Pipeline.step``, publish; returns the tracks, ``None`` when skipped. Never
        raises: an error is a counted skip (``step_error``: the pipeline refused the frame; ``node_error``: a bug,
        traceback logged)."""
        try:
            return self._process(sweep)
        except ValueError as exc:
            self._skip("step_error", "sweep skipped: %s", exc)
        except Exception as exc:  # the worker must outlive any bug; the traceback is logged once
            self._skip("node_error", "sweep skipped: unexpected %s: %s", type(exc).__name__, exc)
            if self.skips["node_error"] == 1:
                logger.exception("node_error traceback")
        return None

    def _process(self, sweep: _Sweep) -> np.ndarray:
        header = sweep.msg.header
        t = stamp_to_sec(header.stamp)
        points = self._points(sweep.msg)
        images, depths = self._camera_frame(t, sweep.arrived + self.config.camera_wait)
        pose = self._pose(header, sweep.arrived + self.config.tf_timeout)
        tracks = self.pipeline.step(Frame(t, points, images, depths, pose))
        self.counts["processed"] += 1
        self._publish(tracks, header.stamp)
        self.counts["published"] += 1
        self._latency_ms.append((time.monotonic() - sweep.arrived) * 1e3)
        return tracks

    # ------------------------------------------------------------------------------------------ inputs
    def _points(self, msg: Any) -> np.ndarray | None:
        """The sweep's ``(N, 4)`` / ``(N, 3)`` points, or ``None`` (``bad_cloud``: the sweep runs without them)."""
        try:
            pts = cloud_to_points(msg)
        except ConversionError as exc:
            self._skip(exc.kind, "%s: the sweep runs without points", exc)
            return None
        if msg.is_bigendian:
            self._noted("big_endian", "big-endian PointCloud2: byte order converted")
        if pts.shape[1] == 3:
            self._noted("no_intensity", "PointCloud2 without an 'intensity' field: passed on as x, y, z (the "
                                        "pipeline uses intensity 0; detections may be weaker)")
        return pts

    def _cameras_ready(self, t: float) -> bool:
        silent = self._t_first is not None and time.monotonic() - self._t_first > SILENT_S
        tol = self.config.sync_tolerance
        return all(b.settled(t, tol, silent) for pair in self._images for b in pair)

    def _camera_frame(self, t: float, deadline: float) -> tuple[list | None, list | None]:
        """Per camera the colour (RGB uint8) and depth (uint16, ``depth_scale`` units) image nearest ``t``
        within ``sync_tolerance``; ``(None, None)`` when no camera has any."""
        if not self.n_cameras:
            return None, None
        tol = self.config.sync_tolerance
        with self._cv:
            self._cv.wait_for(lambda: self._stop or self._cameras_ready(t),
                              timeout=max(0.0, deadline - time.monotonic()))
            picks = [[b.take(t, tol) for b in pair] for pair in self._images]
        if all(m is None for pair in picks for m in pair):
            self.counts["sweeps_without_images"] += 1
            return None, None
        images = [self._decode(k, 0, pair[0]) for k, pair in enumerate(picks)]
        depths = [self._decode(k, 1, pair[1]) for k, pair in enumerate(picks)]
        return images, depths

    def _decode(self, camera: int, kind: int, msg: Any) -> np.ndarray | None:
        if msg is None:
            return None
        try:
            out = image_to_rgb(msg) if kind == 0 else image_to_depth(msg, self.depth_scale)
        except ConversionError as exc:
            self._skip(exc.kind, "camera %d %s: %s: camera skipped this sweep", camera, ("colour", "depth")[kind],
                       exc)
            return None
        if msg.encoding not in ("rgb8", "16UC1"):
            self._noted(f"image_{msg.encoding}", "camera %d: %s Image converted", camera, msg.encoding)
        return out

    def _pose(self, header: Any, deadline: float) -> np.ndarray | None:
        """``T_world_from_lidar`` at the sweep's stamp, or ``None`` (``tf_missing``: the pipeline holds the last)."""
        frame = self.config.lidar_frame or header.frame_id
        if not frame:
            self._skip("tf_missing", "sweep without frame_id and no lidar_frame configured: pose not looked up")
            return None
        try:
            T = np.asarray(self._lookup_pose(frame, header.stamp, max(0.0, deadline - time.monotonic())), float)
        except LookupError as exc:
            self._skip("tf_missing", "no TF %s <- %s at %.3f s (%s): last pose held", self.config.world_frame, frame,
                       stamp_to_sec(header.stamp), exc)
            return None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            self._skip("tf_missing", "TF %s <- %s is not a finite 4 x 4: last pose held", self.config.world_frame,
                       frame)
            return None
        return T

    # ------------------------------------------------------------------------------------------ counters
    def _skip(self, key: str, msg: str, *args: Any) -> None:
        self.skips[key] += 1
        self._warn.log(key, msg, *args)

    def _noted(self, key: str, msg: str, *args: Any) -> None:
        self.notes[key] += 1
        self._note.log(key, msg, *args)

    def stats(self) -> dict[str, Any]:
        """Counters (``received``, ``processed``, ``published``, ``sweeps_without_images``), ``skips``, ``notes``,
        the pipeline's skips and the arrival-to-publish latency (ms: p50, p95, max, n)."""
        lat = np.asarray(self._latency_ms)
        out = {"counts": dict(self.counts), "skips": dict(self.skips), "notes": dict(self.notes),
               "pipeline_skips": dict(self.pipeline.skips)}
        if len(lat):
            out["latency_ms"] = {"p50": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
                                 "max": float(lat.max()), "n": int(len(lat))}
        return out


class Ros1Node(NodeCore):
    """:class:`NodeCore` on rospy: subscribes the cloud and the image topics, looks poses up with a
    ``tf2_ros.Buffer``, publishes ``MarkerArray`` / ``PoseArray``. Call ``rospy.init_node`` first; the worker
    starts at once. ``ros``: :func:`runtime.ros.import_ros1`'s namespace (imported when ``None``)."""

    def __init__(self, pipeline: Pipeline, config: Ros1NodeConfig | None = None, ros: Any = None) -> None:
        from . import import_ros1

        self.ros = ros if ros is not None else import_ros1()
        cfg = config or Ros1NodeConfig()
        names = [c.name for c in pipeline.rig.cameras]
        topics = cfg.resolved_camera_topics(names) if pipeline.camera_on and cfg.enable_cameras else []
        super().__init__(pipeline, cfg, self._lookup, self._send, len(topics))
        rospy, msgs = self.ros.rospy, self.ros
        self.tf_buffer = self.ros.tf2_ros.Buffer()
        self.tf_listener = self.ros.tf2_ros.TransformListener(self.tf_buffer)
        self.pub_markers = rospy.Publisher(cfg.markers_topic, msgs.visualization_msgs.MarkerArray, queue_size=2)
        self.pub_poses = rospy.Publisher(cfg.poses_topic, msgs.geometry_msgs.PoseArray, queue_size=2)
        self.subscribers = [rospy.Subscriber(cfg.lidar_topic, msgs.sensor_msgs.PointCloud2, self.on_cloud,
                                             queue_size=cfg.queue_size, buff_size=1 << 25, tcp_nodelay=True)]
        for k, pair in enumerate(topics):
            for kind, topic in enumerate(pair):
                self.subscribers.append(rospy.Subscriber(topic, msgs.sensor_msgs.Image,
                                                         functools.partial(self.on_image, k, kind),
                                                         queue_size=cfg.image_buffer, buff_size=1 << 24,
                                                         tcp_nodelay=True))
        logger.info("ros1 node: %s + %d camera pairs -> %s, %s (frame %s)", cfg.lidar_topic, len(topics),
                    self.pub_markers.resolved_name, self.pub_poses.resolved_name, cfg.world_frame)
        self.start()

    def close(self, timeout: float = 5.0) -> None:
        """Unsubscribe, then stop the worker."""
        for s in getattr(self, "subscribers", []):
            s.unregister()
        super().close(timeout)

    def _lookup(self, frame: str, stamp: Any, timeout: float) -> np.ndarray:
        rospy, tf2 = self.ros.rospy, self.ros.tf2_ros
        try:
            tf = self.tf_buffer.lookup_transform(self.config.world_frame, frame, stamp, rospy.Duration(timeout))
            tr, q = tf.transform.translation, tf.transform.rotation
            return pose_to_se3(np.array([tr.x, tr.y, tr.z]), np.array([q.x, q.y, q.z, q.w]))
        except (tf2.TransformException, ValueError) as exc:
            raise LookupError(f"{type(exc).__name__}: {exc}") from exc

    def _send(self, tracks: np.ndarray, stamp: Any) -> None:
        header = self.ros.std_msgs.Header(stamp=stamp, frame_id=self.config.world_frame)
        self.pub_markers.publish(self.marker_array(track_markers(tracks, self.config.marker_ns), header))
        poses = self.ros.geometry_msgs.PoseArray(header=header)
        for x, y, z, qx, qy, qz, qw in track_poses(tracks):
            poses.poses.append(self._pose_msg((x, y, z), (qx, qy, qz, qw)))
        self.pub_poses.publish(poses)

    def _pose_msg(self, position: Sequence[float], quaternion: Sequence[float]) -> Any:
        g = self.ros.geometry_msgs
        return g.Pose(position=g.Point(*(float(v) for v in position)),
                      orientation=g.Quaternion(*(float(v) for v in quaternion)))

    def marker_array(self, specs: list[MarkerSpec], header: Any) -> Any:
        """A ``MarkerArray``: a DELETEALL (the previous sweep's markers), then one marker per spec."""
        vm, g, s = self.ros.visualization_msgs, self.ros.geometry_msgs, self.ros.std_msgs
        out = vm.MarkerArray(markers=[vm.Marker(header=header, ns=self.config.marker_ns, action=MARKER_DELETEALL)])
        for m in specs:
            out.markers.append(vm.Marker(
                header=header, ns=m.ns, id=int(m.id), type=int(m.type), action=vm.Marker.ADD,
                pose=self._pose_msg(m.position, m.orientation), scale=g.Vector3(*m.scale),
                color=s.ColorRGBA(*(float(c) for c in m.color)), text=m.text,
                points=[g.Point(*p) for p in m.points]))
        return out


# ------------------------------------------------------------------------------------------------ CLI
def build_arg_parser() -> argparse.ArgumentParser:
    """``--export-dir``, ``--rig``, ``--variant``, ``--camera-mode``, ``--lidar-only``, ``--node-name`` and one
    ``--<field>`` per :class:`Ros1NodeConfig` field (``--camera-topics`` as JSON)."""
    p = argparse.ArgumentParser(prog="python -m runtime.ros.ros1_node", description=__doc__.split("\n\n")[0])
    p.add_argument("--export-dir", required=True, help="export.py's output (runtime.json + ONNX models)")
    p.add_argument("--rig", default=None, help="rig calibration JSON (default: runtime.calib.default_jackal_rig)")
    p.add_argument("--variant", default=None, choices=("fp32", "int8", "fp16"), help="model precision")
    p.add_argument("--camera-mode", default=None, choices=("sync", "async"), help="runtime.pipeline.camera_mode")
    p.add_argument("--lidar-only", action="store_true", help="camera branch off (no image subscriptions)")
    p.add_argument("--node-name", default="pedestrian_tracker")
    for f in dataclasses.fields(Ros1NodeConfig):
        p.add_argument("--" + f.name.replace("_", "-"), dest=f"cfg_{f.name}", default=None, metavar=f.name.upper(),
                       help=f"Ros1NodeConfig.{f.name} (default {f.default!r}; rosparam ~{f.name})")
    return p


def attach_console_log(level: int = logging.INFO) -> None:
    """rospy sends the root logger to a file only: show the runtime's log lines on stderr too."""
    log = logging.getLogger("runtime")
    if not any(getattr(h, "_runtime_console", False) for h in log.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("[%(name)s][%(levelname)s] %(message)s"))
        h._runtime_console = True  # type: ignore[attr-defined]
        log.addHandler(h)
    log.setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node on an export until ROS shuts down; returns the exit status."""
    from . import import_ros1

    ros = import_ros1()
    args = build_arg_parser().parse_args(ros.rospy.myargv(list(sys.argv if argv is None else ["x", *argv]))[1:])
    ros.rospy.init_node(args.node_name)
    attach_console_log()
    names = {f.name for f in dataclasses.fields(Ros1NodeConfig)}
    private = ros.rospy.get_param("~", {}) or {}
    cfg = config_from_params({k: v for k, v in private.items() if k in names})
    cli = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}
    cfg = config_from_params(cli, cfg)
    overrides = {"pipeline": {"camera_mode": args.camera_mode}} if args.camera_mode else None
    pipe = Pipeline.from_export(args.export_dir, rig=args.rig, variant=args.variant, overrides=overrides,
                                enable_camera=False if args.lidar_only else None)
    with pipe:
        node = Ros1Node(pipe, cfg, ros)
        ros.rospy.spin()
        node.close()
        logger.info("ros1 node stopped: %s", json.dumps(node.stats()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
