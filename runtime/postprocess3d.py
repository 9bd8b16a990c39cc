"""TANet-ped head outputs -> 3D boxes (numpy only; identical in training evaluation and on the robot).

Pipeline for one frame: sigmoid scores (IoU-rectified when the model has an IoU branch: ``iou_alpha``) ->
keep ``score >= score_threshold`` -> the ``pre_nms_top_k`` best ->
decode (:func:`runtime.box_coding.decode_boxes`) -> direction fix (:func:`runtime.box_coding.apply_direction`)
-> rotated BEV NMS (:func:`runtime.nms.nms_bev`) -> at most ``max_detections`` -> box voting
(:func:`runtime.nms.vote_boxes`, when ``vote_iou > 0``). Candidates whose decoded box is not finite (NaN/inf from
a diverged head) are dropped before the NMS.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping

import numpy as np
from scipy.special import expit

from .box_coding import _wrap_yaw_float32, apply_direction, decode_boxes
from .boxes import BOX_DIM
from .nms import bev_overlaps, nms_bev, vote_boxes
from .voxelize import _fields_from_dict, _to_jsonable

__all__ = ["PostProcess3DParams", "anchor_scores", "postprocess_3d", "postprocess_candidates"]


@dataclass(frozen=True)
class PostProcess3DParams:
    """Post-processing parameters (no defaults: their home is the Hydra schema).

    Attributes:
        score_threshold: keep anchors with ``sigmoid(logit) >= score_threshold`` (in [0, 1]).
        nms_iou: rotated BEV IoU above which the lower-scored box is suppressed (in [0, 1]).
        pre_nms_top_k: at most this many best-scored candidates enter the NMS (>= 1).
        max_detections: at most this many boxes are returned (>= 0).
        dir_offset: start of direction bin 0 (rad), as used for the training targets.
        num_dir_bins: number of direction bins (>= 1), the width of the direction logits.
        vote_iou: box voting (in [0, 1]; 0: off): each kept box's centre and size become the score-weighted mean
            over the candidates (those above ``score_threshold`` among the ``pre_nms_top_k``) whose BEV IoU with it
            is at least this; its score and yaw stay. Metadata written before the field existed loads as 0.
        iou_alpha: IoU-aware scoring (in [0, 1); 0: off): with the fine head's IoU logits ``u`` the score of an
            anchor is ``sigmoid(c) ** (1 - iou_alpha) * sigmoid(u) ** iou_alpha`` (CIA-SSD / AFDetV2's
            rectification: a box the network expects to fit well ranks above an equally confident poor fit).
            Metadata written before the field existed loads as 0.
    """

    score_threshold: float
    nms_iou: float
    pre_nms_top_k: int
    max_detections: int
    dir_offset: float
    num_dir_bins: int
    vote_iou: float
    iou_alpha: float

    def __post_init__(self) -> None:
        for name, cast in (("score_threshold", float), ("nms_iou", float), ("pre_nms_top_k", int),
                           ("max_detections", int), ("dir_offset", float), ("num_dir_bins", int),
                           ("vote_iou", float), ("iou_alpha", float)):
            object.__setattr__(self, name, cast(getattr(self, name)))
        if not all(0.0 <= v <= 1.0 for v in (self.score_threshold, self.nms_iou, self.vote_iou)):
            raise ValueError(f"PostProcess3DParams: score_threshold, nms_iou and vote_iou must lie in [0, 1], got "
                             f"{self.score_threshold}, {self.nms_iou}, {self.vote_iou}")
        if not 0.0 <= self.iou_alpha < 1.0:
            raise ValueError(f"PostProcess3DParams: iou_alpha must lie in [0, 1), got {self.iou_alpha}")
        if self.pre_nms_top_k < 1 or self.max_detections < 0 or self.num_dir_bins < 1:
            raise ValueError(f"PostProcess3DParams: need pre_nms_top_k >= 1, max_detections >= 0, "
                             f"num_dir_bins >= 1, got {self}")
        if not math.isfinite(self.dir_offset):
            raise ValueError(f"PostProcess3DParams: dir_offset must be finite, got {self.dir_offset}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict; inverse of :meth:`from_dict`."""
        return _to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PostProcess3DParams":
        """Build from :meth:`to_dict` output; missing or unknown keys raise ValueError (a missing ``vote_iou`` or
        ``iou_alpha``, metadata older than box voting or IoU-aware scoring, is 0: off)."""
        return cls(**_fields_from_dict(cls, d, added={"vote_iou": 0.0, "iou_alpha": 0.0}))


_Flat = tuple[np.ndarray, np.ndarray, "np.ndarray | None", np.ndarray]


def _flat_inputs(cls_logits: np.ndarray, box_deltas: np.ndarray, dir_logits: np.ndarray | None,
                 anchors: np.ndarray, num_dir_bins: int) -> _Flat:
    """Flatten the head outputs to ``(A,)``, ``(A, 7)``, ``(A, bins)``, ``(A, 7)``; ValueError on a mismatch.

    Any leading shape is accepted as long as the flat anchor order agrees, e.g. anchors straight from
    :func:`runtime.anchors.make_anchors` ``(ny, nx, R, 7)`` with logits ``(ny, nx, R)``.
    """
    a = np.asarray(anchors, dtype=np.float32).reshape(-1, BOX_DIM)
    A = len(a)
    logits = np.asarray(cls_logits, dtype=np.float32).reshape(-1)
    deltas = np.asarray(box_deltas, dtype=np.float32).reshape(-1, BOX_DIM)
    if len(logits) != A or len(deltas) != A:
        raise ValueError(f"postprocess_3d: {A} anchors but {len(logits)} class logits and {len(deltas)} box deltas")
    dirs = None
    if dir_logits is not None:
        dirs = np.asarray(dir_logits, dtype=np.float32).reshape(-1, num_dir_bins)
        if len(dirs) != A:
            raise ValueError(f"postprocess_3d: {A} anchors but dir_logits of shape {np.shape(dir_logits)} "
                             f"(expected {A} x num_dir_bins={num_dir_bins})")
    return logits, deltas, dirs, a


