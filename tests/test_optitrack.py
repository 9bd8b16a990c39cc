"""OptiTrack auto-annotation on hand-made logs (the simulator end-to-end check lives in test_sim.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datasets.optitrack import MocapFormatError, OptiTrackConfig, annotate_scan, read_mocap_csv, refine_box
from runtime.iou import iou_3d
from runtime.transforms import rot_to_quat, rot_z

HEADER = "timestamp,body,x,y,z,qx,qy,qz,qw\n"
# _surface_points samples the box faces exactly, not through a LiDAR's discrete rays: no sampling margins.
EXACT = dict(face_margin_columns=0.0, length_margin=0.0)


def _row(t: float, body: str, pos, yaw: float = 0.0) -> str:
    q = rot_to_quat(rot_z(yaw))
    return f"{t},{body}," + ",".join(str(v) for v in [*pos, *q]) + "\n"


def _surface_points(box: np.ndarray, n: int = 4000, seed: int = 0) -> np.ndarray:
    """Points on the 4 vertical faces of a box (LiDAR frame)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.5, 0.5, (n, 2))
    face = rng.integers(0, 4, n)
    lx = np.where(face < 2, np.where(face == 0, 0.5, -0.5), u[:, 0]) * box[3]
    ly = np.where(face >= 2, np.where(face == 2, 0.5, -0.5), u[:, 0]) * box[4]
    z = box[2] + u[:, 1] * box[5]
    c, s = np.cos(box[6]), np.sin(box[6])
    return np.column_stack([box[0] + lx * c - ly * s, box[1] + lx * s + ly * c, z])


def test_end_to_end_on_a_synthetic_person(tmp_path: Path) -> None:
    cfg = OptiTrackConfig(**EXACT)
    robot_pos, robot_yaw = np.array([2.0, 1.0, 0.5]), 0.3  # LiDAR 0.5 m above the floor (world z = 0)
    person_world = np.array([6.0, 3.0])
    person_yaw_world = 1.0
    height = 1.78
    csv = tmp_path / "mocap.csv"
    csv.write_text(HEADER + _row(10.0, "jackal", robot_pos, robot_yaw)
                   + _row(10.005, "helmet1", [*person_world, height], person_yaw_world))
    mocap = read_mocap_csv(csv)
    # Ground truth in the LiDAR frame
    R = rot_z(-robot_yaw)
    c_l = R @ (np.array([*person_world, height / 2]) - robot_pos)
    gt = np.array([c_l[0], c_l[1], c_l[2], 0.35, 0.5, height, person_yaw_world - robot_yaw])
    out = annotate_scan(_surface_points(gt), 10.0, mocap, cfg)
    assert out is not None
    boxes, T = out
    assert len(boxes) == 1 and boxes.track_ids[0] == 0 and boxes.num_points[0] > 1000
    np.testing.assert_allclose(T[:3, 3], robot_pos, atol=1e-9)
    assert iou_3d(boxes.boxes, gt[None])[0, 0] > 0.95
    assert boxes.boxes[0, 5] == pytest.approx(height)  # tracked height kept


def test_refine_grows_unobserved_side_away_from_sensor() -> None:
    cfg = OptiTrackConfig(min_length=0.3, **EXACT)
    gt = np.array([5.0, 0.0, 0.4, 0.3, 0.5, 1.8, 0.0])
    pts = _surface_points(gt)
    front = pts[pts[:, 0] <= 4.86]  # only the face toward the sensor (x = 4.85)
    box, _ = refine_box(np.array([5.0, 0.0, 0.4, 1.0, 1.0, 1.8, 0.0]), front, cfg)
    assert box[3] == pytest.approx(0.3) and box[0] > 4.85 + 0.1  # grown away from the LiDAR at the origin


def test_refine_adds_the_lidar_sampling_margins() -> None:
    cfg = OptiTrackConfig(face_margin_columns=0.5, lidar_columns=1024, length_margin=0.05, mirror_far_side=False)
    gt = np.array([8.0, 0.0, 0.4, 0.6, 0.45, 1.8, 0.0])
    pts = _surface_points(gt)
    box, _ = refine_box(np.array([8.0, 0.0, 0.4, 1.0, 1.0, 1.8, 0.0]), pts, cfg)
    face = 0.5 * 2 * np.pi / 1024 * 8.0  # half a column spacing at 8 m, on each face
    span = np.ptp(pts[:, :2], axis=0)
    assert box[3] == pytest.approx(span[0] + 2 * face + 0.05)
    assert box[4] == pytest.approx(span[1] + 2 * face)
    assert box[:2] == pytest.approx(gt[:2], abs=1e-2)  # margins are symmetric: the centre stays


def test_sync_tolerance_rejects_far_pairs(tmp_path: Path) -> None:
    csv = tmp_path / "m.csv"
    csv.write_text(HEADER + _row(10.0, "jackal", [0, 0, 0.5]) + _row(10.0, "helmet1", [3, 0, 1.7]))
    mocap = read_mocap_csv(csv)
    assert annotate_scan(np.zeros((0, 3)), 10.5, mocap, OptiTrackConfig()) is None


