"""Builders from the config dataclass (:class:`configs.schema.TANetPedConfig`) to the model and its numpy parts.

Every data parameter is read from the config (its one home); the network shape comes from
:class:`models.tanet.arch.TANetArch`. The post-processing limits and the direction coding
(``pre_nms_top_k``, ``max_detections``, ``dir_offset``) are not in ``TANetPedConfig`` yet, so
:func:`build_postprocess_params` takes them explicitly and :func:`build_assigner` reads the direction coding
from the resulting :class:`runtime.postprocess3d.PostProcess3DParams`: targets and decoding cannot disagree.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from configs.schema import TANetPedConfig
from runtime.anchors import AnchorSpec, make_anchors
from runtime.postprocess3d import PostProcess3DParams
from runtime.voxelize import PillarGrid

from .arch import TANetArch
from .detector import TANetPed
from .targets import TargetAssigner

__all__ = ["build_grid", "build_anchor_spec", "build_anchors", "build_tanet_from_config",
           "build_postprocess_params", "build_assigner"]


def build_grid(cfg: TANetPedConfig) -> PillarGrid:
    """The pillar grid of ``cfg`` (0.2 x 0.2 x 3.0 m pillars, +-10 m: 100 x 100 cells by default)."""
    return PillarGrid(voxel_size=tuple(cfg.voxel_size), point_cloud_range=tuple(cfg.point_cloud_range),
                      max_points_per_pillar=cfg.max_points_per_pillar, max_pillars=cfg.max_pillars,
                      point_sampling=cfg.point_sampling)


def build_anchor_spec(cfg: TANetPedConfig) -> AnchorSpec:
    """The pedestrian anchor (size, rotations, z centre on the floor below the low sensor)."""
    return AnchorSpec(size_lwh=(cfg.anchor.l, cfg.anchor.w, cfg.anchor.h), rotations=tuple(cfg.anchor.rotations),
                      z_centre=cfg.anchor_z_centre)


def build_anchors(cfg: TANetPedConfig, arch: Optional[TANetArch] = None) -> np.ndarray:
    """``(A, 7)`` float32 anchors in the head's output order (``A = ny * nx * R``)."""
    arch = arch or TANetArch()
    return make_anchors(build_grid(cfg), build_anchor_spec(cfg), stride=arch.total_stride).reshape(-1, 7)


def build_tanet_from_config(cfg: TANetPedConfig, arch: Optional[TANetArch] = None) -> TANetPed:
    """:class:`TANetPed` for the grid, pillar size and anchors of ``cfg`` (``arch``: default paper widths)."""
    grid = build_grid(cfg)
    return TANetPed(nx=grid.nx, ny=grid.ny, num_points=cfg.max_points_per_pillar,
                    num_anchors=len(cfg.anchor.rotations), arch=arch or TANetArch())


def build_postprocess_params(cfg: TANetPedConfig, *, pre_nms_top_k: int, max_detections: int, dir_offset: float,
                             num_dir_bins: int) -> PostProcess3DParams:
    """Post-processing parameters: score threshold, NMS and voting IoU, IoU-aware scoring from ``cfg``, the rest
    explicit."""
    return PostProcess3DParams(score_threshold=cfg.score_threshold, nms_iou=cfg.nms_iou,
                               pre_nms_top_k=pre_nms_top_k, max_detections=max_detections,
                               dir_offset=dir_offset, num_dir_bins=num_dir_bins, vote_iou=cfg.vote_iou,
                               iou_alpha=cfg.iou_score_alpha)


def build_assigner(cfg: TANetPedConfig, post: PostProcess3DParams) -> TargetAssigner:
    """Target assigner: IoU thresholds from ``cfg``, direction coding from ``post`` (the decoding side)."""
    return TargetAssigner(matched_threshold=cfg.matched_threshold, unmatched_threshold=cfg.unmatched_threshold,
                          dir_offset=post.dir_offset, num_dir_bins=post.num_dir_bins)
