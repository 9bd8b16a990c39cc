"""Real time on this CPU: a simulated test sequence replayed through ``runtime.Pipeline`` at the sensors' pace;
prints ONE JSON line (and writes the table as Markdown with ``--markdown``).

Run from the repository root (after ``export.py export.quantize=int8`` on the CPU-preset checkpoints)::

    .venv/bin/python bench/bench_realtime.py --export-dir outputs/export [--seconds 60] [--markdown table.md]

**The sequence**: the first sequence of the simulator's ``test`` split (its scene, crowd and robot path), simulated
again with the five cameras rendered every ``--camera-stride`` sweeps (default 2: cameras at 5 Hz beside the
10 Hz LiDAR; the stored test split renders them once a second), 60 s (or ``--seconds`` if longer) of sweeps of
which the first ``--seconds`` x 10 are replayed, cached on disk under
``<data_root>/sim/<hash>/bench_realtime/`` and held in memory for the replay (nothing is read from disk while
timed).

**Rows** (each a fresh ``Pipeline.from_export`` with these overrides of the export's ``runtime.json``):

* ``fp32_sync``: today's default: FP32 models, cameras in the step (the two detectors on the 2-thread pool),
  onnxruntime choosing its threads (``intra_op_threads: 0``);
* ``fp32_async``, ``int8_async``: the camera branch on its own worker (``camera_mode: async``), one onnxruntime
  thread per session (LiDAR in the stepping thread, cameras on the worker: one core each);
* ``int8_async_rr``: as ``int8_async`` with ``camera_policy: round_robin``, ``--cameras-per-sweep`` cameras;
* ``int8_async_age3``: as ``int8_async`` with ``camera_max_age: 0.3`` (three sweeps): a five-camera cycle that
  takes longer than a sweep is fused instead of being too old (its boxes moved to the sweep with the pose);
* ``mixed_async``: TANet-ped FP32 + YOLO INT8, async; ``mixed_async_cam2``: the same with the camera model on two
  threads that do not spin (it can use the LiDAR core while the LiDAR waits for its next sweep).

**Paced run** (:func:`runtime.realtime.paced_replay`): sweep ``i`` arrives at its timestamp on the wall clock; the
newest arrived sweep is processed, the ones that arrived meanwhile are dropped. Reported: output rate, dropped
and late (> 100 ms) sweeps, latency p50 / p95 / p99 (arrival -> tracks out), CPU (cores), the camera branch's
counters, and the **real-time recall**: recall@0.25 (3D IoU, +-10 m RoI, non-ignored pedestrians) over *every*
sweep of the sequence, each scored with what the robot had at that moment (the tracks of the newest processed
sweep, moved into the sweep's LiDAR frame; fused boxes of a dropped sweep count as none). ``fused`` uses the
fused detections, ``tracked`` the tracks. **Unpaced reference**: ``fp32_sync`` once more with every sweep
processed (no clock): the accuracy a pipeline without time limits gets.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from evaluation.ablation import tracks_to_lidar  # noqa: E402
from evaluation.prec_recall import evaluate_precision_recall  # noqa: E402
from runtime.pipeline import Frame, Pipeline  # noqa: E402
from runtime.realtime import PacedRun, paced_replay  # noqa: E402

log = logging.getLogger("bench_realtime")

KEY = "iou0.25/roi10"


def bench_sequence(seconds: float, camera_stride: int) -> Any:
    """The robot-format folder of the benchmark sequence (simulated on first use, then cached)."""
    from datasets.sim.config import SimConfig, SplitConfig
    from datasets.sim.generate import generate_split, is_split_complete, sequence_specs, split_root

    cfg = SimConfig()
    test = cfg.generation.splits["test"]
    splits = {"bench_realtime": SplitConfig(sequences=1, frames=int(round(seconds * 10)), camera_stride=camera_stride,
                                           seed_base=test.seed_base)}  # the test split's first scene seed
    cfg.generation = dataclasses.replace(cfg.generation, splits=splits)
    if not is_split_complete(cfg, "bench_realtime"):
        log.info("simulating the benchmark sequence (%d sweeps, cameras every %d): minutes, once",
                 splits["bench_realtime"].frames, camera_stride)
        generate_split(cfg, "bench_realtime")
    return split_root(cfg, "bench_realtime") / sequence_specs(cfg, "bench_realtime")[0].name


def load_frames(seq_dir: Path, n: int) -> tuple[list[Frame], list[tuple[np.ndarray, np.ndarray]], Any]:
    """The first ``n`` sweeps as :class:`Frame` s in memory, their ground truth ``(boxes, ignore)`` (LiDAR frame)
    and the rig."""
    from datasets.robot_format import RobotSequence
    from evaluation.run_eval import ground_truth_3d

    seq = RobotSequence(seq_dir)
    frames, gts = [], []
    for i in tqdm(range(min(n, len(seq))), desc="loading", unit="frame"):
        s = seq[i]
        frames.append(Frame.from_sample(s))
        b, ign, _ = ground_truth_3d(s)
        gts.append((b, ign))
    return frames, gts, seq.rig


ROWS: dict[str, dict[str, Any]] = {
    "fp32_sync": {"variant": "fp32", "overrides": {"pipeline": {"camera_mode": "sync"},
                                                   "onnx": {"intra_op_threads": 0}}},
    "fp32_async": {"variant": "fp32", "overrides": {"pipeline": {"camera_mode": "async"},
                                                    "onnx": {"intra_op_threads": 1}}},
    "int8_async": {"variant": "int8", "overrides": {"pipeline": {"camera_mode": "async"},
                                                    "onnx": {"intra_op_threads": 1}}},
    "int8_async_rr": {"variant": "int8", "overrides": {"pipeline": {"camera_mode": "async",
                                                                    "camera_policy": "round_robin"},
                                                       "onnx": {"intra_op_threads": 1}}},
    # extra rows: TANet FP32 (its INT8 graph is not faster on this CPU) + YOLO INT8; and the camera model on two
    # non-spinning threads, so it can use the LiDAR core while the LiDAR waits for the next sweep
    "mixed_async": {"variant": None, "overrides": {"pipeline": {"camera_mode": "async"},
                                                   "onnx": {"intra_op_threads": 1, "variant_lidar": "fp32",
                                                            "variant_camera": "int8"}}},
    # INT8 asynchronous with camera results accepted up to three sweeps old (moved to the sweep by the pose):
    # with all five cameras a cycle takes longer than one sweep, so the default age limit fuses none of them
    "int8_async_age3": {"variant": "int8", "overrides": {"pipeline": {"camera_mode": "async", "camera_max_age": 0.3},
                                                         "onnx": {"intra_op_threads": 1}}},
    "mixed_async_cam2": {"variant": None, "overrides": {"pipeline": {"camera_mode": "async"},
                                                        "onnx": {"intra_op_threads": 1, "camera_intra_op_threads": 2,
                                                                 "allow_spinning": False, "variant_lidar": "fp32",
                                                                 "variant_camera": "int8"}}},
}


def realtime_recall(run: PacedRun, frames: list[Frame], gts: list[tuple[np.ndarray, np.ndarray]]
                    ) -> dict[str, float]:
    """Recall@0.25 (+-10 m) over every sweep with what the robot had then (see the module docstring)."""
    by_index = {o.index: o for o in run.outputs}
    fused, tracked, current = {}, {}, None
    for i, f in enumerate(frames):
        out = by_index.get(i)
        if out is not None:
            current = out
            fused[i] = (out.fused_boxes, out.fused_scores)
        if current is not None:
            _, boxes, conf = tracks_to_lidar(current.tracks, f.pose if f.pose is not None else np.eye(4))
            tracked[i] = (boxes, conf)
    gt = {i: g for i, g in enumerate(gts)}
    res = {}
    for name, pred in (("fused", fused), ("tracked", tracked)):
        rep = evaluate_precision_recall(gt, pred, iou_thresholds=(0.25,), rois=(10.0,), name=name).to_dict()
        res[f"{name}_recall"] = rep["results"][KEY]["recall"]
        res[f"{name}_precision"] = rep["results"][KEY]["precision"]
    return res


def run_row(name: str, export_dir: Path, rig: Any, frames: list[Frame], gts: list, cameras_per_sweep: int,
            warmup: int) -> dict[str, Any]:
    spec = ROWS[name]
    over = json.loads(json.dumps(spec["overrides"]))
    over.setdefault("pipeline", {})["cameras_per_sweep"] = cameras_per_sweep
    pipe = Pipeline.from_export(export_dir, rig=rig, variant=spec["variant"], overrides=over)
    with pipe:
        for f in frames[:warmup]:  # sessions warm, then a clean start
            pipe.step(f)
        if pipe._worker is not None:
            pipe._worker.wait_idle(10.0)
        pipe.reset()
        run = paced_replay(pipe, frames)
        row = {"row": name, **run.summary(), **realtime_recall(run, frames, gts), "camera": pipe.camera_stats(),
               "latency_by_module_ms": {m: round(v["p50"], 2) for m, v in pipe.latency().items()}}
    log.info("%s: %.2f Hz, dropped %d, late %d, p95 %.0f ms, tracked recall %.3f", name, row["output_hz"],
             row["dropped"], row["late"], row["latency_ms"]["p95"], row["tracked_recall"])
    return row


def unpaced_reference(export_dir: Path, rig: Any, frames: list[Frame], gts: list) -> dict[str, Any]:
    """``fp32_sync`` with every sweep processed, no clock."""
    pipe = Pipeline.from_export(export_dir, rig=rig, variant="fp32", overrides=ROWS["fp32_sync"]["overrides"])
    outputs = []
    with pipe:
        t0 = time.perf_counter()
        for i, f in enumerate(tqdm(frames, desc="unpaced fp32_sync", unit="sweep")):
            tr = pipe.step(f)
            outputs.append((i, tr, pipe.last.fusion.boxes, pipe.last.fusion.scores))
        wall = time.perf_counter() - t0
    from runtime.realtime import PacedOutput

    run = PacedRun(len(frames), 0.1, wall, 0.0, [PacedOutput(i, 0.0, 0.0, tr, b, s) for i, tr, b, s in outputs])
    return {"row": "fp32_sync_unpaced", "frames": len(frames), "processed": len(frames),
            "mean_ms_per_sweep": wall / len(frames) * 1e3, **realtime_recall(run, frames, gts)}


def markdown(rows: list[dict[str, Any]]) -> str:
    head = ("| row | output Hz | dropped | late | latency p50 / p95 / p99 ms | CPU cores | camera fused / late / "
            "dropped | fused recall | tracked recall |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if "output_hz" not in r:
            lines.append(f"| {r['row']} | (every sweep, {r['mean_ms_per_sweep']:.0f} ms each) | – | – | – | – | "
                         f"– | {r['fused_recall']:.3f} | {r['tracked_recall']:.3f} |")
            continue
        c, lat = r["camera"], r["latency_ms"]
        cam = f"{c.get('fused', 0)} / {c.get('late', 0)} / {c.get('dropped', 0)}" if c["mode"] == "async" else "sync"
        lines.append(f"| {r['row']} | {r['output_hz']:.2f} | {r['dropped']} / {r['frames']} | {r['late']} | "
                     f"{lat['p50']:.0f} / {lat['p95']:.0f} / {lat['p99']:.0f} | {r['cpu_cores']:.2f} | {cam} | "
                     f"{r['fused_recall']:.3f} | {r['tracked_recall']:.3f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--export-dir", type=Path, default=ROOT / "outputs" / "export")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--camera-stride", type=int, default=2)
    ap.add_argument("--cameras-per-sweep", type=int, default=2)
    ap.add_argument("--rows", default=",".join(ROWS))
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--no-unpaced", action="store_true", help="skip the unpaced fp32_sync reference")
    ap.add_argument("--markdown", type=Path, help="also write the table here")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("runtime.pipeline").setLevel(logging.ERROR)  # per-camera skip warnings of sweeps w/o images
    frames, gts, rig = load_frames(bench_sequence(max(args.seconds, 60.0), args.camera_stride),
                                   int(round(args.seconds * 10)))
    rows = [run_row(r, args.export_dir, rig, frames, gts, args.cameras_per_sweep, args.warmup)
            for r in args.rows.split(",")]
    if not args.no_unpaced:
        rows.append(unpaced_reference(args.export_dir, rig, frames, gts))
    if args.markdown:
        args.markdown.write_text(markdown(rows))
    print(json.dumps({"rows": rows, "seconds": args.seconds, "camera_stride": args.camera_stride,
                      "cameras_per_sweep": args.cameras_per_sweep, "export_dir": str(args.export_dir),
                      "python": platform.python_version(), "machine": platform.machine()}, default=float))


if __name__ == "__main__":
    main()
