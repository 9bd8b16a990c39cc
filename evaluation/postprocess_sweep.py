"""Choose TANet-ped's NMS and box-voting overlaps on a labelled split, without retraining.

    python -m evaluation.postprocess_sweep --export-dir outputs/export --split-dir data_cache/sim/<hash>/val \\
        --grid 0.5,0 0.3,0 0.3,0.3 0.2,0.2 [--every 1] [--out report.json]

Runs the exported graph once per frame (every ``--every``-th), keeps its raw outputs, and decodes them with
each ``nms_iou,vote_iou`` pair of ``--grid`` (``runtime.detector3d.decode_tanet_outputs``, the robot's
post-processing, at the evaluation's low score cut-off ``--score``), then scores each with the training
evaluation (:func:`evaluation.detection3d.evaluate_detections`: AP3D / APBEV at IoU 0.25 and 0.5, +-10 m, and
recall / precision at ``--score``, i.e. the most recall the detector has). Prints one JSON line per pair. Choose on val, report on test once.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from tqdm import tqdm

from evaluation._cli import write_json

log = logging.getLogger(__name__)

#: Metrics printed per grid point.
KEYS = ("ap3d@0.25/roi10", "ap3d@0.50/roi10", "apbev@0.25/roi10", "apbev@0.50/roi10", "recall@0.25/roi10",
        "precision@0.25/roi10")


def parse_grid(items: Sequence[str]) -> List[Tuple[float, float]]:
    """``["0.3,0.3", ...]`` -> ``[(nms_iou, vote_iou), ...]``; ValueError naming the bad item."""
    out = []
    for it in items:
        parts = it.split(",")
        try:
            nms, vote = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"--grid item {it!r}: expected 'nms_iou,vote_iou', e.g. 0.3,0.3") from None
        if not (0.0 <= nms <= 1.0 and 0.0 <= vote <= 1.0):
            raise ValueError(f"--grid item {it!r}: both overlaps must lie in [0, 1]")
        out.append((nms, vote))
    return out


def sweep(raws: Sequence[Optional[Dict[str, np.ndarray]]], gts: Sequence[Tuple[np.ndarray, np.ndarray]],
          anchors: np.ndarray, params: Any, grid: Sequence[Tuple[float, float]]) -> List[Dict[str, float]]:
    """Metrics of every grid point from the graph's raw outputs per frame (``None``: no pillar) and the labels
    ``(boxes (M, 7), ignore (M,))`` per frame; ``params`` the export's ``PostProcess3DParams``."""
    from evaluation.detection3d import evaluate_detections
    from runtime.detector3d import decode_tanet_outputs

    empty = (np.zeros((0, 7), np.float32), np.zeros(0, np.float32))
    rows = []
    for nms, vote in grid:
        p = replace(params, nms_iou=nms, vote_iou=vote)
        preds = [empty if r is None else decode_tanet_outputs(r, anchors, p) for r in raws]
        m = evaluate_detections(preds, list(gts), score_threshold=params.score_threshold)
        rows.append({"nms_iou": nms, "vote_iou": vote, **{k: round(float(m[k]), 4) for k in KEYS}})
    return rows


def run(export_dir: Path, split_dir: Path, grid: Sequence[Tuple[float, float]], every: int,
        score: float) -> List[Dict[str, float]]:
    """Raw outputs of ``export_dir``'s TANet-ped over ``split_dir`` (robot-format sequences), then :func:`sweep`."""
    from evaluation._frames import export_and_split

    det, src = export_and_split(export_dir, split_dir)
    raws, gts = [], []
    for i in tqdm(range(0, len(src), every), desc="raw outputs", unit="frame", disable=not sys.stderr.isatty()):
        points, labels = src.load(i)
        raws.append(det.raw(points))
        gts.append((labels.boxes.astype(np.float32), labels.ignore.astype(bool)))
    # the evaluation's low cut-off for the AP curve; precision / recall are reported at it too
    return sweep(raws, gts, det.anchors, replace(det.params, score_threshold=score), grid)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", type=Path, required=True, help="export.py output (tanet_ped.onnx)")
    ap.add_argument("--split-dir", type=Path, required=True, help="a folder of robot-format sequences")
    ap.add_argument("--grid", nargs="+", default=["0.5,0", "0.3,0", "0.3,0.3", "0.2,0.2"],
                    help="nms_iou,vote_iou pairs (vote 0: off)")
    ap.add_argument("--every", type=int, default=1, help="every k-th frame")
    ap.add_argument("--score", type=float, default=0.05, help="lowest detection score kept (the AP curve's end)")
    ap.add_argument("--out", type=Path, default=None, help="JSON report (default: not written)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.every < 1:
        ap.error("--every must be >= 1")
    try:
        grid = parse_grid(args.grid)
        rows = run(args.export_dir, args.split_dir, grid, args.every, args.score)
    except (FileNotFoundError, ValueError) as exc:
        log.error("postprocess_sweep: %s", exc)
        return 2
    for r in rows:
        print(json.dumps({"export_dir": str(args.export_dir), "split_dir": str(args.split_dir), "every": args.every,
                          **r}))
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
