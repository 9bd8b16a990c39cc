"""2D person boxes + aligned depth images -> 3D boxes in the LiDAR frame (thesis section 5.2).

Inputs per camera: 2D person boxes ``(u, v, w, h)`` in pixels, ``(u, v)`` the **top-left corner** (as
:func:`runtime.yolo_post.postprocess` returns them), and the depth image aligned to the colour image
(``uint16`` millimetres, ``0`` = no measurement, same size as the colour image). Pixel ``(col i, row j)``
covers ``[i, i + 1) x [j, j + 1)``; its centre is ``(i + 0.5, j + 0.5)`` (the continuous convention of the
YOLO boxes and of :meth:`runtime.calib.CameraCalib.project_lidar`).

Depth estimator ``uv_hough`` (the thesis's method), per box:

1. Take the box's region of the depth image. Each valid pixel (``> 0`` and inside
   ``[depth_min, depth_max)``) gets a **distance** ``d``: with ``horizontal_depth`` the horizontal distance
   from the camera centre in the LiDAR frame's floor plane (``d = z * |(R [x', y', 1])_xy|`` with
   ``x' = (u - cx) / fx``, ``y' = (v - cy) / fy``, ``R`` the camera's rotation into the LiDAR frame); without
   it the raw z-depth ``z`` (thesis). The horizontal distance of a standing person is the same in every image
   row even though the D455s are tilted up (by 11 degrees: the z-depth of a person 1.8 m tall then changes
   by ~0.35 m, 7 bins, from feet to head, which smears the u-depth histogram).
2. **v-depth image** ``(box rows, bins)``: per image row, the histogram of ``d`` over ``bins`` equal bins of
   ``[depth_min, depth_max]``. **u-depth image** ``(bins, box columns)``: per image column. Each histogram is
   summed over a 3-bin window (so a surface whose depth noise straddles a bin edge stays one line) and
   normalised by the number of pixels of its row (v) / column (u), giving the fraction of that row / column
   within +-1 bin of each depth. In the v-depth image rows are image rows and columns are depth bins, so a
   person (one distance over many rows) is a **vertical** line; in the u-depth image columns are image
   columns and rows are depth bins, so the person is a **horizontal** line. The floor, whose distance grows
   row by row, is a slanted line in the v-depth image.
3. Boxes larger than 96 px in a direction are sampled with a stride (at most 96 rows and 96 columns enter the
   histograms; the line extents keep their metric meaning). Cells ``>= hist_threshold`` become the binary image
   of ``cv2.HoughLinesP`` (rho 1 px, theta 1 degree; minimum length ``min_line_frac`` and largest gap
   ``max_gap_frac`` of the box height (v) / width (u); votes: half the minimum length). The u-depth image is
   handed to OpenCV transposed, ``(columns, bins)``, so that both searches look for the same near-vertical
   lines; this changes nothing but the code path. OpenCV's probabilistic Hough transform seeds its own RNG on
   every call, so the result is deterministic.
4. Lines are kept when they span at least the minimum length, when their distance changes by at most
   ``max_line_slope`` metres per metre of extent (extent = pixels * d / f; rejects the floor and oblique walls)
   and when their **score** (histogram mass: the line's cells summed and divided by the box height (v) /
   width (u), i.e. the fraction of the box's pixels within +-1 bin of the line) is at least
   ``min_line_score``. The best line is on the **closest** surface that passes (the person is in front of the
   background inside its own box; the heaviest line would be the wall behind a loosely fitting box): among the
   kept lines within 3 bins (one smoothing window) of the closest one, the one with the largest score (ties:
   the closer, then the first found).
5. The line's depth is read at its **centre**: the median distance of the valid pixels within 1.5 bins of the
   line's bin at its midpoint, in the rows (v) / columns (u) within ``max(2, 10 %)`` of the line length of the
   midpoint, re-centred once on that median (sub-bin precision; the bin centre if that set is empty).
6. Both found and within ``depth_tolerance``: their mean; disagreeing: the **closer** one (the safe choice for
   collision avoidance); only one found: that one; none: the box is discarded.

Estimator ``naive`` (the previous robot, thesis 2.6.1): the median distance of the valid (``> 0``) pixels in a
``naive_window`` x ``naive_window`` window at the box centre pixel; none valid: discarded.

Lifting (both estimators): the person's centre is ``l_offset`` beyond the measured surface,
``d_c = d + l_offset`` (horizontally with ``horizontal_depth``, along the optical axis without); boxes with
``d_c > range_max`` are discarded. The centre lies on the ray through the 2D box centre ``(u_c, v_c)``:
``Z = d_c / k(u_c, v_c)`` (``k = 1`` for z-depth), ``X = (u_c - cx) Z / fx``, ``Y = (v_c - cy) Z / fy``
(thesis eqs. 5.3-5.4), moved into the LiDAR frame with ``T_lidar_from_cam``. Width ``w = box_w * Z / fx``
(eq. 5.5), height ``h_fix``, length ``l_fix``; yaw = the bearing of the centre seen from the camera, so the
box's length axis lies along the viewing ray and its width across it, as the image measures it.
Height of the box: by default (``floor_snap`` off, the thesis) its centre is at the back-projected point's
height; with ``floor_snap`` its bottom is put on the floor, ``z = -lidar_height + h_fix / 2``, keeping the
back-projected ``x, y``. Snapping is right whenever the 2D box is truncated (a near person whose feet or head
leave the tilted camera's view: the box centre row is then not the body centre) and for people standing on
the floor, which is every person the robot meets; it is off by default only to match the thesis. A snapped
centre no longer projects onto the 2D box centre: its row moves, and its column by a few pixels too,
because the tilted camera does not see vertical lines as image columns.

Boxes are first clipped to the image; boxes narrower or lower than 2 px after clipping, or non-finite, are
discarded. Per-box Python loops only; every per-pixel operation is vectorised.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from .boxes import BOX_DIM, limit_period
from .calib import CameraCalib, RigCalib
from .transforms import apply_se3
from .voxelize import _fields_from_dict, _to_jsonable

__all__ = [
    "METHODS",
    "STATUS_OK",
    "STATUS_MISSING_DEPTH",
    "STATUS_BAD_DEPTH",
    "DepthImageError",
    "ConversionParams",
    "ConversionResult",
    "convert_boxes",
    "convert_all_cameras",
    "estimate_depth_uv",
]

logger = logging.getLogger(__name__)

#: Depth estimators accepted by :func:`convert_boxes`.
METHODS = ("uv_hough", "naive")
#: Per-camera status values of :func:`convert_all_cameras`.
STATUS_OK = "ok"
STATUS_MISSING_DEPTH = "missing_depth"
STATUS_BAD_DEPTH = "bad_depth"

_MM_TO_M = 1e-3
_SMOOTH_BINS = 1        # histograms are summed over +-1 bin
_CENTRE_BINS = 1.5      # centre refinement: pixels within this many bins of the line's bin
_CENTRE_BAND = 0.1      # centre refinement: rows / columns within this fraction of the line length
_MIN_BOX_PX = 2
_MAX_EXTENT = 96    # at most this many rows / columns of a box are sampled (larger boxes are strided)


@dataclass(frozen=True)
class ConversionParams:
    """Parameters of the 2D-to-3D conversion (no defaults: their home is ``runtime.config.ConversionConfig``).

    Attributes:
        bins: number of depth-histogram bins over ``[depth_min, depth_max]`` (>= 1).
        depth_min, depth_max: histogram range (m), ``0 <= depth_min < depth_max``; pixels outside are ignored.
        l_offset: distance from the measured body surface to the person's centre (m).
        h_fix: height of every lifted box (m).
        l_fix: length of every lifted box, along the viewing ray (m).
        range_max: boxes whose estimated centre distance exceeds this are discarded (m).
        depth_tolerance: u- and v-depth estimates within this are averaged, else the closer is used (m).
        floor_snap: put the box bottom on the floor (needs the LiDAR height) instead of the back-projection.
        horizontal_depth: histogram the horizontal distance from the camera instead of the raw z-depth.
        hist_threshold: normalised histogram cells at or above this are Hough pixels (in [0, 1]).
        min_line_frac: minimum Hough line length, fraction of the box height (v-depth) / width (u-depth).
        max_gap_frac: largest gap bridged within a Hough line, same fraction.
        min_line_score: minimum line mass, fraction of the box's pixels on the line (in [0, 1]).
        max_line_slope: maximum distance change along a line per metre of its extent (m / m).
        naive_window: side of the ``naive`` estimator's median window (px, odd).
    """

    bins: int
    depth_min: float
    depth_max: float
    l_offset: float
    h_fix: float
    l_fix: float
    range_max: float
    depth_tolerance: float
    floor_snap: bool
    horizontal_depth: bool
    hist_threshold: float
    min_line_frac: float
    max_gap_frac: float
    min_line_score: float
    max_line_slope: float
    naive_window: int

    def __post_init__(self) -> None:
        for name in ("depth_min", "depth_max", "l_offset", "h_fix", "l_fix", "range_max", "depth_tolerance",
                     "hist_threshold", "min_line_frac", "max_gap_frac", "min_line_score", "max_line_slope"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"ConversionParams.{name} must be finite, got {value}")
            object.__setattr__(self, name, value)
        for name in ("bins", "naive_window"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("floor_snap", "horizontal_depth"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"ConversionParams.{name} must be a bool, got {value!r}")
            object.__setattr__(self, name, bool(value))
        if self.bins < 1:
            raise ValueError(f"ConversionParams.bins must be >= 1, got {self.bins}")
        if not 0.0 <= self.depth_min < self.depth_max:
            raise ValueError(f"ConversionParams: need 0 <= depth_min < depth_max, got {self.depth_min}, {self.depth_max}")
        for name in ("h_fix", "l_fix", "range_max", "min_line_frac", "max_line_slope"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ConversionParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("depth_tolerance", "max_gap_frac"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"ConversionParams.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("hist_threshold", "min_line_score"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"ConversionParams.{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.naive_window < 1 or self.naive_window % 2 == 0:
            raise ValueError(f"ConversionParams.naive_window must be odd and >= 1, got {self.naive_window}")

    @property
    def bin_width(self) -> float:
        """Width of one histogram bin (m)."""
        return (self.depth_max - self.depth_min) / self.bins

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict; inverse of :meth:`from_dict`."""
        return _to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ConversionParams":
        """Build from :meth:`to_dict` output (or ``dataclasses.asdict(ConversionConfig())``); missing or unknown
        keys raise ValueError."""
        return cls(**_fields_from_dict(cls, d))


