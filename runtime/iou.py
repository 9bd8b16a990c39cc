"""Pairwise rotated-box overlaps, vectorised over all ``N x M`` pairs (numpy only).

Boxes follow the project convention (see :mod:`runtime.boxes`). The BEV intersection of two rotated
rectangles is computed by Sutherland-Hodgman clipping of one rectangle by the four half-planes of the other,
for all pairs not proven disjoint by a separating-axis test, at once (in chunks to bound memory), followed by
the shoelace area. The clipping uses
exact sign tests (no tolerances), so near-degenerate pairs (identical boxes, shared edges, tiny rotations) are
accurate to rounding error. The GIoU enclosing area is the convex hull of both boxes' BEV corners, computed
with a vectorised monotone-chain scan.
"""
from __future__ import annotations

import numpy as np

from .boxes import as_boxes, bev_corners

__all__ = [
    "bev_intersection_area",
    "iou_bev",
    "pair_iou_bev",
    "intersection_volume",
    "iou_3d",
    "giou_3d",
    "overlaps_3d",
]

_EPS = 1e-9


def _shoelace(x: np.ndarray, y: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Area of polygons stored in the first ``n[p]`` slots of ``x``, ``y`` (P, K), vertices in boundary order."""
    P, K = x.shape
    if K == 0:
        return np.zeros(P)
    idx = np.arange(K)[None, :]
    nxt = np.where(idx + 1 < n[:, None], idx + 1, 0)
    xn = np.take_along_axis(x, nxt, axis=1)
    yn = np.take_along_axis(y, nxt, axis=1)
    cross = np.where(idx < n[:, None], x * yn - y * xn, 0.0)
    return np.where(n >= 3, 0.5 * np.abs(cross.sum(axis=1)), 0.0)


def _clip_area(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Intersection area of convex quadrilaterals ``subject`` and counter-clockwise ``clip``, both (P, 4, 2).

    Sutherland-Hodgman: the subject polygon (valid vertices packed at the front, ``n`` per pair) is clipped by
    each clip edge's left half-plane; a vertex is kept when its signed distance is >= 0 and an edge whose ends
    lie strictly on opposite sides contributes its crossing point. No tolerances are involved.
    """
    P = subject.shape[0]
    if P == 0:
        return np.zeros(0)
    # Work relative to the clip polygon's first corner to keep the products small.
    ox, oy = clip[:, 0, 0:1], clip[:, 0, 1:2]
    x, y = subject[..., 0] - ox, subject[..., 1] - oy
    cx, cy = clip[..., 0] - ox, clip[..., 1] - oy
    ex_all, ey_all = np.roll(cx, -1, axis=1) - cx, np.roll(cy, -1, axis=1) - cy
    rows = np.arange(P)[:, None]
    n = np.full(P, 4, dtype=np.int64)
    for j in range(4):
        K = x.shape[1]
        d = ex_all[:, j : j + 1] * (y - cy[:, j : j + 1]) - ey_all[:, j : j + 1] * (x - cx[:, j : j + 1])
        if j == 0:  # every subject still has its 4 corners
            nxt_x, nxt_y, dn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1), np.roll(d, -1, axis=1)
            keep = d >= 0
            crossing = ((d > 0) & (dn < 0)) | ((d < 0) & (dn > 0))
        else:
            idx = np.arange(K)[None, :]
            valid = idx < n[:, None]
            flat = rows * K + np.where(idx + 1 < n[:, None], idx + 1, 0)  # next vertex, cyclic over n
            nxt_x, nxt_y, dn = x.ravel()[flat], y.ravel()[flat], d.ravel()[flat]
            keep = valid & (d >= 0)
            crossing = valid & (((d > 0) & (dn < 0)) | ((d < 0) & (dn > 0)))
        t = d / np.where(crossing, d - dn, 1.0)
        # Candidates interleaved per edge: (vertex, crossing); emitted ones are packed to the front in order.
        mask = np.empty((P, 2 * K), dtype=bool)
        mask[:, 0::2], mask[:, 1::2] = keep, crossing
        cnt = np.cumsum(mask, axis=1)
        n = cnt[:, -1]
        K_new = int(n.max())
        if K_new == 0:
            return np.zeros(P)
        cand_x, cand_y = np.empty((P, 2 * K)), np.empty((P, 2 * K))
        cand_x[:, 0::2], cand_x[:, 1::2] = x, x + t * (nxt_x - x)
        cand_y[:, 0::2], cand_y[:, 1::2] = y, y + t * (nxt_y - y)
        # Scatter into (P, K_new + 1); candidates not emitted all land in the spare last column.
        width = K_new + 1
        dest = (rows * width + np.where(mask, cnt - 1, K_new)).ravel()
        px, py = np.zeros(P * width), np.zeros(P * width)  # unused slots stay finite
        px[dest], py[dest] = cand_x.ravel(), cand_y.ravel()
        x, y = px.reshape(P, width)[:, :K_new], py.reshape(P, width)[:, :K_new]
    return _shoelace(x, y, n)


