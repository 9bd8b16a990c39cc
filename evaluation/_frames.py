"""Frame alignment shared by the evaluation modules: ground truth and predictions keyed by frame id."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Sequence, Tuple, Union

__all__ = ["FrameAlignment", "align_frames", "as_frame_dict", "nan_to_none", "export_and_split"]

log = logging.getLogger(__name__)

Frames = Union[Mapping[int, Any], Sequence[Any]]


def as_frame_dict(frames: Frames) -> Dict[int, Any]:
    """A mapping ``{frame id: frame}`` as is (keys made ``int``); a sequence is indexed ``0 .. n-1``."""
    if isinstance(frames, Mapping):
        return {int(k): v for k, v in frames.items()}
    return dict(enumerate(frames))


@dataclass
class FrameAlignment:
    """Which frames are evaluated and what was wrong with the input.

    Attributes:
        frames: the evaluated frame ids: those of the ground truth, ascending.
        skipped_pred_frames: predicted frame ids absent from the ground truth (not evaluated).
        frames_without_predictions: ground-truth frames with no prediction entry (scored as empty).
        missing_gt_frames: ids missing between the first and last ground-truth frame (gaps in the sequence).
    """

    frames: List[int]
    skipped_pred_frames: List[int] = field(default_factory=list)
    frames_without_predictions: int = 0
    missing_gt_frames: List[int] = field(default_factory=list)

    def to_dict(self) -> Dict[str, Any]:
        return {"frames": len(self.frames), "skipped_pred_frames": len(self.skipped_pred_frames),
                "frames_without_predictions": self.frames_without_predictions,
                "missing_gt_frames": len(self.missing_gt_frames)}


def align_frames(gt: Frames, pred: Frames, what: str = "sequence") -> Tuple[Dict[int, Any], Dict[int, Any],
                                                                             FrameAlignment]:
    """Key both sides by frame id; warn about (and count) predicted frames without ground truth, gaps in the
    ground-truth frame ids and an empty prediction set. Returns ``(gt, pred, alignment)``."""
    g, p = as_frame_dict(gt), as_frame_dict(pred)
    frames = sorted(g)
    skipped = sorted(set(p) - set(g))
    if skipped:
        log.warning("%s: %d predicted frame(s) not in the ground truth skipped (e.g. %s)", what, len(skipped),
                    skipped[:5])
    missing = sorted(set(range(frames[0], frames[-1] + 1)) - set(frames)) if frames else []
    if missing:
        log.warning("%s: %d frame id(s) missing from the ground truth (e.g. %s): not evaluated", what,
                    len(missing), missing[:5])
    without = sum(1 for f in frames if f not in p)
    if frames and not set(p) & set(frames):
        log.warning("%s: no predictions for any of the %d ground-truth frames: recall will be 0", what, len(frames))
    return g, p, FrameAlignment(frames, skipped, without, missing)


def nan_to_none(obj: Any) -> Any:
    """Recursively replace float NaN / inf by None (strict JSON has neither)."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, Mapping):
        return {k: nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [nan_to_none(v) for v in obj]
    return obj


def export_and_split(export_dir: Any, split_dir: Any) -> Tuple[Any, Any]:
    """The exported TANet-ped (``runtime.detector3d.Detector3D`` of ``export_dir/tanet_ped.onnx``) and the
    labelled frames of ``split_dir`` (``datasets.lidar_dataset.RobotSequenceSource`` over its robot-format
    sequences); FileNotFoundError naming the missing file or folder."""
    from pathlib import Path

    from datasets.lidar_dataset import RobotSequenceSource
    from datasets.robot_format import list_sequences
    from runtime.detector3d import Detector3D

    export_dir, split_dir = Path(export_dir), Path(split_dir)
    onnx = export_dir / "tanet_ped.onnx"
    if not onnx.is_file():
        raise FileNotFoundError(f"{onnx}: no exported TANet-ped (run export.py)")
    seqs = [split_dir / s for s in list_sequences(split_dir)]
    if not seqs:
        raise FileNotFoundError(f"{split_dir}: no robot-format sequence")
    return Detector3D.from_onnx(onnx), RobotSequenceSource(seqs, split_dir.name, split_dir)
