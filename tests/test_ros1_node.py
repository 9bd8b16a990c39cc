"""runtime.ros: the rospy-free conversions and node logic, and the ROS 1 node against a real roscore.

The conversion and :class:`NodeCore` tests need no ROS. ``test_node_against_roscore`` (skipped when rospy /
tf2_ros / the message packages or ``roscore`` are missing: ``scripts/setup_ros1.sh``) starts ``roscore`` on a free
loopback port, runs the node (``Ros1Node`` around a pipeline with fake detectors) in one process and a player in
another that publishes 20 synthetic sweeps at 10 Hz (people as box-shaped point clusters on a floor, clouds in
four layouts and one malformed, five RGB-D cameras at 5 Hz in five encodings, one of them unsupported, TF
missing for four sweeps), and checks that the published tracks equal ``Pipeline.step`` run directly on the same
frames by an identical fresh pipeline. rospy is imported only in those child processes.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import xmlrpc.client
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import ndimage

from runtime.calib import default_jackal_rig
from runtime.config import RuntimeConfig
from runtime.pipeline import Frame, Pipeline
from runtime.ros import ros1_available
from runtime.ros.convert import (MARKER_ARROW, MARKER_CUBE, MARKER_TEXT, ConversionError, ImageSpec, PointFieldSpec,
                                 CloudSpec, cloud_to_points, depth_to_image, image_to_depth, image_to_rgb,
                                 points_to_cloud, quaternion_to_yaw, rgb_to_image, track_markers, track_poses)
from runtime.ros.ros1_node import NodeCore, Ros1NodeConfig, config_from_params
from runtime.tracker import TRACK_DTYPE
from runtime.transforms import apply_se3, invert_se3, make_se3, rot_z

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

# ------------------------------------------------------------------------------------------------ the world
W, H = 160, 120                      # camera images (px); the rig is calibrated for this size
N_SWEEPS, T0_NS, DT_NS = 20, 100 * 10**9, 100_000_000   # 20 sweeps at 10 Hz from t = 100 s
CAM_OFFSET_NS = 12_000_000           # camera stamps 12 ms after the sweep's (within sync_tolerance)
NO_TF = (0, 10, 11, 12)              # sweeps whose TF is never published
BAD_CLOUD = 9                        # sweep whose cloud has no z field
LIDAR_FRAME, WORLD_FRAME, LIDAR_TOPIC = "os_sensor", "odom", "/ouster/points"
BOX2D = (60, 20, 100, 110)           # the red person in every camera image (x1 y1 x2 y2 px)
COLOUR_ENC = ("rgb8", "bgr8", "rgba8", "yuv422", "rgb8")   # per camera; yuv422 is not supported
DEPTH_ENC = ("16UC1", "16UC1", "mono16", "16UC1", "32FC1")
PEOPLE = np.array([[6.0, 2.5, 0.3, 0.0], [8.0, -1.5, -0.2, 0.3], [5.0, -2.0, 0.1, -0.3]])  # x y vx vy (world)


def rig():
    return default_jackal_rig(width=W, height=H)


def stamp(k: int, offset_ns: int = 0) -> tuple[int, int]:
    ns = T0_NS + k * DT_NS + offset_ns
    return ns // 10**9, ns % 10**9


def stamp_sec(k: int) -> float:
    secs, nsecs = stamp(k)
    return float(secs) + float(nsecs) / 1e9  # as rospy.Time.to_sec


def robot_pose(k: int) -> np.ndarray:
    """T_world_from_lidar: the LiDAR 0.5 m above the floor, driving +x at 0.3 m/s while turning 0.05 rad/s."""
    t = k * DT_NS / 1e9
    return make_se3(rot_z(0.2 + 0.05 * t), np.array([1.0 + 0.3 * t, 0.5, 0.5]))


def sweep_points(k: int) -> np.ndarray:
    """``(N, 4)`` float32 LiDAR-frame points: a floor grid and three 0.5 x 0.5 x 1.7 m people (N divisible by 4)."""
    gx, gy = np.meshgrid(np.arange(-5.0, 15.0, 0.5), np.arange(-10.0, 10.0, 0.5))
    floor = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size), np.full(gx.size, 0.1)])
    t = k * DT_NS / 1e9
    u = np.linspace(-0.25, 0.25, 5)
    bx, by, bz = np.meshgrid(u, u, np.linspace(0.05, 1.7, 12))
    people = [np.column_stack([bx.ravel() + x + vx * t, by.ravel() + y + vy * t, bz.ravel(),
                               np.full(bx.size, 0.6)]) for x, y, vx, vy in PEOPLE]
    world = np.vstack([floor] + people)
    local = apply_se3(invert_se3(robot_pose(k)), world[:, :3])
    return np.column_stack([local, world[:, 3]]).astype(np.float32)


def camera_images(k: int, cam: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB ``(H, W, 3)`` (noise with R < 200, the person red) and depth mm (wall 4 m, person 2 m)."""
    rng = np.random.default_rng(1000 * k + cam)
    rgb = rng.integers(0, 150, (H, W, 3), dtype=np.uint8)
    x1, y1, x2, y2 = BOX2D
    rgb[y1:y2, x1:x2] = (255, 0, 0)
    depth = np.full((H, W), 4000, np.uint16)
    depth[y1:y2, x1 + 4:x2 - 4] = 2000
    return rgb, depth


