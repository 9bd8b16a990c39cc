"""TANet-ped checkpoint -> ``tanet_ped.onnx``: the pillar encoder, backbone and heads (``TANetPedExport``,
batch of one, dynamic pillar count ``P``); voxelisation and decoding stay in numpy (:mod:`runtime.detector3d`)."""
from __future__ import annotations

import contextlib
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, Optional

import numpy as np
import torch

from configs.schema import TANetPedConfig
from runtime.detector3d import INPUT_NAMES

from .checkpoints import CheckpointError, detector_config, load_weights

__all__ = ["TorchTANet", "load_tanet", "example_inputs", "export_tanet_onnx"]

log = logging.getLogger(__name__)


@dataclass
class TorchTANet:
    """A TANet-ped checkpoint rebuilt in PyTorch (eval mode, CPU) with what its config defines."""

    model: Any  # models.tanet.TANetPed
    det: TANetPedConfig
    arch: Any  # models.tanet.TANetArch
    grid: Any  # runtime.voxelize.PillarGrid
    anchors: np.ndarray  # (A, 7) float32


def load_tanet(ckpt: Dict[str, Any], path: str | Path) -> TorchTANet:
    """The model of checkpoint ``ckpt`` (read from ``path``), weights loaded strictly: the EMA weights when the run
    kept them (:func:`training.checkpoint.inference_weights`)."""
    from models.tanet import build_anchors, build_grid, build_tanet_from_config
    from training.tanet_task import build_arch

    det = detector_config(ckpt, path)
    if not isinstance(det, TANetPedConfig):
        raise CheckpointError(f"{path}: not a TANet-ped checkpoint (detector.name={det.name!r})")
    arch = build_arch(det)
    model = build_tanet_from_config(det, arch)
    load_weights(model, ckpt, path, "TANet-ped")
    return TorchTANet(model=model.eval(), det=det, arch=arch, grid=build_grid(det), anchors=build_anchors(det, arch))


def example_inputs(grid: Any, points: Optional[np.ndarray] = None, seed: int = 0) -> Dict[str, np.ndarray]:
    """Graph inputs to trace with: those of ``points`` or of a random cloud filling the grid's range."""
    from runtime.detector3d import pillar_inputs

    if points is not None:
        inputs = pillar_inputs(points, grid)
        if inputs is not None and len(inputs["features"]) >= 2:
            return inputs
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(grid.point_cloud_range[:3]), np.asarray(grid.point_cloud_range[3:])
    pts = np.concatenate([rng.uniform(lo, hi, (4000, 3)), rng.uniform(0, 1, (4000, 1))], axis=1).astype(np.float32)
    inputs = pillar_inputs(pts, grid)
    assert inputs is not None
    return inputs


def _expanded_rows(index: Any) -> Any:
    """The ``(N, 1)`` value an ``(N, C)`` scatter index was expanded from (``x.unsqueeze(1).expand(-1, C)``, the
    pillar max's index), or None when the index is anything else."""
    node = index.node()
    if node.kind() != "onnx::Expand":
        return None
    src = next(iter(node.inputs()))
    sizes = src.type().varyingSizes() if src.type().kind() == "TensorType" else None
    return src if sizes is not None and len(sizes) == 2 and sizes[1] == 1 else None


@contextlib.contextmanager
def _plain_scatter_reduce(opset: int) -> Iterator[None]:
    """Export ``Tensor.scatter_reduce`` as one ``ScatterND`` / ``ScatterElements`` node while the context is open.

    torch's own symbolic wraps it in two ``If`` nodes for a rank-0 ``self`` (never the case here: the pillar max
    scatters into ``(P, C)``); ONNX Runtime's INT8 quantiser cannot handle those subgraphs (the quantised graph
    fails to load). An index that is one column expanded over the channels (the pillar max,
    ``models.tanet.pillar_net.PointIndex.pillar_max``) becomes a row-wise ``ScatterND`` on the column itself:
    the same maxima, without the ``(N, C)`` int64 index and ONNX Runtime's element-wise ScatterElements loop (the
    two were ~40 % of the narrow TANet's CPU time). Only ``include_self=True`` with sum / prod / amin / amax maps
    onto ONNX's reductions.
    """
    from torch.onnx import register_custom_op_symbolic, symbolic_helper, unregister_custom_op_symbolic

    modes = {"sum": "add", "prod": "mul", "amin": "min", "amax": "max"}

    @symbolic_helper.parse_args("v", "i", "v", "v", "s", "b")
    def scatter_reduce(g: Any, self: Any, dim: int, index: Any, src: Any, reduce: str, include_self: bool) -> Any:
        if reduce not in modes or not include_self:
            raise RuntimeError(f"scatter_reduce(reduce={reduce!r}, include_self={include_self}) has no ONNX form")
        rows = _expanded_rows(index) if dim == 0 else None
        if rows is not None:  # whole rows: ScatterND reduces C-vectors per index, no (N, C) index tensor needed
            return g.op("ScatterND", self, rows, src, reduction_s=modes[reduce])
        return g.op("ScatterElements", self, index, src, axis_i=dim, reduction_s=modes[reduce])

    register_custom_op_symbolic("aten::scatter_reduce", scatter_reduce, opset)
    try:
        yield
    finally:
        unregister_custom_op_symbolic("aten::scatter_reduce", opset)


def export_tanet_onnx(tanet: TorchTANet, out_path: str | Path, opset: int,
                      inputs: Dict[str, np.ndarray]) -> Path:
    """Trace ``TANetPedExport(model, batch_size=1)`` on ``inputs`` and write ``out_path`` (no metadata yet).

    Inputs ``features (P, T, 10) float32, mask (P, T) bool, means (P, 3) float32, coords (P, 3) int64``,
    ``P`` dynamic; outputs :data:`runtime.detector3d.OUTPUT_NAMES` (and ``iou_fine`` for a model with an IoU
    branch: ``tanet.model.output_names``).
    """
    from models.tanet import TANetPedExport

    names = tuple(tanet.model.output_names)  # runtime.detector3d's names: models.tanet imports them
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    wrapper = TANetPedExport(tanet.model, batch_size=1).eval()
    args = tuple(torch.from_numpy(np.ascontiguousarray(inputs[k])) for k in INPUT_NAMES)
    with warnings.catch_warnings(), torch.no_grad(), _plain_scatter_reduce(int(opset)):
        warnings.simplefilter("ignore")  # TracerWarnings about python ints; the batch size is fixed on purpose
        torch.onnx.export(wrapper, args, str(out_path), input_names=list(INPUT_NAMES),
                          output_names=list(names), opset_version=int(opset), dynamo=False,
                          dynamic_axes={k: {0: "P"} for k in INPUT_NAMES}, do_constant_folding=True)
    log.info("%s: TANet-ped graph written (opset %d, traced with P=%d, %.1f MB)", out_path, opset,
             len(inputs["features"]), out_path.stat().st_size / 1e6)
    return out_path
