"""Metadata of the exported ONNX detectors: the key names, the typed records and the reader (torch-free).

``export.py`` (writer side: :mod:`deploy.metadata`) stores everything a runtime detector needs in the model's
``metadata_props`` as JSON strings under the keys of :class:`MetaKey`; :class:`runtime.detector3d.Detector3D`
and :class:`runtime.detector2d.Detector2D` read them back through onnxruntime (no YAML, no torch, no ``onnx``
package). Both sides serialise through :meth:`TANetMeta.to_metadata` / :meth:`YoloMeta.to_metadata` and the
parameter dataclasses' own ``to_dict`` / ``from_dict`` (``PillarGrid``, ``AnchorSpec``, ``PostProcess3DParams``,
``YoloParams``), so the key set and the encoding exist exactly once.

Every failure to open a model (missing file, not ONNX, truncated or corrupt, metadata missing, malformed or
for the other model kind) raises :class:`ModelFileError`, whose message starts with the file's path.
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from .anchors import AnchorSpec
from .postprocess3d import PostProcess3DParams
from .voxelize import PillarGrid, _fields_from_dict
from .yolo_post import YoloParams

__all__ = ["PREFIX", "FORMAT", "KIND_TANET", "KIND_YOLO", "BOX_CODING", "MetaKey", "ModelFileError", "ExportInfo",
           "TANetMeta", "YoloMeta", "VARIANTS", "variant_path", "model_files", "session_kwargs", "open_session",
           "read_metadata"]

log = logging.getLogger(__name__)

#: Prefix of every key of :class:`MetaKey` (the writer replaces all keys with it).
PREFIX = "jackal_ped."
#: Value of :attr:`MetaKey.FORMAT`: bump the suffix on an incompatible change of the keys or their meaning.
FORMAT = "jackal_ped.onnx/1"
#: Values of :attr:`MetaKey.KIND`.
KIND_TANET = "tanet_ped"
KIND_YOLO = "yolo_person"
#: Value of :attr:`MetaKey.BOX_CODING` for TANet-ped: SECOND residuals (:mod:`runtime.box_coding`), coarse
#: residuals decoded against the anchors, fine residuals against those coarse boxes; scores and direction
#: bins from the fine head.
BOX_CODING = "second_residual/coarse_fine"


class MetaKey:
    """The ``metadata_props`` keys (each value a JSON document unless noted)."""

    FORMAT = "jackal_ped.format"                  # plain string, :data:`FORMAT`
    KIND = "jackal_ped.kind"                      # plain string, :data:`KIND_TANET` / :data:`KIND_YOLO`
    INPUT_NAMES = "jackal_ped.input_names"        # list of graph input names, in order
    OUTPUT_NAMES = "jackal_ped.output_names"      # list of graph output names, in order
    CLASS_NAMES = "jackal_ped.class_names"        # list of class names
    EXPORT = "jackal_ped.export"                  # :class:`ExportInfo` (config hash, opset, time, source)
    # TANet-ped only
    PILLAR_GRID = "jackal_ped.pillar_grid"        # PillarGrid.to_dict()
    ANCHORS = "jackal_ped.anchors"                # {"spec": AnchorSpec.to_dict(), "stride": int}
    BOX_CODING = "jackal_ped.box_coding"          # plain string, :data:`BOX_CODING`
    POSTPROCESS_3D = "jackal_ped.postprocess3d"   # PostProcess3DParams.to_dict()
    # YOLO only
    YOLO_PARAMS = "jackal_ped.yolo_params"        # YoloParams.to_dict()

    COMMON = (FORMAT, KIND, INPUT_NAMES, OUTPUT_NAMES, CLASS_NAMES, EXPORT)
    TANET = COMMON + (PILLAR_GRID, ANCHORS, BOX_CODING, POSTPROCESS_3D)
    YOLO = COMMON + (YOLO_PARAMS,)


class ModelFileError(ValueError):
    """An ONNX model file that cannot be used by the runtime; the message names the file."""


@dataclass(frozen=True)
class ExportInfo:
    """Provenance of an exported model.

    Attributes:
        config_hash: the training run's config hash (``config_hash`` of the checkpoint).
        opset: ONNX opset of the graph.
        export_time: UTC time of the export, ISO 8601.
        checkpoint: path of the source checkpoint (as given to the exporter).
        step: training step of the checkpoint.
        detector_name: ``detector.name`` of the checkpoint's config.
    """

    config_hash: str
    opset: int
    export_time: str
    checkpoint: str
    step: int
    detector_name: str

    def to_dict(self) -> dict[str, Any]:
        return {"config_hash": self.config_hash, "opset": int(self.opset), "export_time": self.export_time,
                "checkpoint": self.checkpoint, "step": int(self.step), "detector_name": self.detector_name}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ExportInfo":
        return cls(**_fields_from_dict(cls, d))


def _dump(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _common_metadata(kind: str, input_names: Sequence[str], output_names: Sequence[str],
                     class_names: Sequence[str], export: ExportInfo) -> dict[str, str]:
    return {MetaKey.FORMAT: FORMAT, MetaKey.KIND: kind, MetaKey.INPUT_NAMES: _dump(list(input_names)),
            MetaKey.OUTPUT_NAMES: _dump(list(output_names)), MetaKey.CLASS_NAMES: _dump(list(class_names)),
            MetaKey.EXPORT: _dump(export.to_dict())}


class _Parser:
    """JSON values of a metadata map, with errors naming the file and the key."""

    def __init__(self, meta: Mapping[str, str], path: str, kind: str) -> None:
        self.meta, self.path = meta, path
        fmt = meta.get(MetaKey.FORMAT)
        if fmt is None:
            raise ModelFileError(f"{path}: no jackal_ped metadata ({MetaKey.FORMAT} missing): not a model written "
                                 "by export.py")
        if fmt != FORMAT:
            raise ModelFileError(f"{path}: metadata format {fmt!r}, this runtime reads {FORMAT!r} (re-export the "
                                 "model with this version's export.py)")
        got = meta.get(MetaKey.KIND)
        if got != kind:
            raise ModelFileError(f"{path}: this is a {got!r} model, expected a {kind!r} model")
        required = MetaKey.TANET if kind == KIND_TANET else MetaKey.YOLO
        missing = [k for k in required if k not in meta]
        if missing:
            raise ModelFileError(f"{path}: metadata keys missing: {missing}")

    def json(self, key: str) -> Any:
        try:
            return json.loads(self.meta[key])
        except (TypeError, ValueError) as e:
            raise ModelFileError(f"{self.path}: metadata {key} is not valid JSON ({e})") from None

    def build(self, key: str, fn: Any) -> Any:
        """``fn(json value)``, a ValueError/TypeError/KeyError turned into a ModelFileError naming the key."""
        try:
            return fn(self.json(key))
        except ModelFileError:
            raise
        except (ValueError, TypeError, KeyError) as e:
            raise ModelFileError(f"{self.path}: bad metadata {key}: {e}") from None

    def names(self, key: str) -> tuple[str, ...]:
        return self.build(key, lambda v: tuple(str(x) for x in v))


@dataclass(frozen=True)
class TANetMeta:
    """Everything :class:`runtime.detector3d.Detector3D` needs besides the graph.

    Attributes:
        grid: pillar grid (voxel size, range, points per pillar, max pillars); LiDAR frame, metres.
        anchor_spec: the anchor size, rotations and z centre; anchors are
            ``make_anchors(grid, anchor_spec, anchor_stride).reshape(-1, 7)``.
        anchor_stride: pillars per head output cell.
        postprocess: score threshold, NMS IoU, top-k, max detections, direction coding.
        class_names: detected classes (``["Pedestrian"]``).
        input_names, output_names: graph inputs (features, mask, means, coords) and outputs
            (:data:`models.tanet.detector.OUTPUT_NAMES`), in order.
        export: provenance.
        box_coding: :data:`BOX_CODING`.
    """

    grid: PillarGrid
    anchor_spec: AnchorSpec
    anchor_stride: int
    postprocess: PostProcess3DParams
    class_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    export: ExportInfo
    box_coding: str = BOX_CODING

    def to_metadata(self) -> dict[str, str]:
        """``metadata_props`` entries (key -> string)."""
        out = _common_metadata(KIND_TANET, self.input_names, self.output_names, self.class_names, self.export)
        out.update({MetaKey.PILLAR_GRID: _dump(self.grid.to_dict()),
                    MetaKey.ANCHORS: _dump({"spec": self.anchor_spec.to_dict(), "stride": int(self.anchor_stride)}),
                    MetaKey.BOX_CODING: self.box_coding,
                    MetaKey.POSTPROCESS_3D: _dump(self.postprocess.to_dict())})
        return out

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str], path: str = "<model>") -> "TANetMeta":
        """Inverse of :meth:`to_metadata`; :class:`ModelFileError` naming ``path`` on anything wrong."""
        p = _Parser(meta, str(path), KIND_TANET)
        coding = meta[MetaKey.BOX_CODING]
        if coding != BOX_CODING:
            raise ModelFileError(f"{path}: box coding {coding!r} is not supported (expected {BOX_CODING!r})")
        spec = p.build(MetaKey.ANCHORS, lambda v: AnchorSpec.from_dict(v["spec"]))
        stride = p.build(MetaKey.ANCHORS, lambda v: int(v["stride"]))
        if stride < 1:
            raise ModelFileError(f"{path}: bad metadata {MetaKey.ANCHORS}: stride {stride} < 1")
        return cls(grid=p.build(MetaKey.PILLAR_GRID, PillarGrid.from_dict), anchor_spec=spec, anchor_stride=stride,
                   postprocess=p.build(MetaKey.POSTPROCESS_3D, PostProcess3DParams.from_dict),
                   class_names=p.names(MetaKey.CLASS_NAMES), input_names=p.names(MetaKey.INPUT_NAMES),
                   output_names=p.names(MetaKey.OUTPUT_NAMES),
                   export=p.build(MetaKey.EXPORT, ExportInfo.from_dict), box_coding=coding)


@dataclass(frozen=True)
class YoloMeta:
    """Everything :class:`runtime.detector2d.Detector2D` needs besides the graph.

    Attributes:
        params: :class:`runtime.yolo_post.YoloParams` (variant, input size, anchors, masks, strides,
            ``scale_x_y``, score / NMS thresholds, letterbox gray level).
        class_names: ``len == params.num_classes``.
        input_names: ``("images",)``: ``(N, 3, S, S)`` float32 RGB in [0, 1], letterboxed.
        output_names: the raw heads, stride-ascending.
        export: provenance.
    """

    params: YoloParams
    class_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    export: ExportInfo

    def to_metadata(self) -> dict[str, str]:
        """``metadata_props`` entries (key -> string)."""
        out = _common_metadata(KIND_YOLO, self.input_names, self.output_names, self.class_names, self.export)
        out[MetaKey.YOLO_PARAMS] = _dump(self.params.to_dict())
        return out

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str], path: str = "<model>") -> "YoloMeta":
        """Inverse of :meth:`to_metadata`; :class:`ModelFileError` naming ``path`` on anything wrong."""
        p = _Parser(meta, str(path), KIND_YOLO)
        params = p.build(MetaKey.YOLO_PARAMS, YoloParams.from_dict)
        names = p.names(MetaKey.CLASS_NAMES)
        if len(names) != params.num_classes:
            raise ModelFileError(f"{path}: {len(names)} class names for num_classes={params.num_classes}")
        outputs = p.names(MetaKey.OUTPUT_NAMES)
        if len(outputs) != len(params.strides):
            raise ModelFileError(f"{path}: {len(outputs)} outputs for {len(params.strides)} heads")
        return cls(params=params, class_names=names, input_names=p.names(MetaKey.INPUT_NAMES), output_names=outputs,
                   export=p.build(MetaKey.EXPORT, ExportInfo.from_dict))


def _session(path: Path, intra_op_threads: int, inter_op_threads: int, providers: Sequence[str] | None,
             allow_spinning: bool = True) -> Any:
    import onnxruntime as ort

    if not path.exists():
        raise ModelFileError(f"{path}: no such ONNX model file")
    if not path.is_file():
        raise ModelFileError(f"{path}: not a file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(intra_op_threads)
    opts.inter_op_num_threads = int(inter_op_threads)
    if not allow_spinning:  # idle intra-op threads sleep instead of spinning (another session shares the cores)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3  # errors only: a corrupt file is reported by the exception below
    try:
        return ort.InferenceSession(str(path), sess_options=opts,
                                    providers=list(providers) if providers else ["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types (InvalidProtobuf, Fail, ...)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"{path}: not a loadable ONNX model (missing, truncated or corrupt?): {first}") from e


def open_session(path: str | Path, kind: str, intra_op_threads: int = 0, inter_op_threads: int = 0,
                 providers: Sequence[str] | None = None, allow_spinning: bool = True
                 ) -> tuple[Any, TANetMeta | YoloMeta]:
    """An onnxruntime session of ``path`` and its parsed metadata for model ``kind``.

    Args:
        kind: :data:`KIND_TANET` or :data:`KIND_YOLO`.
        intra_op_threads, inter_op_threads: onnxruntime thread counts (0: onnxruntime chooses).
        providers: execution providers in order of preference (default ``["CPUExecutionProvider"]``).
        allow_spinning: idle intra-op threads busy-wait for the next operator (onnxruntime's default); ``False``
            lets them sleep, for sessions that share the cores with another one.
    Raises:
        ModelFileError: see the module docstring; also when the graph's inputs / outputs are not the ones the
            metadata lists.
    """
    path = Path(path)
    if kind not in (KIND_TANET, KIND_YOLO):
        raise ValueError(f"open_session: kind must be {KIND_TANET!r} or {KIND_YOLO!r}, got {kind!r}")
    sess = _session(path, intra_op_threads, inter_op_threads, providers, allow_spinning)
    meta_map = dict(sess.get_modelmeta().custom_metadata_map)
    meta: TANetMeta | YoloMeta = (TANetMeta if kind == KIND_TANET else YoloMeta).from_metadata(meta_map, str(path))
    inputs = tuple(i.name for i in sess.get_inputs())
    outputs = tuple(o.name for o in sess.get_outputs())
    if inputs != meta.input_names or outputs != meta.output_names:
        raise ModelFileError(f"{path}: graph inputs {inputs} / outputs {outputs} differ from the metadata's "
                             f"{meta.input_names} / {meta.output_names}")
    log.info("%s: %s model, config hash %s, exported %s (opset %d), providers %s", path, kind,
             meta.export.config_hash, meta.export.export_time, meta.export.opset, sess.get_providers())
    return sess, meta


#: Model precisions an export can hold: ``<name>.onnx`` (FP32) and ``<name>.<variant>.onnx`` beside it.
VARIANTS = ("fp32", "int8", "fp16")


def variant_path(fp32_path: str | Path, variant: str) -> Path:
    """The file of ``variant`` of the model whose FP32 file is ``fp32_path``: ``tanet_ped.onnx`` ->
    ``tanet_ped.int8.onnx`` (``fp32``: the path itself). ValueError on an unknown variant."""
    p = Path(fp32_path)
    if variant not in VARIANTS:
        raise ValueError(f"model variant must be one of {list(VARIANTS)}, got {variant!r}")
    return p if variant == "fp32" else p.with_name(f"{p.stem}.{variant}{p.suffix}")


def model_files(export_dir: str | Path, onnx_cfg: Mapping[str, Any], variant: str | None = None) -> dict[str, Path]:
    """``{"tanet_ped": path, "yolo_person": path}``: the files of an export folder the runtime loads, in the
    variant ``variant`` for both models, else ``onnx_cfg``'s ``variant_lidar`` / ``variant_camera`` (``fp32``
    when absent). The files are not checked for existence."""
    d = Path(export_dir)
    return {KIND_TANET: variant_path(d / f"{KIND_TANET}.onnx", variant or onnx_cfg.get("variant_lidar", "fp32")),
            KIND_YOLO: variant_path(d / f"{KIND_YOLO}.onnx", variant or onnx_cfg.get("variant_camera", "fp32"))}


def session_kwargs(onnx_cfg: Mapping[str, Any], kind: str, intra_op_threads: int = 0) -> dict[str, Any]:
    """The ``from_onnx`` keyword arguments of model ``kind`` from a ``runtime.onnx`` section (``runtime.json``);
    ``intra_op_threads > 0`` overrides the section's threads for both models."""
    threads = int(onnx_cfg.get("intra_op_threads", 0))
    if kind == KIND_YOLO:
        threads = int(onnx_cfg.get("camera_intra_op_threads", 0)) or threads
    return {"intra_op_threads": int(intra_op_threads) or threads,
            "inter_op_threads": int(onnx_cfg.get("inter_op_threads", 0)), "providers": onnx_cfg.get("providers"),
            "allow_spinning": bool(onnx_cfg.get("allow_spinning", True))}


def read_metadata(path: str | Path) -> dict[str, str]:
    """The raw ``metadata_props`` of an ONNX model (key -> string), read through onnxruntime."""
    path = Path(path)
    return dict(_session(path, 1, 1, None).get_modelmeta().custom_metadata_map)
