"""Colours shared by every view of the pipeline's output (BEV images, ROS 1 and ROS 2 markers)."""
from __future__ import annotations

import colorsys

__all__ = ["id_rgb"]


def id_rgb(track_id: int) -> tuple[float, float, float]:
    """A distinct, stable colour per track id (golden-ratio hue steps), RGB in [0, 1]."""
    return colorsys.hsv_to_rgb((int(track_id) * 0.618033988749895) % 1.0, 0.85, 1.0)