def _pairwise_bev_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV intersection areas for aligned pairs ``a[i]``, ``b[i]`` (P, 7) -> (P,)."""
    return _clip_area(bev_corners(a), bev_corners(b))


def _bev_separated_pairs(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """``(P,)`` for aligned pairs ``a[k]``, ``b[k]``: True where the BEV rectangles are disjoint with a gap > ``tol`` (separating-axis test).

    For two rectangles the four edge normals are the only candidate separating axes, so this is exact; pairs it
    rejects have intersection area exactly 0 (those within ``tol`` of touching still go through the clipping).
    """
    dx = b[:, 0] - a[:, 0]
    dy = b[:, 1] - a[:, 1]
    ca, sa = np.cos(a[:, 6]), np.sin(a[:, 6])
    cb, sb = np.cos(b[:, 6]), np.sin(b[:, 6])
    cos_d = np.abs(ca * cb + sa * sb)  # |cos(yaw_b - yaw_a)|
    sin_d = np.abs(ca * sb - sa * cb)
    la, wa = a[:, 3] / 2, a[:, 4] / 2
    lb, wb = b[:, 3] / 2, b[:, 4] / 2
    return (
        (np.abs(dx * ca + dy * sa) > la + lb * cos_d + wb * sin_d + tol)
        | (np.abs(dy * ca - dx * sa) > wa + lb * sin_d + wb * cos_d + tol)
        | (np.abs(dx * cb + dy * sb) > lb + la * cos_d + wa * sin_d + tol)
        | (np.abs(dy * cb - dx * sb) > wb + la * sin_d + wa * cos_d + tol)
    )


def bev_intersection_area(boxes_a: np.ndarray, boxes_b: np.ndarray, chunk: int = 20_000) -> np.ndarray:
    """Rotated BEV intersection area (m^2) of every pair, ``(N, M)``.

    Pairs that a separating-axis test proves disjoint are skipped (area 0) before the polygon work.
    """
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    out = np.zeros((len(a), len(b)))
    if len(a) == 0 or len(b) == 0:
        return out
    # Cheap bounding-circle test first, then the exact separating-axis test on the pairs that survive it.
    ra = 0.5 * np.hypot(a[:, 3], a[:, 4])
    rb = 0.5 * np.hypot(b[:, 3], b[:, 4])
    dist2 = (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2
    ci, cj = np.nonzero(dist2 <= (ra[:, None] + rb[None, :] + 1e-6) ** 2)
    touching = ~_bev_separated_pairs(a[ci], b[cj])
    ii, jj = ci[touching], cj[touching]
    for k in range(0, len(ii), chunk):
        i, j = ii[k : k + chunk], jj[k : k + chunk]
        out[i, j] = _pairwise_bev_area(a[i], b[j])
    return out


def pair_iou_bev(a: np.ndarray, b: np.ndarray, chunk: int = 20_000) -> np.ndarray:
    """Rotated BEV IoU of aligned pairs ``a[k]``, ``b[k]`` ``(P, 7)`` -> ``(P,)``: element ``k`` is
    ``iou_bev(a, b)[k, k]`` (the same tests and arithmetic, pair by pair; equal to the last bit or so, since the
    clipped polygons' padding, and with it the shoelace sum's order, depends on the batch)."""
    inter = np.zeros(len(a))
    if len(a):
        touching = np.flatnonzero(~_bev_separated_pairs(a, b))
        for k in range(0, len(touching), chunk):
            t = touching[k:k + chunk]
            inter[t] = _pairwise_bev_area(a[t], b[t])
    union = a[:, 3] * a[:, 4] + b[:, 3] * b[:, 4] - inter
    return np.clip(inter / np.maximum(union, _EPS), 0.0, 1.0)


def iou_bev(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Rotated BEV IoU of every pair, ``(N, M)`` in [0, 1]."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    inter = bev_intersection_area(a, b)
    union = (a[:, 3] * a[:, 4])[:, None] + (b[:, 3] * b[:, 4])[None, :] - inter
    return np.clip(inter / np.maximum(union, _EPS), 0.0, 1.0)


def _z_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vertical overlap (m) of every pair, ``(N, M)``, 0 when disjoint."""
    top = np.minimum((a[:, 2] + a[:, 5] / 2)[:, None], (b[:, 2] + b[:, 5] / 2)[None, :])
    bot = np.maximum((a[:, 2] - a[:, 5] / 2)[:, None], (b[:, 2] - b[:, 5] / 2)[None, :])
    return np.maximum(top - bot, 0.0)


