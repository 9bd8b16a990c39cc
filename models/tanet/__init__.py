"""TANet-ped: pillar-based TANet (Liu et al., AAAI 2020) for pedestrians on the Jackal's Ouster OS1-64.

Modules (one job each): :mod:`.attention` (triple attention + PFN: the pillar feature net), :mod:`.pillar_net`
(masked max / BatchNorm, PFN layer), :mod:`.scatter`, :mod:`.backbone` (coarse RPN), :mod:`.psa` (pyramid
sampling aggregation), :mod:`.heads`, :mod:`.detector` (:class:`TANetPed`, export wrapper, :func:`predict`),
:mod:`.targets` (numpy target assignment, CR and FR), :mod:`.loss`, :mod:`.batching` (point cloud -> input
tensors), :mod:`.arch` (network widths), :mod:`.build` (from ``TANetPedConfig``).
"""
from .arch import TANetArch
from .batching import PillarBatch, PillarSample, collate_samples, prepare_sample
from .build import (build_anchor_spec, build_anchors, build_assigner, build_grid, build_postprocess_params,
                    build_tanet_from_config)
from .detector import IOU_OUTPUT, OUTPUT_NAMES, TANetPed, TANetPedExport, predict
from .loss import TANetLoss
from .targets import AssignedTargets, TargetAssigner, assign_targets, build_targets, compact_targets, fine_targets

__all__ = [
    "TANetArch", "TANetPed", "TANetPedExport", "OUTPUT_NAMES", "IOU_OUTPUT", "predict", "TANetLoss",
    "AssignedTargets", "TargetAssigner", "assign_targets", "fine_targets", "build_targets", "compact_targets",
    "PillarBatch", "PillarSample", "collate_samples", "prepare_sample",
    "build_grid", "build_anchor_spec", "build_anchors", "build_tanet_from_config", "build_postprocess_params",
    "build_assigner",
]
