"""Late fusion of LiDAR (TANet-ped) and camera (YOLO + 2D-to-3D conversion) person boxes: thesis Algorithm 1.

All inputs are boxes ``(x, y, z, l, w, h, yaw)`` in the **LiDAR frame** (see :mod:`runtime.boxes`); distances are
**BEV** distances between box centres (metres, the ``x, y`` plane; the camera boxes' heights are the least
reliable coordinate). The rules, in order:

(a) **Duplicate camera boxes** (``enable_duplicates``; the five cameras' fields of view overlap, so one person
    can be lifted twice): for a pair with intersection volume ``V_inter`` (:func:`runtime.iou.overlaps_3d`), if
    ``V_inter / V_bbox > thresh_vol`` for either box, the **smaller** box (by volume) is dropped. Either fraction
    exceeding the threshold is the same as ``V_inter / min(V_a, V_b) > thresh_vol``. Greedy, like NMS: boxes
    are visited by volume (largest first; equal volumes: higher score first, then lower input index), and each
    box still kept drops every later box it overlaps that much; a dropped box drops nothing.
(b) **Colliding camera false positives** (``enable_collisions``): two people cannot stand closer than
    ``r_dist``; of two camera boxes whose centres are closer than ``r_dist`` (strictly), the lower-scored one is
    dropped. Greedy: boxes visited by score (highest first; ties: lower input index), each kept box drops the
    later boxes within ``r_dist``. Hence the kept camera boxes are pairwise at least ``r_dist`` apart.
(c) **LiDAR acceptance** (``enable_lidar_range``): LiDAR boxes are kept when their BEV distance from the sensor
    ``sqrt(x^2 + y^2)`` lies in ``[lidar_range[0], lidar_range[1])`` (always) and their score is ``> thresh_lidar``
    (strict). **Camera suppression** (``enable_camera_suppression``): a remaining camera box is added unless its
    centre is closer than ``r_dist`` to a kept LiDAR box (the LiDAR box is the better localised of the two).
    Algorithm 1 tests against the growing output list; with (b) on the two are identical (the camera boxes
    are already pairwise ``r_dist`` apart), and testing against the LiDAR boxes only keeps (b) and (c)
    independent switches.
(d) **World frame**: the fused list is moved by the robot pose ``T_world_from_lidar``
    (:func:`runtime.boxes.transform_boxes`; yaw gains the pose's heading).

Output order: the kept LiDAR boxes in input order, then the kept camera boxes in input order. Input boxes with
non-finite values are dropped before any rule (counted in ``FusionResult.dropped['invalid']``; :class:`runtime.pipeline.Pipeline`
warns on the first such frame and every 100th after).
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from .boxes import BOX_DIM, as_boxes, transform_boxes
from .iou import overlaps_3d
from .transforms import check_rigid
from .voxelize import _fields_from_dict, _to_jsonable

__all__ = [
    "SOURCE_LIDAR",
    "SOURCE_CAMERA",
    "SOURCE_NAMES",
    "FusionParams",
    "FusionResult",
    "suppress_duplicates",
    "suppress_collisions",
    "accept_lidar",
    "lidar_only_fusion",
    "fuse",
]

logger = logging.getLogger(__name__)

#: Values of :attr:`FusionResult.source`; ``SOURCE_NAMES[source]`` is the name.
SOURCE_LIDAR = 0
SOURCE_CAMERA = 1
SOURCE_NAMES = ("lidar", "camera")

_EPS = 1e-12


@dataclass(frozen=True)
class FusionParams:
    """Fusion parameters (no defaults: their home is ``runtime.config.FusionConfig``).

    Attributes:
        thresh_vol: rule (a), camera boxes overlapping by more than this fraction of either's volume are
            duplicates (in [0, 1]).
        r_dist: rules (b) and (c), BEV centre distance below which two boxes are the same person (m, >= 0).
        lidar_range: rule (c), half-open ``[min, max)`` BEV distance from the sensor in which LiDAR boxes are
            trusted (m).
        thresh_lidar: rule (c), LiDAR boxes need a score strictly above this (in [0, 1]).
        enable_duplicates, enable_collisions, enable_lidar_range, enable_camera_suppression: rule switches.
    """

    thresh_vol: float
    r_dist: float
    lidar_range: tuple[float, float]
    thresh_lidar: float
    enable_duplicates: bool
    enable_collisions: bool
    enable_lidar_range: bool
    enable_camera_suppression: bool

    def __post_init__(self) -> None:
        for name in ("thresh_vol", "r_dist", "thresh_lidar"):
            object.__setattr__(self, name, float(getattr(self, name)))
        rng = tuple(float(v) for v in self.lidar_range)
        object.__setattr__(self, "lidar_range", rng)
        for name in ("enable_duplicates", "enable_collisions", "enable_lidar_range", "enable_camera_suppression"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"FusionParams.{name} must be a bool, got {value!r}")
            object.__setattr__(self, name, bool(value))
        if not (0.0 <= self.thresh_vol <= 1.0 and 0.0 <= self.thresh_lidar <= 1.0):
            raise ValueError(f"FusionParams: thresh_vol and thresh_lidar must lie in [0, 1], got "
                             f"{self.thresh_vol}, {self.thresh_lidar}")
        if not (math.isfinite(self.r_dist) and self.r_dist >= 0.0):
            raise ValueError(f"FusionParams.r_dist must be finite and >= 0, got {self.r_dist}")
        if len(rng) != 2 or not 0.0 <= rng[0] < rng[1]:
            raise ValueError(f"FusionParams.lidar_range must be [min, max) with 0 <= min < max, got {list(rng)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (a list for ``lidar_range``); inverse of :meth:`from_dict`."""
        return _to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FusionParams":
        """Build from :meth:`to_dict` output (or ``dataclasses.asdict(FusionConfig())``); missing or unknown keys
        raise ValueError."""
        return cls(**_fields_from_dict(cls, d))


