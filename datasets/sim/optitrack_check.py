"""End-to-end check of the OptiTrack auto-annotation tool against simulator ground truth.

The simulator writes, next to each sequence, an OptiTrack-style ``mocap.csv`` (robot body + one helmet per person,
with marker noise) and ``mocap_calib.json``. This module runs :func:`datasets.optitrack.annotate_scan` on the
sequence's own scans and compares each auto box with the simulator's box of the same person (3D IoU, exact,
:func:`runtime.iou.iou_3d`).

CLI::

    python -m datasets.sim.optitrack_check --split val [--min-points 30] [--max-frames 0]

prints one JSON line: the IoU distribution (quantiles, histogram) and the fraction of people with at least
``--min-points`` LiDAR points whose auto box reaches IoU >= 0.5.
"""
from __future__ import annotations

import argparse
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from runtime.iou import iou_3d

from datasets.optitrack import OptiTrackConfig, annotate_scan, read_mocap_csv
from datasets.robot_format import RobotSequence

from .config import SimConfig
from .generate import generate_split

__all__ = ["OptiTrackCheck", "check_sequence", "check_split", "main"]

log = logging.getLogger(__name__)


@dataclass
class OptiTrackCheck:
    """Per-person results: IoU of the auto box with the ground-truth box, the person's LiDAR point count."""

    ious: list[float] = field(default_factory=list)
    num_points: list[int] = field(default_factory=list)
    rejected_scans: int = 0  # robot pose not within the sync tolerance
    missing_helmets: int = 0  # labelled person without an auto box (helmet out of tolerance)

    def extend(self, other: "OptiTrackCheck") -> None:
        self.ious += other.ious
        self.num_points += other.num_points
        self.rejected_scans += other.rejected_scans
        self.missing_helmets += other.missing_helmets

    def summary(self, min_points: int = 30, iou_thresh: float = 0.5) -> dict:
        """Distribution of IoU for people with >= ``min_points`` points and the fraction >= ``iou_thresh``."""
        iou, n = np.asarray(self.ious), np.asarray(self.num_points)
        sel = iou[n >= min_points]
        hist, edges = np.histogram(sel, bins=np.linspace(0.0, 1.0, 11))
        q = np.quantile(sel, [0.05, 0.25, 0.5, 0.75, 0.95]).round(3).tolist() if len(sel) else []
        return {"people": int(len(sel)), "min_points": min_points,
                "fraction_iou_ge": float((sel >= iou_thresh).mean()) if len(sel) else float("nan"),
                "iou_thresh": iou_thresh, "mean_iou": float(sel.mean()) if len(sel) else float("nan"),
                "quantiles_5_25_50_75_95": q,
                "histogram": {f"{edges[i]:.1f}-{edges[i + 1]:.1f}": int(hist[i]) for i in range(len(hist))},
                "all_people": int(len(iou)), "rejected_scans": self.rejected_scans,
                "missing_helmets": self.missing_helmets}


def check_sequence(seq_dir: Path, max_frames: int = 0) -> OptiTrackCheck:
    """Auto-annotate every scan of one simulated sequence and compare with its labels (non-ignore people)."""
    mocap = read_mocap_csv(seq_dir / "mocap.csv")
    calib = json.loads((seq_dir / "mocap_calib.json").read_text())
    cfg = OptiTrackConfig(T_robot_from_lidar=calib["T_robot_from_lidar"], helmet_offset=calib["helmet_offset"],
                          lidar_height=calib["lidar_height"])
    helmets = [b for b in mocap.bodies if b.startswith(cfg.helmet_prefix)]
    seq = RobotSequence(seq_dir, load_images=False, load_depth=False)
    out = OptiTrackCheck()
    for i in range(len(seq) if max_frames <= 0 else min(max_frames, len(seq))):
        s = seq[i]
        res = annotate_scan(s.points, s.timestamp, mocap, cfg, helmets=helmets)
        if res is None:
            out.rejected_scans += 1
            continue
        auto, _ = res
        by_name = {helmets[k]: j for j, k in enumerate(auto.track_ids)}
        for j, tid in enumerate(s.boxes.track_ids):
            if s.boxes.ignore[j]:
                continue
            a = by_name.get(f"{cfg.helmet_prefix}_{int(tid):03d}")
            if a is None:
                out.missing_helmets += 1
                continue
            out.ious.append(float(iou_3d(auto.boxes[a:a + 1], s.boxes.boxes[j:j + 1])[0, 0]))
            out.num_points.append(int(s.boxes.num_points[j]))
    return out


def check_split(cfg: SimConfig, split: str, max_frames: int = 0, progress: bool = True) -> OptiTrackCheck:
    """:func:`check_sequence` over every sequence of a generated split (generated first when missing)."""
    root = generate_split(cfg, split)
    total = OptiTrackCheck()
    seqs = sorted(p for p in root.iterdir() if (p / "mocap.csv").exists())
    for seq_dir in tqdm(seqs, desc=f"optitrack {split}", disable=not progress):
        total.extend(check_sequence(seq_dir, max_frames))
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="val")
    ap.add_argument("--min-points", type=int, default=30)
    ap.add_argument("--max-frames", type=int, default=0, help="per sequence; 0 = all")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--box-style", default="tight", choices=("tight", "envelope"),
                    help="the simulated labels compared with (sim.labels.box_style); the OptiTrack labeller fits "
                         "one frame's points, which is the tight convention (default)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = SimConfig()
    cfg.labels.box_style = args.box_style
    if args.data_root:
        cfg.generation.data_root = args.data_root
    res = check_split(cfg, args.split, args.max_frames)
    print(json.dumps(res.summary(args.min_points)))  # noqa: T201 -- the CLI's output
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
