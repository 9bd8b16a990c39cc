"""``python eval.py`` (evaluation/run_eval.py, ablation.py, figures.py, report.py).

* End to end: an export of two tiny random-weight checkpoints (as tests/test_export.py builds them, parity check
  skipped), then ``eval.py`` as a subprocess on the tiny simulated ``sim_smoke`` test split, and on a folder of
  robot-format sequences with a broken and an unlabelled one: ``metrics.json`` keys, ``report.md``, the PNGs,
  the skips.
* Mechanics without ONNX: oracle detectors (the frame's ground truth) through the real pipeline: perfect LiDAR
  detections give fused / LiDAR-only recall 1; replaying the cached outputs reproduces the pipeline's fused
  boxes and tracks; the fusion-rule rows change what they should on hand-made cached frames.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

import configs
from configs.schema import RuntimeConfig
from evaluation.ablation import AblationRow, CachedFrame, default_rows, replay
from evaluation.run_eval import (EvalInputError, ablation_metrics, compute_metrics, load_pipeline_parts,
                                 load_sequences, run_sequences)

REPO = Path(__file__).resolve().parents[1]
METRIC_KEYS = {"meta", "input", "detection", "ap_lidar", "coco_2d", "tracking", "latency_ms", "ablation", "thesis"}


def _runtime(**over: Any) -> Dict[str, Any]:
    rt = dataclasses.asdict(RuntimeConfig())
    rt["pipeline"]["parallel"] = False
    rt.update(over)
    return rt


@pytest.fixture(scope="module")
def smoke_data(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Any]:
    """The ``sim_smoke`` test split (1 sequence x 4 frames, cameras every 2nd frame), generated once."""
    data = tmp_path_factory.mktemp("evaldata")
    conf = configs.to_dataclass(configs.compose_config(["dataset=sim_smoke", f"data_root={data}", "split=test"]))
    seqs, skipped = load_sequences(conf)
    assert not skipped and len(seqs) == 1
    return {"data": data, "conf": conf, "seqs": seqs}


class _Oracle3D:
    """det3d returning the ground truth of the frames in order (score 0.9)."""

    def __init__(self, seq: Any) -> None:
        self.queue = [s.boxes.boxes[~s.boxes.ignore] for s in seq]

    def __call__(self, points: np.ndarray):
        b = self.queue.pop(0)
        return b.copy(), np.full(len(b), 0.9)


class _Oracle2D:
    """det2d returning the 2D ground truth of the camera frames' images, in order."""

    def __init__(self, seq: Any) -> None:
        self.queue: List[List[np.ndarray]] = [[c.boxes2d.boxes for c in s.cameras if c.image is not None]
                                              for s in seq if any(c.image is not None for c in s.cameras)]

    def __call__(self, images: List[np.ndarray]):
        boxes = self.queue.pop(0)
        assert len(boxes) == len(images)
        return [(b.copy(), np.full(len(b), 0.8)) for b in boxes]


def test_perfect_lidar_detections_give_recall_one(smoke_data: Dict[str, Any]) -> None:
    seq = smoke_data["seqs"][0]
    rt = _runtime()
    res = run_sequences([seq], rt, _Oracle3D(seq), None)
    assert len(res[0].frames) == len(seq)
    m = compute_metrics(res, rt)
    cell = m["detection"]["lidar"]["results"]["iou0.50/roi5"]
    assert cell["num_gt"] > 0 and cell["recall"] == 1.0 and cell["precision"] == 1.0
    ab = ablation_metrics(res, rt, [AblationRow("LiDAR only", camera=False), AblationRow("fused")])
    for row in ab:  # no camera branch: the fused row is LiDAR-only too (fusion range from 0 m)
        assert row["iou0.50/roi5"]["recall"] == 1.0 and row["iou0.50/roi5"]["precision"] == 1.0, row["row"]
        assert row["frames"] == "all" and row["tracking"]["MOTA"] is not None
    assert m["tracking"]["operating_point"]["tp"] > 0


