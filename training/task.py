"""What a detector plugs into the generic :class:`training.trainer.Trainer`: the :class:`Task` interface.

The trainer owns everything that is the same for every detector (optimiser, schedule, devices, DDP, data
order, logging, evaluation cadence, checkpoints, resume); a task owns what differs: the network, the data,
the loss and the metrics. One training loop serves TANet-ped and both YOLO variants.

Contract (all methods are called on every rank unless noted):

* :meth:`Task.build_model` returns a fresh, randomly initialised ``nn.Module`` (on the CPU; the trainer
  moves it). Called once per process after the RNGs are seeded.
* :meth:`Task.train_dataset` / :meth:`Task.val_dataset` return map-style ``torch.utils.data.Dataset`` s.
  The trainer seeds python's ``random``, numpy's global RNG and torch per *sample* (from the root seed, the
  epoch and the index) around each ``__getitem__``, so random augmentations drawn from those global RNGs are
  reproducible whatever ``num_workers`` is and after a resume. A dataset with its own generator object is
  not covered by this. ``val_dataset`` is built on rank 0 only.
* :meth:`Task.collate` turns a list of samples into a batch (default: ``default_collate``).
* :meth:`Task.to_device` moves a batch (default: every tensor inside dicts / lists / tuples). The trainer
  calls it, so :meth:`loss`, :meth:`evaluate` and :meth:`images_for_tensorboard` see batches on the model's
  device.
* :meth:`Task.loss` runs the model (possibly DDP-wrapped: call ``model(...)``, never ``model.module``) on a
  training batch and returns ``(total_loss, logs)``; ``total_loss`` is the scalar that is back-propagated,
  ``logs`` maps names to scalars (floats or 0-d tensors, detached or not) averaged into TensorBoard.
* :meth:`Task.evaluate` (rank 0 only, model in ``eval()`` mode, under ``torch.no_grad()``, RNG state
  preserved) returns metrics; ``metrics["primary"]`` picks ``best.pt`` (higher is better unless
  :attr:`Task.primary_higher_is_better` is False). A NaN primary never counts as a new best.
* :meth:`Task.images_for_tensorboard` (optional, rank 0, after :meth:`evaluate`, on the first validation
  batch) returns ``name -> HWC uint8`` arrays.
* :meth:`Task.parameter_groups` (optional) returns optimiser parameter groups, e.g. no weight decay on
  biases and norms; default: one group with every trainable parameter.
* :meth:`Task.data_folders` (optional, rank 0, after the datasets are built) names the folders the train / val
  data is read from; the trainer records their data manifest hashes in ``<run folder>/data_manifest.json``.
"""
from __future__ import annotations

import abc
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, default_collate

from training.workers import single_threaded_opencv_for_fork

__all__ = ["Task", "Scalar", "DeviceLoader", "move_to_device"]

#: A logged value: a python number or a 0-d tensor.
Scalar = Union[float, int, torch.Tensor]


def move_to_device(batch: Any, device: torch.device, non_blocking: bool = False) -> Any:
    """Every tensor in ``batch`` (nested dicts, lists, tuples, namedtuples) moved to ``device``."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=non_blocking)
    if isinstance(batch, Mapping):
        return type(batch)({k: move_to_device(v, device, non_blocking) for k, v in batch.items()})  # type: ignore[call-arg]
    if isinstance(batch, tuple) and hasattr(batch, "_fields"):  # namedtuple
        return type(batch)(*(move_to_device(v, device, non_blocking) for v in batch))
    if isinstance(batch, (list, tuple)):
        return type(batch)(move_to_device(v, device, non_blocking) for v in batch)
    return batch


class Task(abc.ABC):
    """A detector (or the toy regression) as the trainer sees it. See the module docstring."""

    #: Name used in logs (the registry name, e.g. ``tanet_ped``).
    name: str = "task"
    #: Direction of ``metrics["primary"]``.
    primary_higher_is_better: bool = True

    @abc.abstractmethod
    def build_model(self) -> nn.Module:
        """A freshly initialised model."""

    @abc.abstractmethod
    def train_dataset(self) -> Dataset:
        """The training samples (map-style)."""

    @abc.abstractmethod
    def val_dataset(self) -> Dataset:
        """The validation samples (map-style), iterated in order by :meth:`evaluate`."""

    def collate(self, batch: List[Any]) -> Any:
        """A list of samples as one batch."""
        return default_collate(batch)

    def to_device(self, batch: Any, device: torch.device) -> Any:
        """``batch`` on ``device``."""
        return move_to_device(batch, device, non_blocking=device.type == "cuda")

    @abc.abstractmethod
    def loss(self, model: nn.Module, batch: Any) -> Tuple[torch.Tensor, Dict[str, Scalar]]:
        """``(total loss to back-propagate, scalar logs)`` of ``model`` on a training batch."""

    @abc.abstractmethod
    def evaluate(self, model: nn.Module, loader: Iterable[Any]) -> Dict[str, float]:
        """Metrics over the validation set; must contain ``"primary"``.

        ``loader`` yields collated batches already on the model's device; ``loader.dataset`` is the
        validation dataset (for per-frame ground truth that is not in the batches).
        """

    def images_for_tensorboard(self, model: nn.Module, batch: Any) -> Dict[str, np.ndarray]:
        """Optional visualisations, ``name -> (H, W, 3) uint8``; default none."""
        return {}

    def parameter_groups(self, model: nn.Module) -> Union[Iterable[nn.Parameter], List[Dict[str, Any]]]:
        """What the optimiser updates (``torch.optim`` ``params`` argument); default all trainable ones."""
        return [p for p in model.parameters() if p.requires_grad]

    def data_folders(self) -> Dict[str, Optional[Path]]:
        """Split (``train``, ``val``) -> the folder its data is read from, None where it is no single folder;
        default none known (nothing is recorded)."""
        return {}


class DeviceLoader:
    """A ``DataLoader`` whose batches come out on ``device`` (moved by ``task.to_device``)."""

    def __init__(self, loader: DataLoader, task: Task, device: torch.device) -> None:
        self.loader, self.task, self.device = loader, task, device

    @property
    def dataset(self) -> Dataset:
        """The dataset behind the loader."""
        return self.loader.dataset

    def __len__(self) -> int:
        return len(self.loader)

    def __iter__(self) -> Any:
        with single_threaded_opencv_for_fork():  # the workers fork here
            batches = iter(self.loader)
        for batch in batches:
            yield self.task.to_device(batch, self.device)
