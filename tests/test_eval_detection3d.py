"""KITTI-style AP|R40, precision / recall, RoIs, ignore boxes and range bins (evaluation.detection3d)."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.detection3d import (FrameGroundTruth, FramePredictions, average_precision, evaluate_detections,
                                    match_frame)

REPO = Path(__file__).resolve().parents[1]


def ped(x: float, y: float, yaw: float = 0.0) -> list:
    """A pedestrian-sized box standing on the floor (z centre 0.365 m for a 0.5 m-high sensor)."""
    return [x, y, 0.365, 0.8, 0.6, 1.73, yaw]


def boxes(*centres) -> np.ndarray:
    return np.array([ped(*c) for c in centres], dtype=float).reshape(-1, 7)


def test_identical_predictions_and_ground_truth_are_perfect():
    gt = boxes((1.0, 0.5), (4.0, -1.0, 0.4), (7.0, 2.0, 1.2), (-3.5, -8.0, -2.0))
    m = evaluate_detections([FramePredictions(gt[:2], np.array([0.9, 0.8])), FramePredictions(gt[2:], np.array([0.7, 0.6]))],
                            [FrameGroundTruth(gt[:2]), FrameGroundTruth(gt[2:])])
    for t in ("0.25", "0.50"):
        for roi in ("roi5", "roi10"):
            for key in (f"ap3d@{t}/{roi}", f"apbev@{t}/{roi}", f"precision@{t}/{roi}", f"recall@{t}/{roi}"):
                assert m[key] == pytest.approx(1.0), key
        for b in ("range0-3", "range3-5", "range5-10"):
            assert m[f"precision@{t}/roi10/{b}"] == pytest.approx(1.0)
            assert m[f"recall@{t}/roi10/{b}"] == pytest.approx(1.0)
    assert (m["num_gt/roi10"], m["num_gt/roi5"]) == (4.0, 2.0)  # (7, 2) and (-3.5, -8) are outside +-5 m
    assert m["num_gt/roi10/range0-3"] == 1.0 and m["num_gt/roi10/range3-5"] == 1.0
    assert m["num_gt/roi10/range5-10"] == 2.0


def test_all_missed_gives_zero_recall_without_division_by_zero():
    gt = boxes((2.0, 0.0), (6.0, 1.0))
    with np.errstate(all="raise"):
        nothing = evaluate_detections([(np.zeros((0, 7)), np.zeros(0))], [(gt, None)])
        far = evaluate_detections([(boxes((-2.0, -2.0)), np.array([0.9]))], [(gt, None)])
    for m in (nothing, far):
        assert m["recall@0.50/roi10"] == 0.0 and m["recall@0.25/roi10"] == 0.0
        assert m["ap3d@0.25/roi10"] == 0.0 and m["apbev@0.50/roi10"] == 0.0
        assert m["recall@0.50/roi10/range0-3"] == 0.0
    assert math.isnan(nothing["precision@0.50/roi10"])  # no detection counted: undefined, not an error
    assert far["precision@0.50/roi10"] == 0.0  # one false positive
    # no ground truth anywhere: recall and AP undefined
    empty = evaluate_detections([(gt, np.array([0.9, 0.9]))], [(np.zeros((0, 7)), None)])
    assert math.isnan(empty["recall@0.50/roi10"]) and math.isnan(empty["ap3d@0.50/roi10"])
    assert empty["precision@0.50/roi10"] == 0.0


def test_detection_on_an_ignore_box_is_neither_tp_nor_fp():
    gt = boxes((2.0, 0.0), (4.0, 3.0))
    ignore = np.array([False, True])
    pred = boxes((2.0, 0.0), (4.0, 3.0))
    m = evaluate_detections([(pred, np.array([0.9, 0.95]))], [FrameGroundTruth(gt, ignore)])
    assert m["precision@0.50/roi10"] == 1.0 and m["recall@0.50/roi10"] == 1.0
    assert m["ap3d@0.50/roi10"] == 1.0 and m["num_gt/roi10"] == 1.0
    assert math.isnan(m["precision@0.50/roi10/range5-10"])  # its only detection (at 5 m) is ignored
    # an unmatched ignore box is not a miss either
    m = evaluate_detections([(pred[:1], np.array([0.9]))], [FrameGroundTruth(gt, ignore)])
    assert m["recall@0.50/roi10"] == 1.0
    # a true positive is preferred over an ignore box when a detection overlaps both
    oc, _ = match_frame(np.array([[0.6, 0.9]]), np.array([0.8]), np.array([False, True]), 0.5)
    assert oc.tolist() == [1]


def test_boxes_outside_the_roi_are_dropped_on_both_sides():
    gt = boxes((2.0, 1.0))
    pred = boxes((2.0, 1.0), (3.0, 7.0), (-8.0, 0.0))  # two false positives outside +-5 m (inside +-10 m)
    m = evaluate_detections([(pred, np.array([0.8, 0.9, 0.95]))], [(gt, None)])
    assert m["precision@0.50/roi5"] == 1.0 and m["ap3d@0.50/roi5"] == 1.0 and m["num_pred/roi5"] == 1.0
    assert m["precision@0.50/roi10"] == pytest.approx(1 / 3) and m["num_pred/roi10"] == 3.0
    # a ground-truth box outside the RoI is not a miss
    m = evaluate_detections([(boxes((2.0, 1.0)), np.array([0.8]))], [(boxes((2.0, 1.0), (4.0, 6.0)), None)])
    assert m["recall@0.50/roi5"] == 1.0 and m["recall@0.50/roi10"] == 0.5
    # |x| and |y| <= roi: the boundary is inside, a diagonal at 5 m in each axis too
    m = evaluate_detections([(boxes((5.0, -5.0)), np.array([0.8]))], [(boxes((5.0, -5.0)), None)])
    assert m["recall@0.50/roi5"] == 1.0


def test_hand_computed_average_precision():
    # 4 ground-truth boxes; ranked detections TP, FP, TP, FP, TP:
    # recall .25 .25 .5 .5 .75, precision 1 .5 .667 .5 .6
    # rho(r) = 1 for r <= .25 (10 points), 2/3 for r in (.25, .5] (10), .6 for (.5, .75] (10), 0 above (10)
    expected = (10 * 1.0 + 10 * 2 / 3 + 10 * 0.6 + 10 * 0.0) / 40
    assert average_precision(np.array([0.9, 0.8, 0.7, 0.6, 0.5]), np.array([1, 0, 1, 0, 1], bool), 4) == \
        pytest.approx(expected)
    # the same through box matching, over two frames (scores interleave across frames)
    gt_a, gt_b = boxes((1.0, 1.0), (3.0, -1.0)), boxes((2.0, 2.0), (-2.0, 4.0))
    pred_a = boxes((1.0, 1.0), (8.0, 8.0))                # TP 0.9, FP 0.8
    pred_b = boxes((2.0, 2.0), (-9.0, 0.0), (-2.0, 4.0))  # TP 0.7, FP 0.6, TP 0.5
    m = evaluate_detections([(pred_a, np.array([0.9, 0.8])), (pred_b, np.array([0.7, 0.6, 0.5]))],
                            [(gt_a, None), (gt_b, None)], rois=(10.0,))
    assert m["ap3d@0.50/roi10"] == pytest.approx(expected) and m["apbev@0.25/roi10"] == pytest.approx(expected)
    # at score >= 0.5 all five count: 3 TP / 5, recall 3 / 4
    assert m["precision@0.50/roi10"] == pytest.approx(0.6) and m["recall@0.50/roi10"] == pytest.approx(0.75)
    # two boxes, TP FP TP: 20 points at precision 1, 20 at 2/3
    assert average_precision(np.array([0.9, 0.8, 0.7]), np.array([1, 0, 1], bool), 2) == pytest.approx(
        (20 + 20 * 2 / 3) / 40)


def test_score_threshold_and_duplicates():
    gt = boxes((2.0, 0.0), (4.0, 2.0))
    pred = boxes((2.0, 0.0), (2.05, 0.0), (4.0, 2.0))  # a duplicate of the first: FP (one GT, one match)
    m = evaluate_detections([(pred, np.array([0.9, 0.8, 0.3]))], [(gt, None)])
    assert m["precision@0.50/roi10"] == 0.5 and m["recall@0.50/roi10"] == 0.5  # 0.3 is below 0.5
    assert m["num_pred/roi10"] == 2.0
    # AP ranks all three: TP FP TP -> (20 + 20 * 2/3) / 40
    assert m["ap3d@0.50/roi10"] == pytest.approx((20 + 20 * 2 / 3) / 40)


def test_iou_threshold_and_bev_versus_3d():
    gt = boxes((2.0, 0.0))
    shifted = gt.copy()
    shifted[0, 2] += 0.9  # same footprint, lifted 0.9 m: BEV IoU 1, 3D IoU (1.73-0.9)/(1.73+0.9) = 0.32
    m = evaluate_detections([(shifted, np.array([0.9]))], [(gt, None)])
    assert m["apbev@0.50/roi10"] == 1.0 and m["apbev@0.25/roi10"] == 1.0
    assert m["ap3d@0.25/roi10"] == 1.0 and m["ap3d@0.50/roi10"] == 0.0
    assert m["recall@0.25/roi10"] == 1.0 and m["recall@0.50/roi10"] == 0.0


def test_range_bins():
    gt = boxes((1.0, 1.0), (0.0, 4.0), (6.0, 6.0))
    pred = boxes((1.0, 1.0), (9.0, 0.0))  # TP in 0-3, FP in 5-10; the 3-5 and 5-10 boxes missed
    m = evaluate_detections([(pred, np.array([0.9, 0.9]))], [(gt, None)])
    assert m["recall@0.50/roi10/range0-3"] == 1.0 and m["recall@0.50/roi10/range3-5"] == 0.0
    assert m["recall@0.50/roi10/range5-10"] == 0.0
    assert m["precision@0.50/roi10/range0-3"] == 1.0 and m["precision@0.50/roi10/range5-10"] == 0.0
    assert math.isnan(m["precision@0.50/roi10/range3-5"])


def test_input_validation():
    with pytest.raises(ValueError, match="frames"):
        evaluate_detections([(np.zeros((0, 7)), np.zeros(0))], [])
    with pytest.raises(ValueError, match="scores"):
        evaluate_detections([(boxes((1.0, 0.0)), np.zeros(2))], [(boxes((1.0, 0.0)), None)])
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        evaluate_detections([(np.zeros((1, 6)), np.zeros(1))], [(boxes((1.0, 0.0)), None)])


def test_evaluation_imports_without_torch():
    code = ("import sys\n"
            "class B:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'torch': raise ImportError('blocked')\n"
            "sys.meta_path.insert(0, B())\n"
            "import evaluation, evaluation.detection3d\n")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=60)


def test_best_f1_threshold_is_the_brute_force_optimum() -> None:
    from evaluation.detection3d import best_f1_threshold

    rng = np.random.default_rng(0)
    for _ in range(50):
        n, num_gt = int(rng.integers(1, 40)), int(rng.integers(1, 30))
        scores = np.round(rng.random(n), 1)  # ties
        tp = rng.random(n) < 0.6
        thr, f1 = best_f1_threshold(scores, tp, num_gt)
        best = max((2 * tp[scores >= t].sum() / ((scores >= t).sum() + num_gt), t) for t in np.unique(scores))
        assert f1 == pytest.approx(best[0]) and thr == max(t for t in np.unique(scores)
                                                            if 2 * tp[scores >= t].sum() / ((scores >= t).sum()
                                                                                            + num_gt) == best[0])
    assert all(np.isnan(v) for v in best_f1_threshold(np.zeros(0), np.zeros(0, bool), 3))
    assert all(np.isnan(v) for v in best_f1_threshold(np.ones(2), np.ones(2, bool), 0))
