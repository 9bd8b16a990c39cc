"""Profile of one training step by stage (ms, median), in one process; prints ONE JSON line.

Stages: ``data`` (the training set's ``__getitem__`` for a whole batch: frame read, augmentation, voxelisation /
letterbox), ``collate``, ``forward``, ``loss`` (TANet: target assignment and the criterion as ``targets`` and
``criterion``; YOLO: the criterion), ``backward``, ``optimizer`` (step + zero_grad), ``step`` (all of them;
``steps_per_s`` = 1000 / ``step``, all in one process) and ``process`` (all but ``data`` and ``collate``: what
the training process does; ``steps_per_s_with_worker`` = 1000 / max(``process``, ``data``), what a trainer gets
with its DataLoader worker on the other core). TANet's CR targets are assigned in ``data`` (the training set
does it, as in training); ``targets`` is then the FR assignment and the stacking. The network runs as the trainer runs it (``trainer.num_threads``, bf16 autocast when
``trainer.cpu_bf16``), with AdamW as the trainer builds it.

    .venv/bin/python bench/bench_train_step.py detector=tanet_ped trainer=tanet_cpu [--steps 30]
    .venv/bin/python bench/bench_train_step.py detector=yolo_person_tiny trainer=yolo_cpu

The data cache must exist (run the trainer once, or ``python -m datasets.sim.generate``): the bench does not
time data generation.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _timed(fn: Callable[[], Any], times: List[float]) -> Any:
    t0 = time.perf_counter()
    out = fn()
    times.append((time.perf_counter() - t0) * 1e3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. detector=tanet_ped trainer=tanet_cpu")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    args = ap.parse_args()

    import numpy as np
    import torch

    import configs
    from training.registry import build_task

    conf = configs.to_dataclass(configs.compose_config(args.overrides))
    tcfg = conf.trainer
    if tcfg.num_threads > 0:
        torch.set_num_threads(tcfg.num_threads)
    torch.manual_seed(conf.seed)
    np.random.seed(conf.seed)
    task = build_task(conf)
    model = task.build_model().train()
    if getattr(tcfg, "channels_last", False):  # as the trainer does (the field is absent in older checkouts)
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.AdamW(task.parameter_groups(model), lr=tcfg.lr, weight_decay=tcfg.weight_decay)  # as Trainer
    dataset = task.train_dataset()
    stages: Dict[str, List[float]] = {k: [] for k in ("data", "collate", "forward", "loss", "backward", "optimizer",
                                                       "step")}
    is_tanet = hasattr(task, "_loss_terms")
    if is_tanet:
        stages.update(targets=[], criterion=[])
    rng = np.random.default_rng(conf.seed)
    for i in range(args.warmup + args.steps):
        sink: Dict[str, List[float]] = stages if i >= args.warmup else {k: [] for k in stages}
        t0 = time.perf_counter()
        idx = rng.integers(0, len(dataset), tcfg.batch_size)
        items = _timed(lambda: [dataset[int(j)] for j in idx], sink["data"])
        batch = _timed(lambda: task.collate(items), sink["collate"])
        with torch.autocast(device_type="cpu", dtype=torch.bfloat16, enabled=tcfg.cpu_bf16):
            if is_tanet:
                from models.tanet import build_targets

                t1 = time.perf_counter()
                preds = _timed(lambda: task._forward(model, batch), sink["forward"])
                targets = _timed(lambda: build_targets(task.assigner, task.anchors, preds["box"], batch["gt_boxes"],
                                                       batch["gt_ignore"], batch.get("coarse_targets")),
                                 sink["targets"])
                loss = _timed(lambda: task.criterion(preds, targets)["loss"], sink["criterion"])
                sink["loss"].append((time.perf_counter() - t1) * 1e3 - sink["forward"][-1])
            else:
                images = batch["images"].float().div_(255.0)
                outputs = _timed(lambda: model(images), sink["forward"])
                loss = _timed(lambda: task.criterion(outputs, batch["boxes"], batch["labels"], batch["ignore"])[0],
                              sink["loss"])
        _timed(lambda: loss.backward(), sink["backward"])

        def opt() -> None:
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)

        _timed(opt, sink["optimizer"])
        sink["step"].append((time.perf_counter() - t0) * 1e3)
    stages["process"] = [s - d - c for s, d, c in zip(stages["step"], stages["data"], stages["collate"])]
    med = {f"{k}_ms": round(statistics.median(v), 2) for k, v in stages.items()}
    print(json.dumps({"overrides": args.overrides, **med, "steps_per_s": round(1e3 / med["step_ms"], 3),
                      "steps_per_s_with_worker": round(1e3 / max(med["process_ms"], med["data_ms"]), 3),
                      "batch_size": tcfg.batch_size, "num_threads": torch.get_num_threads(),
                      "cpu_bf16": tcfg.cpu_bf16, "channels_last": bool(getattr(tcfg, "channels_last", False)), "steps": args.steps, "torch": torch.__version__,
                      "python": platform.python_version()}))


if __name__ == "__main__":
    main()
