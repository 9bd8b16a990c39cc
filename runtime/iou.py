"""Rotated-box overlaps (IoU, GIoU; bird's-eye view and 3D), numpy only: the one implementation the metrics,
NMS, augmentation, fusion and the tracker use.

Boxes follow the project convention (see :mod:`runtime.boxes`): ``(x, y, z, l, w, h, yaw)``, metres and radians.
The core works on **pairs** (:func:`pair_overlap`): each rectangle's four edges are clipped to the other's two
slabs (in coordinates relative to the first box's centre), whose surviving pieces are the intersection polygon's
vertices, and the convex polygon's area follows from sorting them by angle; the GIoU's enclosing area is the
convex hull of both rectangles' eight corners (for few pairs the corners with an angular gap wider than pi, for
many Andrew's monotone chain). All of it is array code over the pairs. The matrix functions (:func:`iou_bev`, :func:`iou_3d`, :func:`giou_3d`,
...) first discard the pairs that cannot overlap (bounding circles, then the exact separating-axis test) and run
the core on the rest in chunks. Slabs are grown by ``1e-13`` m so that no vertex is lost to rounding (identical
boxes, shared edges, quarter-turned boxes with l and w swapped); areas are exact to ~1e-13 relative.

Below ``_CHAIN_FROM`` pairs (the tracker's calls) :func:`pair_overlap` runs the same arithmetic in fewer numpy calls
(:func:`_few_pair_areas`; at these sizes a call's fixed cost is the time): the results are the general path's
(:func:`_pair_areas`) bit for bit.
"""
from __future__ import annotations

import numpy as np

from .boxes import as_boxes

__all__ = [
    "KINDS",
    "pair_overlap",
    "bev_intersection_area",
    "bev_near_rows",
    "iou_bev",
    "giou_bev",
    "pair_iou_bev",
    "intersection_volume",
    "iou_3d",
    "giou_3d",
    "overlaps_3d",
]

_EPS = 1e-9
_CHUNK = 8192  # pairs per core call (bounds the (pairs, 8, 8) hull arrays)
#: ``pair_overlap`` kinds.
KINDS = ("iou_bev", "iou_3d", "giou_bev", "giou_3d")

# m: points this close to a boundary count as on it, so no vertex is lost to rounding (pair-local coordinates round
# at ~1e-15 m); accepting them moves areas by ~1e-13 relative.
_TOL = 1e-13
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
    return _polygon_area_xy(np.stack([px, py]), valid)


