"""``report.md`` and the stdout summary of ``eval.py`` from ``metrics.json`` (laid out like the thesis tables,
with the thesis numbers beside ours where the thesis has them)."""
from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Sequence

__all__ = ["render", "summary_table", "fmt"]

_DET_ROWS = (("lidar", "LiDAR (TANet-ped)", "all frames"), ("lidar_camera_frames", "LiDAR (TANet-ped)", "camera frames"),
             ("rgbd", "RGB-D (YOLO + conversion)", "camera frames"),
             ("fused", "Fused", "camera frames"), ("fused_all_frames", "Fused", "all frames"),
             ("tracks", "Tracked boxes", "all frames"))


def fmt(v: Any, nd: int = 4) -> str:
    """A number for a table (``–`` for None / missing)."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _cell(det: Optional[Mapping[str, Any]], key: str) -> Dict[str, Any]:
    if not det or key not in det.get("results", {}):
        return {}
    return det["results"][key]


def _detection_section(m: Mapping[str, Any]) -> str:
    det, thesis = m.get("detection") or {}, m["thesis"]["lidar_pr"]
    out = []
    for roi in (10, 5):
        rows = []
        for key, name, frames in _DET_ROWS:
            if det.get(key) is None:
                continue
            r = [name, frames]
            for t in ("0.50", "0.25"):
                c = _cell(det[key], f"iou{t}/roi{roi}")
                th = thesis.get(f"iou{t}/roi{roi}") if key == "lidar" else None
                r += [c.get("precision"), c.get("recall"), th["precision"] if th else None,
                      th["recall"] if th else None]
            r.append(_cell(det[key], f"iou0.25/roi{roi}").get("num_gt"))
            rows.append(r)
        out.append(f"**RoI ±{roi} m** (|x|, |y| ≤ {roi} m, LiDAR frame)\n\n" + _table(
            ["detector", "frames", "P @0.50", "R @0.50", "thesis P @0.50", "thesis R @0.50", "P @0.25", "R @0.25",
             "thesis P @0.25", "thesis R @0.25", "GT"], rows))
    rows = []
    for key, name, frames in _DET_ROWS[:3]:
        if det.get(key) is None:
            continue
        for t in ("0.50", "0.25"):
            c = _cell(det[key], f"iou{t}/roi10")
            for b, v in (c.get("by_range") or {}).items():
                rows.append([name, t, f"{b} m", v.get("precision"), v.get("recall"), v.get("tp"), v.get("fp"),
                             v.get("fn")])
    if rows:
        out.append("**By range** (RoI ±10 m; BEV distance of the box centre)\n\n" + _table(
            ["detector", "IoU", "range", "precision", "recall", "TP", "FP", "FN"], rows))
    return "\n\n".join(out)


def _ap_section(m: Mapping[str, Any]) -> str:
    ap = m.get("ap_lidar")
    out = []
    if ap:
        rows = [[f"{t}", f"±{r} m", ap.get(f"ap3d@{t}/roi{r}"), ap.get(f"apbev@{t}/roi{r}"), ap.get(f"num_gt/roi{r}")]
                for t in ("0.25", "0.50") for r in (10, 5)]
        out.append("**LiDAR detector, AP|R40** (all detections down to `eval.ap_score_floor`)\n\n"
                   + _table(["3D IoU", "RoI", "AP3D", "APBEV", "GT"], rows))
    coco = m.get("coco_2d")
    if coco:
        out.append(f"**2D person detector, COCO AP** ({coco.get('images')} camera images, {coco.get('gt_boxes')} "
                   f"boxes, {coco.get('detections')} detections)\n\n" + _table(
                       ["AP", "AP50", "AP75", "AP small", "AP medium", "AP large", "AR100"],
                       [[coco.get("AP"), coco.get("AP50"), coco.get("AP75"), coco.get("AP_small"),
                         coco.get("AP_medium"), coco.get("AP_large"), coco.get("AR100")]]))
    return "\n\n".join(out) or "_no AP: no labelled frame or no detector_"


def _tracking_section(m: Mapping[str, Any]) -> str:
    t = m.get("tracking")
    if not t:
        return "_no tracking metrics (no labelled frame)_"
    op, h = t["operating_point"], t["hota"]
    rows = [[t.get("sAMOTA"), t.get("AMOTA"), t.get("AMOTP"), op.get("mota"), op.get("motp"), op.get("precision"),
             op.get("recall"), op.get("ids"), op.get("frag"), op.get("mt"), op.get("pt"), op.get("ml"), h.get("HOTA"),
             h.get("DetA"), h.get("AssA"), h.get("LocA")]]
    return ("3D IoU ≥ 0.25, every track (operating point), tracks moved back to the LiDAR frame\n\n" + _table(
        ["sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "P", "R", "IDS", "FRAG", "MT", "PT", "ML", "HOTA", "DetA", "AssA",
         "LocA"], rows))


def _latency_section(m: Mapping[str, Any]) -> str:
    lat, th = m.get("latency_ms") or {}, m["thesis"]["latency_ms"]
    names = {"det3d": "3D detector (TANet-ped)", "det2d": "2D detector (YOLO, all cameras of the frame)",
             "conversion": "2D → 3D conversion", "fusion": "fusion", "tracking": "tracking",
             "fusion_tracking": "fusion + tracking", "total": "whole step"}
    rows = [[names.get(k, k), f"{v['mean']:.2f} ± {v['std']:.2f}", f"{v['p50']:.2f}", f"{v['p95']:.2f}", v["n"],
             fmt(th.get(k), 2)] for k, v in lat.items()]
    return (f"ms per frame on this machine (CPU, onnxruntime); thesis: {m['thesis']['latency_device']}, 2D detector "
            "batch 5\n\n" + _table(["module", "mean ± std", "p50", "p95", "n", "thesis"], rows))


def _ablation_section(m: Mapping[str, Any]) -> str:
    ab = m.get("ablation")
    if not ab:
        return "_ablation off (`eval.ablation=false`) or nothing labelled_"
    frames = ab[0].get("frames", "camera")
    rows = []
    for e in ab:
        t = e.get("tracking") or {}
        rows.append([e["row"], e["iou0.50/roi10"]["precision"], e["iou0.50/roi10"]["recall"],
                     e["iou0.25/roi10"]["precision"], e["iou0.25/roi10"]["recall"],
                     e["tracks/iou0.25/roi10"]["precision"], e["tracks/iou0.25/roi10"]["recall"], t.get("sAMOTA"),
                     t.get("MOTA"), t.get("IDS"), t.get("HOTA")])
    return (f"Fusion + tracking re-run on the cached detector outputs. Detection P/R of the fused boxes on the "
            f"{frames} frames, RoI ±10 m; tracking on every frame.\n\n" + _table(
                ["row", "P @0.50", "R @0.50", "P @0.25", "R @0.25", "tracks P @0.25", "tracks R @0.25", "sAMOTA",
                 "MOTA", "IDS", "HOTA"], rows))


def _input_section(m: Mapping[str, Any]) -> str:
    i = m["input"]
    lines = [f"- sequences: {', '.join(i['sequences'])} ({i['frames']} frames, {i['camera_frames']} with camera "
             f"input; {i['gt_boxes']} ground-truth boxes, {i['gt_ignore_boxes']} ignore boxes)"]
    if i.get("skipped_sequences"):
        lines.append("- **skipped sequences**: " + "; ".join(f"{s['sequence']}: {s['error']}"
                                                            for s in i["skipped_sequences"]))
    if i.get("unlabelled_sequences"):
        lines.append("- **unlabelled (not scored)**: " + ", ".join(i["unlabelled_sequences"]))
    if i.get("failed_frames"):
        lines.append("- **frames that failed to load (skipped)**: " + "; ".join(
            f"{k}: {len(v)} ({', '.join(v[:5])})" for k, v in i["failed_frames"].items()))
    if i.get("pipeline_skips"):
        lines.append("- pipeline skips (`Pipeline.skips`; frames without camera input are LiDAR-only, not "
                     "skips): " + ", ".join(f"{k} {v}" for k, v in sorted(i["pipeline_skips"].items())))
    lidar = ((m.get("detection") or {}).get("lidar") or {})
    for k in ("skipped_pred_frames", "frames_without_predictions", "missing_gt_frames"):
        if lidar.get(k):
            lines.append(f"- LiDAR detection bookkeeping: {k} = {lidar[k]}")
    meta = m["meta"]
    lines.append(f"- export `{meta['export_dir']}` (LiDAR {meta['branches']['lidar']}, camera "
                 f"{meta['branches']['camera']}), runtime thresholds LiDAR {meta['lidar_score_threshold']} / camera "
                 f"{meta['camera_score_threshold']}, `eval.ap_score_floor` {meta['ap_score_floor']}, "
                 f"`eval.camera_gap_lidar_only` {meta['camera_gap_lidar_only']}, `eval.max_frames` "
                 f"{meta['max_frames']}")
    return "\n".join(lines)


def render(m: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """The whole ``report.md``."""
    parts = [f"# Evaluation: split `{m['meta']['split']}`", f"_{m['meta']['created']}_", "## Input",
             _input_section(m), "## 3D detection: precision / recall", _detection_section(m),
             "## Average precision", _ap_section(m), "## Tracking", _tracking_section(m), "## Latency",
             _latency_section(m), "## Ablation", _ablation_section(m)]
    if figures:
        parts.append("## Figures")
        titles = {"pr_curves": "LiDAR precision-recall (stars: thesis)", "bev": "Bird's-eye view: LiDAR (red), "
                  "RGB-D (green), ground truth (black dashed)", "trajectories": "Trajectories (world frame), colour "
                  "= track id, velocity arrows", "latency": "Latency per module"}
        parts += [f"![{titles.get(k, k)}]({v})\n\n_{titles.get(k, k)}_" for k, v in figures.items()]
    return "\n\n".join(parts) + "\n"


def summary_table(m: Mapping[str, Any]) -> str:
    """A short fixed-width summary (logged at the end of ``eval.py``)."""
    det = m.get("detection") or {}
    w = 44
    lines: List[str] = [f"{'row (frames scored)':<{w}} {'P@0.50':>7} {'R@0.50':>7} {'P@0.25':>7} {'R@0.25':>7}   (RoI 10 m)"]
    th = m["thesis"]["lidar_pr"]
    lines.append(f"{'thesis LiDAR (their real test set)':<{w}} {th['iou0.50/roi10']['precision']:7.4f} {th['iou0.50/roi10']['recall']:7.4f} "
                 f"{th['iou0.25/roi10']['precision']:7.4f} {th['iou0.25/roi10']['recall']:7.4f}")
    for key, name, frames in _DET_ROWS:
        if det.get(key) is None:
            continue
        a, b = _cell(det[key], "iou0.50/roi10"), _cell(det[key], "iou0.25/roi10")
        lines.append(f"{f'{name} ({frames})':<{w}} {fmt(a.get('precision')):>7} {fmt(a.get('recall')):>7} "
                     f"{fmt(b.get('precision')):>7} {fmt(b.get('recall')):>7}")
    t = m.get("tracking")
    if t:
        lines.append(f"tracking: sAMOTA {fmt(t.get('sAMOTA'))}  MOTA {fmt(t['operating_point'].get('mota'))}  "
                     f"IDS {t['operating_point'].get('ids')}  HOTA {fmt(t['hota'].get('HOTA'))}")
    lat = m.get("latency_ms") or {}
    if lat:
        lines.append("latency ms: " + "  ".join(f"{k} {v['mean']:.1f}" for k, v in lat.items()))
    return "\n".join(lines)