def cloud_spec(k: int) -> CloudSpec:
    """Sweep ``k``'s cloud: packed little-endian, big-endian, Ouster-like (48-byte points, 4 rows, padded rows),
    without intensity, in turn; sweep :data:`BAD_CLOUD` without a z field."""
    pts = sweep_points(k)
    layout = k % 4
    if layout == 0 or k == BAD_CLOUD:
        spec = points_to_cloud(pts)
    elif layout == 1:
        spec = points_to_cloud(pts, big_endian=True)
    elif layout == 2:
        spec = points_to_cloud(pts, point_step=48, intensity_offset=16, height=4, row_pad=16)
    else:
        spec = points_to_cloud(pts[:, :3])
    if k == BAD_CLOUD:
        spec.fields = [f for f in spec.fields if f.name != "z"]
    return spec


def expected_frame(k: int) -> Frame:
    """What the node should hand the pipeline for sweep ``k`` (built from the world, not from the messages)."""
    pts = sweep_points(k)
    pts = None if k == BAD_CLOUD else (pts[:, :3] if k % 4 == 3 else pts)
    images = depths = None
    if k % 2 == 0:
        pairs = [camera_images(k, c) for c in range(5)]
        images = [None if COLOUR_ENC[c] == "yuv422" else pairs[c][0] for c in range(5)]
        depths = [pairs[c][1] for c in range(5)]
    return Frame(stamp_sec(k), pts, images, depths, None if k in NO_TF else robot_pose(k))


class ClusterDet3D:
    """Oracle LiDAR detector: points above the floor, 0.25 m BEV cells, 8-connected clusters -> boxes, score 0.9."""

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        above = points[points[:, 2] > -0.35]
        if not len(above):
            return np.zeros((0, 7)), np.zeros(0)
        cells = np.floor(above[:, :2] / 0.25).astype(int)
        lo = cells.min(0)
        grid = np.zeros(tuple(cells.max(0) - lo + 1), bool)
        grid[tuple((cells - lo).T)] = True
        labels, n = ndimage.label(grid, structure=np.ones((3, 3)))
        lab = labels[tuple((cells - lo).T)]
        boxes = []
        for i in range(1, n + 1):
            p = above[lab == i, :3].astype(np.float64)
            mn, mx = p.min(0), p.max(0)
            boxes.append([*((mn + mx) / 2), *(mx - mn), 0.0])
        return np.array(boxes).reshape(-1, 7), np.full(len(boxes), 0.9)


