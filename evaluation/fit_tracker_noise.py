"""Fit the tracker's Kalman noise (P0, Q, R) from labelled tracks and matched detections (Chiu et al. 2020).

For the constant-velocity model of :mod:`runtime.kalman` (state ``x, y, z, yaw, l, w, h, vx, vy, vz``,
measurement ``x, y, z, yaw, l, w, h``), in its per-frame units (velocities in m per frame):

* **Q**, the process noise: second moment of ``s[t+1] - F s[t]`` over the ground-truth states of every track,
  where a state's velocity is the forward difference ``p[t+1] - p[t]`` of the box centres of consecutive frames
  (so the positions follow the model exactly and the velocities carry the noise; the yaw difference is wrapped).
* **R**, the measurement noise: second moment (bias included) of ``detection - ground truth`` over detections
  matched one-to-one to ground-truth boxes of the same frame (Hungarian on BEV centre distance <= ``max_dist``);
  the yaw error is taken modulo pi, as the tracker's orientation correction does.
* **P0**, the error of a track started from one detection with zero velocity: ``R`` for the measured
  components, and the second moment of the ground-truth velocities for the velocity ones.

CLI, on KITTI tracking (``label_02/``, ``calib/``, a detections folder of AB3DMOT's 15-field files) or on labelled
robot-format sequences (a simulator split, your own labelled recordings) with an export's pipeline as detector::

    python -m evaluation.fit_tracker_noise --kitti-root ../shared/data/kitti_tracking_dev \\
        [--dets DIR] [--sequences 0001 0010] [--diagonal] [--out configs/runtime/tracker/fitted_noise.yaml]
    python -m evaluation.fit_tracker_noise --robot-dir data_cache/sim/<hash>/val --export-dir outputs/export

It writes ``noise_p0 / noise_q / noise_r`` as a ``runtime.tracker`` config (full matrices, row-major, or the
diagonals with ``--diagonal``) that a tracker preset can include, and logs the diagonals' square roots.
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from runtime.kalman import STATE_3D, KalmanNoise, wrap_angle

__all__ = ["NoiseSamples", "measurement", "track_states", "fit_noise", "match_detections", "samples_from_kitti",
           "samples_from_eval_results", "samples_from_robot_dir",
           "noise_config_yaml", "main"]

log = logging.getLogger(__name__)

_MEAS = np.array([0, 1, 2, 6, 3, 4, 5])  # box (x, y, z, l, w, h, yaw) -> measurement (x, y, z, yaw, l, w, h)
_YAW = 3


def measurement(boxes: np.ndarray) -> np.ndarray:
    """Boxes ``(N, 7)`` (project convention) -> Kalman measurements ``(N, 7)`` ``(x, y, z, yaw, l, w, h)``."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 7)[:, _MEAS]


def track_states(frames: np.ndarray, boxes: np.ndarray) -> List[np.ndarray]:
    """States ``(K, 10)`` of one ground-truth track, one array per run of consecutive frames.

    ``frames (N,)`` ints, ``boxes (N, 7)``; the velocity of frame t is ``p[t+1] - p[t]`` (m per frame), so a run of
    K + 1 frames gives K states (the last frame has no forward difference).
    """
    order = np.argsort(frames, kind="stable")
    f, m = np.asarray(frames)[order], measurement(np.asarray(boxes)[order])
    breaks = np.flatnonzero(np.diff(f) != 1) + 1
    runs = []
    for fr, mr in zip(np.split(f, breaks), np.split(m, breaks)):
        if len(fr) < 2:
            continue
        s = np.zeros((len(fr) - 1, 10))
        s[:, :7] = mr[:-1]
        s[:, 7:] = mr[1:, :3] - mr[:-1, :3]
        runs.append(s)
    return runs


@dataclass
class NoiseSamples:
    """What the fit uses: ``transitions (K, 10)`` state residuals ``s[t+1] - F s[t]``, ``velocities (V, 3)``
    ground-truth velocities (m per frame), ``det_errors (P, 7)`` measurement errors of matched detections."""

    transitions: np.ndarray
    velocities: np.ndarray
    det_errors: np.ndarray

    @classmethod
    def build(cls, gt_runs: Iterable[np.ndarray], det_errors: np.ndarray) -> "NoiseSamples":
        """From state runs (:func:`track_states`) and measurement errors (:func:`match_detections`)."""
        trans, vel = [], []
        F = np.eye(10)
        F[[0, 1, 2], [7, 8, 9]] = 1.0
        for s in gt_runs:
            vel.append(s[:, 7:])
            if len(s) >= 2:
                w = s[1:] - s[:-1] @ F.T
                w[:, _YAW] = wrap_angle(w[:, _YAW])
                trans.append(w)
        return cls(np.concatenate(trans) if trans else np.zeros((0, 10)),
                   np.concatenate(vel) if vel else np.zeros((0, 3)), np.asarray(det_errors).reshape(-1, 7))


