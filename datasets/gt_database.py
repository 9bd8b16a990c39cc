"""Ground-truth database for GT sampling ("copy-paste" of labelled pedestrians between scenes), numpy only.

Every positive box (not ``ignore``, class in ``classes``, at least ``min_points`` LiDAR points inside) of every
sample is stored with:

* its points, ``(n, 4)`` float32 ``x, y, z, intensity``, with ``x, y, z`` **relative to the box centre** in the
  axes of the source LiDAR frame (translated, *not* rotated: adding the box centre gives the points back in the
  source LiDAR frame, and the side of the person facing the sensor stays encoded in the point pattern);
* the box itself ``(x, y, z, l, w, h, yaw)`` in the source LiDAR frame (project convention, z at the centre,
  see :mod:`runtime.boxes`);
* metadata: class, track id, source sequence and frame id, point count.

All objects share one concatenated point array indexed by ``offsets`` (object ``i`` owns rows
``offsets[i]:offsets[i + 1]``). On disk it is a single ``.npz`` (no pickled objects: strings are fixed-width
unicode arrays) plus a human-readable ``.json`` index next to it (same stem). Building iterates the samples and
their boxes in the given order and saving writes the zip members with a fixed timestamp, so the same input
gives byte-identical files.
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from datasets.augment_config import AugmentConfig
from datasets.sample import POSITIVE_CLASS, Sample
from runtime.boxes import as_boxes, points_in_boxes

__all__ = ["GTDatabase", "build_gt_database", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_ARRAYS = ("points", "offsets", "boxes", "classes", "track_ids", "sequences", "frame_ids")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed member timestamp: byte-identical files for identical content


@dataclass(eq=False)
class GTDatabase:
    """Objects for GT sampling.

    Attributes:
        points: ``(P, 4)`` float32, xyz relative to the owning box's centre (source LiDAR-frame axes, metres),
            then intensity.
        offsets: ``(K + 1,)`` int64, object ``i``'s points are ``points[offsets[i]:offsets[i + 1]]``.
        boxes: ``(K, 7)`` float64, each box where it was labelled (source LiDAR frame, z at the centre).
        classes, sequences, frame_ids: ``(K,)`` str.
        track_ids: ``(K,)`` int64 (-1 when unknown).
    """

    points: np.ndarray
    offsets: np.ndarray
    boxes: np.ndarray
    classes: np.ndarray
    track_ids: np.ndarray
    sequences: np.ndarray
    frame_ids: np.ndarray

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float32).reshape(-1, 4)
        self.offsets = np.asarray(self.offsets, dtype=np.int64).reshape(-1)
        self.boxes = as_boxes(self.boxes, "GTDatabase.boxes")
        k = len(self.boxes)
        self.classes = np.asarray(self.classes, dtype=str).reshape(-1)
        self.track_ids = np.asarray(self.track_ids, dtype=np.int64).reshape(-1)
        self.sequences = np.asarray(self.sequences, dtype=str).reshape(-1)
        self.frame_ids = np.asarray(self.frame_ids, dtype=str).reshape(-1)
        if len(self.offsets) != k + 1 or self.offsets[0] != 0 or self.offsets[-1] != len(self.points) \
                or np.any(np.diff(self.offsets) < 0):
            raise ValueError(f"GTDatabase.offsets: expected {k + 1} non-decreasing values from 0 to "
                             f"{len(self.points)}, got {self.offsets[:3]}... (len {len(self.offsets)})")
        for name in ("classes", "track_ids", "sequences", "frame_ids"):
            if len(getattr(self, name)) != k:
                raise ValueError(f"GTDatabase.{name}: expected {k} values, got {len(getattr(self, name))}")

    @classmethod
    def empty(cls) -> "GTDatabase":
        """A database without objects."""
        return cls(points=np.zeros((0, 4), np.float32), offsets=np.zeros(1, np.int64), boxes=np.zeros((0, 7)),
                   classes=np.zeros(0, str), track_ids=np.zeros(0, np.int64), sequences=np.zeros(0, str),
                   frame_ids=np.zeros(0, str))

    def __len__(self) -> int:
        return len(self.boxes)

    @property
    def num_points(self) -> np.ndarray:
        """``(K,)`` int64 point count of each object."""
        return np.diff(self.offsets)

    def relative_points(self, i: int) -> np.ndarray:
        """Object ``i``'s points ``(n, 4)`` float32 relative to its box centre (a copy)."""
        return self.points[self.offsets[i]: self.offsets[i + 1]].copy()

    def object_points(self, i: int) -> np.ndarray:
        """Object ``i``'s points ``(n, 4)`` float32 at its stored location (source LiDAR frame, metres)."""
        rel = self.points[self.offsets[i]: self.offsets[i + 1]]
        out = rel.copy()
        out[:, :3] = (rel[:, :3].astype(np.float64) + self.boxes[i, :3]).astype(np.float32)
        return out

    def select(self, index: np.ndarray) -> "GTDatabase":
        """A subset (boolean mask or index array), in the order given."""
        idx = np.arange(len(self))[index]
        counts = self.num_points[idx]
        pts = [self.points[self.offsets[i]: self.offsets[i + 1]] for i in idx]
        return GTDatabase(points=np.concatenate(pts) if pts else np.zeros((0, 4), np.float32),
                          offsets=np.concatenate([[0], np.cumsum(counts)]), boxes=self.boxes[idx],
                          classes=self.classes[idx], track_ids=self.track_ids[idx],
                          sequences=self.sequences[idx], frame_ids=self.frame_ids[idx])

    def index(self) -> list[dict[str, Any]]:
        """One JSON-able dict per object (what the ``.json`` index holds)."""
        return [{"index": i, "class": str(self.classes[i]), "sequence": str(self.sequences[i]),
                 "frame_id": str(self.frame_ids[i]), "track_id": int(self.track_ids[i]),
                 "num_points": int(self.num_points[i]), "offset": int(self.offsets[i]),
                 "box": [float(v) for v in self.boxes[i]]} for i in range(len(self))]

    # --------------------------------------------------------------------------------------------- disk
    @staticmethod
    def index_path(path: str | Path) -> Path:
        """The ``.json`` index next to the ``.npz`` at ``path``."""
        return Path(path).with_suffix(".json")

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``, suffix added when missing) and its ``.json`` index; returns the npz path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
            for name in _ARRAYS:
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(getattr(self, name)), allow_pickle=False)
                zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), buf.getvalue())
        index = {"format_version": FORMAT_VERSION, "npz": path.name, "num_objects": len(self),
                 "num_points": int(len(self.points)),
                 "points_frame": "xyz relative to the box centre, source LiDAR-frame axes (m); then intensity",
                 "objects": self.index()}
        self.index_path(path).write_text(json.dumps(index, indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> "GTDatabase":
        """Read a database written by :meth:`save` (the ``.npz`` alone is sufficient)."""
        path = Path(path)
        with np.load(path, allow_pickle=False) as data:
            missing = [n for n in _ARRAYS if n not in data.files]
            if missing:
                raise ValueError(f"{path}: not a GT database, missing arrays {missing}")
            return cls(**{n: data[n] for n in _ARRAYS})


def build_gt_database(samples: Iterable[Sample], min_points: int | None = None,
                      classes: Sequence[str] = (POSITIVE_CLASS,)) -> GTDatabase:
    """Collect every positive box of ``samples`` with its points.

    Args:
        samples: iterated once, in order (the database order follows it, box order within a sample too).
        min_points: minimum number of points inside a box (faces inclusive) to be stored;
            ``None`` uses :attr:`AugmentConfig.gt_min_points`.
        classes: classes stored (ignore boxes are never stored, whatever their class).
    Returns:
        The database (points relative to each box centre, see :class:`GTDatabase`).
    """
    if min_points is None:
        min_points = AugmentConfig().gt_min_points
    wanted = set(classes)
    pts_list: list[np.ndarray] = []
    boxes_list: list[np.ndarray] = []
    meta: list[tuple[str, int, str, str]] = []
    for sample in samples:
        b = sample.boxes
        pts = np.asarray(sample.points, dtype=np.float32).reshape(-1, 4)
        for j in range(len(b)):
            if b.ignore[j] or str(b.classes[j]) not in wanted:
                continue
            box = b.boxes[j]
            inside = points_in_boxes(pts, box[None])[:, 0]
            if int(inside.sum()) < min_points:
                continue
            rel = pts[inside].copy()
            rel[:, :3] = (pts[inside, :3].astype(np.float64) - box[:3]).astype(np.float32)
            pts_list.append(rel)
            boxes_list.append(box.copy())
            meta.append((str(b.classes[j]), int(b.track_ids[j]), str(sample.sequence), str(sample.frame_id)))
    if not boxes_list:
        return GTDatabase.empty()
    counts = [len(p) for p in pts_list]
    return GTDatabase(points=np.concatenate(pts_list), offsets=np.concatenate([[0], np.cumsum(counts)]),
                      boxes=np.stack(boxes_list), classes=[m[0] for m in meta], track_ids=[m[1] for m in meta],
                      sequences=[m[2] for m in meta], frame_ids=[m[3] for m in meta])
