"""Anchor target assignment for TANet-ped's coarse (CR) and fine (FR) regression (numpy).

**CR targets** compare the fixed anchors with the ground truth (:func:`assign_targets`). **FR targets** use the
same rule with the *decoded coarse boxes* of the current forward pass as the anchors (TANet's coarse-to-fine
regression: the CR output serves as new anchors for FR): labels from the BEV IoU of each coarse box with the
ground truth, box targets encoded relative to the coarse box, direction targets from the ground-truth yaw.
They are computed in numpy on the detached coarse predictions after the forward pass
(:func:`fine_targets`, or both at once with :func:`build_targets`), so no gradient flows through the FR
anchors, exactly as for fixed anchors. The CR targets need only the sample, so training assigns them in the
DataLoader worker, beside the step (:func:`compact_targets` keeps what it sends small). A coarse box that decodes
to a non-finite value is ignored (label -1).

Rules (:func:`assign_targets`), for anchors ``(A, 7)`` and ground truth ``(M, 7)`` with ignore flags ``(M,)``
(ignore boxes: ``Person_sitting``, ``Cyclist``, ``DontCare``, ... decided by the dataset):

* positive (1): BEV IoU >= ``matched_threshold`` with a pedestrian box, or the anchor(s) of highest IoU for a
  pedestrian box (ties included) when that IoU is > 0;
* negative (0): max BEV IoU with every pedestrian box < ``unmatched_threshold``;
* ignored (-1): everything in between, and every anchor whose BEV IoU with an ignore box is >=
  ``unmatched_threshold`` (this overrides positive and negative).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from runtime.box_coding import decode_boxes, direction_target, encode_boxes
from runtime.detector3d import IOU_OUTPUT
from runtime.iou import bev_near_rows, iou_bev, pair_overlap

__all__ = ["AssignedTargets", "TargetAssigner", "assign_targets", "fine_targets", "fine_iou_targets", "build_targets",
           "compact_targets"]


@dataclass
class AssignedTargets:
    """Targets of one sample.

    Attributes:
        labels: ``(A,)`` int64 in ``{1, 0, -1}`` (positive, negative, ignored).
        box_targets: ``(A, 7)`` float32 residuals (``runtime.box_coding.encode_boxes``) of the matched box
            relative to the anchor; 0 where ``labels != 1``.
        dir_targets: ``(A,)`` int64 direction bin of the matched box's yaw; 0 where ``labels != 1``.
        matched_gt: ``(A,)`` int64 index into the input ``gt_boxes`` of the matched box; -1 where ``labels != 1``.
    """

    labels: np.ndarray
    box_targets: np.ndarray
    dir_targets: np.ndarray
    matched_gt: np.ndarray


@dataclass(frozen=True)
class TargetAssigner:
    """The assignment parameters (values from ``TANetPedConfig``; direction coding from the post-processing).

    Attributes:
        matched_threshold: BEV IoU at or above which an anchor is positive (config: 0.5).
        unmatched_threshold: ... below which it is negative (config: 0.35).
        dir_offset: start of direction bin 0 (rad), as in ``runtime.box_coding.direction_target``.
        num_dir_bins: direction bins.
    """

    matched_threshold: float
    unmatched_threshold: float
    dir_offset: float
    num_dir_bins: int

    def __post_init__(self) -> None:
        if not 0.0 <= self.unmatched_threshold <= self.matched_threshold <= 1.0:
            raise ValueError(f"TargetAssigner: need 0 <= unmatched ({self.unmatched_threshold}) <= matched "
                             f"({self.matched_threshold}) <= 1")

    def assign(self, anchors: np.ndarray, gt_boxes: np.ndarray,
               gt_ignore: Optional[np.ndarray] = None) -> AssignedTargets:
        """:func:`assign_targets` with these parameters."""
        return assign_targets(anchors, gt_boxes, gt_ignore, self.matched_threshold, self.unmatched_threshold,
                              self.dir_offset, self.num_dir_bins)


#: IoU difference within which anchors tie for the best anchor of a box (all of them become positives).
FORCE_TIE_EPS = 1e-9


def assign_targets(anchors: np.ndarray, gt_boxes: np.ndarray, gt_ignore: Optional[np.ndarray],
                   matched_threshold: float, unmatched_threshold: float, dir_offset: float,
                   num_dir_bins: int) -> AssignedTargets:
    """Label anchors against ground truth and encode the regression targets (rules: module docstring).

    Args:
        anchors: ``(A, 7)`` anchor boxes (or decoded coarse boxes for FR).
        gt_boxes: ``(M, 7)`` ground-truth boxes, ``M >= 0``.
        gt_ignore: ``(M,)`` bool, True for an ignore box; ``None``: no ignore boxes.
        matched_threshold, unmatched_threshold: BEV IoU thresholds.
        dir_offset, num_dir_bins: direction coding (``runtime.box_coding.direction_target``).

    Returns:
        :class:`AssignedTargets` with ``A`` rows.
    """
    anchors = np.asarray(anchors, dtype=np.float64).reshape(-1, 7)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 7)
    ignore = np.zeros(len(gt), bool) if gt_ignore is None else np.asarray(gt_ignore, dtype=bool).reshape(-1)
    if len(ignore) != len(gt):
        raise ValueError(f"assign_targets: {len(gt)} gt boxes but {len(ignore)} ignore flags")
    A = len(anchors)
    labels = np.zeros(A, np.int64)
    matched = np.full(A, -1, np.int64)
    # Only anchors whose BEV bounding circle meets a box's can overlap it: the IoUs are computed for those rows
    # (a few hundred of the 20 000), every other row has IoU 0 with every box (the same labels as the dense rule).
    near = bev_near_rows(anchors, gt)
    sub = anchors[near]
    care_idx = np.flatnonzero(~ignore)
    if len(care_idx):
        iou = iou_bev(sub, gt[care_idx])  # (A_near, Mc)
        best_gt = np.zeros(A, np.int64)
        best_iou = np.zeros(A)
        if len(sub):
            best_gt[near] = iou.argmax(axis=1)
            best_iou[near] = iou.max(axis=1)
        labels[:] = -1
        labels[best_iou < unmatched_threshold] = 0
        pos = best_iou >= matched_threshold
        # The best anchor(s) of every box, ties included (SECOND's rule), if they overlap it at all. A tie is
        # within FORCE_TIE_EPS: anchors equally placed around a box differ in IoU only by rounding (~1e-13), and
        # which of them are positives must not depend on it. A box's best anchor is a near row when IoU > 0.
        if len(sub):
            col_max = iou.max(axis=0)
            hit = ((iou >= col_max[None, :] - FORCE_TIE_EPS) & (col_max[None, :] > 0)).any(axis=1)
            pos[np.flatnonzero(near)[hit]] = True
        labels[pos] = 1
        matched[pos] = care_idx[best_gt[pos]]
    ign_idx = np.flatnonzero(ignore)
    if len(ign_idx):
        ign_iou = np.zeros(A)
        if len(sub):
            ign_iou[near] = iou_bev(sub, gt[ign_idx]).max(axis=1)
        near_ignore = ign_iou >= unmatched_threshold
        labels[near_ignore] = -1
        matched[near_ignore] = -1
    box_targets = np.zeros((A, 7), np.float32)
    dir_targets = np.zeros(A, np.int64)
    p = np.flatnonzero(labels == 1)
    if len(p):
        box_targets[p] = encode_boxes(gt[matched[p]], anchors[p])
        dir_targets[p] = direction_target(gt[matched[p], 6], dir_offset, num_dir_bins)
    return AssignedTargets(labels, box_targets, dir_targets, matched)


def fine_targets(assigner: TargetAssigner, coarse_deltas: np.ndarray, anchors: np.ndarray, gt_boxes: np.ndarray,
                 gt_ignore: Optional[np.ndarray] = None) -> AssignedTargets:
    """FR targets of one sample: the decoded coarse boxes are the anchors.

    Args:
        coarse_deltas: ``(A, 7)`` coarse box residuals of this sample (detached).
        anchors: ``(A, 7)`` the fixed anchors.
        gt_boxes, gt_ignore: as in :func:`assign_targets`.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        coarse = decode_boxes(coarse_deltas, anchors).astype(np.float64)
    bad = ~np.isfinite(coarse).all(axis=1) | (coarse[:, 3:6] <= 0).any(axis=1)
    if bad.any():
        coarse[bad] = anchors[bad]
    out = assigner.assign(coarse, gt_boxes, gt_ignore)
    if bad.any():
        out.labels[bad] = -1
        out.matched_gt[bad] = -1
        out.box_targets[bad] = 0.0
        out.dir_targets[bad] = 0
    return out


