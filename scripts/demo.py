"""`make demo`: the main job end to end on the embedded default dataset (the sensor-rig simulator).

Stages (each one the command a user would type; outputs under ``--out``, default ``outputs/demo``):

1. simulate a short sequence of the default rig (OS1-64 + five D455) in memory and save a picture of one frame
   (``sim_frame.png``: bird's-eye view with 3D boxes and track ids, the five camera images with 2D boxes);
2. generate the demo's simulated dataset (``dataset=sim_demo``: the default rig and scenes, fewer and shorter
   sequences; cached under ``data_cache/sim/<hash>/`` with a manifest of file hashes);
3. ``python train.py detector=tanet_ped trainer=tanet_cpu dataset=sim_demo trainer.steps=<--tanet-steps>``: the
   fast CPU preset, shortened (evaluated once, at the end, on the demo's val split), and at the same time
4. the camera detector, ``detector=yolo_person_tiny trainer=yolo_cpu``, ``--yolo-steps`` steps at a
   ``--yolo-size`` px input (320: 0.6x the work of the preset's 416, and the exported model runs at 320); the two
   trainings run side by side with one intra-op thread each (``--sequential``: one after the other);
5. ``python export.py`` (ONNX models with their metadata, parity-checked against PyTorch), with the TANet run's
   best-F1 score cut-off on val as the LiDAR threshold;
6. ``python eval.py split=val``: the fused F1 on val's camera frames with and without the thesis' 3 m LiDAR near
   bound decides which one is deployed (:mod:`evaluation.fusion_choice`; re-exported when it is dropped);
7. ``python eval.py split=test dataset=sim_demo`` through the torch-free ``runtime.Pipeline`` (metrics.json,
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
import threading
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


def _pump(proc: subprocess.Popen, fh: Any, tag: str, t0: float, walls: Dict[int, float], i: int) -> None:
    """Copy ``proc``'s output to ``fh`` (progress lines also to the console, prefixed ``tag``), wait for it and
    record its wall time since ``t0`` in ``walls[i]``."""
    assert proc.stdout is not None
    for line in proc.stdout:
        fh.write(line)
        fh.flush()  # the log can be followed (tail -f) while the stage runs
        m = _ECHO.search(line)
        if m and (m.group(1) is None or int(m.group(1)) % _ECHO_EVERY == 0):
            log.info("  %s%s", tag, line.rstrip()[:160])
    proc.wait()
    walls[i] = round(time.perf_counter() - t0, 1)


def _run_many(jobs: List[tuple[List[str], Path]]) -> List[Dict[str, Any]]:
    """Run the commands of ``jobs`` (``(cmd, log_file)``) at the same time in the repository root, each one's
    output to its log file (progress lines also to the console, prefixed with the log's name when there are
    several); wait for all, then raise when any failed. Each result has the command, its log and ``wall_s``."""
    t0 = time.perf_counter()
    procs, files, threads, walls = [], [], [], {}
    try:
        for i, (cmd, log_file) in enumerate(jobs):
            log.info("$ %s", " ".join(cmd))
            files.append(open(log_file, "w"))
            procs.append(subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                          bufsize=1))
            tag = f"[{log_file.stem}] " if len(jobs) > 1 else ""
            threads.append(threading.Thread(target=_pump, args=(procs[-1], files[-1], tag, t0, walls, i), daemon=True))
            threads[-1].start()
        for th in threads:
            th.join()
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        for fh in files:
            fh.close()
    failed = [(cmd, log_file, proc.returncode) for (cmd, log_file), proc in zip(jobs, procs) if proc.returncode]
    if failed:
        cmd, log_file, rc = failed[0]
        tail = log_file.read_text().splitlines()[-20:]
        raise RuntimeError(f"{' '.join(cmd)} exited with {rc}; last lines of {log_file}:\n" + "\n".join(tail))
    return [{"command": " ".join(cmd), "log": str(log_file), "wall_s": walls[i]} for i, (cmd, log_file) in enumerate(jobs)]


def _run(cmd: List[str], log_file: Path) -> Dict[str, Any]:
    """Run one command (:func:`_run_many`); raise when it fails."""
    res = _run_many([(cmd, log_file)])[0]
    res.pop("wall_s")
    return res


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


def _train_cmd(out: Path, detector: str, trainer: str, extra: List[str]) -> tuple[List[str], Path]:
    """``train.py detector=<detector> trainer=<trainer> <extra>`` with its outputs under ``out``, and its log."""
    return ([sys.executable, "train.py", f"detector={detector}", f"trainer={trainer}", f"work_dir={out}", *extra],
            out / f"train_{detector}.log")


def _train_result(out: Path, detector: str, res: Dict[str, Any]) -> Dict[str, Any]:
    """``res`` with the run's final metrics and its checkpoint; raise when it wrote none."""
    res["final_metrics"] = _final_metrics(Path(res["log"]))
    ckpts = sorted((out / "train" / detector).glob("*/last.pt"))
    if not ckpts:
        raise RuntimeError(f"train.py detector={detector} wrote no checkpoint under {out / 'train' / detector}")
    res["checkpoint"] = str(ckpts[-1])
    return res


