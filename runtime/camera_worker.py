"""The asynchronous camera branch: YOLO + 2D-to-3D conversion on its own thread, never waited for.

:class:`CameraWorker` runs one job at a time on a daemon thread. Jobs come through a bounded queue: when it is
full, the oldest pending job is dropped (counted) so the newest images win. Each finished job leaves a
:class:`CameraResult` (boxes in the LiDAR frame *at the images' time*, with that time and pose); the LiDAR side
calls :meth:`CameraWorker.take_newest` once per sweep and never blocks. A job that raises is counted by exception
type and logged once per type (with traceback); a job that stalls only makes the queue drop and the results late.

Thread model: onnxruntime releases the GIL, so the worker's detector runs beside the LiDAR detector on another
core; set ``runtime.onnx.intra_op_threads`` so the two sessions do not oversubscribe the CPU (1 each on 2 cores).
"""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .conversion import ConversionResult

__all__ = ["CameraJob", "CameraResult", "CameraWorker"]

logger = logging.getLogger(__name__)


@dataclass
class CameraJob:
    """Images of some cameras taken at one time.

    Attributes:
        timestamp: the images' time (s, the LiDAR clock).
        pose: ``T_world_from_lidar`` (4 x 4) at ``timestamp``.
        cams: rig indices of the cameras in ``images`` / ``depths``.
        images: ``(H, W, 3)`` uint8 RGB per camera in ``cams``.
        depths: aligned ``(H, W)`` uint16 depth (mm) per camera in ``cams``.
        submitted: ``time.perf_counter()`` at submission (s).
    """

    timestamp: float
    pose: np.ndarray
    cams: list[int]
    images: list[np.ndarray]
    depths: list[np.ndarray | None]
    submitted: float = 0.0


@dataclass
class CameraResult:
    """What one job produced: lifted boxes in the LiDAR frame at ``timestamp`` (pose ``pose``).

    Attributes:
        timestamp, pose: copied from the job.
        conversion: the camera boxes (``boxes`` LiDAR frame at ``timestamp``, ``camera_index`` into the rig).
        latency_ms: ``det2d`` and ``conversion`` ms, and ``queue`` (submission to start) ms.
    """

    timestamp: float
    pose: np.ndarray
    conversion: ConversionResult
    latency_ms: dict[str, float] = field(default_factory=dict)


#: Counters of :attr:`CameraWorker.stats`.
STAT_KEYS = ("submitted", "dropped", "completed", "superseded", "errors")


class CameraWorker:
    """A daemon thread that runs ``process(job)`` for each submitted :class:`CameraJob`.

    Args:
        process: the camera branch (detector + conversion) of one job; may raise (counted, logged once per type).
        queue_size: pending jobs kept (>= 1); submitting to a full queue drops the oldest pending job.
        name: thread name.
    """

    def __init__(self, process: Callable[[CameraJob], CameraResult], queue_size: int = 1,
                 name: str = "camera-worker") -> None:
        if int(queue_size) < 1:
            raise ValueError(f"CameraWorker: queue_size must be >= 1, got {queue_size!r}")
        self._process = process
        self._pending: deque[CameraJob] = deque()
        self._queue_size = int(queue_size)
        self._results: deque[CameraResult] = deque()
        self._cond = threading.Condition()
        self._stop = False
        self._busy = False
        self.stats: Counter[str] = Counter({k: 0 for k in STAT_KEYS})
        self.error_kinds: Counter[str] = Counter()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------------------------------- producer side
    def submit(self, job: CameraJob) -> None:
        """Queue ``job`` (never blocks); the oldest pending job is dropped (counted) when the queue is full."""
        job.submitted = time.perf_counter()
        with self._cond:
            if self._stop:
                return
            while len(self._pending) >= self._queue_size:
                self._pending.popleft()
                self.stats["dropped"] += 1
            self._pending.append(job)
            self.stats["submitted"] += 1
            self._cond.notify()

    def take_newest(self) -> CameraResult | None:
        """The newest finished result not taken yet (older untaken ones are discarded, counted as
        ``superseded``), or ``None``; never blocks."""
        with self._cond:
            if not self._results:
                return None
            newest = self._results.pop()
            self.stats["superseded"] += len(self._results)
            self._results.clear()
            return newest

    def wait_idle(self, timeout: float) -> bool:
        """Block until no job runs or is pending (tests, shutdown); ``False`` when ``timeout`` (s) ran out."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._busy or self._pending:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def close(self, timeout: float = 2.0) -> None:
        """Stop the thread: pending jobs are dropped; a running job is given ``timeout`` seconds to finish (a
        stalled one is left behind: the thread is a daemon)."""
        with self._cond:
            self._stop = True
            self.stats["dropped"] += len(self._pending)
            self._pending.clear()
            self._cond.notify_all()
        self._thread.join(timeout)
        if self._thread.is_alive():
            logger.warning("camera worker: a job is still running after %.1f s at close: left behind", timeout)

    # ---------------------------------------------------------------------------------------- worker side
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                job = self._pending.popleft()
                self._busy = True
            result = self._run_one(job)
            with self._cond:
                self._busy = False
                if result is not None:
                    self._results.append(result)
                    self.stats["completed"] += 1
                self._cond.notify_all()

    def _run_one(self, job: CameraJob) -> CameraResult | None:
        queued_ms = (time.perf_counter() - job.submitted) * 1e3
        try:
            result = self._process(job)
        except Exception as exc:  # a camera failure must never reach the LiDAR side; counted by kind
            kind = type(exc).__name__
            with self._cond:
                self.stats["errors"] += 1
                self.error_kinds[kind] += 1
                first = self.error_kinds[kind] == 1
            if first:
                logger.exception("camera worker: the camera branch raised %s (logged once per kind; counted in "
                                 "camera_stats()['error_kinds'])", kind)
            return None
        result.latency_ms["queue"] = queued_ms
        return result
