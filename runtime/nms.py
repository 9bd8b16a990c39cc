"""Greedy non-maximum suppression: rotated BEV (3D detector) and axis-aligned 2D (YOLO) (numpy only).

Both follow the same rules, so either equals the textbook greedy loop: candidates are visited by descending
score (ties: lower input index first, a stable sort), a candidate is kept unless an already kept box overlaps
it with IoU strictly greater than ``iou_threshold``, and at most ``max_output`` boxes are kept. Scores must be
finite (threshold them first; :func:`runtime.postprocess3d.postprocess_3d` does).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from .boxes import as_boxes
from .iou import pair_iou_bev

__all__ = ["nms_bev", "nms_2d", "iou_2d_xyxy"]


def _sorted_order(scores: np.ndarray, n: int, iou_threshold: float, max_output: int | None) -> np.ndarray:
    """Descending-score (stable) order of ``scores`` ``(n,)``, after validating the common arguments."""
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(s) != n:
        raise ValueError(f"nms: {n} boxes but {len(s)} scores")
    if not 0.0 <= iou_threshold <= 1.0:
        raise ValueError(f"nms: iou_threshold must lie in [0, 1], got {iou_threshold}")
    if max_output is not None and max_output < 0:
        raise ValueError(f"nms: max_output must be >= 0 or None, got {max_output}")
    return np.argsort(-s, kind="stable")


def _greedy(row: Callable[[int], np.ndarray], n: int, iou_threshold: float, limit: int) -> np.ndarray:
    """Greedy suppression over ``n`` score-ordered candidates; positions (in that order) kept.

    ``row(i)`` is the ``(n,)`` IoU of candidate ``i`` with every candidate. Loops over kept boxes only: each
    step keeps the first alive candidate and kills all it overlaps.
    """
    alive = np.ones(n, dtype=bool)
    kept: list[int] = []
    i = 0
    while len(kept) < limit:
        kept.append(i)
        alive[i] = False
        alive &= ~(row(i) > iou_threshold)
        nxt = np.flatnonzero(alive[i + 1:])
        if len(nxt) == 0:
            break
        i = i + 1 + int(nxt[0])
    return np.asarray(kept, dtype=np.int64)


def nms_bev(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float,
            max_output: int | None = None) -> np.ndarray:
    """Rotated bird's-eye-view NMS.

    Only pairs whose bounding circles meet can overlap, so those are found first (a k-d tree on the centres) and
    the rotated IoU (:func:`runtime.iou.pair_iou_bev`: :func:`runtime.iou.iou_bev`'s arithmetic, pair by pair) is
    computed for them alone; the greedy pass then walks each kept box's overlapping later candidates.

    Args:
        boxes: ``(N, 7)`` boxes (convention of :mod:`runtime.boxes`); only x, y, l, w, yaw matter.
        scores: ``(N,)`` finite scores.
        iou_threshold: suppress boxes whose rotated BEV IoU (:func:`runtime.iou.iou_bev`) with a kept box
            exceeds this.
        max_output: keep at most this many (``None``: no limit).
    Returns:
        ``(K,)`` int64 indices into ``boxes``, by descending score.
    """
    b = as_boxes(boxes)
    order = _sorted_order(scores, len(b), iou_threshold, max_output)
    limit = len(b) if max_output is None else min(int(max_output), len(b))
    if limit == 0:
        return np.zeros(0, dtype=np.int64)
    ordered = b[order]
    i, j = _overlapping_pairs(ordered)
    iou = pair_iou_bev(ordered[i], ordered[j])
    hit = iou > iou_threshold
    i, j = i[hit], j[hit]  # i < j: candidate j is suppressed if candidate i is kept
    starts = np.searchsorted(i, np.arange(len(b) + 1))
    alive = np.ones(len(b), dtype=bool)
    kept: list[int] = []
    k = 0
    while k < len(b) and len(kept) < limit:
        if alive[k]:
            kept.append(k)
            alive[j[starts[k]:starts[k + 1]]] = False
        k += 1
    return order[np.asarray(kept, dtype=np.int64)]


def _overlapping_pairs(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(i, j)`` int64, ``i < j``, sorted by ``i`` then ``j``: the pairs of ``boxes`` whose bounding circles meet
    (``dist^2 <= (r_i + r_j + 1e-6)^2``, :func:`runtime.iou.bev_intersection_area`'s test)."""
    n = len(boxes)
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    r = 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    if n <= 64:  # the full matrix is cheaper than a tree
        i, j = np.nonzero(np.triu(np.ones((n, n), dtype=bool), 1))
    else:
        xy = boxes[:, :2]
        if not np.all(np.isfinite(xy)):
            raise ValueError("nms_bev: non-finite box centres")
        pairs = cKDTree(xy).query_pairs(2.0 * float(r.max()) + 1e-3, output_type="ndarray").astype(np.int64)
        i, j = pairs.min(axis=1), pairs.max(axis=1)
    d2 = (boxes[i, 0] - boxes[j, 0]) ** 2 + (boxes[i, 1] - boxes[j, 1]) ** 2
    near = d2 <= (r[i] + r[j] + 1e-6) ** 2
    i, j = i[near], j[near]
    srt = np.lexsort((j, i))
    return i[srt], j[srt]


def iou_2d_xyxy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every pair of axis-aligned ``(x1, y1, x2, y2)`` boxes, ``(N, M)``; empty unions give 0.

    Continuous coordinates (area ``(x2 - x1) * (y2 - y1)``, no ``+1`` pixel convention).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0.0, None) * np.clip(ih, 0.0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0.0, None) * np.clip(a[:, 3] - a[:, 1], 0.0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0.0, None) * np.clip(b[:, 3] - b[:, 1], 0.0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms_2d(boxes_xyxy: np.ndarray, scores: np.ndarray, iou_threshold: float,
           max_output: int | None = None) -> np.ndarray:
    """Axis-aligned NMS (image boxes, pixels), same rules as :func:`nms_bev`.

    Args:
        boxes_xyxy: ``(N, 4)`` ``x1, y1, x2, y2``.
        scores: ``(N,)`` finite scores.
        iou_threshold: suppress boxes whose IoU (:func:`iou_2d_xyxy`) with a kept box exceeds this.
        max_output: keep at most this many (``None``: no limit).
    Returns:
        ``(K,)`` int64 indices into ``boxes_xyxy``, by descending score.
    """
    b = np.asarray(boxes_xyxy, dtype=np.float64)
    if b.size == 0:
        b = b.reshape(0, 4)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"nms_2d: expected (N, 4) x1, y1, x2, y2 boxes, got shape {b.shape}")
    order = _sorted_order(scores, len(b), iou_threshold, max_output)
    limit = len(b) if max_output is None else min(int(max_output), len(b))
    if limit == 0:
        return np.zeros(0, dtype=np.int64)
    ordered = b[order]

    def row(i: int) -> np.ndarray:  # O(N) memory: YOLO may pass thousands of raw candidates
        return iou_2d_xyxy(ordered[i:i + 1], ordered)[0]

    return order[_greedy(row, len(b), iou_threshold, limit)]
