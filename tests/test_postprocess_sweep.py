"""evaluation.postprocess_sweep: the grid parser, a sweep on hand-made raw outputs, and the CLI's errors."""
from __future__ import annotations

import numpy as np
import pytest

from evaluation.postprocess_sweep import main, parse_grid, sweep
from runtime.anchors import AnchorSpec, make_anchors
from runtime.postprocess3d import PostProcess3DParams
from runtime.voxelize import PillarGrid


def test_parse_grid() -> None:
    assert parse_grid(["0.3,0.3", "0.5,0"]) == [(0.3, 0.3), (0.5, 0.0)]
    with pytest.raises(ValueError, match="'0.3'"):
        parse_grid(["0.3"])
    with pytest.raises(ValueError, match="1.5,0"):
        parse_grid(["1.5,0"])


def test_sweep_a_duplicate_costs_precision_until_the_nms_removes_it() -> None:
    """One person per frame, found by both anchor rotations of one cell (the yaw-90 deg candidate scored lower):
    their 0.8 x 0.45 m rectangles overlap at BEV IoU 0.39, so NMS 0.5 keeps both (a false box), NMS 0.3 one."""
    grid = PillarGrid((0.2, 0.2, 3.0), (-10.0, -10.0, -0.6, 10.0, 10.0, 2.4), 32, 12000, "first")
    anchors = make_anchors(grid, AnchorSpec((0.8, 0.45, 1.73), (0.0, np.pi / 2), 0.365), 1).reshape(-1, 7)
    A = len(anchors)
    cell = (50 * 100 + 60) * 2  # row 50, column 60: the yaw-0 anchor, the yaw-90 one is cell + 1
    raw = {"box": np.zeros((1, A, 7), np.float32), "box_fine": np.zeros((1, A, 7), np.float32),
           "cls_fine": np.full((1, A), -12.0, np.float32), "dir_fine": np.zeros((1, A, 2), np.float32)}
    raw["cls_fine"][0, cell], raw["cls_fine"][0, cell + 1] = 3.0, 1.0
    raw["dir_fine"][0, :, 0] = 1.0
    gt = anchors[cell][None].astype(np.float32)
    params = PostProcess3DParams(score_threshold=0.05, nms_iou=0.5, pre_nms_top_k=100, max_detections=50,
                                 dir_offset=np.pi / 4, num_dir_bins=2, vote_iou=0.0, iou_alpha=0.0)
    rows = sweep([raw] * 3, [(gt, np.zeros(1, bool))] * 3, anchors, params, [(0.5, 0.0), (0.3, 0.0), (0.3, 0.3)])
    assert rows[0]["precision@0.25/roi10"] == pytest.approx(0.5) and rows[0]["recall@0.25/roi10"] == 1.0
    assert rows[1]["precision@0.25/roi10"] == pytest.approx(1.0) and rows[1]["recall@0.25/roi10"] == 1.0
    assert rows[0]["ap3d@0.25/roi10"] == pytest.approx(1.0)  # the duplicate is scored below the person
    assert [r["nms_iou"] for r in rows] == [0.5, 0.3, 0.3] and rows[2]["vote_iou"] == 0.3


def test_the_cli_names_a_missing_export(tmp_path, caplog) -> None:
    assert main(["--export-dir", str(tmp_path / "nope"), "--split-dir", str(tmp_path)]) == 2
    assert "nope/tanet_ped.onnx" in caplog.text
    assert main(["--export-dir", str(tmp_path), "--split-dir", str(tmp_path), "--grid", "x"]) == 2
    assert "'x'" in caplog.text
