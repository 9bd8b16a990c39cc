"""Rotated-box overlaps (numpy only): full ``N x M`` matrices and aligned pairs, one implementation for both.

Boxes follow the project convention (see :mod:`runtime.boxes`). For a pair of BEV rectangles, each one's four
edges are clipped to the other's two slabs (grown by ``_TOL``); the surviving pieces' end points are exactly
the vertices of the intersection polygon (the corners of one rectangle inside the other and the crossings of
their edges), whose area is the shoelace formula after sorting them by angle about their mean. The GIoU
enclosing area is that of the convex hull of both rectangles' 8 corners (a corner is a hull vertex when the
directions to the others leave an angular gap wider than pi), by the same area routine. Everything is
fixed-shape array code over the pairs, in pair-local coordinates.

The matrix functions (:func:`iou_bev`, :func:`iou_3d`, :func:`giou_3d`, ...) first skip the pairs that a
bounding-circle test and an exact separating-axis test prove disjoint, then compute the rest in chunks;
:func:`paired_overlap` computes given pairs (the tracker's association uses it on its candidate pairs).
Rounding: areas are exact to ~1e-12 relative (identical boxes, shared edges and 90-degree copies included).
"""
from __future__ import annotations

import numpy as np

from .boxes import as_boxes

__all__ = [
    "PAIR_METRICS",
    "bev_intersection_area",
    "iou_bev",
    "intersection_volume",
    "iou_3d",
    "giou_3d",
    "overlaps_3d",
    "paired_overlap",
]

_EPS = 1e-9
#: Metrics of :func:`paired_overlap`: IoU / GIoU in the bird's-eye view (``_2d``) or in 3D.
PAIR_METRICS = ("iou_2d", "iou_3d", "giou_2d", "giou_3d")

