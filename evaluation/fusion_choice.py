"""Choose, on a validation split, whether the fusion keeps the thesis' LiDAR near bound (rule (c)).

Thesis Algorithm 1 drops LiDAR boxes nearer than ``runtime.fusion.lidar_range[0]`` (3 m) on frames a camera looked
at: its KITTI-trained LiDAR detector was unreliable next to the robot, where the cameras see people whole. Whether
that holds depends on the two detectors a user trained, so :func:`choose_lidar_range` compares, on the camera frames
of ``eval.py split=val``'s ablation (``metrics.json``), the F1 (IoU3D 0.25, RoI +-10 m) of the fused row with that of
the "no lidar range" row (``runtime.fusion.enable_lidar_range=false``), and keeps the rule unless turning it off is
strictly better. Only val metrics may be passed: choosing on the test split would report a tuned test figure.
"""
from __future__ import annotations

from typing import Any, Dict, List, Mapping

__all__ = ["FUSED_ROW", "NO_LIDAR_RANGE_ROW", "choose_lidar_range"]

#: Ablation rows compared (:func:`evaluation.ablation.default_rows`, rows "fused" and "no lidar range").
FUSED_ROW = "fused"
NO_LIDAR_RANGE_ROW = "no lidar range"
#: The matching criterion and RoI of the compared figures.
KEY = "iou0.25/roi10"


def _f1(entry: Mapping[str, Any]) -> float:
    tp, fp, fn = (float(entry[k]) for k in ("tp", "fp", "fn"))
    return 2 * tp / (2 * tp + fp + fn) if tp > 0 else 0.0


def _row(rows: List[Mapping[str, Any]], name: str, source: str) -> Mapping[str, Any]:
    for r in rows:
        if r.get("row") == name and r.get("frames") == "camera":
            if KEY not in r:
                raise ValueError(f"{source}: ablation row {name!r} has no {KEY!r} entry")
            return r
    raise ValueError(f"{source}: no ablation row {name!r} on camera frames (run eval.py with eval.ablation=true)")


def choose_lidar_range(metrics: Mapping[str, Any], source: str = "metrics.json") -> Dict[str, Any]:
    """The fusion setting to deploy, from an ``eval.py split=val`` ``metrics.json`` (``source`` names it in errors).

    Returns ``{"overrides": [...], "f1_rule": ..., "f1_no_rule": ..., "recall_rule": ..., "recall_no_rule": ...}``:
    ``overrides`` is ``["runtime.fusion.enable_lidar_range=false"]`` when the fused F1 without the rule is strictly
    higher, else empty (the thesis rule stays).
    """
    split = (metrics.get("meta") or {}).get("split")
    if split == "test":
        raise ValueError(f"{source}: evaluated on the test split; choose the fusion rule on val")
    rows = metrics.get("ablation")
    if not isinstance(rows, list):
        raise ValueError(f"{source}: no 'ablation' list (run eval.py with eval.ablation=true)")
    rule, off = _row(rows, FUSED_ROW, source)[KEY], _row(rows, NO_LIDAR_RANGE_ROW, source)[KEY]
    f1_rule, f1_off = _f1(rule), _f1(off)
    return {"overrides": ["runtime.fusion.enable_lidar_range=false"] if f1_off > f1_rule else [],
            "f1_rule": round(f1_rule, 4), "f1_no_rule": round(f1_off, 4),
            "recall_rule": round(float(rule["recall"]), 4), "recall_no_rule": round(float(off["recall"]), 4)}
