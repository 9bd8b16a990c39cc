"""Data association of the tracker: similarity matrices, matchers, two-stage and lost-track matching.

All functions are pure (arrays in, arrays out) and vectorised over the detection x track pairs. Boxes are
``(x, y, z, l, w, h, yaw)`` (:mod:`runtime.boxes`), metres and radians.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..kalman import wrap_angle
from ..iou import pair_overlap
from .params import METRICS

#: tracker metric -> :func:`runtime.iou.pair_overlap` kind (the one rotated-overlap implementation).
_KIND = {"iou_2d": "iou_bev", "iou_3d": "iou_3d", "giou_2d": "giou_bev", "giou_3d": "giou_3d"}

__all__ = ["similarity", "mahalanobis", "match", "match_two_stage", "match_within_gates"]

def similarity(metric: str, dets: np.ndarray, trks: np.ndarray, gate: float | None = None) -> np.ndarray:
    """Similarity ``(N, T)`` of detection boxes ``(N, 7)`` and track boxes ``(T, 7)``.

    ``iou_3d`` / ``giou_3d``: 3D IoU / GIoU (the values of :func:`runtime.iou.iou_3d` / :func:`runtime.iou.giou_3d`);
    ``iou_2d`` / ``giou_2d``: the bird's-eye-view versions (:func:`runtime.iou.iou_bev`); ``dist_3d`` /
    ``dist_2d``: minus the 3D / BEV centre distance (m).

    With ``gate`` (GIoU only), pairs that provably have a GIoU below ``gate`` (disjoint rectangles whose
    enclosing area is already too large) are not computed and come back as ``-inf``: enough for a greedy matcher
    that rejects pairs below the gate, and much cheaper for distant pairs.
    """
    N, T = len(dets), len(trks)
    if metric in ("dist_3d", "dist_2d"):
        k = 3 if metric == "dist_3d" else 2
        d = dets[:, None, :k] - trks[None, :, :k]
        return -np.sqrt((d * d).sum(axis=2))
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}")
    if metric.startswith("mahalanobis"):
        raise ValueError(f"metric {metric!r} needs the tracks' covariances: use mahalanobis()")
    if N == 0 or T == 0:
        return np.zeros((N, T))
    both = np.concatenate([dets, trks])  # per-box quantities of detections and tracks in one go
    r = 0.5 * np.hypot(both[:, 3], both[:, 4])  # bounding-circle radius (m)
    dx = dets[:, None, 0] - trks[None, :, 0]
    dy = dets[:, None, 1] - trks[None, :, 1]
    dist2 = dx * dx + dy * dy
    overlap = dist2 <= (r[:N, None] + r[None, N:]) ** 2 * (1 + 1e-9) + 1e-12  # bounding circles meet
    is_3d = metric.endswith("_3d")
    if is_3d:
        half_h = both[:, 5] / 2
        top, bottom = both[:, 2] + half_h, both[:, 2] - half_h
    if metric.startswith("iou"):
        out = np.zeros((N, T))
        if is_3d:  # vertically disjoint pairs have no intersection either
            overlap &= np.minimum(top[:N, None], top[None, N:]) > np.maximum(bottom[:N, None], bottom[None, N:])
        i, j = np.nonzero(overlap)
        if len(i):
            out[i, j] = pair_overlap(_KIND[metric], dets[i], trks[j])
        return out
    if gate is None:  # every pair
        i, j = np.divmod(np.arange(N * T), T)
        return pair_overlap(_KIND[metric], dets[i], trks[j], overlap.ravel()).reshape(N, T)
    # Disjoint rectangles: GIoU = U / C - 1 with U = |A| + |B| and C >= enclosing-area lower bound x height: the
    # hull holds both rectangles and the hull of their inscribed discs (trapezoid + two half discs).
    area = both[:, 3] * both[:, 4]
    ri = 0.5 * np.minimum(both[:, 3], both[:, 4])  # inscribed-disc radius (m)
    sa, sb, ia, ib = area[:N, None], area[None, N:], ri[:N, None], ri[None, N:]
    hull_lb = np.maximum(sa + sb, np.sqrt(dist2) * (ia + ib) + 0.5 * np.pi * (ia ** 2 + ib ** 2))
    if is_3d:
        vol = area * both[:, 5]
        union = vol[:N, None] + vol[None, N:]
        hull_lb = hull_lb * (np.maximum(top[:N, None], top[None, N:]) - np.minimum(bottom[:N, None], bottom[None, N:]))
    else:
        union = sa + sb
    compute = overlap | (union / hull_lb - 1.0 >= gate - 1e-9)
    out = np.full((N, T), -np.inf)
    i, j = np.nonzero(compute)
    if len(i):
        out[i, j] = pair_overlap(_KIND[metric], dets[i], trks[j], overlap[i, j])
    return out


def match(sim: np.ndarray, threshold: float, matcher: str) -> np.ndarray:
    """Matched ``(K, 2)`` ``[detection, track]`` index pairs of a similarity matrix ``(N, T)``.

    ``hungarian``: optimal assignment (``scipy.optimize.linear_sum_assignment``) on the whole matrix, then the
    pairs with similarity below ``threshold`` are rejected (AB3DMOT's order). ``greedy``: pairs taken in
    descending similarity (stable: ties by row-major index), each row and column once; only pairs >=
    ``threshold`` are considered, which gives the same matches as AB3DMOT's match-all-then-reject.
    """
    n, t = sim.shape
    if n == 0 or t == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if matcher == "hungarian":
        r, c = linear_sum_assignment(sim, maximize=True)
        ok = sim[r, c] >= threshold
        return _pairs(r[ok], c[ok])
    if matcher == "greedy":
        return _greedy(sim, threshold)
    raise ValueError(f"unknown matcher {matcher!r}")


def _pairs(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``(K, 2)`` int64 ``[row, col]`` pairs from two ``(K,)`` index arrays (``np.stack``'s result, at a fraction of
    its per-call cost for the handful of pairs a frame has)."""
    out = np.empty((len(rows), 2), np.int64)
    out[:, 0] = rows
    out[:, 1] = cols
    return out


def mahalanobis(z: np.ndarray, z_pred: np.ndarray, S: np.ndarray | None, yaw_index: int,
                s_inv: np.ndarray | None = None) -> np.ndarray:
    """Mahalanobis distance ``(N, T)`` of measurements ``z (N, M)`` from predicted measurements ``z_pred (T, M)``
    under innovation covariances ``S (T, M, M)`` (``H P H^T + R``; or give their inverses ``s_inv``: ``(T, M, M)``,
    or ``(T, M)`` the diagonals of diagonal ones).

    The yaw innovation (column ``yaw_index``) is taken modulo pi, within [-pi/2, pi/2], as the orientation
    correction does before an update, so a detection facing backwards is as close as one facing forwards.
    """
    N, T = len(z), len(z_pred)
    if N == 0 or T == 0:
        return np.zeros((N, T))
    y = z[:, None, :] - z_pred[None, :, :]  # (N, T, M)
    y[..., yaw_index] = wrap_angle(2.0 * y[..., yaw_index]) / 2.0
    if s_inv is None:
        s_inv = np.linalg.inv(S)  # (T, M, M)
    if s_inv.ndim == 2:
        d2 = (y * y * s_inv[None]).sum(axis=2)
    else:
        d2 = np.einsum("ntm,tmk,ntk->nt", y, s_inv, y)
    return np.sqrt(np.maximum(d2, 0.0))


def _greedy(sim: np.ndarray, threshold: float, high: np.ndarray | None = None) -> np.ndarray:
    """Greedy matching of :func:`match` (``high`` None) or :func:`match_two_stage` (``high (N,)``: the rows
    matched first) -> ``(K, 2)`` pairs in the order taken.

    One sorted list of the pairs >= ``threshold`` (descending, ties by row-major index) serves both stages: the
    sub-matrices of the two stages keep their pairs' relative order, so the greedy passes over this list, the
    high rows first and then the others (on the columns still free), are match() on each sub-matrix."""
    t = sim.shape[1]
    values = sim.ravel()
    flat = (values >= threshold).nonzero()[0]
    if len(flat) > 1:
        flat = flat[np.argsort(-values[flat], kind="stable")]
    if high is not None and len(flat) > 1:  # the high rows' pairs first, each stage in the order above
        flat = flat[np.argsort(~high[flat // t], kind="stable")]
    pairs = [divmod(f, t) for f in flat.tolist()]
    used_r, used_c, out = set(), set(), []
    for r, c in pairs:
        if r not in used_r and c not in used_c:
            used_r.add(r)
            used_c.add(c)
            out.append((r, c))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def match_two_stage(sim: np.ndarray, threshold: float, matcher: str, high: np.ndarray) -> np.ndarray:
    """Two-stage matching (ByteTrack): detections with ``high (N,)`` True are matched first against every track,
    then the others against the tracks left unmatched; same similarity, gate and matcher in both stages.

    A track taken by a high-score detection is never offered to a low-score one. Returns ``(K, 2)``
    ``[detection, track]`` pairs.
    """
    high = np.asarray(high, bool)
    if matcher == "greedy" and sim.size:
        return _greedy(sim, threshold, high)
    hi, lo = high.nonzero()[0], (~high).nonzero()[0]
    m1 = match(sim[hi], threshold, matcher)
    m1[:, 0] = hi[m1[:, 0]]
    free = np.ones(sim.shape[1], bool)
    free[m1[:, 1]] = False
    tf = free.nonzero()[0]
    m2 = match(sim[np.ix_(lo, tf)], threshold, matcher)
    m2 = _pairs(lo[m2[:, 0]], tf[m2[:, 1]])
    return np.concatenate([m1, m2])


def match_within_gates(dist: np.ndarray, gates: np.ndarray) -> np.ndarray:
    """Optimal assignment minimising the total distance ``dist (N, T)`` among pairs with ``dist <= gates (T,)``
    (each track its own gate); ``(K, 2)`` ``[detection, track]`` pairs, none outside its gate."""
    ok = dist <= gates[None, :]
    r_ok, c_ok = np.nonzero(ok)
    if len(r_ok) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if len(r_ok) == 1 or (len(set(r_ok.tolist())) == len(r_ok) and len(set(c_ok.tolist())) == len(c_ok)):
        return _pairs(r_ok, c_ok)  # no two pairs share a row or column: the assignment is all of them
    rows, cols = np.unique(r_ok), np.unique(c_ok)
    sub, sub_ok = dist[np.ix_(rows, cols)], ok[np.ix_(rows, cols)]
    big = 1.0 + 2.0 * float(np.abs(sub[sub_ok]).max()) * max(sub.shape)  # worse than any feasible assignment
    r, c = linear_sum_assignment(np.where(sub_ok, sub, big))
    keep = sub_ok[r, c]
    return _pairs(rows[r[keep]], cols[c[keep]])
