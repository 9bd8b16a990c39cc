"""Architecture hyper-parameters of TANet-ped (layer widths and depths), separate from the data config.

:class:`configs.schema.TANetPedConfig` owns everything about the data (grid, pillar limits, anchors, IoU
thresholds); :class:`TANetArch` owns only the network's shape. Its defaults are the values of the TANet paper's
pillar variant (PointPillars/SECOND RPN widths 64/128/256 with 3/5/5 layers, 64-d boosted TA features,
reduction ratio 8, PSA bottleneck reduction 32) except ``layer_strides``, which is ``(1, 2, 2)`` so that the
output map keeps the 0.20 m pillar resolution (100 x 100 cells) for the small pedestrian grid. Nothing here is
tuned; tests and CPU runs pass smaller widths explicitly (:meth:`TANetArch.small`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

__all__ = ["TANetArch"]


@dataclass(frozen=True)
class TANetArch:
    """Network shape of :class:`models.tanet.detector.TANetPed`.

    Attributes:
        decorated_channels: Channels of the decorated point features (``runtime.voxelize.decorate``: 10).
        ta_boost_channels: Width of the boosted features of the stacked triple attention (paper: 64).
        ta_reduction: Reduction ratio ``r`` of the point-/channel-wise attention FCs (paper: 8).
        pillar_channels: Output width of the PFN layer = input width of the backbone (64).
        layer_nums: Extra 3x3 conv layers per backbone block (after the strided one).
        layer_strides: Stride of each backbone block (``(1, 2, 2)``: output stays at pillar resolution).
        num_filters: Channels of each backbone block.
        upsample_strides: Upsampling factor of each block back to the output resolution.
        upsample_filters: Channels of every upsampled branch (uniform: PSA adds branches elementwise).
        psa_reduce_channels: Bottleneck width inside PSA's receptive-field blocks (paper code: 32).
        num_dir_bins: Direction-classifier bins per anchor (2: heading and heading + pi).
        bn_eps: BatchNorm epsilon (SECOND/PointPillars: 1e-3).
        bn_momentum: BatchNorm momentum (SECOND/PointPillars: 0.01).
        cls_prior: Initial foreground probability of the classification heads (RetinaNet / SECOND: 0.01).
        iou_branch: The fine head also predicts, per anchor, the 3D IoU of its box with the pedestrian it fits
            (a logit; IoU-aware scoring, ``detector.iou_score_alpha``). Not in the paper: off by default.
    """

    decorated_channels: int = 10
    ta_boost_channels: int = 64
    ta_reduction: int = 8
    pillar_channels: int = 64
    layer_nums: Tuple[int, int, int] = (3, 5, 5)
    layer_strides: Tuple[int, int, int] = (1, 2, 2)
    num_filters: Tuple[int, int, int] = (64, 128, 256)
    upsample_strides: Tuple[int, int, int] = (1, 2, 4)
    upsample_filters: int = 128
    psa_reduce_channels: int = 32
    num_dir_bins: int = 2
    bn_eps: float = 1e-3
    bn_momentum: float = 0.01
    cls_prior: float = 0.01
    iou_branch: bool = False

    def __post_init__(self) -> None:
        for name in ("layer_nums", "layer_strides", "num_filters", "upsample_strides"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"TANetArch.{name}={getattr(self, name)!r}: expected 3 values (one per block)")
        strides = 1
        factors = []
        for s, u in zip(self.layer_strides, self.upsample_strides):
            strides *= s
            if strides % u:
                raise ValueError(f"TANetArch.upsample_strides={self.upsample_strides!r}: must divide the cumulative "
                                 f"block strides of {self.layer_strides!r}")
            factors.append(strides // u)
        if len(set(factors)) != 1:
            raise ValueError(f"TANetArch: every block must come back to the same resolution; cumulative strides of "
                             f"{self.layer_strides!r} over upsample_strides {self.upsample_strides!r} give {factors}")
        if not 0.0 < self.cls_prior < 1.0:
            raise ValueError(f"TANetArch.cls_prior={self.cls_prior!r}: must be in (0, 1)")

    @property
    def total_stride(self) -> int:
        """Output cell size in pillars (1 with the default strides): ``prod(layer_strides) / upsample_strides[-1]``."""
        s = self.layer_strides[0] * self.layer_strides[1] * self.layer_strides[2]
        return s // self.upsample_strides[2]

    @property
    def block_stride(self) -> int:
        """Pillar-grid sizes must be divisible by this (``prod(layer_strides)``) so upsampling lands exactly."""
        return self.layer_strides[0] * self.layer_strides[1] * self.layer_strides[2]

    @classmethod
    def small(cls, width: int = 16) -> "TANetArch":
        """A narrow variant for CPU tests: every width scaled to ``width`` (block widths w, 2w, 4w; 1/2/2 layers)."""
        return cls(ta_boost_channels=width, pillar_channels=width, layer_nums=(1, 2, 2),
                   num_filters=(width, 2 * width, 4 * width), upsample_filters=2 * width,
                   psa_reduce_channels=max(width // 2, 4))
