"""``trainer.cpu_processes``: a plain ``python train.py ...`` that trains data-parallel on several CPU processes.

On a small CPU one training process leaves part of the machine idle: TANet-ped's layers are too narrow for two
intra-op threads to help (measured: docs/training.md), and its DataLoader worker needs about a third of a core.
Two processes of DDP (gloo), each with its own worker and batch, use both cores. Rather than asking the user to
type ``torchrun``, :func:`relaunch_command` gives the command that runs the same ``train.py`` invocation under
``torch.distributed.run --standalone`` (rendezvous on a free loopback port), which ``train.py`` then runs in
place of itself. Under torchrun (``WORLD_SIZE`` set) nothing is relaunched, so the children train.

Each process keeps ``trainer.batch_size`` samples, so a step sees ``cpu_processes * batch_size`` samples.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional, Sequence

__all__ = ["relaunch_command"]


def relaunch_command(cpu_processes: int, device: str, script: str, argv: Sequence[str],
                     environ: Optional[dict] = None) -> Optional[List[str]]:
    """The ``torch.distributed.run`` command that reruns ``script argv`` on ``cpu_processes`` CPU processes, or
    ``None`` when this process should train itself (one process asked for, a CUDA device, or already a rank of
    a torchrun group).

    Args:
        cpu_processes: ``trainer.cpu_processes``.
        device: ``trainer.device`` (``auto`` counts as the CPU only when CUDA is absent).
        script: path of the entry point (``train.py``).
        argv: its command-line arguments (the Hydra overrides), passed on unchanged.
        environ: the environment to inspect (default ``os.environ``).
    """
    env = os.environ if environ is None else environ
    if cpu_processes <= 1 or "WORLD_SIZE" in env:
        return None
    if device.startswith("cuda"):
        return None
    if device == "auto":
        import torch

        if torch.cuda.is_available():
            return None
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={cpu_processes}",
            str(Path(script).resolve()), *argv]
