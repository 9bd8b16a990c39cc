"""Replay frames through a :class:`runtime.pipeline.Pipeline` at the sensors' own pace (wall clock).

:func:`paced_replay` plays a recorded list of :class:`runtime.pipeline.Frame` as a live LiDAR would: sweep ``i``
*arrives* at wall time ``(t_i - t_0) / speed`` after the start. The loop always takes the newest sweep that has
arrived; sweeps that arrived while the pipeline was busy with another are **dropped** (as a driver with a
one-slot buffer would). Each processed sweep's **latency** is from its arrival to the tracks coming out
(sensor timestamp -> tracks, with no driver delay); an output later than one sweep period is **late**.

Use it to check real time on the robot's own CPU before the robot drives: ``summary()`` gives the achieved output
rate, dropped and late sweeps, latency p50 / p95 / p99 and the CPU used (process time / wall time, in cores).
"""
from __future__ import annotations

import bisect
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .pipeline import Frame, Pipeline

__all__ = ["PacedOutput", "PacedRun", "paced_replay"]


@dataclass
class PacedOutput:
    """One processed sweep.

    Attributes:
        index: the sweep's index in the replayed list.
        arrival_s, done_s: wall seconds after the start when it arrived and when its tracks came out.
        tracks: what :meth:`Pipeline.step` returned (world frame).
        fused_boxes, fused_scores: the fused detections of that step (LiDAR frame of the sweep).
    """

    index: int
    arrival_s: float
    done_s: float
    tracks: np.ndarray
    fused_boxes: np.ndarray
    fused_scores: np.ndarray

    @property
    def latency_ms(self) -> float:
        return (self.done_s - self.arrival_s) * 1e3


@dataclass
class PacedRun:
    """Everything a paced replay produced (see the module docstring)."""

    n_frames: int
    period_s: float
    wall_s: float
    cpu_s: float
    outputs: list[PacedOutput] = field(default_factory=list)
    dropped: list[int] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """``output_hz``, ``frames``, ``processed``, ``dropped``, ``late`` (latency > one period),
        ``latency_ms`` ``{p50, p95, p99, max}``, ``cpu_cores`` (process CPU s / wall s) and ``wall_s``."""
        lat = np.asarray([o.latency_ms for o in self.outputs]) if self.outputs else np.full(1, np.nan)
        return {"frames": self.n_frames, "processed": len(self.outputs), "dropped": len(self.dropped),
                "late": int(np.sum(lat > self.period_s * 1e3)), "output_hz": len(self.outputs) / self.wall_s,
                "latency_ms": {q: float(np.percentile(lat, p)) for q, p in (("p50", 50), ("p95", 95), ("p99", 99))}
                | {"max": float(np.max(lat))},
                "cpu_cores": self.cpu_s / self.wall_s, "wall_s": self.wall_s}


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def paced_replay(pipeline: Pipeline, frames: Sequence[Frame], speed: float = 1.0,
                 on_output: Callable[[PacedOutput], None] | None = None) -> PacedRun:
    """Play ``frames`` (timestamps increasing, s) through ``pipeline`` at ``speed`` x their own rate.

    Args:
        pipeline: stepped once per processed sweep (its state carries over: reset it first if needed).
        frames: the recording; the first frame arrives at once.
        speed: 1.0 = real time.
        on_output: called after each processed sweep (keep it cheap: it runs inside the timed loop).
    Returns:
        A :class:`PacedRun`; dropped sweeps never reach the pipeline.
    Raises:
        ValueError: no frame, ``speed <= 0`` or timestamps that do not increase.
    """
    if not frames:
        raise ValueError("paced_replay: no frame")
    if not speed > 0:
        raise ValueError(f"paced_replay: speed must be > 0, got {speed!r}")
    ts = np.asarray([f.timestamp for f in frames], dtype=np.float64)
    if np.any(np.diff(ts) <= 0):
        raise ValueError("paced_replay: frame timestamps must increase")
    arrivals = list((ts - ts[0]) / speed)
    period = float(np.median(np.diff(ts))) / speed if len(ts) > 1 else 0.1
    run = PacedRun(n_frames=len(frames), period_s=period, wall_s=0.0, cpu_s=0.0)
    start, cpu0, last = time.perf_counter(), _cpu_seconds(), -1
    while last < len(frames) - 1:
        now = time.perf_counter() - start
        j = bisect.bisect_right(arrivals, now) - 1
        if j <= last:
            time.sleep(max(arrivals[last + 1] - now, 0.0))
            continue
        run.dropped.extend(range(last + 1, j))
        tracks = pipeline.step(frames[j])
        res = pipeline.last
        out = PacedOutput(j, arrivals[j], time.perf_counter() - start, tracks,
                          res.fusion.boxes if res is not None else np.zeros((0, 7)),
                          res.fusion.scores if res is not None else np.zeros(0))
        run.outputs.append(out)
        if on_output is not None:
            on_output(out)
        last = j
    run.wall_s = max(time.perf_counter() - start, arrivals[-1] + period)
    run.cpu_s = _cpu_seconds() - cpu0
    return run
