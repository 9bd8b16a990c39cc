"""The range and choice checks of every configuration schema (``configs.schema`` and :mod:`runtime.config`).

Each raises ``ValueError`` with the full dotted key first, e.g. ``runtime.tracker.n_init=0: must be >= 1``.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

__all__ = ["fail", "check_choice", "check_len", "check_range"]


def fail(key: str, value: Any, why: str) -> None:
    """Raise ``ValueError("<key>=<value>: <why>")``."""
    raise ValueError(f"{key}={value!r}: {why}")


def check_choice(key: str, value: Any, choices: Sequence[str]) -> None:
    """``value`` must be one of ``choices``."""
    if value not in choices:
        fail(key, value, f"expected one of {list(choices)}")


def check_len(key: str, value: Sequence[Any], n: int) -> None:
    """``value`` must hold ``n`` items."""
    if len(value) != n:
        fail(key, list(value), f"expected {n} values, got {len(value)}")


def check_range(key: str, value: float, lo: Optional[float] = None, hi: Optional[float] = None,
                lo_open: bool = False, hi_open: bool = False) -> None:
    """``lo <= value <= hi`` (``<`` with ``lo_open`` / ``hi_open``); a bound of None is not checked."""
    if lo is not None and (value < lo or (lo_open and value == lo)):
        fail(key, value, f"must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        fail(key, value, f"must be {'<' if hi_open else '<='} {hi}")