class RedDet2D:
    """Oracle camera detector: the bounding box of the saturated red pixels (so a channel swap loses it)."""

    def __init__(self) -> None:
        self.found: list[bool] = []  # per image of the last call: the person was seen

    def __call__(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for im in images:
            ys, xs = np.nonzero((im[:, :, 0] > 200) & (im[:, :, 1] < 60) & (im[:, :, 2] < 60))
            if len(xs):
                out.append((np.array([[xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0]]), np.array([0.9])))
            else:
                out.append((np.zeros((0, 4)), np.zeros(0)))
        self.found = [len(b) > 0 for b, _ in out]
        return out


def make_pipeline() -> Pipeline:
    return Pipeline.from_config(dataclasses.asdict(RuntimeConfig()), rig(), ClusterDet3D(), RedDet2D())


def node_config(**kw: object) -> Ros1NodeConfig:
    return config_from_params({"world_frame": WORLD_FRAME, "lidar_topic": LIDAR_TOPIC, **kw})


# ------------------------------------------------------------------------------------------------ clouds
def _struct_cloud(rows: list[tuple], fmt: str, fields: list[PointFieldSpec], big: bool, step: int) -> CloudSpec:
    """A cloud packed by hand with ``struct`` (an independent reference for the decoder)."""
    data = b"".join(struct.pack(fmt, *r).ljust(step, b"\0") for r in rows)
    return CloudSpec(fields=fields, height=1, width=len(rows), point_step=step, row_step=step * len(rows),
                     is_bigendian=big, data=data)


XYZI = [PointFieldSpec("x", 0, 7), PointFieldSpec("y", 4, 7), PointFieldSpec("z", 8, 7),
        PointFieldSpec("intensity", 12, 7)]
ROWS = [(1.5, -2.0, 0.25, 7.0), (3.0, 4.0, -1.0, 0.5)]


@pytest.mark.parametrize("big", [False, True])
def test_cloud_struct_packed_either_byte_order(big: bool) -> None:
    spec = _struct_cloud(ROWS, (">" if big else "<") + "ffff", XYZI, big, 16)
    pts = cloud_to_points(spec)
    assert pts.dtype == np.float32 and pts.shape == (2, 4)
    np.testing.assert_array_equal(pts, np.array(ROWS, np.float32))


def test_cloud_ouster_layout_other_point_step_and_types() -> None:
    """Ouster-like 48-byte points: x y z f32, t u32, intensity u16 at 20, ring u16, range u32; padded rows."""
    fields = [PointFieldSpec("x", 0, 7), PointFieldSpec("y", 4, 7), PointFieldSpec("z", 8, 7),
              PointFieldSpec("t", 16, 6), PointFieldSpec("intensity", 20, 4), PointFieldSpec("ring", 22, 4),
              PointFieldSpec("range", 24, 6)]
    rows = [(1.0, 2.0, 3.0, 99, 300, 5, 1234), (-1.0, 0.5, 0.0, 7, 12, 6, 99)]
    row = b"".join(struct.pack("<fff4xIHHI", *r).ljust(48, b"\0") for r in rows)
    spec = CloudSpec(fields=fields, height=2, width=2, point_step=48, row_step=96 + 8, is_bigendian=False,
                     data=(row + b"\xff" * 8) * 2)
    pts = cloud_to_points(spec)
    np.testing.assert_array_equal(pts, np.array([[1, 2, 3, 300], [-1, 0.5, 0, 12]] * 2, np.float32))


def test_cloud_float64_xyz_and_round_trips() -> None:
    spec = _struct_cloud([(1.25, -3.5, 0.5)], "<ddd",
                         [PointFieldSpec("x", 0, 8), PointFieldSpec("y", 8, 8), PointFieldSpec("z", 16, 8)], False, 24)
    np.testing.assert_array_equal(cloud_to_points(spec), [[1.25, -3.5, 0.5]])
    pts = sweep_points(3)
    for kw in ({}, {"big_endian": True}, {"point_step": 48, "intensity_offset": 16, "height": 4, "row_pad": 16}):
        np.testing.assert_array_equal(cloud_to_points(points_to_cloud(pts, **kw)), pts)


def test_cloud_without_intensity_is_passed_on_as_xyz() -> None:
    spec = _struct_cloud([r[:3] for r in ROWS], "<fff", XYZI[:3], False, 16)
    pts = cloud_to_points(spec)
    assert pts.shape == (2, 3)
    np.testing.assert_array_equal(pts, np.array(ROWS, np.float32)[:, :3])


def test_empty_cloud() -> None:
    assert cloud_to_points(_struct_cloud([], "<ffff", XYZI, False, 16)).shape == (0, 4)


@pytest.mark.parametrize("change, match", [
    (lambda c: setattr(c, "fields", c.fields[:2]), "no field"),
    (lambda c: setattr(c, "data", c.data[:-1]), "needs? "),
    (lambda c: setattr(c, "fields", [*c.fields[:3], PointFieldSpec("intensity", 12, 9)]), "datatype"),
    (lambda c: setattr(c, "fields", [*c.fields[:3], PointFieldSpec("intensity", 14, 7)]), "does not fit"),
    (lambda c: setattr(c, "point_step", 0), "point_step"),
    (lambda c: setattr(c, "row_step", 8), "row_step"),
])
def test_bad_clouds_raise_bad_cloud(change, match: str) -> None:
    spec = _struct_cloud(ROWS, "<ffff", XYZI, False, 16)
    change(spec)
    with pytest.raises(ConversionError, match=match) as err:
        cloud_to_points(spec)
    assert err.value.kind == "bad_cloud"


# ------------------------------------------------------------------------------------------------ images
@pytest.mark.parametrize("enc", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_colour_encodings_give_rgb(enc: str) -> None:
    rgb, _ = camera_images(0, 1)
    out = image_to_rgb(rgb_to_image(rgb, enc, row_pad=5))
    assert out.dtype == np.uint8 and out.flags.writeable
    np.testing.assert_array_equal(out, rgb)


def test_bgr8_is_swapped() -> None:
    img = ImageSpec(height=1, width=2, encoding="bgr8", is_bigendian=False, step=6, data=bytes([1, 2, 3, 4, 5, 6]))
    np.testing.assert_array_equal(image_to_rgb(img), [[[3, 2, 1], [6, 5, 4]]])


@pytest.mark.parametrize("enc", ["yuv422", "mono8", "8UC3", ""])
def test_unexpected_colour_encoding(enc: str) -> None:
    img = ImageSpec(height=2, width=2, encoding=enc, is_bigendian=False, step=6, data=bytes(12))
    with pytest.raises(ConversionError, match="not supported") as err:
        image_to_rgb(img)
    assert err.value.kind == "bad_image_encoding"
    with pytest.raises(ConversionError) as err:
        image_to_depth(img)
    assert err.value.kind == "bad_image_encoding"


@pytest.mark.parametrize("img", [
    ImageSpec(height=2, width=2, encoding="rgb8", is_bigendian=False, step=6, data=bytes(11)),
    ImageSpec(height=2, width=2, encoding="rgb8", is_bigendian=False, step=5, data=bytes(12)),
    ImageSpec(height=0, width=2, encoding="16UC1", is_bigendian=False, step=4, data=b""),
])
def test_malformed_images(img: ImageSpec) -> None:
    with pytest.raises(ConversionError) as err:
        (image_to_rgb if img.encoding == "rgb8" else image_to_depth)(img)
    assert err.value.kind == "bad_image"


@pytest.mark.parametrize("enc, big", [("16UC1", False), ("16UC1", True), ("mono16", False)])
def test_depth_uint16(enc: str, big: bool) -> None:
    _, mm = camera_images(2, 0)
    out = image_to_depth(depth_to_image(mm, enc, big_endian=big, row_pad=3))
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, mm)
    raw = struct.pack(">HH" if big else "<HH", 1500, 65535)
    img = ImageSpec(height=1, width=2, encoding=enc, is_bigendian=big, step=4, data=raw)
    np.testing.assert_array_equal(image_to_depth(img), [[1500, 65535]])


def test_depth_32fc1_metres_to_units() -> None:
    m = np.array([[1.5, np.nan, -1.0, np.inf], [0.0, 2.0004, 70.0, 0.0012]], np.float32)
    out = image_to_depth(depth_to_image(m, "32FC1"))
    np.testing.assert_array_equal(out, [[1500, 0, 0, 0], [0, 2000, 65535, 1]])
    tenth_mm = image_to_depth(depth_to_image(m, "32FC1"), depth_scale=0.0001)  # RealSense 0.1 mm units
    assert tenth_mm[0, 0] == 15000 and tenth_mm[1, 1] == 20004


# ------------------------------------------------------------------------------------------------ tracks
def _tracks() -> np.ndarray:
    tr = np.zeros(2, TRACK_DTYPE)
    tr["id"] = [7, 3]
    tr["class_name"] = "Pedestrian"
    tr["box"] = [[1.0, 2.0, 0.9, 0.6, 0.5, 1.7, 0.4], [-3.0, 0.5, 0.8, 0.7, 0.6, 1.6, -2.9]]
    tr["velocity"] = [[0.5, -0.25, 0.0], [0.0, 1.0, 0.0]]
    tr["time_since_update"] = [0, 2]
    return tr


def test_track_markers_and_poses() -> None:
    tr = _tracks()
    specs = track_markers(tr, ns="front")
    cubes = [m for m in specs if m.type == MARKER_CUBE]
    arrows = [m for m in specs if m.type == MARKER_ARROW]
    texts = [m for m in specs if m.type == MARKER_TEXT]
    assert [m.id for m in cubes] == [7, 3] == [int(m.text) for m in cubes] == [int(m.text) for m in texts]
    assert {m.ns for m in cubes} == {"front/boxes"} and {m.ns for m in arrows} == {"front/velocity"}
    assert len({(m.ns, m.id) for m in specs}) == len(specs)  # unique (ns, id): rviz keeps every marker
    for m, box in zip(cubes, tr["box"]):
        assert m.position == tuple(box[:3]) and m.scale == tuple(box[3:6])
        assert quaternion_to_yaw(m.orientation) == pytest.approx(box[6])
    assert cubes[0].color[3] > cubes[1].color[3]  # coasting tracks are fainter
    np.testing.assert_allclose(np.subtract(arrows[0].points[1], arrows[0].points[0]), [0.5, -0.25, 0.0])
    poses = track_poses(tr)
    np.testing.assert_array_equal(poses[:, :3], tr["box"][:, :3])
    assert [quaternion_to_yaw(q) for q in poses[:, 3:]] == pytest.approx(tr["box"][:, 6])
    assert track_markers(np.zeros(0, TRACK_DTYPE)) == [] and track_poses(np.zeros(0, TRACK_DTYPE)).shape == (0, 7)


# ------------------------------------------------------------------------------------------------ config
def test_config_from_params() -> None:
    cfg = config_from_params({"sync_tolerance": "0.02", "queue_size": "3", "enable_cameras": "false",
                              "camera_topics": json.dumps([["/c", "/d"]] * 5), "world_frame": "map"})
    assert (cfg.sync_tolerance, cfg.queue_size, cfg.enable_cameras, cfg.world_frame) == (0.02, 3, False, "map")
    assert cfg.resolved_camera_topics([f"cam{k}" for k in range(5)]) == [("/c", "/d")] * 5
    default = Ros1NodeConfig().resolved_camera_topics(["cam0"])
    assert default == [("/cam0/color/image_raw", "/cam0/aligned_depth_to_color/image_raw")]
    with pytest.raises(ValueError, match="unknown key"):
        config_from_params({"lidar_topics": "/x"})
    with pytest.raises(ValueError, match="queue_size"):
        config_from_params({"queue_size": "many"})
    with pytest.raises(ValueError, match="sync_tolerance"):
        config_from_params({"sync_tolerance": -1})
    with pytest.raises(ValueError, match="2 pairs"):
        config_from_params({"camera_topics": [["/a", "/b"]] * 2}).resolved_camera_topics(["c"] * 5)


# ------------------------------------------------------------------------------------------------ NodeCore, no ROS
def _ns_stamp(k: int, offset_ns: int = 0) -> SimpleNamespace:
    secs, nsecs = stamp(k, offset_ns)
    return SimpleNamespace(secs=secs, nsecs=nsecs)


def _cloud_msg(k: int, spec: CloudSpec | None = None, frame: str = LIDAR_FRAME) -> SimpleNamespace:
    spec = spec or cloud_spec(k)
    return SimpleNamespace(header=SimpleNamespace(stamp=_ns_stamp(k), frame_id=frame), **vars(spec))


def _image_msg(k: int, spec: ImageSpec, offset_ns: int = CAM_OFFSET_NS) -> SimpleNamespace:
    return SimpleNamespace(header=SimpleNamespace(stamp=_ns_stamp(k, offset_ns), frame_id="cam"), **vars(spec))


def _camera_msgs(k: int, cam: int) -> tuple[SimpleNamespace, SimpleNamespace]:
    rgb, mm = camera_images(k, cam)
    enc = COLOUR_ENC[cam]
    colour = (rgb_to_image(rgb, enc) if enc != "yuv422" else
              ImageSpec(height=H, width=W, encoding=enc, is_bigendian=False, step=2 * W, data=bytes(2 * W * H)))
    depth = (depth_to_image(mm.astype(np.float32) / 1000.0, "32FC1") if DEPTH_ENC[cam] == "32FC1" else
             depth_to_image(mm, DEPTH_ENC[cam], big_endian=cam == 1))
    return _image_msg(k, colour), _image_msg(k, depth)


class _Core:
    """A NodeCore with a fake TF (``robot_pose``, missing for ``NO_TF``) collecting what it publishes."""

    def __init__(self, **cfg: object) -> None:
        self.pipeline = make_pipeline()
        self.published: list[tuple[np.ndarray, object]] = []
        self.lookups: list[tuple[str, float]] = []
        cfg = {"camera_wait": 0.0, "tf_timeout": 0.0, **cfg}
        self.core = NodeCore(self.pipeline, node_config(**cfg), self.lookup,
                             lambda tracks, st: self.published.append((tracks, st)), 5)

    def lookup(self, frame: str, st: SimpleNamespace, timeout: float) -> np.ndarray:
        k = round((st.secs * 10**9 + st.nsecs - T0_NS) / DT_NS)
        self.lookups.append((frame, timeout))
        if k in NO_TF:
            raise LookupError(f"no transform at sweep {k}")
        return robot_pose(k)


def test_node_core_equals_direct_pipeline_and_counts_bad_input(caplog: pytest.LogCaptureFixture) -> None:
    """The whole synthetic sequence through NodeCore (no ROS): same tracks as the pipeline on the expected
    frames, every bad input a counted skip with one warning."""
    c = _Core()
    direct = make_pipeline()
    with caplog.at_level(logging.INFO, logger="runtime.ros"):
        for k in range(N_SWEEPS):
            if k % 2 == 0:
                for cam in range(5):
                    colour, depth = _camera_msgs(k, cam)
                    c.core.on_image(cam, 0, colour)
                    c.core.on_image(cam, 1, depth)
            c.core.on_cloud(_cloud_msg(k))
            assert c.core.process_pending() == 1
            want = direct.step(expected_frame(k))
            got, st = c.published[-1]
            assert (st.secs, st.nsecs) == stamp(k)
            assert got["id"].tolist() == want["id"].tolist()
            np.testing.assert_allclose(got["box"], want["box"], atol=1e-9)
    assert max(len(t) for t, _ in c.published) >= 3  # the people are tracked: the check means something
    assert c.core.skips == {"bad_cloud": 1, "tf_missing": len(NO_TF), "bad_image_encoding": N_SWEEPS // 2}
    assert c.core.notes["no_intensity"] == 5 and c.core.notes["big_endian"] == 4
    assert c.core.notes["image_bgr8"] == c.core.notes["image_32FC1"] == N_SWEEPS // 2
    assert dict(c.pipeline.skips) == dict(direct.skips)
    assert c.pipeline.skips["pose_missing"] == len(NO_TF) - 1  # sweep 0: no pose yet to hold (identity)
    warned = [r.getMessage() for r in caplog.records
              if r.levelno == logging.WARNING and r.name == "runtime.ros.ros1_node"]
    assert sum("(tf_missing, 1 times)" in m for m in warned) == 1 and not any("tf_missing, 2" in m for m in warned)
    assert any("(bad_cloud, 1 times)" in m and "no field" in m for m in warned)
    assert {f for f, _ in c.lookups} == {LIDAR_FRAME}


def test_node_core_sync_picks_the_nearest_image_within_tolerance() -> None:
    """Per camera three images 30 ms before (outside 20 ms), 5 ms and 15 ms after the sweep: the 5 ms one (the
    only one showing the person) is used; the next sweep finds none within the tolerance."""
    c = _Core(sync_tolerance=0.02)
    for cam in range(5):
        rgb, mm = camera_images(2, cam)
        plain = rgb.copy()
        plain[:, :, 0] = 0
        for off, im in ((-30_000_000, plain), (5_000_000, rgb), (15_000_000, plain)):
            c.core.on_image(cam, 0, _image_msg(2, rgb_to_image(im), off))
            c.core.on_image(cam, 1, _image_msg(2, depth_to_image(mm), off))
    c.core.on_cloud(_cloud_msg(2))
    c.core.process_pending()
    assert c.pipeline.det2d.found == [True] * 5 and c.core.counts["sweeps_without_images"] == 0
    c.core.on_cloud(_cloud_msg(3))
    c.core.process_pending()
    assert c.core.counts["sweeps_without_images"] == 1 and c.pipeline.skips["no_camera_data"] == 1
    assert all(len(b.items) == 0 for pair in c.core._images for b in pair)  # the 15 ms ones are too old now


def test_node_core_waits_for_late_images_but_not_for_slow_cameras() -> None:
    """camera_wait 0.5 s: a sweep whose images come 80 ms after it waits for them; with 5 Hz cameras (period known)
    the sweep between two camera frames does not wait at all."""
    c = _Core(camera_wait=0.5)
    c.core.on_cloud(_cloud_msg(0))

    def late() -> None:
        time.sleep(0.08)
        for cam in range(5):
            for kind, m in enumerate(_camera_msgs(0, cam)):
                c.core.on_image(cam, kind, m)

    threading.Thread(target=late).start()
    t0 = time.monotonic()
    c.core.process_pending()
    assert 0.07 < time.monotonic() - t0 < 0.45 and c.core.counts["sweeps_without_images"] == 0
    for k in (2, 4):  # two more camera frames at 5 Hz: three stamps give the period
        for cam in range(5):
            for kind, m in enumerate(_camera_msgs(k, cam)):
                c.core.on_image(cam, kind, m)
        c.core.on_cloud(_cloud_msg(k))
        c.core.process_pending()
    c.core.on_cloud(_cloud_msg(5))
    t0 = time.monotonic()
    c.core.process_pending()
    assert time.monotonic() - t0 < 0.2 and c.core.counts["sweeps_without_images"] == 1


def test_node_core_never_raises() -> None:
    """A queue overflow, a frame without frame_id, a non-rigid TF (the pipeline's ValueError), a non-finite TF and
    a publisher that raises are counted skips; the node goes on."""
    c = _Core(queue_size=2)
    for k in (1, 2, 3):
        c.core.on_cloud(_cloud_msg(k))
    assert c.core.skips["sweep_dropped"] == 1 and c.core.process_pending() == 2
    c.core.on_cloud(_cloud_msg(4, frame=""))
    c.core.process_pending()
    assert c.core.skips["tf_missing"] == 1
    c.core._lookup_pose = lambda *a: np.diag([2.0, 1.0, 1.0, 1.0])
    c.core.on_cloud(_cloud_msg(5))
    c.core.process_pending()
    assert c.core.skips["step_error"] == 1 and len(c.published) == 3
    c.core._lookup_pose = lambda *a: np.full((4, 4), np.nan)
    c.core.on_cloud(_cloud_msg(6))
    c.core.process_pending()
    assert c.core.skips["tf_missing"] == 2 and len(c.published) == 4

    def boom(tracks: np.ndarray, st: object) -> None:
        raise RuntimeError("publisher closed")

    c.core._publish = boom
    c.core.on_cloud(_cloud_msg(7))
    c.core.process_pending()
    assert c.core.skips["node_error"] == 1
    c.core._publish = lambda tracks, st: c.published.append((tracks, st))
    c.core.start()  # the worker thread too
    c.core.on_cloud(_cloud_msg(8))
    deadline = time.monotonic() + 5
    while len(c.published) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    c.core.close()
    assert len(c.published) == 5 and c.core.counts["received"] == 8


# ------------------------------------------------------------------------------------------------ against roscore
_NO_ROS = not ros1_available() or shutil.which("roscore") is None
_NO_ROS_REASON = ("ROS 1 not installed: rospy / tf2_ros / sensor_msgs / geometry_msgs / visualization_msgs / "
                  "std_msgs not found on sys.path or in /usr/lib/python3/dist-packages ($ROS1_PYTHONPATH), or no "
                  "roscore on PATH; run scripts/setup_ros1.sh")
CAMERA_TOPICS = [[f"/cam{k}/color/image_raw", f"/cam{k}/aligned_depth_to_color/image_raw"] for k in range(5)]
MARKERS, POSES = "/pedestrians/markers", "/pedestrians/poses"


def _ros_env(port: int, home: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_HOSTNAME", "ROS_NAMESPACE")}
    env.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(home),
               PYTHONUNBUFFERED="1")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop_group(proc: subprocess.Popen, sig: int = signal.SIGINT, wait: float = 10.0) -> None:
    """Signal the process group of ``proc`` (started with start_new_session), then SIGKILL it if needed."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # stragglers (rosout, rosmaster) of the group
    except ProcessLookupError:
        pass
    proc.wait(5)


@pytest.fixture
def roscore(tmp_path: Path):
    """``roscore`` on a free loopback port; yields the environment for its clients; always stopped."""
    port = _free_port()
    env = _ros_env(port, tmp_path / "ros_home")
    log = open(tmp_path / "roscore.log", "w")
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
        deadline = time.monotonic() + 30
        while True:
            try:
                if master.getPid("/test")[0] == 1:
                    break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"roscore did not start: {(tmp_path / 'roscore.log').read_text()[-2000:]}")
            time.sleep(0.1)
        yield env
    finally:
        _stop_group(proc)
        log.close()


def _node_child(out: str) -> None:
    """The node process: Ros1Node around make_pipeline() until SIGTERM, then its stats to ``out``."""
    from runtime.ros import import_ros1
    from runtime.ros.ros1_node import Ros1Node, attach_console_log

    ros = import_ros1()
    ros.rospy.init_node("pedestrian_tracker", disable_signals=True)
    attach_console_log()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    pipe = make_pipeline()
    node = Ros1Node(pipe, node_config(camera_topics=CAMERA_TOPICS, markers_topic=MARKERS, poses_topic=POSES), ros)
    while not stop.is_set():
        time.sleep(0.05)
    node.close()
    pipe.close()
    Path(out).write_text(json.dumps(node.stats()))
    ros.rospy.signal_shutdown("test done")


def _msg_cloud(ros, k: int):
    sm = ros.sensor_msgs
    spec = cloud_spec(k)
    head = ros.std_msgs.Header(stamp=ros.rospy.Time(*stamp(k)), frame_id=LIDAR_FRAME)
    fields = [sm.PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in spec.fields]
    return sm.PointCloud2(header=head, height=spec.height, width=spec.width, fields=fields,
                          is_bigendian=spec.is_bigendian, point_step=spec.point_step, row_step=spec.row_step,
                          data=spec.data, is_dense=True)


def _msg_image(ros, ns: SimpleNamespace):
    st = ros.rospy.Time(ns.header.stamp.secs, ns.header.stamp.nsecs)
    return ros.sensor_msgs.Image(header=ros.std_msgs.Header(stamp=st, frame_id="cam"), height=ns.height,
                                 width=ns.width, encoding=ns.encoding, is_bigendian=ns.is_bigendian, step=ns.step,
                                 data=ns.data)


def _msg_tf(ros, k: int):
    g = ros.geometry_msgs
    T = robot_pose(k)
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    tf = g.TransformStamped(child_frame_id=LIDAR_FRAME)
    tf.header = ros.std_msgs.Header(stamp=ros.rospy.Time(*stamp(k)), frame_id=WORLD_FRAME)
    tf.transform.translation = g.Vector3(*T[:3, 3])
    tf.transform.rotation = g.Quaternion(0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2))
    return tf


def _player_child(out: str) -> None:
    """The player process: waits for the node's connections, publishes the sequence at 10 Hz (per sweep: TF,
    the camera images of even sweeps, then the cloud), records what comes back on the two track topics."""
    from runtime.ros import import_ros1

    ros = import_ros1()
    rospy, sm = ros.rospy, ros.sensor_msgs
    rospy.init_node("player", disable_signals=True)
    by_stamp = {stamp(k): k for k in range(N_SWEEPS)}
    got: dict[str, dict[int, dict]] = {"markers": {}, "poses": {}}

    def on_markers(msg) -> None:
        k = by_stamp.get((msg.markers[0].header.stamp.secs, msg.markers[0].header.stamp.nsecs))
        cubes = [[m.id, m.pose.position.x, m.pose.position.y, m.pose.position.z, m.scale.x, m.scale.y, m.scale.z,
                  quaternion_to_yaw([m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                                     m.pose.orientation.w])] for m in msg.markers if m.type == MARKER_CUBE]
        got["markers"][k] = {"t": time.time(), "cubes": cubes, "frame": msg.markers[0].header.frame_id,
                             "first_action": msg.markers[0].action, "n": len(msg.markers)}

    def on_poses(msg) -> None:
        k = by_stamp.get((msg.header.stamp.secs, msg.header.stamp.nsecs))
        got["poses"][k] = {"t": time.time(), "frame": msg.header.frame_id,
                           "xyz": [[p.position.x, p.position.y, p.position.z] for p in msg.poses]}

    subs = [rospy.Subscriber(MARKERS, ros.visualization_msgs.MarkerArray, on_markers, queue_size=50),
            rospy.Subscriber(POSES, ros.geometry_msgs.PoseArray, on_poses, queue_size=50)]
    cloud_pub = rospy.Publisher(LIDAR_TOPIC, sm.PointCloud2, queue_size=50, tcp_nodelay=True)
    img_pubs = [[rospy.Publisher(t, sm.Image, queue_size=50, tcp_nodelay=True) for t in pair] for pair in CAMERA_TOPICS]
    tf_br = ros.tf2_ros.TransformBroadcaster()
    everything = [cloud_pub, tf_br.pub_tf, *subs] + [p for pair in img_pubs for p in pair]
    deadline = time.monotonic() + 30
    while any(p.get_num_connections() < 1 for p in everything):
        if time.monotonic() > deadline:
            raise SystemExit("player: the node did not connect within 30 s")
        time.sleep(0.05)
    time.sleep(0.3)
    msgs = [(_msg_tf(ros, k), [[_msg_image(ros, m) for m in _camera_msgs(k, c)] for c in range(5)] if k % 2 == 0
             else None, _msg_cloud(ros, k)) for k in range(N_SWEEPS)]
    sent, t0 = {}, time.monotonic() + 0.1
    for k, (tf, images, cloud) in enumerate(msgs):
        time.sleep(max(0.0, t0 + k * DT_NS / 1e9 - time.monotonic()))
        if k not in NO_TF:
            tf_br.sendTransform(tf)
        for c, pair in enumerate(images or []):
            for kind, m in enumerate(pair):
                img_pubs[c][kind].publish(m)
        sent[k] = time.time()
        cloud_pub.publish(cloud)
    deadline = time.monotonic() + 15
    while (len(got["markers"]) < N_SWEEPS or len(got["poses"]) < N_SWEEPS) and time.monotonic() < deadline:
        time.sleep(0.02)
    Path(out).write_text(json.dumps({"sent": sent, **got}))
    rospy.signal_shutdown("played")


def _child(fn: str, out: Path) -> list[str]:
    code = (f"import sys; sys.path.insert(0, {str(TESTS)!r}); import test_ros1_node as T; "
            f"T.{fn}({str(out)!r})")
    return [sys.executable, "-c", code]


@pytest.mark.skipif(_NO_ROS, reason=_NO_ROS_REASON)
def test_node_against_roscore(roscore: dict, tmp_path: Path) -> None:
    node_log = open(tmp_path / "node.log", "w")
    node = subprocess.Popen(_child("_node_child", tmp_path / "node.json"), cwd=ROOT, env=roscore, stdout=node_log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        player = subprocess.run(_child("_player_child", tmp_path / "player.json"), cwd=ROOT, env=roscore,
                                capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
        assert player.returncode == 0, player.stderr[-3000:]
    finally:
        _stop_group(node, signal.SIGTERM, wait=15)
        node_log.close()
    log = (tmp_path / "node.log").read_text()
    played = json.loads((tmp_path / "player.json").read_text())
    stats = json.loads((tmp_path / "node.json").read_text())
    markers = {int(k): v for k, v in played["markers"].items()}
    poses = {int(k): v for k, v in played["poses"].items()}
    assert sorted(markers) == sorted(poses) == list(range(N_SWEEPS)), (sorted(markers), log[-3000:])

    direct = make_pipeline()
    n_tracks = []
    for k in range(N_SWEEPS):
        want = direct.step(expected_frame(k))
        cubes = np.array(markers[k]["cubes"]).reshape(-1, 8)
        assert cubes[:, 0].astype(int).tolist() == want["id"].tolist(), k
        np.testing.assert_allclose(cubes[:, 1:7], want["box"][:, :6], atol=1e-6)
        np.testing.assert_allclose(np.angle(np.exp(1j * (cubes[:, 7] - want["box"][:, 6]))), 0.0, atol=1e-6)
        np.testing.assert_allclose(np.array(poses[k]["xyz"]).reshape(-1, 3), want["box"][:, :3], atol=1e-6)
        assert markers[k]["frame"] == poses[k]["frame"] == WORLD_FRAME and markers[k]["first_action"] == 3
        n_tracks.append(len(want))
    direct.close()
    assert max(n_tracks) >= 3, n_tracks
    assert stats["skips"] == {"bad_cloud": 1, "tf_missing": len(NO_TF), "bad_image_encoding": N_SWEEPS // 2}, stats
    assert stats["counts"]["processed"] == N_SWEEPS and stats["pipeline_skips"] == dict(direct.skips)
    assert log.count("(tf_missing, 1 times)") == 1 and "(tf_missing, 2 times)" not in log

    lat = np.array([max(markers[k]["t"], poses[k]["t"]) - played["sent"][str(k)] for k in range(N_SWEEPS)]) * 1e3
    with_cam = [k for k in range(N_SWEEPS) if k % 2 == 0 and k not in NO_TF]
    print(f"\nROS 1 end-to-end latency (publish sweep -> tracks received), ms: median {np.median(lat):.1f}, "
          f"p95 {np.percentile(lat, 95):.1f}, max {lat.max():.1f}; sweeps with camera images and TF: median "
          f"{np.median(lat[with_cam]):.1f}; node, arrival -> publish: "
          f"{ {k: round(v, 1) for k, v in stats['latency_ms'].items()} }")
    assert np.median(lat) < 1000
