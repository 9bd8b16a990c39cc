"""OptiTrack auto-annotation (the thesis's labelling tool): 3D pedestrian boxes from motion-capture helmets.

Pipeline per LiDAR scan:

1. **Synchronise** the scan with the mocap stream by timestamp: the nearest sample of each body, rejected when
   further than ``sync_tolerance`` seconds away.
2. Express each helmet in the **LiDAR frame** through the robot's tracked pose:
   ``p_lidar = (T_world_from_robot @ T_robot_from_lidar)^-1 @ p_world``.
3. A **rough box**: centred under the helmet, top at the helmet minus ``helmet_offset``, bottom on the floor
   (``-lidar_height`` in the LiDAR frame), so the height is the tracked height; fixed ``rough_length`` x
   ``rough_width``; yaw from the helmet's heading.
4. **Refine** length and width: shrink the box, in its own axes, until each face touches the outermost point
   of the person inside the rough box (floor points excluded); recompute the centre; keep the tracked height.
   A point inside several people's rough boxes belongs to the nearest helmet (in the ground plane), so a
   neighbour's arm does not widen a box; of the remaining points only the ground-plane connected components
   (occupancy grid of ``cluster_cell`` m, 8-connected) that reach within ``cluster_keep_radius`` of the helmet
   are kept, so a wall or cabinet just behind a person does not either (``cluster_cell = 0`` disables). The LiDAR sees only the near half of a person: with
   ``mirror_far_side`` the face away from the sensor is placed at least as far from the helmet as the near
   face (the helmet is above the body's centre); an extent still below ``min_length``/``min_width`` is grown
   on the side away from the sensor.

Mocap CSV (one row a body and time): ``timestamp,body,x,y,z,qx,qy,qz,qw`` -- seconds, world/mocap frame
metres, quaternion in ROS order (x, y, z, w).
"""
from __future__ import annotations

import csv
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from runtime.boxes import boxes_to_kitti_camera, limit_period, points_in_boxes
from runtime.transforms import invert_se3, pose_to_se3

from .sample import Boxes3D

__all__ = ["MocapFormatError", "MocapLog", "OptiTrackConfig", "read_mocap_csv", "annotate_scan",
           "refine_box", "kitti_label_lines"]

log = logging.getLogger(__name__)

MOCAP_COLUMNS = ["timestamp", "body", "x", "y", "z", "qx", "qy", "qz", "qw"]


class MocapFormatError(ValueError):
    """Malformed mocap CSV or missing body; the message names the file, line or body."""


@dataclass
class OptiTrackConfig:
    """Auto-annotation parameters (metres, seconds)."""

    robot_body: str = "jackal"
    helmet_prefix: str = "helmet"
    sync_tolerance: float = 0.02
    lidar_height: float = 0.50
    T_robot_from_lidar: list[list[float]] = field(default_factory=lambda: np.eye(4).tolist())
    helmet_offset: float = 0.0  # helmet marker height above the top of the head
    rough_length: float = 0.8
    rough_width: float = 0.8
    mirror_far_side: bool = True  # far face at least as far from the helmet as the near face
    cluster_cell: float = 0.10  # ground-plane connectivity cell (m); 0 = keep every point of the rough box
    cluster_keep_radius: float = 0.30  # keep components with a point this close to the helmet (x-y, m)
    floor_margin: float = 0.10  # points lower than floor + margin are floor, not person
    # The outermost LiDAR hits lie inside the body's true extent: each face moves out by this many column spacings
    # (2 pi / lidar_columns rad at the person's range), and the length by a further margin for the striding feet,
    # which the low beams sample sparsely. Chosen on the simulator val split (optitrack_check), confirmed on test.
    face_margin_columns: float = 0.5
    lidar_columns: int = 1024
    length_margin: float = 0.05
    min_points: int = 5
    min_length: float = 0.25
    min_width: float = 0.30


