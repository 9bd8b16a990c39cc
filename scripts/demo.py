"""`make demo`: the main job end to end on the embedded default dataset (the sensor-rig simulator).

Stages (each one the command a user would type; outputs under ``--out``, default ``outputs/demo``):

1. simulate a short sequence of the default rig (OS1-64 + five D455) in memory and save a picture of one frame
   (``sim_frame.png``: bird's-eye view with 3D boxes and track ids, the five camera images with 2D boxes);
2. generate the demo's simulated dataset (``dataset=sim_demo``: the default rig and scenes, fewer and shorter
   sequences; cached under ``data_cache/sim/<hash>/`` with a manifest of file hashes);
3. ``python train.py detector=tanet_ped trainer=tanet_cpu dataset=sim_demo trainer.steps=<--tanet-steps>``: the
   fast CPU preset, shortened (evaluated once, at the end, on the demo's val split);
4. the same for the camera detector, ``detector=yolo_person_tiny trainer=yolo_cpu``, ``--yolo-steps`` steps at a
   ``--yolo-size`` px input (320: 0.6x the work of the preset's 416, and the exported model runs at 320);
5. ``python export.py`` (ONNX models with their metadata, parity-checked against PyTorch);
6. ``python eval.py split=test dataset=sim_demo`` through the torch-free ``runtime.Pipeline`` (metrics.json,
   report.md, figures), and prints its summary table.

These are detectors that find people, not smoke models (measured figures: README, "Main job"); the smoke
presets (``trainer=smoke``) stay for the tests. ``--quick`` trains the smoke presets instead (a plumbing check in
about a minute; expect recall near 0).

A JSON summary (``summary.json``) lists each stage with its wall time and result. Exit status 0 only when
every stage succeeded.
"""
from __future__ import annotations

import argparse
import json
import logging
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

log = logging.getLogger("demo")

#: The simulated dataset the full demo generates and trains on (configs/dataset/sim_demo.yaml).
DEMO_DATASET = "sim_demo"


def stage_simulate(out: Path, seed: int, frames: int) -> Dict[str, Any]:
    """Simulate ``frames`` LiDAR frames (cameras on the last one) of scene ``seed``; render the last frame."""
    from datasets.sim.config import SimConfig
    from datasets.sim.render import plot_sample
    from datasets.sim.simulator import SequenceSimulator

    sim = SequenceSimulator(SimConfig(), seed=seed, frames=frames, camera_stride=frames - 1)
    sample = None
    people = 0
    for fr in sim:
        sample = fr.sample
        people = max(people, len(sample.boxes))
    assert sample is not None and sample.cameras, "the last frame renders the cameras"
    png = plot_sample(sample, out / "sim_frame.png")
    n_2d = sum(len(c.boxes2d) for c in sample.cameras)
    return {"png": str(png), "points": int(len(sample.points)), "boxes3d": int(len(sample.boxes)),
            "boxes2d": int(n_2d), "max_people_in_a_frame": int(people)}


#: Lines of a stage's output echoed to the console: every ``_ECHO_EVERY``-th training step, evaluations,
#: the final metrics and errors (everything goes to the stage's log file).
_ECHO = re.compile(r"\] - step (\d+)/\d+|eval at step|final metrics|Error|Traceback")
_ECHO_EVERY = 200


def _run(cmd: List[str], log_file: Path) -> Dict[str, Any]:
    """Run ``cmd`` in the repository root; its output goes to ``log_file`` (progress lines also to the
    console, shortened); raise when it fails."""
    log.info("$ %s", " ".join(cmd))
    with open(log_file, "w") as fh, subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                                     text=True, bufsize=1) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            fh.write(line)
            m = _ECHO.search(line)
            if m and (m.group(1) is None or int(m.group(1)) % _ECHO_EVERY == 0):
                log.info("  %s", line.rstrip()[:160])
        rc = proc.wait()
    if rc != 0:
        tail = log_file.read_text().splitlines()[-20:]
        raise RuntimeError(f"{' '.join(cmd)} exited with {rc}; last lines of {log_file}:\n" + "\n".join(tail))
    return {"command": " ".join(cmd), "log": str(log_file)}


def _final_metrics(log_file: Path) -> Dict[str, Any]:
    """The ``final metrics (...): {json}`` line that train.py logs last."""
    for line in reversed(log_file.read_text().splitlines()):
        if "final metrics" in line and "{" in line:
            return json.loads(line[line.index("{"):])
    return {}


def stage_generate(dataset: str) -> Dict[str, Any]:
    """Generate (or reuse) every split of ``dataset=<dataset>``; their folders and manifest hashes."""
    import configs
    from datasets.sim.generate import generate, manifest_hash

    conf = configs.to_dataclass(configs.compose_config([f"dataset={dataset}"]))
    folders = generate(conf.dataset.simulator_config())
    return {split: {"folder": str(path), "manifest_hash": manifest_hash(path)} for split, path in folders.items()}


def stage_train(out: Path, detector: str, trainer: str, extra: List[str]) -> Dict[str, Any]:
    """``train.py detector=<detector> trainer=<trainer> <extra>`` with its outputs under ``out``."""
    log_file = out / f"train_{detector}.log"
    res = _run([sys.executable, "train.py", f"detector={detector}", f"trainer={trainer}", f"work_dir={out}", *extra],
               log_file)
    res["final_metrics"] = _final_metrics(log_file)
    ckpts = sorted((out / "train" / detector).glob("*/last.pt"))
    if not ckpts:
        raise RuntimeError(f"train.py detector={detector} wrote no checkpoint under {out / 'train' / detector}")
    res["checkpoint"] = str(ckpts[-1])
    return res


