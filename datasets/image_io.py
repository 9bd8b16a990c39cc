"""Image files -> arrays, shared by every reader (KITTI, COCO)."""
from __future__ import annotations

import os
from typing import Union

import cv2
import numpy as np

__all__ = ["read_image_rgb"]


def read_image_rgb(path: Union[str, os.PathLike]) -> np.ndarray:
    """An image file -> ``(H, W, 3)`` uint8 RGB (gray and RGBA files are converted); a missing or unreadable
    file is a :class:`FileNotFoundError` naming it."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: missing or not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
