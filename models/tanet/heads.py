"""Anchor heads: per-anchor classification, box residuals and direction bins from a BEV feature map.

The same head class serves the coarse regression (CR, on the backbone's coarse map) and the fine regression
(FR, on the PSA map). Output anchor order is ``(iy, ix, r)`` flattened, i.e. the order of
``runtime.anchors.make_anchors(grid, spec).reshape(-1, 7)``.
"""
from __future__ import annotations

import math
from typing import Dict

from torch import Tensor, nn

__all__ = ["to_anchor_major", "AnchorHead"]


def to_anchor_major(x: Tensor, per_anchor: int) -> Tensor:
    """``(B, R * K, H, W)`` conv output -> ``(B, H * W * R, K)`` with anchor index ``(iy * W + ix) * R + r``."""
    b = x.shape[0]
    return x.permute(0, 2, 3, 1).reshape(b, -1, per_anchor)


class AnchorHead(nn.Module):
    """1x1 conv heads for ``num_anchors`` anchors per cell (single class: pedestrian).

    ``(B, C, H, W)`` -> ``{"cls": (B, A), "box": (B, A, 7), "dir": (B, A, num_dir_bins)}``, ``A = H * W * R``;
    ``cls`` are logits, ``box`` residuals (thesis eq. 5.9) relative to this head's anchors, ``dir`` logits.
    The classification bias starts at ``-log((1 - prior) / prior)`` (RetinaNet/SECOND initialisation).
    """

    BOX_CODE_SIZE = 7

    def __init__(self, in_channels: int, num_anchors: int, num_dir_bins: int, cls_prior: float) -> None:
        super().__init__()
        self.num_dir_bins = num_dir_bins
        self.cls = nn.Conv2d(in_channels, num_anchors, 1)
        self.box = nn.Conv2d(in_channels, num_anchors * self.BOX_CODE_SIZE, 1)
        self.dir = nn.Conv2d(in_channels, num_anchors * num_dir_bins, 1)
        nn.init.constant_(self.cls.bias, -math.log((1.0 - cls_prior) / cls_prior))

    def forward(self, x: Tensor) -> Dict[str, Tensor]:
        """``(B, C, H, W)`` -> dict of ``(B, A)``, ``(B, A, 7)``, ``(B, A, num_dir_bins)``."""
        return {
            "cls": to_anchor_major(self.cls(x), 1)[..., 0],  # not squeeze(2): it exports as an ONNX If
            "box": to_anchor_major(self.box(x), self.BOX_CODE_SIZE),
            "dir": to_anchor_major(self.dir(x), self.num_dir_bins),
        }
