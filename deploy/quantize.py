"""Reduced-precision variants of the exported detectors, and what they cost in accuracy and gain in time.

``python export.py export.quantize=int8`` (or ``fp16``, or ``int8+fp16``) writes, beside each FP32 file:

* ``<name>.int8.onnx``: ONNX Runtime static quantisation (:func:`onnxruntime.quantization.quantize_static`), QDQ
  format, per-channel symmetric INT8 weights, INT8 activations calibrated (``export.int8.calibration``) on
  simulator val frames: LiDAR sweeps turned into pillars for TANet-ped, letterboxed camera images for YOLO. Only
  the operator types of ``export.int8.op_types`` are quantised; nodes whose name starts with an entry of
  ``export.int8.tanet_fp32_nodes`` / ``yolo_fp32_nodes`` stay FP32 (the layers that lose too much accuracy).
* ``<name>.fp16.onnx``: weights and arithmetic in float16, inputs and outputs kept float32.

Both carry the FP32 file's ``jackal_ped.*`` metadata plus ``jackal_ped.precision`` (variant and settings), so the
runtime reads them exactly as the FP32 file. ``quantize_report.json`` (:func:`accuracy_report`) holds, for FP32
and each variant measured in one run: TANet-ped AP3D / APBEV @0.25 / @0.50 (+-10 m) on the simulator val split and
ms per sweep; YOLO AP50 / AP on the val COCO json and ms for one image and for five.
"""
from __future__ import annotations

import json
import logging
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from runtime.onnx_meta import PREFIX, VARIANTS, variant_path

__all__ = ["PRECISION_KEY", "parse_quantize", "CalibrationFeeds", "quantize_int8", "convert_fp16",
           "tanet_feeds", "yolo_feeds", "load_val_lidar", "load_val_images", "tanet_accuracy", "yolo_accuracy",
           "export_variants"]

log = logging.getLogger(__name__)

#: Metadata key of the reduced-precision variants (JSON: variant and its settings).
PRECISION_KEY = PREFIX + "precision"
#: Operator types the FP16 variant keeps in float32 (no float16 kernel with a max reduction on ONNX Runtime's CPU).
FP16_FP32_OPS = ("ScatterND", "ScatterElements")


def parse_quantize(value: str, key: str = "export.quantize") -> List[str]:
    """``"none"`` -> ``[]``; ``"int8"`` / ``"fp16"`` / ``"int8+fp16"`` -> the variants; ValueError naming ``key``."""
    text = str(value).strip().lower()
    if text in ("", "none", "fp32"):
        return []
    out = []
    for part in (p.strip() for p in text.replace(",", "+").split("+")):
        if part not in VARIANTS[1:]:
            raise ValueError(f"{key}={value!r}: expected none, or a '+' list of {list(VARIANTS[1:])}")
        if part not in out:
            out.append(part)
    return out


# -------------------------------------------------------------------------------------------- calibration


class CalibrationFeeds:
    """An ``onnxruntime.quantization.CalibrationDataReader`` over a list of input dicts (name -> array)."""

    def __init__(self, feeds: Sequence[Dict[str, np.ndarray]]) -> None:
        self.feeds = list(feeds)
        self._it: Iterator[Dict[str, np.ndarray]] = iter(self.feeds)

    def get_next(self) -> Optional[Dict[str, np.ndarray]]:
        return next(self._it, None)

    def rewind(self) -> None:
        self._it = iter(self.feeds)


def tanet_feeds(clouds: Sequence[np.ndarray], grid: Any) -> List[Dict[str, np.ndarray]]:
    """The TANet-ped graph inputs (:func:`runtime.detector3d.pillar_inputs`) of each cloud with a pillar."""
    from runtime.detector3d import pillar_inputs

    feeds = [pillar_inputs(c, grid, source="calibration") for c in clouds]
    return [f for f in feeds if f is not None]