@dataclass
class ConversionResult:
    """Camera boxes of all cameras lifted to 3D, in the LiDAR frame.

    Attributes:
        boxes: ``(K, 7)`` boxes ``(x, y, z, l, w, h, yaw)``, LiDAR frame, metres / radians.
        scores: ``(K,)`` the 2D detector's confidences.
        camera_index: ``(K,)`` index of the source camera in ``rig.cameras``.
        box_index: ``(K,)`` index of the source box in that camera's input.
        status: camera name -> :data:`STATUS_OK`, :data:`STATUS_MISSING_DEPTH` or :data:`STATUS_BAD_DEPTH`.
        messages: camera name -> why it was skipped (only skipped cameras).
    """

    boxes: np.ndarray
    scores: np.ndarray
    camera_index: np.ndarray
    box_index: np.ndarray
    status: dict[str, str] = field(default_factory=dict)
    messages: dict[str, str] = field(default_factory=dict)


class DepthImageError(ValueError):
    """A depth image does not fit its camera (not 2-D, wrong size, not uint16); the message names the camera."""


# --------------------------------------------------------------------------------------------- helpers


def _check_depth(depth_mm: Any, cam: CameraCalib) -> np.ndarray:
    """Return ``depth_mm`` as a ``(H, W)`` uint16 array or raise DepthImageError naming the camera and the sizes."""
    depth = np.asarray(depth_mm)
    if depth.ndim != 2:
        raise DepthImageError(f"camera {cam.name!r}: depth image must be 2-D (H, W), got shape {depth.shape}")
    if depth.shape != (cam.height, cam.width):
        raise DepthImageError(f"camera {cam.name!r}: depth image is {depth.shape[1]}x{depth.shape[0]} (WxH) but the "
                         f"calibration expects {cam.width}x{cam.height}; the depth must be aligned to the colour image")
    if depth.dtype != np.uint16:
        raise DepthImageError(f"camera {cam.name!r}: depth image must be uint16 millimetres, got dtype {depth.dtype}")
    return depth


