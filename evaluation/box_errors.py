"""Where a LiDAR detector's AP3D@0.5 goes: the box errors of the best detection of every labelled pedestrian.

    python -m evaluation.box_errors --export-dir outputs/export --split-dir data_cache/sim/<hash>/val \\
        [--every 5] [--score 0.3] [--out outputs/box_errors.json]

The export's TANet-ped (``tanet_ped.onnx``, torch-free runtime) runs on every ``--every``-th LiDAR frame of the
robot-format sequences under ``--split-dir`` with its score cut-off lowered to ``--score``. Each labelled,
non-ignore pedestrian inside the model's BEV range is paired with the detection of highest IoU3D; pairs with IoU3D
>= 0.25 are *matched*. For the matched pairs the report gives, per box parameter (LiDAR frame, metres / radians,
yaw folded to [-pi/2, pi/2) since a pedestrian's heading is ambiguous by pi), the median signed error (a bias),
the median and 90th percentile of the absolute error, and how many matched pairs would reach IoU3D >= 0.5 if one
group of errors (centre xy, z, size l/w/h, yaw) were removed: the group whose removal helps most is what limits
AP3D@0.5. Prints the table and writes it as JSON.
"""
from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from tqdm import tqdm

from evaluation._cli import report_main
from runtime.iou import iou_3d, pair_overlap

__all__ = ["PARAMS", "GROUPS", "pair_errors", "summarise_errors", "main"]

log = logging.getLogger(__name__)

#: The error columns of :func:`pair_errors` (prediction minus ground truth).
PARAMS = ("x", "y", "z", "l", "w", "h", "yaw")
#: Error groups removed in turn by :func:`summarise_errors` (column indices into the box).
GROUPS = {"centre xy": (0, 1), "z": (2,), "size lwh": (3, 4, 5), "yaw": (6,)}
MATCH_IOU = 0.25
GOOD_IOU = 0.5


def _fold_yaw(d: np.ndarray) -> np.ndarray:
    return (d + np.pi / 2) % np.pi - np.pi / 2


def pair_errors(gt: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best detection per ground-truth box.

    Args:
        gt: ``(M, 7)`` ground-truth boxes; pred: ``(K, 7)`` detections (both LiDAR frame).
    Returns:
        ``(iou (M,), errors (M, 7), best (M,))``: the best IoU3D, ``pred[best] - gt`` with the yaw folded, the index
        of the best detection; a box no detection overlaps has IoU 0, NaN errors and index -1.
    """
    gt = np.asarray(gt, np.float64).reshape(-1, 7)
    pred = np.asarray(pred, np.float64).reshape(-1, 7)
    if not len(pred) or not len(gt):
        return np.zeros(len(gt)), np.full((len(gt), 7), np.nan), np.full(len(gt), -1)
    iou = iou_3d(gt, pred)
    best = iou.argmax(axis=1)
    best_iou = iou[np.arange(len(gt)), best]
    err = pred[best] - gt
    err[:, 6] = _fold_yaw(err[:, 6])
    none = best_iou <= 0.0
    err[none], best[none] = np.nan, -1
    return best_iou, err, best


def summarise_errors(gt: np.ndarray, iou: np.ndarray, errors: np.ndarray) -> Dict[str, Any]:
    """The report of :mod:`evaluation.box_errors` from all pairs: ``gt (M, 7)``, their ``iou (M,)`` and
    ``errors (M, 7)`` (:func:`pair_errors`, concatenated over frames)."""
    gt = np.asarray(gt, np.float64).reshape(-1, 7)
    m = np.asarray(iou) >= MATCH_IOU
    out: Dict[str, Any] = {"gt": int(len(gt)), "matched@0.25": int(m.sum()),
                           "iou3d>=0.5_of_matched": float(np.mean(iou[m] >= GOOD_IOU)) if m.any() else float("nan")}
    if not m.any():
        return out
    e, g = errors[m], gt[m]
    out["errors"] = {p: {"median": float(np.median(e[:, i])), "median_abs": float(np.median(np.abs(e[:, i]))),
                         "p90_abs": float(np.percentile(np.abs(e[:, i]), 90))} for i, p in enumerate(PARAMS)}
    out["centre_error_median_m"] = float(np.median(np.hypot(e[:, 0], e[:, 1])))
    removed = {}
    for name, cols in GROUPS.items():
        fixed = e.copy()
        fixed[:, list(cols)] = 0.0
        p = g + fixed
        removed[name] = float(np.mean(pair_overlap("iou_3d", g, p) >= GOOD_IOU))
    out["iou3d>=0.5_with_group_removed"] = removed
    return out


def _format(rep: Dict[str, Any]) -> str:
    lines = [f"ground truth {rep['gt']}, matched (IoU3D >= 0.25) {rep['matched@0.25']}, of them IoU3D >= 0.5: "
             f"{rep['iou3d>=0.5_of_matched']:.3f}"]
    if "errors" in rep:
        lines.append("param  median(bias)  median|err|  p90|err|")
        lines += [f"{p:5s}  {v['median']:+12.3f}  {v['median_abs']:11.3f}  {v['p90_abs']:8.3f}"
                  for p, v in rep["errors"].items()]
        lines.append("IoU3D >= 0.5 of matched with one error group removed: " + ", ".join(
            f"{k} {v:.3f}" for k, v in rep["iou3d>=0.5_with_group_removed"].items()))
    return "\n".join(lines)


def run(export_dir: Path, split_dir: Path, every: int, score: float) -> Dict[str, Any]:
    """Run the export's LiDAR detector over ``split_dir`` and summarise (see the module docstring)."""
    from evaluation._frames import export_and_split

    det, src = export_and_split(export_dir, split_dir)
    det.params = replace(det.params, score_threshold=score)  # the export's own cut-off is usually higher
    pcr = np.asarray(det.grid.point_cloud_range, np.float64)
    gts: List[np.ndarray] = []
    ious: List[np.ndarray] = []
    errs: List[np.ndarray] = []
    for i in tqdm(range(0, len(src), every), desc="box errors", unit="frame", disable=not sys.stderr.isatty()):
        points, labels = src.load(i)
        g = labels.boxes[~labels.ignore]
        g = g[(g[:, 0] >= pcr[0]) & (g[:, 0] < pcr[3]) & (g[:, 1] >= pcr[1]) & (g[:, 1] < pcr[4])]
        boxes, _ = det(points)
        iou, err, _ = pair_errors(g, boxes)
        gts.append(g), ious.append(iou), errs.append(err)
    rep = summarise_errors(np.concatenate(gts), np.concatenate(ious), np.concatenate(errs))
    rep.update(export_dir=str(export_dir), split_dir=str(split_dir), every=every, score=score)
    return rep


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", type=Path, required=True, help="export.py output (tanet_ped.onnx)")
    ap.add_argument("--split-dir", type=Path, required=True, help="a folder of robot-format sequences")
    ap.add_argument("--every", type=int, default=5, help="every k-th frame")
    ap.add_argument("--score", type=float, default=0.3, help="lowest detection score kept")
    ap.add_argument("--out", type=Path, default=None, help="JSON report (default: not written)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.every < 1:
        ap.error("--every must be >= 1")
    return report_main("box_errors", lambda: run(args.export_dir, args.split_dir, args.every, args.score),
                       lambda rep: f"box errors ({args.export_dir} on {args.split_dir}):\n{_format(rep)}", args.out)


if __name__ == "__main__":
    raise SystemExit(main())
