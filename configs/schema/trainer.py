"""``trainer``: the optimisation loop (AdamW + one-cycle, intervals, workers, precision).
"""
import re
from dataclasses import dataclass, field
from typing import ClassVar


from runtime.schema_checks import check_range, fail
from .common import _DEVICE_RE

__all__ = ["OneCycleConfig", "TrainerConfig"]


@dataclass
class OneCycleConfig:
    """One-cycle schedule, parameters as in ``torch.optim.lr_scheduler.OneCycleLR`` (peak = ``trainer.lr``)."""

    KEY: ClassVar[str] = "trainer.one_cycle"

    #: Fraction of the steps spent increasing the learning rate.
    pct_start: float = 0.4
    #: Initial LR = lr / div_factor.
    div_factor: float = 10.0
    #: Final LR = initial LR / final_div_factor.
    final_div_factor: float = 1.0e4
    #: Momentum (Adam beta1) cycles inversely between these.
    base_momentum: float = 0.85
    max_momentum: float = 0.95

    def __post_init__(self) -> None:
        check_range(f"{self.KEY}.pct_start", self.pct_start, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range(f"{self.KEY}.div_factor", self.div_factor, 0.0, lo_open=True)
        check_range(f"{self.KEY}.final_div_factor", self.final_div_factor, 0.0, lo_open=True)
        if self.base_momentum > self.max_momentum:
            fail(f"{self.KEY}.base_momentum", self.base_momentum,
                  f"must not exceed max_momentum ({self.max_momentum})")


@dataclass
class TrainerConfig:
    """Optimisation loop (AdamW + one-cycle); intervals count optimiser steps."""

    KEY: ClassVar[str] = "trainer"

    steps: int = 50000
    batch_size: int = 2
    #: Peak learning rate of the one-cycle schedule.
    lr: float = 3.0e-3
    weight_decay: float = 0.01
    one_cycle: OneCycleConfig = field(default_factory=OneCycleConfig)
    #: Gradient-norm clip; 0 disables clipping.
    grad_clip_norm: float = 10.0
    eval_every: int = 5000
    ckpt_every: int = 5000
    log_every: int = 50
    #: DataLoader worker processes; 0 loads in the main process.
    num_workers: int = 4
    #: torch intra-op threads of the training process (``torch.set_num_threads``); 0 keeps torch's default
    #: (one per core). On a small CPU shared with DataLoader workers, 1 avoids OpenMP threads spinning against
    #: the workers. Set here rather than by ``OMP_NUM_THREADS``, which only counts if set before torch loads.
    num_threads: int = 0
    #: Data-parallel training processes on the CPU for a plain ``python train.py`` (``training.launch``: it
    #: reruns itself under ``torch.distributed.run``, DDP with gloo); each keeps ``batch_size`` samples and its
    #: own ``num_workers``, so a step sees ``cpu_processes * batch_size`` samples. 1: one process. Ignored under
    #: torchrun and on CUDA.
    cpu_processes: int = 1
    #: ``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``. Under torchrun every
    #: process uses ``cuda:LOCAL_RANK`` (or the CPU with the gloo backend).
    device: str = "auto"
    #: Run folder name under ``${work_dir}/train/<detector.name>/``; empty: ``<trainer option>-<config hash>``,
    #: so rerunning the same command finds the same folder (and resumes).
    run_name: str = ""
    #: Continue from ``<run folder>/last.pt`` when it exists; false starts from step 0 and overwrites it.
    resume: bool = True
    #: Write TensorBoard event files (``<run folder>/tb``).
    tensorboard: bool = True
    #: Mixed precision (float16 autocast + gradient scaling) on CUDA; ignored on the CPU.
    amp: bool = False
    #: bfloat16 autocast of the training forward on the CPU (no gradient scaling); 2-3x faster on CPUs with
    #: AMX / AVX512-BF16 (a warning on others, where it is slower); ignored on CUDA. Evaluation stays float32.
    cpu_bf16: bool = False
    #: Keep the model's 4-D weights in channels-last memory format (NHWC), oneDNN's fast layout for image
    #: convolutions on the CPU (YOLOv4-tiny, batch 8 at 416 px with ``cpu_bf16``: forward + backward 447 -> 312 ms).
    #: No effect on what is learnt; checkpoints load either way.
    channels_last: bool = False
    #: Exponential moving average of the weights (:mod:`training.ema`), which is then what evaluation,
    #: ``best.pt`` selection and export use: its asymptotic decay in [0, 1) (the average spans about
    #: ``1 / (1 - ema_decay)`` steps); 0 turns it off (the raw weights are evaluated and exported).
    ema_decay: float = 0.0
    #: Steps over which the EMA's decay ramps up, ``ema_decay * (1 - exp(-step / ema_ramp_steps))`` (YOLOv5's
    #: ``tau``), so the random initial weights are forgotten quickly.
    ema_ramp_steps: int = 2000
    #: TANet-ped: a KITTI object root (holding ``training/``) to run the sim-to-real check on at every
    #: evaluation (``evaluation.sim_to_real`` with the model being trained: real pedestrians found and false
    #: boxes per sweep, logged as ``sim2real/...``), so a run shows when more simulator training stops helping
    #: on real LiDAR. Empty: off. Other detectors ignore it.
    sim_to_real_kitti_root: str = ""

    def __post_init__(self) -> None:
        k = self.KEY
        if self.run_name and not re.match(r"^[A-Za-z0-9][A-Za-z0-9._-]*$", self.run_name):
            fail(f"{k}.run_name", self.run_name, "expected a folder name of letters, digits, '.', '_', '-'")
        for n in ("steps", "batch_size", "eval_every", "ckpt_every", "log_every"):
            check_range(f"{k}.{n}", getattr(self, n), 1)
        check_range(f"{k}.lr", self.lr, 0.0, lo_open=True)
        check_range(f"{k}.weight_decay", self.weight_decay, 0.0)
        check_range(f"{k}.grad_clip_norm", self.grad_clip_norm, 0.0)
        check_range(f"{k}.num_workers", self.num_workers, 0)
        check_range(f"{k}.num_threads", self.num_threads, 0)
        check_range(f"{k}.cpu_processes", self.cpu_processes, 1)
        check_range(f"{k}.ema_decay", self.ema_decay, 0.0, 1.0, hi_open=True)
        check_range(f"{k}.ema_ramp_steps", self.ema_ramp_steps, 1)
        if not _DEVICE_RE.match(self.device):
            fail(f"{k}.device", self.device, "expected auto, cpu, cuda or cuda:N")