def test_missing_body_is_named(tmp_path: Path) -> None:
    csv = tmp_path / "m.csv"
    csv.write_text(HEADER + _row(1.0, "helmet1", [3, 0, 1.7]))
    with pytest.raises(MocapFormatError, match="body 'jackal' not in mocap log"):
        annotate_scan(np.zeros((0, 3)), 1.0, read_mocap_csv(csv), OptiTrackConfig())


def test_out_of_order_and_malformed_rows_name_the_line(tmp_path: Path) -> None:
    csv = tmp_path / "m.csv"
    csv.write_text(HEADER + _row(2.0, "jackal", [0, 0, 0]) + _row(1.0, "jackal", [0, 0, 0]))
    with pytest.raises(MocapFormatError, match=r"m.csv:3: .*out of order"):
        read_mocap_csv(csv)
    csv.write_text(HEADER + "1.0,jackal,0,0\n")
    with pytest.raises(MocapFormatError, match=r"m.csv:2: expected 9 fields"):
        read_mocap_csv(csv)
    csv.write_text("t,body\n")
    with pytest.raises(MocapFormatError, match=r"m.csv:1: header"):
        read_mocap_csv(csv)


def test_annotate_sequence_writes_robot_and_kitti_labels(tmp_path: Path) -> None:
    from datasets.optitrack import annotate_sequence
    from datasets.robot_format import RobotSequence, RobotSequenceWriter
    from datasets.sample import Sample
    from runtime.calib import default_jackal_rig

    rig = default_jackal_rig(n_cameras=0)
    gt = np.array([4.0, 1.0, -0.5 + 0.9, 0.35, 0.5, 1.8, 0.2])
    pts = np.column_stack([_surface_points(gt), np.ones(4000)]).astype(np.float32)
    rows = HEADER
    with RobotSequenceWriter(tmp_path / "raw", "seq", rig) as w:
        for i in range(3):
            t = 1.0 + 0.1 * i
            w.write(Sample(sequence="seq", frame_id=f"{i:06d}", timestamp=t, points=pts))
            if i != 1:  # frame 1 has no mocap sample near it: rejected by the sync tolerance
                rows += _row(t, "jackal", [0, 0, 0.5]) + _row(t, "helmet1", [4.0, 1.0, 1.8], 0.2)
    (tmp_path / "m.csv").write_text(rows)
    T_rect = np.eye(4)
    counts = annotate_sequence(tmp_path / "raw" / "seq", tmp_path / "m.csv", tmp_path / "out",
                               cfg=OptiTrackConfig(**EXACT), kitti_calib_rect_from_lidar=T_rect)
    assert counts == {"labelled": 2, "rejected_unsynced": 1, "boxes": 2}
    out = RobotSequence(tmp_path / "out" / "seq")
    assert len(out) == 2 and iou_3d(out[0].boxes.boxes, gt[None])[0, 0] > 0.9
    assert len((tmp_path / "out" / "seq" / "label_2" / "000000.txt").read_text().split()) == 15


def _two_helmets(tmp_path: Path, a_xy, b_xy, height: float = 1.78):
    csv = tmp_path / "mocap.csv"
    csv.write_text(HEADER + _row(1.0, "jackal", [0.0, 0.0, 0.5]) + _row(1.0, "helmet_a", [*a_xy, height])
                   + _row(1.0, "helmet_b", [*b_xy, height]))
    return read_mocap_csv(csv)


def test_points_of_a_neighbour_go_to_the_nearest_helmet(tmp_path: Path) -> None:
    """Two people 0.55 m apart: each rough box holds part of the other, each refined box only its person."""
    cfg = OptiTrackConfig(cluster_cell=0.0, **EXACT)  # ownership alone
    ga = np.array([5.0, 0.0, 0.39, 0.35, 0.45, 1.78, 0.0])
    gb = np.array([5.0, 0.55, 0.39, 0.35, 0.45, 1.78, 0.0])
    pts = np.vstack([_surface_points(ga, seed=1), _surface_points(gb, seed=2)])
    boxes, _ = annotate_scan(pts, 1.0, _two_helmets(tmp_path, ga[:2], gb[:2]), cfg)
    assert iou_3d(boxes.boxes, np.stack([ga, gb])).diagonal().min() > 0.9


def test_a_wall_behind_a_person_is_cut_off_by_the_connectivity_step(tmp_path: Path) -> None:
    gt = np.array([5.0, 0.0, 0.39, 0.30, 0.45, 1.78, 0.0])
    rng = np.random.default_rng(3)
    wall = np.column_stack([np.full(3000, 5.38), rng.uniform(-2, 2, 3000), rng.uniform(-0.4, 1.5, 3000)])
    pts = np.vstack([_surface_points(gt), wall])
    mocap = _two_helmets(tmp_path, gt[:2], [20.0, 20.0])
    kept, _ = annotate_scan(pts, 1.0, mocap, OptiTrackConfig(**EXACT))
    merged, _ = annotate_scan(pts, 1.0, mocap, OptiTrackConfig(cluster_cell=0.0, **EXACT))
    assert iou_3d(kept.boxes[:1], gt[None])[0, 0] > 0.9
    assert iou_3d(merged.boxes[:1], gt[None])[0, 0] < 0.8  # without it the wall stretches the box
