"""TANet-ped training loss (thesis eq. 5.8, SECOND/PointPillars style), for the coarse and fine stages.

Per stage ``s`` (CR on the anchors, FR on the coarse boxes)::

    L_s = w_cls * L_focal + w_box * L_smoothL1 + w_dir * L_dir

* ``L_focal``: sigmoid focal loss (``alpha``, ``gamma``) over positive and negative anchors (ignored ones
  excluded);
* ``L_smoothL1``: smooth-L1 with ``beta = 1 / sigma^2`` over the 7 residuals of the positive anchors, the angle
  residual sin-encoded as in SECOND: channel 7 of prediction / target becomes ``sin(p) cos(t)`` /
  ``cos(p) sin(t)``, whose difference is ``sin(p - t)``;
* ``L_dir``: cross-entropy of the direction bins over the positive anchors.

Every term is summed over anchors with weight ``1 / max(#positives of the sample, 1)`` and averaged over the
batch. Total: ``L = L_CR + fine_weight * L_FR`` (TANet's ``L_total = L_CR + lambda L_FR``).

With an IoU branch (``preds["iou_fine"]``, IoU-aware scoring; not in the thesis) the fine stage adds
``iou_weight * L_iou``: binary cross-entropy of the predicted IoU logit against the 3D IoU of the fine box with its
pedestrian (a soft target in [0, 1]), over the FR positives, normalised like the other terms.
"""
from __future__ import annotations

from typing import Dict, Tuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from runtime.detector3d import IOU_OUTPUT

__all__ = ["sigmoid_focal_loss", "add_sin_difference", "smooth_l1", "TANetLoss"]


def sigmoid_focal_loss(logits: Tensor, targets: Tensor, alpha: float, gamma: float) -> Tensor:
    """Elementwise focal loss ``-alpha_t (1 - p_t)^gamma log(p_t)`` (Lin et al. 2017).

    ``logits``, ``targets`` (0/1 floats) of the same shape -> same shape.
    """
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1.0 - p) * (1.0 - targets)
    alpha_t = alpha * targets + (1.0 - alpha) * (1.0 - targets)
    return alpha_t * (1.0 - p_t) ** gamma * ce


def add_sin_difference(pred: Tensor, target: Tensor) -> Tuple[Tensor, Tensor]:
    """SECOND's angle encoding: replace channel 7 by ``sin(p) cos(t)`` and ``cos(p) sin(t)``.

    ``(..., 7)``, ``(..., 7)`` -> same shapes; the channel-7 difference is then ``sin(p - t)``.
    """
    p, t = pred[..., 6:7], target[..., 6:7]
    pred = torch.cat([pred[..., :6], torch.sin(p) * torch.cos(t)], dim=-1)
    target = torch.cat([target[..., :6], torch.cos(p) * torch.sin(t)], dim=-1)
    return pred, target


def smooth_l1(diff: Tensor, sigma: float) -> Tensor:
    """Elementwise smooth-L1 of ``diff`` with ``beta = 1 / sigma^2``: ``0.5 x^2 / beta`` if ``|x| < beta``, else
    ``|x| - 0.5 beta``."""
    beta = 1.0 / (sigma * sigma)
    a = diff.abs()
    return torch.where(a < beta, 0.5 * a * a / beta, a - 0.5 * beta)