def fine_iou_targets(fine: AssignedTargets, coarse_deltas: np.ndarray, fine_deltas: np.ndarray,
                     anchors: np.ndarray, gt_boxes: np.ndarray) -> np.ndarray:
    """Targets of the IoU branch of one sample: ``(A,)`` float32, the 3D IoU of each FR positive's predicted
    fine box (its residuals decoded against its decoded coarse box, both detached) with the pedestrian it is
    matched to; 0 elsewhere (only the positives are trained). Direction bins do not matter: a box turned by pi
    has the same IoU.

    Args:
        fine: the sample's FR targets (:func:`fine_targets`).
        coarse_deltas, fine_deltas: ``(A, 7)`` the coarse and fine box residuals of this sample.
        anchors: ``(A, 7)`` the fixed anchors.
        gt_boxes: ``(M, 7)`` the ground truth ``fine.matched_gt`` indexes.
    """
    out = np.zeros(len(fine.labels), np.float32)
    p = np.flatnonzero(fine.labels == 1)
    if len(p) == 0:
        return out
    gt = np.asarray(gt_boxes, np.float64).reshape(-1, 7)[fine.matched_gt[p]]
    with np.errstate(over="ignore", invalid="ignore"):
        boxes = decode_boxes(fine_deltas[p], decode_boxes(coarse_deltas[p], anchors[p])).astype(np.float64)
    ok = np.isfinite(boxes).all(axis=1) & (boxes[:, 3:6] > 0).all(axis=1)
    iou = np.zeros(len(p))
    if ok.any():
        iou[ok] = pair_overlap("iou_3d", boxes[ok], gt[ok])
    out[p] = iou
    return out