def match_detections(det_boxes: np.ndarray, gt_boxes: np.ndarray, max_dist: float = 1.0) -> np.ndarray:
    """Measurement errors ``(K, 7)`` of detections matched one-to-one to ground-truth boxes of one frame
    (Hungarian on BEV centre distance, pairs farther than ``max_dist`` m rejected); yaw error modulo pi."""
    if len(det_boxes) == 0 or len(gt_boxes) == 0:
        return np.zeros((0, 7))
    d = np.linalg.norm(det_boxes[:, None, :2] - gt_boxes[None, :, :2], axis=2)
    r, c = linear_sum_assignment(d)
    ok = d[r, c] <= max_dist
    e = measurement(det_boxes[r[ok]]) - measurement(gt_boxes[c[ok]])
    e[:, _YAW] = wrap_angle(2.0 * e[:, _YAW]) / 2.0
    return e


def _second_moment(x: np.ndarray, name: str) -> np.ndarray:
    if len(x) < 2:
        raise ValueError(f"fit_noise: {len(x)} {name} sample(s): need at least 2 (more labelled tracks or detections)")
    return x.T @ x / len(x)


def fit_noise(samples: NoiseSamples, diagonal: bool = False, floor: float = 1e-6) -> KalmanNoise:
    """P0, Q, R (per frame, :class:`KalmanNoise`) from ``samples``; ``diagonal`` keeps only the variances.
    Variances below ``floor`` are raised to it so every matrix stays positive definite."""
    q = _second_moment(samples.transitions, "transition")
    r = _second_moment(samples.det_errors, "matched-detection")
    p0 = np.zeros((10, 10))
    p0[:7, :7] = r
    p0[7:, 7:] = _second_moment(samples.velocities, "velocity")
    mats = []
    for m in (p0, q, r):
        m = np.diag(np.diag(m)) if diagonal else 0.5 * (m + m.T)
        m = m + np.diag(np.maximum(floor - np.diag(m), 0.0))
        mats.append(m)
    desc = (f"fitted: {len(samples.transitions)} transitions, {len(samples.velocities)} velocities, "
            f"{len(samples.det_errors)} matched detections")
    return KalmanNoise(mats[0], mats[1], mats[2], desc)


# ------------------------------------------------------------------------------------------------- KITTI
def samples_from_kitti(root: Path, dets: Path, sequences: Sequence[str], max_dist: float = 1.0) -> NoiseSamples:
    """Noise samples from KITTI tracking pedestrians: ground-truth tracks of ``label_02`` (boxes in the LiDAR
    frame) and the detections of ``dets/SSSS.txt`` matched to them frame by frame."""
    from datasets.kitti import KittiTrackingSequence, read_detections
    from evaluation.kitti_tracking import ground_truth_frames

    runs, errors = [], []
    for name in sequences:
        seq = KittiTrackingSequence(root, name)
        gt = ground_truth_frames(seq)
        by_id: Dict[int, Tuple[List[int], List[np.ndarray]]] = {}
        for f, ft in gt.items():
            for tid, box in zip(ft.ids.tolist(), ft.boxes):
                by_id.setdefault(tid, ([], []))[0].append(f)
                by_id[tid][1].append(box)
        for fr, bx in by_id.values():
            runs.extend(track_states(np.array(fr), np.array(bx)))
        path = dets / f"{name}.txt"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no detection file for sequence {name}")
        det = read_detections(path, seq.calib)
        for f, ft in gt.items():
            d = det.get(f)
            if d is None or len(ft.boxes) == 0:
                continue
            keep = np.asarray(d.classes == "Pedestrian", bool)
            errors.append(match_detections(d.boxes3d.boxes[keep], ft.boxes, max_dist))
    return NoiseSamples.build(runs, np.concatenate(errors) if errors else np.zeros((0, 7)))


# ------------------------------------------------------------------------------------ robot / simulator
def samples_from_eval_results(results: Sequence[Any], max_dist: float = 1.0) -> NoiseSamples:
    """Noise samples from evaluated robot-format sequences (:func:`evaluation.run_eval.run_sequences`): the
    labelled tracks (positive ids, not ignored) and the fused detections the tracker saw, both in the world frame
    (the tracker's frame; ``pose`` = ``T_world_from_lidar``)."""
    from runtime.boxes import transform_boxes

    runs, errors = [], []
    for seq in results:
        by_id: Dict[int, Tuple[List[int], List[np.ndarray]]] = {}
        for k, fr in enumerate(seq.frames):
            keep = (fr.gt_ids >= 0) & ~fr.gt_ignore
            gt = transform_boxes(fr.pose, fr.gt_boxes[keep]) if keep.any() else np.zeros((0, 7))
            for tid, box in zip(fr.gt_ids[keep].tolist(), gt):
                by_id.setdefault(tid, ([], []))[0].append(k)
                by_id[tid][1].append(box)
            det = fr.fused[0]
            if len(det) and len(gt):
                errors.append(match_detections(transform_boxes(fr.pose, det), gt, max_dist))
        for fr_idx, bx in by_id.values():
            runs.extend(track_states(np.array(fr_idx), np.array(bx)))
    return NoiseSamples.build(runs, np.concatenate(errors) if errors else np.zeros((0, 7)))