class TANetLoss(nn.Module):
    """CR + lambda * FR loss. All weights are explicit constructor arguments (thesis values in the signature).

    ``forward(preds, targets)``: ``preds`` the dict of :class:`models.tanet.detector.TANetPed` (``cls`` ``(B, A)``,
    ``box`` ``(B, A, 7)``, ``dir`` ``(B, A, bins)`` and the ``_fine`` versions); ``targets`` the dict of
    :func:`models.tanet.targets.build_targets` (``labels`` ``(B, A)``, ``box`` ``(B, A, 7)``, ``dir`` ``(B, A)`` and
    ``_fine``). Returns a dict of scalars: ``loss`` (total, to back-propagate), ``loss_cr``, ``loss_fr`` and the
    unweighted terms ``cls``, ``box``, ``dir``, ``cls_fine``, ``box_fine``, ``dir_fine`` (for logging), plus
    ``num_pos`` / ``num_pos_fine`` (mean positives per sample).
    """

    def __init__(self, *, focal_alpha: float = 0.25, focal_gamma: float = 2.0, smooth_l1_sigma: float = 3.0,
                 cls_weight: float = 1.0, box_weight: float = 2.0, dir_weight: float = 0.2,
                 fine_weight: float = 1.0, iou_weight: float = 1.0) -> None:
        super().__init__()
        self.focal_alpha = focal_alpha
        self.focal_gamma = focal_gamma
        self.smooth_l1_sigma = smooth_l1_sigma
        self.cls_weight = cls_weight
        self.box_weight = box_weight
        self.dir_weight = dir_weight
        self.fine_weight = fine_weight
        self.iou_weight = iou_weight

    def stage(self, cls: Tensor, box: Tensor, dir_logits: Tensor, labels: Tensor, box_t: Tensor,
              dir_t: Tensor) -> Dict[str, Tensor]:
        """One stage's terms: ``cls`` ``(B, A)``, ``box`` ``(B, A, 7)``, ``dir_logits`` ``(B, A, K)``, ``labels``
        ``(B, A)``, ``box_t`` ``(B, A, 7)``, ``dir_t`` ``(B, A)`` -> dict ``cls``, ``box``, ``dir``, ``total``,
        ``num_pos`` (scalars)."""
        B = cls.shape[0]
        pos = (labels == 1).to(cls.dtype)
        care = (labels >= 0).to(cls.dtype)
        num_pos = pos.sum(dim=1, keepdim=True)
        norm = num_pos.clamp_min(1.0)
        cls_loss = (sigmoid_focal_loss(cls, pos, self.focal_alpha, self.focal_gamma) * care / norm).sum() / B
        p, t = add_sin_difference(box, box_t.to(box.dtype))
        box_loss = (smooth_l1(p - t, self.smooth_l1_sigma).sum(dim=-1) * pos / norm).sum() / B
        ce = F.cross_entropy(dir_logits.reshape(-1, dir_logits.shape[-1]), dir_t.reshape(-1).long(),
                             reduction="none").view_as(pos)
        dir_loss = (ce * pos / norm).sum() / B
        total = self.cls_weight * cls_loss + self.box_weight * box_loss + self.dir_weight * dir_loss
        return {"cls": cls_loss, "box": box_loss, "dir": dir_loss, "total": total, "num_pos": num_pos.mean()}

    @staticmethod
    def iou_term(iou_logits: Tensor, iou_t: Tensor, labels: Tensor) -> Tensor:
        """IoU-branch loss: ``iou_logits`` ``(B, A)``, targets ``(B, A)`` in [0, 1], FR ``labels`` ``(B, A)`` ->
        scalar (BCE over the positives, ``1 / max(#positives, 1)`` per sample, batch mean)."""
        pos = (labels == 1).to(iou_logits.dtype)
        norm = pos.sum(dim=1, keepdim=True).clamp_min(1.0)
        bce = F.binary_cross_entropy_with_logits(iou_logits, iou_t.to(iou_logits.dtype), reduction="none")
        return (bce * pos / norm).sum() / iou_logits.shape[0]

    def forward(self, preds: Dict[str, Tensor], targets: Dict[str, Tensor]) -> Dict[str, Tensor]:
        """See the class docstring."""
        cr = self.stage(preds["cls"], preds["box"], preds["dir"], targets["labels"], targets["box"], targets["dir"])
        fr = self.stage(preds["cls_fine"], preds["box_fine"], preds["dir_fine"], targets["labels_fine"],
                        targets["box_fine"], targets["dir_fine"])
        terms = {}
        if IOU_OUTPUT in preds:
            terms[IOU_OUTPUT] = self.iou_term(preds[IOU_OUTPUT], targets[IOU_OUTPUT], targets["labels_fine"])
            fr["total"] = fr["total"] + self.iou_weight * terms[IOU_OUTPUT]
        out = {"loss": cr["total"] + self.fine_weight * fr["total"], "loss_cr": cr["total"], "loss_fr": fr["total"]}
        for k in ("cls", "box", "dir"):
            out[k] = cr[k]
            out[f"{k}_fine"] = fr[k]
        out.update(terms)
        out["num_pos"] = cr["num_pos"]
        out["num_pos_fine"] = fr["num_pos"]
        return out