def _ray_factor(cam: CameraCalib, us: np.ndarray, vs: np.ndarray, horizontal: bool) -> np.ndarray:
    """``k(u, v)`` with distance = z-depth * k, broadcast over ``us`` (..., W) and ``vs`` (H, ...) pixel coordinates.

    Horizontal mode: ``k = |(R [x', y', 1])_xy|``, the horizontal length of the ray with unit z-depth; else 1.
    """
    if not horizontal:
        return np.ones(np.broadcast_shapes(np.shape(us), np.shape(vs)))
    R = np.asarray(cam.T_lidar_from_cam, dtype=np.float64)[:3, :3]
    xp = (np.asarray(us, dtype=np.float64) - cam.cx) / cam.fx
    yp = (np.asarray(vs, dtype=np.float64) - cam.cy) / cam.fy
    gx = R[0, 0] * xp + R[0, 1] * yp + R[0, 2]
    gy = R[1, 0] * xp + R[1, 1] * yp + R[1, 2]
    return np.hypot(gx, gy)


def _best_line(hist: np.ndarray, dist: np.ndarray, bins_of: np.ndarray, valid: np.ndarray, focal: float,
               params: ConversionParams) -> float:
    """Best near-vertical Hough line of one ``(extent, bins)`` histogram image; its centre distance (m) or NaN.

    Args:
        hist: ``(n, bins)`` normalised, +-1-bin smoothed histogram, one row per sampled image row (v-depth) or
            column (u-depth, transposed).
        dist, bins_of, valid: the region's per-pixel distance (m), bin index and validity, extent axis first
            (the region for the v-depth image, its transpose for the u-depth image).
        focal: ``fy`` (v-depth) or ``fx`` (u-depth) in px, divided by the sampling step.
        params: the conversion parameters.
    """
    n = hist.shape[0]
    min_len = max(_MIN_BOX_PX, int(math.ceil(params.min_line_frac * n)))
    if min_len > n:
        return math.nan
    binary = np.where(hist >= max(params.hist_threshold, 1e-12), 255, 0).astype(np.uint8)
    gap = max(1, int(round(params.max_gap_frac * n)))
    votes = max(2, int(math.ceil(min_len / 2)))
    lines = cv2.HoughLinesP(binary, 1.0, np.pi / 180.0, votes, minLineLength=min_len, maxLineGap=gap)
    if lines is None or len(lines) == 0:  # OpenCV versions differ: None or an empty array
        return math.nan
    L = lines.reshape(-1, 4).astype(np.float64)  # x = depth bin, y = sampled row (v) / column (u)
    x1, y1, x2, y2 = L.T
    dx, dy = np.abs(x2 - x1), np.abs(y2 - y1)
    xm, ym = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    bw = params.bin_width
    d_mid = params.depth_min + (xm + 0.5) * bw
    slope = dx * bw / (np.maximum(dy, 1.0) * d_mid / focal)
    n_samp = int(max(dx.max(), dy.max())) + 1
    t = np.linspace(0.0, 1.0, n_samp)[None, :]
    xs = np.rint(x1[:, None] + t * (x2 - x1)[:, None]).astype(np.int64)
    ys = np.rint(y1[:, None] + t * (y2 - y1)[:, None]).astype(np.int64)
    mass = hist[ys, xs].mean(axis=1) * (np.maximum(dx, dy) + 1.0) / n
    ok = (dy + 1.0 >= min_len) & (slope <= params.max_line_slope) & (mass >= params.min_line_score)
    if not ok.any():
        return math.nan
    cand = np.nonzero(ok)[0]
    # The closest surface wins; the lines within one smoothing window (3 bins) of the closest line are that
    # surface, and the one with the most mass is its centre line (ties: closer, then first found).
    near = cand[xm[cand] <= xm[cand].min() + 2 * _SMOOTH_BINS + 1]
    best = near[np.lexsort((near, xm[near], -mass[near]))[0]]
    # Centre depth with sub-bin precision: median of the pixels near the line's midpoint within 1.5 bins of the
    # line's bin, re-centred once on that median.
    half = max(2, int(round(_CENTRE_BAND * (dy[best] + 1.0))))
    c = int(round(ym[best]))
    band = slice(max(0, c - half), c + half + 1)
    vb, bb, db = valid[band], bins_of[band], dist[band]
    centre_bin, value = xm[best], float(d_mid[best])
    for _ in range(2):
        sel = vb & (np.abs(bb - centre_bin) <= _CENTRE_BINS)
        if not sel.any():
            break
        value = float(np.median(db[sel]))
        centre_bin = (value - params.depth_min) / bw - 0.5
    return value


