"""Where a camera detector's AP50 goes: recall at IoU 0.5 by person size, and false boxes per image.

    python -m evaluation.camera_recall --export-dir outputs/export --json data_cache/sim/<hash>/val/coco.json \\
        [--scores 0.05 0.25 0.5] [--out outputs/camera_recall.json]

The export's YOLO person detector (``yolo_person.onnx``, torch-free runtime, its letterbox and NMS) runs on every
image of a COCO json with its confidence cut-off lowered to the smallest ``--scores`` value. Each labelled person
is *found at s* when a detection of score >= s overlaps it at IoU >= 0.5; a detection is *false* when it overlaps
no labelled person at IoU >= 0.5 and no ignore region at IoU >= 0.5. The report gives, per COCO size class of the
labelled box (area < 32^2, < 96^2, larger; original-image pixels), the count, the recall at each score and the
median best IoU, and the false boxes per image at each score. A size class whose recall stays low even at the
lowest score caps AP50 whatever the ranking: the detector does not see those people at this input size.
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
from runtime.nms import iou_2d_xyxy

__all__ = ["SIZE_CLASSES", "match_image", "summarise", "run", "main"]

log = logging.getLogger(__name__)

#: COCO's size classes: (name, lowest area, highest area), px^2 of the original image.
SIZE_CLASSES = (("small", 0.0, 32.0 ** 2), ("medium", 32.0 ** 2, 96.0 ** 2), ("large", 96.0 ** 2, float("inf")))
MATCH_IOU = 0.5


def match_image(gt: np.ndarray, ignore: np.ndarray, boxes: np.ndarray,
                scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image's matching, all boxes ``(., 4)`` ``x1, y1, x2, y2`` pixels.

    Args:
        gt: ``(M, 4)`` labelled people; ignore: ``(K, 4)`` ignore regions; boxes, scores: ``(N, 4)``, ``(N,)``
            detections.
    Returns:
        ``(best_score (M,), best_iou (M,), false_scores (F,))``: per person the highest score among detections at
        IoU >= 0.5 (0 when none) and its best IoU with any detection; the scores of the false detections.
    """
    gt, ignore, boxes = (np.asarray(a, np.float64).reshape(-1, 4) for a in (gt, ignore, boxes))
    scores = np.asarray(scores, np.float64).reshape(-1)
    if len(scores) != len(boxes):
        raise ValueError(f"match_image: {len(boxes)} boxes but {len(scores)} scores")
    iou = iou_2d_xyxy(boxes, gt)  # (N, M)
    hit = iou >= MATCH_IOU
    best_score = np.where(hit, scores[:, None], 0.0).max(axis=0) if len(boxes) else np.zeros(len(gt))
    best_iou = iou.max(axis=0) if len(boxes) else np.zeros(len(gt))
    on_ignore = (iou_2d_xyxy(boxes, ignore) >= MATCH_IOU).any(axis=1) if len(ignore) else np.zeros(len(boxes), bool)
    false = ~hit.any(axis=1) & ~on_ignore
    return best_score, best_iou, scores[false]


def summarise(areas: np.ndarray, best_score: np.ndarray, best_iou: np.ndarray, false_scores: np.ndarray,
              images: int, score_cuts: Sequence[float]) -> Dict[str, Any]:
    """The report (module docstring) from every person's box area (px^2), best matched score and best IoU, and
    every false detection's score, over ``images`` images."""
    areas, best_score, best_iou = (np.asarray(a, np.float64).reshape(-1) for a in (areas, best_score, best_iou))
    false_scores = np.asarray(false_scores, np.float64).reshape(-1)
    cuts = [float(s) for s in score_cuts]
    out: Dict[str, Any] = {"images": int(images), "people": int(len(areas)), "by_size": {}}
    for name, lo, hi in SIZE_CLASSES:
        m = (areas >= lo) & (areas < hi)
        out["by_size"][name] = {
            "people": int(m.sum()),
            "share": float(m.mean()) if len(areas) else float("nan"),
            "recall@0.5": {f"{s:g}": float(np.mean(best_score[m] >= s)) if m.any() else float("nan") for s in cuts},
            "median_best_iou": float(np.median(best_iou[m])) if m.any() else float("nan")}
    out["recall@0.5"] = {f"{s:g}": float(np.mean(best_score >= s)) if len(areas) else float("nan") for s in cuts}
    out["false_per_image"] = {f"{s:g}": float((false_scores >= s).sum() / max(images, 1)) for s in cuts}
    return out


