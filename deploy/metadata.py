"""Writer side of :mod:`runtime.onnx_meta`: build the metadata records from a checkpoint's config and store them
in an ONNX file's ``metadata_props`` (the key names and encoding live in :mod:`runtime.onnx_meta` only)."""
from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
from pathlib import Path
from typing import Any, Dict, Mapping, Sequence

from configs.schema import RuntimeConfig, TANetPedConfig, YoloPersonConfig
from runtime.onnx_meta import PREFIX, ExportInfo, TANetMeta, YoloMeta

__all__ = ["export_info", "tanet_meta", "yolo_meta", "write_metadata"]

log = logging.getLogger(__name__)

#: Class name of TANet-ped's single class (``datasets.sample.POSITIVE_CLASS``).
PEDESTRIAN = "Pedestrian"


def export_info(ckpt: Mapping[str, Any], ckpt_path: str | Path, opset: int) -> ExportInfo:
    """Provenance of an export of ``ckpt`` (now, UTC)."""
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    return ExportInfo(config_hash=str(ckpt.get("config_hash", "")), opset=int(opset), export_time=now,
                      checkpoint=str(ckpt_path), step=int(ckpt.get("step", 0)),
                      detector_name=str(ckpt["config"]["detector"].get("name", "")))


def tanet_meta(det: TANetPedConfig, stride: int, runtime: RuntimeConfig, info: ExportInfo,
               input_names: Sequence[str], output_names: Sequence[str]) -> TANetMeta:
    """TANet-ped metadata: grid, anchors and post-processing of ``det`` (the checkpoint's detector), the score
    threshold the deployment's ``runtime.lidar_score_threshold``."""
    from models.tanet import build_anchor_spec, build_grid, build_postprocess_params

    post = build_postprocess_params(det, pre_nms_top_k=det.pre_nms_top_k, max_detections=det.max_detections,
                                    dir_offset=det.dir_offset, num_dir_bins=det.num_dir_bins)
    post = dataclasses.replace(post, score_threshold=runtime.lidar_score_threshold)
    return TANetMeta(grid=build_grid(det), anchor_spec=build_anchor_spec(det), anchor_stride=int(stride),
                     postprocess=post, class_names=(PEDESTRIAN,), input_names=tuple(input_names),
                     output_names=tuple(output_names), export=info)


def yolo_params(det: YoloPersonConfig, conf_threshold: float) -> Any:
    """:class:`runtime.yolo_post.YoloParams` as ``training.yolo_task.YoloPersonTask`` builds them."""
    from runtime.yolo_post import YoloParams

    return YoloParams.for_variant(det.variant, conf_threshold=conf_threshold, **det.params_overrides())


def yolo_meta(det: YoloPersonConfig, runtime: RuntimeConfig, info: ExportInfo, input_names: Sequence[str],
              output_names: Sequence[str]) -> YoloMeta:
    """YOLO metadata: ``det``'s variant, input size, classes and NMS IoU; the score threshold the deployment's
    ``runtime.camera_score_threshold``."""
    return YoloMeta(params=yolo_params(det, runtime.camera_score_threshold), class_names=tuple(det.class_names),
                    input_names=tuple(input_names), output_names=tuple(output_names), export=info)


def write_metadata(onnx_path: str | Path, entries: Dict[str, str]) -> None:
    """Replace the ``jackal_ped.*`` (:data:`runtime.onnx_meta.PREFIX`) metadata of ``onnx_path`` by ``entries``, check the model, save in place."""
    import onnx

    model = onnx.load(str(onnx_path))
    keep = [p for p in model.metadata_props if not p.key.startswith(PREFIX)]
    del model.metadata_props[:]
    model.metadata_props.extend(keep)
    for key, value in sorted(entries.items()):
        if not key.startswith(PREFIX) or not isinstance(value, str):
            raise ValueError(f"write_metadata: bad entry {key!r}={value!r}")
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    model.producer_name = "jackal-ped export.py"
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(onnx_path))
    log.debug("%s: wrote %d metadata entries (%s)", onnx_path, len(entries), ", ".join(sorted(entries)))