def intersection_volume(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Intersection volume (m^3) of every pair of yaw-only 3D boxes, ``(N, M)``."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    return bev_intersection_area(a, b) * _z_overlap(a, b)


def overlaps_3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersection volume ``(N, M)`` and each side's volume ``(N,)``, ``(M,)`` in one pass."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    return intersection_volume(a, b), np.prod(a[:, 3:6], axis=1), np.prod(b[:, 3:6], axis=1)


def iou_3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """3D IoU of every pair, ``(N, M)`` in [0, 1]."""
    inter, va, vb = overlaps_3d(boxes_a, boxes_b)
    union = va[:, None] + vb[None, :] - inter
    return np.clip(inter / np.maximum(union, _EPS), 0.0, 1.0)


def giou_3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """3D generalised IoU of every pair, ``(N, M)`` in [-1, 1] (AB3DMOT's association metric).

    The enclosing volume is the BEV convex hull of both boxes' corners times the joint z extent.
    """
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    inter, va, vb = overlaps_3d(a, b)
    union = va[:, None] + vb[None, :] - inter
    hull = _pairwise_hull_area(a, b)
    top = np.maximum((a[:, 2] + a[:, 5] / 2)[:, None], (b[:, 2] + b[:, 5] / 2)[None, :])
    bot = np.minimum((a[:, 2] - a[:, 5] / 2)[:, None], (b[:, 2] - b[:, 5] / 2)[None, :])
    enclose = hull * (top - bot)
    iou = inter / np.maximum(union, _EPS)
    # Clip: rounding can put identical boxes a few ulps above 1.
    return np.clip(iou - (enclose - union) / np.maximum(enclose, _EPS), -1.0, 1.0)


def _hull_area(pts: np.ndarray) -> np.ndarray:
    """Convex-hull area of each point set ``pts`` (P, K, 2): Andrew's monotone chain, vectorised over P."""
    P, K = pts.shape[:2]
    if P == 0:
        return np.zeros(0)
    pts = pts - pts.mean(axis=1, keepdims=True)
    order = np.lexsort((pts[..., 1], pts[..., 0]), axis=-1)
    sx = np.take_along_axis(pts[..., 0], order, axis=1)
    sy = np.take_along_axis(pts[..., 1], order, axis=1)
    S = 2 * K
    hx = np.zeros(P * S)  # flat stacks, row p at [p * S, (p + 1) * S)
    hy = np.zeros(P * S)
    base = np.arange(P) * S
    k = np.zeros(P, dtype=np.int64)

    def push(px: np.ndarray, py: np.ndarray, floor: np.ndarray | int, check: bool = True) -> None:
        # Pop while the last two stacked points and p do not make a strict left turn, then push p.
        while check:
            i2 = base + np.maximum(k - 2, 0)
            ox, oy = hx[i2], hy[i2]
            ax, ay = hx[i2 + 1], hy[i2 + 1]  # slot k - 1 whenever a pop is possible (k >= 2)
            cross = (ax - ox) * (py - oy) - (ay - oy) * (px - ox)
            pop = (k >= floor) & (cross <= 0)
            if not pop.any():
                break
            k[:] -= pop
        hx[base + k] = px
        hy[base + k] = py
        k[:] += 1

    for i in range(K):  # lower hull; nothing can pop before two points are stacked
        push(sx[:, i], sy[:, i], 2, check=i >= 2)
    floor = k + 1
    for i in range(K - 2, -1, -1):  # upper hull; its first point cannot pop the lower hull
        push(sx[:, i], sy[:, i], floor, check=i < K - 2)
    return _shoelace(hx.reshape(P, S), hy.reshape(P, S), k - 1)


def _pairwise_hull_area(a: np.ndarray, b: np.ndarray, chunk: int = 50_000) -> np.ndarray:
    """Area of the convex hull of the 8 BEV corners of each pair, ``(N, M)``."""
    ca, cb = bev_corners(a), bev_corners(b)
    N, M = len(a), len(b)
    ii, jj = np.divmod(np.arange(N * M), M)
    out = np.empty(N * M)
    for s in range(0, N * M, chunk):
        i, j = ii[s : s + chunk], jj[s : s + chunk]
        out[s : s + chunk] = _hull_area(np.concatenate([ca[i], cb[j]], axis=1))
    return out.reshape(N, M)
