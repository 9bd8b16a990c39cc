"""The runtime's quiet failures of issue 17, one test each: depth in the wrong unit, a long sensor gap, a huge
cloud, a saturated pillar grid, a dropped pose, rate-limited per-frame warnings. (The (N, 3) cloud, runtime.json
validation and the full-disk checkpoint have their tests in test_pipeline.py, test_runtime_config.py and
test_trainer.py.)"""
from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from runtime.calib import default_jackal_rig
from runtime.config import RuntimeConfig
from runtime.pipeline import Frame, Pipeline
from runtime.tracker import Tracker, TrackerParams
from runtime.voxelize import PillarBuffers, PillarGrid

W, H = 160, 120
BOX2D = (60.0, 20.0, 100.0, 110.0)
PERSON_M = 3.26


class Det3D:
    def __init__(self, boxes: np.ndarray | None = None) -> None:
        self.boxes = np.zeros((0, 7)) if boxes is None else boxes
        self.calls: list[int] = []
        self.last_pillars_dropped = 0

    def __call__(self, points: np.ndarray):
        self.calls.append(len(points))
        return self.boxes.copy(), np.full(len(self.boxes), 0.9)


class Det2D:
    def __call__(self, images):
        return [(np.array([BOX2D]), np.array([0.9])) for _ in images]


def cfg(**pipeline: object) -> dict:
    c = dataclasses.asdict(RuntimeConfig())
    c["pipeline"].update(pipeline, parallel=False)
    return c


def frame(t: float, depth: np.ndarray | None = None, n_points: int = 2000) -> Frame:
    rng = np.random.default_rng(0)
    if depth is None:
        depth = np.full((H, W), 4000, np.uint16)
        x1, y1, x2, y2 = (int(v) for v in BOX2D)
        depth[y1:y2, x1 + 4:x2 - 4] = int(PERSON_M * 1000)
    pts = np.column_stack([rng.uniform(-10, 10, (n_points, 3)), rng.uniform(0, 1, n_points)]).astype(np.float32)
    images = [np.zeros((H, W, 3), np.uint8) for _ in range(5)]
    return Frame(timestamp=t, points=pts, images=images, depths=[depth.copy() for _ in range(5)], pose=np.eye(4))


@pytest.fixture
def rig():
    return default_jackal_rig(width=W, height=H)


def _person_range(p: Pipeline) -> float:
    b = p.last.conversion.boxes
    return float(np.hypot(b[0, 0], b[0, 1])) if len(b) else float("nan")


