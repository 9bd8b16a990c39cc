"""The one training loop of the project (TANet-ped, YOLO person, the toy task): :class:`Trainer`.

Behaviour, for a :class:`training.task.Task` and a :class:`configs.schema.TrainerConfig`:

* **Optimisation**: AdamW (``lr``, ``weight_decay``) under ``OneCycleLR`` over exactly ``steps`` optimiser
  steps (``one_cycle.*``; Adam's beta1 cycles between ``base_momentum`` and ``max_momentum``), gradient-norm
  clipping at ``grad_clip_norm`` (0: off, the norm is still logged), optional float16 autocast + gradient
  scaling on CUDA (``amp``), or bfloat16 autocast on the CPU (``cpu_bf16``: no gradient scaling; worth it on
  CPUs with AMX / AVX512-BF16). A non-finite loss stops the run with :class:`FloatingPointError` (without
  ``amp``; with it the scaler skips the step).
* **Data**: an endless stream of batches over a ``DataLoader`` whose batch sampler draws from a
  ``DistributedSampler`` (one replica when not distributed; ``set_epoch`` on every pass, so each pass is a
  new shuffle fixed by ``seed`` and the epoch). A resumed run starts inside the pass where the checkpoint
  was taken, skipping the batches already seen without loading them. Every sample is produced under RNGs
  seeded from ``(seed, epoch, index)`` (see :mod:`training.task`).
* **EMA** (``ema_decay > 0``): an exponential moving average of the weights (:class:`training.ema.ModelEMA`),
  updated after every optimiser step, is what evaluation, TensorBoard images and ``best.pt`` selection see;
  checkpoints hold it under ``ema`` beside the raw ``model`` (training resumes from the raw weights, the
  average from its own state) and :func:`training.checkpoint.inference_weights` picks it for export.
* **Cadence**: a tqdm bar (rank 0); every ``log_every`` steps the averages of the loss and of the task's
  logs (over the window and over ranks), the learning rate, beta1, the gradient norm and the speed go to
  TensorBoard (``<out_dir>/tb``) and the log; every ``eval_every`` steps and at the end, rank 0 evaluates
  (``task.evaluate``; its metrics and images go to TensorBoard and ``metrics.json``); every ``ckpt_every``
  steps and at the end ``last.pt`` is written, and ``best.pt`` whenever ``metrics["primary"]`` improves.
* **Checkpoints** (rank 0, atomic: :func:`training.checkpoint.atomic_save`) hold the model, optimiser,
  scheduler and grad-scaler states, the step, every rank's RNG states, the best metric and its step, the
  last metrics, the config (plain dict), its hash and every rank's parameter hash (checked equal: the DDP
  replicas never drift silently).
* **Resume**: when ``<out_dir>/last.pt`` exists (and ``resume`` is true) the run continues from it: same
  step, optimiser, schedule, RNG streams and data position, so an interrupted run ends with the weights of
  an uninterrupted one (bit for bit on the CPU). A checkpoint of another configuration (different config
  hash) is refused. A finished run returns its metrics at once.
* **Seeds**: python, numpy and torch are seeded with ``seed + rank`` before the model is built (DDP then
  copies rank 0's weights to every rank).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterator, List, Mapping, Optional, Tuple, Union

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler, get_worker_info

from configs.schema import TrainerConfig
from training import distributed as D
from training.checkpoint import (FORMAT_VERSION, atomic_save, atomic_write_text, capture_rng, config_hash,
                                 load_checkpoint, parameters_hash, remove_stale_temporaries, restore_rng,
                                 seed_everything)
from training.ema import ModelEMA
from training.task import DeviceLoader, Task
from training.workers import limit_worker_threads, single_threaded_opencv_for_fork

__all__ = ["Trainer", "run_folder"]

log = logging.getLogger(__name__)

#: Training log names the trainer writes itself (a task's ``loss()`` logs must not reuse them).
_RESERVED_LOGS = frozenset({"loss", "grad_norm", "lr", "beta1", "steps_per_s"})


def run_folder(work_dir: Union[str, os.PathLike], detector: str, run_name: str, trainer_option: str,
               run_hash: str) -> Path:
    """The stable folder of a run: ``<work_dir>/train/<detector>/<run_name or trainer_option-run_hash>``.

    Unlike Hydra's timestamped run directory it is the same for the same command, which is what makes a
    rerun resume.
    """
    return Path(work_dir) / "train" / detector / (run_name or f"{trainer_option}-{run_hash}")


# ------------------------------------------------------------------------------------------------- data


class _SeededSamples(Dataset):
    """``dataset[index]`` for keys ``(epoch, index)``, produced under RNGs seeded from ``(seed, epoch, index)``.

    In the main process (``num_workers=0``) the global RNG states are put back afterwards, so loading data
    never perturbs the training RNG stream; in a worker process they are simply reseeded.
    """

    def __init__(self, dataset: Dataset, seed: int) -> None:
        self.dataset = dataset
        self.seed = int(seed) & 0xFFFF_FFFF_FFFF_FFFF

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: Tuple[int, int]) -> Any:
        return self.__getitems__([key])[0]

    def __getitems__(self, keys: List[Tuple[int, int]]) -> List[Any]:
        """A batch of samples (the DataLoader's fetcher calls this; the states are saved once per batch)."""
        if get_worker_info() is not None:
            return [self._seeded(k) for k in keys]
        saved = random.getstate(), np.random.get_state(), torch.get_rng_state()
        try:
            return [self._seeded(k) for k in keys]
        finally:
            random.setstate(saved[0])
            np.random.set_state(saved[1])
            torch.set_rng_state(saved[2])

    def _seeded(self, key: Tuple[int, int]) -> Any:
        epoch, index = key
        s = np.random.SeedSequence([self.seed, epoch, index]).generate_state(2, dtype=np.uint64)
        random.seed(int(s[0]))
        np.random.seed(int(s[0]) % 2**32)
        torch.random.default_generator.manual_seed(int(s[1]))
        return self.dataset[index]


class _EpochBatchSampler(Sampler[List[Tuple[int, int]]]):
    """Batches of ``(epoch, index)`` keys for one pass of a ``DistributedSampler``, from batch ``start`` on.

    A pass has :attr:`batches_per_epoch` full batches (the incomplete last one is dropped, unless this rank's
    shard is smaller than one batch).
    """

    def __init__(self, dataset: Dataset, batch_size: int, info: D.DistInfo, seed: int) -> None:
        if len(dataset) == 0:  # type: ignore[arg-type]
            raise ValueError("the training dataset is empty")
        self.sampler = DistributedSampler(dataset, num_replicas=info.world_size, rank=info.rank, shuffle=True,
                                          seed=seed, drop_last=False)
        self.batch_size = batch_size
        self.batches_per_epoch = max(len(self.sampler) // batch_size, 1)
        self.epoch, self.start = 0, 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Select the pass (its shuffle) and the first batch to yield."""
        self.epoch, self.start = epoch, start
        self.sampler.set_epoch(epoch)

    def __len__(self) -> int:
        return self.batches_per_epoch - self.start

    def __iter__(self) -> Iterator[List[Tuple[int, int]]]:
        idx = list(self.sampler)
        bs = self.batch_size
        for b in range(self.start, self.batches_per_epoch):
            yield [(self.epoch, i) for i in idx[b * bs:(b + 1) * bs]]


class _InfiniteBatches:
    """Endless batches over ``loader``, positioned at global step ``start_step``."""

    def __init__(self, loader: DataLoader, sampler: _EpochBatchSampler, start_step: int) -> None:
        self.loader, self.sampler = loader, sampler
        self.epoch, first = divmod(start_step, sampler.batches_per_epoch)
        sampler.set_epoch(self.epoch, first)
        with single_threaded_opencv_for_fork():  # the workers fork here
            self._it: Iterator[Any] = iter(loader)

    def __next__(self) -> Any:
        try:
            return next(self._it)
        except StopIteration:
            self.epoch += 1
            self.sampler.set_epoch(self.epoch, 0)
            self._it = iter(self.loader)  # persistent workers (num_workers > 0): no new fork here
            return next(self._it)


class _RecordingLoader(DeviceLoader):
    """A :class:`DeviceLoader` that keeps its first batch (for the TensorBoard images)."""

    first: Any = None

    def __iter__(self) -> Any:
        for i, batch in enumerate(super().__iter__()):
            if i == 0:
                self.first = batch
            yield batch


class _RunLock:
    """An exclusive POSIX record lock (``lockf``) on ``<out_dir>/.lock``, held by rank 0 while it trains
    there, so a second copy of the same command fails at once instead of interleaving checkpoints.

    A record lock belongs to the process: DataLoader workers forked from it do not hold it, and the kernel
    drops it the moment the process dies (also on SIGKILL), so a rerun is never locked out by a dead run.
    A no-op where ``fcntl`` is missing.
    """

    def __init__(self, folder: Path) -> None:
        self.path = folder / ".lock"
        self._f: Any = None

    def acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        f = open(self.path, "a+")
        try:
            fcntl.lockf(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            f.close()
            raise RuntimeError(f"{self.path.parent} is in use by another training process ({e})") from e
        self._f = f

    def release(self) -> None:
        if self._f is not None:
            self._f.close()  # closing the file releases the lock
            self._f = None


def _cpu_has_native_bf16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX512-BF16 or AMX); False when unknown."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


@contextlib.contextmanager
def _rng_preserved(device: torch.device) -> Iterator[None]:
    """Run a block without changing any RNG state seen by the training loop."""
    state = capture_rng(device)
    try:
        yield
    finally:
        restore_rng(state, device)


# ---------------------------------------------------------------------------------------------- trainer


class Trainer:
    """Train ``task`` with ``cfg`` in ``out_dir``. See the module docstring for the behaviour.

    Args:
        task: what to train.
        cfg: the ``trainer`` config group.
        out_dir: the run folder (checkpoints, ``tb/``, ``metrics.json``, ``config.json``,
            ``data_manifest.json``); stable across reruns so that a rerun resumes.
        seed: the root seed.
        config: the whole config as a plain dict, stored in checkpoints (default: task name, seed and
            ``cfg``).
        run_hash: hash identifying the run's configuration (default: :func:`training.checkpoint.config_hash`
            of ``config``); a ``last.pt`` with another hash is not resumed.

    Use :meth:`fit`; :meth:`setup` / :meth:`close` expose the restored state without training.
    """

    def __init__(self, task: Task, cfg: TrainerConfig, out_dir: Union[str, os.PathLike], seed: int, *,
                 config: Optional[Mapping[str, Any]] = None, run_hash: Optional[str] = None) -> None:
        self.task, self.cfg, self.seed = task, cfg, int(seed)
        self.out_dir = Path(out_dir)
        self.config: Dict[str, Any] = json.loads(json.dumps(
            dict(config) if config is not None
            else {"task": task.name, "seed": self.seed, "trainer": dataclasses.asdict(cfg)}, default=str))
        self.run_hash = run_hash or config_hash(self.config)
        self.last_path = self.out_dir / "last.pt"
        self.best_path = self.out_dir / "best.pt"
        self.step = 0
        self.best_metric: Optional[float] = None
        self.best_step: Optional[int] = None
        self.metrics: Dict[str, float] = {}
        self.resumed_from: Optional[int] = None
        self._ready = False
        self._owns_group = False
        self._lock = _RunLock(self.out_dir)
        self.writer: Any = None

    # ------------------------------------------------------------------------------------------ set-up

    def setup(self) -> None:
        """Join the process group, build everything and restore ``last.pt`` if there is one (idempotent)."""
        if self._ready:
            return
        cfg = self.cfg
        self.dist, self.device, self._owns_group = D.init_distributed(cfg.device)
        D.quiet_non_main_ranks(self.dist)
        self.amp = bool(cfg.amp and self.device.type == "cuda")
        if cfg.amp and not self.amp:
            log.warning("trainer.amp=true is ignored on %s (mixed precision is CUDA only)", self.device)
        self.cpu_bf16 = bool(cfg.cpu_bf16 and self.device.type == "cpu")
        if cfg.cpu_bf16 and not self.cpu_bf16:
            log.warning("trainer.cpu_bf16=true is ignored on %s (it is for CPU training; use trainer.amp on CUDA)",
                        self.device)
        if self.cpu_bf16 and not _cpu_has_native_bf16():
            log.warning("trainer.cpu_bf16=true: this CPU has no native bfloat16 (AMX / AVX512-BF16); bfloat16 "
                        "autocast is likely slower than float32 here")

        if cfg.num_threads > 0:
            from threadpoolctl import threadpool_limits

            torch.set_num_threads(cfg.num_threads)
            threadpool_limits(limits=cfg.num_threads)  # numpy's BLAS pool too (OpenBLAS threads busy-wait)
        log.info("torch intra-op threads: %d (trainer.num_threads=%d)", torch.get_num_threads(), cfg.num_threads)
        seed_everything(self.seed + self.dist.rank)
        self.model: nn.Module = self.task.build_model().to(self.device)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.ema = ModelEMA(self.model, cfg.ema_decay, cfg.ema_ramp_steps) if cfg.ema_decay > 0 else None
        oc = cfg.one_cycle
        self.optimizer = torch.optim.AdamW(self.task.parameter_groups(self.model), lr=cfg.lr,
                                           weight_decay=cfg.weight_decay, betas=(oc.max_momentum, 0.999))
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer, max_lr=cfg.lr, total_steps=cfg.steps, pct_start=oc.pct_start,
            div_factor=oc.div_factor, final_div_factor=oc.final_div_factor, cycle_momentum=True,
            base_momentum=oc.base_momentum, max_momentum=oc.max_momentum)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)

        if self.dist.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._lock.acquire()
            remove_stale_temporaries(self.out_dir)
        D.barrier()
        ckpt = self._existing_checkpoint()
        if ckpt is not None:
            self._restore(ckpt)
        elif self.dist.is_main:
            atomic_write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n", self.out_dir / "config.json")

        self.ddp_model = D.wrap_model(self.model, self.dist, self.device)
        self._build_data()
        if self.dist.is_main:
            self._write_data_manifest()
        if self.dist.is_main and cfg.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            # purge_step hides what a killed run logged after the checkpoint it is resumed from
            self.writer = SummaryWriter(log_dir=str(self.out_dir / "tb"), purge_step=self.step)
        self._ready = True

    def _write_data_manifest(self) -> None:
        """``<out_dir>/data_manifest.json``: per split (``task.data_folders()``) the folder read and its data
        manifest hash (:func:`datasets.sim.generate.manifest_hash`; null where the data has none: KITTI, robot
        recordings, a simulator split generated before manifests existed). Written at every setup; a run folder
        whose data hash changed is an error when it holds a checkpoint that ``trainer.resume`` would continue (or
        report complete), a warning otherwise."""
        folders = self.task.data_folders()
        if not folders:
            return
        from datasets.sim.generate import DONE_MARKER, manifest_hash

        record: Dict[str, Dict[str, Optional[str]]] = {}
        for split, folder in sorted(folders.items()):
            digest = None
            if folder is not None:
                folder = Path(folder)
                try:
                    digest = manifest_hash(folder)
                except (OSError, ValueError) as exc:
                    log.warning("%s: unreadable data manifest (%s): recorded as null", folder, exc)
                if digest is None and (folder / DONE_MARKER).is_file():
                    log.info("%s: simulator split without a manifest (generated before manifests existed; "
                             "`python -m datasets.sim.generate` writes it): data hash recorded as null", folder)
            record[split] = {"folder": None if folder is None else str(folder), "manifest_hash": digest}
        path = self.out_dir / "data_manifest.json"
        try:
            old = json.loads(path.read_text()) if path.is_file() else {}
        except (OSError, ValueError):
            old = {}
        changed = [s for s, r in record.items() if isinstance(old.get(s), dict) and r["manifest_hash"] is not None
                   and old[s].get("manifest_hash") not in (None, r["manifest_hash"])]
        if changed and self.cfg.resume and self.last_path.exists():
            # The run hash covers the configuration, not the data: a simulator change (or regenerated data) under
            # an unchanged config must not resume -- or report "complete" -- a run trained on other data.
            raise RuntimeError(
                f"{self.out_dir}: its checkpoint was trained on other data ({', '.join(changed)}: manifest hash "
                f"{[old[s].get('manifest_hash') for s in changed]} -> {[record[s]['manifest_hash'] for s in changed]}); "
                "set trainer.run_name=<a new name> to train on the new data in a new folder, or trainer.resume=false "
                "to retrain this folder from step 0")
        if changed:
            log.warning("%s: the data of %s changed since this run last started (manifest hash %s -> %s)", self.out_dir,
                        ", ".join(changed), [old[s].get("manifest_hash") for s in changed],
                        [record[s]["manifest_hash"] for s in changed])
        atomic_write_text(json.dumps(record, indent=2, sort_keys=True) + "\n", path)
        log.info("data manifest: %s", {s: r["manifest_hash"] for s, r in record.items()})

    def _existing_checkpoint(self) -> Optional[Dict[str, Any]]:
        if not self.last_path.exists():
            return None
        if not self.cfg.resume:
            log.warning("trainer.resume=false: starting %s again from step 0 (its checkpoints are overwritten)",
                        self.out_dir)
            if self.dist.is_main:
                self.best_path.unlink(missing_ok=True)
            return None
        ckpt = load_checkpoint(self.last_path, map_location=self.device)
        if ckpt.get("config_hash") != self.run_hash:
            raise RuntimeError(
                f"{self.last_path} belongs to another configuration (config hash {ckpt.get('config_hash')}, "
                f"this run {self.run_hash}); use another trainer.run_name, trainer.resume=false to start over, "
                f"or delete the folder")
        return ckpt

    def _restore(self, ckpt: Dict[str, Any]) -> None:
        self.model.load_state_dict(ckpt["model"])
        if self.ema is not None:
            if ckpt.get("ema"):
                self.ema.load_state_dict(ckpt["ema"])
            else:  # cannot happen with an unchanged config (ema_decay is part of the run hash)
                raise RuntimeError(f"{self.last_path}: trainer.ema_decay={self.cfg.ema_decay} but the checkpoint "
                                   f"holds no EMA weights")
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.scheduler.load_state_dict(ckpt["scheduler"])
        if self.amp and ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        self.step = int(ckpt["step"])
        self.best_metric, self.best_step = ckpt.get("best_metric"), ckpt.get("best_step")
        self.metrics = dict(ckpt.get("metrics") or {})
        rngs = ckpt.get("rng") or []
        if len(rngs) == self.dist.world_size:
            restore_rng(rngs[self.dist.rank], self.device)
        else:
            log.warning("the checkpoint was written by %d process(es), this run has %d: RNG streams reseeded",
                        len(rngs), self.dist.world_size)
            seed_everything(self.seed + 1_000_003 * self.step + self.dist.rank)
        self.resumed_from = self.step
        best = "none yet" if self.best_metric is None else f"{self.best_metric:.6g} at step {self.best_step}"
        log.info("Resumed from %s at step %d/%d (best primary metric: %s)", self.last_path, self.step,
                 self.cfg.steps, best)

    def _build_data(self) -> None:
        cfg, pin = self.cfg, self.device.type == "cuda"
        train_ds = self.task.train_dataset()
        self.batch_sampler = _EpochBatchSampler(train_ds, cfg.batch_size, self.dist, self.seed)
        self.train_loader = DataLoader(
            _SeededSamples(train_ds, self.seed), batch_sampler=self.batch_sampler, collate_fn=self.task.collate,
            num_workers=cfg.num_workers, pin_memory=pin, persistent_workers=cfg.num_workers > 0,
            worker_init_fn=limit_worker_threads,
            generator=torch.Generator().manual_seed(self.seed))  # keeps the loader off the global RNG
        self.val_loader: Optional[_RecordingLoader] = None
        if self.dist.is_main:
            val = DataLoader(self.task.val_dataset(), batch_size=cfg.batch_size, shuffle=False,
                             collate_fn=self.task.collate, num_workers=cfg.num_workers, pin_memory=pin,
                             worker_init_fn=limit_worker_threads,
                             generator=torch.Generator().manual_seed(self.seed))
            self.val_loader = _RecordingLoader(val, self.task, self.device)

    def close(self) -> None:
        """Flush TensorBoard and leave the process group this trainer joined."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        loader_it = getattr(getattr(self, "train_loader", None), "_iterator", None)  # persistent workers
        if loader_it is not None and hasattr(loader_it, "_shutdown_workers"):
            loader_it._shutdown_workers()
        self._lock.release()
        if self._owns_group:
            D.teardown()
            self._owns_group = False
        self._ready = False

    # ------------------------------------------------------------------------------------------ training

    def fit(self) -> Dict[str, float]:
        """Train to ``cfg.steps`` (resuming if possible) and return the last evaluation's metrics."""
        try:
            self.setup()
            if self.step >= self.cfg.steps:
                log.info("%s is already complete (step %d/%d)", self.out_dir, self.step, self.cfg.steps)
            else:
                self._loop()
            return dict(self.metrics)
        finally:
            self.close()

    def _loop(self) -> None:
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        cfg = self.cfg
        batches = _InfiniteBatches(self.train_loader, self.batch_sampler, self.step)
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        clip = cfg.grad_clip_norm if cfg.grad_clip_norm > 0 else math.inf
        amp_dtype = torch.bfloat16 if self.cpu_bf16 else torch.float16
        window: Dict[str, Any] = {}
        n_window, t_window = 0, time.perf_counter()
        self.ddp_model.train()
        log.info("training %s: steps %d -> %d on %s (%d process(es), batch %d per process) in %s",
                 self.task.name, self.step, cfg.steps, self.device, self.dist.world_size, cfg.batch_size,
                 self.out_dir)
        # The bar only on rank 0 and on a terminal: in a log file the log lines carry the progress.
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not (self.dist.is_main and sys.stderr.isatty()),
                   dynamic_ncols=True, desc=self.task.name)
        with bar, logging_redirect_tqdm():
            while self.step < cfg.steps:
                batch = self.task.to_device(next(batches), self.device)
                with torch.autocast(device_type=self.device.type, dtype=amp_dtype, enabled=self.amp or self.cpu_bf16):
                    loss, logs = self.task.loss(self.ddp_model, batch)
                if not self.amp and not torch.isfinite(loss.detach()):
                    raise FloatingPointError(f"step {self.step + 1}: the loss is {float(loss.detach())} "
                                             f"(logs: { {k: float(torch.as_tensor(v).detach()) for k, v in logs.items()} })")
                self.optimizer.zero_grad(set_to_none=True)
                self.scaler.scale(loss).backward()
                self.scaler.unscale_(self.optimizer)
                grad_norm = torch.nn.utils.clip_grad_norm_(params, clip)
                group = self.optimizer.param_groups[0]
                used = {"lr": float(group["lr"]), **({"beta1": float(group["betas"][0])} if "betas" in group else {})}
                self.scaler.step(self.optimizer)
                self.scaler.update()
                self.scheduler.step()
                if self.ema is not None:
                    self.ema.update(self.model)
                self.step += 1
                bar.update(1)

                if _RESERVED_LOGS.intersection(logs):
                    raise ValueError(f"{type(self.task).__name__}.loss() logs {sorted(_RESERVED_LOGS & set(logs))}: "
                                     f"names reserved by the trainer")
                for k, v in (("loss", loss), ("grad_norm", grad_norm), *logs.items()):
                    v = v.detach().float() if isinstance(v, torch.Tensor) else float(v)
                    window[k] = window.get(k, 0.0) + v
                n_window += 1
                last = self.step == cfg.steps
                if self.step % cfg.log_every == 0 or last:
                    means = {k: float(v) / n_window for k, v in window.items()}
                    means = D.all_reduce_mean(means, self.device)
                    means["steps_per_s"] = n_window / max(time.perf_counter() - t_window, 1e-9)
                    means.update(used)  # the schedule's values at the window's last step
                    self._log_train(means, bar)
                    window, n_window, t_window = {}, 0, time.perf_counter()
                is_best = False
                if self.step % cfg.eval_every == 0 or last:
                    is_best = self._evaluate()
                if is_best or self.step % cfg.ckpt_every == 0 or last:
                    self._save(last=self.step % cfg.ckpt_every == 0 or last, best=is_best)
        log.info("finished %d steps; best primary metric %s at step %s", cfg.steps, self.best_metric,
                 self.best_step)

    def _log_train(self, means: Dict[str, float], bar: Any) -> None:
        if not self.dist.is_main:
            return
        if self.writer is not None:
            for k, v in means.items():
                self.writer.add_scalar(f"train/{k}", v, self.step)
        bar.set_postfix(loss=f"{means['loss']:.4g}", lr=f"{means['lr']:.3g}", refresh=False)
        log.info("step %d/%d %s", self.step, self.cfg.steps,
                 " ".join(f"{k}={v:.4g}" for k, v in means.items()))

    @property
    def eval_model(self) -> nn.Module:
        """The model evaluation and export see: the EMA copy when ``ema_decay > 0``, else the trained model."""
        return self.ema.module if self.ema is not None else self.model

    def _evaluate(self) -> bool:
        """Evaluate on rank 0, share the metrics with every rank; True when ``primary`` is a new best."""
        metrics: Optional[Dict[str, float]] = None
        if self.dist.is_main:
            assert self.val_loader is not None
            t0 = time.perf_counter()
            model = self.eval_model
            model.eval()
            try:
                with _rng_preserved(self.device), torch.no_grad():
                    raw = self.task.evaluate(model, self.val_loader)
                    images = (self.task.images_for_tensorboard(model, self.val_loader.first)
                              if self.writer is not None and self.val_loader.first is not None else {})
            finally:
                self.model.train()
                self.val_loader.first = None
            if "primary" not in raw:
                raise KeyError(f"{type(self.task).__name__}.evaluate() returned no 'primary' metric "
                               f"(got {sorted(raw)})")
            metrics = {k: float(v) for k, v in raw.items()}
            log.info("eval at step %d (%.1f s%s): %s", self.step, time.perf_counter() - t0,
                     ", EMA weights" if self.ema is not None else "",
                     " ".join(f"{k}={v:.4g}" for k, v in metrics.items()))
            if self.writer is not None:
                for k, v in metrics.items():
                    self.writer.add_scalar(f"val/{k}", v, self.step)
                for name, img in images.items():
                    img = np.asarray(img)
                    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (1, 3, 4):
                        raise ValueError(f"image {name!r}: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
                    self.writer.add_image(f"val/{name}", img, self.step, dataformats="HWC")
                self.writer.flush()
        metrics = D.broadcast_object(metrics)
        assert metrics is not None
        self.metrics = metrics
        primary = metrics["primary"]
        if math.isnan(primary):
            log.warning("step %d: the primary metric is NaN; best.pt is not updated", self.step)
            is_best = False
        elif self.best_metric is None:
            is_best = True
        else:
            is_best = primary > self.best_metric if self.task.primary_higher_is_better else primary < self.best_metric
        if is_best:
            self.best_metric, self.best_step = primary, self.step
        if self.dist.is_main:
            atomic_write_text(json.dumps({"step": self.step, "metrics": metrics, "best_metric": self.best_metric,
                                          "best_step": self.best_step}, indent=2) + "\n",
                              self.out_dir / "metrics.json")
        return is_best

    def _state(self) -> Dict[str, Any]:
        """The checkpoint dict (collective: every rank contributes its RNG state and parameter hash)."""
        rngs = D.all_gather_object(capture_rng(self.device))
        hashes = D.all_gather_object(parameters_hash(self.model))
        if len(set(hashes)) != 1:
            raise RuntimeError(f"step {self.step}: the DDP replicas hold different weights (hashes {hashes})")
        return {
            "format_version": FORMAT_VERSION,
            "step": self.step,
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict() if self.ema is not None else None,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "rng": rngs,
            "best_metric": self.best_metric,
            "best_step": self.best_step,
            "metrics": dict(self.metrics),
            "config": self.config,
            "config_hash": self.run_hash,
            "world_size": self.dist.world_size,
            "replica_hashes": hashes,
        }

    def _save(self, last: bool, best: bool) -> None:
        state = self._state()
        if self.dist.is_main:
            t0 = time.perf_counter()
            if best:
                atomic_save(state, self.best_path)
            if last:
                atomic_save(state, self.last_path)
            log.info("step %d: wrote %s (%.2f s)", self.step,
                     " and ".join(p.name for p, w in ((self.best_path, best), (self.last_path, last)) if w),
                     time.perf_counter() - t0)
        D.barrier()
