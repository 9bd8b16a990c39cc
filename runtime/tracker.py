"""AB3DMOT 3D multi-object tracker (Weng et al., IROS 2020), vectorised, numpy/scipy only.

One :meth:`Tracker.step` per sweep, as in AB3DMOT: **predict** every track with the constant-velocity Kalman
filter (:mod:`runtime.kalman`) over the real time since the previous step, **associate** detections with the
predicted boxes (3D/BEV IoU, 3D/BEV GIoU or negative centre distance as similarity; Hungarian or greedy
matching; matches below the threshold rejected), **update** the matched tracks (after the orientation
correction), give **birth** to a tentative track for every unmatched detection, report the confirmed tracks and
let the tracks that missed ``n_term`` consecutive steps **die**.

Frames and units: boxes are ``(x, y, z, l, w, h, yaw)`` in the frame the detections come in (LiDAR frame of
:mod:`runtime.boxes`, or a world frame when the caller compensates ego-motion), metres and radians; timestamps
in seconds; velocities in m/s in the same frame.

Reporting follows AB3DMOT's ``min_hits`` / ``max_age`` logic: a track is reported while
``time_since_update < n_term`` and ``hits >= n_init`` (``hits`` counts matched steps, the birth detection
included), or at any hit count during the first ``n_init`` steps of the tracker. A reported track that was not
matched in this step carries its predicted box (AB3DMOT does the same). The reported ``confidence`` is the score
of the last detection matched to the track (AB3DMOT carries the detection's info the same way).

Per-class tracking: ``Tracker`` takes one :class:`TrackerParams` for every class or a mapping
``class -> TrackerParams`` (key :data:`ANY_CLASS` for classes not listed); each class is tracked on its own, ids
are unique over all classes.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from .boxes import as_boxes
from .kalman import NOISE_PRESETS, BatchedKalman, KalmanNoise, wrap_angle

__all__ = [
    "ANY_CLASS",
    "METRICS",
    "MATCHERS",
    "MODES",
    "ORIENTATION_FLIPS",
    "TRACK_DTYPE",
    "TrackerParams",
    "params_from_config",
    "similarity",
    "match",
    "Tracker",
]

log = logging.getLogger(__name__)

#: Key of a per-class mapping that applies to every class not listed (and to detections given without class).
ANY_CLASS = "*"
METRICS = ("iou_2d", "iou_3d", "giou_2d", "giou_3d", "dist_2d", "dist_3d")
MATCHERS = ("hungarian", "greedy")
MODES = ("2d", "3d")
ORIENTATION_FLIPS = ("detection", "track")

#: One reported track. ``box`` (x, y, z, l, w, h, yaw) in m / rad, ``velocity`` (vx, vy, vz) in m/s (vz = 0 in
#: 2D mode), ``confidence`` the score of the last matched detection, ``hits`` matched steps (birth included),
#: ``age`` steps since birth (0 in the birth step), ``time_since_update`` steps since the last match (0: matched
#: in this step).
TRACK_DTYPE = np.dtype([
    ("id", np.int64),
    ("class_name", "U32"),
    ("box", np.float64, (7,)),
    ("velocity", np.float64, (3,)),
    ("confidence", np.float64),
    ("hits", np.int64),
    ("age", np.int64),
    ("time_since_update", np.int64),
])

# Measurement (x, y, z, yaw, l, w, h) from a box (x, y, z, l, w, h, yaw), and the 2D measurement (x, y, yaw, l, w).
_MEAS_3D = np.array([0, 1, 2, 6, 3, 4, 5])
_MEAS_2D = np.array([0, 1, 6, 3, 4])
# Box (x, y, z, l, w, h, yaw) from the 3D state (x, y, z, yaw, l, w, h, ...).
_BOX_FROM_3D = np.array([0, 1, 2, 4, 5, 6, 3])


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of one tracked class; the fields are those of ``configs.schema.TrackerConfig``.

    There are no defaults here: the schema is their one home. Build from a config dict with
    :meth:`from_dict` (or :func:`params_from_config` for the per-class form), or use a published preset:
    :meth:`thesis` or :meth:`ab3dmot_pedestrian`.

    Attributes:
        n_init: hits (matched steps, birth included) before a track is reported (AB3DMOT ``min_hits``).
        n_term: consecutive missed steps after which a track is deleted (AB3DMOT ``max_age``).
        iou_threshold: association gate: similarity >= this for IoU / GIoU metrics, centre distance <= this (m)
            for ``dist_*``.
        metric: ``iou_3d`` | ``iou_2d`` (BEV) | ``giou_3d`` | ``giou_2d`` (BEV) | ``dist_3d`` | ``dist_2d`` (BEV
            centre distance); its suffix matches ``mode``.
        matcher: ``hungarian`` (optimal assignment on the whole similarity matrix, then gated, as AB3DMOT) |
            ``greedy`` (pairs in descending similarity, ties by (detection, track) index).
        mode: ``3d`` (10-state filter) | ``2d`` (ground plane: 7-state filter, z and h running means).
        kalman: a :data:`runtime.kalman.NOISE_PRESETS` name.
        orientation_flip: ``detection`` | ``track``: which yaw turns by pi when a matched detection is more than
            90 deg off the prediction.
        dt_nominal: frame period (s) of the per-frame Kalman noise.
    """

    n_init: int
    n_term: int
    iou_threshold: float
    metric: str
    matcher: str
    mode: str
    kalman: str
    orientation_flip: str
    dt_nominal: float

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"TrackerParams.{name}={getattr(self, name)!r}: {why}")

        for name in ("n_init", "n_term"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise bad(name, "expected an integer >= 1")
        for name, choices in (("metric", METRICS), ("matcher", MATCHERS), ("mode", MODES),
                              ("orientation_flip", ORIENTATION_FLIPS), ("kalman", tuple(NOISE_PRESETS))):
            if getattr(self, name) not in choices:
                raise bad(name, f"expected one of {list(choices)}")
        if self.metric[-2:] != self.mode:
            raise bad("metric", f"does not match mode={self.mode!r}")
        if not (isinstance(self.dt_nominal, (int, float)) and self.dt_nominal > 0):
            raise bad("dt_nominal", "expected seconds > 0")
        thr = self.iou_threshold
        if not isinstance(thr, (int, float)) or not math.isfinite(thr):
            raise bad("iou_threshold", "expected a finite number")
        lo = -1.0 if self.metric.startswith("giou") else 0.0
        if self.metric.startswith("dist") and thr <= 0:
            raise bad("iou_threshold", "a distance gate must be > 0 m")
        if not self.metric.startswith("dist") and not lo <= thr <= 1.0:
            raise bad("iou_threshold", f"expected a value in [{lo:g}, 1]")

    # ------------------------------------------------------------------------------------------- dict form
    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (the keys of ``runtime.tracker`` without ``per_class``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TrackerParams":
        """Build from a dict with exactly the fields (e.g. :meth:`to_dict`, or a ``runtime.tracker`` dict without
        ``per_class``); an unknown or missing key raises ``ValueError`` naming it."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            hint = " (use params_from_config for a config with per_class)" if "per_class" in unknown else ""
            raise ValueError(f"TrackerParams: unknown key(s) {unknown}{hint}")
        missing = [n for n in names if n not in d]
        if missing:
            raise ValueError(f"TrackerParams: missing key(s) {missing}")
        return cls(**{n: d[n] for n in names})

    def replace(self, **changes: Any) -> "TrackerParams":
        """A copy with ``changes`` applied (checked again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------------------------------ presets
    @classmethod
    def thesis(cls, **changes: Any) -> "TrackerParams":
        """The thesis setting (section 5.5): Hungarian on 3D IoU >= 0.25, ``n_init`` 3, ``n_term`` 3 (the thesis
        also reports 5 and 7: ``thesis(n_term=5)``), AB3DMOT's noise, 10 Hz. Equal to the schema defaults."""
        return cls(n_init=3, n_term=3, iou_threshold=0.25, metric="iou_3d", matcher="hungarian", mode="3d",
                   kalman="ab3dmot", orientation_flip="detection", dt_nominal=0.1).replace(**changes)

    @classmethod
    def ab3dmot_pedestrian(cls, **changes: Any) -> "TrackerParams":
        """AB3DMOT's own current KITTI pedestrian setting (PointRCNN detections): greedy on 3D GIoU >= -0.4,
        ``min_hits`` 1, ``max_age`` 4, AB3DMOT's noise, AB3DMOT's orientation correction (the track's yaw
        turns), 10 Hz."""
        return cls(n_init=1, n_term=4, iou_threshold=-0.4, metric="giou_3d", matcher="greedy", mode="3d",
                   kalman="ab3dmot", orientation_flip="track", dt_nominal=0.1).replace(**changes)


def params_from_config(cfg: Mapping[str, Any]) -> dict[str, TrackerParams]:
    """``runtime.tracker`` as a dict (fields of ``TrackerConfig``, ``per_class`` optional) -> per-class params.

    Returns ``{ANY_CLASS: base, <class>: base with that class's non-None overrides, ...}``.
    """
    cfg = dict(cfg)
    per_class = cfg.pop("per_class", None) or {}
    base = TrackerParams.from_dict(cfg)
    out = {ANY_CLASS: base}
    for name, over in per_class.items():
        over = over if isinstance(over, Mapping) else dataclasses.asdict(over)
        out[str(name)] = base.replace(**{k: v for k, v in over.items() if v is not None})
    return out


# --------------------------------------------------------------------------------------------- association
# The tracker's overlaps are computed here rather than with runtime.iou: the same quantities (tests check them
# against runtime.iou to 1e-9), but for the few candidate pairs of one sweep with fixed-shape array code, which
# costs tens of microseconds where runtime.iou's general chunked clipping and hull scan cost 0.3-0.9 ms a call.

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
    with np.errstate(divide="ignore", invalid="ignore"):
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


def _pair_values(metric: str, dets: np.ndarray, trks: np.ndarray, i: np.ndarray, j: np.ndarray,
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
    if N == 0 or T == 0:
        return np.zeros((N, T))
    ra = 0.5 * np.hypot(dets[:, 3], dets[:, 4])
    rb = 0.5 * np.hypot(trks[:, 3], trks[:, 4])
    dx = dets[:, None, 0] - trks[None, :, 0]
    dy = dets[:, None, 1] - trks[None, :, 1]
    dist2 = dx * dx + dy * dy
    overlap = dist2 <= (ra[:, None] + rb[None, :]) ** 2 * (1 + 1e-9) + 1e-12  # bounding circles meet
    is_3d = metric.endswith("_3d")
    if metric.startswith("iou"):
        out = np.zeros((N, T))
        if is_3d:  # vertically disjoint pairs have no intersection either
            top = np.minimum(dets[:, None, 2] + dets[:, None, 5] / 2, trks[None, :, 2] + trks[None, :, 5] / 2)
            bot = np.maximum(dets[:, None, 2] - dets[:, None, 5] / 2, trks[None, :, 2] - trks[None, :, 5] / 2)
            overlap &= top > bot
        i, j = np.nonzero(overlap)
        if len(i):
            out[i, j] = _pair_values(metric, dets, trks, i, j, np.ones(len(i), bool))
        return out
    compute = np.ones((N, T), bool)
    if gate is not None:
        # Disjoint rectangles: GIoU = U / C - 1 with U = |A| + |B| and C >= enclosing-area lower bound x height:
        # the hull holds both rectangles and the hull of their inscribed discs (trapezoid + two half discs).
        sa, sb = dets[:, 3] * dets[:, 4], trks[:, 3] * trks[:, 4]
        ia = 0.5 * np.minimum(dets[:, 3], dets[:, 4])
        ib = 0.5 * np.minimum(trks[:, 3], trks[:, 4])
        hull_lb = np.maximum(sa[:, None] + sb[None, :],
                             np.sqrt(dist2) * (ia[:, None] + ib[None, :])
                             + 0.5 * np.pi * (ia[:, None] ** 2 + ib[None, :] ** 2))
        union = sa[:, None] + sb[None, :]
        if is_3d:
            ha, hb = dets[:, 5], trks[:, 5]
            union = sa[:, None] * ha[:, None] + sb[None, :] * hb[None, :]
            height = (np.maximum(dets[:, None, 2] + ha[:, None] / 2, trks[None, :, 2] + hb[None, :] / 2)
                      - np.minimum(dets[:, None, 2] - ha[:, None] / 2, trks[None, :, 2] - hb[None, :] / 2))
            hull_lb = hull_lb * height
        compute = overlap | (union / hull_lb - 1.0 >= gate - 1e-9)
    out = np.full((N, T), -np.inf)
    i, j = np.nonzero(compute)
    if len(i):
        out[i, j] = _pair_values(metric, dets, trks, i, j, overlap[i, j])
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
        return np.stack([r[ok], c[ok]], axis=1).astype(np.int64)
    if matcher == "greedy":
        flat = np.flatnonzero(sim.ravel() >= threshold)
        if len(flat) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        flat = flat[np.argsort(-sim.ravel()[flat], kind="stable")]
        rows, cols = np.divmod(flat, t)
        if len(flat) == 1 or (len(np.unique(rows)) == len(rows) and len(np.unique(cols)) == len(cols)):
            return np.stack([rows, cols], axis=1).astype(np.int64)  # no conflicts: every candidate is a match
        used_r, used_c, out = set(), set(), []
        for r, c in zip(rows.tolist(), cols.tolist()):
            if r not in used_r and c not in used_c:
                used_r.add(r)
                used_c.add(c)
                out.append((r, c))
        return np.array(out, dtype=np.int64).reshape(-1, 2)
    raise ValueError(f"unknown matcher {matcher!r}")


# ------------------------------------------------------------------------------------------ one class
class _ClassTracks:
    """The tracks of one class: a :class:`BatchedKalman` and per-track arrays aligned with its rows.

    ``meta (T, 4)`` int64 columns id, hits, age, time_since_update; ``extra (T, 3)`` float columns score of the
    last matched detection, running means of the matched detections' z and h (m, used in 2D mode).
    """

    ID, HITS, AGE, TSU = range(4)

    def __init__(self, params: TrackerParams, noise: KalmanNoise | None) -> None:
        self.p = params
        self.kf = BatchedKalman(params.mode, noise if noise is not None else params.kalman, params.dt_nominal)
        self.is_2d = params.mode == "2d"
        self.meas_idx = _MEAS_2D if self.is_2d else _MEAS_3D
        self.yaw = self.kf.yaw_index
        self.gate = params.iou_threshold if params.matcher == "greedy" and params.metric.startswith("giou") else None
        self.thr = -params.iou_threshold if params.metric.startswith("dist") else params.iou_threshold
        self.meta = np.zeros((0, 4), np.int64)
        self.extra = np.zeros((0, 3))

    def __len__(self) -> int:
        return len(self.meta)

    def boxes(self) -> np.ndarray:
        """Current boxes ``(T, 7)`` of the tracks (project convention)."""
        x = self.kf.x
        if not self.is_2d:
            return x[:, _BOX_FROM_3D]
        e = self.extra
        return np.column_stack([x[:, 0], x[:, 1], e[:, 1], x[:, 3], x[:, 4], e[:, 2], x[:, 2]])

    def velocities(self) -> np.ndarray:
        """``(T, 3)`` m/s."""
        x = self.kf.x
        if not self.is_2d:
            return x[:, 7:10]
        return np.column_stack([x[:, 5], x[:, 6], np.zeros(len(x))])

    def step(self, dets: np.ndarray, scores: np.ndarray, dt: float, next_id: int) -> int:
        """Predict, associate, update, birth (death and reporting are done by the caller); returns the next id."""
        p = self.p
        T, N = len(self.meta), len(dets)
        if T:
            self.kf.predict(dt)
            self.meta[:, 2:4] += 1  # age, time since update
        if N and T:
            matches = match(similarity(p.metric, dets, self.boxes(), self.gate), self.thr, p.matcher)
        else:
            matches = np.zeros((0, 2), dtype=np.int64)
        if len(matches):
            di, ti = matches[:, 0], matches[:, 1]
            md = dets[di]
            z = md[:, self.meas_idx]
            yaw_k = self.yaw
            pred = self.kf.x[ti, yaw_k]
            obs = wrap_angle(z[:, yaw_k])
            flip = np.abs(wrap_angle(obs - pred)) > np.pi / 2
            if flip.any():
                if p.orientation_flip == "detection":
                    obs = np.where(flip, obs + np.pi, obs)
                else:  # AB3DMOT: the track's predicted yaw turns by pi
                    pred = np.where(flip, wrap_angle(pred + np.pi), pred)
                    self.kf.x[ti, yaw_k] = pred
            z[:, yaw_k] = pred + wrap_angle(obs - pred)  # innovation within [-pi/2, pi/2]
            self.kf.update(ti, z)
            meta = self.meta
            meta[ti, 1] += 1
            meta[ti, 3] = 0
            self.extra[ti, 0] = scores[di]
            if self.is_2d:
                self.extra[ti, 1:3] += (md[:, [2, 5]] - self.extra[ti, 1:3]) / meta[ti, 1:2]
        if len(matches) < N:
            new = np.ones(N, bool)
            new[matches[:, 0]] = False
            nd = dets[new]
            n_new = len(nd)
            self.kf.initiate(nd[:, self.meas_idx])
            meta = np.zeros((n_new, 4), np.int64)
            meta[:, 0] = np.arange(next_id, next_id + n_new)
            meta[:, 1] = 1
            self.meta = np.concatenate([self.meta, meta]) if T else meta
            extra = np.column_stack([scores[new], nd[:, 2], nd[:, 5]])
            self.extra = np.concatenate([self.extra, extra]) if T else extra
            next_id += n_new
        return next_id

    def report_mask(self, frame_count: int) -> np.ndarray:
        """Tracks to report (AB3DMOT's rule)."""
        p = self.p
        ok = self.meta[:, 3] < p.n_term
        if frame_count > p.n_init:
            ok &= self.meta[:, 1] >= p.n_init
        return ok

    def remove_dead(self) -> None:
        """Delete the tracks that missed ``n_term`` consecutive steps."""
        alive = self.meta[:, 3] < self.p.n_term
        if alive.all():
            return
        self.kf.keep(alive)
        self.meta, self.extra = self.meta[alive], self.extra[alive]


# ---------------------------------------------------------------------------------------------- tracker
class Tracker:
    """AB3DMOT multi-object tracker over timestamped sweeps (see the module docstring).

    Args:
        params: one :class:`TrackerParams` for every class, or ``{class: TrackerParams}`` (``ANY_CLASS`` for the
            classes not listed; without it, detections of unlisted classes are dropped with a warning).
        noise: optional custom Kalman noise per class key (same keys as ``params``), overriding the preset
            named by ``params.kalman``.
        first_id: the first track id handed out.
    """

    def __init__(self, params: TrackerParams | Mapping[str, TrackerParams],
                 noise: Mapping[str, KalmanNoise] | None = None, first_id: int = 0) -> None:
        self.params: dict[str, TrackerParams] = (
            {ANY_CLASS: params} if isinstance(params, TrackerParams) else {str(k): v for k, v in params.items()})
        for k, v in self.params.items():
            if not isinstance(v, TrackerParams):
                raise TypeError(f"params[{k!r}]: expected TrackerParams, got {type(v).__name__}")
        self.noise = dict(noise or {})
        self.first_id = int(first_id)
        self.reset()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], **kwargs: Any) -> "Tracker":
        """From ``runtime.tracker`` as a dict (``dataclasses.asdict(TrackerConfig)``), ``per_class`` included."""
        return cls(params_from_config(cfg), **kwargs)

    def reset(self) -> None:
        """Forget every track and the time; ids restart at ``first_id``."""
        self._classes: dict[str, _ClassTracks] = {}
        self._next_id = self.first_id
        self.frame_count = 0
        self.last_timestamp: float | None = None
        self._last_output = np.zeros(0, TRACK_DTYPE)
        self._warned: set[str] = set()

    @property
    def num_tracks(self) -> int:
        """Live tracks (tentative and confirmed) over all classes."""
        return sum(len(c) for c in self._classes.values())

    def _params_for(self, name: str) -> TrackerParams | None:
        return self.params.get(name, self.params.get(ANY_CLASS))

    def step(self, boxes: np.ndarray, scores: np.ndarray, timestamp: float,
             classes: Sequence[str] | np.ndarray | None = None) -> np.ndarray:
        """Track one sweep.

        Args:
            boxes: ``(N, 7)`` detections ``(x, y, z, l, w, h, yaw)`` (m, rad) in the tracking frame.
            scores: ``(N,)`` detection confidences.
            timestamp: time of the sweep (s). Steps must come in time order: a timestamp before the previous one
                is ignored with a warning (tracks unchanged, the previous output is returned again); an equal one
                is a step with ``dt = 0`` (nothing predicted).
            classes: ``(N,)`` class names, or None (every detection is of class ``ANY_CLASS``).
        Returns:
            The reported tracks, a structured array of :data:`TRACK_DTYPE` sorted by id.
        """
        t = float(timestamp)
        if not math.isfinite(t):
            raise ValueError(f"timestamp={timestamp!r}: must be finite (seconds)")
        b = as_boxes(boxes)
        s = np.asarray(scores, dtype=np.float64).reshape(-1)
        if len(s) != len(b):
            raise ValueError(f"scores: expected {len(b)} values, got {len(s)}")
        cls_arr = None if classes is None else np.asarray(classes, dtype=str).reshape(-1)
        if cls_arr is not None and len(cls_arr) != len(b):
            raise ValueError(f"classes: expected {len(b)} values, got {len(cls_arr)}")
        if self.last_timestamp is not None and t < self.last_timestamp:
            log.warning("tracker: timestamp %.6f s is before the previous one (%.6f s): sweep ignored, tracks kept",
                        t, self.last_timestamp)
            return self._last_output.copy()
        dt = 0.0 if self.last_timestamp is None else t - self.last_timestamp
        self.last_timestamp = t
        self.frame_count += 1

        finite = np.isfinite(b).all(axis=1) & np.isfinite(s)
        if not finite.all():
            log.warning("tracker: %d detection(s) with non-finite values dropped", int((~finite).sum()))
            b, s = b[finite], s[finite]
            cls_arr = None if cls_arr is None else cls_arr[finite]

        # Group detections by class; every existing class group steps (predicts, ages) even without detections.
        groups: dict[str, np.ndarray | None] = {}  # class -> detection indices (None: all of them)
        if cls_arr is None:
            if len(b):
                groups[ANY_CLASS] = None
        elif len(b):
            names, inv = np.unique(cls_arr, return_inverse=True)
            for k, name in enumerate(names.tolist()):
                groups[name] = np.flatnonzero(inv == k)
        for name in list(groups):
            if name not in self._classes:
                params = self._params_for(name)
                if params is None:
                    if name not in self._warned:
                        log.warning("tracker: no parameters for class %r (and no %r entry): its detections are "
                                    "dropped", name, ANY_CLASS)
                        self._warned.add(name)
                    del groups[name]
                    continue
                self._classes[name] = _ClassTracks(params, self.noise.get(name, self.noise.get(ANY_CLASS)))

        outputs = []
        empty = np.zeros(0, dtype=np.int64)
        for name in sorted(self._classes):
            ct = self._classes[name]
            idx = groups.get(name, empty)
            cb, cs = (b, s) if idx is None else (b[idx], s[idx])
            self._next_id = ct.step(cb, cs, dt, self._next_id)
            mask = ct.report_mask(self.frame_count)
            if mask.any():
                outputs.append(self._records(name, ct, mask))
            ct.remove_dead()
        if not outputs:
            out = np.zeros(0, TRACK_DTYPE)
        else:
            out = outputs[0] if len(outputs) == 1 else np.concatenate(outputs)
            if len(outputs) > 1:
                out = out[np.argsort(out["id"], kind="stable")]
        self._last_output = out
        return out.copy() if len(out) else out

    @staticmethod
    def _records(name: str, ct: _ClassTracks, mask: np.ndarray) -> np.ndarray:
        meta = ct.meta[mask]
        rec = np.empty(len(meta), TRACK_DTYPE)
        rec["id"] = meta[:, 0]
        rec["class_name"] = name
        rec["box"] = ct.boxes()[mask]
        rec["velocity"] = ct.velocities()[mask]
        rec["confidence"] = ct.extra[mask, 0]
        rec["hits"] = meta[:, 1]
        rec["age"] = meta[:, 2]
        rec["time_since_update"] = meta[:, 3]
        return rec