# ------------------------------------------------------------------------------------------- depth unit
def test_depth_in_metres_cast_to_uint16_is_refused_naming_the_camera_and_the_unit(rig, caplog) -> None:
    """Before: a depth image in metres (3) read as 3 mm was accepted silently and the person vanished."""
    good = frame(0.0)
    with Pipeline.from_config(cfg(), rig, Det3D(), Det2D()) as p:
        p.step(good)
        ok_range = _person_range(p)
        assert ok_range == pytest.approx(PERSON_M + 0.2, abs=0.4)  # lifted to the person's centre
        metres = frame(0.1, depth=(good.depths[0] // 1000).astype(np.uint16))
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            p.step(metres)
        assert p.skips["implausible_depth"] == 5 and len(p.last.conversion.boxes) == 0
        assert "camera 'cam0'" in caplog.text and "depth_scale=1" in caplog.text


def test_depth_in_tenth_mm_units_and_the_depth_scale_option(rig, caplog) -> None:
    """RealSense's 0.1 mm setting: refused with the hint, then read right with runtime.pipeline.depth_scale."""
    tenth = (frame(0.0).depths[0].astype(np.uint32) * 10).clip(0, 65535).astype(np.uint16)  # 32600 for 3.26 m
    with Pipeline.from_config(cfg(), rig, Det3D(), Det2D()) as p:
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            p.step(frame(0.0, depth=tenth))
        assert p.skips["implausible_depth"] == 5 and "depth_scale=0.0001" in caplog.text
    with Pipeline.from_config(cfg(depth_scale=0.0001), rig, Det3D(), Det2D()) as p:
        p.step(frame(0.0, depth=tenth))
        assert not p.skips and _person_range(p) == pytest.approx(PERSON_M + 0.2, abs=0.4)
    with Pipeline.from_config(cfg(depth_scale=1.0), rig, Det3D(), Det2D()) as p:  # float metres
        p.step(frame(0.0, depth=frame(0.0).depths[0].astype(np.float32) / 1000.0))
        assert not p.skips and _person_range(p) == pytest.approx(PERSON_M + 0.2, abs=0.4)


# ------------------------------------------------------------------------------------------- time gaps
def _walk(tracker: Tracker, times: list[float]) -> list[np.ndarray]:
    out = []
    for t in times:
        out.append(tracker.step(np.array([[2.0 + 1.0 * t, 0.0, -0.6, 0.6, 0.6, 1.7, 0.0]]), [0.9], t))
    return out


@pytest.mark.parametrize("preset", ["thesis", "ab3dmot_pedestrian"])
def test_a_long_sensor_gap_leaves_no_stale_track(preset: str, caplog) -> None:
    """Before: after a 10 s gap the next sweep (no detection) still reported the walker 10 m ahead."""
    tracker = Tracker(getattr(TrackerParams, preset)())
    _walk(tracker, [0.1 * k for k in range(20)])
    with caplog.at_level(logging.WARNING, logger="runtime.tracker"):
        out = tracker.step(np.zeros((0, 7)), np.zeros(0), 1.9 + 10.0)
    assert len(out) == 0 and tracker.num_tracks == 0
    assert "every track dropped" in caplog.text


def test_time_ageing_with_sweeps_missing_and_exactly_frame_based_at_the_nominal_rate() -> None:
    p = TrackerParams.thesis()  # n_term 3: 0.3 s at 10 Hz
    tracker = Tracker(p)
    _walk(tracker, [0.1 * k for k in range(10)])
    # two misses at 10 Hz: still reported (the sweep rule and the time rule agree)
    assert len(tracker.step(np.zeros((0, 7)), [], 1.0)) == 1
    assert len(tracker.step(np.zeros((0, 7)), [], 1.1)) == 1
    assert len(tracker.step(np.zeros((0, 7)), [], 1.2)) == 0
    # one miss 0.5 s later (sweeps dropped): by time the track is out, although it missed only one sweep
    tracker = Tracker(p)
    _walk(tracker, [0.1 * k for k in range(10)])
    assert len(tracker.step(np.zeros((0, 7)), [], 0.9 + 0.5)) == 0
    # max_age_s given explicitly
    tracker = Tracker(p.replace(max_age_s=1.0))
    _walk(tracker, [0.1 * k for k in range(10)])
    assert len(tracker.step(np.zeros((0, 7)), [], 0.9 + 0.5)) == 1


# --------------------------------------------------------------------------------------- cloud and grid
def test_a_two_million_point_cloud_is_capped_with_a_warning(rig, caplog) -> None:
    """Before: no cap, 14-24 s per step and no warning."""
    det = Det3D()
    with Pipeline.from_config(cfg(enable_camera=False), rig, det, None) as p:
        f = frame(0.0, n_points=2_000_000)
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            p.step(f)
        assert det.calls[-1] <= 300_000 and p.skips["too_many_points"] == 1
        assert "2000000 points" in caplog.text and "max_points=300000" in caplog.text


def test_pillar_grid_saturation_is_counted_and_warned(rig, caplog) -> None:
    grid = PillarGrid(point_cloud_range=(-10.0, -10.0, -2.0, 10.0, 10.0, 2.0), voxel_size=(0.2, 0.2, 4.0),
                      max_points_per_pillar=8, max_pillars=50, point_sampling="even")
    buf = PillarBuffers(grid)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-9, 9, (5000, 2)), np.zeros(5000), np.ones(5000)]).astype(np.float32)
    assert buf.build(pts)["coords"].shape[0] == 50 and buf.last_pillars_dropped > 1000
    assert buf.build(pts[:20]) is not None and buf.last_pillars_dropped == 0
    det = Det3D()
    det.last_pillars_dropped = 1234  # what Detector3D reports after a saturated sweep
    with Pipeline.from_config(cfg(enable_camera=False), rig, det, None) as p:
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            p.step(frame(0.0))
        assert p.skips["pillars_saturated"] == 1 and "1234 more non-empty pillars" in caplog.text


# --------------------------------------------------------------------------------------------- poses
def test_a_dropped_pose_holds_the_last_one(rig) -> None:
    """Before: a missing pose meant identity, so on a moving robot every track jumped in the world frame."""
    T = np.eye(4)
    T[:3, 3] = [10.0, 5.0, 0.0]
    det = Det3D(np.array([[5.0, 1.0, -0.1, 0.8, 0.6, 1.73, 0.3]]))
    with Pipeline.from_config(cfg(enable_camera=False), rig, det, None) as p:
        f = frame(0.0)
        f.pose = T
        p.step(f)
        f = frame(0.1)
        f.pose = None
        out = p.step(f)
        assert p.skips["pose_missing"] == 1
        np.testing.assert_allclose(p.last.fusion.boxes_world[0, :2], [15.0, 6.0])
        assert len(out) == 1


