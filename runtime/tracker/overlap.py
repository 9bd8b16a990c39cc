"""Exact rotated-box overlaps (IoU / GIoU, BEV and 3D) of candidate pairs, the tracker's small-problem kernel.

The tracker's overlaps are computed here rather than with :mod:`runtime.iou`: the same quantities (tests check
them against runtime.iou to 1e-9), but for the few candidate pairs of one sweep with fixed-shape array code, which
costs tens of microseconds where runtime.iou's general chunked clipping and hull scan cost 0.3-0.9 ms a call.
Boxes are ``(x, y, z, l, w, h, yaw)`` (:mod:`runtime.boxes`), metres and radians.
"""
from __future__ import annotations

import numpy as np

__all__ = ["pair_values"]


# m: points this close to a boundary count as on it, so no vertex is lost to rounding (pair-local coordinates round
# at ~1e-15 m); accepting them moves areas by ~1e-12 relative.
_TOL = 1e-12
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


def _clipped_edges(sub: np.ndarray, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each edge of rectangle ``sub[p]`` clipped to rectangle ``clip[p]`` (its two slabs, grown by ``_TOL``);
    rectangles as ``(P, 6)`` parameters (see :func:`_rect_params`).

    Returns the clipped pieces' end points ``(x, y, valid)``, each ``(P, 8)`` (edge k's entry and exit at columns k
    and k + 4). Over both directions (a's edges in b and b's edges in a) these are exactly the vertices of the
    intersection polygon: the corners of one rectangle inside the other and the crossings of their edges.
    Growing the slabs by ``_TOL`` means no vertex is lost to rounding (identical boxes, shared edges, a box and
    its copy turned by 90 deg with l and w swapped); points kept that way lie within ``_TOL`` of the polygon.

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


def pair_values(metric: str, dets: np.ndarray, trks: np.ndarray, i: np.ndarray, j: np.ndarray,
                 overlap: np.ndarray) -> np.ndarray:
    """Exact IoU / GIoU ``(P,)`` of the pairs ``(dets[i], trks[j])``; ``overlap (P,)`` marks the pairs whose BEV
    rectangles may intersect (the others have none)."""
    P = len(i)
    ab = np.concatenate([dets[i], trks[j]])  # (2P, 7): the pairs' detections, then their tracks
    a, b = ab[:P], ab[P:]
    r = _rect_params(ab)
    r[P:, :2] -= r[:P, :2]  # coordinates relative to the detection's centre keep the products small
    r[:P, :2] = 0.0
    ra, rb = r[:P], r[P:]
    giou = metric.startswith("giou")
    k = np.flatnonzero(overlap) if not overlap.all() else None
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
    if giou:
        hx, hy, hv = _hull_points(ra, rb)
        pad = np.zeros((P, 8))
        xs.append(np.concatenate([hx, pad], axis=1))
        ys.append(np.concatenate([hy, pad], axis=1))
        vs.append(np.concatenate([hv, pad.astype(bool)], axis=1))
    if len(xs) == 2:
        areas = _polygon_area(np.concatenate(xs), np.concatenate(ys), np.concatenate(vs))
    else:
        areas = _polygon_area(xs[0], ys[0], vs[0]) if xs else np.zeros(0)
    if k is None:
        inter = areas[:nk]
    else:
        inter = np.zeros(P)
        inter[k] = areas[:nk]
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    if metric.endswith("_3d"):
        ta, ba = a[:, 2] + a[:, 5] / 2, a[:, 2] - a[:, 5] / 2
        tb, bb = b[:, 2] + b[:, 5] / 2, b[:, 2] - b[:, 5] / 2
        inter = inter * np.maximum(np.minimum(ta, tb) - np.maximum(ba, bb), 0.0)
        vol_a, vol_b = area_a * a[:, 5], area_b * b[:, 5]
    else:
        vol_a, vol_b = area_a, area_b
    union = vol_a + vol_b - inter
    iou = inter / np.maximum(union, 1e-9)
    if not giou:
        return np.clip(iou, 0.0, 1.0)
    enclose = areas[nk:]
    if metric.endswith("_3d"):
        enclose = enclose * (np.maximum(ta, tb) - np.minimum(ba, bb))
    return np.clip(iou - (enclose - union) / np.maximum(enclose, 1e-9), -1.0, 1.0)