def test_replay_reproduces_the_pipeline(smoke_data: Dict[str, Any]) -> None:
    seq = smoke_data["seqs"][0]
    rt = _runtime()
    rt["tracker"]["n_init"] = 1
    res = run_sequences([seq], rt, _Oracle3D(seq), _Oracle2D(seq))[0]
    assert sum(f.camera_input for f in res.frames) == 2 and res.frames[0].rgbd is not None
    assert len(res.frames[0].det2d) > 0 and res.frames[0].gt2d
    out = replay([f.cached() for f in res.frames], rt, AblationRow("fused"))
    assert sum(len(f.tracks[0]) for f in res.frames) > 0
    for f, p in zip(res.frames, out):
        np.testing.assert_allclose(p.fused_boxes, f.fused[0])
        np.testing.assert_allclose(p.fused_scores, f.fused[1])
        np.testing.assert_array_equal(p.track_ids, f.tracks[0])
        np.testing.assert_allclose(p.track_boxes, f.tracks[1], atol=1e-9)
    m = compute_metrics([res], rt)
    assert m["coco_2d"]["AP50"] == pytest.approx(1.0)  # the 2D oracle is the 2D ground truth
    assert m["detection"]["rgbd"] is not None and m["detection"]["fused"] is not None


class _DropDepth:
    """``seq`` with the depth image of camera ``cam`` removed on frame ``frame`` (genuinely bad input)."""

    def __init__(self, seq: Any, frame: int, cam: int) -> None:
        self.seq, self.frame, self.cam = seq, frame, cam

    def __getattr__(self, name: str) -> Any:
        return getattr(self.seq, name)

    def __len__(self) -> int:
        return len(self.seq)

    def __getitem__(self, i: int) -> Any:
        sample = self.seq[i]
        if i == self.frame:
            sample.cameras[self.cam].depth_mm = None
        return sample


def test_lidar_only_frames_log_one_summary_line(smoke_data: Dict[str, Any], caplog: pytest.LogCaptureFixture) -> None:
    seq = smoke_data["seqs"][0]
    o3, o2 = _Oracle3D(seq), _Oracle2D(seq)
    o3.queue *= 2
    o2.queue *= 2
    with caplog.at_level(logging.INFO):
        res = run_sequences([seq, seq], _runtime(), o3, o2)  # 2 sequences x 4 frames, 2 of each without images
    summary = [r for r in caplog.records if "had no camera input" in r.getMessage()]
    assert len(summary) == 1 and summary[0].getMessage().startswith("4 of 8 frames had no camera input")
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING], [r.getMessage() for r in caplog.records]
    assert all(r.skips == {} for r in res)  # a planned LiDAR-only frame is no pipeline skip
    gap = [f for r in res for f in r.frames if not f.camera_input]
    assert len(gap) == 4 and all(f.rgbd is None and "conversion" not in f.latency_ms for f in gap)

    # a camera frame whose camera lacks its depth image is still warned about (and counted)
    caplog.clear()
    no_boxes = lambda images: [(np.zeros((0, 4)), np.zeros(0)) for _ in images]  # noqa: E731
    with caplog.at_level(logging.INFO):
        res = run_sequences([_DropDepth(seq, 0, 1)], _runtime(), _Oracle3D(seq), no_boxes)
    warned = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warned) == 1 and "'cam1': no depth image" in warned[0], warned
    assert res[0].skips == {"missing_depth": 1}
    assert sum("had no camera input" in r.getMessage() for r in caplog.records) == 1


