"""evaluation.box_errors: best detection per labelled box, error statistics, and the error-group removal."""
from __future__ import annotations

import numpy as np
import pytest

from evaluation.box_errors import main, pair_errors, summarise_errors


def _gt(n: int) -> np.ndarray:
    g = np.zeros((n, 7))
    g[:, 0] = np.arange(n) * 3.0 + 2.0
    g[:, 2] = -0.5 + 0.85
    g[:, 3:6] = [0.9, 0.5, 1.7]
    return g


def test_perfect_detections_have_zero_errors_and_a_missing_one_is_unmatched() -> None:
    g = _gt(3)
    iou, err, best = pair_errors(g, g[:2][::-1])
    assert iou[:2] == pytest.approx([1.0, 1.0]) and iou[2] == 0.0
    assert list(best) == [1, 0, -1] and np.isnan(err[2]).all()
    assert np.allclose(err[:2], 0.0)
    rep = summarise_errors(g, iou, err)
    assert rep["gt"] == 3 and rep["matched@0.25"] == 2 and rep["iou3d>=0.5_of_matched"] == 1.0
    none = pair_errors(g, np.zeros((0, 7)))
    assert (none[0] == 0).all() and np.isnan(none[1]).all() and (none[2] == -1).all()


def test_a_length_error_is_the_group_whose_removal_restores_iou() -> None:
    g = _gt(4)
    p = g.copy()
    p[:, 3] = 0.3  # every detection 0.6 m too short: IoU3D 1/3, matched but below 0.5
    p[:, 6] = np.pi  # a heading flipped by pi is the same pedestrian box: folded to 0
    iou, err, _ = pair_errors(g, p)
    assert np.allclose(iou, 1 / 3)
    assert np.allclose(err[:, 3], -0.6) and np.allclose(err[:, 6], 0.0, atol=1e-12)
    rep = summarise_errors(g, iou, err)
    assert rep["iou3d>=0.5_of_matched"] == 0.0
    assert rep["errors"]["l"]["median"] == pytest.approx(-0.6)
    assert rep["iou3d>=0.5_with_group_removed"] == {"centre xy": 0.0, "z": 0.0, "size lwh": 1.0, "yaw": 0.0}


def test_the_cli_names_a_missing_export(tmp_path, caplog) -> None:
    assert main(["--export-dir", str(tmp_path / "nope"), "--split-dir", str(tmp_path)]) == 2
    assert "nope/tanet_ped.onnx" in caplog.text
