"""Person-shaped YOLO anchors: k-means (1 - IoU distance) of a COCO json's person boxes, as Darknet's
``calc_anchors`` and YOLOv5's autoanchor do.

The Darknet anchors of yolov4(-tiny).cfg were clustered on all 80 COCO classes and are nearly square; standing people
are about four times taller than wide, so a person-only model regresses every box far from its anchor. The clusters
here are computed in **network-input pixels** (each box scaled by the letterbox factor ``input_size / max(W, H)`` of
its image) and fill exactly the anchor slots the variant's heads use (``YoloParams.masks``; yolov4-tiny's anchor 0 is
used by no head and gets a copy of the smallest cluster).

CLI::

    python -m datasets.yolo_anchors --json data_cache/sim/<hash>/train/coco.json --variant yolov4-tiny

prints one JSON line: the anchors, their mean best IoU with the boxes against the variant's Darknet anchors, and the
Hydra override ``detector.anchors=[w0,h0,w1,h1,...]`` (flat, as in a Darknet cfg).
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from runtime.yolo_post import YoloParams

from .coco import load_coco_person

__all__ = ["box_sizes", "shape_iou", "kmeans_anchors", "anchors_for_variant", "mean_best_iou", "main"]

log = logging.getLogger(__name__)


def box_sizes(json_path: str | Path, input_size: int) -> np.ndarray:
    """``(N, 2)`` person box ``(w, h)`` of a COCO json in network-input pixels (letterboxed to ``input_size``);
    ignore regions are left out."""
    records, _, _ = load_coco_person(json_path, check_files=False)
    out = []
    for r in records:
        if len(r.boxes):
            scale = input_size / max(r.width, r.height)
            out.append((r.boxes[:, 2:4] - r.boxes[:, 0:2]) * scale)
    wh = np.concatenate(out).astype(np.float64) if out else np.zeros((0, 2))
    return wh[(wh > 0).all(axis=1)]


def shape_iou(wh: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """IoU ``(N, K)`` of boxes ``(N, 2)`` and anchors ``(K, 2)`` centred on each other (sizes in the same unit)."""
    inter = np.minimum(wh[:, None, 0], anchors[None, :, 0]) * np.minimum(wh[:, None, 1], anchors[None, :, 1])
    return inter / (wh.prod(axis=1)[:, None] + anchors.prod(axis=1)[None, :] - inter)


def mean_best_iou(wh: np.ndarray, anchors: np.ndarray) -> float:
    """Mean over the boxes of the IoU with their best anchor (the fit the clustering maximises)."""
    return float(shape_iou(wh, np.asarray(anchors, dtype=np.float64)).max(axis=1).mean()) if len(wh) else float("nan")


def kmeans_anchors(wh: np.ndarray, k: int, iters: int = 300, seed: int = 0, restarts: int = 5) -> np.ndarray:
    """``k`` cluster sizes ``(k, 2)`` of boxes ``wh (N, 2)`` under the 1 - IoU distance (medians as centres),
    sorted by area: the best (highest mean best IoU) of ``restarts`` runs from k-means++ starts. Deterministic
    for a ``seed``; needs at least ``k`` boxes."""
    if len(wh) < k:
        raise ValueError(f"k-means anchors: {len(wh)} boxes for {k} anchors")
    rng = np.random.default_rng(seed)
    best, best_fit = None, -1.0
    for _ in range(max(1, restarts)):
        centres = _kmeans_pp(wh, k, rng)
        for _ in range(iters):
            assign = shape_iou(wh, centres).argmax(axis=1)
            new = np.array([np.median(wh[assign == j], axis=0) if (assign == j).any() else centres[j]
                            for j in range(k)])
            if np.allclose(new, centres):
                break
            centres = new
        fit = mean_best_iou(wh, centres)
        if fit > best_fit:
            best, best_fit = centres, fit
    return best[np.argsort(best.prod(axis=1), kind="stable")]


def _kmeans_pp(wh: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ start: each next centre drawn with probability proportional to (1 - IoU to the nearest)^2."""
    centres = [wh[rng.integers(len(wh))]]
    for _ in range(1, k):
        d = (1.0 - shape_iou(wh, np.array(centres)).max(axis=1)) ** 2
        centres.append(wh[rng.choice(len(wh), p=d / d.sum())] if d.sum() > 0 else wh[rng.integers(len(wh))])
    return np.array(centres, dtype=np.float64)


def anchors_for_variant(wh: np.ndarray, variant: str, seed: int = 0) -> np.ndarray:
    """The variant's full anchor list ``(K, 2)``: clusters in the slots its heads use (by area, in slot order,
    since the heads' masks ascend with stride), unused slots a copy of the nearest used one."""
    params = YoloParams.for_variant(variant)
    used = list(params.used_anchors)
    clusters = kmeans_anchors(wh, len(used), seed=seed)
    out = np.zeros((len(params.anchors), 2))
    out[used] = clusters
    for i in set(range(len(out))) - set(used):
        out[i] = out[min(used, key=lambda j: abs(j - i))]
    return np.round(out, 1)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m datasets.yolo_anchors", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, type=Path, help="COCO json of the training images")
    ap.add_argument("--variant", default="yolov4-tiny", choices=["yolov4", "yolov4-tiny"])
    ap.add_argument("--input-size", type=int, default=416)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    wh = box_sizes(args.json, args.input_size)
    anchors = anchors_for_variant(wh, args.variant, args.seed)
    params = YoloParams.for_variant(args.variant)
    used = list(params.used_anchors)  # the fit of the slots some head uses
    darknet = np.array(params.anchors)[used]
    flat = ",".join(f"{v:g}" for v in anchors.ravel())
    print(json.dumps({"boxes": int(len(wh)), "anchors": anchors.tolist(),  # noqa: T201 -- the CLI's output
                      "mean_best_iou": round(mean_best_iou(wh, anchors[used]), 4),
                      "mean_best_iou_darknet": round(mean_best_iou(wh, darknet), 4),
                      "override": f"detector.anchors=[{flat}]"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
