"""Benchmark the AB3DMOT tracker (runtime.tracker) on one core; prints ONE JSON line.

Run from the repository root: ``.venv/bin/python bench/bench_tracker.py [--repeats 5] [--ref-repeats 2]``.

Workload: the PointRCNN pedestrian detections of the three kitti_tracking_dev sequences (0001, 0010, 0015;
1117 frames, 3424 detections, converted to the LiDAR frame before timing), every frame stepped, a new tracker
per sequence, for the thesis preset and AB3DMOT's pedestrian preset. The same runs of the independent reference
implementation (``tests/reference_ab3dmot.py``: per-track Kalman objects, per-pair Python geometry, like
AB3DMOT's released code) give the speed-up; the ids of every frame are checked to be identical.

The presets with options beyond AB3DMOT (``kitti_ped``, ``robot``, and ``all_options``: every option on) are
timed too; the reference cannot run them, so their ``speedup_vs_ref_ab3dmot`` is against the reference running
AB3DMOT's own setting on the same data (the stand-in for AB3DMOT's released code).

A second workload, ``crowd``, is a synthetic dense scene (``reference_ab3dmot.synthetic_crowd``: 40 pedestrians in
20 m x 20 m, 60 frames, noise, misses, clutter): KITTI's pedestrian frames hold 0-14 detections, a crowd around
the robot many more, and there the per-pair cost of the reference grows with detections x tracks.

Reported: frames per second, the best of ``--repeats`` runs, by CPU time of the process (``*_fps``; robust to
other processes time-slicing a shared machine) and by wall clock (``*_wall_fps``); the process is pinned to one
CPU and BLAS/OpenMP limited to one thread before numpy is imported. Speed-ups (``*_speedup_vs_ref*``) are the
median over ``--ref-repeats`` rounds of (reference CPU time / our best of the round), each round one reference
run and then ours, back to back (:func:`paired_runs`): the shared machine's speed drifts over minutes, and a ratio
of two bests taken minutes apart moved by +-30 %. AB3DMOT's paper reports 119-437 FPS for its pedestrian runs
(KITTI, its own hardware).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Callable  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "tests"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from runtime.tracker import Tracker, TrackerParams  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "kitti_tracking_dev"
SEQUENCES = ("0001", "0010", "0015")
PRESETS = {"thesis": TrackerParams.thesis, "ab3dmot_pedestrian": TrackerParams.ab3dmot_pedestrian}
AB3DMOT_REPORTED_FPS = (119, 437)

Frames = list[tuple[np.ndarray, np.ndarray]]


def pin_to_one_cpu() -> list[int]:
    """Restrict this process to one CPU (the first it may use); returns the affinity set afterwards."""
    if not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[0]})
    return sorted(os.sched_getaffinity(0))


def load_sequences(root: Path) -> dict[str, Frames]:
    """Per sequence, per frame ``(boxes (N, 7) LiDAR frame, scores (N,))``; frames without detections included."""
    from datasets.kitti import KittiTrackingSequence, read_detections

    out = {}
    for seq in SEQUENCES:
        sequence = KittiTrackingSequence(root, seq)
        dets = read_detections(root / "detections" / "pointrcnn_Pedestrian" / f"{seq}.txt", sequence.calib)
        n = max(len(sequence.frames), max(dets) + 1)
        empty = (np.zeros((0, 7)), np.zeros(0))
        out[seq] = [(dets[f].boxes3d.boxes, dets[f].scores) if f in dets else empty for f in range(n)]
    return out


def run_all(make: Callable[[], Any], step: str, data: dict[str, Frames]) -> tuple[float, float, list[list[int]]]:
    """Track every sequence with a fresh tracker; returns (CPU seconds, wall seconds, ids per frame)."""
    ids: list[list[int]] = []
    cpu = wall = 0.0
    for frames in data.values():
        tracker = make()
        fn = getattr(tracker, step)
        outs = []
        c0, w0 = time.process_time(), time.perf_counter()
        for k, (boxes, scores) in enumerate(frames):
            outs.append(fn(boxes, scores, 0.1 * k))
        cpu += time.process_time() - c0
        wall += time.perf_counter() - w0
        ids += [o["id"].tolist() if isinstance(o, np.ndarray) else [r["id"] for r in o] for o in outs]
    return cpu, wall, ids


def paired_runs(make_ours: Callable[[], Any], make_ref: Callable[[], Any], data: dict[str, Frames], rounds: int,
                inner: int) -> tuple[list, list, float]:
    """``rounds`` rounds, each the reference once and then ours ``inner`` times, back to back, so that both sides
    of a ratio share the machine's state (this shared VM's speed drifts by +-30 % over minutes). Returns (our
    runs, the reference's runs, the median over rounds of reference CPU time / our best CPU time of the round)."""
    ours, ref, ratios = [], [], []
    for _ in range(max(1, rounds)):
        r = run_all(make_ref, "update", data)
        o = [run_all(make_ours, "step", data) for _ in range(max(1, inner))]
        ref.append(r)
        ours += o
        ratios.append(r[0] / min(x[0] for x in o))
    return ours, ref, float(np.median(ratios))


def bench_workload(result: dict[str, Any], tag: str, data: dict[str, Frames], repeats: int, ref_repeats: int) -> None:
    """Time both trackers for every preset on ``data``; adds ``<tag><preset>_*`` keys to ``result``."""
    from reference_ab3dmot import RefAB3DMOT

    n_frames = sum(len(f) for f in data.values())
    inner = -(-max(1, repeats) // max(1, ref_repeats))  # our runs per round: about `repeats` in all
    for name, preset in PRESETS.items():
        params = preset()
        ours, ref, speedup = paired_runs(lambda: Tracker(params), lambda: RefAB3DMOT(params.to_dict()), data,
                                         ref_repeats, inner)
        cpu, wall = min(r[0] for r in ours), min(r[1] for r in ours)
        ref_cpu, ref_wall = min(r[0] for r in ref), min(r[1] for r in ref)
        key = f"{tag}{name}"
        result[f"{key}_fps"] = round(n_frames / cpu, 1)
        result[f"{key}_wall_fps"] = round(n_frames / wall, 1)
        result[f"{key}_ref_fps"] = round(n_frames / ref_cpu, 1)
        result[f"{key}_ref_wall_fps"] = round(n_frames / ref_wall, 1)
        result[f"{key}_speedup_vs_ref"] = round(speedup, 2)
        result[f"{key}_us_per_frame"] = round(1e6 * cpu / n_frames, 1)
        result[f"{key}_same_ids_as_ref"] = ours[0][2] == ref[0][2]
    ab3dmot = PRESETS["ab3dmot_pedestrian"]().to_dict()
    for name, per_class in option_presets().items():  # the reference cannot run these options: its AB3DMOT
        ours, _, speedup = paired_runs(lambda: Tracker(per_class), lambda: RefAB3DMOT(ab3dmot), data,  # stands in
                                       ref_repeats, inner)
        cpu = min(r[0] for r in ours)
        key = f"{tag}{name}"
        result[f"{key}_fps"] = round(n_frames / cpu, 1)
        result[f"{key}_us_per_frame"] = round(1e6 * cpu / n_frames, 1)
        result[f"{key}_speedup_vs_ref_ab3dmot"] = round(speedup, 2)


def option_presets() -> dict[str, Any]:
    """The presets with options beyond AB3DMOT (``kitti_ped``, ``robot``), and ``all_options``: ``ab3dmot``
    with every option on (``kitti_ped``'s noise and lost pool, Mahalanobis association, two-stage association,
    score-aware confirmation, a birth score, the centre-distance fallback and birth suppression)."""
    import configs
    from runtime.tracker import params_from_config

    out = {n: params_from_config(configs.tracker_preset(n)) for n in ("kitti_ped", "robot")}
    kp = out["kitti_ped"]["*"]
    out["all_options"] = {"*": kp.replace(metric="mahalanobis_3d", iou_threshold=11.0, two_stage_score=2.0,
                                          n_init=3, confirm_score=2.0, birth_score=0.0, fallback_dist_m=0.5,
                                          birth_min_dist_m=0.3)}
    return out


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark, print one JSON line and return it as a dict."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=6, help="runs of our tracker per preset (best is kept)")
    parser.add_argument("--ref-repeats", type=int, default=3,
                        help="runs of the reference per preset, each starting a round (speed-up: median of rounds)")
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args(argv)
    result: dict[str, Any] = {"bench": "tracker"}
    if not args.data.exists():
        result["error"] = f"data not found: {args.data}"
        print(json.dumps(result))
        raise SystemExit(1)
    from reference_ab3dmot import synthetic_crowd

    affinity = pin_to_one_cpu()
    data = load_sequences(args.data)
    result["frames"] = sum(len(f) for f in data.values())
    result["detections"] = int(sum(len(s) for f in data.values() for _, s in f))
    bench_workload(result, "", data, args.repeats, args.ref_repeats)
    crowd = {"crowd": synthetic_crowd(40, 60, seed=0, extent=10.0)}
    result["crowd_frames"] = len(crowd["crowd"])
    result["crowd_detections_per_frame"] = round(float(np.mean([len(s) for _, s in crowd["crowd"]])), 1)
    bench_workload(result, "crowd_", crowd, max(1, args.repeats // 2), 1)
    result["ab3dmot_reported_fps"] = list(AB3DMOT_REPORTED_FPS)
    result["repeats"], result["ref_repeats"] = args.repeats, args.ref_repeats
    result["cpu_affinity"] = affinity
    result["blas_threads"] = os.environ["OPENBLAS_NUM_THREADS"]
    result["numpy"] = np.__version__
    result["python"] = platform.python_version()
    result["load_avg_1min"] = round(os.getloadavg()[0], 2)  # other processes skew timings on a busy machine
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
