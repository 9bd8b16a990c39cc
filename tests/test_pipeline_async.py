"""runtime.pipeline with ``camera_mode: async`` (runtime.camera_worker) and the camera scheduling policies.

The fakes of tests/test_pipeline.py stand in for the detectors; a slow fake LiDAR detector makes "the camera
branch is instantaneous" true in wall time, so the asynchronous result of a sweep is ready before that sweep fuses.
"""
from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from runtime.boxes import transform_boxes
from runtime.calib import default_jackal_rig
from runtime.camera_worker import CameraJob, CameraResult, CameraWorker
from runtime.conversion import ConversionResult
from runtime.fusion import SOURCE_LIDAR
from runtime.pipeline import Frame, Pipeline
from runtime.transforms import make_se3, rot_z
from test_pipeline import W, H, FakeDet2D, FakeDet3D, runtime_cfg, synthetic_frame


class SlowDet3D(FakeDet3D):
    """FakeDet3D that takes ``delay`` seconds and, once ``pipe`` is set, returns only after the camera worker is
    idle: the camera branch is "instantaneous" next to the LiDAR one, deterministically."""

    def __init__(self, delay: float = 0.0) -> None:
        super().__init__()
        self.delay, self.pipe = delay, None

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        time.sleep(self.delay)
        if self.pipe is not None:
            assert self.pipe._worker.wait_idle(10.0)
        return super().__call__(points)


