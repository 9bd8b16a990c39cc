"""KITTI readers: the 3D object benchmark, tracking labels and AB3DMOT-style detection files.

Everything returned is in the project's conventions (see :mod:`runtime.boxes` and :mod:`datasets.sample`):
points and 3D boxes in the **LiDAR (Velodyne) frame** (x forward, y left, z up, metres; boxes
``(x, y, z, l, w, h, yaw)`` with z at the box centre), 2D boxes in pixels ``(x1, y1, x2, y2)`` of ``image_2``
(the left colour camera, projection ``P2``). KITTI's camera-frame labels are converted once, here, with
:func:`runtime.boxes.boxes_from_kitti_camera` and the frame's :class:`runtime.calib.KittiCalib`.

Class handling is a table (:data:`DEFAULT_CLASS_MAP`): a KITTI type is ``"positive"`` (kept, trained on),
``"ignore"`` (kept with ``ignore=True``: neither positive nor negative) or ``"drop"`` (removed from the
pedestrian labels). Types missing from the table are dropped. The raw records stay available through
:func:`read_object_labels` / :meth:`KittiObjectDataset.raw_objects`.

Malformed files raise :class:`KittiFormatError` (a ``ValueError``) naming the file and line.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Iterator, Mapping, Sequence

import numpy as np

from datasets.image_io import read_image_rgb
from datasets.sample import Boxes2D, Boxes3D, CameraFrame, Sample
from runtime.boxes import boxes_from_kitti_camera, count_points_in_boxes
from runtime.calib import KittiCalib
from runtime.points import PointDropCounts, clean_points

__all__ = [
    "POSITIVE",
    "IGNORE",
    "DROP",
    "DEFAULT_CLASS_MAP",
    "DETECTION_TYPE_CODES",
    "KITTI_TRACKING_FPS",
    "KittiFormatError",
    "KittiObject",
    "KittiDetections",
    "class_role",
    "read_velodyne",
    "read_image_rgb",
    "read_object_labels",
    "read_tracking_labels",
    "read_detections",
    "objects_to_boxes3d",
    "objects_to_boxes2d",
    "KittiObjectDataset",
    "KittiTrackingSequence",
]

log = logging.getLogger(__name__)

POSITIVE, IGNORE, DROP = "positive", "ignore", "drop"

#: KITTI type -> role for pedestrian detection. Types not listed are dropped.
DEFAULT_CLASS_MAP: Mapping[str, str] = MappingProxyType({
    "Pedestrian": POSITIVE,
    "Person_sitting": IGNORE,
    "Cyclist": IGNORE,
    "DontCare": IGNORE,
    "Car": DROP,
    "Van": DROP,
    "Truck": DROP,
    "Tram": DROP,
    "Misc": DROP,
})

#: Integer type codes used by AB3DMOT's detection files.
DETECTION_TYPE_CODES: Mapping[int, str] = MappingProxyType({1: "Pedestrian", 2: "Car", 3: "Cyclist"})

KITTI_TRACKING_FPS = 10.0  # KITTI raw/tracking sequences are recorded at 10 Hz

# KITTI occlusion state 0 fully visible, 1 partly, 2 largely occluded, 3 unknown -> ratio in [0, 1] (-1 unknown).
_LEVEL_TO_RATIO: Mapping[int, float] = MappingProxyType({0: 0.0, 1: 0.5, 2: 1.0})
_INVALID_COORD = -999.0  # KITTI writes -1000 for DontCare locations
_OBJECT_FIELDS = (15, 16)  # type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]
_TRACKING_FIELDS = (17, 18)  # frame track_id + the object fields
_DETECTION_FIELDS = 15  # frame type x1 y1 x2 y2 score h w l x y z ry alpha
_IMAGE_FILES = {"velodyne": ".bin", "label_2": ".txt", "calib": ".txt", "image_2": ".png"}


class KittiFormatError(ValueError):
    """A KITTI file is malformed; the message names the file (and line where there is one)."""


def class_role(kitti_type: str, class_map: Mapping[str, str] = DEFAULT_CLASS_MAP) -> str:
    """Role of a KITTI type under ``class_map``: ``"positive"``, ``"ignore"`` or ``"drop"`` (unlisted types)."""
    return class_map.get(kitti_type, DROP)


# --------------------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class KittiObject:
    """One KITTI label row, unconverted (rectified camera frame, metres / radians / pixels).

    ``truncated`` is a ratio in [0, 1] for object labels but an integer level 0..2 for tracking labels
    (``source == "tracking"``); ``occluded`` is KITTI's state 0..3 (-1 for DontCare); ``loc`` is the box's
    bottom centre; ``score`` is 1.0 for ground truth; ``frame`` / ``track_id`` are -1 outside tracking.
    """

    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox2d: tuple[float, float, float, float]
    hwl: tuple[float, float, float]
    loc: tuple[float, float, float]
    rot_y: float
    score: float = 1.0
    frame: int = -1
    track_id: int = -1
    source: str = "object"

    @property
    def has_valid_3d(self) -> bool:
        """True when the 3D box is real: finite, positive size and no -1000 placeholder location."""
        vals = np.array([*self.hwl, *self.loc, self.rot_y], dtype=np.float64)
        return bool(np.all(np.isfinite(vals)) and min(self.hwl) > 0 and min(self.loc) > _INVALID_COORD)

    @property
    def truncation_ratio(self) -> float:
        """Truncation in [0, 1] (tracking levels 0, 1, 2 -> 0, 0.5, 1), -1 when unknown."""
        if self.truncated < 0:
            return -1.0
        return _LEVEL_TO_RATIO.get(int(self.truncated), -1.0) if self.source == "tracking" else float(self.truncated)

    @property
    def occlusion_ratio(self) -> float:
        """Occlusion state 0, 1, 2 -> 0, 0.5, 1; 3 (unknown) and -1 -> -1."""
        return _LEVEL_TO_RATIO.get(int(self.occluded), -1.0)


@dataclass
class KittiDetections:
    """Detections of one frame: camera-frame 3D boxes as read, plus ``boxes3d`` in the LiDAR frame when a calib
    was given. Arrays have one row per detection; ``boxes2d`` is ``(N, 4)`` pixels, ``hwl`` / ``loc_rect``
    ``(N, 3)`` metres (bottom centre, rectified camera frame), ``rot_y`` / ``alpha`` ``(N,)`` radians."""

    frame: int
    classes: np.ndarray
    scores: np.ndarray
    boxes2d: np.ndarray
    hwl: np.ndarray
    loc_rect: np.ndarray
    rot_y: np.ndarray
    alpha: np.ndarray
    boxes3d: Boxes3D | None = None

    def __len__(self) -> int:
        return len(self.scores)

    def to_boxes3d(self, calib: KittiCalib) -> Boxes3D:
        """The detections as :class:`Boxes3D` in the LiDAR frame of ``calib`` (scores kept, no track ids)."""
        boxes = boxes_from_kitti_camera(self.hwl, self.loc_rect, self.rot_y, calib.T_lidar_from_rect)
        return Boxes3D.create(boxes=boxes, classes=self.classes, scores=self.scores)

    def to_boxes2d(self) -> Boxes2D:
        """The 2D boxes (pixels of image_2) with classes and scores."""
        return Boxes2D.create(boxes=self.boxes2d, classes=self.classes, scores=self.scores)


# --------------------------------------------------------------------------------------------------- parsing
def _iter_rows(path: Path, n_fields: Sequence[int], sep: str | None = None) -> Iterator[tuple[str, list[str]]]:
    """Yield ``("file:line", tokens)`` for each non-blank line; a wrong field count raises KittiFormatError."""
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        tokens = re.split(sep, line) if sep else line.split()
        where = f"{path}:{lineno}"
        if len(tokens) not in n_fields:
            expected = " or ".join(str(n) for n in n_fields)
            raise KittiFormatError(f"{where}: expected {expected} fields, got {len(tokens)}: {line[:80]!r}")
        yield where, tokens


def _floats(tokens: Sequence[str], where: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError as exc:
        raise KittiFormatError(f"{where}: non-numeric field ({exc})") from None


def _int(token: str, where: str, what: str) -> int:
    try:
        return int(float(token))
    except ValueError:
        raise KittiFormatError(f"{where}: {what} must be an integer, got {token!r}") from None


def _object_from_tokens(tokens: Sequence[str], where: str, frame: int = -1, track_id: int = -1,
                        source: str = "object") -> KittiObject:
    """Build a record from ``type trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]``."""
    v = _floats(tokens[1:], where)
    return KittiObject(type=tokens[0], truncated=v[0], occluded=int(v[1]), alpha=v[2], bbox2d=tuple(v[3:7]),
                       hwl=tuple(v[7:10]), loc=tuple(v[10:13]), rot_y=v[13], score=v[14] if len(v) > 14 else 1.0,
                       frame=frame, track_id=track_id, source=source)


def read_object_labels(path: str | Path) -> list[KittiObject]:
    """All rows of a KITTI object label file (``label_2/NNNNNN.txt``), every class, unconverted."""
    path = Path(path)
    return [_object_from_tokens(tok, where) for where, tok in _iter_rows(path, _OBJECT_FIELDS)]


def read_tracking_labels(path: str | Path) -> dict[int, list[KittiObject]]:
    """A KITTI tracking label file (``label_02/SSSS.txt``) -> ``{frame: [records with track ids]}``.

    Fields: ``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rot_y [score]``; frames
    without any row are absent from the dict.
    """
    path = Path(path)
    frames: dict[int, list[KittiObject]] = {}
    for where, tok in _iter_rows(path, _TRACKING_FIELDS):
        frame, tid = _int(tok[0], where, "frame"), _int(tok[1], where, "track_id")
        frames.setdefault(frame, []).append(_object_from_tokens(tok[2:], where, frame, tid, source="tracking"))
    return frames


def _detection_type(token: str, where: str, type_codes: Mapping[int, str]) -> str:
    try:
        code = int(token)
    except ValueError:
        return token
    if code not in type_codes:
        raise KittiFormatError(f"{where}: unknown detection type code {code} (known: {dict(type_codes)})")
    return type_codes[code]


def _detections_from_rows(frame: int, rows: list[tuple[str, list[float]]]) -> KittiDetections:
    v = np.array([r[1] for r in rows], dtype=np.float64).reshape(-1, 13)  # x1 y1 x2 y2 score h w l x y z ry alpha
    return KittiDetections(frame=frame, classes=np.array([r[0] for r in rows], dtype=object), scores=v[:, 4],
                           boxes2d=v[:, 0:4], hwl=v[:, 5:8], loc_rect=v[:, 8:11], rot_y=v[:, 11], alpha=v[:, 12])


def read_detections(path: str | Path, calib: KittiCalib | None = None,
                    type_codes: Mapping[int, str] = DETECTION_TYPE_CODES) -> dict[int, KittiDetections]:
    """Read a detection file, one detection a line (comma or whitespace separated)::

        frame, type, x1, y1, x2, y2, score, h, w, l, x, y, z, rot_y, alpha

    ``type`` is an integer code (``type_codes``: 1 Pedestrian, 2 Car, 3 Cyclist as in AB3DMOT) or a name; the 3D
    box is in KITTI object order in the rectified camera frame. Returns ``{frame: KittiDetections}`` (an empty
    file gives ``{}``); with ``calib`` each entry's ``boxes3d`` holds the boxes in the LiDAR frame.
    """
    path = Path(path)
    rows: dict[int, list[tuple[str, list[float]]]] = {}
    for where, tok in _iter_rows(path, (_DETECTION_FIELDS,), sep=r"\s*,\s*|\s+"):
        frame = _int(tok[0], where, "frame")
        rows.setdefault(frame, []).append((_detection_type(tok[1], where, type_codes), _floats(tok[2:], where)))
    out = {f: _detections_from_rows(f, r) for f, r in sorted(rows.items())}
    if calib is not None:
        for det in out.values():
            det.boxes3d = det.to_boxes3d(calib)
    return out


# --------------------------------------------------------------------------------------------------- conversion
def _kept(objects: Sequence[KittiObject], class_map: Mapping[str, str], need_3d: bool) -> list[KittiObject]:
    return [o for o in objects if class_role(o.type, class_map) != DROP and (o.has_valid_3d or not need_3d)]


def objects_to_boxes3d(objects: Sequence[KittiObject], calib: KittiCalib,
                       class_map: Mapping[str, str] = DEFAULT_CLASS_MAP,
                       points: np.ndarray | None = None) -> Boxes3D:
    """Records -> :class:`Boxes3D` in the LiDAR frame of ``calib``.

    Keeps positive and ignore classes with a valid 3D box (DontCare rows with -1000 placeholders are left out:
    they exist only as 2D ignore regions, see :func:`objects_to_boxes2d`). ``num_points`` is counted in
    ``points`` (LiDAR frame) when given, else -1. Track ids come from the records (-1 for object labels).
    """
    kept = _kept(objects, class_map, need_3d=True)
    if not kept:
        return Boxes3D.create()
    boxes = boxes_from_kitti_camera(np.array([o.hwl for o in kept]), np.array([o.loc for o in kept]),
                                    np.array([o.rot_y for o in kept]), calib.T_lidar_from_rect)
    return Boxes3D.create(
        boxes=boxes,
        classes=[o.type for o in kept],
        track_ids=[o.track_id for o in kept],
        ignore=[class_role(o.type, class_map) == IGNORE for o in kept],
        num_points=None if points is None else count_points_in_boxes(points, boxes),
        scores=[o.score for o in kept],
        truncation=[o.truncation_ratio for o in kept],
        occlusion=[o.occlusion_ratio for o in kept],
    )


def objects_to_boxes2d(objects: Sequence[KittiObject], class_map: Mapping[str, str] = DEFAULT_CLASS_MAP) -> Boxes2D:
    """Records -> :class:`Boxes2D` (pixels of image_2): positive and ignore classes, DontCare included."""
    kept = _kept(objects, class_map, need_3d=False)
    if not kept:
        return Boxes2D.create()
    return Boxes2D.create(
        boxes=np.array([o.bbox2d for o in kept]),
        classes=[o.type for o in kept],
        track_ids=[o.track_id for o in kept],
        ignore=[class_role(o.type, class_map) == IGNORE for o in kept],
        scores=[o.score for o in kept],
        truncation=[o.truncation_ratio for o in kept],
        occlusion=[o.occlusion_ratio for o in kept],
    )


# --------------------------------------------------------------------------------------------------- raw files
def read_velodyne(path: str | Path) -> tuple[np.ndarray, PointDropCounts]:
    """A KITTI ``.bin`` scan -> ``(N, 4)`` float32 ``x, y, z, reflectance`` (LiDAR frame, metres) and the counts
    of dropped NaN/inf and all-zero points (which are never returned).

    Raises :class:`KittiFormatError` naming the file and its size when the size is not a multiple of 16 bytes.
    """
    path = Path(path)
    size = path.stat().st_size
    if size % 16:
        raise KittiFormatError(f"{path}: size {size} bytes is not a multiple of 16 (4 float32 per point: x y z r)")
    raw = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    return clean_points(raw, source=str(path))


# --------------------------------------------------------------------------------------------------- datasets
class KittiObjectDataset:
    """The KITTI 3D object benchmark as :class:`Sample` objects.

    Layout: ``root/<split>/{velodyne,label_2,calib,image_2}/NNNNNN.*``; frames are the ``velodyne/*.bin`` stems,
    or the lines of ``root/ImageSets/<image_set>.txt`` when ``image_set`` is given. Labels are optional (the
    testing split has none); images are loaded only with ``load_images``.
    """

    def __init__(self, root: str | Path, split: str = "training", image_set: str | None = None,
                 load_images: bool = True, class_map: Mapping[str, str] = DEFAULT_CLASS_MAP) -> None:
        self.root = Path(root)
        self.split = split
        self.split_dir = self.root / split
        self.load_images = load_images
        self.class_map = dict(class_map)
        self.frame_ids = self._list_frames(image_set)

    def _list_frames(self, image_set: str | None) -> list[str]:
        if image_set is not None:
            listing = self.root / "ImageSets" / f"{image_set}.txt"
            if not listing.is_file():
                raise FileNotFoundError(f"{listing}: image set {image_set!r} not found")
            return [ln.strip() for ln in listing.read_text().splitlines() if ln.strip()]
        velo = self.split_dir / "velodyne"
        if not velo.is_dir():
            raise FileNotFoundError(f"{velo}: no velodyne folder (expected root/<split>/velodyne/*.bin)")
        return sorted(p.stem for p in velo.glob("*.bin"))

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, idx: int) -> Sample:
        return self.get(self.frame_ids[idx])

    def path(self, kind: str, frame_id: str) -> Path:
        """Path of one file: ``kind`` is ``velodyne``, ``label_2``, ``calib`` or ``image_2``."""
        return self.split_dir / kind / f"{frame_id}{_IMAGE_FILES[kind]}"

    def calib(self, frame_id: str) -> KittiCalib:
        return KittiCalib.from_file(self.path("calib", frame_id))

    def raw_objects(self, frame_id: str) -> list[KittiObject]:
        """Every label row of the frame (all classes); ``[]`` when the frame has no label file."""
        label = self.path("label_2", frame_id)
        return read_object_labels(label) if label.is_file() else []

    def get(self, frame_id: str) -> Sample:
        """Load one frame by id: points (cleaned), 3D labels with point counts, image_2 with 2D labels, calib."""
        calib = self.calib(frame_id)
        points, drops = read_velodyne(self.path("velodyne", frame_id))
        objects = self.raw_objects(frame_id)
        image_path = self.path("image_2", frame_id)
        image = read_image_rgb(image_path) if self.load_images and image_path.is_file() else None
        camera = CameraFrame(name="image_2", image=image, boxes2d=objects_to_boxes2d(objects, self.class_map))
        label_path = self.path("label_2", frame_id)
        meta = {
            "dataset": "kitti_object",
            "split": self.split,
            "source": {"velodyne": str(self.path("velodyne", frame_id)), "calib": str(self.path("calib", frame_id)),
                       "label": str(label_path) if label_path.is_file() else None,
                       "image": str(image_path) if image_path.is_file() else None},
            "point_drops": drops,
        }
        return Sample(sequence="kitti", frame_id=frame_id, timestamp=0.0, points=points,
                      boxes=objects_to_boxes3d(objects, calib, self.class_map, points=points),
                      cameras=[camera], calib=calib, meta=meta)


class KittiTrackingSequence:
    """One KITTI tracking sequence as :class:`Sample` objects with track ids.

    Layout under ``root`` (the split folder): ``label_02/SSSS.txt``, ``calib/SSSS.txt`` and optionally
    ``velodyne/SSSS/NNNNNN.bin`` and ``image_02/SSSS/NNNNNN.png``. Without a velodyne folder the frames are
    ``0 .. last labelled frame`` and samples carry labels only (empty points, ``num_points`` -1). Timestamps
    are ``frame / 10`` seconds (10 Hz).
    """

    def __init__(self, root: str | Path, seq: str | int, load_images: bool = False,
                 class_map: Mapping[str, str] = DEFAULT_CLASS_MAP) -> None:
        self.root = Path(root)
        self.seq = f"{int(seq):04d}" if str(seq).isdigit() else str(seq)
        self.class_map = dict(class_map)
        self.load_images = load_images
        self.calib = KittiCalib.from_file(self.root / "calib" / f"{self.seq}.txt")
        label_path = self.root / "label_02" / f"{self.seq}.txt"
        self.labels = read_tracking_labels(label_path) if label_path.is_file() else {}
        self.velodyne_dir = self.root / "velodyne" / self.seq
        self.image_dir = self.root / "image_02" / self.seq
        self.frames = self._list_frames()

    def _list_frames(self) -> list[int]:
        if self.velodyne_dir.is_dir():
            return sorted(int(p.stem) for p in self.velodyne_dir.glob("*.bin"))
        return list(range(max(self.labels, default=-1) + 1))

    def __len__(self) -> int:
        return len(self.frames)

    def objects(self, frame: int) -> list[KittiObject]:
        """Raw label rows of ``frame`` (all classes)."""
        return self.labels.get(frame, [])

    def boxes3d(self, frame: int, points: np.ndarray | None = None) -> Boxes3D:
        """3D labels of ``frame`` in the LiDAR frame, with track ids (and point counts when ``points`` given)."""
        return objects_to_boxes3d(self.objects(frame), self.calib, self.class_map, points=points)

    def __getitem__(self, idx: int) -> Sample:
        frame = self.frames[idx]
        velo = self.velodyne_dir / f"{frame:06d}.bin"
        points, drops = read_velodyne(velo) if velo.is_file() else (np.zeros((0, 4), np.float32), PointDropCounts())
        image_path = self.image_dir / f"{frame:06d}.png"
        image = read_image_rgb(image_path) if self.load_images and image_path.is_file() else None
        camera = CameraFrame(name="image_2", image=image, boxes2d=objects_to_boxes2d(self.objects(frame), self.class_map))
        meta = {"dataset": "kitti_tracking", "frame": frame, "point_drops": drops, "has_points": velo.is_file(),
                "source": {"velodyne": str(velo) if velo.is_file() else None, "calib": self.calib.source}}
        return Sample(sequence=self.seq, frame_id=f"{frame:06d}", timestamp=frame / KITTI_TRACKING_FPS, points=points,
                      boxes=self.boxes3d(frame, points if velo.is_file() else None), cameras=[camera],
                      calib=self.calib, meta=meta)
