"""Checkpoint files that survive a crash at any instant, RNG state capture, config and weight hashes.

:func:`atomic_save` writes to a temporary file in the destination folder, ``fsync``s it, ``os.replace``s it
over the destination and ``fsync``s the folder: a reader (or a rerun after ``kill -9`` / a power cut) sees
either the complete previous file or the complete new one, never a torn one. A kill during the write leaves
only a ``.<name>.tmp.<pid>`` file behind, which :func:`remove_stale_temporaries` deletes on the next start.

A checkpoint is a plain dict (see :data:`CHECKPOINT_KEYS`) readable with ``torch.load(..., weights_only=True)``:
tensors, numbers, strings, lists and dicts only (the numpy RNG state is stored as a list of ints).
"""
from __future__ import annotations

import hashlib
import json
import logging
import io
import os
import random
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional, Union

import numpy as np
import torch
from torch import nn

__all__ = ["FORMAT_VERSION", "CHECKPOINT_KEYS", "RUN_HASH_EXCLUDE", "RUN_HASH_NEUTRAL", "atomic_save", "atomic_write_text",
           "load_checkpoint", "remove_stale_temporaries", "config_hash", "capture_rng", "restore_rng",
           "seed_everything", "parameters_hash", "inference_weights"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
#: What :class:`training.trainer.Trainer` stores in ``last.pt`` / ``best.pt``.
CHECKPOINT_KEYS = ("format_version", "step", "model", "ema", "optimizer", "scheduler", "scaler", "rng", "best_metric",
                   "best_step", "metrics", "config", "config_hash", "world_size", "replica_hashes")
#: Keys (dotted) left out of the run hash: where things are and how the run is watched, not what is trained.
#: Changing them keeps the run folder, so a run can be resumed from another machine or data location. The
#: deploy-time sections (``runtime``, ``export``, ``eval``) do not change what is trained either.
RUN_HASH_EXCLUDE = ("work_dir", "data_root", "split", "dataset.root", "dataset.kitti.root", "trainer.run_name",
                    "trainer.resume", "trainer.tensorboard", "trainer.log_every", "trainer.num_workers",
                    "trainer.device", "trainer.sim_to_real_kitti_root", "detector.cache_images_gb", "runtime",
                    "export", "eval")

#: Keys (dotted) added after runs were measured, left out of the run hash while they hold these values, which
#: train exactly as the code did before the key existed (EMA off: nothing averaged, nothing else changes). So a
#: run folder made before the key keeps its hash; any other value enters the hash as usual.
RUN_HASH_NEUTRAL: Mapping[str, Any] = {"trainer.ema_decay": 0.0, "trainer.ema_ramp_steps": 2000,
                                       "detector.iou_score_alpha": 0.0, "detector.loss.iou_weight": None}

PathLike = Union[str, os.PathLike]


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp.{os.getpid()}")


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (POSIX); silently skipped where directories cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # e.g. some network file systems refuse fsync on a directory; the replace itself is atomic
    finally:
        os.close(fd)


def _atomic_write(path: PathLike, write: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_save(obj: Any, path: PathLike) -> Path:
    """``torch.save(obj, path)`` so that ``path`` is never seen half-written (see the module docstring).

    The object is serialised in memory first and then written with one plain file write, so a full disk or any
    other I/O failure raises the original ``OSError`` (e.g. ``ENOSPC``), not torch's zip writer's
    "enforce fail ... unexpected pos"; the temporary file is removed and ``path`` keeps its previous content."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    data = buf.getbuffer()
    return _atomic_write(path, lambda f: f.write(data))


def atomic_write_text(text: str, path: PathLike) -> Path:
    """Write a small text file (config, metrics) atomically."""
    return _atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def remove_stale_temporaries(folder: PathLike) -> int:
    """Delete ``.*.tmp.<pid>`` files left by a process killed while writing; returns how many."""
    n = 0
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    for p in folder.glob(".*.tmp.*"):
        try:
            p.unlink()
            n += 1
        except FileNotFoundError:
            pass
    if n:
        log.warning("removed %d unfinished checkpoint write(s) in %s", n, folder)
    return n


def load_checkpoint(path: PathLike, map_location: Union[str, torch.device, None] = "cpu") -> Dict[str, Any]:
    """Load a checkpoint written by the trainer (``weights_only``: no code runs while unpickling)."""
    ckpt = torch.load(Path(path), map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or "step" not in ckpt or "model" not in ckpt:
        raise ValueError(f"{path}: not a trainer checkpoint (keys: {sorted(ckpt) if isinstance(ckpt, dict) else type(ckpt)})")
    if ckpt.get("format_version", 0) > FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format {ckpt['format_version']} is newer than this code ({FORMAT_VERSION})")
    return ckpt


def inference_weights(ckpt: Mapping[str, Any]) -> Dict[str, Any]:
    """The ``state_dict`` to evaluate or export from a trainer checkpoint: the EMA weights when the run kept
    them (``trainer.ema_decay > 0``), else the trained weights ``model``."""
    ema = ckpt.get("ema")
    return dict(ema["model"]) if ema else dict(ckpt["model"])


def _drop(config: Mapping[str, Any], dotted: str) -> None:
    head, _, rest = dotted.partition(".")
    if head not in config:
        return
    if rest:
        if isinstance(config[head], Mapping):
            _drop(config[head], rest)  # type: ignore[arg-type]
    else:
        del config[head]  # type: ignore[attr-defined]


def _get(config: Mapping[str, Any], dotted: str) -> Any:
    node: Any = config
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _MISSING
        node = node[part]
    return node


_MISSING = object()


def config_hash(config: Mapping[str, Any], exclude: Iterable[str] = RUN_HASH_EXCLUDE, length: int = 12,
                neutral: Mapping[str, Any] = RUN_HASH_NEUTRAL) -> str:
    """Stable hex hash of a plain (JSON-able) config, ignoring the dotted keys in ``exclude`` and those of
    ``neutral`` that hold their neutral value."""
    cfg = json.loads(json.dumps(config, default=str))  # deep copy, enums and paths as strings
    for key in exclude:
        _drop(cfg, key)
    for key, value in neutral.items():
        if _get(cfg, key) == value:
            _drop(cfg, key)
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(blob).hexdigest()[:length]


def capture_rng(device: Optional[torch.device] = None) -> Dict[str, Any]:
    """The python, numpy and torch (CPU and, if used, this process's CUDA device) RNG states."""
    np_state = np.random.get_state()
    py_version, py_key, py_gauss = random.getstate()
    state: Dict[str, Any] = {
        "python": {"version": py_version, "key": list(py_key), "gauss": py_gauss},
        "numpy": {"key": [int(v) for v in np_state[1]], "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "torch": torch.get_rng_state(),
    }
    if device is not None and device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def restore_rng(state: Mapping[str, Any], device: Optional[torch.device] = None) -> None:
    """Inverse of :func:`capture_rng`."""
    py = state["python"]
    random.setstate((py["version"], tuple(int(v) for v in py["key"]), py["gauss"]))
    n = state["numpy"]
    np.random.set_state(("MT19937", np.asarray(n["key"], dtype=np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    torch.set_rng_state(state["torch"].cpu())
    if device is not None and device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"].cpu(), device)


def seed_everything(seed: int) -> None:
    """Seed python's ``random``, numpy's global RNG and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def parameters_hash(model: nn.Module) -> str:
    """SHA-256 of the parameters (names, dtypes, shapes and bytes), to check that DDP replicas agree.

    Buffers are left out: BatchNorm running statistics legitimately differ between ranks after a step.
    """
    h = hashlib.sha256()
    for name, p in model.named_parameters():
        t = p.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}:{t.dtype}:{tuple(p.shape)};".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())
    return h.hexdigest()