# m: points this close to a boundary count as on it, so no vertex is lost to rounding (pair-local coordinates round
# at ~1e-15 m); accepting them moves areas by ~1e-12 relative.
_TOL = 1e-12
# m: an exact clipped end point replaces the grown one only when it is this close to it.
_SNAP = 1e-9
_LOWER = np.tri(8, 8, -1, dtype=bool)
# Corner k of a rectangle is centre + sx[k] * (l/2) u + sy[k] * (w/2) n (u: heading, n: its left normal); the
# order is counter-clockwise and edge k (corner k -> k + 1) is ex[k] * l u + ey[k] * w n.
_SX = np.array([1.0, -1.0, -1.0, 1.0])
_SY = np.array([1.0, 1.0, -1.0, -1.0])
_EX = np.array([-1.0, 0.0, 1.0, 0.0])
_EY = np.array([0.0, -1.0, 0.0, 1.0])
# Projection on a rectangle's axes (u, n) = (cos, sin), (-sin, cos): [x, y] -> [x c + y s, y c - x s].
_AXIS_SIGN = np.array([1.0, -1.0])[None, :, None]


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def _polygon_area(px: np.ndarray, py: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Area ``(P,)`` of the convex polygons whose vertices (any order, duplicates allowed) are the valid points of
    ``px, py (P, K)``: sorted by angle about their mean (an interior point), then the shoelace formula."""
    P, K = px.shape
    n = valid.sum(axis=1)
    cnt = np.maximum(n, 1)
    dx = px - ((px * valid).sum(axis=1) / cnt)[:, None]
    dy = py - ((py * valid).sum(axis=1) / cnt)[:, None]
    base = np.arange(0, P * K, K)
    flat = (np.argsort(np.where(valid, np.arctan2(dy, dx), np.inf), axis=1) + base[:, None]).ravel()
    sx, sy = dx.ravel()[flat].reshape(P, K), dy.ravel()[flat].reshape(P, K)
    last = np.maximum(n - 1, 0)
    inner = np.where(np.arange(K - 1)[None, :] < last[:, None], _cross(sx[:, :-1], sy[:, :-1], sx[:, 1:], sy[:, 1:]),
                     0.0).sum(axis=1)
    lx, ly = sx.ravel()[base + last], sy.ravel()[base + last]
    closing = _cross(lx, ly, sx[:, 0], sy[:, 0])
    return np.where(n >= 3, 0.5 * np.abs(inner + closing), 0.0)


def _rect_params(boxes: np.ndarray) -> np.ndarray:
    """``(N, 6)`` rectangle parameters ``[cx, cy, cos(yaw), sin(yaw), l / 2, w / 2]`` of boxes ``(N, 7)``."""
    out = np.empty((len(boxes), 6))
    out[:, 0:2] = boxes[:, 0:2]
    np.cos(boxes[:, 6], out=out[:, 2])
    np.sin(boxes[:, 6], out=out[:, 3])
    np.multiply(boxes[:, 3:5], 0.5, out=out[:, 4:6])
    return out


def _corners(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Counter-clockwise corners ``(x, y)``, each ``(P, 4)``, of rectangles ``r (P, 6)``."""
    ax, ay = r[:, 4:5] * _SX, r[:, 5:6] * _SY
    c, s = r[:, 2:3], r[:, 3:4]
    return r[:, 0:1] + ax * c - ay * s, r[:, 1:2] + ax * s + ay * c


def _slab_interval(s0: np.ndarray, inv: np.ndarray, parallel: np.ndarray,
                   half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval ``[lo, hi]`` (each ``(P, 4)``, clipped to [0, 1]; empty when ``lo > hi``) of the edges
    ``s0 + t ds`` (``(P, 2 axes, 4)``, ``inv = 1 / ds``) inside the slabs ``|s| <= half`` ``(P, 2, 1)``. An edge
    parallel to a slab is inside it for every t or for none."""
    inside = np.abs(s0) <= half
    with np.errstate(invalid="ignore"):  # 0 * inf for an edge on a boundary, ds ~ 1e-300: fmin / fmax drop it
        ta = np.where(parallel, np.where(inside, -np.inf, np.inf), (-half - s0) * inv)
        tb = np.where(parallel, np.inf, (half - s0) * inv)
    lo = np.fmax(np.fmin(ta, tb).max(axis=1), 0.0)
    hi = np.fmin(np.fmax(ta, tb).min(axis=1), 1.0)
    return lo, hi


def _clipped_edges(sub: np.ndarray, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each edge of rectangle ``sub[p]`` clipped to rectangle ``clip[p]`` (its two slabs, grown by ``_TOL``);
    rectangles as ``(P, 6)`` parameters (see :func:`_rect_params`).

    Returns the clipped pieces' end points ``(x, y, valid)``, each ``(P, 8)`` (edge k's entry and exit at columns k
    and k + 4). Over both directions (a's edges in b and b's edges in a) these are exactly the vertices of the
    intersection polygon: the corners of one rectangle inside the other and the crossings of their edges.
    Whether a piece exists is decided with the slabs grown by ``_TOL``, so no vertex is lost to rounding
    (identical boxes, shared edges, a box and its copy turned by 90 deg with l and w swapped); its end points
    come from the exact slabs where those give the same points up to ``_SNAP`` (edges crossing or touching a
    boundary at a clear angle: shared edges and corners stay exact), else from the grown ones (near-parallel
    edges, then within ``_TOL`` of the polygon).
    """
    x0, y0 = _corners(sub)  # edge start points (P, 4)
    el, ew = _EX * (2 * sub[:, 4:5]), _EY * (2 * sub[:, 5:6])  # edge k = el[k] u_sub + ew[k] n_sub
    c, s = sub[:, 2:3], sub[:, 3:4]
    ex, ey = el * c - ew * s, el * s + ew * c  # edge vectors (P, 4)
    rx, ry = x0 - clip[:, 0:1], y0 - clip[:, 1:2]
    cc, cs = clip[:, 2:3, None], clip[:, 3:4, None]  # (P, 1, 1)
    # Start and direction along the clip rectangle's two axes: (P, 2 axes, 4 edges).
    s0 = np.stack([rx, ry], axis=1)
    ds = np.stack([ex, ey], axis=1)
    s0, ds = s0 * cc + s0[:, ::-1] * cs * _AXIS_SIGN, ds * cc + ds[:, ::-1] * cs * _AXIS_SIGN
    half = clip[:, 4:6, None]  # (P, 2, 1)
    parallel = ds == 0.0
    with np.errstate(over="ignore"):  # |ds| below ~1e-308: inv = +-inf, as the limit
        inv = 1.0 / np.where(parallel, 1.0, ds)
    lo, hi = _slab_interval(s0, inv, parallel, half + _TOL)
    ok = lo <= hi
    lo_e, hi_e = _slab_interval(s0, inv, parallel, half)
    length = np.hypot(ex, ey)  # (P, 4) m
    # The exact end points replace the grown ones where they are the same points up to the growth (edges that
    # cross or touch a boundary at a clear angle); near-parallel edges whose exact piece rounding has cut short
    # keep the grown piece.
    with np.errstate(invalid="ignore"):  # inf - inf of two empty intervals: NaN, compares False
        exact = (lo_e <= hi_e) & (np.abs(lo_e - lo) * length <= _SNAP) & (np.abs(hi_e - hi) * length <= _SNAP)
    lo, hi = np.where(exact, lo_e, lo), np.where(exact, hi_e, hi)
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)  # keep the unused points finite
    px = np.concatenate([x0 + lo * ex, x0 + hi * ex], axis=1)
    py = np.concatenate([y0 + lo * ey, y0 + hi * ey], axis=1)
    return px, py, np.concatenate([ok, ok], axis=1)


def _hull_points(ra: np.ndarray, rb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 8 corners ``(x, y, extreme)``, each ``(P, 8)``, of aligned rectangle pairs ``ra``, ``rb`` (P, 6),
    ``extreme`` marking the vertices of their convex hull.

    A point is a hull vertex when the directions to all other points leave an angular gap wider than pi. Points
    within ``_TOL`` of an earlier point count as that point (near-duplicates from rounding would otherwise
    scatter each other's directions); any other misclassification concerns points within rounding distance of
    the hull boundary, which moves the hull area by rounding-sized amounts.
    """
    x, y = _corners(np.concatenate([ra, rb]))
    P = len(ra)
    x, y = np.concatenate([x[:P], x[P:]], axis=1), np.concatenate([y[:P], y[P:]], axis=1)
    vx, vy = x[:, None, :] - x[:, :, None], y[:, None, :] - y[:, :, None]  # (P, i, j): from point i to point j
    same = (np.abs(vx) <= _TOL) & (np.abs(vy) <= _TOL)
    dup = (same & _LOWER[None]).any(axis=2)  # an earlier point is (nearly) identical
    valid = ~same & ~dup[:, None, :]
    ang = np.arctan2(vy, vx)
    fill = np.where(valid, ang, -np.inf).max(axis=2, keepdims=True)
    ang = np.sort(np.where(valid, ang, fill), axis=2)
    gap = np.maximum(np.diff(ang, axis=2).max(axis=2), ang[..., 0] + 2 * np.pi - ang[..., -1])
    return x, y, (gap > np.pi) & ~dup


def _paired_areas(a: np.ndarray, b: np.ndarray, may_overlap: np.ndarray,
                  hull: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """BEV intersection area ``(P,)`` of aligned pairs ``a[p]``, ``b[p]`` (P, 7), and with ``hull`` the area of
    the convex hull of their corners ``(P,)`` (else None). Pairs not marked in ``may_overlap (P,)`` are known to
    be disjoint (area 0, not computed)."""
    P = len(a)
    r = _rect_params(np.concatenate([a, b]))
    r[P:, :2] -= r[:P, :2]  # coordinates relative to a's centre keep the products small
    r[:P, :2] = 0.0
    ra, rb = r[:P], r[P:]
    k = None if may_overlap.all() else np.flatnonzero(may_overlap)
    nk = P if k is None else len(k)
    xs, ys, vs = [], [], []
    if nk:
        if k is None:  # a's edges clipped to b (rows 0..P-1), b's edges clipped to a (rows P..2P-1)
            sub, clip = r, np.concatenate([rb, ra])
        else:
            sub, clip = r[np.concatenate([k, k + P])], r[np.concatenate([k + P, k])]
        px, py, pv = _clipped_edges(sub, clip)  # (2 nk, 8)
        xs.append(np.concatenate([px[:nk], px[nk:]], axis=1))  # (nk, 16): a's pieces, then b's
        ys.append(np.concatenate([py[:nk], py[nk:]], axis=1))
        vs.append(np.concatenate([pv[:nk], pv[nk:]], axis=1))
    if hull:
        hx, hy, hv = _hull_points(ra, rb)
        pad = np.zeros((P, 8))
        xs.append(np.concatenate([hx, pad], axis=1))
        ys.append(np.concatenate([hy, pad], axis=1))
        vs.append(np.concatenate([hv, pad.astype(bool)], axis=1))
    if not xs:
        return np.zeros(P), None
    areas = _polygon_area(np.concatenate(xs), np.concatenate(ys), np.concatenate(vs))
    if k is None:
        inter = areas[:nk]
    else:
        inter = np.zeros(P)
        inter[k] = areas[:nk]
    return inter, (areas[nk:] if hull else None)


def _z_extents(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical overlap (m, 0 when disjoint) and joint extent (m) of aligned pairs ``a[p]``, ``b[p]``."""
    ta, ba = a[:, 2] + a[:, 5] / 2, a[:, 2] - a[:, 5] / 2
    tb, bb = b[:, 2] + b[:, 5] / 2, b[:, 2] - b[:, 5] / 2
    return np.maximum(np.minimum(ta, tb) - np.maximum(ba, bb), 0.0), np.maximum(ta, tb) - np.minimum(ba, bb)


def paired_overlap(metric: str, a: np.ndarray, b: np.ndarray, may_overlap: np.ndarray | None = None) -> np.ndarray:
    """IoU or GIoU ``(P,)`` of aligned pairs ``a[p]``, ``b[p]`` (both ``(P, 7)``), ``metric`` one of
    :data:`PAIR_METRICS` (the values of :func:`iou_bev`, :func:`iou_3d`, :func:`giou_3d` and the BEV GIoU).

    ``may_overlap (P,)``: False marks pairs the caller knows to be disjoint in the BEV (their intersection is
    not computed); default all True.
    """
    if metric not in PAIR_METRICS:
        raise ValueError(f"unknown pair metric {metric!r}; expected one of {PAIR_METRICS}")
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    if len(a) != len(b):
        raise ValueError(f"paired_overlap: {len(a)} boxes in a but {len(b)} in b (pairs must align)")
    may = np.ones(len(a), bool) if may_overlap is None else np.asarray(may_overlap, bool)
    giou, is_3d = metric.startswith("giou"), metric.endswith("_3d")
    inter, enclose = _paired_areas(a, b, may, hull=giou)
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    if is_3d:
        dz, hz = _z_extents(a, b)
        inter = inter * dz
        vol_a, vol_b = area_a * a[:, 5], area_b * b[:, 5]
    else:
        vol_a, vol_b = area_a, area_b
    union = vol_a + vol_b - inter
    iou = inter / np.maximum(union, _EPS)
    if not giou:
        return np.clip(iou, 0.0, 1.0)
    assert enclose is not None
    if is_3d:
        enclose = enclose * hz
    # Clip: rounding can put identical boxes a few ulps above 1.
    return np.clip(iou - (enclose - union) / np.maximum(enclose, _EPS), -1.0, 1.0)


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
        out[i, j] = _paired_areas(a[i], b[j], np.ones(len(i), bool), hull=False)[0]
    return out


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


def _pairwise_hull_area(a: np.ndarray, b: np.ndarray, chunk: int = 20_000) -> np.ndarray:
    """Area of the convex hull of the 8 BEV corners of each pair, ``(N, M)``."""
    N, M = len(a), len(b)
    ii, jj = np.divmod(np.arange(N * M), M)
    out = np.empty(N * M)
    for s in range(0, N * M, chunk):
        i, j = ii[s : s + chunk], jj[s : s + chunk]
        out[s : s + chunk] = _paired_areas(a[i], b[j], np.zeros(len(i), bool), hull=True)[1]
    return out.reshape(N, M)