def test_ablation_rows_switch_the_fusion_rules() -> None:
    rt = _runtime()
    near = np.array([[1.0, 0.0, -0.3, 0.6, 0.6, 1.7, 0.0]])  # inside the cameras' range, below lidar_range[0]
    far = np.array([[6.0, 1.0, -0.3, 0.6, 0.6, 1.7, 0.0]])
    # two lifted camera boxes of the near person 0.35 m apart: a collision (< r_dist) but no duplicate
    cam = np.array([[1.0, 0.0, -0.3, 0.4, 0.4, 1.8, 0.0], [1.35, 0.0, -0.3, 0.4, 0.4, 1.8, 0.0]])
    frames = [CachedFrame(i, 0.1 * i, np.eye(4), True, np.vstack([near, far]), np.array([0.9, 0.9]),
                          cam, np.array([0.6, 0.5])) for i in range(3)]
    rows = {r.name: r for r in default_rows()}
    assert len(rows) == 3 + 6 + 4
    n = {name: [len(p.fused_boxes) for p in replay(frames, rt, rows[name])] for name in rows}
    assert n["fused"] == [2] * 3  # far LiDAR + one near camera box (collision rule drops the other)
    assert n["LiDAR only"] == [2] * 3  # near and far LiDAR boxes (range from 0 m without cameras)
    assert n["RGB-D only"] == [1] * 3
    assert n["no collisions"] == [3] * 3
    assert n["no duplicates"] == [2] * 3
    assert n["no lidar range"] == [2] * 3  # near LiDAR kept, the near camera boxes suppressed by it
    assert n["no camera suppression"] == [2] * 3
    # a frame without camera input fuses like the LiDAR-only pipeline (eval.camera_gap_lidar_only)
    gap = [dataclasses.replace(f, camera_input=False, camera_boxes=np.zeros((0, 7)), camera_scores=np.zeros(0))
           for f in frames]
    assert [len(p.fused_boxes) for p in replay(gap, rt, rows["fused"])] == [2] * 3
    assert [len(p.fused_boxes) for p in replay(gap, rt, rows["fused"], camera_gap_lidar_only=False)] == [1] * 3
    tr = replay(frames, rt, rows["tracker 2D n_term=5"])
    assert len(tr[-1].track_ids) == 2


def test_bad_input_messages(tmp_path: Path, smoke_data: Dict[str, Any]) -> None:
    with pytest.raises(EvalInputError, match="runtime.json"):
        load_pipeline_parts(tmp_path)
    conf = dataclasses.replace(smoke_data["conf"], eval=dataclasses.replace(smoke_data["conf"].eval,
                                                                             data_dir=str(tmp_path)))
    with pytest.raises(EvalInputError, match="no robot-format sequence"):
        load_sequences(conf)
    seq = smoke_data["seqs"][0]
    res = run_sequences([seq], _runtime(), lambda p: (np.zeros((0, 7)), np.zeros(0)), None)
    res[0].labelled = False  # a split without ground truth: counts and latency only
    m = compute_metrics(res, _runtime())
    assert m["detection"]["lidar"] is None and m["tracking"] is None and m["latency_ms"]["det3d"]["n"] == len(seq)


# --------------------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def export_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny random-weight TANet-ped + YOLOv4-tiny checkpoints (tests/test_export.py's), exported without parity."""
    import torch

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_export import TANET_OVERRIDES, YOLO_OVERRIDES, _env, _save_checkpoint

    from models.tanet import build_tanet_from_config
    from models.yolo import build_yolo
    from training.tanet_task import build_arch

    tmp = tmp_path_factory.mktemp("evalexport")
    work = tmp / "work"
    common = ["trainer=smoke", f"work_dir={work}", f"data_root={tmp / 'data'}"]
    torch.manual_seed(0)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg3 = configs.compose_config([*common, *TANET_OVERRIDES])
        det3 = configs.to_dataclass(cfg3).detector
        _save_checkpoint(cfg3, build_tanet_from_config(det3, build_arch(det3)).eval(),
                         work / "train" / "tanet_ped" / "unit" / "last.pt", step=1)
        cfg2 = configs.compose_config([*common, *YOLO_OVERRIDES])
        det2 = configs.to_dataclass(cfg2).detector
        _save_checkpoint(cfg2, build_yolo(det2.variant, det2.num_classes).eval(),
                         work / "train" / "yolo_person_tiny" / "unit" / "last.pt", step=1)
    finally:
        torch.set_num_threads(n)
    res = subprocess.run([sys.executable, str(REPO / "export.py"), f"work_dir={work}", "export.parity_samples=0",
                          "runtime.lidar_score_threshold=0.3", "runtime.onnx.intra_op_threads=1"],
                         cwd=tmp, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-4000:]
    return work / "export"