@dataclass
class FusionResult:
    """The fused person list.

    Attributes:
        boxes: ``(K, 7)`` boxes in the LiDAR frame.
        scores: ``(K,)`` their scores (each from its own detector).
        source: ``(K,)`` int8, :data:`SOURCE_LIDAR` or :data:`SOURCE_CAMERA`.
        source_index: ``(K,)`` index of the box in its source's input array.
        boxes_world: ``(K, 7)`` the boxes in the world frame (``T_world_from_lidar`` applied).
        dropped: rule name -> number of boxes it removed (``invalid``, ``duplicates``, ``collisions``,
            ``lidar_range``, ``lidar_score``, ``camera_suppressed``).
    """

    boxes: np.ndarray
    scores: np.ndarray
    source: np.ndarray
    source_index: np.ndarray
    boxes_world: np.ndarray
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def source_names(self) -> list[str]:
        """``source`` as strings (``"lidar"`` / ``"camera"``)."""
        return [SOURCE_NAMES[s] for s in self.source]


def _bev_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV distance (m) between the centres of every pair, ``(N, M)``."""
    return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])


def suppress_duplicates(boxes: np.ndarray, scores: np.ndarray, thresh_vol: float) -> np.ndarray:
    """Rule (a): indices (ascending) of the boxes kept after dropping the smaller box of each duplicate pair.

    A pair is a duplicate when ``V_inter / min(V_a, V_b) > thresh_vol`` (i.e. either box's fraction inside the
    intersection exceeds it). Greedy by volume, see the module docstring.
    """
    b = as_boxes(boxes)
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    n = len(b)
    if n < 2:
        return np.arange(n)
    inter, vol, _ = overlaps_3d(b, b)
    frac = inter / np.maximum(np.minimum(vol[:, None], vol[None, :]), _EPS)
    order = np.lexsort((np.arange(n), -sc, -vol))  # largest volume, then highest score, then lowest index
    alive = np.ones(n, dtype=bool)
    for pos, i in enumerate(order):
        if alive[i]:
            later = order[pos + 1:]
            alive[later[frac[i, later] > thresh_vol]] = False
    return np.nonzero(alive)[0]


def suppress_collisions(boxes: np.ndarray, scores: np.ndarray, r_dist: float) -> np.ndarray:
    """Rule (b): indices (ascending) of the boxes kept after dropping the lower-scored box of each pair whose BEV
    centres are closer than ``r_dist`` (greedy by score, ties: lower index wins)."""
    b = as_boxes(boxes)
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    n = len(b)
    if n < 2:
        return np.arange(n)
    close = _bev_dist(b, b) < r_dist
    order = np.lexsort((np.arange(n), -sc))
    alive = np.ones(n, dtype=bool)
    for pos, i in enumerate(order):
        if alive[i]:
            later = order[pos + 1:]
            alive[later[close[i, later]]] = False
    return np.nonzero(alive)[0]


def accept_lidar(boxes: np.ndarray, scores: np.ndarray, params: FusionParams,
                 near_covered: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rule (c), LiDAR part: masks ``(in_range, score_ok)``, each ``(N,)`` bool.

    ``in_range``: BEV distance from the sensor in ``[lidar_range[0], lidar_range[1])`` (all True when
    ``enable_lidar_range`` is off); ``score_ok``: ``score > thresh_lidar``. ``near_covered`` ``(N,)`` bool: the
    boxes a camera of this sweep looked at; a box nearer than ``lidar_range[0]`` that no camera looked at is kept
    (``None``: every box counts as looked at, the thesis rule).
    """
    b = as_boxes(boxes)
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    if params.enable_lidar_range:
        r = np.hypot(b[:, 0], b[:, 1])
        near_ok = r >= params.lidar_range[0]
        if near_covered is not None:
            near_ok |= ~np.asarray(near_covered, dtype=bool).reshape(-1)
        in_range = near_ok & (r < params.lidar_range[1])
    else:
        in_range = np.ones(len(b), dtype=bool)
    return in_range, sc > params.thresh_lidar