#: The final metric of the TANet run whose value the export deploys as ``runtime.lidar_score_threshold``.
F1_THRESHOLD = "f1_threshold@0.25/roi10"


def stage_export(out: Path, dataset: List[str], tanet: Dict[str, Any]) -> Dict[str, Any]:
    """``python export.py``; the LiDAR score thresholds (``runtime.lidar_score_threshold`` and the fusion's
    ``runtime.fusion.thresh_lidar``) are the TANet run's best-F1 cut-off on its val split
    (``f1_threshold@0.25/roi10``; a short run's scores sit lower than the default 0.5 assumes), when it has one."""
    thr = (tanet.get("final_metrics") or {}).get(F1_THRESHOLD)
    ok = isinstance(thr, (int, float)) and thr == thr
    # both LiDAR cut-offs: the runtime's and the fusion's rule (c) (thesis Algorithm 1), 0.5 each by default
    extra = [f"runtime.lidar_score_threshold={float(thr):.3f}", f"runtime.fusion.thresh_lidar={float(thr):.3f}"] if ok else []
    if extra:
        log.info("LiDAR score thresholds %s (the best F1@0.25 on the val split)", extra[0].split("=")[1])
    res = _run([sys.executable, "export.py", f"work_dir={out}", *dataset, *extra], out / "export.log")
    res["lidar_score_threshold"] = float(extra[0].split("=")[1]) if extra else None
    return res


def stage_eval(out: Path, dataset: List[str], frames: int) -> Dict[str, Any]:
    """``eval.py split=test`` on the exported models; echoes the report's summary to the log."""
    log_file = out / "eval.log"
    res = _run([sys.executable, "eval.py", "split=test", f"work_dir={out}", f"eval.max_frames={frames}", *dataset],
               log_file)
    metrics = out / "eval" / "test" / "metrics.json"
    if not metrics.exists():
        raise RuntimeError(f"eval.py wrote no {metrics}")
    res["metrics"] = str(metrics)
    res["report"] = str(metrics.with_name("report.md"))
    lines = log_file.read_text().splitlines()
    start = next((i for i, line in enumerate(lines) if "summary" in line.lower()), max(len(lines) - 25, 0))
    for line in lines[start:]:
        log.info("%s", line)
    return res


def main(argv: List[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "outputs" / "demo"))
    ap.add_argument("--seed", type=int, default=3_000_017, help="scene seed of the simulated sequence")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--eval-frames", type=int, default=0,
                    help="frames per test sequence for eval.py (0: all; --quick: 40)")
    ap.add_argument("--tanet-steps", type=int, default=2000)
    ap.add_argument("--yolo-steps", type=int, default=1200)
    ap.add_argument("--yolo-size", type=int, default=320, help="YOLO input size (px) for the demo's short run")
    ap.add_argument("--quick", action="store_true", help="smoke presets on the tiny dataset (plumbing check)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)

    stages: List[tuple[str, Callable[[], Dict[str, Any]]]] = [
        ("simulate_and_render", lambda: stage_simulate(out, args.seed, args.frames))]
    if args.quick:
        dataset: List[str] = []
        stages += [("train_tanet_ped_smoke", lambda: stage_train(out, "tanet_ped", "smoke", [])),
                   ("train_yolo_tiny_smoke", lambda: stage_train(out, "yolo_person_tiny", "smoke", []))]
        eval_frames = args.eval_frames or 40
    else:
        dataset = [f"dataset={DEMO_DATASET}"]
        short = {"tanet": [f"trainer.steps={args.tanet_steps}", f"trainer.eval_every={args.tanet_steps}"],
                 "yolo": [f"trainer.steps={args.yolo_steps}", f"trainer.eval_every={args.yolo_steps}",
                          f"detector.input_size={args.yolo_size}"]}
        stages += [("generate_data", lambda: stage_generate(DEMO_DATASET)),
                   ("train_tanet_ped", lambda: stage_train(out, "tanet_ped", "tanet_cpu", dataset + short["tanet"])),
                   ("train_yolo_tiny", lambda: stage_train(out, "yolo_person_tiny", "yolo_cpu",
                                                           dataset + short["yolo"]))]
        eval_frames = args.eval_frames
    stages.append(("export", lambda: stage_export(out, dataset, summary.get("train_tanet_ped", {}))))
    stages.append(("eval_test", lambda: stage_eval(out, dataset, eval_frames)))
    summary: Dict[str, Any] = {}
    ok = True
    for name, fn in stages:
        t0 = time.perf_counter()
        try:
            res = fn()
            status = "ok"
        except Exception as e:  # noqa: BLE001 -- report every stage, then fail the run
            log.error("stage %s failed: %s", name, e)
            res, status, ok = {"error": str(e)}, "failed", False
        summary[name] = {"status": status, "wall_s": round(time.perf_counter() - t0, 1), **res}
        log.info("stage %s: %s (%.1f s)", name, status, summary[name]["wall_s"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    log.info("summary: %s", out / "summary.json")
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