class StallingDet2D(FakeDet2D):
    """Blocks until ``release`` is set (a hung camera driver or session)."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()

    def __call__(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        self.release.wait(10.0)
        return super().__call__(images)


@pytest.fixture
def rig():
    return default_jackal_rig(width=W, height=H)


def moving_pose(t: float) -> np.ndarray:
    """The robot drives at 0.5 m/s along x and turns at 0.2 rad/s."""
    return make_se3(rot_z(0.2 * t), [0.5 * t, 0.0, 0.0])


def run(pipe: Pipeline, frames: list[Frame]) -> list[np.ndarray]:
    with pipe:
        return [pipe.step(f) for f in frames]


def test_async_with_an_instantaneous_camera_branch_gives_the_sync_tracks(rig) -> None:
    frames = [synthetic_frame(0.1 * k, pose=moving_pose(0.1 * k)) for k in range(12)]
    for f in frames[1::3]:
        f.images = f.depths = None  # some LiDAR-only sweeps in between
    sync = run(Pipeline.from_config(runtime_cfg(), rig, FakeDet3D(), FakeDet2D()), frames)
    det3d = SlowDet3D()
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async"), rig, det3d, FakeDet2D())
    det3d.pipe = pipe
    with pipe:
        out = [pipe.step(f) for f in frames]
        stats = pipe.camera_stats()
    assert stats["fused"] == 8 and stats["late"] == 0 and stats["dropped"] == 0 and stats["errors"] == 0
    assert len(out) == len(sync) and sum(len(t) for t in sync) > 0
    for a, b in zip(out, sync):
        assert np.array_equal(a["id"], b["id"])
        np.testing.assert_allclose(a["box"], b["box"], atol=1e-9)
        np.testing.assert_allclose(a["confidence"], b["confidence"], atol=1e-12)


def test_a_result_older_than_the_age_limit_is_not_fused(rig) -> None:
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async", camera_max_age=0.1), rig, FakeDet3D(),
                                FakeDet2D())
    with pipe:
        pipe.step(synthetic_frame(0.0))  # camera job submitted, LiDAR does not wait
        assert pipe._worker is not None and pipe._worker.wait_idle(5.0)
        lidar_only = synthetic_frame(0.35)
        lidar_only.images = lidar_only.depths = None
        pipe.step(lidar_only)  # the result of t=0 is 0.35 s old now
        assert pipe.camera_stats()["late"] == 1 and pipe.camera_stats()["fused"] == 0
        assert len(pipe.last.conversion.boxes) == 0
        assert np.all(pipe.last.fusion.source == SOURCE_LIDAR)


def test_a_fresh_result_is_moved_to_the_sweep_pose(rig) -> None:
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async"), rig, FakeDet3D(), FakeDet2D())
    with pipe:
        pipe.step(synthetic_frame(0.0, pose=moving_pose(0.0)))
        assert pipe._worker.wait_idle(5.0)
        at_cam_time = pipe._worker._results[-1].conversion.boxes.copy()
        nxt = synthetic_frame(0.1, pose=moving_pose(0.1))
        nxt.images = nxt.depths = None
        pipe.step(nxt)
        moved = pipe.last.conversion.boxes
    expect = transform_boxes(np.linalg.inv(moving_pose(0.1)) @ moving_pose(0.0), at_cam_time)
    assert len(moved) == len(at_cam_time) > 0
    np.testing.assert_allclose(moved, expect, atol=1e-9)
    np.testing.assert_allclose(transform_boxes(moving_pose(0.1), moved)[:, :3],
                               transform_boxes(moving_pose(0.0), at_cam_time)[:, :3], atol=1e-9)


def test_a_stalled_camera_never_stops_lidar_tracking(rig) -> None:
    det2d = StallingDet2D()
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async"), rig, FakeDet3D(), det2d)
    try:
        t0 = time.perf_counter()
        tracks = [pipe.step(synthetic_frame(0.0))]
        time.sleep(0.1)  # the worker takes the first job and hangs in it
        tracks += [pipe.step(synthetic_frame(0.1 * k)) for k in range(1, 10)]
        elapsed = time.perf_counter() - t0
        stats = pipe.camera_stats()
        assert elapsed < 5.0  # the worker is blocked for 10 s: the LiDAR side did not wait for it
        assert len(tracks[-1]) == 1 and tracks[-1]["hits"][0] >= 5  # the LiDAR person is tracked
        assert stats["submitted"] == 10 and stats["dropped"] == 8 and stats["completed"] == 0  # 1 running, 1 queued
    finally:
        det2d.release.set()
        pipe.close()


def test_a_raising_camera_branch_is_counted_and_logged_once_per_kind(rig, caplog) -> None:
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async"), rig, FakeDet3D(), FakeDet2D())
    calls = {"n": 0}

    def broken(cams, dets, depths) -> ConversionResult:  # the conversion itself raises
        calls["n"] += 1
        raise (ValueError if calls["n"] % 2 else KeyError)("broken conversion")

    original = pipe._convert
    pipe._convert = lambda cams, dets, depths: (broken(cams, dets, depths) if cams else original(cams, dets, depths))
    with caplog.at_level(logging.ERROR, logger="runtime.camera_worker"), pipe:
        tracks = []
        for k in range(8):
            tracks.append(pipe.step(synthetic_frame(0.1 * k)))
            pipe._worker.wait_idle(5.0)
        stats = pipe.camera_stats()
    assert stats["errors"] == 8 and stats["error_kinds"] == {"ValueError": 4, "KeyError": 4}
    assert caplog.text.count("camera worker: the camera branch raised") == 2
    assert len(tracks[-1]) == 1  # LiDAR tracking went on


def test_a_raising_camera_detector_is_counted_once_per_kind(rig, caplog) -> None:
    pipe = Pipeline.from_config(runtime_cfg(camera_mode="async"), rig, FakeDet3D(), FakeDet2D())
    pipe.det2d = lambda images: (_ for _ in ()).throw(RuntimeError("driver gone"))
    with caplog.at_level(logging.ERROR, logger="runtime.pipeline"), pipe:
        for k in range(5):
            pipe.step(synthetic_frame(0.1 * k))
            pipe._worker.wait_idle(5.0)
    assert pipe.skips["det2d_error"] == 5
    assert caplog.text.count("det2d failed") == 1


def test_round_robin_runs_k_cameras_per_sweep_in_turn(rig) -> None:
    det2d = FakeDet2D()
    pipe = Pipeline.from_config(runtime_cfg(camera_policy="round_robin", cameras_per_sweep=2), rig, FakeDet3D(),
                                det2d)
    seen = []
    with pipe:
        for k in range(5):
            pipe.step(synthetic_frame(0.1 * k))
            seen.append(sorted(set(pipe.last.conversion.camera_index.tolist())))
    assert det2d.calls == [2, 2, 2, 2, 2]
    assert seen == [[0, 1], [2, 3], [0, 4], [1, 2], [3, 4]]


def test_round_robin_skips_cameras_without_input(rig) -> None:
    pipe = Pipeline.from_config(runtime_cfg(camera_policy="round_robin", cameras_per_sweep=1), rig, FakeDet3D(),
                                FakeDet2D())
    seen = []
    with pipe:
        for k in range(4):
            f = synthetic_frame(0.1 * k)
            f.images[1] = None
            pipe.step(f)
            seen.append(pipe.last.conversion.camera_index.tolist())
    assert seen == [[0], [2], [3], [4]]


def test_camera_worker_queue_drops_the_oldest_job() -> None:
    gate = threading.Event()
    done: list[float] = []

    def process(job: CameraJob) -> CameraResult:
        gate.wait(5.0)
        done.append(job.timestamp)
        empty = ConversionResult(np.zeros((0, 7)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64))
        return CameraResult(job.timestamp, job.pose, empty)

    w = CameraWorker(process, queue_size=2)
    try:
        for t in range(5):
            w.submit(CameraJob(float(t), np.eye(4), [0], [], []))
            time.sleep(0.02)  # job 0 starts, then jobs pile up
        gate.set()
        assert w.wait_idle(5.0)
        newest = w.take_newest()
        assert done == [0.0, 3.0, 4.0] and w.stats["dropped"] == 2
        assert newest.timestamp == 4.0 and w.stats["superseded"] == 2 and w.take_newest() is None
    finally:
        w.close()


def test_bad_camera_settings_are_refused() -> None:
    from configs.schema import PipelineConfig

    for bad in ({"camera_mode": "later"}, {"camera_policy": "random"}, {"cameras_per_sweep": 0},
                {"camera_max_age": -0.1}, {"camera_queue_size": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PipelineConfig(**bad)


def test_a_sweep_without_a_camera_result_keeps_near_lidar_boxes(rig) -> None:
    """fusion.lidar_range drops LiDAR boxes nearer than 3 m because the cameras cover the near range; a sweep that
    fused no camera result (no images, or async with nothing fresh) must not lose the near people."""
    near = np.array([[2.0, 0.5, -0.1, 0.8, 0.6, 1.73, 0.0]])
    for mode in ("sync", "async"):
        pipe = Pipeline.from_config(runtime_cfg(camera_mode=mode), rig, FakeDet3D(boxes=near), FakeDet2D())
        with pipe:
            f = synthetic_frame(0.0)
            f.images = f.depths = None
            pipe.step(f)
            assert len(pipe.last.fusion.boxes) == 1, mode  # no camera looked: the LiDAR box stays
            pipe.step(synthetic_frame(0.1))  # sync: cameras in this step; async: submitted, not yet fused
            if mode == "sync":
                assert pipe.last.fusion.dropped["lidar_range"] == 1  # the cameras cover the near range
            else:
                assert pipe._worker.wait_idle(5.0)
                nxt = synthetic_frame(0.2)
                nxt.images = nxt.depths = None
                pipe.step(nxt)  # fuses the t=0.1 result: cameras covered the near range
                assert pipe.last.fusion.dropped["lidar_range"] == 1 and pipe.camera_stats()["fused"] == 1
    off = Pipeline.from_config(runtime_cfg(camera_gap_lidar_only=False), rig, FakeDet3D(boxes=near), FakeDet2D())
    with off:
        f = synthetic_frame(0.0)
        f.images = f.depths = None
        off.step(f)
        assert len(off.last.fusion.boxes) == 0  # the thesis rule as written


def test_round_robin_applies_the_near_rule_only_where_its_cameras_looked(rig) -> None:
    """With one camera per sweep, a near LiDAR person behind the robot (outside that camera's image) must stay,
    one in front of it (inside the image) is the camera's to report."""
    front = [2.0, 0.2, -0.1, 0.8, 0.6, 1.73, 0.0]
    back = [-2.0, -0.2, -0.1, 0.8, 0.6, 1.73, 0.0]
    seen_by_cam0 = [rig.cameras[0].project_lidar(np.array([b[:3]])) for b in (front, back)]
    inside = [bool(z[0] > 0 and 0 <= uv[0, 0] < W and 0 <= uv[0, 1] < H) for uv, z in seen_by_cam0]
    assert inside == [True, False]  # the rig's first camera looks forward
    pipe = Pipeline.from_config(runtime_cfg(camera_policy="round_robin", cameras_per_sweep=1), rig,
                                FakeDet3D(boxes=np.array([front, back])), FakeDet2D())
    with pipe:
        pipe.step(synthetic_frame(0.0))  # camera 0 only
        lidar = pipe.last.fusion.boxes[pipe.last.fusion.source == SOURCE_LIDAR]
    assert pipe.last.fusion.dropped["lidar_range"] == 1 and len(lidar) == 1 and lidar[0, 0] == pytest.approx(-2.0)