def _stack(targets: Sequence[AssignedTargets], suffix: str, device: torch.device) -> Dict[str, Tensor]:
    return {
        f"labels{suffix}": torch.from_numpy(np.stack([t.labels for t in targets]).astype(np.int64)).to(device),
        f"box{suffix}": torch.from_numpy(np.stack([t.box_targets for t in targets])).to(device),
        f"dir{suffix}": torch.from_numpy(np.stack([t.dir_targets for t in targets]).astype(np.int64)).to(device),
    }


def compact_targets(t: AssignedTargets) -> AssignedTargets:
    """``t`` with int8 labels and direction bins and no ``matched_gt`` (1/9 of the bytes a DataLoader worker
    sends per sample; :func:`build_targets` widens them back to int64). Needs ``num_dir_bins <= 127``."""
    return AssignedTargets(t.labels.astype(np.int8), t.box_targets, t.dir_targets.astype(np.int8),
                           np.zeros(0, np.int64))


def build_targets(assigner: TargetAssigner, anchors: np.ndarray, coarse_box_preds: Tensor,
                  gt_boxes: Sequence[np.ndarray], gt_ignore: Sequence[Optional[np.ndarray]],
                  coarse: Optional[Sequence[AssignedTargets]] = None,
                  fine_box_preds: Optional[Tensor] = None) -> Dict[str, Tensor]:
    """CR and FR targets of a batch, as tensors for :class:`models.tanet.loss.TANetLoss`.

    Args:
        assigner: thresholds and direction coding.
        anchors: ``(A, 7)`` anchors (``make_anchors(...).reshape(-1, 7)``).
        coarse_box_preds: ``(B, A, 7)`` the forward pass's ``"box"`` output (detached here).
        gt_boxes: per sample ``(M_b, 7)``.
        gt_ignore: per sample ``(M_b,)`` bool or ``None``.
        coarse: the CR targets per sample when already assigned (they depend on the fixed anchors and the
            ground truth only, so the training set's DataLoader worker assigns them: ``assigner.assign(anchors,
            gt_boxes, gt_ignore)``, bit-identical); ``None``: assigned here.
        fine_box_preds: ``(B, A, 7)`` the ``"box_fine"`` output, for a model with an IoU branch: then the result
            also holds ``iou_fine`` ``(B, A)`` float32 (:func:`fine_iou_targets`).

    Returns:
        ``labels`` ``(B, A)`` int64, ``box`` ``(B, A, 7)`` float32, ``dir`` ``(B, A)`` int64 and the same with a
        ``_fine`` suffix (and ``iou_fine``), on the device of ``coarse_box_preds``.
    """
    B = coarse_box_preds.shape[0]
    if len(gt_boxes) != B or len(gt_ignore) != B:
        raise ValueError(f"build_targets: batch of {B} but {len(gt_boxes)} gt lists and {len(gt_ignore)} flags")
    if coarse is None:
        coarse = [assigner.assign(anchors, g, i) for g, i in zip(gt_boxes, gt_ignore)]
    elif len(coarse) != B or any(len(t.labels) != len(anchors) for t in coarse):
        raise ValueError(f"build_targets: {len(coarse)} precomputed coarse targets for a batch of {B} and "
                         f"{len(anchors)} anchors (were they assigned with other anchors?)")
    deltas = coarse_box_preds.detach().float().cpu().numpy()
    fine = [fine_targets(assigner, deltas[b], anchors, gt_boxes[b], gt_ignore[b]) for b in range(B)]
    out = {**_stack(coarse, "", coarse_box_preds.device), **_stack(fine, "_fine", coarse_box_preds.device)}
    if fine_box_preds is not None:
        fd = fine_box_preds.detach().float().cpu().numpy()
        iou = [fine_iou_targets(fine[b], deltas[b], fd[b], anchors, gt_boxes[b]) for b in range(B)]
        out[IOU_OUTPUT] = torch.from_numpy(np.stack(iou)).to(coarse_box_preds.device)
    return out
