"""runtime.pipeline: the per-frame pipeline, its robustness to bad input, concurrency and latency statistics.

Detectors are small fakes with the real call signatures (``det3d(points) -> (boxes, scores)``,
``det2d(images) -> [(xyxy, scores), ...]``); one test uses the real ONNX detectors when an export exists.
"""
from __future__ import annotations

from _isolation import block_prelude

import dataclasses
import hashlib
import json
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from runtime.boxes import transform_boxes
from runtime.calib import default_jackal_rig
from runtime.pipeline import DEFAULT_PIPELINE, MODULES, Frame, Pipeline, PipelineParams, format_latency
from runtime.transforms import make_se3, rot_z

ROOT = Path(__file__).resolve().parents[1]
W, H = 160, 120
BOX2D = (60.0, 20.0, 100.0, 110.0)  # x1 y1 x2 y2 px: the fake person in every camera
LIDAR_BOX = np.array([[5.0, 1.0, -0.1, 0.8, 0.6, 1.73, 0.3]])


def runtime_cfg(**pipeline: object) -> dict:
    from configs.schema import RuntimeConfig

    cfg = dataclasses.asdict(RuntimeConfig())
    cfg["pipeline"].update(pipeline)
    return cfg


class FakeDet3D:
    """Returns fixed boxes; records the clouds it saw."""

    def __init__(self, boxes: np.ndarray = LIDAR_BOX, score: float = 0.9, fail: bool = False) -> None:
        self.boxes, self.score, self.fail, self.calls = boxes, score, fail, []

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.calls.append(points)
        if self.fail:
            raise RuntimeError("fake det3d failure")
        return self.boxes.copy(), np.full(len(self.boxes), self.score)