# ---------------------------------------------------------------------------------- rate-limited warnings
def test_per_frame_warnings_are_rate_limited(rig, caplog) -> None:
    """One warning the first time and every 100th, per kind (and per camera), never one per frame."""
    with Pipeline.from_config(cfg(), rig, Det3D(), Det2D()) as p:
        with caplog.at_level(logging.WARNING):
            for k in range(150):
                f = frame(0.1 * k)
                f.depths[2] = None      # one camera's depth never arrives
                f.points = None         # and no LiDAR sweep
                p.step(f)
            for k in range(150):        # timestamps going backwards
                p.step(frame(0.0))
        assert p.skips["missing_depth"] == 150 and p.skips["missing_points"] == 150
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert sum("cam2" in w and "depth" in w for w in warnings) == 2  # the 1st and the 100th
        assert sum("no point cloud" in w for w in warnings) == 2
        assert sum("before the previous one" in w for w in warnings) == 2
    tracker = Tracker(TrackerParams.thesis())
    with caplog.at_level(logging.WARNING, logger="runtime.tracker"):
        caplog.clear()
        for k in range(150):
            tracker.step(np.full((1, 7), np.nan), [0.5], 0.1 * k)
        assert sum("non-finite" in r.getMessage() for r in caplog.records) == 2


def test_warm_up_is_in_time_too() -> None:
    """AB3DMOT reports every track during its first n_init sweeps; in time that is the first (n_init - 1) x
    dt_nominal seconds, so after dropped sweeps a fresh one-hit track is not reported as confirmed."""
    p = TrackerParams.thesis()  # n_init 3
    box = np.array([[2.0, 0.0, -0.6, 0.6, 0.6, 1.7, 0.0]])
    regular = Tracker(p)
    assert [len(regular.step(box + [0.1 * k, 0, 0, 0, 0, 0, 0], [0.9], 0.1 * k)) for k in range(3)] == [1, 1, 1]
    dropped = Tracker(p)
    assert len(dropped.step(box, [0.9], 0.0)) == 1
    late = np.array([[8.0, 0.0, -0.6, 0.6, 0.6, 1.7, 0.0]])  # someone new, 0.5 s later (sweeps lost in between)
    out = dropped.step(np.concatenate([box, late]), [0.9, 0.9], 0.5)
    assert len(out) == 0  # past the warm-up in time: neither the 2-hit track nor the new one is confirmed yet
    at_rate = Tracker(p)
    at_rate.step(box, [0.9], 0.0)
    assert len(at_rate.step(np.concatenate([box, late]), [0.9, 0.9], 0.1)) == 2  # second sweep: warm-up


def test_intensity_in_ouster_units_is_named_and_the_scale_option_normalises_it(rig, caplog) -> None:
    """An Ouster driver's 8-bit reflectivity (0-255) reaches the detector as 0..1 with
    ``runtime.pipeline.intensity_scale=255``; without it the sweep is counted, warned with the likely scale and
    clipped, never passed on as values the detector never saw in training."""
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-8, 8, (5000, 3)), rng.uniform(0, 255, 5000)]).astype(np.float32)
    f = Frame(timestamp=0.0, points=pts, pose=np.eye(4))
    det = Det3D()
    with Pipeline.from_config(cfg(enable_camera=False), rig, det, None) as p:
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            p.step(f)
        assert p.skips["intensity_out_of_range"] == 1 and "intensity_scale=255" in caplog.text
    seen: list[np.ndarray] = []
    class Recording(Det3D):
        def __call__(self, points: np.ndarray):
            seen.append(points.copy())
            return super().__call__(points)

    with Pipeline.from_config(cfg(enable_camera=False), rig, Recording(), None) as p:
        p.step(f)
        assert float(seen[-1][:, 3].max()) <= 1.0  # clipped
    with Pipeline.from_config(cfg(enable_camera=False, intensity_scale=255.0), rig, Recording(), None) as p:
        p.step(f)
        assert p.skips["intensity_out_of_range"] == 0
    np.testing.assert_allclose(np.sort(seen[-1][:, 3]), np.sort(pts[:, 3] / 255.0), rtol=1e-6)
    assert float(pts[:, 3].max()) > 200, "the caller's array is not modified"
    with pytest.raises(ValueError, match="intensity_scale"):
        Pipeline.from_config(cfg(enable_camera=False, intensity_scale=0.0), rig, Det3D(), None)
