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

__all__ = ["bev_overlaps", "nms_bev", "vote_boxes", "nms_2d", "iou_2d_xyxy"]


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


def bev_overlaps(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of ``boxes`` that can overlap in BEV and their rotated IoU, for :func:`nms_bev` and
    :func:`vote_boxes` to share.

    Args:
        boxes: ``(N, 7)`` boxes (convention of :mod:`runtime.boxes`).
    Returns:
        ``(i, j, iou)``: ``i < j`` int64 sorted by ``i`` then ``j``, the pairs whose bounding circles meet (a k-d
        tree on the centres), and their IoU (:func:`runtime.iou.pair_iou_bev`, ``iou_bev``'s arithmetic).
    """
    b = as_boxes(boxes)
    i, j = _overlapping_pairs(b)
    return i, j, pair_iou_bev(b[i], b[j])


def nms_bev(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float,
            max_output: int | None = None,
            overlaps: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Rotated bird's-eye-view NMS.

    Only pairs whose bounding circles meet can overlap, so those are found first (:func:`bev_overlaps`) and
    the greedy pass then walks each kept box's overlapping later candidates.

    Args:
        boxes: ``(N, 7)`` boxes (convention of :mod:`runtime.boxes`); only x, y, l, w, yaw matter.
        scores: ``(N,)`` finite scores.
        iou_threshold: suppress boxes whose rotated BEV IoU (:func:`runtime.iou.iou_bev`) with a kept box
            exceeds this.
        max_output: keep at most this many (``None``: no limit).
        overlaps: :func:`bev_overlaps` of ``boxes`` when already computed (``None``: computed here, on the
            boxes in score order).
    Returns:
        ``(K,)`` int64 indices into ``boxes``, by descending score.
    """
    b = as_boxes(boxes)
    order = _sorted_order(scores, len(b), iou_threshold, max_output)
    limit = len(b) if max_output is None else min(int(max_output), len(b))
    if limit == 0:
        return np.zeros(0, dtype=np.int64)
    if overlaps is None:
        i, j, iou = bev_overlaps(b[order])
    elif np.array_equal(order, np.arange(len(b))):  # already in score order (the post-processing's case)
        i, j, iou = overlaps
    else:  # the pairs of the input order, as positions in score order (earlier position first)
        rank = np.empty(len(b), np.int64)
        rank[order] = np.arange(len(b))
        pi, pj, iou = rank[overlaps[0]], rank[overlaps[1]], overlaps[2]
        i, j = np.minimum(pi, pj), np.maximum(pi, pj)
        srt = np.lexsort((j, i))
        i, j, iou = i[srt], j[srt], iou[srt]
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


def vote_boxes(boxes: np.ndarray, scores: np.ndarray, keep: np.ndarray, vote_iou: float,
               overlaps: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Box voting after the NMS: each kept box's centre and size averaged over the candidates that overlap it.

    A pedestrian box is nearly square in BEV and its yaw poorly observed, so one person often gets candidates
    from both anchor rotations, whose thin rectangles overlap too little for the NMS to merge them; the best one
    alone is often a worse fit than their mean. For kept box ``k`` every candidate ``j`` (kept or suppressed,
    ``k`` included) with rotated BEV IoU ``>= vote_iou`` contributes ``scores[j] * (x, y, z, l, w, h)_j``, its
    ``l`` and ``w`` exchanged when its yaw differs from ``k``'s by more than 45 deg modulo 180 deg (the same
    rectangle described from ``k``'s axes); ``k`` keeps its yaw.

    Args:
        boxes: ``(N, 7)`` candidates (convention of :mod:`runtime.boxes`); scores: ``(N,)`` positive scores.
        keep: ``(K,)`` indices of the kept boxes (:func:`nms_bev`'s output).
        vote_iou: the overlap in (0, 1] that makes a candidate vote.
        overlaps: :func:`bev_overlaps` of ``boxes`` when already computed (the NMS's; ``None``: computed here).
    Returns:
        ``(K, 7)`` the voted boxes, dtype of ``boxes``, in the order of ``keep``.
    """
    b = as_boxes(boxes)
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    w = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(w) != len(b):
        raise ValueError(f"vote_boxes: {len(b)} boxes but {len(w)} scores")
    if not 0.0 < vote_iou <= 1.0:
        raise ValueError(f"vote_boxes: vote_iou must lie in (0, 1], got {vote_iou}")
    out = np.array(boxes, copy=True).reshape(-1, 7)[keep]
    if len(keep) == 0:
        return out
    i, j, iou = bev_overlaps(b) if overlaps is None else overlaps
    near = iou >= vote_iou
    i, j = i[near], j[near]
    row = np.full(len(b), -1, np.int64)
    row[keep] = np.arange(len(keep))
    # (kept box, voter) pairs in both directions of each overlapping pair, and every kept box with itself
    k = np.concatenate([row[i], row[j], np.arange(len(keep))])
    v = np.concatenate([j, i, keep])
    ok = k >= 0
    k, v = k[ok], v[ok]
    members = b[v].copy()
    turn = (members[:, 6] - b[keep[k], 6] + 0.5 * np.pi) % np.pi - 0.5 * np.pi
    swap = np.abs(turn) > 0.25 * np.pi
    members[swap, 3], members[swap, 4] = b[v[swap], 4], b[v[swap], 3]
    total = np.bincount(k, weights=w[v], minlength=len(keep))
    voted = np.bincount(k, minlength=len(keep)) > 1  # a box no other candidate overlaps stays bit-identical
    for c in range(6):
        mean = np.bincount(k, weights=w[v] * members[:, c], minlength=len(keep)) / total
        out[voted, c] = mean[voted]
    return out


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