class FakeDet2D:
    """One person box per image (plus one below the camera threshold); records the batch sizes."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    def __call__(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        self.calls.append(len(images))
        assert all(im.dtype == np.uint8 and im.shape == (H, W, 3) for im in images)
        return [(np.array([BOX2D, (0.0, 0.0, 10.0, 10.0)]), np.array([0.9, 0.1])) for _ in images]


def synthetic_frame(t: float = 0.0, pose: np.ndarray | None = None, n_cam: int = 5) -> Frame:
    """A wall at 4 m and a person (the BOX2D region) at 2 m in every camera; a random cloud."""
    rng = np.random.default_rng(int(t * 10) if np.isfinite(t) else 0)
    depth = np.full((H, W), 4000, np.uint16)
    x1, y1, x2, y2 = (int(v) for v in BOX2D)
    depth[y1:y2, x1 + 4:x2 - 4] = 2000
    pts = np.column_stack([rng.uniform(-10, 10, (2000, 3)), rng.uniform(0, 1, 2000)]).astype(np.float32)
    images = [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(n_cam)]
    return Frame(timestamp=t, points=pts, images=images, depths=[depth.copy() for _ in range(n_cam)],
                 pose=np.eye(4) if pose is None else pose)


@pytest.fixture
def rig():
    return default_jackal_rig(width=W, height=H)


@pytest.fixture
def pipe(rig):
    p = Pipeline.from_config(runtime_cfg(), rig, FakeDet3D(), FakeDet2D())
    yield p
    p.close()


# ----------------------------------------------------------------------------------------------- config


def test_default_pipeline_section_matches_schema() -> None:
    from configs.schema import PipelineConfig, RuntimeConfig

    assert DEFAULT_PIPELINE == dataclasses.asdict(PipelineConfig())
    assert dataclasses.asdict(RuntimeConfig())["pipeline"] == DEFAULT_PIPELINE
    PipelineParams.from_dict(DEFAULT_PIPELINE)
    with pytest.raises(ValueError, match="depth_method"):
        PipelineParams.from_dict({**DEFAULT_PIPELINE, "depth_method": "magic"})
    with pytest.raises(ValueError, match="unknown keys"):
        PipelineParams.from_dict({**DEFAULT_PIPELINE, "foo": 1})


def test_both_branches_off_is_an_error(rig) -> None:
    with pytest.raises(ValueError, match="both"):
        Pipeline.from_config(runtime_cfg(enable_lidar=False), rig, FakeDet3D(), None)


# ----------------------------------------------------------------------------------------------- normal runs


def test_step_fuses_both_branches_in_the_world_frame(pipe) -> None:
    pose = make_se3(rot_z(0.7), [3.0, -2.0, 0.0])
    tracks = pipe.step(synthetic_frame(0.0, pose))
    r = pipe.last
    assert len(r.lidar_boxes) == 1 and len(r.conversion.boxes) == 5  # the 0.1-score 2D boxes were dropped
    assert set(r.conversion.status.values()) == {"ok"}
    assert np.allclose(r.fusion.boxes_world, transform_boxes(pose, r.fusion.boxes))
    assert len(tracks) == len(r.fusion.boxes) == 6  # first n_init steps: every track is reported
    assert set(tracks.dtype.names) >= {"id", "box", "velocity", "confidence"}
    assert np.allclose(np.sort(tracks["box"][:, 0]), np.sort(r.fusion.boxes_world[:, 0]))
    # every lifted person is ~2 m + l_offset horizontally from its camera
    dist = np.hypot(r.conversion.boxes[:, 0], r.conversion.boxes[:, 1])
    assert np.all((dist > 1.9) & (dist < 2.6)), dist
    assert sorted(r.conversion.camera_index.tolist()) == [0, 1, 2, 3, 4]
    assert not pipe.skips


def test_tracks_follow_a_moving_robot(pipe) -> None:
    """The robot drives +x at 1 m/s past a static person: the world-frame track stays put (velocity ~ 0)."""
    det = FakeDet3D()
    pipe.det3d = det
    for k in range(10):
        T = make_se3(translation=[0.1 * k, 0.0, 0.0])
        det.boxes = LIDAR_BOX - np.array([[0.1 * k, 0, 0, 0, 0, 0, 0]])  # the person seen from the robot
        f = synthetic_frame(0.1 * k, T)
        f.images = None  # LiDAR data only this time
        tracks = pipe.step(f)
    assert len(tracks) == 1
    assert np.allclose(tracks["box"][0, :3], LIDAR_BOX[0, :3], atol=1e-6)
    assert np.allclose(tracks["velocity"][0], 0.0, atol=1e-6)


def test_lidar_only_and_camera_only(rig) -> None:
    d3, d2 = FakeDet3D(), FakeDet2D()
    with Pipeline.from_config(runtime_cfg(enable_camera=False), rig, d3, d2) as p:
        assert p.fusion.lidar_range == (0.0, 10.0)  # no cameras for the near range
        p.det3d.boxes = np.array([[1.5, 0.0, -0.1, 0.8, 0.6, 1.73, 0.0]])  # near: kept without cameras
        assert len(p.step(synthetic_frame(0.0))) == 1
        assert d2.calls == [] and p.last.conversion is None and "det2d" not in p.latency()
    d3, d2 = FakeDet3D(), FakeDet2D()
    with Pipeline.from_config(runtime_cfg(), rig, d3, d2, enable_lidar=False) as p:
        tracks = p.step(synthetic_frame(0.0))
        assert d3.calls == [] and len(tracks) == 5 and "det3d" not in p.latency()
        assert p.fusion.lidar_range == (3.0, 10.0)


@pytest.mark.parametrize("parallel", [True, False])
def test_detectors_run_concurrently(rig, parallel: bool) -> None:
    """With ``parallel`` both detectors must be inside their calls at the same time (a barrier proves it)."""
    barrier = threading.Barrier(2, timeout=10)
    threads = set()

    def det3d(points):
        threads.add(threading.get_ident())
        if parallel:
            barrier.wait()
        return LIDAR_BOX, np.array([0.9])

    def det2d(images):
        threads.add(threading.get_ident())
        if parallel:
            barrier.wait()
        return [(np.array([BOX2D]), np.array([0.9])) for _ in images]

    with Pipeline.from_config(runtime_cfg(parallel=parallel), rig, det3d, det2d) as p:
        for k in range(3):
            assert len(p.step(synthetic_frame(0.1 * k))) == 6
    assert (len(threads) == 2) == parallel  # serial: both on the caller's thread
    assert (threading.get_ident() in threads) != parallel


def test_latency_statistics_are_bounded(rig) -> None:
    with Pipeline.from_config(runtime_cfg(latency_window=3), rig, FakeDet3D(), FakeDet2D()) as p:
        for k in range(5):
            p.step(synthetic_frame(0.1 * k))
        lat = p.latency()
    assert list(lat) == list(MODULES)
    for s in lat.values():
        assert s["n"] == 3 and s["mean"] >= 0 and s["std"] >= 0 and s["p95"] >= 0
    assert lat["total"]["mean"] >= lat["conversion"]["mean"]
    assert "p95 ms" in format_latency(lat)


# ----------------------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("points", [np.zeros((0, 4), np.float32), np.full((500, 4), np.nan, np.float32),
                                    None, np.zeros((10, 2), np.float32)])
def test_bad_point_cloud_skips_the_lidar_branch(rig, points, caplog) -> None:
    d3 = FakeDet3D()
    with Pipeline.from_config(runtime_cfg(), rig, d3, FakeDet2D()) as p:
        f = synthetic_frame(0.0)
        f.points = points
        with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
            tracks = p.step(f)
        reason = {0: "empty_points", 500: "empty_points", 10: "bad_points"}.get(None if points is None else len(points),
                                                                               "missing_points")
        assert p.skips == {reason: 1} and d3.calls == []
        assert len(tracks) == 5 and len(p.last.lidar_boxes) == 0  # the cameras still see the five people
        assert "LiDAR branch skipped" in caplog.text


def test_nonfinite_detections_warn_once_not_every_frame(rig, caplog) -> None:
    boxes = np.vstack([LIDAR_BOX, np.full((1, 7), np.nan)])  # one good box, one NaN box from the detector
    p = Pipeline.from_config(runtime_cfg(), rig, FakeDet3D(boxes=boxes), None)
    with p, caplog.at_level(logging.WARNING):
        for k in range(5):
            p.step(Frame(timestamp=0.1 * k, points=synthetic_frame(0.1 * k).points))
        assert len(p.last.fusion.boxes) == 1  # the good box survives
    assert p.skips["nonfinite_boxes"] == 5
    warnings = [r for r in caplog.records if "non-finite" in r.getMessage()]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]  # first frame only (then every 100th)


def test_missing_image_or_depth_skips_that_camera(pipe, caplog) -> None:
    f = synthetic_frame(0.0)
    f.images[1] = None
    f.depths[3] = None
    with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
        pipe.step(f)
    assert pipe.det2d.calls == [3]
    assert pipe.skips == {"missing_image": 1, "missing_depth": 1}
    assert pipe.camera_skips["cam1"] == {"missing_image": 1} and pipe.camera_skips["cam3"] == {"missing_depth": 1}
    assert sorted(pipe.last.conversion.camera_index.tolist()) == [0, 2, 4]
    assert "'cam1'" in caplog.text and "'cam3'" in caplog.text
    f = synthetic_frame(0.1)
    f.images = f.depths = None  # no camera data at all: LiDAR goes on, one count (not one per camera)
    assert len(pipe.step(f)) >= 1 and pipe.skips["missing_image"] == 1 and pipe.skips["no_camera_data"] == 1


def test_wrong_size_depth_skips_that_camera_with_a_warning(pipe, caplog) -> None:
    f = synthetic_frame(0.0)
    f.depths[2] = np.zeros((H // 2, W // 2), np.uint16)
    f.images[4] = np.zeros((H, W + 8, 3), np.uint8)  # a colour image of the wrong size too
    with caplog.at_level(logging.WARNING):
        tracks = pipe.step(f)
    assert pipe.skips == {"bad_depth": 1, "bad_image": 1}
    assert pipe.last.conversion.status == {"cam0": "ok", "cam1": "ok", "cam2": "bad_depth", "cam3": "ok"}
    assert "camera 'cam2'" in caplog.text and "80x60" in caplog.text and "camera 'cam4'" in caplog.text
    assert sorted(pipe.last.conversion.camera_index.tolist()) == [0, 1, 3]
    assert len(tracks) == 4  # 1 LiDAR + 3 cameras


def test_non_rigid_pose_and_bad_timestamp_raise(pipe) -> None:
    f = synthetic_frame(0.0, pose=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"Frame.pose \(T_world_from_lidar\) is not a rigid"):
        pipe.step(f)
    with pytest.raises(ValueError, match="finite"):
        pipe.step(synthetic_frame(float("nan")))
    f = synthetic_frame(0.0)
    f.images = f.images[:4]
    with pytest.raises(ValueError, match="5 cameras"):
        pipe.step(f)


def test_timestamp_going_backwards_is_ignored(pipe, caplog) -> None:
    for k in range(4):
        tracks = pipe.step(synthetic_frame(0.1 * k))
    n_det = len(pipe.det3d.calls)
    with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
        again = pipe.step(synthetic_frame(0.15))
    assert "before the previous one" in caplog.text
    assert pipe.skips == {"timestamp_backwards": 1} and len(pipe.det3d.calls) == n_det
    assert np.array_equal(again, tracks) and pipe.tracker.last_timestamp == pytest.approx(0.3)
    assert len(pipe.step(synthetic_frame(0.4))) == len(tracks)  # and it goes on


def test_a_failing_detector_skips_its_branch(rig, caplog) -> None:
    with Pipeline.from_config(runtime_cfg(), rig, FakeDet3D(fail=True), FakeDet2D()) as p:
        with caplog.at_level(logging.ERROR, logger="runtime.pipeline"):
            tracks = p.step(synthetic_frame(0.0))
    assert p.skips == {"det3d_error": 1} and len(tracks) == 5 and "det3d failed" in caplog.text


# ----------------------------------------------------------------------------------------------- builders


def test_from_export_needs_the_onnx_files_of_the_enabled_branches(tmp_path: Path, rig) -> None:
    (tmp_path / "runtime.json").write_text(json.dumps(runtime_cfg()))
    with pytest.raises(FileNotFoundError, match="tanet_ped.onnx"):
        Pipeline.from_export(tmp_path, rig=rig)
    with pytest.raises(FileNotFoundError, match="yolo_person.onnx"):
        Pipeline.from_export(tmp_path, rig=rig, enable_lidar=False)


def _export_dir() -> Path | None:
    d = os.environ.get("JACKAL_EXPORT_DIR")
    for cand in ([Path(d)] if d else []) + [ROOT / "outputs" / "export"]:
        if all((cand / n).is_file() for n in ("runtime.json", "tanet_ped.onnx", "yolo_person.onnx")):
            return cand
    return None


@pytest.mark.skipif(not (ROOT / "runtime" / "detector3d.py").is_file() or _export_dir() is None,
                    reason="needs runtime/detector3d.py and an export (set JACKAL_EXPORT_DIR)")
def test_real_exported_detectors(rig) -> None:
    with Pipeline.from_export(_export_dir(), rig=default_jackal_rig()) as p:
        f = synthetic_frame(0.0)
        f.images = [np.zeros((480, 640, 3), np.uint8)] * 5
        f.depths = [np.full((480, 640), 3000, np.uint16)] * 5
        tracks = p.step(f)
        assert tracks.dtype.names[0] == "id" and set(p.latency()) >= {"det3d", "det2d", "total"}


# ----------------------------------------------------------------------------------------------- isolation

_CHILD = block_prelude() + r"""
import numpy as np
from runtime.calib import default_jackal_rig
from runtime.pipeline import Frame, Pipeline
cfg = __CFG__
rig = default_jackal_rig(width=160, height=120)
det3d = lambda p: (np.array([[5.0, 0, -0.1, 0.8, 0.6, 1.7, 0]]), np.array([0.9]))
det2d = lambda ims: [(np.array([[60.0, 20, 100, 110]]), np.array([0.9])) for _ in ims]
depth = np.full((120, 160), 2000, np.uint16)
with Pipeline.from_config(cfg, rig, det3d, det2d) as p:
    for k in range(3):
        f = Frame(0.1 * k, np.ones((100, 4), np.float32), [np.zeros((120, 160, 3), np.uint8)] * 5, [depth] * 5)
        tracks = p.step(f)
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "open3d", "datasets", "models", "configs"))
assert not leaked, leaked
print("TRACKS", len(tracks))
"""


def test_pipeline_runs_where_torch_and_open3d_cannot_be_imported() -> None:
    child = _CHILD.replace("__CFG__", repr(runtime_cfg()))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env=env)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.split("TRACKS")[1]) >= 1


# ----------------------------------------------------------------------------------------------- simulator


def test_oracle_detectors_on_simulated_frames_track_the_people() -> None:
    """Ground-truth boxes as detections: the tracks sit on the people's world boxes."""
    from datasets.sim.config import small_test_config
    from datasets.sim.simulator import SequenceSimulator

    cfg = small_test_config(frames=5, width=W, height=H, people=(4.0, 6.0))
    sim = list(SequenceSimulator(cfg, seed=3, frames=5, camera_stride=1))
    by_len = {len(f.sample.points): f.sample.boxes.positives.boxes for f in sim}
    by_img = {hashlib.md5(c.image.tobytes()).hexdigest(): c.boxes2d.boxes for f in sim for c in f.sample.cameras}
    det3d = lambda p: (by_len[len(p)], np.full(len(by_len[len(p)]), 0.9))  # noqa: E731
    det2d = lambda ims: [(by_img[hashlib.md5(i.tobytes()).hexdigest()],  # noqa: E731
                          np.full(len(by_img[hashlib.md5(i.tobytes()).hexdigest()]), 0.8)) for i in ims]
    with Pipeline.from_config(runtime_cfg(), sim[0].sample.calib, det3d, det2d) as p:
        for f in sim:
            tracks = p.step(Frame.from_sample(f.sample))
    truth = transform_boxes(sim[-1].sample.T_world_from_lidar, sim[-1].sample.boxes.positives.boxes)
    assert len(tracks) >= 3 and not p.skips
    d = np.hypot(*(tracks["box"][:, None, :2] - truth[None, :, :2]).transpose(2, 0, 1)).min(axis=1)
    assert np.all(d < 0.3), d


def test_a_cloud_without_intensity_runs_the_lidar_branch(pipe, caplog) -> None:
    """An (N, 3) cloud (drivers, PCD files) used to turn the LiDAR branch off with a traceback on every frame."""
    from runtime.points import MISSING_INTENSITY

    with caplog.at_level(logging.WARNING, logger="runtime.pipeline"):
        for k in range(3):
            f = synthetic_frame(0.1 * k)
            f.points = f.points[:, :3].copy()
            tracks = pipe.step(f)
    seen = pipe.det3d.calls[-1]
    assert seen.shape[1] == 4 and np.all(seen[:, 3] == MISSING_INTENSITY)
    assert pipe.skips["no_intensity"] == 3 and "det3d_error" not in pipe.skips
    assert np.any(np.all(np.isclose(tracks["box"][:, :2], LIDAR_BOX[0, :2]), axis=1))  # the LiDAR person is tracked
    assert caplog.text.count("has no intensity column") == 1
