"""evaluation.sim_to_real: the verdicts of one sweep's boxes and the summary (the command itself needs an export
and KITTI frames: docs/sim.md)."""
from __future__ import annotations

import numpy as np

from evaluation.sim_to_real import check_frame, summarise

PED = [0.6, 0.6, 1.7, 0.0]


def box(x: float, y: float) -> list:
    return [x, y, -0.6, *PED]


def test_verdicts_one_to_one_best_first_and_ignore_boxes() -> None:
    gt = np.array([box(8.0, -2.0), box(3.0, 3.0)])  # a pedestrian and a cyclist (ignore)
    ignore = np.array([False, True])
    dets = np.array([box(8.05, -2.0), box(8.1, -2.05), box(3.0, 3.05), box(12.0, 0.0)])
    scores = np.array([0.7, 0.9, 0.8, 0.6])
    r = check_frame(dets, scores, gt, ignore)
    assert [d["verdict"] for d in r["detections"]] == ["false", "true", "ignored", "false"]  # 0.9 took the person
    assert r["found"] == 1 and r["pedestrians"] == 1 and r["pedestrian_best_iou"][0] > 0.5
    s = summarise([{"frame": "000000", "copy": 0, "view": "full", **r}], 0.5)
    assert s["full"]["recall"] == 1.0 and s["full"]["false_per_sweep_mean"] == 2.0
    assert s["full"]["false_per_sweep_by_range"] == {"0-5m": 0.0, "5-10m": 1.0, "10-20m": 1.0}


def test_no_detection_and_no_pedestrian() -> None:
    r = check_frame(np.zeros((0, 7)), np.zeros(0), np.array([box(5.0, 0.0)]), np.array([False]))
    assert r["found"] == 0 and r["pedestrian_best_iou"] == [0.0]
    r = check_frame(np.array([box(5.0, 0.0)]), np.array([0.9]), np.zeros((0, 7)), np.zeros(0, bool))
    assert [d["verdict"] for d in r["detections"]] == ["false"]