def _format(rep: Dict[str, Any]) -> str:
    cuts = list(rep["recall@0.5"])
    lines = [f"{rep['images']} images, {rep['people']} people; recall at IoU 0.5 for score >= " + " / ".join(cuts),
             "size    people  share  recall            median best IoU"]
    for name, r in rep["by_size"].items():
        rec = " / ".join(f"{r['recall@0.5'][c]:.3f}" for c in cuts)
        lines.append(f"{name:7s} {r['people']:6d}  {r['share']:.3f}  {rec:16s}  {r['median_best_iou']:.3f}")
    lines.append("all            " + " / ".join(f"{rep['recall@0.5'][c]:.3f}" for c in cuts))
    lines.append("false boxes per image: " + " / ".join(f"{rep['false_per_image'][c]:.3f}" for c in cuts))
    return "\n".join(lines)


def run(export_dir: Path, json_path: Path, score_cuts: Sequence[float], batch: int = 8) -> Dict[str, Any]:
    """Run the export's camera detector over ``json_path``'s images and summarise (module docstring)."""
    from datasets.coco import CocoPersonDataset
    from runtime.detector2d import Detector2D

    onnx = Path(export_dir) / "yolo_person.onnx"
    if not onnx.is_file():
        raise FileNotFoundError(f"{onnx}: no exported YOLO person detector (run export.py)")
    det = Detector2D.from_onnx(onnx)
    det.params = replace(det.params, conf_threshold=min(score_cuts))  # the export's own cut-off is usually higher
    ds = CocoPersonDataset(json_path)
    areas: List[np.ndarray] = []
    best_s: List[np.ndarray] = []
    best_i: List[np.ndarray] = []
    false: List[np.ndarray] = []
    for s in tqdm(range(0, len(ds), batch), desc="camera recall", unit="batch", disable=not sys.stderr.isatty()):
        items = [ds[i] for i in range(s, min(s + batch, len(ds)))]
        for item, (boxes, scores) in zip(items, det([it["image"] for it in items])):
            g = item["boxes"]
            bs, bi, fs = match_image(g, item["ignore"], boxes, scores)
            areas.append((g[:, 2] - g[:, 0]) * (g[:, 3] - g[:, 1])), best_s.append(bs), best_i.append(bi)
            false.append(fs)
    rep = summarise(np.concatenate(areas), np.concatenate(best_s), np.concatenate(best_i), np.concatenate(false),
                    len(ds), score_cuts)
    rep.update(export_dir=str(export_dir), json=str(json_path), input_size=int(det.input_size))
    return rep


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", type=Path, required=True, help="export.py output (yolo_person.onnx)")
    ap.add_argument("--json", type=Path, required=True, help="a COCO json (images beside it)")
    ap.add_argument("--scores", type=float, nargs="+", default=[0.05, 0.25, 0.5], help="score cut-offs")
    ap.add_argument("--out", type=Path, default=None, help="JSON report (default: not written)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if any(not 0.0 < s <= 1.0 for s in args.scores):
        ap.error("--scores must lie in (0, 1]")
    return report_main("camera_recall", lambda: run(args.export_dir, args.json, sorted(args.scores)),
                       lambda rep: f"camera recall ({args.export_dir} on {args.json}):\n{_format(rep)}", args.out)


if __name__ == "__main__":
    raise SystemExit(main())
