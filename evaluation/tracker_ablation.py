"""Ablation of the tracker's options on KITTI tracking: the presets, and each option alone on top of ``ab3dmot``.

    python -m evaluation.tracker_ablation --kitti-root ../shared/data/kitti_tracking_dev [--out table.md]

Rows: the presets ``ab3dmot``, ``thesis`` and ``kitti_ped`` (``configs/runtime/tracker/``), then ``ab3dmot`` with
one option switched on: the Kalman noise of ``kitti_ped`` (fitted), Mahalanobis association (with AB3DMOT's
noise, and with the fitted noise), two-stage association, score-aware confirmation (with ``n_init`` 3), a
birth score, the lost-track pool, the centre-distance fallback (0.5 m) and birth suppression (0.3 m, the
robot preset's value). Columns: sAMOTA, AMOTA, MOTA, MOTP, IDS, FRAG, FP, FN at 3D IoU 0.25, 3D IoU
0.5 and 2D IoU 0.5 (:mod:`evaluation.kitti_tracking`). The option values are those of ``kitti_ped`` where it
has them, otherwise fixed here (logit-valued PointRCNN scores: 2.0 is about the 70th percentile).
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from evaluation.kitti_tracking import _presets, evaluate_kitti_tracking

__all__ = ["ablation_settings", "format_ablation", "main"]

log = logging.getLogger(__name__)

_NOISE = ("noise_p0", "noise_q", "noise_r")


def ablation_settings() -> Dict[str, Any]:
    """``{row name: per-class TrackerParams}`` of the ablation (see the module docstring)."""
    pre = _presets(["ab3dmot", "thesis", "kitti_ped"])
    ab, kp = pre["ab3dmot"]["*"], pre["kitti_ped"]["*"]
    noise = {n: getattr(kp, n) for n in _NOISE}
    lost = {n: getattr(kp, n) for n in ("lost_max_age_s", "lost_gate_m", "lost_gate_speed")}
    rows: Dict[str, Any] = dict(pre)
    rows.update({
        "ab3dmot + fitted noise": ab.replace(**noise),
        "ab3dmot + mahalanobis": ab.replace(metric="mahalanobis_3d", iou_threshold=11.0),
        "ab3dmot + mahalanobis + fitted noise": ab.replace(metric="mahalanobis_3d", iou_threshold=11.0, **noise),
        "ab3dmot + two-stage (2.0)": ab.replace(two_stage_score=2.0),
        "ab3dmot + n_init 3 + confirm_score 2.0": ab.replace(n_init=3, confirm_score=2.0),
        "ab3dmot + birth_score 0.0": ab.replace(birth_score=0.0),
        "ab3dmot + lost pool": ab.replace(**lost),
        "ab3dmot + centre fallback 0.5 m": ab.replace(fallback_dist_m=0.5),
        "ab3dmot + birth_min_dist 0.3 m": ab.replace(birth_min_dist_m=0.3),
    })
    return {k: (v if isinstance(v, Mapping) else {"*": v}) for k, v in rows.items()}


_COLS = (("sAMOTA", lambda r: r["sAMOTA"], True), ("AMOTA", lambda r: r["AMOTA"], True),
         ("MOTA", lambda r: r["best"]["mota"], True), ("MOTP", lambda r: r["best"]["motp"], True),
         ("IDS", lambda r: r["best"]["ids"], False), ("FRAG", lambda r: r["best"]["frag"], False),
         ("FP", lambda r: r["best"]["fp"], False), ("FN", lambda r: r["best"]["fn"], False))


def format_ablation(results: Mapping[str, Any], evals: Sequence[str] = ("3d@0.25", "3d@0.50", "2d@0.50")) -> str:
    """One Markdown table per evaluation (percent for the ratios)."""
    out: List[str] = []
    for ev in evals:
        out.append(f"\n**{ev}**\n")
        out.append("| setting | " + " | ".join(c for c, _, _ in _COLS) + " |")
        out.append("|---|" + "---|" * len(_COLS))
        for name, res in results.items():
            if name == "meta":
                continue
            r = res[ev]
            cells = []
            for _, fn, pct in _COLS:
                v = fn(r)
                cells.append("nan" if v is None else (f"{100 * v:.2f}" if pct else str(v)))
            out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out).lstrip("\n")


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kitti-root", required=True, type=Path, help="folder with label_02/ and calib/")
    ap.add_argument("--dets", type=Path, default=None, help="default: <root>/detections/pointrcnn_Pedestrian")
    ap.add_argument("--sequences", nargs="+", default=None, help="default: every label_02 file")
    ap.add_argument("--out", type=Path, default=None, help="also write the tables (Markdown) here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if not (args.kitti_root / "label_02").is_dir():
        ap.error(f"--kitti-root {args.kitti_root}: no label_02/ folder")
    dets = args.dets or args.kitti_root / "detections" / "pointrcnn_Pedestrian"
    if not dets.is_dir():
        ap.error(f"--dets {dets}: no such folder")
    seqs = args.sequences or sorted(p.stem for p in (args.kitti_root / "label_02").glob("*.txt"))
    text = format_ablation(evaluate_kitti_tracking(args.kitti_root, dets, seqs, ablation_settings()))
    sys.stdout.write(text + "\n")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
