"""KITTI-style 3D / BEV detection metrics for the pedestrian detectors (numpy only, no torch).

**Average precision** with 40 recall points (thesis eqs. 6.5-6.6, KITTI's ``AP|R40``)::

    AP = 1/40 * sum_{r in {1/40, 2/40, ..., 1}} rho_interp(r),   rho_interp(r) = max_{r' >= r} p(r')

where ``p(r')`` is the precision of the ranked detection list at the cut-off where the recall is ``r'``
(0 when recall ``r`` is never reached). The overlap is the 3D IoU (:func:`runtime.iou.iou_3d`) or the
rotated BEV IoU (:func:`runtime.iou.iou_bev`), at each threshold of ``iou_thresholds`` (0.25 and 0.50).

**Precision and recall** at ``score_threshold`` (the runtime's 0.5): over the detections scoring at least
the threshold, with the 3D IoU; also per range bin (BEV distance ``hypot(x, y)`` of the box centre, bins
half-open ``[lo, hi)``; a detection is binned by its own centre, a ground-truth box by its own).

**Regions of interest**: for each ``roi`` (5 m and 10 m) only boxes with ``|x| <= roi`` and ``|y| <= roi``
(centre, LiDAR frame) are kept, on both sides; the others are discarded before matching.

**Matching** (per IoU kind, threshold and RoI): detections are taken in descending score order (across
frames; a detection can only match in its own frame, so this is done frame by frame, the global order
only ranks the result; ties keep frame order, then input order). Each detection takes the unmatched,
non-ignored ground-truth box it overlaps most with IoU >= threshold (a true positive; a ground-truth box
is matched at most once). Failing that, a detection overlapping an *ignore* box at IoU >= threshold is
ignored: neither a true nor a false positive (an ignore box can absorb several detections, like KITTI's
DontCare). Any other detection is a false positive. Ignore boxes are never counted as missed.

**Undefined values**: a ratio with a zero denominator is NaN, never an error or a warning: precision with
no counted detection, recall and AP with no ground truth. With ground truth and no detection, recall and
AP are 0.

Keys of the result (``t`` = ``f"{iou:.2f}"``, ``R`` = ``f"{roi:g}"``, bins ``f"range{lo:g}-{hi:g}"``)::

    ap3d@t/roiR, apbev@t/roiR, precision@t/roiR, recall@t/roiR, precision@t/roiR/range3-5,
    recall@t/roiR/range3-5, num_gt/roiR, num_pred/roiR, num_gt/roiR/range3-5, num_pred/roiR/range3-5,
    f1_threshold@t/roiR, f1@t/roiR

e.g. ``ap3d@0.25/roi10``, ``apbev@0.50/roi5``, ``recall@0.50/roi10/range3-5``. ``num_pred`` counts the
detections at or above ``score_threshold``. ``f1_threshold`` is the score cut-off with the best 3D F1
(:func:`best_f1_threshold`), the value to deploy as ``runtime.lidar_score_threshold`` when the model's scores
are calibrated differently from the default 0.5 (short training runs score lower).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from runtime.boxes import as_boxes
from runtime.iou import iou_3d, iou_bev

__all__ = ["FramePredictions", "FrameGroundTruth", "evaluate_detections", "average_precision", "match_frame",
           "DEFAULT_IOU_THRESHOLDS", "DEFAULT_ROIS", "DEFAULT_RANGE_BINS", "DEFAULT_SCORE_THRESHOLD"]

DEFAULT_IOU_THRESHOLDS: Tuple[float, ...] = (0.25, 0.50)
DEFAULT_ROIS: Tuple[float, ...] = (5.0, 10.0)
DEFAULT_RANGE_BINS: Tuple[Tuple[float, float], ...] = ((0.0, 3.0), (3.0, 5.0), (5.0, 10.0))
#: The runtime's LiDAR score threshold (``runtime.lidar_score_threshold``).
DEFAULT_SCORE_THRESHOLD = 0.5

_IOU_FUNCS: Dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {"3d": iou_3d, "bev": iou_bev}

#: Per-detection outcome codes of :func:`match_frame`.
TP, FP, IGNORED = 1, 0, -1


@dataclass
class FramePredictions:
    """Detections of one frame: ``boxes`` ``(N, 7)`` and ``scores`` ``(N,)``."""

    boxes: np.ndarray
    scores: np.ndarray


@dataclass
class FrameGroundTruth:
    """Ground truth of one frame: ``boxes`` ``(M, 7)`` and ``ignore`` ``(M,)`` bool (None: none ignored)."""

    boxes: np.ndarray
    ignore: Optional[np.ndarray] = None


def _fields(frame: Any, a: str, b: str) -> Tuple[Any, Any]:
    if isinstance(frame, Mapping):
        return frame[a], frame.get(b)
    if isinstance(frame, (tuple, list)):
        return frame[0], (frame[1] if len(frame) > 1 else None)
    return getattr(frame, a), getattr(frame, b, None)


def _as_pred(frame: Any, i: int) -> Tuple[np.ndarray, np.ndarray]:
    boxes, scores = _fields(frame, "boxes", "scores")
    boxes = as_boxes(boxes, f"predictions[{i}].boxes")
    scores = np.asarray(scores if scores is not None else [], dtype=np.float64).reshape(-1)
    if len(scores) != len(boxes):
        raise ValueError(f"predictions[{i}]: {len(boxes)} boxes but {len(scores)} scores")
    return boxes, scores


def _as_gt(frame: Any, i: int) -> Tuple[np.ndarray, np.ndarray]:
    boxes, ignore = _fields(frame, "boxes", "ignore")
    boxes = as_boxes(boxes, f"ground_truth[{i}].boxes")
    ignore = (np.zeros(len(boxes), dtype=bool) if ignore is None
              else np.asarray(ignore, dtype=bool).reshape(-1))
    if len(ignore) != len(boxes):
        raise ValueError(f"ground_truth[{i}]: {len(boxes)} boxes but {len(ignore)} ignore flags")
    return boxes, ignore


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0 else float("nan")


def _in_roi(boxes: np.ndarray, roi: float) -> np.ndarray:
    return (np.abs(boxes[:, 0]) <= roi) & (np.abs(boxes[:, 1]) <= roi)


def match_frame(iou: np.ndarray, scores: np.ndarray, gt_ignore: np.ndarray,
                threshold: float) -> Tuple[np.ndarray, np.ndarray]:
    """Greedy matching in one frame (see the module docstring).

    Args:
        iou: ``(N, M)`` overlaps of the detections with the ground truth.
        scores: ``(N,)`` detection scores.
        gt_ignore: ``(M,)`` ignore flags.
        threshold: minimum IoU of a match.

    Returns:
        ``outcome`` ``(N,)`` (``1`` TP, ``0`` FP, ``-1`` ignored) and ``gt_match_score`` ``(M,)``: the score
        of the detection matched to each ground-truth box (``-inf`` when unmatched or ignored).
    """
    n, m = iou.shape
    outcome = np.full(n, FP, dtype=np.int8)
    gt_score = np.full(m, -np.inf)
    if n == 0 or m == 0:
        return outcome, gt_score
    free = ~gt_ignore.copy()
    hit = iou >= threshold
    for p in np.argsort(-scores, kind="stable"):
        cand = hit[p] & free
        if cand.any():
            g = int(np.argmax(np.where(cand, iou[p], -1.0)))
            free[g] = False
            gt_score[g] = scores[p]
            outcome[p] = TP
        elif (hit[p] & gt_ignore).any():
            outcome[p] = IGNORED
    return outcome, gt_score


def average_precision(scores: np.ndarray, is_tp: np.ndarray, num_gt: int, num_points: int = 40) -> float:
    """``AP|R<num_points>`` of counted detections (``scores``, TP flags; ignored ones already removed).

    NaN when ``num_gt == 0``; 0 when there is ground truth but no true positive.
    """
    if num_gt <= 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    tp = np.asarray(is_tp, dtype=bool)[order]
    ctp = np.cumsum(tp)
    recall = ctp / num_gt
    precision = ctp / np.arange(1, len(tp) + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]  # max precision at this cut-off or later
    r = np.arange(1, num_points + 1) / num_points
    first = np.searchsorted(recall, r - 1e-12, side="left")  # recall is non-decreasing
    rho = np.where(first < len(recall), envelope[np.minimum(first, len(recall) - 1)], 0.0)
    return float(rho.mean())


def best_f1_threshold(scores: np.ndarray, is_tp: np.ndarray, num_gt: int) -> Tuple[float, float]:
    """``(threshold, F1)``: the score cut-off (keep detections with ``score >= threshold``) that maximises F1
    over the counted detections (``scores``, TP flags; ignored ones removed); ``(nan, nan)`` without ground
    truth or detections. Ties: the higher threshold. Exact because the greedy matching does not depend on
    the cut-off (detections are matched in descending score order)."""
    if num_gt <= 0 or len(scores) == 0:
        return float("nan"), float("nan")
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    s = np.asarray(scores, dtype=np.float64)[order]
    ctp = np.cumsum(np.asarray(is_tp, dtype=bool)[order])
    last = np.r_[s[1:] != s[:-1], True]  # a cut-off keeps every detection of equal score
    k = np.flatnonzero(last)
    f1 = 2.0 * ctp[k] / ((k + 1) + num_gt)  # 2 TP / (detections kept + GT)
    best = int(np.argmax(f1))
    return float(s[k[best]]), float(f1[best])


def evaluate_detections(predictions: Sequence[Any], ground_truth: Sequence[Any], *,
                        iou_thresholds: Sequence[float] = DEFAULT_IOU_THRESHOLDS,
                        rois: Sequence[float] = DEFAULT_ROIS,
                        score_threshold: float = DEFAULT_SCORE_THRESHOLD,
                        range_bins: Sequence[Tuple[float, float]] = DEFAULT_RANGE_BINS,
                        num_recall_points: int = 40) -> Dict[str, float]:
    """AP (3D and BEV), precision and recall, per IoU threshold, RoI and range bin (see the module docstring).

    Args:
        predictions: per frame, a :class:`FramePredictions`, a mapping with ``boxes`` and ``scores``, or a
            ``(boxes, scores)`` pair; boxes ``(N, 7)`` ``(x, y, z, l, w, h, yaw)`` in the LiDAR frame.
        ground_truth: per frame, a :class:`FrameGroundTruth`, a mapping with ``boxes`` and optional
            ``ignore``, or a ``(boxes, ignore)`` pair.

    Returns:
        A flat dict of floats with the keys listed in the module docstring.
    """
    if len(predictions) != len(ground_truth):
        raise ValueError(f"{len(predictions)} frames of predictions but {len(ground_truth)} of ground truth")
    preds = [_as_pred(f, i) for i, f in enumerate(predictions)]
    gts = [_as_gt(f, i) for i, f in enumerate(ground_truth)]
    max_roi = max(rois)
    # Overlaps once per frame and kind, on the boxes of the largest RoI; smaller RoIs take sub-matrices.
    frames = []
    for (pb, ps), (gb, gi) in zip(preds, gts):
        pk, gk = _in_roi(pb, max_roi), _in_roi(gb, max_roi)
        pb, ps, gb, gi = pb[pk], ps[pk], gb[gk], gi[gk]
        frames.append({"pb": pb, "ps": ps, "gb": gb, "gi": gi,
                       "iou": {k: f(pb, gb) for k, f in _IOU_FUNCS.items()},
                       "pr": np.hypot(pb[:, 0], pb[:, 1]), "gr": np.hypot(gb[:, 0], gb[:, 1])})

    out: Dict[str, float] = {}
    for roi in rois:
        R = f"roi{roi:g}"
        sel = [(_in_roi(f["pb"], roi), _in_roi(f["gb"], roi)) for f in frames]
        gt_counted = [f["gi"][gk] == False for f, (_, gk) in zip(frames, sel)]  # noqa: E712
        num_gt = int(sum(c.sum() for c in gt_counted))
        above = [f["ps"][pk] >= score_threshold for f, (pk, _) in zip(frames, sel)]
        out[f"num_gt/{R}"] = float(num_gt)
        out[f"num_pred/{R}"] = float(sum(a.sum() for a in above))
        for lo, hi in range_bins:
            B = f"range{lo:g}-{hi:g}"
            out[f"num_gt/{R}/{B}"] = float(sum(((f["gr"][gk] >= lo) & (f["gr"][gk] < hi) & c).sum()
                                               for f, (_, gk), c in zip(frames, sel, gt_counted)))
            out[f"num_pred/{R}/{B}"] = float(sum(((f["pr"][pk] >= lo) & (f["pr"][pk] < hi) & a).sum()
                                                 for f, (pk, _), a in zip(frames, sel, above)))
        for kind in _IOU_FUNCS:
            for t in iou_thresholds:
                T = f"{t:.2f}"
                scores: List[np.ndarray] = []
                outcomes: List[np.ndarray] = []
                # per frame, for precision / recall at the score threshold (3D only)
                per_frame = []
                for f, (pk, gk) in zip(frames, sel):
                    ps, gi = f["ps"][pk], f["gi"][gk]
                    oc, gscore = match_frame(f["iou"][kind][np.ix_(pk, gk)], ps, gi, t)
                    scores.append(ps)
                    outcomes.append(oc)
                    per_frame.append((oc, gscore, ps, f["pr"][pk], f["gr"][gk], gi))
                s, o = np.concatenate(scores), np.concatenate(outcomes)
                counted = o != IGNORED
                out[f"ap{kind}@{T}/{R}"] = average_precision(s[counted], o[counted] == TP, num_gt,
                                                             num_recall_points)
                if kind != "3d":
                    continue
                out[f"f1_threshold@{T}/{R}"], out[f"f1@{T}/{R}"] = best_f1_threshold(s[counted], o[counted] == TP,
                                                                                    num_gt)
                bins = [(None, None)] + [(lo, hi) for lo, hi in range_bins]
                for lo, hi in bins:
                    tp = fp = hit_gt = n_gt = 0
                    for oc, gscore, ps, pr, gr, gi in per_frame:
                        pin = np.ones(len(ps), bool) if lo is None else (pr >= lo) & (pr < hi)
                        gin = np.ones(len(gr), bool) if lo is None else (gr >= lo) & (gr < hi)
                        keep = pin & (ps >= score_threshold)
                        tp += int((keep & (oc == TP)).sum())
                        fp += int((keep & (oc == FP)).sum())
                        g = gin & ~gi
                        n_gt += int(g.sum())
                        hit_gt += int((g & (gscore >= score_threshold)).sum())
                    suffix = "" if lo is None else f"/range{lo:g}-{hi:g}"
                    out[f"precision@{T}/{R}{suffix}"] = _ratio(tp, tp + fp)
                    out[f"recall@{T}/{R}{suffix}"] = _ratio(hit_gt, n_gt)
    return out
