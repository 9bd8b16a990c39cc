"""Where a pipeline's steps go to be looked at: a ROS 2 bag in MCAP (:class:`McapBag`) and a live Foxglove
WebSocket view (:class:`LiveView`). Both publish the channels of :mod:`runtime.viz.ros2` (same topics, same ROS 2
messages, CDR-encoded), so a bag and the live view look the same in Foxglove.

Use::

    with McapBag("run.mcap", rig) as bag, LiveView(rig, port=8765) as live:
        for frame in frames:
            tracks = pipeline.step(frame)
            bag.write_step(frame, pipeline.last, tracks)
            live.write_step(frame, pipeline.last, tracks)

``rosbags`` (bag) and ``foxglove-sdk`` (live) are imported only when a sink is created.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import ros2

__all__ = ["step_messages", "McapBag", "LiveView"]

logger = logging.getLogger(__name__)

WORLD, LIDAR = "world", "lidar"


def _subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        return np.zeros((0, 4), np.float32)
    pts = pts[np.isfinite(pts[:, :3]).all(axis=1)]
    if len(pts) > max_points:
        pts = pts[:: -(-len(pts) // max_points)]
    return pts


def step_messages(ts: Any, frame: Any, last: Any, tracks: np.ndarray, rig: Any,
                  max_points: int = 30000) -> list[tuple[str, str, Any]]:
    """``[(topic, type, message)]`` of one step: cloud, detection and track markers, tracks, TF, camera images.

    ``frame``: the :class:`runtime.pipeline.Frame` stepped; ``last``: ``pipeline.last`` after that step, or
    ``None`` when the step ignored the frame (then only the tracks and TF are published); ``tracks``: its output.
    """
    t = float(frame.timestamp)
    pose = np.eye(4) if frame.pose is None else np.asarray(frame.pose, np.float64)
    out: list[tuple[str, str, Any]] = [("/tf", ros2.TOPICS["/tf"], ros2.tf_message(ts, t, pose, WORLD, LIDAR))]
    if frame.points is not None:
        out.append(("/lidar/points", ros2.TOPICS["/lidar/points"],
                    ros2.point_cloud2(ts, t, _subsample(frame.points, max_points), LIDAR)))
    if last is not None:
        fz = last.fusion
        boxes = {"lidar": last.lidar_boxes,
                 "camera": np.zeros((0, 7)) if last.conversion is None else last.conversion.boxes,
                 "fused": fz.boxes}
        out.append(("/detections/markers", ros2.TOPICS["/detections/markers"], ros2.box_markers(ts, t, boxes, LIDAR)))
        if frame.images is not None:
            for i, cam in enumerate(rig.cameras):
                img = frame.images[i] if i < len(frame.images) else None
                if isinstance(img, np.ndarray) and img.ndim == 3 and img.dtype == np.uint8:
                    b2 = last.boxes2d.get(i, (None, None))[0]
                    out.append((f"/{cam.name}/image/compressed", "sensor_msgs/msg/CompressedImage",
                                ros2.compressed_image(ts, t, img, b2, cam.name)))
    out.append(("/tracks/markers", ros2.TOPICS["/tracks/markers"], ros2.track_markers(ts, t, tracks, WORLD)))
    out.append(("/tracks", ros2.TOPICS["/tracks"], ros2.track_array(ts, t, tracks, WORLD)))
    return out


class McapBag:
    """A ROS 2 bag in the MCAP storage format (``rosbags``): a folder with ``metadata.yaml`` and ``<name>.mcap``.

    ``path`` is the bag folder; ``run.mcap`` is taken as the folder ``run`` (holding ``run/run.mcap``, the file
    Foxglove opens). It must not exist yet (rosbags refuses to overwrite). Message times are the sensor timestamps.
    """

    def __init__(self, path: str | Path, rig: Any, max_points: int = 30000) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        p = Path(path)
        self.path = p.with_suffix("") if p.suffix == ".mcap" else p
        self.rig, self.max_points = rig, int(max_points)
        self.ts = ros2.make_typestore()
        self._writer = Writer(self.path, version=8, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._static_done = False

    def _write(self, topic: str, typename: str, msg: Any, t: float) -> None:
        if topic not in self._conns:
            self._conns[topic] = self._writer.add_connection(topic, typename, typestore=self.ts)
        self._writer.write(self._conns[topic], int(round(t * 1e9)), self.ts.serialize_cdr(msg, typename))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def write_step(self, frame: Any, last: Any, tracks: np.ndarray) -> None:
        """Write one step's messages (see :func:`step_messages`); the rig's static TF with the first one."""
        t = float(frame.timestamp)
        if not self._static_done:
            self._write("/tf_static", ros2.TOPICS["/tf_static"], ros2.static_tfs(self.ts, t, self.rig, LIDAR), t)
            self._static_done = True
        for topic, typename, msg in step_messages(self.ts, frame, last, tracks, self.rig, self.max_points):
            self._write(topic, typename, msg, t)

    @property
    def mcap_file(self) -> Path:
        """The ``.mcap`` file inside the bag folder."""
        return self.path / f"{self.path.name}.mcap"

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            logger.info("wrote %s: %s", self.path, self.counts)

    def __enter__(self) -> "McapBag":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class LiveView:
    """A Foxglove WebSocket server (``foxglove-sdk``) publishing each step's channels while the pipeline runs.

    ``write_step`` never blocks: the step goes into a queue of ``queue_size`` entries, read by a publisher thread
    that builds, serialises and logs the messages; when the queue is full the oldest step is dropped (counted in
    ``dropped``). Without a connected client nothing is built. Binds ``host`` (loopback by default); ``port=0``
    picks a free port (``self.port``).
    """

    def __init__(self, rig: Any, port: int = 8765, host: str = "127.0.0.1", queue_size: int = 2,
                 max_points: int = 30000, backlog: int = 64) -> None:
        import foxglove

        self._fox = foxglove
        self.rig, self.max_points = rig, int(max_points)
        self.ts = ros2.make_typestore()
        self.server = foxglove.start_server(name="jackal-ped", host=host, port=int(port),
                                            message_backlog_size=int(backlog))
        self.port = int(self.server.port)
        self._channels: dict[str, Any] = {}
        for topic, typename in ros2.TOPICS.items():
            self._channel(topic, typename)
        for cam in rig.cameras:
            self._channel(f"/{cam.name}/image/compressed", "sensor_msgs/msg/CompressedImage")
        self.published = 0
        self.dropped = 0
        self.skipped_no_client = 0
        self._q: queue.Queue = queue.Queue(maxsize=max(1, int(queue_size)))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()
        logger.info("live view: ws://%s:%d (open it in Foxglove: Open connection -> Foxglove WebSocket)", host,
                    self.port)

    def _channel(self, topic: str, typename: str) -> Any:
        schema = self._fox.Schema(name=typename, encoding="ros2msg", data=ros2.msgdef(self.ts, typename).encode())
        ch = self._fox.Channel(topic, schema=schema, message_encoding="cdr")
        self._channels[topic] = (ch, typename)
        return ch

    @property
    def channels(self) -> list[str]:
        return sorted(self._channels)

    def has_client(self) -> bool:
        return any(ch.has_sinks() for ch, _ in self._channels.values())

    def write_step(self, frame: Any, last: Any, tracks: np.ndarray) -> None:
        """Hand one step to the publisher thread (never waits; a full queue drops its oldest step)."""
        if not self.has_client():
            self.skipped_no_client += 1
            return
        item = (frame, last, tracks.copy())
        while True:
            try:
                self._q.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def _run(self) -> None:
        static_sent = False
        while not self._stop.is_set():
            try:
                frame, last, tracks = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            t = float(frame.timestamp)
            msgs: Iterable = step_messages(self.ts, frame, last, tracks, self.rig, self.max_points)
            if not static_sent:
                msgs = [("/tf_static", ros2.TOPICS["/tf_static"], ros2.static_tfs(self.ts, t, self.rig, LIDAR)),
                        *msgs]
                static_sent = True
            for topic, typename, msg in msgs:
                ch, _ = self._channels.get(topic, (None, None))
                if ch is None:
                    ch = self._channel(topic, typename)
                ch.log(bytes(self.ts.serialize_cdr(msg, typename)), log_time=int(round(t * 1e9)))
            self.published += 1

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Wait until the queue is empty (tests); True when it is."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._q.empty():
                time.sleep(0.05)
                return True
            time.sleep(0.01)
        return False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for ch, _ in self._channels.values():
            ch.close()
        self.server.stop()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
