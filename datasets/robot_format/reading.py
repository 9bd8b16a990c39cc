"""Reading robot-format sequences (:class:`RobotSequence`), label, point and index files.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from datasets.sample import Boxes2D, Boxes3D, CameraFrame, Sample
from runtime.calib import CalibError, RigCalib
from runtime.points import clean_points
from runtime.transforms import check_rigid
from .validation import (FORMAT_NAME, FORMAT_VERSION, POINT_FIELDS, POINT_DTYPE, POINT_BYTES, LABEL_3D_FIELDS,
                         LABEL_2D_FIELDS, _POSE_FIELDS, RobotFormatError, _Layout, _data_lines, _expect_fields,
                         _parse_float, _parse_int, _parse_flag, _check_size, _check_index_id, _check_index,
                         _require_files)

__all__ = ["RobotSequence", "list_sequences", "read_label_3d", "read_label_2d", "read_points", "read_timestamps", "read_poses"]

log = logging.getLogger(__name__)


def _parse_label_file(path: Path, names: tuple[str, ...]) -> dict[str, list]:
    """Parse a label file into one list per field of ``names`` (types by field name)."""
    ints, flags = {"track_id", "num_points"}, {"ignore"}
    cols: dict[str, list] = {name: [] for name in names}
    for lineno, fields in _data_lines(path):
        where = f"{path}:{lineno}"
        _expect_fields(fields, names, where)
        for name, token in zip(names, fields):
            if name == "class":
                value: Any = token
            elif name in ints:
                value = _parse_int(token, where, name)
            elif name in flags:
                value = _parse_flag(token, where, name)
            else:
                value = _parse_float(token, where, name)
            cols[name].append(value)
    return cols


def read_label_3d(path: str | Path) -> Boxes3D:
    """Read a ``label_3d`` file (boxes ``(x, y, z, l, w, h, yaw)``, LiDAR frame, z at the centre)."""
    c = _parse_label_file(Path(path), LABEL_3D_FIELDS)
    geometry = np.array([c[k] for k in ("x", "y", "z", "l", "w", "h", "yaw")], dtype=np.float64).T.reshape(-1, 7)
    return Boxes3D.create(boxes=geometry, classes=c["class"], track_ids=c["track_id"], ignore=c["ignore"],
                          num_points=c["num_points"], scores=c["score"], truncation=c["truncation"],
                          occlusion=c["occlusion"])


def read_label_2d(path: str | Path) -> Boxes2D:
    """Read a ``label_2d_<cam>`` file (boxes ``(x1, y1, x2, y2)`` in pixels)."""
    c = _parse_label_file(Path(path), LABEL_2D_FIELDS)
    geometry = np.array([c[k] for k in ("x1", "y1", "x2", "y2")], dtype=np.float64).T.reshape(-1, 4)
    return Boxes2D.create(boxes=geometry, classes=c["class"], track_ids=c["track_id"], ignore=c["ignore"],
                          scores=c["score"], truncation=c["truncation"], occlusion=c["occlusion"])


def read_points(path: str | Path) -> tuple[np.ndarray, int]:
    """Read a ``.bin`` cloud -> ``(N, 4)`` float32 x, y, z, intensity (LiDAR frame, metres), cleaned.

    NaN/inf rows and all-zero returns are dropped (:func:`runtime.points.clean_points`); returns the kept
    points and the number dropped. A size that is not a multiple of 16 bytes raises.
    """
    path = Path(path)
    size = path.stat().st_size
    if size % POINT_BYTES:
        raise RobotFormatError(f"{path}: size {size} bytes is not a multiple of {POINT_BYTES} "
                               f"({len(POINT_FIELDS)} float32 per point: {' '.join(POINT_FIELDS)})")
    raw = np.fromfile(path, dtype=POINT_DTYPE).reshape(-1, len(POINT_FIELDS))
    points, counts = clean_points(raw, source=str(path))
    return np.ascontiguousarray(points, dtype=np.float32), counts.total


def _decode_png(path: Path) -> np.ndarray:
    img = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RobotFormatError(f"{path}: not a readable PNG")
    return img


def _read_colour(path: Path, width: int, height: int) -> np.ndarray:
    """Colour PNG -> ``(H, W, 3)`` uint8 RGB; size checked against the calibration."""
    img = _decode_png(path)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise RobotFormatError(f"{path}: expected an 8-bit 3-channel colour PNG, "
                               f"got dtype {img.dtype} shape {img.shape}")
    _check_size(img, width, height, str(path))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _read_depth(path: Path, width: int, height: int) -> np.ndarray:
    """16-bit depth PNG -> ``(H, W)`` uint16 millimetres (0 = invalid); size checked against the calibration."""
    img = _decode_png(path)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise RobotFormatError(f"{path}: expected a 16-bit single-channel depth PNG (mm), "
                               f"got dtype {img.dtype} shape {img.shape}")
    _check_size(img, width, height, str(path))
    return img


def read_timestamps(path: str | Path) -> tuple[list[str], np.ndarray]:
    """``timestamps.txt`` -> frame ids and ``(N,)`` float64 seconds; ids unique, times strictly increasing."""
    path = Path(path)
    ids: list[str] = []
    seen: set[str] = set()
    times: list[float] = []
    for lineno, fields in _data_lines(path):
        where = f"{path}:{lineno}"
        _expect_fields(fields, ("frame_id", "seconds"), where)
        fid = _check_index_id(fields[0], where, seen)
        t = _parse_float(fields[1], where, "seconds")
        if times and not t > times[-1]:
            raise RobotFormatError(f"{where}: timestamps out of order: frame {fid!r} at {t!r} s is not after "
                                   f"frame {ids[-1]!r} at {times[-1]!r} s")
        ids.append(fid)
        times.append(t)
    return ids, np.asarray(times, dtype=np.float64)


def read_poses(path: str | Path) -> tuple[list[str], np.ndarray]:
    """``poses.txt`` -> frame ids and ``(N, 4, 4)`` float64 ``T_world_from_lidar``; each must be rigid."""
    path = Path(path)
    ids: list[str] = []
    seen: set[str] = set()
    poses: list[np.ndarray] = []
    for lineno, fields in _data_lines(path):
        where = f"{path}:{lineno}"
        _expect_fields(fields, _POSE_FIELDS, where)
        fid = _check_index_id(fields[0], where, seen)
        vals = [_parse_float(tok, where, f"T[{k // 4}][{k % 4}]") for k, tok in enumerate(fields[1:])]
        T = np.eye(4)
        T[:3, :] = np.asarray(vals, dtype=np.float64).reshape(3, 4)
        try:
            check_rigid(T, name=f"{where}: pose of frame {fid!r}")
        except ValueError as exc:
            raise RobotFormatError(str(exc)) from None
        ids.append(fid)
        poses.append(T)
    return ids, np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)


class RobotSequence:
    """Lazy reader of one robot-format sequence folder: ``len``, ``seq[i] -> Sample``, iteration.

    The index (meta, calibration, poses, timestamps, presence of every frame's required files) is read and
    checked on construction; a frame's files are read only when it is accessed.

    Args:
        path: the sequence folder ``<root>/<sequence>``.
        load_images: read colour images (else every ``CameraFrame.image`` is ``None``).
        load_depth: read depth images (else every ``CameraFrame.depth_mm`` is ``None``).
    """

    def __init__(self, path: str | Path, load_images: bool = True, load_depth: bool = True) -> None:
        self.path = Path(path)
        self.name = self.path.name
        self.load_images = load_images
        self.load_depth = load_depth
        self._layout = _Layout(self.path)
        if not self.path.is_dir():
            raise RobotFormatError(f"{self.path}: not a directory")
        self._meta = _read_meta(self._layout.meta)
        self.rig = _read_rig(self._layout.rig)
        if self._meta["cameras"] != self.rig.names:
            raise RobotFormatError(f"{self._layout.meta}: cameras {self._meta['cameras']} differ from "
                                   f"{self._layout.rig} cameras {self.rig.names}")
        self._ids, self._times, self._poses = self._read_index()
        self._pos = {fid: i for i, fid in enumerate(self._ids)}
        self.labelled = self._layout.label_3d_dir.is_dir()
        self._check_frames_present()

    def _read_index(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        for p in (self._layout.timestamps, self._layout.poses):
            if not p.is_file():
                raise RobotFormatError(f"{p}: missing")
        ids, times = read_timestamps(self._layout.timestamps)
        pose_ids, poses = read_poses(self._layout.poses)
        _check_index(ids, pose_ids, self._layout)
        n_meta = self._meta["num_frames"]
        if n_meta != len(ids):
            raise RobotFormatError(f"{self._layout.meta}: num_frames is {n_meta} but "
                                   f"{self._layout.timestamps} lists {len(ids)} frames")
        return ids, times, poses

    def _check_frames_present(self) -> None:
        _require_files(self._ids, self._layout.velodyne_dir, ".bin")
        if self.labelled:
            _require_files(self._ids, self._layout.label_3d_dir, ".txt")

    # -- public API --

    @property
    def frame_ids(self) -> list[str]:
        """Frame ids in sequence (timestamp) order."""
        return list(self._ids)

    @property
    def timestamps(self) -> np.ndarray:
        """``(N,)`` float64 seconds, strictly increasing."""
        return self._times.copy()

    @property
    def poses(self) -> np.ndarray:
        """``(N, 4, 4)`` float64 ``T_world_from_lidar``."""
        return self._poses.copy()

    @property
    def camera_names(self) -> list[str]:
        return self.rig.names

    @property
    def meta(self) -> dict[str, Any]:
        """The free metadata given to the writer (``meta.json`` key ``"meta"``)."""
        return dict(self._meta.get("meta", {}))

    def __len__(self) -> int:
        return len(self._ids)

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]

    def index(self, frame_id: str) -> int:
        """Position of ``frame_id``; ``KeyError`` when absent."""
        try:
            return self._pos[frame_id]
        except KeyError:
            raise KeyError(f"{self.path}: no frame {frame_id!r}") from None

    def by_id(self, frame_id: str) -> Sample:
        return self[self.index(frame_id)]

    def __getitem__(self, i: int) -> Sample:
        """Load frame ``i`` (negative indices count from the end)."""
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"frame index must be an int, got {type(i).__name__}")
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"{self.path}: frame index {i} out of range for {n} frames")
        i = int(i) % n
        fid = self._ids[i]
        points, dropped = read_points(self._layout.velodyne(fid))
        boxes = read_label_3d(self._layout.label_3d(fid)) if self.labelled else Boxes3D.create()
        meta = {"source": str(self.path), "dropped_points": dropped, "labelled": self.labelled}
        return Sample(sequence=self.name, frame_id=fid, timestamp=float(self._times[i]), points=points,
                      boxes=boxes, cameras=[self._camera_frame(c.name, fid) for c in self.rig.cameras],
                      calib=self.rig, T_world_from_lidar=self._poses[i].copy(), meta=meta)

    def validate(self) -> None:
        """Read every frame (with this reader's image options), raising on the first malformed file."""
        for i in range(len(self)):
            self[i]

    def _camera_frame(self, name: str, fid: str) -> CameraFrame:
        calib = self.rig.camera(name)
        image = depth = None
        p = self._layout.image(name, fid)
        if self.load_images and p.is_file():
            image = _read_colour(p, calib.width, calib.height)
        p = self._layout.depth(name, fid)
        if self.load_depth and p.is_file():
            depth = _read_depth(p, calib.width, calib.height)
        p = self._layout.label_2d(name, fid)
        boxes2d = read_label_2d(p) if p.is_file() else Boxes2D.create()
        return CameraFrame(name=name, image=image, depth_mm=depth, boxes2d=boxes2d)


def _read_meta(path: Path) -> dict[str, Any]:
    """Read and check ``meta.json`` (format name, version, cameras list, frame count)."""
    if not path.is_file():
        raise RobotFormatError(f"{path}: missing (not a robot-format sequence)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise RobotFormatError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(meta, dict):
        raise RobotFormatError(f"{path}: expected a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise RobotFormatError(f"{path}: format is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
    if meta.get("version") != FORMAT_VERSION:
        raise RobotFormatError(f"{path}: unsupported version {meta.get('version')!r} (this reader: {FORMAT_VERSION})")
    cams = meta.get("cameras")
    if not isinstance(cams, list) or not all(isinstance(c, str) for c in cams):
        raise RobotFormatError(f"{path}: 'cameras' must be a list of names")
    n = meta.get("num_frames")
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise RobotFormatError(f"{path}: 'num_frames' must be a non-negative integer, got {n!r}")
    return meta


def _read_rig(path: Path) -> RigCalib:
    if not path.is_file():
        raise RobotFormatError(f"{path}: missing")
    try:
        return RigCalib.load(path)
    except CalibError as exc:
        raise RobotFormatError(str(exc)) from None


def list_sequences(root: str | Path) -> list[str]:
    """Names of the robot-format sequences (sub-folders with a ``meta.json``) under ``root``, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise RobotFormatError(f"{root}: not a directory")
    return sorted(d.name for d in root.iterdir() if d.is_dir() and (d / "meta.json").is_file())
