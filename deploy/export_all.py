"""What ``python export.py`` does: find the checkpoints, export both detectors, check parity, write the runtime
config and a report.

Output folder (``export.out_dir``, default ``${work_dir}/export``):

* ``tanet_ped.onnx``, ``yolo_person.onnx``: the graphs with their metadata (:mod:`runtime.onnx_meta`). Each is
  written under a temporary name and moved into place only after its parity check passed; a failed check
  leaves ``<name>.parity_failed.onnx`` for inspection and raises :class:`deploy.parity.ParityError`.
* ``runtime.json``: the resolved ``runtime`` section of the export command (thresholds, fusion, conversion,
  tracker, onnx session options), the same keys as :class:`runtime.config.RuntimeConfig`.
* ``export_report.json``: per model the source checkpoint, config hash, step, file size and parity figures.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

from configs.schema import Config

from .checkpoints import TANET_NAMES, YOLO_NAMES, CheckpointError, dataset_config, find_latest, load
from .metadata import export_info, tanet_meta, write_metadata, yolo_meta
from .quantize import parse_quantize

__all__ = ["TANET_FILE", "YOLO_FILE", "RUNTIME_FILE", "REPORT_FILE", "resolve_checkpoints", "export_tanet",
           "export_yolo", "run_export"]

log = logging.getLogger(__name__)

TANET_FILE = "tanet_ped.onnx"
YOLO_FILE = "yolo_person.onnx"
RUNTIME_FILE = "runtime.json"
REPORT_FILE = "export_report.json"
QUANT_REPORT_FILE = "quantize_report.json"


def _given_or_latest(given: str, work_dir: str, names: Tuple[str, ...], what: str, key: str
                     ) -> Tuple[Optional[Path], list]:
    if given:
        path = Path(given)
        if not path.is_file():
            raise CheckpointError(f"{key}={given!r}: no such checkpoint")
        return path, []
    path, searched = find_latest(work_dir, names)
    if path is None:
        log.info("no %s checkpoint (searched %s): skipping %s", what, ", ".join(f"{f}/*/last.pt" for f in searched),
                 what)
    else:
        log.info("%s: newest checkpoint %s", what, path)
    return path, searched


def resolve_checkpoints(conf: Config) -> Tuple[Optional[Path], Optional[Path]]:
    """``(tanet, yolo)`` checkpoint paths: ``export.tanet_ckpt`` / ``export.yolo_ckpt`` when set (must exist),
    else the newest ``last.pt`` of each; None = skip. Raises FileNotFoundError when neither exists."""
    ex = conf.export
    tanet, s1 = _given_or_latest(ex.tanet_ckpt, conf.work_dir, TANET_NAMES, "TANet-ped", "export.tanet_ckpt")
    yolo, s2 = _given_or_latest(ex.yolo_ckpt, conf.work_dir, YOLO_NAMES, "YOLO person", "export.yolo_ckpt")
    if tanet is None and yolo is None:
        raise FileNotFoundError("nothing to export: no last.pt under " + ", ".join(f"{f}/*/" for f in s1 + s2)
                                + " (train first, or set export.tanet_ckpt / export.yolo_ckpt)")
    return tanet, yolo


def _finish(tmp: Path, final: Path, parity: Any) -> None:
    from .parity import ParityError

    try:
        parity.check()
    except ParityError:
        failed = final.with_suffix(".parity_failed.onnx")
        os.replace(tmp, failed)
        log.error("parity check failed: the model is left at %s", failed)
        raise
    os.replace(tmp, final)


def export_tanet(conf: Config, ckpt_path: Path, out_dir: Path) -> Dict[str, Any]:
    """Export one TANet-ped checkpoint to ``out_dir/tanet_ped.onnx``; returns its report entry."""
    from runtime.detector3d import INPUT_NAMES, Detector3D

    from .export_tanet import example_inputs, export_tanet_onnx, load_tanet
    from .parity import simulate_val_frames, tanet_parity

    t0 = time.perf_counter()
    ckpt = load(ckpt_path)
    tanet = load_tanet(ckpt, ckpt_path)
    n = conf.export.parity_samples
    frames = simulate_val_frames(dataset_config(ckpt), n, with_cameras=False) if n > 0 else []
    clouds = [f.points for f in frames]
    final, tmp = out_dir / TANET_FILE, out_dir / f".{TANET_FILE}.tmp"
    export_tanet_onnx(tanet, tmp, conf.export.opset, example_inputs(tanet.grid, clouds[0] if clouds else None))
    info = export_info(ckpt, ckpt_path, conf.export.opset)
    det = dataclasses.replace(tanet.det, **{n: getattr(conf.export, n) for n in ("nms_iou", "vote_iou")
                                            if getattr(conf.export, n) is not None})
    meta = tanet_meta(det, tanet.arch.total_stride, conf.runtime, info, INPUT_NAMES, tanet.model.output_names)
    write_metadata(tmp, meta.to_metadata())
    onnx_cfg = conf.runtime.onnx
    detector = Detector3D.from_onnx(tmp, onnx_cfg.intra_op_threads, onnx_cfg.inter_op_threads, onnx_cfg.providers)
    parity = tanet_parity(tanet, detector, clouds, conf.export.parity_tolerance)
    _finish(tmp, final, parity)
    return {"onnx": str(final), "bytes": final.stat().st_size, **info.to_dict(), "parity": parity.to_dict(),
            "seconds": round(time.perf_counter() - t0, 2)}


def export_yolo(conf: Config, ckpt_path: Path, out_dir: Path) -> Dict[str, Any]:
    """Export one YOLO person checkpoint to ``out_dir/yolo_person.onnx``; returns its report entry."""
    from runtime.detector2d import INPUT_NAME, Detector2D

    from .export_yolo import export_yolo_onnx, load_yolo, output_names
    from .parity import camera_batches, simulate_val_frames, yolo_parity

    t0 = time.perf_counter()
    ckpt = load(ckpt_path)
    yolo = load_yolo(ckpt, ckpt_path)
    final, tmp = out_dir / YOLO_FILE, out_dir / f".{YOLO_FILE}.tmp"
    export_yolo_onnx(yolo, tmp, conf.export.opset)
    info = export_info(ckpt, ckpt_path, conf.export.opset)
    meta = yolo_meta(yolo.det, conf.runtime, info, [INPUT_NAME], output_names(yolo.model))
    write_metadata(tmp, meta.to_metadata())
    onnx_cfg = conf.runtime.onnx
    detector = Detector2D.from_onnx(tmp, onnx_cfg.intra_op_threads, onnx_cfg.inter_op_threads, onnx_cfg.providers)
    n = conf.export.parity_samples
    frames = simulate_val_frames(dataset_config(ckpt), n, with_cameras=True) if n > 0 else []
    parity = yolo_parity(yolo, detector, camera_batches(frames), conf.export.parity_tolerance)
    _finish(tmp, final, parity)
    return {"onnx": str(final), "bytes": final.stat().st_size, "variant": yolo.det.variant,
            "input_size": yolo.det.input_size, **info.to_dict(), "parity": parity.to_dict(),
            "seconds": round(time.perf_counter() - t0, 2)}


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def _remove_stale_variants(out_dir: Path, files: list, keep: list) -> None:
    """Reduced-precision files of a model exported anew that this export does not rewrite: removed (they belong
    to the previous weights)."""
    from runtime.onnx_meta import VARIANTS, variant_path

    for name in filter(None, files):
        for v in VARIANTS[1:]:
            old = variant_path(out_dir / name, v)
            if v not in keep and old.exists():
                log.warning("%s: from an earlier export of other weights: removed (export.quantize=%s)", old,
                            ",".join(keep) or "none")
                old.unlink()


def run_export(conf: Config, runtime_plain: Dict[str, Any]) -> Dict[str, Any]:
    """Export the checkpoints chosen by :func:`resolve_checkpoints` into ``conf.export.out_dir``.

    Args:
        conf: the typed export config (``export``, ``runtime``, ``work_dir``).
        runtime_plain: the resolved ``runtime`` section as plain data (written to ``runtime.json``).
    Returns:
        The report (also written to ``export_report.json``).
    """
    tanet_path, yolo_path = resolve_checkpoints(conf)
    out_dir = Path(conf.export.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report: Dict[str, Any] = {"export_time": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
                              "out_dir": str(out_dir), "opset": conf.export.opset, "models": {}, "skipped": []}
    if tanet_path is not None:
        report["models"]["tanet_ped"] = export_tanet(conf, tanet_path, out_dir)
    else:
        report["skipped"].append("tanet_ped")
    if yolo_path is not None:
        report["models"]["yolo_person"] = export_yolo(conf, yolo_path, out_dir)
    else:
        report["skipped"].append("yolo_person")
    _remove_stale_variants(out_dir, [TANET_FILE if "tanet_ped" in report["models"] else None,
                                     YOLO_FILE if "yolo_person" in report["models"] else None],
                           parse_quantize(conf.export.quantize))
    if parse_quantize(conf.export.quantize):
        from .quantize import export_variants

        done = report["models"]
        quant = export_variants(conf, (tanet_path, out_dir / TANET_FILE) if "tanet_ped" in done else None,
                                (yolo_path, out_dir / YOLO_FILE) if "yolo_person" in done else None)
        for name, files in quant["models"].items():
            report["models"][name]["variants"] = files
        _write_json(out_dir / QUANT_REPORT_FILE, quant)
        report["quantize_report"] = str(out_dir / QUANT_REPORT_FILE)
    _write_json(out_dir / RUNTIME_FILE, runtime_plain)
    report["runtime_json"] = str(out_dir / RUNTIME_FILE)
    _write_json(out_dir / REPORT_FILE, report)
    log.info("exported %s to %s (report %s)", ", ".join(report["models"]) or "nothing", out_dir,
             out_dir / REPORT_FILE)
    return report