def samples_from_robot_dir(robot_dir: Path, export_dir: Path, max_dist: float = 1.0) -> NoiseSamples:
    """Run an export's pipeline over the labelled robot-format sequences of ``robot_dir`` (one sequence or a folder
    of them, e.g. a simulator split) and collect :func:`samples_from_eval_results`."""
    from evaluation.run_eval import _sequence_dirs, load_pipeline_parts, run_sequences
    from datasets.robot_format import RobotSequence

    cfg, det3d, det2d = load_pipeline_parts(export_dir)
    seqs = [RobotSequence(d) for d in _sequence_dirs(robot_dir)]
    if not seqs:
        raise FileNotFoundError(f"{robot_dir}: no robot-format sequence")
    return samples_from_eval_results(run_sequences(seqs, cfg, det3d, det2d), max_dist)


def noise_config_yaml(noise: KalmanNoise, diagonal: bool, source: str) -> str:
    """``noise_p0 / noise_q / noise_r`` as a ``runtime.tracker`` YAML snippet (Hydra package ``runtime.tracker``)."""
    def fmt(m: np.ndarray) -> str:
        vals = np.diag(m) if diagonal else m.reshape(-1)
        return "[" + ", ".join(f"{v:.6g}" for v in vals) + "]"

    lines = ["# @package runtime.tracker",
             f"# Kalman noise fitted by evaluation.fit_tracker_noise from {source}",
             f"# ({noise.description}); per frame, state {', '.join(STATE_3D)}, velocities in m per frame.",
             f"# {'diagonals' if diagonal else 'full matrices, row-major'}.",
             f"noise_p0: {fmt(noise.p0)}", f"noise_q: {fmt(noise.q)}", f"noise_r: {fmt(noise.r)}"]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--kitti-root", type=Path, help="KITTI tracking: folder with label_02/ and calib/")
    src.add_argument("--robot-dir", type=Path,
                     help="labelled robot-format sequence(s), e.g. a simulator split data_cache/sim/<hash>/train: "
                          "the export's pipeline is run over them for the detections")
    ap.add_argument("--export-dir", type=Path, default=Path("outputs/export"), help="with --robot-dir")
    ap.add_argument("--dets", type=Path, default=None,
                    help="folder of SSSS.txt detection files (default: <root>/detections/pointrcnn_Pedestrian)")
    ap.add_argument("--sequences", nargs="+", default=None, help="default: every label_02 file")
    ap.add_argument("--max-dist", type=float, default=1.0, help="BEV centre distance (m) of a detection match")
    ap.add_argument("--diagonal", action="store_true", help="write only the variances")
    ap.add_argument("--out", type=Path, default=Path("outputs/tracker_noise.yaml"), help="YAML tracker config")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.robot_dir is not None:
        if not args.robot_dir.is_dir():
            ap.error(f"--robot-dir {args.robot_dir}: no such folder")
        if not (args.export_dir / "runtime.json").is_file():
            ap.error(f"--export-dir {args.export_dir}: no runtime.json (run export.py first)")
        samples = samples_from_robot_dir(args.robot_dir, args.export_dir, args.max_dist)
        source = f"{args.robot_dir} (detections of {args.export_dir})"
    else:
        root = args.kitti_root
        if not (root / "label_02").is_dir():
            ap.error(f"--kitti-root {root}: no label_02/ folder")
        dets = args.dets or root / "detections" / "pointrcnn_Pedestrian"
        if not dets.is_dir():
            ap.error(f"--dets {dets}: not a folder")
        seqs = args.sequences or sorted(p.stem for p in (root / "label_02").glob("*.txt"))
        samples = samples_from_kitti(root, dets, seqs, args.max_dist)
        source = f"{root} sequences {' '.join(seqs)}"
    noise = fit_noise(samples, diagonal=args.diagonal)
    for name, m in (("P0", noise.p0), ("Q", noise.q), ("R", noise.r)):
        log.info("sqrt diag %s: %s", name, np.array2string(np.sqrt(np.diag(m)), precision=3))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(noise_config_yaml(noise, args.diagonal, source))
    log.info("wrote %s (%s)", args.out, noise.description)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
