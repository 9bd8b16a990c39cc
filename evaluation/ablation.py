"""The cheap stages of the pipeline (fusion, world frame, tracking) re-run on cached detector outputs.

``eval.py`` runs the ONNX detectors and the 2D-to-3D conversion once per frame (:mod:`evaluation.run_eval`) and
keeps, per frame, a :class:`CachedFrame`: the LiDAR detector's boxes (at the evaluation's lowered score floor),
the lifted camera boxes, the pose and the timestamp. :func:`replay` then redoes what
:meth:`runtime.pipeline.Pipeline.step` does after the detectors (score threshold, :func:`runtime.fusion.fuse`,
:class:`runtime.tracker.Tracker`) for one :class:`AblationRow`: a modality choice plus overrides of the
``runtime.fusion`` / ``runtime.tracker`` sections. With the default row (both modalities, no overrides) it
reproduces the pipeline's fused boxes and tracks exactly (a test checks it).

Frames and units as in :mod:`runtime.pipeline`: detector and fused boxes in the LiDAR frame, the tracker in the
world frame (``pose`` = ``T_world_from_lidar``); :class:`ReplayFrame` gives the tracks back in the LiDAR frame.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from runtime.boxes import BOX_DIM, transform_boxes
from runtime.fusion import FusionParams, fuse, lidar_only_fusion
from runtime.tracker import Tracker, TrackerParams
from runtime.transforms import invert_se3

__all__ = ["CachedFrame", "ReplayFrame", "AblationRow", "default_rows", "lidar_only_fusion", "replay",
           "tracks_to_lidar"]


def _empty(n: int = BOX_DIM) -> np.ndarray:
    return np.zeros((0, n))


@dataclass
class CachedFrame:
    """What the ablation needs of one evaluated frame.

    Attributes:
        index: frame position in its sequence (the metrics' frame id).
        timestamp: s. pose: ``T_world_from_lidar`` 4 x 4.
        camera_input: the camera branch had input this frame (an image and a depth image of some camera).
        lidar_boxes, lidar_scores: LiDAR detector output (LiDAR frame) at the evaluation's score floor, *before*
            ``runtime.lidar_score_threshold``; ``None`` when the LiDAR branch did not run.
        camera_boxes, camera_scores: the lifted camera boxes (LiDAR frame), ``None`` when the camera branch did
            not run this frame.
    """

    index: int
    timestamp: float
    pose: np.ndarray
    camera_input: bool
    lidar_boxes: Optional[np.ndarray] = None
    lidar_scores: Optional[np.ndarray] = None
    camera_boxes: Optional[np.ndarray] = None
    camera_scores: Optional[np.ndarray] = None


@dataclass
class ReplayFrame:
    """Output of one replayed frame: fused boxes (LiDAR frame) and scores, tracks (LiDAR frame)."""

    fused_boxes: np.ndarray
    fused_scores: np.ndarray
    track_ids: np.ndarray
    track_boxes: np.ndarray
    track_scores: np.ndarray


@dataclass(frozen=True)
class AblationRow:
    """One ablation setting: which modalities feed the fusion, and overrides of ``runtime.fusion`` /
    ``runtime.tracker`` (field -> value)."""

    name: str
    lidar: bool = True
    camera: bool = True
    fusion: Mapping[str, Any] = field(default_factory=dict)
    tracker: Mapping[str, Any] = field(default_factory=dict)
    group: str = "modality"


def default_rows(n_terms: Sequence[int] = (3, 5, 7)) -> List[AblationRow]:
    """The thesis ablation: modalities, the thesis tracker's ``n_term`` x mode, each fusion rule switched off in
    turn."""
    rows = [AblationRow("LiDAR only", camera=False), AblationRow("RGB-D only", lidar=False), AblationRow("fused")]
    for mode in ("3d", "2d"):  # the thesis tracker's variants, whatever tracker the export has
        for n in n_terms:
            thesis = TrackerParams.thesis(n_term=n, mode=mode, metric=f"iou_{mode}").to_dict()
            rows.append(AblationRow(f"tracker {mode.upper()} n_term={n}", tracker=thesis, group="tracker"))
    for rule in ("duplicates", "collisions", "lidar_range", "camera_suppression"):
        rows.append(AblationRow(f"no {rule.replace('_', ' ')}", fusion={f"enable_{rule}": False}, group="fusion"))
    return rows


def tracks_to_lidar(tracks: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ids, boxes (N, 7) LiDAR frame, confidences)`` of world-frame tracks (:data:`runtime.tracker.TRACK_DTYPE`)."""
    if len(tracks) == 0:
        return np.zeros(0, np.int64), _empty(), np.zeros(0)
    boxes = transform_boxes(invert_se3(np.asarray(pose, np.float64)), np.asarray(tracks["box"], np.float64))
    return np.asarray(tracks["id"], np.int64), boxes, np.asarray(tracks["confidence"], np.float64)


def _merged(section: Mapping[str, Any], overrides: Mapping[str, Any]) -> Dict[str, Any]:
    out = copy.deepcopy(dict(section))
    out.update(overrides)
    return out


def replay(frames: Sequence[CachedFrame], runtime_cfg: Mapping[str, Any], row: AblationRow,
           camera_gap_lidar_only: bool = True) -> List[ReplayFrame]:
    """Fusion + tracking of one sequence's cached frames for ``row`` (a fresh tracker per call).

    Args:
        frames: the sequence's frames in time order.
        runtime_cfg: the ``runtime`` section (an export's ``runtime.json``): ``lidar_score_threshold``,
            ``fusion``, ``tracker``.
        row: modalities and overrides.
        camera_gap_lidar_only: on frames without camera input, fuse as the LiDAR-only pipeline
            (:func:`lidar_only_fusion`); the live run in :mod:`evaluation.run_eval` does the same.
    """
    full = FusionParams.from_dict(_merged(runtime_cfg["fusion"], row.fusion))
    camera_branch = any(fr.camera_boxes is not None for fr in frames)
    if not (row.camera and camera_branch):
        full = lidar_only_fusion(full)  # the pipeline's LiDAR-only mode
    gap = lidar_only_fusion(full) if camera_gap_lidar_only else full
    tracker = Tracker.from_config(_merged(runtime_cfg["tracker"], row.tracker))
    thr = float(runtime_cfg["lidar_score_threshold"])
    out: List[ReplayFrame] = []
    for fr in frames:
        lb = ls = cb = cs = None
        if row.lidar and fr.lidar_boxes is not None:
            keep = fr.lidar_scores >= thr
            lb, ls = fr.lidar_boxes[keep], fr.lidar_scores[keep]
        if row.camera and fr.camera_boxes is not None:
            cb, cs = fr.camera_boxes, fr.camera_scores
        params = full if (fr.camera_input or not (row.camera and camera_branch)) else gap
        fused = fuse(lb, ls, cb, cs, params, fr.pose)
        tracks = tracker.step(fused.boxes_world, fused.scores, fr.timestamp)
        ids, tb, tsc = tracks_to_lidar(tracks, fr.pose)
        out.append(ReplayFrame(fused.boxes, fused.scores, ids, tb, tsc))
    return out
