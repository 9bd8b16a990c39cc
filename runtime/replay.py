"""Replay frames through :class:`runtime.pipeline.Pipeline`: tracks CSV, bird's-eye-view images, latency.

:func:`replay` takes any iterable of ``(frame_id, Frame)``, e.g. the robot's own driver loop. The command line
that reads recordings from disk (robot-format sequences, rosbags) is :mod:`datasets.replay`
(``python -m datasets.replay``), since reading files is ``datasets``' job and ``runtime`` imports neither
``datasets`` nor ``models``.

Output in ``out_dir``:

* ``tracks.csv``: one row per reported track and frame: ``frame, frame_id, timestamp`` (s), ``id``,
  ``x, y, z, l, w, h, yaw`` (world frame = the frames' pose frame, m / rad, z at the box centre),
  ``vx, vy`` (m/s, world frame), ``confidence``.
* ``bev/<frame_id>.png`` (or ``bev.mp4`` with ``video=True``): the world frame seen from above, centred on the
  robot, x to the right and y up; LiDAR points grey, the robot a white triangle, detections thin (LiDAR green,
  camera blue), tracks filled boxes coloured by id with their id, velocity arrow and a trail of past centres.
* ``summary.json``: frames, skips, per-module latency (ms).
"""
from __future__ import annotations

import csv
import json
import logging
from collections import deque
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np

from .boxes import bev_corners
from .fusion import SOURCE_LIDAR
from .pipeline import Frame, Pipeline
from .style import id_rgb
from .transforms import apply_se3

__all__ = ["CSV_COLUMNS", "BevRenderer", "TrackCsv", "id_colour", "replay"]

logger = logging.getLogger(__name__)

CSV_COLUMNS = ("frame", "frame_id", "timestamp", "id", "x", "y", "z", "l", "w", "h", "yaw", "vx", "vy",
               "confidence")


def id_colour(track_id: int) -> tuple[int, int, int]:
    """A distinct, stable BGR colour per id (:func:`runtime.style.id_rgb`, 0-255)."""
    r, g, b = id_rgb(track_id)
    return int(b * 255), int(g * 255), int(r * 255)


