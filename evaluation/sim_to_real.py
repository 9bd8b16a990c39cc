"""Sim-to-real check: an exported TANet-ped on real KITTI frames moved to the robot's viewpoint (KITTI-AGV).

    python -m evaluation.sim_to_real --export-dir outputs/export --kitti-root ../shared/data/kitti_sample \\
        [--out outputs/sim_to_real] [--frames 000000 000001] [--no-png]

Every KITTI object frame (``<root>/training``) goes through :mod:`datasets.kitti_agv` (shifted down to the robot's
LiDAR height, rotated into the five 72-degree copies), in two views: the **full sweep** (no crop) and the
**FOV-cropped view** (the points in front of image_2, as KITTI-AGV training data is). The export's LiDAR detector
runs on each with the runtime's score threshold (``runtime.lidar_score_threshold`` of ``runtime.json``). A
detection within IoU3D >= 0.25 of a labelled pedestrian (one-to-one, best first) is a true box; any other box is a
false one (boxes overlapping an ignore box, e.g. a cyclist, are not counted either way).

Writes ``OUT/frames.json`` (per frame, copy and view: the boxes above the threshold with score, IoU and verdict,
and the best IoU per labelled pedestrian), ``OUT/bev/<frame>_r<k>_<view>.png`` (points, ground truth green,
true boxes blue, false boxes red), and ``OUT/summary.json``: pedestrians found (recall@0.25), false boxes per
sweep (mean, max, by range 0-5 / 5-10 / 10-20 m) per view. The summary is also printed.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from datasets.kitti_agv import AgvParams, KittiAgvDataset
from runtime.config import load_runtime_config
from runtime.iou import iou_3d

__all__ = ["RANGES", "Detect", "check_frame", "check_records", "run_check", "summarise", "scalar_metrics", "main"]

log = logging.getLogger(__name__)

RANGES = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0))
IOU = 0.25

#: A LiDAR detector: points ``(N, 4)`` (robot LiDAR frame) -> boxes ``(K, 7)``, scores ``(K,)``.
Detect = Callable[[np.ndarray], Tuple[np.ndarray, np.ndarray]]


def check_frame(boxes: np.ndarray, scores: np.ndarray, gt: np.ndarray, gt_ignore: np.ndarray) -> Dict[str, Any]:
    """Verdicts of one sweep's detections ``(N, 7)`` against its labelled pedestrians ``gt (M, 7)`` (``gt_ignore``
    ``(M,)``: ignore boxes)."""
    pos, ign = gt[~gt_ignore], gt[gt_ignore]
    iou = iou_3d(boxes, pos) if len(boxes) and len(pos) else np.zeros((len(boxes), len(pos)))
    taken = np.zeros(len(pos), bool)
    verdict = ["false"] * len(boxes)
    best = np.zeros(len(boxes))
    for i in np.argsort(-scores, kind="stable"):
        if len(pos):
            j = int(np.argmax(np.where(taken, -1.0, iou[i])))
            best[i] = iou[i].max()
            if not taken[j] and iou[i, j] >= IOU:
                taken[j] = True
                verdict[i] = "true"
                continue
        if len(ign) and iou_3d(boxes[i:i + 1], ign).max() >= IOU:
            verdict[i] = "ignored"
    dets = [{"box": b.round(3).tolist(), "score": round(float(s), 4), "best_iou": round(float(v), 4), "verdict": d,
             "range_m": round(float(np.hypot(b[0], b[1])), 2)} for b, s, v, d in zip(boxes, scores, best, verdict)]
    ped_best = (iou.max(axis=0) if len(boxes) else np.zeros(len(pos))).round(4).tolist()
    return {"detections": dets, "pedestrians": len(pos), "found": int(taken.sum()), "pedestrian_best_iou": ped_best}


def _bev_png(path: Path, points: np.ndarray, gt: np.ndarray, boxes: np.ndarray, verdicts: List[str], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from runtime.boxes import bev_corners

    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    p = points[:: max(1, len(points) // 20000)]
    ax.scatter(p[:, 0], p[:, 1], s=0.2, c="0.6")
    for b, colour in [(g, "green") for g in gt] + [(b, "blue" if v == "true" else ("0.4" if v == "ignored" else "red"))
                                                    for b, v in zip(boxes, verdicts)]:
        c = bev_corners(b[None])[0]
        ax.fill(c[:, 0], c[:, 1], fill=False, ec=colour, lw=1.2)
    ax.set_xlim(-20, 20)
    ax.set_ylim(-20, 20)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def run_check(export_dir: Path, kitti_root: Path, out: Path, frames: Optional[Sequence[str]] = None,
              png: bool = True) -> Dict[str, Any]:
    """Run the check with an exported detector (module docstring); writes the files and returns the summary."""
    from runtime.detector3d import Detector3D

    rt = load_runtime_config(export_dir / "runtime.json")
    det = Detector3D.from_onnx(export_dir / "tanet_ped.onnx")
    thr = float(rt.lidar_score_threshold)
    records = check_records(det, kitti_root, thr, frames, out / "bev" if png else None)
    out.mkdir(parents=True, exist_ok=True)
    (out / "frames.json").write_text(json.dumps(records, indent=1))
    summary = summarise(records, thr)
    summary.update(export_dir=str(export_dir), kitti_root=str(kitti_root))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def check_records(detect: Detect, kitti_root: Path, thr: float, frames: Optional[Sequence[str]] = None,
                  png_dir: Optional[Path] = None) -> List[Dict[str, Any]]:
    """Per frame, copy and view (full sweep, FOV crop) the verdicts of ``detect`` (points ``(N, 4)`` in the
    robot's LiDAR frame -> boxes ``(K, 7)``, scores ``(K,)``) above ``thr``; BEV PNGs into ``png_dir`` if given."""
    records = []
    for view, crop in (("full", False), ("fov", True)):
        ds = KittiAgvDataset(kitti_root, "all", AgvParams(crop_to_fov=crop))
        for idx in range(len(ds)):
            fid, k = ds.locate(idx)
            if frames and fid not in frames:
                continue
            s = ds[idx]
            boxes, scores = detect(s.points)
            keep = scores >= thr
            boxes, scores = boxes[keep], scores[keep]
            gt = np.asarray(s.boxes.boxes, np.float64).reshape(-1, 7)
            ignore = np.asarray(s.boxes.ignore, bool) | (np.asarray(s.boxes.classes, dtype=object) != "Pedestrian")
            rec = {"frame": fid, "copy": k, "view": view, **check_frame(boxes, scores, gt, ignore)}
            records.append(rec)
            if png_dir is not None:
                _bev_png(png_dir / f"{fid}_r{k}_{view}.png", s.points, gt[~ignore], boxes,
                         [d["verdict"] for d in rec["detections"]],
                         f"{fid} copy {k} ({view}): {rec['found']}/{rec['pedestrians']} found, "
                         f"{sum(d['verdict'] == 'false' for d in rec['detections'])} false boxes >= {thr:g}")
    return records


def scalar_metrics(summary: Dict[str, Any], prefix: str = "sim2real") -> Dict[str, float]:
    """The summary's headline figures as flat floats (for a trainer's log and TensorBoard): per view,
    ``<prefix>/<view>/recall``, ``.../false_per_sweep`` (mean) and ``.../false_per_sweep_max``."""
    out: Dict[str, float] = {}
    for view in ("full", "fov"):
        v = summary.get(view)
        if not v:
            continue
        out[f"{prefix}/{view}/recall"] = float(v["recall"]) if v["recall"] is not None else float("nan")
        out[f"{prefix}/{view}/false_per_sweep"] = float(v["false_per_sweep_mean"])
        out[f"{prefix}/{view}/false_per_sweep_max"] = float(v["false_per_sweep_max"])
    return out


def summarise(records: Sequence[Dict[str, Any]], thr: float) -> Dict[str, Any]:
    """Recall and false boxes per sweep, per view (and by range)."""
    out: Dict[str, Any] = {"score_threshold": thr, "iou3d": IOU}
    for view in sorted({r["view"] for r in records}):
        rs = [r for r in records if r["view"] == view]
        false = [sum(d["verdict"] == "false" for d in r["detections"]) for r in rs]
        by_range = {f"{lo:g}-{hi:g}m": round(float(np.mean([sum(d["verdict"] == "false" and lo <= d["range_m"] < hi
                                                                for d in r["detections"]) for r in rs])), 3)
                    for lo, hi in RANGES}
        peds = sum(r["pedestrians"] for r in rs)
        out[view] = {"sweeps": len(rs), "pedestrians": peds, "found": sum(r["found"] for r in rs),
                     "recall": round(sum(r["found"] for r in rs) / peds, 4) if peds else None,
                     "false_per_sweep_mean": round(float(np.mean(false)), 3) if false else None,
                     "false_per_sweep_max": int(max(false)) if false else None,
                     "false_per_sweep_by_range": by_range,
                     "false_per_sweep": {f"{r['frame']}_r{r['copy']}": f for r, f in zip(rs, false)}}
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", type=Path, required=True, help="export.py output (runtime.json, tanet_ped.onnx)")
    ap.add_argument("--kitti-root", type=Path, required=True, help="KITTI object root holding training/")
    ap.add_argument("--out", type=Path, default=Path("outputs/sim_to_real"))
    ap.add_argument("--frames", nargs="+", default=None, help="KITTI frame ids (default: all)")
    ap.add_argument("--no-png", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not (args.export_dir / "runtime.json").is_file() or not (args.export_dir / "tanet_ped.onnx").is_file():
        ap.error(f"--export-dir {args.export_dir}: needs runtime.json and tanet_ped.onnx (run export.py)")
    if not (args.kitti_root / "training").is_dir():
        ap.error(f"--kitti-root {args.kitti_root}: no training/ folder")
    summary = run_check(args.export_dir, args.kitti_root, args.out, args.frames, not args.no_png)
    brief = {v: {k: summary[v][k] for k in ("recall", "found", "pedestrians", "false_per_sweep_mean",
                                            "false_per_sweep_max")} for v in ("full", "fov") if v in summary}
    sys.stdout.write(json.dumps(brief, indent=1) + "\n")
    log.info("wrote %s", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
