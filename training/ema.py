"""Exponential moving average (EMA) of a model's weights, the weights a run evaluates and exports.

After every optimiser step ``t`` (1, 2, ...) each floating-point entry of the model's ``state_dict``
(parameters and BatchNorm running statistics) is averaged into the copy::

    d_t = decay * (1 - exp(-t / ramp_steps))           (YOLOv5's ramp: early weights are forgotten fast)
    ema = d_t * ema + (1 - d_t) * weights

and integer entries (BatchNorm's ``num_batches_tracked``) are copied. The average is a pure function of the
sequence of weights, so a resumed run that restores :meth:`ModelEMA.state_dict` continues it bit for bit.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Dict

import torch
from torch import nn

__all__ = ["ModelEMA"]


class ModelEMA:
    """The EMA copy of ``model`` (see the module docstring); :attr:`module` is the averaged model, in eval mode
    and without gradients.

    Args:
        model: the model being trained (not a DDP wrapper); copied at construction.
        decay: asymptotic decay, in [0, 1): the average spans about ``1 / (1 - decay)`` steps.
        ramp_steps: steps over which the decay ramps up (``> 0``).
    """

    def __init__(self, model: nn.Module, decay: float, ramp_steps: float) -> None:
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"ModelEMA: decay must be in [0, 1), got {decay}")
        if ramp_steps <= 0:
            raise ValueError(f"ModelEMA: ramp_steps must be > 0, got {ramp_steps}")
        self.decay, self.ramp_steps = float(decay), float(ramp_steps)
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.updates = 0

    def current_decay(self) -> float:
        """``d_t`` of the next update."""
        return self.decay * (1.0 - math.exp(-(self.updates + 1) / self.ramp_steps))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Average ``model``'s current weights in (call once per optimiser step)."""
        d = self.current_decay()
        src = model.state_dict()
        for name, avg in self.module.state_dict().items():
            new = src[name].detach()
            if avg.dtype.is_floating_point:
                avg.mul_(d).add_(new.to(avg.dtype), alpha=1.0 - d)
            else:
                avg.copy_(new)
        self.updates += 1

    def state_dict(self) -> Dict[str, Any]:
        """``{"model": averaged state_dict, "updates": t}`` (what a checkpoint stores under ``ema``)."""
        return {"model": self.module.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output (strict)."""
        self.module.load_state_dict(state["model"])
        self.updates = int(state["updates"])
