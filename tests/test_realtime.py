"""runtime.realtime.paced_replay: sweeps arrive on the wall clock; a busy pipeline drops, never queues."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from runtime.pipeline import Frame
from runtime.realtime import paced_replay
from runtime.tracker import TRACK_DTYPE


class FakePipeline:
    """Steps take ``cost`` seconds of wall time; records the sweeps it saw."""

    def __init__(self, cost: float) -> None:
        self.cost, self.seen, self.last = cost, [], None

    def step(self, frame: Frame) -> np.ndarray:
        time.sleep(self.cost)
        self.seen.append(frame.timestamp)
        self.last = SimpleNamespace(fusion=SimpleNamespace(boxes=np.zeros((0, 7)), scores=np.zeros(0)))
        return np.zeros(0, TRACK_DTYPE)


def frames(n: int, period: float = 0.1) -> list[Frame]:
    return [Frame(timestamp=100.0 + period * i) for i in range(n)]


def test_a_fast_pipeline_gets_every_sweep_at_the_sensor_rate() -> None:
    pipe = FakePipeline(0.002)
    run = paced_replay(pipe, frames(30), speed=5.0)  # 50 Hz
    s = run.summary()
    assert s["processed"] == 30 and s["dropped"] == 0 and s["late"] == 0
    assert 40 < s["output_hz"] < 52 and s["latency_ms"]["p95"] < 15.0
    assert run.wall_s >= 29 * 0.02


def test_a_slow_pipeline_drops_the_sweeps_that_arrived_meanwhile() -> None:
    pipe = FakePipeline(0.045)  # 45 ms per step at a 20 ms period: about every other sweep is lost
    run = paced_replay(pipe, frames(40), speed=5.0)
    s = run.summary()
    assert s["processed"] + s["dropped"] == 40 and s["dropped"] >= 15
    assert [o.index for o in run.outputs] == sorted(o.index for o in run.outputs)
    assert set(run.dropped).isdisjoint(o.index for o in run.outputs)
    assert s["late"] >= 1 and s["latency_ms"]["p50"] >= 45.0  # processing alone exceeds one period
    assert pipe.seen == [100.0 + 0.1 * o.index for o in run.outputs]


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="no frame"):
        paced_replay(FakePipeline(0.0), [])
    with pytest.raises(ValueError, match="increase"):
        paced_replay(FakePipeline(0.0), [Frame(timestamp=1.0), Frame(timestamp=1.0)])
    with pytest.raises(ValueError, match="speed"):
        paced_replay(FakePipeline(0.0), frames(2), speed=0.0)