def _inputs(boxes: np.ndarray | None, scores: np.ndarray | None, name: str,
            dropped: dict[str, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated ``(boxes (N, 7), scores (N,), original indices (N,))`` with non-finite rows removed."""
    b = as_boxes(np.zeros((0, BOX_DIM)) if boxes is None else boxes, name)
    sc = np.zeros(0) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(sc) != len(b):
        raise ValueError(f"fuse: {len(b)} {name} but {len(sc)} scores")
    finite = np.isfinite(b).all(axis=1) & np.isfinite(sc)
    if not finite.all():
        # debug only: the count is in FusionResult.dropped["invalid"]; the pipeline warns, rate-limited
        logger.debug("fuse: dropping %d %s with non-finite values", int((~finite).sum()), name)
        dropped["invalid"] += int((~finite).sum())
    idx = np.nonzero(finite)[0]
    return b[idx], sc[idx], idx


def lidar_only_fusion(params: FusionParams) -> FusionParams:
    """The fusion of a sweep without camera boxes: the lower bound of ``lidar_range`` 0 (it exists because the
    cameras cover the near range; with no camera result the near people would otherwise be lost)."""
    if params.enable_lidar_range and params.lidar_range[0] > 0.0:
        return replace(params, lidar_range=(0.0, params.lidar_range[1]))
    return params


def fuse(lidar_boxes: np.ndarray | None, lidar_scores: np.ndarray | None, camera_boxes: np.ndarray | None,
         camera_scores: np.ndarray | None, params: FusionParams,
         T_world_from_lidar: np.ndarray | None = None, lidar_near_covered: np.ndarray | None = None) -> FusionResult:
    """Fuse LiDAR and camera person boxes (thesis Algorithm 1, see the module docstring).

    Args:
        lidar_boxes: ``(N, 7)`` LiDAR-detector boxes, LiDAR frame (``None`` or empty: none).
        lidar_scores: ``(N,)`` their scores in [0, 1].
        camera_boxes: ``(M, 7)`` camera boxes lifted to 3D, LiDAR frame (e.g. ``ConversionResult.boxes``).
        camera_scores: ``(M,)`` their scores.
        params: fusion parameters.
        T_world_from_lidar: 4 x 4 robot pose (LiDAR -> world); ``None``: identity (world = LiDAR frame).
        lidar_near_covered: ``(N,)`` bool per LiDAR box: a camera of this sweep looked at it. Only those are
            subject to the near bound of ``lidar_range`` (``None``: all are, as in the thesis); for sweeps where
            only some cameras ran (round robin).
    Returns:
        A :class:`FusionResult` (LiDAR boxes first, then camera boxes, each in input order).
    Raises:
        ValueError: malformed shapes, mismatched score counts, or a non-rigid ``T_world_from_lidar``.
    """
    dropped = {"invalid": 0, "duplicates": 0, "collisions": 0, "lidar_range": 0, "lidar_score": 0,
               "camera_suppressed": 0}
    T = np.eye(4) if T_world_from_lidar is None else check_rigid(T_world_from_lidar, "fuse: T_world_from_lidar")
    lb, ls, lidx = _inputs(lidar_boxes, lidar_scores, "lidar_boxes", dropped)
    cb, cs, cidx = _inputs(camera_boxes, camera_scores, "camera_boxes", dropped)

    # (a) duplicates and (b) collisions among the camera boxes.
    keep_c = np.arange(len(cb))
    if params.enable_duplicates:
        k = suppress_duplicates(cb, cs, params.thresh_vol)
        dropped["duplicates"] = len(keep_c) - len(k)
        keep_c = k
    if params.enable_collisions:
        k = suppress_collisions(cb[keep_c], cs[keep_c], params.r_dist)
        dropped["collisions"] = len(keep_c) - len(k)
        keep_c = keep_c[k]

    # (c) LiDAR acceptance, then camera boxes not near an accepted LiDAR box.
    covered = None if lidar_near_covered is None else np.asarray(lidar_near_covered, dtype=bool).reshape(-1)[lidx]
    in_range, score_ok = accept_lidar(lb, ls, params, covered)
    dropped["lidar_range"] = int((~in_range).sum())
    dropped["lidar_score"] = int((in_range & ~score_ok).sum())
    keep_l = np.nonzero(in_range & score_ok)[0]
    if params.enable_camera_suppression and len(keep_l) and len(keep_c):
        near = (_bev_dist(cb[keep_c], lb[keep_l]) < params.r_dist).any(axis=1)
        dropped["camera_suppressed"] = int(near.sum())
        keep_c = keep_c[~near]

    boxes = np.concatenate([lb[keep_l], cb[keep_c]]) if len(keep_l) + len(keep_c) else np.zeros((0, BOX_DIM))
    scores = np.concatenate([ls[keep_l], cs[keep_c]])
    source = np.concatenate([np.full(len(keep_l), SOURCE_LIDAR, dtype=np.int8),
                             np.full(len(keep_c), SOURCE_CAMERA, dtype=np.int8)])
    source_index = np.concatenate([lidx[keep_l], cidx[keep_c]]).astype(np.int64)
    # (d) world frame.
    boxes_world = transform_boxes(T, boxes) if len(boxes) else np.zeros((0, BOX_DIM))
    logger.debug("fuse: %d lidar + %d camera in -> %d lidar + %d camera out, dropped %s",
                 len(lb), len(cb), len(keep_l), len(keep_c), dropped)
    return FusionResult(boxes=boxes, scores=scores, source=source, source_index=source_index,
                        boxes_world=boxes_world, dropped=dropped)
