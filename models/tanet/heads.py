"""Anchor heads: per-anchor classification, box residuals and direction bins from a BEV feature map.

The same head class serves the coarse regression (CR, on the backbone's coarse map) and the fine regression
(FR, on the PSA map). Output anchor order is ``(iy, ix, r)`` flattened, i.e. the order of
``runtime.anchors.make_anchors(grid, spec).reshape(-1, 7)``.
"""
from __future__ import annotations

import math
from typing import Dict

import torch
from torch import Tensor, nn
from torch.nn import functional as F

__all__ = ["AnchorHead"]


class AnchorHead(nn.Module):
    """1x1 conv heads for ``num_anchors`` anchors per cell (single class: pedestrian).

    ``(B, C, H, W)`` -> ``{"cls": (B, A), "box": (B, A, 7), "dir": (B, A, num_dir_bins)}``, ``A = H * W * R``;
    ``cls`` are logits, ``box`` residuals (thesis eq. 5.9) relative to this head's anchors, ``dir`` logits; with
    ``iou_branch`` also ``"iou": (B, A)``, logits of the 3D IoU of each anchor's box with its pedestrian.
    The classification bias starts at ``-log((1 - prior) / prior)`` (RetinaNet/SECOND initialisation).

    The three heads are one 1x1 conv with ``R * (1 + 7 + num_dir_bins)`` output channels (cls, then box, then dir,
    then ``R`` IoU channels with ``iou_branch``), split after it: the same function as three convs, but one
    weight-gradient and one input-gradient pass in training instead of three (PyTorch runs a 1x1 conv of a small
    batch on one thread through its slow im2col path, with a zeroed ``(B, C, H, W)`` input gradient per conv). It is
    applied as a matrix product over the channels of the ``(B, H, W, C)`` view (``F.linear``), which gives the
    anchor-major layout without a permuted copy of the output when the input is channels-last, and stays on the fast
    GEMM path in training.
    Checkpoints of the three-conv layout (``cls.*``, ``box.*``, ``dir.*``) load into it.
    """

    BOX_CODE_SIZE = 7

    def __init__(self, in_channels: int, num_anchors: int, num_dir_bins: int, cls_prior: float,
                 iou_branch: bool = False) -> None:
        super().__init__()
        self.num_dir_bins = num_dir_bins
        self.iou_branch = bool(iou_branch)
        self.splits = (num_anchors, num_anchors * self.BOX_CODE_SIZE, num_anchors * num_dir_bins) + (
            (num_anchors,) if self.iou_branch else ())
        self.conv = nn.Conv2d(in_channels, sum(self.splits), 1)
        with torch.no_grad():
            self.conv.bias[:num_anchors] = -math.log((1.0 - cls_prior) / cls_prior)

    def forward(self, x: Tensor) -> Dict[str, Tensor]:
        """``(B, C, H, W)`` -> dict of ``(B, A)``, ``(B, A, 7)``, ``(B, A, num_dir_bins)`` (and ``(B, A)``)."""
        b = x.shape[0]
        y = F.linear(x.permute(0, 2, 3, 1), self.conv.weight.flatten(1), self.conv.bias)  # (B, H, W, R * K)
        parts = torch.split(y, self.splits, dim=-1)
        out = {
            "cls": parts[0].reshape(b, -1),
            "box": parts[1].reshape(b, -1, self.BOX_CODE_SIZE),
            "dir": parts[2].reshape(b, -1, self.num_dir_bins),
        }
        if self.iou_branch:
            out["iou"] = parts[3].reshape(b, -1)
        return out

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # type: ignore[no-untyped-def]
        """Accept the older three-conv layout: ``{cls,box,dir}.{weight,bias}`` concatenated into ``conv``."""
        for name in ("weight", "bias"):
            old = [f"{prefix}{h}.{name}" for h in ("cls", "box", "dir")]
            if f"{prefix}conv.{name}" not in state_dict and all(k in state_dict for k in old):
                state_dict[f"{prefix}conv.{name}"] = torch.cat([state_dict.pop(k) for k in old], dim=0)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
