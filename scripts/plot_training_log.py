"""Plot the training curve (loss, and the evaluation's AP3D when present) from a train.py log file.

Usage: ``python scripts/plot_training_log.py outputs/logs/tanet_cpu.log outputs/tanet_cpu_curve.png``
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STEP = re.compile(r"step (\d+)/\d+ loss=([0-9.]+)")
EVAL = re.compile(r"eval at step (\d+).*")
KEYS = ("ap3d@0.25/roi10", "ap3d@0.50/roi10", "ap50")


def main(log: str, out: str) -> None:
    steps, losses, evals = [], [], {k: [] for k in KEYS}
    for line in Path(log).read_text().splitlines():
        if (m := STEP.search(line)):
            steps.append(int(m.group(1)))
            losses.append(float(m.group(2)))
        elif (e := EVAL.search(line)):
            for k in KEYS:
                v = re.search(r"\b" + re.escape(k) + r"=([0-9.]+)", line, re.IGNORECASE)
                if v:
                    evals[k].append((int(e.group(1)), float(v.group(1))))
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    ax.plot(steps, losses, color="tab:blue", lw=1, label="training loss")
    ax.set_xlabel("step")
    ax.set_ylabel("loss", color="tab:blue")
    ax2 = ax.twinx()
    for k, pts in evals.items():
        if pts:
            ax2.plot(*zip(*pts), "o-", label=f"val {k}")
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("validation metric")
    fig.legend(loc="upper right", fontsize=8)
    ax.set_title(Path(log).name)
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
