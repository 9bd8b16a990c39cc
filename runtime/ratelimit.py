"""Rate-limited warnings for per-frame conditions: the first occurrence of each key and every ``every``-th after
are logged at WARNING, the others at DEBUG, with the running count in the message. One rule for the whole runtime
(the pipeline's skips, the tracker's dropped sweeps and detections)."""
from __future__ import annotations

import logging
import threading
from collections import Counter
from typing import Any, Hashable

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    """Counts events by key and logs them rate-limited to ``logger``.

    ``log(key, msg, *args)`` -> the key's count after this event; the message gets ``" (<name>, <n> times)"``.
    """

    def __init__(self, logger: logging.Logger, every: int = 100) -> None:
        self.logger, self.every = logger, int(every)
        self.counts: Counter = Counter()
        self._lock = threading.Lock()

    def level(self, n: int) -> int:
        """WARNING for the first and every ``every``-th occurrence, else DEBUG."""
        return logging.WARNING if n == 1 or n % self.every == 0 else logging.DEBUG

    def log(self, key: Hashable, msg: str, *args: Any, name: str | None = None) -> int:
        with self._lock:
            self.counts[key] += 1
            n = self.counts[key]
        self.logger.log(self.level(n), msg + " (%s, %d times)", *args, name if name is not None else key, n)
        return n

    def reset(self) -> None:
        with self._lock:
            self.counts.clear()