def _eval(args: List[str], cwd: Path) -> subprocess.CompletedProcess:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_export import _env

    return subprocess.run([sys.executable, str(REPO / "eval.py"), *args], cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=300)


def test_eval_cli_on_the_smoke_split(export_dir: Path, smoke_data: Dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "eval"
    res = _eval(["split=test", "dataset=sim_smoke", f"data_root={smoke_data['data']}", f"eval.export_dir={export_dir}",
                 "eval.max_frames=3", f"eval.out_dir={out}"], tmp_path)
    assert res.returncode == 0, res.stdout[-6000:]
    m = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(m)
    assert m["input"]["frames"] == 3 and m["input"]["camera_frames"] == 2
    assert {"lidar", "lidar_camera_frames", "rgbd", "fused", "tracks"} <= set(m["detection"])
    # the LiDAR row on the camera frames scores the ground truth of the fused row (the camera frames), a subset of
    # the all-frames LiDAR row's
    gt = {k: m["detection"][k]["results"]["iou0.25/roi10"]["num_gt"] for k in ("lidar", "lidar_camera_frames", "fused")}
    assert gt["lidar_camera_frames"] == gt["fused"] <= gt["lidar"], gt
    assert {"iou0.25/roi5", "iou0.50/roi10"} <= set(m["detection"]["lidar"]["results"])
    assert "ap3d@0.50/roi10" in m["ap_lidar"] and "AP50" in m["coco_2d"] and "sAMOTA" in m["tracking"]
    assert {"det3d", "det2d", "conversion", "fusion_tracking"} <= set(m["latency_ms"])
    assert {"mean", "std", "p95"} <= set(m["latency_ms"]["det3d"])
    assert len(m["ablation"]) == 13 + 2  # the thesis ablation and the "tracker preset" rows (thesis, robot)
    assert [r["row"] for r in m["ablation"][-2:]] == ["tracker preset thesis", "tracker preset robot"]
    report = (out / "report.md").read_text()
    assert "0.7287" in report and "35.3" in report and "## Ablation" in report
    for png in ("pr_curves_lidar.png", "bev_frame.png", "trajectories.png", "latency.png"):
        assert (out / png).stat().st_size > 1000, png
        assert f"]({png})" in report
    assert "thesis LiDAR" in res.stdout and "LiDAR (TANet-ped) (camera frames)" in res.stdout  # the summary table


def test_eval_cli_surfaces_broken_and_unlabelled_sequences(export_dir: Path, smoke_data: Dict[str, Any],
                                                           tmp_path: Path) -> None:
    src = smoke_data["seqs"][0].path
    root = tmp_path / "robot"
    for name in ("good", "broken", "unlabelled"):
        shutil.copytree(src, root / name)
    (root / "broken" / "velodyne" / "000001.bin").unlink()  # a frame listed in the index without its cloud
    shutil.rmtree(root / "unlabelled" / "label_3d")
    out = tmp_path / "eval"
    res = _eval([f"eval.data_dir={root}", f"eval.export_dir={export_dir}", "eval.ablation=false",
                 "eval.figures=false", f"eval.out_dir={out}"], tmp_path)
    assert res.returncode == 0, res.stdout[-6000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["input"]["sequences"] == ["good", "unlabelled"]
    assert [s["sequence"] for s in m["input"]["skipped_sequences"]] == ["broken"]
    assert "000001.bin" in m["input"]["skipped_sequences"][0]["error"]
    assert m["input"]["unlabelled_sequences"] == ["unlabelled"]
    assert m["detection"]["lidar"]["results"]["iou0.25/roi10"]["num_gt"] > 0  # only "good" is scored
    assert m["ablation"] is None
    report = (out / "report.md").read_text()
    assert "skipped sequences" in report and "unlabelled (not scored)" in report
    res = _eval([f"eval.data_dir={tmp_path / 'nothing'}", f"eval.export_dir={export_dir}"], tmp_path)
    assert res.returncode == 2 and "no such folder" in res.stdout