class BevRenderer:
    """Bird's-eye-view images of the world frame around the robot.

    Args:
        range_m: half-width of the view (m); the robot is at the centre.
        size_px: image side (px).
        trail: past track centres kept per id.
    """

    def __init__(self, range_m: float = 12.0, size_px: int = 800, trail: int = 30) -> None:
        self.range_m, self.size = float(range_m), int(size_px)
        self.res = 2.0 * self.range_m / self.size  # m / px
        self.trail_len = int(trail)
        self.trails: dict[int, deque[tuple[float, float]]] = {}

    def _px(self, xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """World ``(..., 2)`` metres -> pixel ``(..., 2)`` float (u right = +x, v down = -y)."""
        d = (np.asarray(xy, dtype=np.float64) - centre) / self.res
        return np.stack([self.size / 2 + d[..., 0], self.size / 2 - d[..., 1]], axis=-1)

    def _grid(self, img: np.ndarray, centre: np.ndarray) -> None:
        """Faint 1 m grid lines, brighter every 5 m."""
        for axis in (0, 1):
            lo = np.floor(centre[axis] - self.range_m)
            for v in np.arange(lo, centre[axis] + self.range_m + 1.0):
                p = self._px(np.array([v, v]), centre)
                c = (60, 60, 60) if int(v) % 5 == 0 else (32, 32, 32)
                if axis == 0:
                    cv2.line(img, (int(p[0]), 0), (int(p[0]), self.size), c, 1)
                else:
                    cv2.line(img, (0, int(p[1])), (self.size, int(p[1])), c, 1)

    def _points(self, img: np.ndarray, points_world: np.ndarray | None, centre: np.ndarray, floor_z: float) -> None:
        if points_world is None or len(points_world) == 0:
            return
        p = points_world[points_world[:, 2] > floor_z + 0.1]  # drop the floor returns
        uv = np.rint(self._px(p[:, :2], centre)).astype(np.int64)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < self.size) & (uv[:, 1] >= 0) & (uv[:, 1] < self.size)
        img[uv[ok, 1], uv[ok, 0]] = (150, 150, 150)

    def _boxes(self, img: np.ndarray, boxes: np.ndarray, centre: np.ndarray, colour: tuple[int, int, int],
               thickness: int) -> None:
        if len(boxes):
            polys = np.rint(self._px(bev_corners(boxes), centre)).astype(np.int32)
            cv2.polylines(img, list(polys), True, colour, thickness, cv2.LINE_AA)

    def _robot(self, img: np.ndarray, pose: np.ndarray, centre: np.ndarray) -> None:
        tri = apply_se3(pose, np.array([[0.4, 0.0, 0.0], [-0.25, 0.22, 0.0], [-0.25, -0.22, 0.0]]))[:, :2]
        cv2.fillPoly(img, [np.rint(self._px(tri, centre)).astype(np.int32)], (255, 255, 255), cv2.LINE_AA)

    def _tracks(self, img: np.ndarray, tracks: np.ndarray, centre: np.ndarray) -> None:
        live = set()
        for tr in tracks:
            tid = int(tr["id"])
            live.add(tid)
            col = id_colour(tid)
            trail = self.trails.setdefault(tid, deque(maxlen=self.trail_len))
            trail.append((float(tr["box"][0]), float(tr["box"][1])))
            pts = np.rint(self._px(np.array(trail), centre)).astype(np.int32)
            cv2.polylines(img, [pts], False, col, 1, cv2.LINE_AA)
            poly = np.rint(self._px(bev_corners(tr["box"][None]), centre)).astype(np.int32)
            cv2.fillPoly(img, list(poly), col, cv2.LINE_AA)
            c = self._px(tr["box"][:2], centre)
            tip = self._px(tr["box"][:2] + tr["velocity"][:2], centre)  # 1 s ahead
            cv2.arrowedLine(img, tuple(int(v) for v in c), tuple(int(v) for v in tip), col, 1, cv2.LINE_AA)
            cv2.putText(img, str(tid), (int(c[0]) + 6, int(c[1]) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1,
                        cv2.LINE_AA)
        for tid in [t for t in self.trails if t not in live]:
            del self.trails[tid]

    def render(self, pose: np.ndarray, points_lidar: np.ndarray | None, tracks: np.ndarray,
               lidar_dets_world: np.ndarray, camera_dets_world: np.ndarray, floor_z: float,
               caption: str = "") -> np.ndarray:
        """One ``(size, size, 3)`` BGR image. ``pose``: ``T_world_from_lidar``; detections in the world frame;
        ``floor_z``: world height of the floor (m), points below ``floor_z + 0.1`` are not drawn."""
        img = np.zeros((self.size, self.size, 3), np.uint8)
        centre = np.asarray(pose, dtype=np.float64)[:2, 3]
        self._grid(img, centre)
        pts = None if points_lidar is None or len(points_lidar) == 0 else apply_se3(pose, points_lidar[:, :3])
        self._points(img, pts, centre, floor_z)
        self._boxes(img, lidar_dets_world, centre, (0, 200, 0), 1)
        self._boxes(img, camera_dets_world, centre, (255, 120, 0), 1)
        self._tracks(img, tracks, centre)
        self._robot(img, pose, centre)
        cv2.putText(img, caption, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1, cv2.LINE_AA)
        return img


class TrackCsv:
    """``tracks.csv`` writer (:data:`CSV_COLUMNS`)."""

    def __init__(self, path: Path) -> None:
        self._fh = open(path, "w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(CSV_COLUMNS)
        self.rows = 0

    def write(self, frame: int, frame_id: str, timestamp: float, tracks: np.ndarray) -> None:
        for tr in tracks:
            b, v = tr["box"], tr["velocity"]
            self._w.writerow([frame, frame_id, repr(float(timestamp)), int(tr["id"]),
                              *(f"{x:.4f}" for x in b), f"{v[0]:.4f}", f"{v[1]:.4f}", f"{tr['confidence']:.4f}"])
            self.rows += 1

    def close(self) -> None:
        self._fh.close()


# --------------------------------------------------------------------------------------------- replay


class _BevSink:
    """Writes the BEV images as PNGs (``out/bev/<frame_id>.png``) or one mp4 (``out/bev.mp4``)."""

    def __init__(self, out: Path, video: bool, size: int, fps: float) -> None:
        self.out, self.writer = out, None
        if video:
            self.writer = cv2.VideoWriter(str(out / "bev.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (size, size))
            if not self.writer.isOpened():
                logger.warning("replay: cannot open an mp4 writer; writing PNGs instead")
                self.writer = None
        if self.writer is None:
            (out / "bev").mkdir(parents=True, exist_ok=True)

    def write(self, frame_id: str, img: np.ndarray) -> None:
        if self.writer is not None:
            self.writer.write(img)
        elif not cv2.imwrite(str(self.out / "bev" / f"{frame_id}.png"), img):
            raise OSError(f"could not write {self.out / 'bev' / f'{frame_id}.png'}")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


def replay(frames: Iterable[tuple[str, Frame]], pipeline: Pipeline, out_dir: str | Path, bev: bool = True,
           video: bool = False, bev_range: float = 12.0, bev_size: int = 800, fps: float = 10.0,
           sinks: Sequence[Any] = ()) -> dict[str, Any]:
    """Run ``pipeline`` over ``frames`` (``(frame_id, Frame)``); write ``tracks.csv``, the BEV images and
    ``summary.json`` into ``out_dir``. Returns the summary (frames, track rows, skips, latency in ms).

    ``sinks``: objects with ``write_step(frame, pipeline.last or None, tracks)``, e.g. :class:`runtime.viz.sinks.
    McapBag` and :class:`runtime.viz.sinks.LiveView`, called after every step."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_out = TrackCsv(out / "tracks.csv")
    sink = _BevSink(out, video, bev_size, fps) if bev else None
    renderer = BevRenderer(bev_range, bev_size)
    n = 0
    try:
        for n, (fid, frame) in enumerate(frames, start=1):
            before = pipeline.last
            tracks = pipeline.step(frame)
            csv_out.write(n - 1, fid, frame.timestamp, tracks)
            for s in sinks:
                s.write_step(frame, pipeline.last if pipeline.last is not before else None, tracks)
            if sink is not None:
                sink.write(fid, _render(renderer, pipeline, frame, tracks, pipeline.last is not before, fid))
    finally:
        csv_out.close()
        if sink is not None:
            sink.close()
    summary = {"frames": n, "track_rows": csv_out.rows, "skips": dict(pipeline.skips),
               "camera_skips": {k: dict(v) for k, v in pipeline.camera_skips.items() if v},
               "latency_ms": pipeline.latency(), "lidar": pipeline.lidar_on, "camera": pipeline.camera_on}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _render(renderer: BevRenderer, pipeline: Pipeline, frame: Frame, tracks: np.ndarray, fresh: bool,
            fid: str) -> np.ndarray:
    """The BEV image of one step (``fresh``: the step ran, so ``pipeline.last`` belongs to this frame)."""
    pose = np.eye(4) if frame.pose is None else np.asarray(frame.pose, dtype=np.float64)
    dets = pipeline.last.fusion if fresh and pipeline.last is not None else None
    empty = np.zeros((0, 7))
    lid = dets.boxes_world[dets.source == SOURCE_LIDAR] if dets is not None else empty
    cam = dets.boxes_world[dets.source != SOURCE_LIDAR] if dets is not None else empty
    pts = frame.points if frame.points is not None and np.ndim(frame.points) == 2 else None
    if pts is not None:
        pts = pts[np.isfinite(pts[:, :3]).all(axis=1)]
    caption = f"{fid}  t={frame.timestamp:.2f}s  tracks={len(tracks)}" + ("" if fresh else "  (frame ignored)")
    return renderer.render(pose, pts, tracks, lid, cam, pose[2, 3] - pipeline.rig.lidar_height, caption)
