"""LiDAR training augmentations for small data (numpy only), on ``(points, Boxes3D)`` pairs.

Frames and units: points ``(N, 4)`` float32 ``x, y, z, intensity`` and boxes ``(x, y, z, l, w, h, yaw)`` (z at
the centre, :mod:`runtime.boxes`) in the **LiDAR frame** (x forward, y left, z up; metres, radians). The
sensor is the origin; the floor is at ``z = -lidar_height`` (-0.50 m on the Jackal). Every random function takes
an explicit :class:`numpy.random.Generator`; none mutates its inputs; intensity (and any column after xyz) is
carried through unchanged. Ignore boxes are carried along by every step, are never turned positive, are never
moved and always count as obstacles for collision checks.

Steps, in the order :func:`augment` applies them (each gated by its probability in :class:`AugmentConfig`):

1. :func:`gt_sample` - paste pedestrians from a :class:`datasets.gt_database.GTDatabase`.
   A candidate is rejected when its BEV footprint overlaps any box of the scene (positive or ignore) or an
   already-pasted one, both footprints grown by ``margin / 2`` on every side (rotated BEV intersection area > 0, i.e.
   ``iou_bev > 0`` at ``margin = 0``; see :func:`boxes_collide`). Scene points inside a pasted box are removed, then
   the object's points are added. By default an object keeps its stored location (the standard, LiDAR-consistent
   choice: same range, same viewing angle, same point density). With ``random_position`` it is moved to a random free
   spot of the floor ring: a new azimuth about the sensor (and, with ``radius_range``, a new range), the object's
   points and yaw rotated by the azimuth change about the sensor's z axis so the side facing the sensor stays the
   side the LiDAR saw; **z is kept**, so the feet stay on the floor (all sources share the floor at
   ``z = -lidar_height``). A new range keeps the stored point density (no resampling). **Occlusion is not
   modelled**: scene points behind a pasted object (in its LiDAR shadow) are kept, and a pasted object behind a
   scene object keeps all its points.
2. :func:`object_noise` - every positive box and its points get a random rigid move (translation, yaw about
   the box centre); a move that makes the box overlap another box is retried, and after ``max_tries`` failures
   the box stays put.
3. :func:`flip_y` - mirror ``y -> -y``, ``yaw -> -yaw``.
4. :func:`rotate_z` - rotation about the sensor's z axis.
5. :func:`scale` - points and box centres and sizes scale about the sensor (yaw unchanged). The z axis scales
   too, as in SECOND / PointPillars, so the floor moves by ``lidar_height * (s - 1)`` (+-2.5 cm at +-5 %).
6. :func:`translate` - one offset for the whole scene.

:func:`filter_range` then crops to the point-cloud range (it is an argument, not part of the config: it is the
detector's). ``num_points`` of every box is recounted at the end of :func:`augment`.

All numeric defaults live in :class:`AugmentConfig` and nowhere else; the step functions take their parameters
as required keyword arguments.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Sequence

import numpy as np

from datasets.augment_config import AugmentConfig  # re-exported: its home is datasets.augment_config
from datasets.sample import Boxes3D
from runtime.boxes import as_boxes, limit_period, points_in_boxes, rotate_points_and_boxes_z
from runtime.iou import bev_intersection_area

if TYPE_CHECKING:  # only for annotations: gt_database imports augment_config, not this module
    from datasets.gt_database import GTDatabase

__all__ = [
    "AugmentConfig",
    "concat_boxes",
    "boxes_collide",
    "gt_sample",
    "object_noise",
    "flip_y",
    "rotate_z",
    "scale",
    "translate",
    "random_rotation",
    "random_scaling",
    "random_translation",
    "filter_range",
    "augment",
]

_REMOVE_EPS = 1e-4  # m: scene points this close outside a pasted box are removed too (float32 rounding)


def _points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points: expected shape (N, >=3), got {pts.shape}")
    return pts


def _with_boxes(boxes: Boxes3D, arr: np.ndarray) -> Boxes3D:
    """A copy of ``boxes`` (every column copied) with the box array replaced by ``arr`` ``(N, 7)``."""
    out = boxes.select(np.arange(len(boxes)))  # fancy indexing copies every column
    return replace(out, boxes=as_boxes(arr))


def concat_boxes(a: Boxes3D, b: Boxes3D) -> Boxes3D:
    """``a`` then ``b`` in one :class:`Boxes3D` (every column concatenated)."""
    return Boxes3D(**{k: np.concatenate([getattr(a, k), getattr(b, k)]) for k in Boxes3D.__dataclass_fields__})


def boxes_collide(candidates: np.ndarray, obstacles: np.ndarray, margin: float) -> np.ndarray:
    """``(C,)`` bool: a candidate collides with an obstacle when their BEV footprints, **both** grown by
    ``margin / 2`` metres on every side (l and w + ``margin``), overlap (positive rotated intersection area).

    Growing both sides keeps the test symmetric (growing a rotated rectangle is not a Minkowski sum, so growing
    one side only would make "A collides with B" differ from "B collides with A"); for parallel edges it means
    a gap of at least ``margin``. ``margin = 0`` is the ``iou_bev > 0`` test: boxes that only touch along an
    edge do not collide."""
    cand = as_boxes(candidates, "candidates").copy()
    obs = as_boxes(obstacles, "obstacles")
    if len(cand) == 0 or len(obs) == 0:
        return np.zeros(len(cand), dtype=bool)
    obs = obs.copy()
    cand[:, 3:5] += margin
    obs[:, 3:5] += margin
    return (bev_intersection_area(cand, obs) > 0.0).any(axis=1)


#: Side (m) of the BEV buckets that :func:`_points_in_boxes` sorts the points into.
_BUCKET_M = 0.5
#: Most buckets :func:`_points_in_boxes` lays over the boxes' extent (larger extents get larger buckets).
_MAX_BUCKETS = 1 << 20


def _points_in_boxes(points: np.ndarray, boxes: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Same result as :func:`runtime.boxes.points_in_boxes` ``(N_points, N_boxes)``, but each box only tests the
    points in the BEV buckets its (slightly grown) axis-aligned bounding box covers: the points near any box are
    sorted into ``_BUCKET_M`` buckets once (one radix sort), so a box costs O(points near it), not O(N)
    (a 65k-point sweep with 25 boxes: ~1-2 ms; a full pass per box was ~10 ms, the dense ``(N, M, 3)`` test ~60 ms)."""
    pts = np.asarray(points)
    b = as_boxes(boxes)
    out = np.zeros((len(pts), len(b)), dtype=bool)
    if len(pts) == 0 or len(b) == 0:
        return out
    c, s = np.abs(np.cos(b[:, 6])), np.abs(np.sin(b[:, 6]))
    pad = margin + 1e-6  # conservative: the exact test below decides
    ex = c * b[:, 3] / 2 + s * b[:, 4] / 2 + pad * 2
    ey = s * b[:, 3] / 2 + c * b[:, 4] / 2 + pad * 2
    lo = np.array([(b[:, 0] - ex).min(), (b[:, 1] - ey).min()])
    hi = np.array([(b[:, 0] + ex).max(), (b[:, 1] + ey).max()])
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return points_in_boxes(pts, b, margin=margin)  # a non-finite box: the dense test's answer
    x, y = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64)
    near = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    if len(near) == 0:
        return out
    cell = max(_BUCKET_M, float(np.sqrt((hi - lo + _BUCKET_M).prod() / _MAX_BUCKETS)))
    nx, ny = (int((hi[k] - lo[k]) // cell) + 1 for k in range(2))
    ix = np.minimum(((x[near] - lo[0]) // cell).astype(np.int64), nx - 1)
    iy = np.minimum(((y[near] - lo[1]) // cell).astype(np.int64), ny - 1)
    ids = iy * nx + ix
    order = np.argsort(ids.astype(np.uint16) if nx * ny <= 1 << 16 else ids, kind="stable")  # 16 bit: radix
    by_bucket = near[order]
    starts = np.concatenate([[0], np.cumsum(np.bincount(ids, minlength=nx * ny))])
    bx0 = np.clip((b[:, 0] - ex - lo[0]) // cell, 0, nx - 1).astype(np.int64)
    bx1 = np.clip((b[:, 0] + ex - lo[0]) // cell, 0, nx - 1).astype(np.int64)
    by0 = np.clip((b[:, 1] - ey - lo[1]) // cell, 0, ny - 1).astype(np.int64)
    by1 = np.clip((b[:, 1] + ey - lo[1]) // cell, 0, ny - 1).astype(np.int64)
    for j in range(len(b)):
        rows = range(by0[j] * nx, by1[j] * nx + 1, nx)  # a bucket row's x range is one contiguous slice
        cand = np.concatenate([by_bucket[starts[r + bx0[j]]:starts[r + bx1[j] + 1]] for r in rows])
        if len(cand):
            out[cand, j] = points_in_boxes(pts[cand], b[j][None], margin=margin)[:, 0]
    return out


def _rotate_xy(xyz: np.ndarray, angle: float) -> np.ndarray:
    """Rotate ``(N, 3)`` float64 vectors about +z by ``angle`` radians."""
    c, s = math.cos(angle), math.sin(angle)
    out = xyz.copy()
    out[:, 0] = c * xyz[:, 0] - s * xyz[:, 1]
    out[:, 1] = s * xyz[:, 0] + c * xyz[:, 1]
    return out


# ------------------------------------------------------------------------------------------- GT sampling
def gt_sample(points: np.ndarray, boxes: Boxes3D, database: "GTDatabase", rng: np.random.Generator, *, num: int,
              margin: float, random_position: bool, radius_range: tuple[float, float] | None,
              max_tries: int) -> tuple[np.ndarray, Boxes3D]:
    """Paste up to ``num`` distinct database objects into the scene without collisions.

    Args:
        points: ``(N, C>=3)`` scene points, LiDAR frame (m).
        boxes: scene boxes; positives and ignore boxes are all obstacles.
        database: objects with points relative to their box centre.
        rng: drawn from in a fixed pattern (the candidate set, then ``max_tries`` positions per candidate when
            ``random_position``), whatever is accepted.
        num: candidates drawn without replacement (at most ``len(database)``).
        margin: clearance (m) required between a pasted box and any other (:func:`boxes_collide`).
        random_position: move objects to a random azimuth (and range) instead of their stored location.
        radius_range: ``(r_min, r_max)`` m of the ring for ``random_position``; ``None`` keeps the range.
        max_tries: positions tried per candidate with ``random_position``.
    Returns:
        ``(points, boxes)``: scene points outside every pasted box (grown by 0.1 mm against float32 rounding),
        then the pasted objects' points in paste order; the scene boxes unchanged, then the pasted boxes
        (positive, ``track_ids`` -1, ``num_points`` their point count, truncation / occlusion unknown).
    """
    pts = _points(points)
    if num <= 0 or database is None or len(database) == 0:
        return pts.copy(), _with_boxes(boxes, boxes.boxes)
    cand = rng.choice(len(database), size=min(int(num), len(database)), replace=False)
    obstacles = boxes.boxes.copy()
    placed_boxes: list[np.ndarray] = []
    placed_pts: list[np.ndarray] = []
    placed_idx: list[int] = []
    for i in cand:
        box0 = database.boxes[i]
        if random_position:
            tries = max(int(max_tries), 1)
            phi = rng.uniform(-math.pi, math.pi, tries)
            r0 = math.hypot(box0[0], box0[1])
            r = np.full(tries, r0) if radius_range is None else rng.uniform(radius_range[0], radius_range[1], tries)
            dphi = phi - math.atan2(box0[1], box0[0])
            options = np.tile(box0, (tries, 1))
            options[:, 0], options[:, 1] = r * np.cos(phi), r * np.sin(phi)
            options[:, 6] = limit_period(box0[6] + dphi)
        else:
            dphi = np.zeros(1)
            options = box0[None].copy()
        free = np.flatnonzero(~boxes_collide(options, obstacles, margin))
        if len(free) == 0:
            continue
        t = int(free[0])
        box = options[t]
        rel = database.relative_points(i)
        obj = np.zeros((len(rel), pts.shape[1]), dtype=pts.dtype)
        obj[:, :3] = (_rotate_xy(rel[:, :3].astype(np.float64), float(dphi[t])) + box[:3]).astype(pts.dtype)
        ncol = min(pts.shape[1], rel.shape[1])
        obj[:, 3:ncol] = rel[:, 3:ncol]
        obstacles = np.vstack([obstacles, box])
        placed_boxes.append(box)
        placed_pts.append(obj)
        placed_idx.append(int(i))
    if not placed_boxes:
        return pts.copy(), _with_boxes(boxes, boxes.boxes)
    new_boxes = np.stack(placed_boxes)
    keep = ~_points_in_boxes(pts, new_boxes, margin=_REMOVE_EPS).any(axis=1)
    out_pts = np.concatenate([pts[keep], *placed_pts])
    idx = np.asarray(placed_idx)
    pasted = Boxes3D.create(boxes=new_boxes, classes=database.classes[idx].astype(object),
                            num_points=[len(p) for p in placed_pts])
    return out_pts, concat_boxes(_with_boxes(boxes, boxes.boxes), pasted)


# ----------------------------------------------------------------------------------------- object noise
def object_noise(points: np.ndarray, boxes: Boxes3D, rng: np.random.Generator, *,
                 translation_std: Sequence[float], rotation_range: tuple[float, float], max_tries: int,
                 margin: float) -> tuple[np.ndarray, Boxes3D]:
    """Move every positive box and its points by a random rigid motion, avoiding collisions.

    Each positive box (in order) draws ``max_tries`` candidate moves at once: a translation
    ``N(0, translation_std)`` (m, LiDAR axes) and a yaw ``U(rotation_range)`` (rad) about the box centre. The
    first candidate that collides (:func:`boxes_collide` with ``margin`` m) with no other box (positive or ignore, at
    its current, possibly already moved, place) is applied to the box and to the points that were inside it
    when the step started (a point inside several boxes belongs to the first); with none the box stays put.
    Ignore boxes never move. The random draws do not depend on what is accepted.

    Returns:
        ``(points, boxes)`` with the same rows in the same order.
    """
    pts = _points(points)
    b = boxes.boxes.copy()
    out = pts.copy()
    movable = np.flatnonzero(~boxes.ignore)
    if len(movable) == 0:
        return out, _with_boxes(boxes, b)
    inside = _points_in_boxes(pts, b)
    owner = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
    # The owned points grouped by box (one stable sort): a box's points are one slice, not an (N,) test per box.
    owned = np.flatnonzero(owner >= 0)
    grouped = owned[np.argsort(owner[owned], kind="stable")]
    starts = np.concatenate([[0], np.cumsum(np.bincount(owner[owned], minlength=len(b)))])
    xyz = pts[grouped, :3].astype(np.float64)
    std = np.asarray(translation_std, dtype=np.float64).reshape(3)
    tries = max(int(max_tries), 1)
    for i in movable:
        dt = rng.normal(0.0, 1.0, (tries, 3)) * std
        dyaw = rng.uniform(rotation_range[0], rotation_range[1], tries)
        options = np.tile(b[i], (tries, 1))
        options[:, :3] += dt
        options[:, 6] = limit_period(options[:, 6] + dyaw)
        free = np.flatnonzero(~boxes_collide(options, np.delete(b, i, axis=0), margin))
        if len(free) == 0:
            continue
        t = int(free[0])
        sel = slice(starts[i], starts[i + 1])
        xyz[sel] = _rotate_xy(xyz[sel] - b[i, :3], float(dyaw[t])) + b[i, :3] + dt[t]
        b[i] = options[t]
    out[grouped, :3] = xyz.astype(out.dtype)
    return out, _with_boxes(boxes, b)


# --------------------------------------------------------------------------------------- global transforms
def flip_y(points: np.ndarray, boxes: Boxes3D) -> tuple[np.ndarray, Boxes3D]:
    """Mirror across the LiDAR x-z plane: ``y -> -y`` for points and box centres, ``yaw -> -yaw``."""
    out = _points(points).copy()
    out[:, 1] = -out[:, 1]
    b = boxes.boxes.copy()
    b[:, 1] = -b[:, 1]
    b[:, 6] = limit_period(-b[:, 6])
    return out, _with_boxes(boxes, b)


def rotate_z(points: np.ndarray, boxes: Boxes3D, angle: float) -> tuple[np.ndarray, Boxes3D]:
    """Rotate the scene about the sensor's z axis by ``angle`` radians (counter-clockwise from above)."""
    pts = _points(points)
    out, b = rotate_points_and_boxes_z(pts, boxes.boxes, float(angle))
    return out.astype(pts.dtype, copy=False), _with_boxes(boxes, b)


def scale(points: np.ndarray, boxes: Boxes3D, factor: float) -> tuple[np.ndarray, Boxes3D]:
    """Scale about the sensor by ``factor`` (> 0): point xyz, box centres and sizes; yaw unchanged."""
    pts = _points(points)
    out = pts.copy()
    out[:, :3] = (pts[:, :3].astype(np.float64) * factor).astype(pts.dtype)
    b = boxes.boxes.copy()
    b[:, :6] *= factor
    return out, _with_boxes(boxes, b)


def translate(points: np.ndarray, boxes: Boxes3D, offset: Sequence[float]) -> tuple[np.ndarray, Boxes3D]:
    """Shift points and box centres by ``offset`` ``(dx, dy, dz)`` metres (LiDAR axes)."""
    pts = _points(points)
    d = np.asarray(offset, dtype=np.float64).reshape(3)
    out = pts.copy()
    out[:, :3] = (pts[:, :3].astype(np.float64) + d).astype(pts.dtype)
    b = boxes.boxes.copy()
    b[:, :3] += d
    return out, _with_boxes(boxes, b)


def random_rotation(points: np.ndarray, boxes: Boxes3D, rng: np.random.Generator, *,
                    angle_range: tuple[float, float]) -> tuple[np.ndarray, Boxes3D]:
    """:func:`rotate_z` by an angle ``U(angle_range)`` radians."""
    return rotate_z(points, boxes, rng.uniform(angle_range[0], angle_range[1]))


def random_scaling(points: np.ndarray, boxes: Boxes3D, rng: np.random.Generator, *,
                   scale_range: tuple[float, float]) -> tuple[np.ndarray, Boxes3D]:
    """:func:`scale` by a factor ``U(scale_range)``."""
    return scale(points, boxes, rng.uniform(scale_range[0], scale_range[1]))


def random_translation(points: np.ndarray, boxes: Boxes3D, rng: np.random.Generator, *,
                       std: Sequence[float]) -> tuple[np.ndarray, Boxes3D]:
    """:func:`translate` by ``N(0, std)`` metres per axis."""
    return translate(points, boxes, rng.normal(0.0, 1.0, 3) * np.asarray(std, dtype=np.float64).reshape(3))


# ---------------------------------------------------------------------------------------------- range crop
def filter_range(points: np.ndarray, boxes: Boxes3D, point_cloud_range: Sequence[float], *,
                 keep_ignore: bool = True) -> tuple[np.ndarray, Boxes3D]:
    """Crop to ``point_cloud_range`` ``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres, LiDAR frame.

    Points are kept when ``min <= p < max`` on every axis (the voxeliser's half-open cells); positive boxes when
    their centre is. Ignore boxes are kept wherever they are unless ``keep_ignore`` is False (one whose centre
    left the range may still cover anchors inside it, and an ignore box outside costs nothing).
    """
    pcr = np.asarray(point_cloud_range, dtype=np.float64).reshape(6)
    lo, hi = pcr[:3], pcr[3:]
    pts = _points(points)
    xyz = pts[:, :3]
    keep_pts = np.all((xyz >= lo) & (xyz < hi), axis=1)
    c = boxes.boxes[:, :3]
    keep_box = np.all((c >= lo) & (c < hi), axis=1)
    if keep_ignore:
        keep_box |= boxes.ignore
    return pts[keep_pts].copy(), boxes.select(keep_box)


# ------------------------------------------------------------------------------------------------ pipeline
def augment(points: np.ndarray, boxes: Boxes3D, cfg: AugmentConfig, rng: np.random.Generator,
            database: "GTDatabase | None" = None,
            point_cloud_range: Sequence[float] | None = None) -> tuple[np.ndarray, Boxes3D]:
    """The training pipeline: GT sampling, per-object noise, y-flip, rotation, scaling, translation.

    Each step runs with its probability in ``cfg`` (one ``rng.random()`` gate per step, always drawn, so the
    stream does not depend on the probabilities' outcomes); GT sampling needs ``database``. With
    ``point_cloud_range`` the result is cropped by :func:`filter_range`. ``num_points`` is recounted in the
    final cloud. The same ``rng`` state gives the same output.

    Args:
        points: ``(N, 4)`` float32 LiDAR-frame points (m).
        boxes: labels (ignore boxes included).
    Returns:
        ``(points, boxes)``, new arrays (the inputs are not modified).
    """
    pts = _points(points)
    out_b = _with_boxes(boxes, boxes.boxes)
    gates = rng.random(6)
    if database is not None and gates[0] < cfg.gt_sample_prob:
        num = cfg.gt_sample_num
        if cfg.gt_sample_fill:
            num = max(0, num - int((~out_b.ignore).sum()))
        pts, out_b = gt_sample(pts, out_b, database, rng, num=num, margin=cfg.gt_sample_margin,
                               random_position=cfg.gt_sample_random_position,
                               radius_range=cfg.gt_sample_radius_range, max_tries=cfg.gt_sample_max_tries)
    if gates[1] < cfg.obj_noise_prob:
        pts, out_b = object_noise(pts, out_b, rng, translation_std=cfg.obj_noise_translation_std,
                                  rotation_range=cfg.obj_noise_rotation_range, max_tries=cfg.obj_noise_max_tries,
                                  margin=cfg.obj_noise_margin)
    if gates[2] < cfg.flip_prob:
        pts, out_b = flip_y(pts, out_b)
    if gates[3] < cfg.rotation_prob:
        pts, out_b = random_rotation(pts, out_b, rng, angle_range=cfg.rotation_range)
    if gates[4] < cfg.scaling_prob:
        pts, out_b = random_scaling(pts, out_b, rng, scale_range=cfg.scaling_range)
    if gates[5] < cfg.translation_prob:
        pts, out_b = random_translation(pts, out_b, rng, std=cfg.translation_std)
    if point_cloud_range is not None:
        pts, out_b = filter_range(pts, out_b, point_cloud_range)
    out_b.num_points = _points_in_boxes(pts, out_b.boxes).sum(axis=0).astype(np.int64)
    return pts, out_b