def _top_candidates(scores: np.ndarray, threshold: float, top_k: int) -> np.ndarray:
    """Indices of the at most ``top_k`` best scores ``>= threshold``, by descending score (stable ties)."""
    idx = np.flatnonzero(scores >= threshold)
    if len(idx) > top_k:  # argpartition first: A can be large, top_k small
        part = np.argpartition(-scores[idx], top_k - 1)[:top_k]
        idx = np.sort(idx[part])  # back to anchor order so the stable sort below breaks ties by index
    return idx[np.argsort(-scores[idx], kind="stable")]


def anchor_scores(logits: np.ndarray, iou_logits: np.ndarray | None, iou_alpha: float) -> np.ndarray:
    """Per-anchor scores ``(A,)`` float64 in [0, 1]: ``sigmoid(logits)``, IoU-rectified when ``iou_alpha > 0``
    (``sigmoid(logits) ** (1 - a) * sigmoid(iou_logits) ** a``). ValueError when ``iou_alpha > 0`` but the model
    gave no IoU logits, or their count differs."""
    scores = expit(np.asarray(logits, np.float64).reshape(-1))
    if iou_alpha <= 0.0:
        return scores
    if iou_logits is None:
        raise ValueError(f"iou_alpha={iou_alpha} needs the fine head's IoU logits (the model has no IoU branch)")
    iou = expit(np.asarray(iou_logits, np.float64).reshape(-1))
    if len(iou) != len(scores):
        raise ValueError(f"anchor_scores: {len(scores)} class logits but {len(iou)} IoU logits")
    return scores ** (1.0 - iou_alpha) * iou ** iou_alpha


def postprocess_3d(cls_logits: np.ndarray, box_deltas: np.ndarray, dir_logits: np.ndarray | None,
                   anchors: np.ndarray, params: PostProcess3DParams,
                   iou_logits: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Detections of one frame from the head outputs.

    Args:
        cls_logits: ``(A,)`` pedestrian logits (any shape with ``A`` elements).
        box_deltas: ``(A, 7)`` residuals of :func:`runtime.box_coding.encode_boxes`.
        dir_logits: ``(A, num_dir_bins)`` direction logits, or ``None`` (no direction head: yaw only wrapped).
        anchors: ``(A, 7)`` e.g. ``make_anchors(grid, spec, stride).reshape(-1, 7)`` (or unflattened).
        params: thresholds and limits.
        iou_logits: ``(A,)`` the IoU branch's logits (needed when ``params.iou_alpha > 0``, else ignored).
    Returns:
        ``boxes`` ``(K, 7)`` float32 (LiDAR frame, yaw in ``[-pi, pi)``) and ``scores`` ``(K,)`` float32, by
        descending score, ``K <= max_detections``.
    """
    logits, deltas, dirs, anchors_flat = _flat_inputs(cls_logits, box_deltas, dir_logits, anchors,
                                                      params.num_dir_bins)
    return postprocess_candidates(logits, deltas, dirs, lambda cand: anchors_flat[cand], params, iou_logits)


def postprocess_candidates(logits: np.ndarray, deltas: np.ndarray, dirs: np.ndarray | None,
                           anchors_of: Callable[[np.ndarray], np.ndarray], params: PostProcess3DParams,
                           iou_logits: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`postprocess_3d` on flat inputs ``(A,)``, ``(A, 7)``, ``(A, bins)`` whose anchors are only needed at
    the candidates: ``anchors_of(idx)`` gives the ``(len(idx), 7)`` anchors of those anchor indices (so anchors
    that are themselves decoded boxes, TANet's coarse stage, are decoded for the candidates alone)."""
    scores = anchor_scores(logits, iou_logits, params.iou_alpha)
    cand = _top_candidates(scores, params.score_threshold, params.pre_nms_top_k)
    if len(cand) == 0 or params.max_detections == 0:
        return np.zeros((0, BOX_DIM), np.float32), np.zeros(0, np.float32)
    boxes = decode_boxes(deltas[cand], anchors_of(cand))
    finite = np.all(np.isfinite(boxes), axis=1)  # a diverged head must not poison the NMS
    cand, boxes = cand[finite], boxes[finite]
    if dirs is not None:
        boxes = apply_direction(boxes, np.argmax(dirs[cand], axis=1), params.dir_offset, params.num_dir_bins)
    else:
        boxes = _wrap_yaw_float32(boxes)
    scores = scores[cand]
    overlaps = bev_overlaps(boxes)  # candidates by descending score: the pairs nms_bev would compute itself
    keep = nms_bev(boxes, scores, params.nms_iou, max_output=params.max_detections, overlaps=overlaps)
    kept = boxes[keep] if params.vote_iou <= 0 else vote_boxes(boxes, scores, keep, params.vote_iou, overlaps)
    return kept, scores[keep].astype(np.float32)