def _polygon_area_xy(p: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """:func:`_polygon_area` of the points ``p (2, P, K)`` (x and y stacked, C-contiguous) and ``valid (P, K)``:
    both coordinates go through each numpy call together (the same per-element arithmetic and per-row sums)."""
    _, P, K = p.shape
    n = valid.sum(axis=1)
    d = p - ((p * valid).sum(axis=2) / np.maximum(n, 1))[:, :, None]  # about the mean of the valid points
    base = np.arange(0, P * K, K)
    flat = (np.argsort(np.where(valid, np.arctan2(d[1], d[0]), np.inf), axis=1) + base[:, None]).ravel()
    d = d.reshape(2, P * K)
    s = d[:, flat].reshape(2, P, K)  # by angle
    last = np.maximum(n - 1, 0)
    inner = np.where(np.arange(K - 1)[None, :] < last[:, None],
                     _cross(s[0, :, :-1], s[1, :, :-1], s[0, :, 1:], s[1, :, 1:]), 0.0).sum(axis=1)
    lxy = d[:, flat[base + last]]
    closing = _cross(lxy[0], lxy[1], s[0, :, 0], s[1, :, 0])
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


def _clipped_edges(sub: np.ndarray, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each edge of rectangle ``sub[p]`` clipped to rectangle ``clip[p]`` (its two slabs, grown by ``_TOL``);
    rectangles as ``(P, 6)`` parameters (see :func:`_rect_params`).

    Returns the clipped pieces' end points ``(x, y, valid)``, each ``(P, 8)`` (edge k's entry and exit at columns k
    and k + 4). Over both directions (a's edges in b and b's edges in a) these are exactly the vertices of the
    intersection polygon: the corners of one rectangle inside the other and the crossings of their edges.
    Growing the slabs by ``_TOL`` means no vertex is lost to rounding (identical boxes, shared edges, a box and
    its copy turned by 90 deg with l and w swapped); the kept points are then pulled onto the true rectangle.

    An edge parallel to a slab gets the parameter interval ``(-inf, inf)`` inside it and an empty one outside
    from IEEE arithmetic (``x / 0 = +-inf``); ``fmin`` / ``fmax`` drop the NaN of ``0 * inf``, which only arises
    for an edge exactly on the grown boundary (within ``_TOL`` of the rectangle: either answer is right).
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
    half = clip[:, 4:6, None] + _TOL  # (P, 2, 1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / ds
        ta, tb = (-half - s0) * inv, (half - s0) * inv
    lo = np.fmax(np.fmin(ta, tb).max(axis=1), 0.0)
    hi = np.fmin(np.fmax(ta, tb).min(axis=1), 1.0)
    ok = lo <= hi
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)  # keep the unused points finite
    px = np.concatenate([x0 + lo * ex, x0 + hi * ex], axis=1)
    py = np.concatenate([y0 + lo * ey, y0 + hi * ey], axis=1)
    # Pull the points kept by the grown slabs (at most _TOL outside) onto the true rectangle, so the areas are not
    # inflated by the tolerance: a face shared exactly gives exactly its area.
    c, s = clip[:, 2:3], clip[:, 3:4]
    dx, dy = px - clip[:, 0:1], py - clip[:, 1:2]
    u = np.clip(dx * c + dy * s, -clip[:, 4:5], clip[:, 4:5])
    v = np.clip(dy * c - dx * s, -clip[:, 5:6], clip[:, 5:6])
    px, py = clip[:, 0:1] + u * c - v * s, clip[:, 1:2] + u * s + v * c
    return px, py, np.concatenate([ok, ok], axis=1)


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


def _hull_area_chain(pts: np.ndarray) -> np.ndarray:
    """Convex-hull area of each point set ``pts`` (P, K, 2): Andrew's monotone chain, vectorised over P (a fixed
    number of numpy calls per point: the fast way for many pairs)."""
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


#: Pairs above which the monotone chain beats the angular-gap test (a fixed cost per call against O(P K^2) work).
_CHAIN_FROM = 256