def yolo_feeds(images: Sequence[np.ndarray], params: Any) -> List[Dict[str, np.ndarray]]:
    """One letterboxed ``(1, 3, S, S)`` batch per image (the runtime's :func:`runtime.yolo_post.preprocess_batch`)."""
    from runtime.detector2d import INPUT_NAME
    from runtime.yolo_post import preprocess_batch

    return [{INPUT_NAME: preprocess_batch([im], params.input_size, params.pad_value)[0]} for im in images]


def _nodes_matching(model_path: Path, prefixes: Sequence[str]) -> List[str]:
    import onnx

    if not prefixes:
        return []
    names = [n.name for n in onnx.load(str(model_path), load_external_data=False).graph.node]
    return [n for n in names if any(n.startswith(p) for p in prefixes)]


def _copy_metadata(src: Path, dst: Path, precision: Dict[str, Any]) -> None:
    """``src``'s ``jackal_ped.*`` metadata and :data:`PRECISION_KEY` onto ``dst`` (checked, saved in place)."""
    import onnx

    from .metadata import write_metadata

    meta = {p.key: p.value for p in onnx.load(str(src), load_external_data=False).metadata_props
            if p.key.startswith(PREFIX) and p.key != PRECISION_KEY}
    meta[PRECISION_KEY] = json.dumps(precision, sort_keys=True)
    write_metadata(dst, meta)


