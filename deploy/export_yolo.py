"""YOLO person checkpoint -> ``yolo_person.onnx``: letterboxed image batch ``images (N, 3, S, S)`` (dynamic
``N``) -> the raw head tensors, stride-ascending; pre- and post-processing stay in numpy
(:mod:`runtime.detector2d`).

Mish (YOLOv4's backbone activation) is exported as ``x * t / (t + 2)``, ``t = n (n + 2)``, ``n = exp(min(x, 20))``
(the same function: ``tanh(log(1 + n)) = t / (t + 2)``) instead of the exporter's Softplus + Tanh + Mul: ONNX
Runtime runs YOLOv4 about 1.7x faster that way on a CPU (measured 964 -> 559 ms at 416, one thread). The parity
check compares the ONNX model with the unmodified PyTorch model."""
from __future__ import annotations

import copy
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List

import torch
from torch import nn

from configs.schema import YoloPersonConfig
from runtime.detector2d import INPUT_NAME

from .checkpoints import CheckpointError, detector_config, load_weights

__all__ = ["TorchYolo", "OnnxMish", "load_yolo", "output_names", "onnx_friendly", "export_yolo_onnx"]

log = logging.getLogger(__name__)


@dataclass
class TorchYolo:
    """A YOLO person checkpoint rebuilt in PyTorch (eval mode, CPU)."""

    model: Any  # models.yolo.YoloDetector
    det: YoloPersonConfig


def load_yolo(ckpt: Dict[str, Any], path: str | Path) -> TorchYolo:
    """The model of checkpoint ``ckpt`` (read from ``path``), weights loaded strictly: the EMA weights when the run
    kept them (:func:`training.checkpoint.inference_weights`)."""
    from models.yolo import build_yolo

    det = detector_config(ckpt, path)
    if not isinstance(det, YoloPersonConfig):
        raise CheckpointError(f"{path}: not a YOLO person checkpoint (detector.name={det.name!r})")
    model = build_yolo(det.variant, num_classes=det.num_classes)
    load_weights(model, ckpt, path, det.variant)
    return TorchYolo(model=model.eval(), det=det)


class OnnxMish(nn.Module):
    """``x * tanh(softplus(x))`` written with Exp / Mul / Div only (see the module docstring)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = torch.exp(torch.clamp(x, max=20.0))  # above 20, t / (t + 2) == 1 in float32
        t = n * (n + 2.0)
        return x * t / (t + 2.0)


def onnx_friendly(model: nn.Module) -> nn.Module:
    """A deep copy of ``model`` with every ``nn.Mish`` replaced by :class:`OnnxMish` (``model`` is untouched)."""
    out = copy.deepcopy(model)
    for parent in list(out.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, nn.Mish):
                setattr(parent, name, OnnxMish())
    return out.eval()


def output_names(model: Any) -> List[str]:
    """``head_s<stride>`` per head, stride-ascending (``head_s8, head_s16, head_s32`` for YOLOv4)."""
    return [f"head_s{s}" for s in model.strides]


def export_yolo_onnx(yolo: TorchYolo, out_path: str | Path, opset: int, batch: int = 2) -> Path:
    """Trace the network on a ``(batch, 3, S, S)`` input and write ``out_path`` (no metadata yet)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    size = yolo.det.input_size
    x = torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(0))
    names = output_names(yolo.model)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # TracerWarnings from the input-shape checks of forward()
        torch.onnx.export(onnx_friendly(yolo.model), (x,), str(out_path), input_names=[INPUT_NAME], output_names=names,
                          opset_version=int(opset), dynamo=False, do_constant_folding=True,
                          dynamic_axes={INPUT_NAME: {0: "N"}, **{n: {0: "N"} for n in names}})
    log.info("%s: %s graph written (opset %d, input %d, %.1f MB)", out_path, yolo.det.variant, opset, size,
             out_path.stat().st_size / 1e6)
    return out_path