def stage_train(out: Path, detector: str, trainer: str, extra: List[str]) -> Dict[str, Any]:
    """``train.py detector=<detector> trainer=<trainer> <extra>`` with its outputs under ``out``."""
    return _train_result(out, detector, _run(*_train_cmd(out, detector, trainer, extra)))


def stage_train_together(out: Path, runs: List[tuple[str, str, List[str]]]) -> Dict[str, Any]:
    """The ``(detector, trainer, extra)`` trainings at the same time, one intra-op thread each
    (``trainer.num_threads=1``): on a 2-core CPU the two processes and their DataLoader workers fill both cores,
    where one training alone leaves part of a core idle (docs/training.md, the profile). Per run: its wall
    time, final metrics and checkpoint."""
    jobs = [_train_cmd(out, det, trainer, [*extra, "trainer.num_threads=1"]) for det, trainer, extra in runs]
    return {det: _train_result(out, det, res) for (det, _, _), res in zip(runs, _run_many(jobs))}


#: The final metric of the TANet run whose value the export deploys as ``runtime.lidar_score_threshold``.
F1_THRESHOLD = "f1_threshold@0.25/roi10"


def stage_export(out: Path, dataset: List[str], tanet: Dict[str, Any], fusion: Dict[str, Any] | None = None
                 ) -> Dict[str, Any]:
    """``python export.py``; the LiDAR score thresholds (``runtime.lidar_score_threshold`` and the fusion's
    ``runtime.fusion.thresh_lidar``) are the TANet run's best-F1 cut-off on its val split
    (``f1_threshold@0.25/roi10``; a short run's scores sit lower than the default 0.5 assumes), when it has one;
    ``fusion``: a :func:`stage_choose_fusion` result whose overrides are added."""
    thr = (tanet.get("final_metrics") or {}).get(F1_THRESHOLD)
    ok = isinstance(thr, (int, float)) and thr == thr
    # both LiDAR cut-offs: the runtime's and the fusion's rule (c) (thesis Algorithm 1), 0.5 each by default
    extra = [f"runtime.lidar_score_threshold={float(thr):.3f}", f"runtime.fusion.thresh_lidar={float(thr):.3f}"] if ok else []
    if extra:
        log.info("LiDAR score thresholds %s (the best F1@0.25 on the val split)", extra[0].split("=")[1])
    extra += list((fusion or {}).get("overrides", []))
    res = _run([sys.executable, "export.py", f"work_dir={out}", *dataset, *extra], out / "export.log")
    res["lidar_score_threshold"] = float(extra[0].split("=")[1]) if ok else None
    res["overrides"] = extra
    return res


def stage_choose_fusion(out: Path, dataset: List[str], tanet: Dict[str, Any]) -> Dict[str, Any]:
    """Evaluate the export on the **val** split and keep or drop the thesis' LiDAR near bound by the fused F1
    (:func:`evaluation.fusion_choice.choose_lidar_range`); re-export when it is dropped."""
    from evaluation.fusion_choice import choose_lidar_range

    val_dir = out / "eval" / "val"
    res = _run([sys.executable, "eval.py", "split=val", f"work_dir={out}", f"eval.out_dir={val_dir}",
                "eval.figures=false", "eval.tracker_presets=[]", *dataset], out / "eval_val.log")
    metrics = val_dir / "metrics.json"
    choice = choose_lidar_range(json.loads(metrics.read_text()), str(metrics))
    log.info("fusion on val camera frames: F1 %.3f with the 3 m LiDAR near bound, %.3f without -> %s",
             choice["f1_rule"], choice["f1_no_rule"], " ".join(choice["overrides"]) or "the thesis rule kept")
    res.update(choice)
    if choice["overrides"]:
        res["export"] = stage_export(out, dataset, tanet, choice)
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
    ap.add_argument("--sequential", action="store_true",
                    help="train the two detectors one after the other (default: at the same time, one thread each)")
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
        tanet_run = "train_tanet_ped_smoke"
    else:
        dataset = [f"dataset={DEMO_DATASET}"]
        runs = [("tanet_ped", "tanet_cpu", [*dataset, f"trainer.steps={args.tanet_steps}",
                                             f"trainer.eval_every={args.tanet_steps}"]),
                ("yolo_person_tiny", "yolo_cpu", [*dataset, f"trainer.steps={args.yolo_steps}",
                                                  f"trainer.eval_every={args.yolo_steps}",
                                                  f"detector.input_size={args.yolo_size}"])]
        stages.append(("generate_data", lambda: stage_generate(DEMO_DATASET)))
        if args.sequential:
            stages += [(f"train_{det}", lambda r=(det, tr, ex): stage_train(out, *r)) for det, tr, ex in runs]
            tanet_run = "train_tanet_ped"
        else:
            stages.append(("train_detectors", lambda: stage_train_together(out, runs)))
            tanet_run = "train_detectors"
        eval_frames = args.eval_frames

    def tanet() -> Dict[str, Any]:
        res = summary.get(tanet_run, {})
        return res.get("tanet_ped", res)

    stages.append(("export", lambda: stage_export(out, dataset, tanet())))
    if not args.quick:
        stages.append(("choose_fusion_on_val", lambda: stage_choose_fusion(out, dataset, tanet())))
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
