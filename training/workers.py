"""Thread limits of DataLoader worker processes (one home for them; the trainer and :class:`training.task.DeviceLoader`
use it).

On a small CPU the training process's threads and the workers share the cores, so every worker runs one
thread per pool:

* **BLAS / OpenMP** (numpy's OpenBLAS keeps its own pool, whose threads busy-wait between calls; measured on
  the 2-core machine: a worker at ~120 % of a core): :func:`limit_worker_threads`, the ``worker_init_fn``.
* **OpenCV**: ``cv2.setNumThreads`` must *not* be called inside a forked worker once this process has used
  OpenCV's pool: the worker then waits forever for pool threads that did not survive the fork (seen: a YOLO
  run started after OpenCV work in the same process hung in its first batch). Instead
  :func:`single_threaded_opencv_for_fork` shrinks this process's pool to one thread around the moment the
  workers fork (creating the loader's iterator) and restores it afterwards, so each worker starts with one
  OpenCV thread and nothing to tear down.
"""
from __future__ import annotations

import contextlib
import sys
from typing import Iterator

__all__ = ["limit_worker_threads", "single_threaded_opencv_for_fork"]


def limit_worker_threads(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: one BLAS / OpenMP thread in this worker (torch already gives a worker one
    intra-op thread)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


@contextlib.contextmanager
def single_threaded_opencv_for_fork() -> Iterator[None]:
    """Run a block that forks DataLoader workers (``iter(loader)``) with OpenCV's pool at one thread, then give
    this process its thread count back; a no-op when OpenCV is not loaded (a worker that imports it later
    keeps OpenCV's default)."""
    cv2 = sys.modules.get("cv2")
    if cv2 is None:
        yield
        return
    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(n)