def estimate_depth_uv(dist: np.ndarray, valid: np.ndarray, focal_x: float, focal_y: float,
                      params: ConversionParams, step_x: int = 1, step_y: int = 1) -> tuple[float, float]:
    """u-depth and v-depth estimates (m, NaN when no line passes) of one box region.

    Args:
        dist: ``(h, w)`` per-pixel distance (m): horizontal distance or z-depth, see the module docstring.
        valid: ``(h, w)`` bool, pixels with a measurement inside ``[depth_min, depth_max)``.
        focal_x, focal_y: the camera's ``fx``, ``fy`` (px), to turn line extents into metres.
        params: the conversion parameters.
        step_x, step_y: image columns / rows between the region's samples (a large box is subsampled).
    Returns:
        ``(d_u, d_v)``: the distance at the centre of the best line of the u-depth and of the v-depth image.
    """
    h, w = dist.shape
    nb = params.bins
    b = np.full((h, w), -10, dtype=np.int64)
    b[valid] = np.minimum(((dist[valid] - params.depth_min) / params.bin_width).astype(np.int64), nb - 1)
    rr, cc = np.nonzero(valid)
    bb = b[rr, cc]
    out = []
    # u-depth first (transposed: extent = columns), then v-depth (extent = rows).
    for idx, n, other, dd, bo, vv, f in ((cc, w, h, dist.T, b.T, valid.T, focal_x / step_x),
                                         (rr, h, w, dist, b, valid, focal_y / step_y)):
        hist = np.bincount(idx * nb + bb, minlength=n * nb).reshape(n, nb).astype(np.float64)
        smooth = hist.copy()
        for s in range(1, _SMOOTH_BINS + 1):
            smooth[:, s:] += hist[:, :-s]
            smooth[:, :-s] += hist[:, s:]
        smooth /= other
        out.append(_best_line(smooth, dd, bo, vv, f, params))
    return out[0], out[1]


