"""TANet-ped: the detector composed of the stacked triple attention, scatter, backbone, PSA and the heads."""
from __future__ import annotations

import contextlib
from typing import ContextManager, Dict, List, Tuple

import numpy as np
import torch
from torch import Tensor, nn

from runtime.box_coding import decode_boxes
from runtime.detector3d import IOU_OUTPUT, OUTPUT_NAMES
from runtime.postprocess3d import PostProcess3DParams, postprocess_3d

from .arch import TANetArch
from .attention import StackedTripleAttention
from .backbone import CoarseBackbone
from .heads import AnchorHead
from .psa import PyramidSamplingAggregation
from .scatter import PillarScatter

__all__ = ["OUTPUT_NAMES", "IOU_OUTPUT", "TANetPed", "TANetPedExport", "predict"]

# The keys of TANetPed.forward, in the order TANetPedExport returns them, are the exported graph's output names:
# OUTPUT_NAMES, then IOU_OUTPUT for a model with an IoU branch. Their home is runtime.detector3d, which reads them.


def _full_precision(device_type: str) -> ContextManager[None]:
    """Autocast switched off inside, where it is on; a no-op otherwise (so tracing and ONNX export are unchanged)."""
    if torch.is_autocast_enabled(device_type):
        return torch.autocast(device_type, enabled=False)
    return contextlib.nullcontext()


class TANetPed(nn.Module):
    """TANet (pillar variant) for one class, pedestrians.

    Args:
        nx, ny: pillar grid size (``runtime.voxelize.PillarGrid.nx / .ny``); multiples of ``arch.block_stride``.
        num_points: ``T = max_points_per_pillar`` (the TA point-wise FCs act along it).
        num_anchors: ``R`` anchors (rotations) per output cell.
        arch: layer widths and depths.

    ``forward(features (P, T, 10), mask (P, T) bool, means (P, 3), coords (P, 3) (batch_idx, iy, ix),
    batch_size) -> dict`` of ``cls`` ``(B, A)``, ``box`` ``(B, A, 7)``, ``dir`` ``(B, A, bins)`` (coarse
    regression, relative to the anchors) and ``cls_fine``, ``box_fine``, ``dir_fine`` (fine regression, box
    residuals relative to the decoded coarse boxes), ``A = ny_out * nx_out * R`` in the order of
    ``runtime.anchors.make_anchors(grid, spec, stride=arch.total_stride).reshape(-1, 7)``; with
    ``arch.iou_branch`` also ``iou_fine`` ``(B, A)``, the fine boxes' predicted 3D IoU (logits).
    """

    def __init__(self, nx: int, ny: int, num_points: int, num_anchors: int, arch: TANetArch) -> None:
        super().__init__()
        if nx % arch.block_stride or ny % arch.block_stride:
            raise ValueError(f"TANetPed: grid {ny} x {nx} must be divisible by the backbone stride {arch.block_stride}")
        self.arch = arch
        self.nx, self.ny, self.num_points, self.num_anchors = int(nx), int(ny), int(num_points), int(num_anchors)
        a = arch
        self.pillar_net = StackedTripleAttention(a.decorated_channels, a.ta_boost_channels, a.pillar_channels,
                                                 num_points, a.ta_reduction, a.bn_eps, a.bn_momentum)
        self.scatter = PillarScatter(nx, ny)
        self.backbone = CoarseBackbone(a.pillar_channels, a.layer_nums, a.layer_strides, a.num_filters,
                                       a.upsample_strides, a.upsample_filters, a.bn_eps, a.bn_momentum)
        self.coarse_head = AnchorHead(self.backbone.out_channels, num_anchors, a.num_dir_bins, a.cls_prior)
        self.psa = PyramidSamplingAggregation(a.num_filters, a.layer_strides, a.upsample_strides, a.upsample_filters,
                                              a.psa_reduce_channels, a.bn_eps, a.bn_momentum)
        self.fine_head = AnchorHead(self.psa.out_channels, num_anchors, a.num_dir_bins, a.cls_prior, a.iou_branch)

    @property
    def output_names(self) -> Tuple[str, ...]:
        """The keys of :meth:`forward`'s dict in export order: :data:`OUTPUT_NAMES` (+ :data:`IOU_OUTPUT`)."""
        return OUTPUT_NAMES + ((IOU_OUTPUT,) if self.arch.iou_branch else ())

    @property
    def output_stride(self) -> int:
        """Pillars per output cell: the ``stride`` to pass to ``runtime.anchors.make_anchors``."""
        return self.arch.total_stride

    def bev_features(self, features: Tensor, mask: Tensor, means: Tensor, coords: Tensor,
                     batch_size: int) -> Tensor:
        """The pseudo-image ``(B, pillar_channels, ny, nx)`` (stacked TA + scatter), float32 under autocast."""
        with _full_precision(features.device.type):
            pillars = self.pillar_net(features.float(), mask, means.float())
        return self.scatter(pillars, coords, batch_size)

    def forward(self, features: Tensor, mask: Tensor, means: Tensor, coords: Tensor,
                batch_size: int) -> Dict[str, Tensor]:
        """See the class docstring."""
        canvas = self.bev_features(features, mask, means, coords, batch_size)
        coarse_feat, blocks = self.backbone(canvas)
        fine_feat = self.psa(coarse_feat, blocks)
        out = {k: v.float() for k, v in self.coarse_head(coarse_feat).items()}
        out.update({f"{k}_fine": v.float() for k, v in self.fine_head(fine_feat).items()})
        return out


class TANetPedExport(nn.Module):
    """Tensor-in / tuple-out boundary for tracing/ONNX export, batch size fixed at construction.

    ``forward(features, mask, means, coords)`` -> the tensors of ``model.output_names`` in that order.
    """

    def __init__(self, model: TANetPed, batch_size: int = 1) -> None:
        super().__init__()
        self.model = model
        self.batch_size = int(batch_size)

    def forward(self, features: Tensor, mask: Tensor, means: Tensor, coords: Tensor) -> Tuple[Tensor, ...]:
        """``(P, T, 10)``, ``(P, T)``, ``(P, 3)``, ``(P, 3)`` -> 6 (7) tensors (see :class:`TANetPed`)."""
        out = self.model(features, mask, means, coords, self.batch_size)
        return tuple(out[k] for k in self.model.output_names)


def predict(preds: Dict[str, Tensor], anchors: np.ndarray,
            params: PostProcess3DParams) -> List[Tuple[np.ndarray, np.ndarray]]:
    """Detections per sample from the fine outputs (``runtime.postprocess3d.postprocess_3d``).

    The coarse residuals are decoded against ``anchors`` ``(A, 7)``; those coarse boxes are the anchors of the
    fine residuals, whose logits give the scores and whose direction bins fix the heading.

    Returns:
        per sample ``(boxes (K, 7) float32, scores (K,) float32)``, by descending score.
    """
    anchors = np.asarray(anchors, dtype=np.float32).reshape(-1, 7)
    keys = ("box", "cls_fine", "box_fine", "dir_fine") + ((IOU_OUTPUT,) if IOU_OUTPUT in preds else ())
    np_out = {k: preds[k].detach().float().cpu().numpy() for k in keys}
    results = []
    for b in range(np_out["box"].shape[0]):
        with np.errstate(over="ignore", invalid="ignore"):
            coarse = decode_boxes(np_out["box"][b], anchors)
        iou = np_out[IOU_OUTPUT][b] if IOU_OUTPUT in np_out else None
        results.append(postprocess_3d(np_out["cls_fine"][b], np_out["box_fine"][b], np_out["dir_fine"][b],
                                      coarse, params, iou))
    return results