@dataclass
class MocapLog:
    """Per-body time series: ``times[body]`` (T,) sorted seconds, ``poses[body]`` (T, 4, 4) world frame."""

    times: dict[str, np.ndarray]
    poses: dict[str, np.ndarray]
    source: str = "<memory>"

    @property
    def bodies(self) -> list[str]:
        return sorted(self.times)

    def require(self, body: str) -> None:
        if body not in self.times:
            raise MocapFormatError(f"{self.source}: body {body!r} not in mocap log (bodies: {self.bodies})")

    def nearest(self, body: str, t: float, tol: float) -> np.ndarray | None:
        """Pose of ``body`` nearest time ``t`` within ``tol`` seconds, else None."""
        ts = self.times[body]
        i = int(np.searchsorted(ts, t))
        cands = [j for j in (i - 1, i) if 0 <= j < len(ts)]
        j = min(cands, key=lambda k: abs(ts[k] - t))
        return self.poses[body][j] if abs(ts[j] - t) <= tol else None


def read_mocap_csv(path: str | Path) -> MocapLog:
    """Read a mocap CSV (see module doc). Rows must be in time order per body; errors name file and line."""
    path = Path(path)
    rows: dict[str, list[tuple[float, np.ndarray]]] = {}
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != MOCAP_COLUMNS:
            raise MocapFormatError(f"{path}:1: header must be {','.join(MOCAP_COLUMNS)}, got {header}")
        for lineno, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(MOCAP_COLUMNS):
                raise MocapFormatError(f"{path}:{lineno}: expected {len(MOCAP_COLUMNS)} fields, got {len(row)}")
            try:
                t = float(row[0])
                vals = np.array([float(v) for v in row[2:]])
                T = pose_to_se3(vals[:3], vals[3:])
            except ValueError as exc:
                raise MocapFormatError(f"{path}:{lineno}: {exc}") from None
            series = rows.setdefault(row[1].strip(), [])
            if series and t <= series[-1][0]:
                raise MocapFormatError(f"{path}:{lineno}: timestamp {t} of body {row[1]!r} is not after "
                                       f"the previous one ({series[-1][0]}): rows out of order")
            series.append((t, T))
    return MocapLog(times={b: np.array([r[0] for r in s]) for b, s in rows.items()},
                    poses={b: np.stack([r[1] for r in s]) for b, s in rows.items()}, source=str(path))


def _rough_box(helmet_lidar: np.ndarray, cfg: OptiTrackConfig) -> np.ndarray:
    """Box from a helmet pose in the LiDAR frame: floor to head, fixed footprint, helmet heading."""
    top = helmet_lidar[2, 3] - cfg.helmet_offset
    floor = -cfg.lidar_height
    h = max(top - floor, 0.1)
    yaw = float(np.arctan2(helmet_lidar[1, 0], helmet_lidar[0, 0]))
    return np.array([helmet_lidar[0, 3], helmet_lidar[1, 3], floor + h / 2, cfg.rough_length, cfg.rough_width, h, yaw])


def refine_box(box: np.ndarray, points: np.ndarray, cfg: OptiTrackConfig) -> tuple[np.ndarray, int]:
    """Shrink ``box`` (7,) in its own x/y axes to the outermost person points inside it; returns (box, n_points).

    Keeps z and height. Faces move out by the sampling margins of ``cfg``; extents still below the minimum grow
    away from the sensor (the unobserved far side).
    """
    inside = points_in_boxes(points, box[None])[:, 0] & (points[:, 2] > -cfg.lidar_height + cfg.floor_margin)
    pts = _helmet_component(points[inside, :3], box, cfg)
    if len(pts) < cfg.min_points:
        return box.copy(), int(len(pts))
    c, s = np.cos(box[6]), np.sin(box[6])
    rel = pts[:, :2] - box[:2]
    local = np.column_stack([rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c])
    lo, hi = local.min(axis=0), local.max(axis=0)
    sensor_local = np.array([-box[0] * c - box[1] * s, box[0] * s - box[1] * c])  # LiDAR origin in box axes
    face_margin = cfg.face_margin_columns * (2 * np.pi / cfg.lidar_columns) * float(np.hypot(box[0], box[1]))
    for k, min_ext in enumerate((cfg.min_length, cfg.min_width)):
        if cfg.mirror_far_side:  # the box origin is the helmet: mirror the near face onto the unseen side
            if sensor_local[k] < (lo[k] + hi[k]) / 2:
                hi[k] = max(hi[k], -lo[k])
            else:
                lo[k] = min(lo[k], -hi[k])
        margin = face_margin + (cfg.length_margin / 2 if k == 0 else 0.0)
        lo[k] -= margin
        hi[k] += margin
        grow = min_ext - (hi[k] - lo[k])
        if grow > 0:
            if sensor_local[k] < (lo[k] + hi[k]) / 2:  # sensor on the low side: grow the high side
                hi[k] += grow
            else:
                lo[k] -= grow
    mid = (lo + hi) / 2
    out = box.copy()
    out[0] = box[0] + mid[0] * c - mid[1] * s
    out[1] = box[1] + mid[0] * s + mid[1] * c
    out[3], out[4] = hi - lo
    return out, int(len(pts))