def _combine(d_u: float, d_v: float, tol: float) -> float:
    """Mean of two agreeing estimates (within ``tol`` m), else the closer one; one NaN: the other; both: NaN."""
    if math.isnan(d_u):
        return d_v
    if math.isnan(d_v):
        return d_u
    return 0.5 * (d_u + d_v) if abs(d_u - d_v) <= tol else min(d_u, d_v)


def _split_detections(det: Any, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 5)`` array ``(u, v, w, h, score)`` or a ``(boxes (N, 4), scores (N,))`` pair -> the pair."""
    if det is None:
        return np.zeros((0, 4)), np.zeros(0)
    if isinstance(det, tuple) and len(det) == 2:
        return np.asarray(det[0], dtype=np.float64).reshape(-1, 4), np.asarray(det[1], dtype=np.float64).reshape(-1)
    arr = np.asarray(det, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4)), np.zeros(0)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"{where}: expected an (N, 5) array (u, v, w, h, score) or a (boxes, scores) pair, "
                         f"got shape {arr.shape}")
    return arr[:, :4], arr[:, 4]


# ------------------------------------------------------------------------------------------------ API


def convert_boxes(boxes_uvwh: np.ndarray, scores: np.ndarray, depth_mm: np.ndarray, cam: CameraCalib,
                  params: ConversionParams, method: str = "uv_hough",
                  lidar_height: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lift one camera's 2D person boxes to 3D boxes in the LiDAR frame.

    Args:
        boxes_uvwh: ``(N, 4)`` boxes ``(u, v, w, h)`` in pixels, ``(u, v)`` the top-left corner.
        scores: ``(N,)`` their confidences (passed through).
        depth_mm: ``(cam.height, cam.width)`` uint16 depth aligned to the colour image (mm, 0 = invalid).
        cam: the camera's intrinsics and ``T_lidar_from_cam``.
        params: conversion parameters.
        method: ``"uv_hough"`` (thesis) or ``"naive"`` (centre-pixel median, the previous robot).
        lidar_height: LiDAR height above the floor (m); needed only with ``params.floor_snap``.
    Returns:
        ``(boxes3d (K, 7), scores (K,), keep_index (K,))``: boxes ``(x, y, z, l, w, h, yaw)`` in the LiDAR frame
        (metres, radians, z at the box centre), their scores and their indices into the input.
    Raises:
        DepthImageError: (a ValueError) the depth image is not ``(H, W)`` uint16 of the calibrated size.
        ValueError: wrong box / score shapes, unknown method, or ``floor_snap`` without ``lidar_height``.
    """
    if method not in METHODS:
        raise ValueError(f"convert_boxes: unknown method {method!r}, expected one of {list(METHODS)}")
    boxes = np.asarray(boxes_uvwh, dtype=np.float64)
    if boxes.size == 0:
        boxes = np.zeros((0, 4))
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"convert_boxes: boxes_uvwh must be (N, 4) as (u, v, w, h), got shape {boxes.shape}")
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(sc) != len(boxes):
        raise ValueError(f"convert_boxes: {len(boxes)} boxes but {len(sc)} scores")
    depth = _check_depth(depth_mm, cam)
    if params.floor_snap and lidar_height is None:
        raise ValueError("convert_boxes: params.floor_snap needs lidar_height (m above the floor)")
    W, H = cam.width, cam.height
    u0 = np.clip(boxes[:, 0], 0.0, W)
    v0 = np.clip(boxes[:, 1], 0.0, H)
    u1 = np.clip(boxes[:, 0] + boxes[:, 2], 0.0, W)
    v1 = np.clip(boxes[:, 1] + boxes[:, 3], 0.0, H)
    finite = np.isfinite(boxes).all(axis=1)
    u0, v0, u1, v1 = (np.where(finite, a, 0.0) for a in (u0, v0, u1, v1))
    # Pixel i belongs to the box when its centre i + 0.5 lies in [u0, u1).
    c0, c1 = np.ceil(u0 - 0.5).astype(np.int64), np.ceil(u1 - 0.5).astype(np.int64)
    r0, r1 = np.ceil(v0 - 0.5).astype(np.int64), np.ceil(v1 - 0.5).astype(np.int64)
    uc, vc = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    k_c = _ray_factor(cam, uc, vc, params.horizontal_depth)
    col_centres = np.arange(W) + 0.5
    row_centres = np.arange(H) + 0.5
    surface = np.full(len(boxes), np.nan)
    half = params.naive_window // 2
    for i in range(len(boxes)):
        if not finite[i] or c1[i] - c0[i] < _MIN_BOX_PX or r1[i] - r0[i] < _MIN_BOX_PX:
            logger.debug("camera %s: box %d %s dropped: empty or smaller than %d px after clipping",
                         cam.name, i, boxes[i].tolist(), _MIN_BOX_PX)
            continue
        if method == "uv_hough":
            sy = max(1, -(-int(r1[i] - r0[i]) // _MAX_EXTENT))
            sx = max(1, -(-int(c1[i] - c0[i]) // _MAX_EXTENT))
            rows, cols = slice(r0[i], r1[i], sy), slice(c0[i], c1[i], sx)
        else:
            ci, ri = int(np.clip(np.floor(uc[i]), 0, W - 1)), int(np.clip(np.floor(vc[i]), 0, H - 1))
            rows, cols = slice(max(0, ri - half), ri + half + 1), slice(max(0, ci - half), ci + half + 1)
        mm = depth[rows, cols]
        k = _ray_factor(cam, col_centres[cols][None, :], row_centres[rows][:, None], params.horizontal_depth)
        dist = mm.astype(np.float64) * _MM_TO_M * k
        if method == "uv_hough":
            valid = (mm > 0) & (dist >= params.depth_min) & (dist < params.depth_max)
            d_u, d_v = estimate_depth_uv(dist, valid, cam.fx, cam.fy, params, sx, sy)
            surface[i] = _combine(d_u, d_v, params.depth_tolerance)
            logger.debug("camera %s: box %d u-depth %.3f v-depth %.3f -> %.3f m", cam.name, i, d_u, d_v, surface[i])
        else:
            vals = dist[mm > 0]
            surface[i] = float(np.median(vals)) if vals.size else math.nan
        if math.isnan(surface[i]):
            logger.debug("camera %s: box %d dropped: no valid depth (%s)", cam.name, i, method)
    d_c = surface + params.l_offset
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(d_c) & (d_c <= params.range_max) & (k_c > 1e-9)
    if logger.isEnabledFor(logging.DEBUG):
        for i in np.nonzero(np.isfinite(d_c) & ~keep)[0]:
            logger.debug("camera %s: box %d dropped: distance %.2f m > range_max %.2f m", cam.name, i, d_c[i],
                         params.range_max)
    idx = np.nonzero(keep)[0]
    if len(idx) == 0:
        return np.zeros((0, BOX_DIM)), np.zeros(0), np.zeros(0, dtype=np.int64)
    Z = d_c[idx] / k_c[idx]
    X = (uc[idx] - cam.cx) * Z / cam.fx
    Y = (vc[idx] - cam.cy) * Z / cam.fy
    T = np.asarray(cam.T_lidar_from_cam, dtype=np.float64)
    centre = apply_se3(T, np.column_stack([X, Y, Z]))
    width = (u1[idx] - u0[idx]) * Z / cam.fx
    if params.floor_snap:
        centre[:, 2] = -float(lidar_height) + params.h_fix / 2.0  # type: ignore[arg-type]
    yaw = limit_period(np.arctan2(centre[:, 1] - T[1, 3], centre[:, 0] - T[0, 3]))
    out = np.column_stack([centre, np.full(len(idx), params.l_fix), width, np.full(len(idx), params.h_fix), yaw])
    return out, sc[idx], idx


def convert_all_cameras(per_camera_boxes: Sequence[Any], depths: Sequence[np.ndarray | None], rig: RigCalib,
                        params: ConversionParams, method: str = "uv_hough",
                        log_level: int = logging.WARNING) -> ConversionResult:
    """Lift the boxes of every camera of the rig; cameras with a missing or malformed depth image are skipped.

    Args:
        per_camera_boxes: one entry per camera of ``rig.cameras`` (same order): an ``(N, 5)`` array
            ``(u, v, w, h, score)`` as :func:`runtime.yolo_post.postprocess` returns, a ``(boxes (N, 4),
            scores (N,))`` pair, or ``None`` / empty for no detections.
        depths: one aligned uint16 depth image (mm) per camera, or ``None`` when that camera's depth is missing.
        rig: the rig calibration (cameras and LiDAR height).
        params: conversion parameters.
        method: ``"uv_hough"`` or ``"naive"``.
        log_level: level of the per-camera skip messages.
    Returns:
        A :class:`ConversionResult`: all boxes in the LiDAR frame, their scores, source camera and box indices,
        and each camera's status. A skipped camera's ``messages`` entry names it (and, for a wrong size, both
        sizes) and is logged at ``log_level``; :class:`runtime.pipeline.Pipeline` passes DEBUG and warns itself,
        rate-limited, as for every per-frame condition.
    Raises:
        ValueError: ``per_camera_boxes`` or ``depths`` do not have one entry per camera, or an unknown method.
    """
    n_cam = len(rig.cameras)
    if len(per_camera_boxes) != n_cam or len(depths) != n_cam:
        raise ValueError(f"convert_all_cameras: the rig has {n_cam} cameras {rig.names} but got "
                         f"{len(per_camera_boxes)} box lists and {len(depths)} depth images")
    if method not in METHODS:
        raise ValueError(f"convert_all_cameras: unknown method {method!r}, expected one of {list(METHODS)}")
    result = ConversionResult(np.zeros((0, BOX_DIM)), np.zeros(0), np.zeros(0, dtype=np.int64),
                              np.zeros(0, dtype=np.int64))
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for ci, (cam, det, depth) in enumerate(zip(rig.cameras, per_camera_boxes, depths)):
        boxes, scores = _split_detections(det, f"convert_all_cameras: camera {cam.name!r}")
        if depth is None:
            msg = f"camera {cam.name!r}: no depth image this frame; its {len(boxes)} boxes are skipped"
            logger.log(log_level, msg)
            result.status[cam.name], result.messages[cam.name] = STATUS_MISSING_DEPTH, msg
            continue
        try:
            b3, s3, keep = convert_boxes(boxes, scores, depth, cam, params, method, lidar_height=rig.lidar_height)
        except DepthImageError as exc:
            msg = f"{exc}; its {len(boxes)} boxes are skipped"
            logger.log(log_level, msg)
            result.status[cam.name], result.messages[cam.name] = STATUS_BAD_DEPTH, msg
            continue
        result.status[cam.name] = STATUS_OK
        parts.append((b3, s3, np.full(len(keep), ci, dtype=np.int64), keep))
    if parts:
        result.boxes = np.concatenate([p[0] for p in parts])
        result.scores = np.concatenate([p[1] for p in parts])
        result.camera_index = np.concatenate([p[2] for p in parts])
        result.box_index = np.concatenate([p[3] for p in parts])
    return result