def _hull_areas(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Convex-hull area ``(P,)`` of the eight corners of rectangle pairs ``ra``, ``rb`` (``(P, 6)`` parameters):
    the angular-gap vertex test for few pairs (the tracker's case), the monotone chain for many (the metrics');
    both are checked against shapely and against each other (tests/test_iou.py)."""
    P = len(ra)
    if P < _CHAIN_FROM:
        hx, hy, hv = _hull_points(ra, rb)
        return _polygon_area(hx, hy, hv)
    x, y = _corners(np.concatenate([ra, rb]))
    pts = np.stack([np.concatenate([x[:P], x[P:]], axis=1), np.concatenate([y[:P], y[P:]], axis=1)], axis=2)
    return _hull_area_chain(pts)


def _pair_areas(a: np.ndarray, b: np.ndarray, overlap: np.ndarray | None, hull: bool
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """BEV intersection areas ``(P,)`` of aligned box pairs ``a[k]``, ``b[k]`` ``(P, 7)`` and, with ``hull``, the
    areas of their convex hulls; ``overlap (P,)`` marks the pairs that may intersect (None: all may)."""
    P = len(a)
    r = _rect_params(np.concatenate([a, b]))
    r[P:, :2] -= r[:P, :2]  # coordinates relative to a's centre keep the products small
    r[:P, :2] = 0.0
    ra, rb = r[:P], r[P:]
    k = None if overlap is None or overlap.all() else np.flatnonzero(overlap)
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
    areas = _polygon_area(xs[0], ys[0], vs[0]) if xs else np.zeros(0)
    inter = areas if k is None else np.zeros(P)
    if k is not None:
        inter[k] = areas
    return inter, (_hull_areas(ra, rb) if hull else None)


# ------------------------------------------------------------------------------------------------- few pairs
# The tracker's case (a few to a few hundred pairs a call), where numpy's per-call cost is the time: the arithmetic
# of _pair_areas element for element (the same areas, bit for bit: tests/test_tracker_fastpath.py) in fewer and
# cheaper calls. The arrays are component-major, (component, point, pair): every call works on whole contiguous
# blocks (x and y, or a pair's two rectangles, together), and the hull vertices come from the angular gaps without
# sorting the angles.
_SX8, _SY8 = np.tile(_SX, 2)[:, None], np.tile(_SY, 2)[:, None]  # (8, 1): a's four corners, then b's
_EX8, _EY8 = np.tile(_EX, 2)[:, None], np.tile(_EY, 2)[:, None]
_OTHERS = np.array([[j for j in range(8) if j != i] for i in range(8)])  # (8, 7): the other hull points


def _corners_edges_soa(own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners and edge vectors ``(2 coordinates, 8, P)`` (point 4 r + k: corner / edge k of rectangle r) from the
    frames ``own (6, 8, P)`` (:func:`_rect_params` components of each point's rectangle): the arithmetic of
    :func:`_corners` and of :func:`_clipped_edges`' edges (corner k + edge k = corner k + 1)."""
    cx, cy, c, s, hl, hw = own
    ax, ay = hl * _SX8, hw * _SY8
    el, ew = _EX8 * (2 * hl), _EY8 * (2 * hw)
    xy, exy = np.empty((2,) + cx.shape), np.empty((2,) + cx.shape)
    np.subtract(cx + ax * c, ay * s, out=xy[0])
    np.add(cy + ax * s, ay * c, out=xy[1])
    np.subtract(el * c, ew * s, out=exy[0])
    np.add(el * s, ew * c, out=exy[1])
    return xy, exy


def _clipped_edges_soa(xy: np.ndarray, exy: np.ndarray, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_clipped_edges` of both rectangles of each pair: the edges ``xy + t exy`` ``(2, 8, P)`` clipped to
    the other rectangle, whose frame is ``clip (6, 8, P)`` (per edge).

    Returns the points ``(2, P, 16)`` (x, y; per pair a's pieces in b, then b's in a, each entries then exits) and
    their validity ``(P, 16)``: the intersection polygons' vertices in :func:`_pair_areas`' order."""
    P = xy.shape[-1]
    (x0, y0), (ex, ey) = xy, exy
    cx, cy, c, s, hl, hw = clip
    rx, ry = x0 - cx, y0 - cy
    s0u, s0v = rx * c + ry * s, ry * c - rx * s  # start and direction along the clip rectangle's axes u, n
    du, dv = ex * c + ey * s, ey * c - ex * s
    hu, hv = hl + _TOL, hw + _TOL
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        iu, iv = 1.0 / du, 1.0 / dv
        tau, tbu = (-hu - s0u) * iu, (hu - s0u) * iu
        tav, tbv = (-hv - s0v) * iv, (hv - s0v) * iv
    lo = np.fmax(np.maximum(np.fmin(tau, tbu), np.fmin(tav, tbv)), 0.0)
    hi = np.fmin(np.minimum(np.fmax(tau, tbu), np.fmax(tav, tbv)), 1.0)
    ok = lo <= hi
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)  # keep the unused points finite
    pts = np.empty((2, 2) + x0.shape)  # (x / y, entry / exit, edge, pair)
    np.add(x0, lo * ex, out=pts[0, 0])
    np.add(x0, hi * ex, out=pts[0, 1])
    np.add(y0, lo * ey, out=pts[1, 0])
    np.add(y0, hi * ey, out=pts[1, 1])
    # Pulled onto the true rectangle, as _clipped_edges does.
    dx, dy = pts[0] - cx, pts[1] - cy
    u = np.minimum(np.maximum(dx * c + dy * s, -hl), hl)  # np.clip's values, in cheaper calls
    v = np.minimum(np.maximum(dy * c - dx * s, -hw), hw)
    np.subtract(cx + u * c, v * s, out=pts[0])
    np.add(cy + u * s, v * c, out=pts[1])
    pts = pts.reshape(2, 2, 2, 4, P).transpose(0, 4, 2, 1, 3).reshape(2, P, 16)
    ok = ok.reshape(2, 4, P).transpose(2, 0, 1)  # (pair, rectangle, edge)
    return pts, np.concatenate([ok, ok], axis=2).reshape(P, 16)


def _hull_vertices_soa(xy: np.ndarray) -> np.ndarray | None:
    """Convex-hull vertices ``(P, 8)`` of the eight corners ``xy (2, 8, P)`` of each pair: exactly
    :func:`_hull_points`' angular-gap rule (a point is a vertex when the directions to the other seven leave a gap
    wider than pi), decided from the same ``arctan2`` values without sorting them. None when two corners of a
    pair are within ``_TOL`` (the general rule then merges them)."""
    v = xy[:, _OTHERS.T] - xy[:, None]  # (2, 7 to, 8 from, P)
    near = np.abs(v) <= _TOL
    if (near[0] & near[1]).any():
        return None
    ang = np.arctan2(v[1], v[0])  # (7, 8, P) in [-pi, pi]
    # The largest gap between the sorted angles is the wrap-around one, (min + 2 pi) - max, or the only one that
    # can exceed pi inside [-pi, pi]: from the largest angle <= 0 to the smallest > 0 (NaN: there is none). Min
    # and max are exact, so their order of evaluation does not matter.
    wrap = ang.min(axis=0) + 2 * np.pi - ang.max(axis=0)
    below = np.fmax.reduce(np.where(ang <= 0.0, ang, np.nan), axis=0)
    above = np.fmin.reduce(np.where(ang > 0.0, ang, np.nan), axis=0)
    return np.ascontiguousarray(((wrap > np.pi) | (above - below > np.pi)).T)


def _few_pair_areas(a: np.ndarray, b: np.ndarray, overlap: np.ndarray | None, hull: bool
                    ) -> tuple[np.ndarray, np.ndarray | None] | None:
    """:func:`_pair_areas` of fewer than ``_CHAIN_FROM`` pairs (``a``, ``b (P, 7)``): the same values in fewer
    numpy calls; None where it does not apply (non-finite input; for the hull, two corners within ``_TOL``)."""
    P = len(a)
    if not np.isfinite(a.sum() + b.sum()):
        return None
    r = _rect_params(np.concatenate([a, b]))
    r[P:, :2] -= r[:P, :2]  # relative to a's centre, as _pair_areas
    r[:P, :2] = 0.0
    frames = r.T.reshape(6, 2, 1, P)  # (component, rectangle, 1, pair)
    xy, exy = _corners_edges_soa(np.repeat(frames, 4, axis=2).reshape(6, 8, P))
    hull_area = None
    if hull:
        vertices = _hull_vertices_soa(xy)
        if vertices is None:
            return None
        hull_area = _polygon_area_xy(np.ascontiguousarray(xy.transpose(0, 2, 1)), vertices)
    if overlap is not None and not overlap.any():
        return np.zeros(P), hull_area
    # Every pair is clipped (cheaper than selecting the overlapping ones); the others' areas are then 0.
    pts, valid = _clipped_edges_soa(xy, exy, np.repeat(frames[:, ::-1], 4, axis=2).reshape(6, 8, P))
    inter = _polygon_area_xy(pts, valid)
    return (inter if overlap is None else np.where(overlap, inter, 0.0)), hull_area


def pair_overlap(kind: str, a: np.ndarray, b: np.ndarray, overlap: np.ndarray | None = None) -> np.ndarray:
    """Overlap ``(P,)`` of aligned pairs ``a[k]``, ``b[k]`` (``(P, 7)`` each): ``kind`` one of :data:`KINDS`.

    ``overlap (P,)`` may mark the pairs whose BEV rectangles can intersect (the others have none, which saves the
    clipping); None: every pair is clipped. IoU in [0, 1], GIoU in [-1, 1].
    """
    if kind not in KINDS:
        raise ValueError(f"pair_overlap: unknown kind {kind!r}, expected one of {list(KINDS)}")
    a, b = np.asarray(a, np.float64).reshape(-1, 7), np.asarray(b, np.float64).reshape(-1, 7)
    if len(a) != len(b):
        raise ValueError(f"pair_overlap: {len(a)} and {len(b)} boxes: expected aligned pairs")
    P = len(a)
    giou = kind.startswith("giou")
    if 0 < P < _CHAIN_FROM:
        areas = _few_pair_areas(a, b, overlap, giou)
        if areas is not None:
            return _overlap_from_areas(kind, a, b, *areas)
    inter, hull = np.zeros(P), np.zeros(P) if giou else None
    for s in range(0, P, _CHUNK):
        sl = slice(s, s + _CHUNK)
        i_, h_ = _pair_areas(a[sl], b[sl], None if overlap is None else overlap[sl], giou)
        inter[sl] = i_
        if giou:
            hull[sl] = h_
    return _overlap_from_areas(kind, a, b, inter, hull)


def _overlap_from_areas(kind: str, a: np.ndarray, b: np.ndarray, inter: np.ndarray, hull: np.ndarray | None
                        ) -> np.ndarray:
    """:func:`pair_overlap` of the pairs ``a``, ``b (P, 7)`` from their BEV intersection areas ``inter (P,)`` and
    (GIoU kinds) convex-hull areas ``hull (P,)`` (m^2): heights, volumes, union, IoU / GIoU."""
    giou, is_3d = kind.startswith("giou"), kind.endswith("_3d")
    P = len(a)
    ab = np.concatenate([a, b]).T  # (7, 2 P): each quantity of both boxes in one call
    vol = ab[3] * ab[4]
    if is_3d:
        half_h = ab[5] / 2
        top, bottom = ab[2] + half_h, ab[2] - half_h
        ta, ba, tb, bb = top[:P], bottom[:P], top[P:], bottom[P:]
        inter = inter * np.maximum(np.minimum(ta, tb) - np.maximum(ba, bb), 0.0)
        vol = vol * ab[5]
    vol_a, vol_b = vol[:P], vol[P:]
    union = vol_a + vol_b - inter
    iou = inter / np.maximum(union, _EPS)
    # Clipped to the value range: np.clip's values (inter is never -0.0, so no bound is met by a zero of the other
    # sign) in two cheap calls instead of its slower scalar-bound path.
    if not giou:
        return np.minimum(np.maximum(iou, 0.0), 1.0)
    enclose = hull * (np.maximum(ta, tb) - np.minimum(ba, bb)) if is_3d else hull
    return np.minimum(np.maximum(iou - (enclose - union) / np.maximum(enclose, _EPS), -1.0), 1.0)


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


def _candidates(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` whose BEV rectangles may intersect: bounding circles meet, and no separating axis."""
    ra = 0.5 * np.hypot(a[:, 3], a[:, 4])
    rb = 0.5 * np.hypot(b[:, 3], b[:, 4])
    dist2 = (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2
    ci, cj = np.nonzero(dist2 <= (ra[:, None] + rb[None, :] + 1e-6) ** 2)
    touching = ~_bev_separated_pairs(a[ci], b[cj])
    return ci[touching], cj[touching]


def bev_near_rows(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the boxes of ``boxes_a`` whose BEV bounding circle meets that of at least one of ``boxes_b``
    (:func:`bev_intersection_area`'s first test; every other row overlaps none of ``boxes_b``). Sorted by x, each
    box of ``boxes_b`` tests only the rows within reach in x."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    near = np.zeros(len(a), bool)
    if len(a) == 0 or len(b) == 0:
        return near
    ra = 0.5 * np.hypot(a[:, 3], a[:, 4])
    rb = 0.5 * np.hypot(b[:, 3], b[:, 4])
    order = np.argsort(a[:, 0], kind="stable")
    xs = a[order, 0]
    reach = ra.max() + 1e-6
    for k in range(len(b)):
        r = reach + rb[k]
        lo, hi = np.searchsorted(xs, [b[k, 0] - r, b[k, 0] + r], side="left")
        idx = order[lo:hi]
        d2 = (a[idx, 0] - b[k, 0]) ** 2 + (a[idx, 1] - b[k, 1]) ** 2
        near[idx[d2 <= (ra[idx] + rb[k] + 1e-6) ** 2]] = True
    return near


def bev_intersection_area(boxes_a: np.ndarray, boxes_b: np.ndarray, chunk: int = _CHUNK) -> np.ndarray:
    """Rotated BEV intersection area (m^2) of every pair, ``(N, M)`` (disjoint pairs skipped, area 0); ``chunk``
    pairs per core call."""
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    out = np.zeros((len(a), len(b)))
    if len(a) and len(b):
        i, j = _candidates(a, b)
        for s in range(0, len(i), chunk):
            ii, jj = i[s:s + chunk], j[s:s + chunk]
            out[ii, jj] = _pair_areas(a[ii], b[jj], None, False)[0]
    return out


def _pairwise_hull_area(a: np.ndarray, b: np.ndarray, chunk: int = _CHUNK) -> np.ndarray:
    """Convex-hull area (m^2) of both BEV rectangles, every pair ``(N, M)``."""
    i, j = np.divmod(np.arange(len(a) * len(b)), len(b))
    out = np.zeros(len(i))
    for s in range(0, len(i), chunk):
        ii, jj = i[s:s + chunk], j[s:s + chunk]
        out[s:s + chunk] = _pair_areas(a[ii], b[jj], np.zeros(len(ii), bool), True)[1]
    return out.reshape(len(a), len(b))


def pair_iou_bev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotated BEV IoU of aligned pairs ``a[k]``, ``b[k]`` ``(P, 7)`` -> ``(P,)`` (element ``k`` of
    ``iou_bev(a, b)[k, k]``, the same arithmetic)."""
    a, b = np.asarray(a, np.float64).reshape(-1, 7), np.asarray(b, np.float64).reshape(-1, 7)
    if len(a) == 0:
        return np.zeros(0)
    return pair_overlap("iou_bev", a, b, ~_bev_separated_pairs(a, b))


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


def _giou_matrix(kind: str, boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    a, b = as_boxes(boxes_a, "boxes_a"), as_boxes(boxes_b, "boxes_b")
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    i, j = np.divmod(np.arange(len(a) * len(b)), len(b))
    may = np.zeros((len(a), len(b)), bool)
    ci, cj = _candidates(a, b)
    may[ci, cj] = True
    return pair_overlap(kind, a[i], b[j], may.ravel()).reshape(len(a), len(b))


def giou_3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """3D generalised IoU of every pair, ``(N, M)`` in [-1, 1] (AB3DMOT's association metric): the enclosing
    volume is the BEV convex hull of both boxes' corners times the joint z extent."""
    return _giou_matrix("giou_3d", boxes_a, boxes_b)


def giou_bev(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """BEV generalised IoU of every pair, ``(N, M)`` in [-1, 1] (enclosing area: the convex hull)."""
    return _giou_matrix("giou_bev", boxes_a, boxes_b)
