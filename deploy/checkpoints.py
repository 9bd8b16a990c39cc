"""Find the checkpoints to export and rebuild the typed detector / dataset configs they were trained with."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Type, TypeVar

from configs.schema import DatasetConfig, TANetPedConfig, YoloPersonConfig

__all__ = ["TANET_NAMES", "YOLO_NAMES", "CheckpointError", "find_latest", "load", "load_weights",
           "detector_config", "dataset_config"]

log = logging.getLogger(__name__)

#: ``detector.name`` folders under ``${work_dir}/train/`` searched for each model.
TANET_NAMES = ("tanet_ped",)
YOLO_NAMES = ("yolo_person", "yolo_person_tiny")

_C = TypeVar("_C")


class CheckpointError(ValueError):
    """A checkpoint that cannot be exported; the message names the file."""


def find_latest(work_dir: str | Path, names: Sequence[str]) -> Tuple[Optional[Path], List[Path]]:
    """The newest (mtime) ``<work_dir>/train/<name>/*/last.pt`` over ``names``, and the folders searched."""
    folders = [Path(work_dir) / "train" / n for n in names]
    found = [p for f in folders for p in f.glob("*/last.pt") if p.is_file()]
    if not found:
        return None, folders
    return max(found, key=lambda p: (p.stat().st_mtime, str(p))), folders


def load(path: str | Path) -> Dict[str, Any]:
    """The trainer checkpoint at ``path`` (``weights_only``); CheckpointError naming it when unusable."""
    from training.checkpoint import load_checkpoint

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        ckpt = load_checkpoint(path)
    except Exception as e:  # torch raises several types for a torn or foreign file
        raise CheckpointError(f"{path}: cannot read the checkpoint: {e}") from e
    if not isinstance(ckpt.get("config"), dict) or "detector" not in ckpt["config"]:
        raise CheckpointError(f"{path}: the checkpoint holds no training config (key 'config.detector')")
    return ckpt


def load_weights(model: Any, ckpt: Dict[str, Any], path: str | Path, what: str) -> None:
    """Load the weights to export into ``model`` (strictly): the EMA weights when the run kept them
    (:func:`training.checkpoint.inference_weights`), else the trained ones; CheckpointError naming ``path`` when
    they do not fit ``what`` (the config's network)."""
    from training.checkpoint import inference_weights

    try:
        model.load_state_dict(inference_weights(ckpt))
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the config's {what}: {e}") from e
    log.info("%s: %s weights of step %s", path, "EMA" if ckpt.get("ema") else "trained", ckpt.get("step"))


def _structured(cls: Type[_C], values: Any, where: str) -> _C:
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), values))  # type: ignore[return-value]
    except Exception as e:
        raise CheckpointError(f"{where}: does not fit {cls.__name__}: {e}") from e


def detector_config(ckpt: Dict[str, Any], path: str | Path) -> TANetPedConfig | YoloPersonConfig:
    """The checkpoint's ``detector`` section as :class:`TANetPedConfig` or :class:`YoloPersonConfig`."""
    det = ckpt["config"]["detector"]
    name = det.get("name")
    if name in TANET_NAMES:
        return _structured(TANetPedConfig, det, f"{path}: config.detector")
    if name in YOLO_NAMES or "variant" in det:
        return _structured(YoloPersonConfig, det, f"{path}: config.detector")
    raise CheckpointError(f"{path}: detector.name={name!r} is neither TANet-ped {TANET_NAMES} nor YOLO {YOLO_NAMES}")


def dataset_config(ckpt: Dict[str, Any]) -> Optional[DatasetConfig]:
    """The checkpoint's ``dataset`` section, or None when absent or unreadable (the parity check then uses the
    simulator's defaults)."""
    ds = ckpt["config"].get("dataset")
    if not isinstance(ds, dict):
        return None
    try:
        return _structured(DatasetConfig, ds, "config.dataset")
    except CheckpointError as e:
        log.warning("%s; using the simulator's defaults for the parity frames", e)
        return None