def quantize_int8(fp32: Path, out: Path, feeds: Sequence[Dict[str, np.ndarray]], *, op_types: Sequence[str],
                  fp32_prefixes: Sequence[str], calibration: str, per_channel: bool = True) -> Dict[str, Any]:
    """Static INT8 QDQ quantisation of ``fp32`` into ``out``; returns the settings (also stored as metadata).

    Args:
        feeds: calibration inputs (graph input name -> array), one dict per sample.
        op_types: operator types to quantise (e.g. ``Conv``, ``MatMul``, ``Gemm``).
        fp32_prefixes: nodes whose name starts with one of these stay FP32.
        calibration: ``minmax``, ``entropy`` or ``percentile`` (ONNX Runtime's calibrators).
    Raises:
        ValueError: no calibration sample, or an unknown calibration method.
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    methods = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
               "percentile": CalibrationMethod.Percentile}
    if calibration not in methods:
        raise ValueError(f"export.int8.calibration={calibration!r}: expected one of {sorted(methods)}")
    if not feeds:
        raise ValueError(f"{fp32}: no calibration sample for the INT8 quantisation")
    import onnxruntime as ort

    ort.set_default_logger_severity(3)  # calibration runs warn about every dynamic-shape output otherwise
    excluded = _nodes_matching(fp32, fp32_prefixes)
    t0 = time.perf_counter()
    tmp = out.with_name(f".{out.name}.tmp")
    quantize_static(str(fp32), str(tmp), CalibrationFeeds(feeds), quant_format=QuantFormat.QDQ,
                    op_types_to_quantize=list(op_types), per_channel=per_channel, activation_type=QuantType.QInt8,
                    weight_type=QuantType.QInt8, nodes_to_exclude=excluded, calibrate_method=methods[calibration],
                    extra_options={"ActivationSymmetric": False, "WeightSymmetric": True})
    info = {"variant": "int8", "format": "QDQ", "weights": "int8 symmetric" + (" per-channel" if per_channel else ""),
            "activations": "int8 asymmetric", "calibration": calibration, "calibration_samples": len(feeds),
            "op_types": list(op_types), "fp32_nodes": excluded, "fp32_prefixes": list(fp32_prefixes)}
    _copy_metadata(fp32, tmp, info)
    tmp.replace(out)
    log.info("%s: INT8 (QDQ, %s, %d calibration samples, %d nodes kept FP32) in %.1f s", out, calibration,
             len(feeds), len(excluded), time.perf_counter() - t0)
    return info


def _toposort(graph: Any) -> None:
    """Reorder ``graph.node`` in place so every node comes after the producers of its inputs (stable)."""
    known = {i.name for i in graph.input} | {t.name for t in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        ready = [n for n in pending if all(i in known for i in n.input)]
        if not ready:
            raise ValueError(f"graph has a cycle or an undefined input near node {pending[0].name!r}")
        ids = {id(n) for n in ready}
        for n in ready:
            known.update(n.output)
        ordered.extend(ready)
        pending = [n for n in pending if id(n) not in ids]
    copies = [type(n)() for n in ordered]
    for c, n in zip(copies, ordered):
        c.CopyFrom(n)
    del graph.node[:]
    graph.node.extend(copies)


def convert_fp16(fp32: Path, out: Path) -> Dict[str, Any]:
    """Float16 weights and arithmetic (inputs / outputs stay float32) of ``fp32`` into ``out``."""
    import onnx
    from onnxruntime.transformers.float16 import convert_float_to_float16

    from onnxruntime.transformers.float16 import DEFAULT_OP_BLOCK_LIST

    # ONNX Runtime's CPU ScatterND has no float16 max reduction (TANet's pillar max): those stay float32
    model = convert_float_to_float16(onnx.load(str(fp32)), keep_io_types=True,
                                     op_block_list=list(DEFAULT_OP_BLOCK_LIST) + list(FP16_FP32_OPS))
    _toposort(model.graph)  # the converter appends its input casts after their users
    tmp = out.with_name(f".{out.name}.tmp")
    onnx.save(model, str(tmp))
    info = {"variant": "fp16", "io": "float32", "fp32_ops": list(FP16_FP32_OPS)}
    _copy_metadata(fp32, tmp, info)
    tmp.replace(out)
    log.info("%s: FP16", out)
    return info


# ----------------------------------------------------------------------------------------------- accuracy


def load_val_lidar(dataset_cfg: Any, point_cloud_range: Sequence[float], max_frames: int = 0
                   ) -> Tuple[List[np.ndarray], List[Tuple[np.ndarray, np.ndarray]]]:
    """The val sweeps of ``dataset_cfg`` (training's validation frames, cropped as there) and their labels;
    ``max_frames > 0`` takes that many, evenly spread."""
    from datasets.augment import filter_range
    from datasets.lidar_dataset import build_lidar_frames

    frames = build_lidar_frames(dataset_cfg, "val", point_cloud_range)
    idx = _spread(frames.num_frames, max_frames)
    clouds, gts = [], []
    for f in idx:
        fr = frames.frame(int(f))
        pts, boxes = filter_range(fr.points, fr.boxes, point_cloud_range)
        clouds.append(pts)
        gts.append((boxes.boxes.astype(np.float64), boxes.ignore.astype(bool)))
    return clouds, gts


def load_val_images(val_json: Path, images_root: Optional[str], max_images: int = 0) -> Tuple[List[np.ndarray],
                                                                                             List[int], Any]:
    """RGB images of a COCO val json (``max_images > 0``: that many, evenly spread), their ids and the
    pycocotools ground truth of those images."""
    from datasets.coco import load_coco_person
    from datasets.image_io import read_image_rgb
    from evaluation.coco_eval import gt_from_records

    records, _, _ = load_coco_person(val_json, images_root)
    records = [records[i] for i in _spread(len(records), max_images)]
    return [read_image_rgb(r.path) for r in records], [r.image_id for r in records], gt_from_records(records)


def _spread(n: int, k: int) -> np.ndarray:
    """``k`` indices evenly spread over ``range(n)`` (all of them when ``k <= 0`` or ``k >= n``)."""
    if k <= 0 or k >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(int))


def _timed_calls(fn: Callable[[Any], Any], items: Sequence[Any]) -> Tuple[List[Any], float]:
    """``[fn(x) for x in items]`` and the median ms of one call."""
    outs, times = [], []
    for x in items:
        t0 = time.perf_counter()
        outs.append(fn(x))
        times.append(time.perf_counter() - t0)
    return outs, statistics.median(times) * 1e3 if times else float("nan")


def tanet_accuracy(detector: Any, clouds: Sequence[np.ndarray], gts: Sequence[Tuple[np.ndarray, np.ndarray]],
                   score_floor: float, score_threshold: float) -> Dict[str, float]:
    """AP3D / APBEV @0.25 / @0.50 (+-10 m) of a :class:`runtime.detector3d.Detector3D` on ``clouds``, and the
    median ms per sweep (pillars + graph + decoding; the detector's threshold lowered to ``score_floor``)."""
    from evaluation.detection3d import evaluate_detections

    det = detector
    det.params = replace(det.params, score_threshold=min(det.params.score_threshold, float(score_floor)))
    preds, ms = _timed_calls(det, clouds)
    m = evaluate_detections(preds, list(gts), score_threshold=score_threshold)
    keys = ("ap3d@0.25/roi10", "ap3d@0.50/roi10", "apbev@0.25/roi10", "apbev@0.50/roi10",
            "recall@0.25/roi10", "precision@0.25/roi10")
    return {**{k: float(m[k]) for k in keys}, "ms_per_sweep": ms, "frames": len(clouds)}


def yolo_accuracy(detector: Any, images: Sequence[np.ndarray], image_ids: Sequence[int], gt: Any,
                  conf_floor: float, repeats: int = 10) -> Dict[str, float]:
    """COCO AP50 / AP of a :class:`runtime.detector2d.Detector2D` on ``images`` (threshold lowered to
    ``conf_floor``), and the median ms for one image and for a batch of five."""
    from evaluation.coco_eval import detections_to_results, evaluate_coco

    det = detector
    det.params = replace(det.params, conf_threshold=min(det.params.conf_threshold, float(conf_floor)))
    outs, ms1 = _timed_calls(lambda im: det([im])[0], images)
    dets = [np.column_stack([b[:, :2], b[:, 2:] - b[:, :2], s]) if len(b) else np.zeros((0, 5)) for b, s in outs]
    m = evaluate_coco(gt, detections_to_results(list(image_ids), dets))
    five = [list(images[i:i + 5]) for i in range(0, max(len(images) - 4, 1), 5)][:repeats]
    _, ms5 = _timed_calls(det, five)
    return {"AP50": float(m["AP50"]), "AP": float(m["AP"]), "ms_batch1": ms1, "ms_batch5": ms5,
            "images": len(images)}


# ------------------------------------------------------------------------------------------- orchestration


def _sim_val_json(dataset_cfg: Any) -> Path:
    """The val COCO json of the simulator config of ``dataset_cfg`` (generated when missing)."""
    from datasets.sim.config import SimConfig
    from datasets.sim.generate import COCO_FILE, generate_split, is_split_complete, split_root

    sim = dataset_cfg.simulator_config() if dataset_cfg is not None and str(dataset_cfg.kind) == "sim" else SimConfig()
    path = split_root(sim, "val") / COCO_FILE
    if not (is_split_complete(sim, "val") and path.is_file()):
        log.warning("%s is missing: generating the simulator's val split for the calibration", path)
        generate_split(sim, "val")
    return path


def _ckpt_data(ckpt_path: Path) -> Tuple[Any, Dict[str, Any]]:
    """The checkpoint's dataset config (or None) and its detector section (plain dict)."""
    from .checkpoints import dataset_config, load

    ckpt = load(ckpt_path)
    return dataset_config(ckpt), dict(ckpt["config"].get("detector") or {})


def _variant_models(fp32: Path, variants: Sequence[str], feeds: Callable[[], List[Dict[str, np.ndarray]]],
                    conf: Any, fp32_prefixes: Sequence[str]) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for v in variants:
        path = variant_path(fp32, v)
        q = conf.export.int8
        info = (quantize_int8(fp32, path, feeds(), op_types=q.op_types, fp32_prefixes=fp32_prefixes,
                              calibration=q.calibration, per_channel=q.per_channel)
                if v == "int8" else convert_fp16(fp32, path))
        out[v] = {"onnx": str(path), "bytes": path.stat().st_size, **info}
    return out


def export_variants(conf: Any, tanet: Optional[Tuple[Path, Path]], yolo: Optional[Tuple[Path, Path]]
                    ) -> Dict[str, Any]:
    """Write the variants of ``export.quantize`` of each exported model and measure them against FP32.

    Args:
        conf: the typed config (``export``, ``runtime.onnx``).
        tanet, yolo: ``(checkpoint, exported FP32 onnx)`` or None.
    Returns:
        ``{"variants", "models": {name: {variant: file info}}, "accuracy": {name: {variant: figures}}}``.
    """
    from runtime.detector2d import Detector2D
    from runtime.detector3d import Detector3D

    variants = parse_quantize(conf.export.quantize)
    q, onnx_cfg = conf.export.int8, conf.runtime.onnx
    kw = dict(intra_op_threads=onnx_cfg.intra_op_threads, inter_op_threads=onnx_cfg.inter_op_threads,
              providers=onnx_cfg.providers)
    report: Dict[str, Any] = {"variants": variants, "models": {}, "accuracy": {}, "onnx_threads": kw}
    if not variants:
        return report
    if tanet is not None:
        ds_cfg, det_cfg = _ckpt_data(tanet[0])
        fp32 = Detector3D.from_onnx(tanet[1], **kw)
        pcr = fp32.grid.point_cloud_range
        clouds, gts = load_val_lidar(_dataset_or_sim(ds_cfg), pcr, conf.export.accuracy_frames)
        calib = [clouds[i] for i in _spread(len(clouds), q.calibration_frames)]
        report["models"]["tanet_ped"] = _variant_models(tanet[1], variants, lambda: tanet_feeds(calib, fp32.grid),
                                                        conf, q.tanet_fp32_nodes)
        floor = float(det_cfg.get("eval_score_threshold", 0.05))
        thr = float(det_cfg.get("score_threshold", 0.5))
        acc = {"fp32": tanet_accuracy(fp32, clouds, gts, floor, thr)}
        for v in variants:
            acc[v] = tanet_accuracy(Detector3D.from_onnx(variant_path(tanet[1], v), **kw), clouds, gts, floor, thr)
        report["accuracy"]["tanet_ped"] = acc
    if yolo is not None:
        ds_cfg, det_cfg = _ckpt_data(yolo[0])
        val_json = Path(det_cfg["val_json"]) if det_cfg.get("val_json") else _sim_val_json(ds_cfg)
        images, ids, gt = load_val_images(val_json, det_cfg.get("val_images") or None, conf.export.accuracy_frames)
        fp32 = Detector2D.from_onnx(yolo[1], **kw)
        calib = [images[i] for i in _spread(len(images), q.calibration_frames)]
        report["models"]["yolo_person"] = _variant_models(yolo[1], variants, lambda: yolo_feeds(calib, fp32.params),
                                                          conf, q.yolo_fp32_nodes)
        floor = float(det_cfg.get("eval_conf_threshold", 0.001))
        acc = {"fp32": yolo_accuracy(fp32, images, ids, gt, floor)}
        for v in variants:
            acc[v] = yolo_accuracy(Detector2D.from_onnx(variant_path(yolo[1], v), **kw), images, ids, gt, floor)
        report["accuracy"]["yolo_person"] = acc
    for name, acc in report["accuracy"].items():
        for v, figs in acc.items():
            log.info("%s %s: %s", name, v, json.dumps({k: round(x, 4) for k, x in figs.items()}))
    return report


def _dataset_or_sim(ds_cfg: Any) -> Any:
    """The checkpoint's dataset config, or the simulator's default dataset config when it has none."""
    if ds_cfg is not None:
        return ds_cfg
    from configs.schema import DatasetConfig, DatasetKind

    return DatasetConfig(name="sim", kind=DatasetKind.sim, root="data_cache/sim")
