"""Point-cloud hygiene shared by dataset readers and the robot runtime (numpy only)."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["MISSING_INTENSITY", "PointDropCounts", "clean_points", "with_intensity"]

#: Intensity given to the points of an ``(N, 3)`` x, y, z cloud (drivers and PCD files without an intensity
#: field): the low end of the detector's intensity range.
MISSING_INTENSITY = 0.0

log = logging.getLogger(__name__)


@dataclass
class PointDropCounts:
    """How many points :func:`clean_points` removed, by reason."""

    non_finite: int = 0
    zero_return: int = 0

    @property
    def total(self) -> int:
        return self.non_finite + self.zero_return


def clean_points(points: np.ndarray, source: str = "<points>") -> tuple[np.ndarray, PointDropCounts]:
    """Drop NaN/inf rows and all-zero "no return" rows (x = y = z = 0) from an ``(N, C>=3)`` cloud.

    Returns the kept points (float32, same columns; the input array itself when it is float32 and nothing is
    dropped) and the counts of what was dropped; a non-empty drop is logged at DEBUG level with ``source``.
    Raises ``ValueError`` naming ``source`` on a wrong shape.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"{source}: expected an (N, C>=3) point array, got shape {pts.shape}")
    pts = pts.astype(np.float32, copy=False)
    finite = np.isfinite(pts[:, 0])  # column by column: 1-D passes are far cheaper than (N, C) axis reductions
    for k in range(1, pts.shape[1]):
        finite &= np.isfinite(pts[:, k])
    zero = (pts[:, 0] == 0.0) & (pts[:, 1] == 0.0) & (pts[:, 2] == 0.0) & finite
    n_bad, n_zero = len(pts) - int(np.count_nonzero(finite)), int(np.count_nonzero(zero))
    counts = PointDropCounts(non_finite=n_bad, zero_return=n_zero)
    if not counts.total:
        return pts, counts  # nothing to drop: no copy
    log.debug("%s: dropped %d non-finite and %d zero-return points", source, counts.non_finite, counts.zero_return)
    return pts[finite & ~zero], counts


def with_intensity(points: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(N, 4)`` float32 x, y, z, intensity from an ``(N, >=3)`` cloud: the first four columns, or x, y, z with
    :data:`MISSING_INTENSITY` appended when there are only three; the flag says whether it was appended."""
    if points.shape[1] >= 4:
        return (points if points.shape[1] == 4 else np.ascontiguousarray(points[:, :4])), False
    out = np.empty((len(points), 4), dtype=np.float32)
    out[:, :3] = points
    out[:, 3] = MISSING_INTENSITY
    return out, True