def _helmet_component(pts: np.ndarray, box: np.ndarray, cfg: OptiTrackConfig) -> np.ndarray:
    """The points (M, 3) of the ground-plane connected components that reach the helmet column ``box[:2]``."""
    if cfg.cluster_cell <= 0 or len(pts) < cfg.min_points:
        return pts
    from scipy import ndimage

    rel = pts[:, :2] - box[:2]
    ij = np.floor((rel - rel.min(axis=0)) / cfg.cluster_cell).astype(np.int64)
    occ = np.zeros(ij.max(axis=0) + 1, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    labels, _ = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    lab = labels[ij[:, 0], ij[:, 1]]
    near = np.hypot(rel[:, 0], rel[:, 1]) < cfg.cluster_keep_radius
    if not near.any():
        return pts
    return pts[np.isin(lab, np.unique(lab[near]))]


def annotate_scan(points: np.ndarray, t: float, mocap: MocapLog, cfg: OptiTrackConfig,
                  helmets: Iterable[str] | None = None) -> tuple[Boxes3D, np.ndarray] | None:
    """Label one scan (``points`` (N, >=3) in the LiDAR frame, stamp ``t`` s).

    Returns (boxes with track ids = helmet index, T_world_from_lidar), or None when the robot pose is not within
    the sync tolerance (the scan is rejected). Helmets without a pose within tolerance are left out and logged.
    """
    mocap.require(cfg.robot_body)
    names = list(helmets) if helmets is not None else [b for b in mocap.bodies if b.startswith(cfg.helmet_prefix)]
    for name in names:
        mocap.require(name)
    robot = mocap.nearest(cfg.robot_body, t, cfg.sync_tolerance)
    if robot is None:
        return None
    T_world_lidar = robot @ np.asarray(cfg.T_robot_from_lidar, dtype=np.float64)
    T_lidar_world = invert_se3(T_world_lidar)
    rough, ids = [], []
    for idx, name in enumerate(names):
        helmet = mocap.nearest(name, t, cfg.sync_tolerance)
        if helmet is None:
            log.debug("t=%.3f: helmet %s out of sync tolerance", t, name)
            continue
        rough.append(_rough_box(T_lidar_world @ helmet, cfg))
        ids.append(idx)
    rough_boxes = np.array(rough).reshape(-1, 7)
    pts = np.asarray(points)
    owner = _point_owners(pts, rough_boxes)
    boxes, counts = [], []
    for k in range(len(rough_boxes)):
        box, n = refine_box(rough_boxes[k], pts[owner == k], cfg)
        box[6] = float(limit_period(box[6]))
        boxes.append(box)
        counts.append(n)
    return Boxes3D.create(np.array(boxes).reshape(-1, 7), track_ids=ids, num_points=counts), T_world_lidar


def _point_owners(points: np.ndarray, rough_boxes: np.ndarray) -> np.ndarray:
    """Per point, the index of the rough box it belongs to (nearest helmet in x-y among the boxes holding it),
    or -1 when it is in none."""
    owner = np.full(len(points), -1, dtype=np.int64)
    if not len(rough_boxes) or not len(points):
        return owner
    inside = points_in_boxes(points, rough_boxes)
    held = inside.any(axis=1)
    p = points[held]
    d = np.hypot(p[:, None, 0] - rough_boxes[None, :, 0], p[:, None, 1] - rough_boxes[None, :, 1])
    d[~inside[held]] = np.inf
    owner[held] = np.argmin(d, axis=1)
    return owner


def kitti_label_lines(boxes: Boxes3D, T_rect_from_lidar: np.ndarray) -> list[str]:
    """The labels as KITTI camera-frame label lines (2D box and alpha unknown: -1 / -10)."""
    hwl, loc, ry = boxes_to_kitti_camera(boxes.boxes, T_rect_from_lidar)
    return [f"{c} 0.00 0 -10 -1 -1 -1 -1 {h[0]:.4f} {h[1]:.4f} {h[2]:.4f} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {r:.4f}"
            for c, h, p, r in zip(boxes.classes, hwl, loc, ry)]



def annotate_sequence(seq_dir: str | Path, mocap_csv: str | Path, out_root: str | Path,
                      cfg: OptiTrackConfig | None = None, kitti_calib_rect_from_lidar: np.ndarray | None = None,
                      ) -> dict[str, int]:
    """Label every scan of a robot-format sequence from a mocap CSV and write a labelled copy.

    The copy goes to ``out_root/<sequence name>`` in the robot format, with 3D labels and the mocap-derived
    robot pose; with ``kitti_calib_rect_from_lidar`` (4 x 4) KITTI camera-frame labels are written as well, to
    ``out_root/<sequence name>/label_2/<frame_id>.txt``. Returns counts: frames labelled, scans rejected by
    the sync tolerance, boxes written.
    """
    from .robot_format import RobotSequence, RobotSequenceWriter

    cfg = cfg or OptiTrackConfig()
    seq = RobotSequence(seq_dir)
    mocap = read_mocap_csv(mocap_csv)
    name = Path(seq_dir).name
    counts = {"labelled": 0, "rejected_unsynced": 0, "boxes": 0}
    kitti_dir = Path(out_root) / name / "label_2"
    with RobotSequenceWriter(out_root, name, seq.rig) as writer:
        for sample in seq:
            out = annotate_scan(sample.points, sample.timestamp, mocap, cfg)
            if out is None:
                counts["rejected_unsynced"] += 1
                continue
            sample.boxes, sample.T_world_from_lidar = out
            writer.write(sample)
            counts["labelled"] += 1
            counts["boxes"] += len(sample.boxes)
            if kitti_calib_rect_from_lidar is not None:
                kitti_dir.mkdir(parents=True, exist_ok=True)
                lines = kitti_label_lines(sample.boxes, kitti_calib_rect_from_lidar)
                (kitti_dir / f"{sample.frame_id}.txt").write_text("".join(line + "\n" for line in lines))
    if counts["rejected_unsynced"]:
        log.warning("%s: %d scans had no robot pose within %.3f s and were not labelled", seq_dir,
                    counts["rejected_unsynced"], cfg.sync_tolerance)
    return counts


def main(argv: list[str] | None = None) -> None:
    """``python -m datasets.optitrack SEQ_DIR MOCAP_CSV OUT_ROOT [--robot-body jackal] [--tolerance 0.02]``."""
    import argparse

    ap = argparse.ArgumentParser(description="Auto-annotate a robot-format sequence from an OptiTrack CSV.")
    ap.add_argument("seq_dir", type=Path)
    ap.add_argument("mocap_csv", type=Path)
    ap.add_argument("out_root", type=Path)
    ap.add_argument("--robot-body", default=OptiTrackConfig.robot_body)
    ap.add_argument("--helmet-prefix", default=OptiTrackConfig.helmet_prefix)
    ap.add_argument("--tolerance", type=float, default=OptiTrackConfig.sync_tolerance)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = OptiTrackConfig(robot_body=args.robot_body, helmet_prefix=args.helmet_prefix, sync_tolerance=args.tolerance)
    log.info("result: %s", annotate_sequence(args.seq_dir, args.mocap_csv, args.out_root, cfg))


if __name__ == "__main__":
    main()
