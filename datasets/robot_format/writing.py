"""Writing robot-format sequences (:class:`RobotSequenceWriter`) and label files; every file atomically.
"""
from __future__ import annotations

import json
import logging
import math
import os
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datasets.sample import Boxes2D, Boxes3D, Sample
from runtime.boxes import as_boxes
from runtime.calib import CalibError, RigCalib
from runtime.transforms import check_rigid
from .validation import (FORMAT_NAME, FORMAT_VERSION, POINT_FIELDS, POINT_DTYPE, RobotFormatError, _Layout,
                         _check_name, _check_image, _check_depth)

__all__ = ["RobotSequenceWriter", "format_label_3d", "format_label_2d"]

log = logging.getLogger(__name__)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to a hidden temporary file beside ``path``, then ``os.replace`` it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _atomic_write_text(path: Path, text: str) -> None:
    _atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _fmt_float(value: Any) -> str:
    """Shortest decimal string that parses back to the same float64 (``repr``)."""
    return repr(float(value))


def _int_column(values: Any, n: int, name: str) -> np.ndarray:
    """``values`` as an int64 ``(n,)`` column; non-integral floats raise."""
    arr = np.asarray(values).reshape(-1)
    if len(arr) != n:
        raise RobotFormatError(f"{name}: expected {n} values, got {len(arr)}")
    if arr.dtype.kind in "iub":
        return arr.astype(np.int64)
    farr = arr.astype(np.float64)
    if not np.all(np.isfinite(farr)) or np.any(farr != np.round(farr)):
        raise RobotFormatError(f"{name}: values must be integers, got {arr.tolist()}")
    return farr.astype(np.int64)


def _float_column(values: Any, n: int, name: str) -> np.ndarray:
    """``values`` as a finite float64 ``(n,)`` column."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(arr) != n:
        raise RobotFormatError(f"{name}: expected {n} values, got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        raise RobotFormatError(f"{name}: values must be finite, got {arr.tolist()}")
    return arr


def _class_column(values: Any, n: int, name: str) -> list[str]:
    classes = [str(c) for c in np.asarray(values, dtype=object).reshape(-1)]
    if len(classes) != n:
        raise RobotFormatError(f"{name}: expected {n} values, got {len(classes)}")
    for c in classes:
        if not c or any(ch.isspace() for ch in c) or c.startswith("#"):
            raise RobotFormatError(f"{name}: class {c!r} is empty, contains whitespace or starts with '#'")
    return classes


def _label_rows(boxes: Boxes3D | Boxes2D, geometry: np.ndarray, with_points: bool, what: str) -> list[str]:
    """Format label lines shared by 3D and 2D labels (``geometry``: the box columns, float64)."""
    n = len(geometry)
    classes = _class_column(boxes.classes, n, f"{what}.classes")
    track_ids = _int_column(boxes.track_ids, n, f"{what}.track_ids")
    ignore = np.asarray(boxes.ignore, dtype=bool).reshape(-1)
    if len(ignore) != n:
        raise RobotFormatError(f"{what}.ignore: expected {n} values, got {len(ignore)}")
    trunc = _float_column(boxes.truncation, n, f"{what}.truncation")
    occl = _float_column(boxes.occlusion, n, f"{what}.occlusion")
    score = _float_column(boxes.scores, n, f"{what}.scores")
    npts = _int_column(boxes.num_points, n, f"{what}.num_points") if with_points else None
    lines = []
    for i in range(n):
        fields = [classes[i], str(int(track_ids[i])), "1" if ignore[i] else "0"]
        fields += [_fmt_float(v) for v in geometry[i]]
        if npts is not None:
            fields.append(str(int(npts[i])))
        fields += [_fmt_float(trunc[i]), _fmt_float(occl[i]), _fmt_float(score[i])]
        lines.append(" ".join(fields) + "\n")
    return lines


def format_label_3d(boxes: Boxes3D) -> str:
    """``label_3d`` text: one line per box, :data:`LABEL_3D_FIELDS` (boxes in the LiDAR frame, metres, rad)."""
    try:
        geometry = as_boxes(boxes.boxes, name="Boxes3D.boxes")
    except ValueError as exc:
        raise RobotFormatError(str(exc)) from None
    if not np.all(np.isfinite(geometry)):
        raise RobotFormatError(f"Boxes3D.boxes: values must be finite, got {geometry.tolist()}")
    return "".join(_label_rows(boxes, geometry, with_points=True, what="Boxes3D"))


def format_label_2d(boxes: Boxes2D) -> str:
    """``label_2d_<cam>`` text: one line per box, :data:`LABEL_2D_FIELDS` (pixels)."""
    geometry = np.asarray(boxes.boxes, dtype=np.float64)
    if geometry.size == 0:
        geometry = np.zeros((0, 4))
    if geometry.ndim != 2 or geometry.shape[1] != 4:
        raise RobotFormatError(f"Boxes2D.boxes: expected shape (N, 4) as (x1, y1, x2, y2), got {geometry.shape}")
    if not np.all(np.isfinite(geometry)):
        raise RobotFormatError(f"Boxes2D.boxes: values must be finite, got {geometry.tolist()}")
    return "".join(_label_rows(boxes, geometry, with_points=False, what="Boxes2D"))


def _encode_png(image: np.ndarray, what: str, compression: int) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image), [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise RobotFormatError(f"{what}: PNG encoding failed")
    return buf.tobytes()


def _format_pose_line(fid: str, T: np.ndarray) -> str:
    return " ".join([fid] + [_fmt_float(v) for v in T[:3, :].reshape(-1)]) + "\n"


def _format_timestamp_line(fid: str, t: float) -> str:
    return f"{fid} {_fmt_float(t)}\n"


class RobotSequenceWriter:
    """Write :class:`~datasets.sample.Sample` frames to ``<root>/<sequence>/`` in the robot format.

    Frames must come in strictly increasing timestamp order. Data files are written by :meth:`write`; the index
    (``poses.txt``, ``timestamps.txt``, ``meta.json``) by :meth:`flush`, every ``flush_every`` frames (0:
    only on :meth:`close`). Use as a context manager; frames written before an exception are kept.

    Args:
        root: folder holding sequences.
        sequence: sequence (folder) name.
        rig: the sequence's calibration; every sample's cameras must be in it.
        meta: free JSON-serialisable metadata stored in ``meta.json`` under ``"meta"``.
        overwrite: replace an existing robot sequence of the same name (else raise).
        flush_every: rewrite the index every this many frames (0 = on close only).
        png_compression: cv2 PNG compression level 0-9 (lossless at every level).
    """

    def __init__(self, root: str | Path, sequence: str, rig: RigCalib, meta: dict[str, Any] | None = None,
                 overwrite: bool = False, flush_every: int = 100, png_compression: int = 1) -> None:
        self.sequence = _check_name(sequence, "sequence")
        self.path = Path(root) / sequence
        self.rig = _validated_rig(rig)
        self.meta = dict(meta or {})
        self.flush_every = int(flush_every)
        self.png_compression = int(png_compression)
        self._layout = _Layout(self.path)
        self._ids: list[str] = []
        self._id_set: set[str] = set()
        self._times: list[float] = []
        self._poses: list[np.ndarray] = []
        self._closed = False
        self._warned_sequence = False
        self._prepare_folder(overwrite)
        _atomic_write_text(self._layout.rig, json.dumps(self.rig.to_dict(), indent=2, default=_json_default))
        self.flush()

    def _prepare_folder(self, overwrite: bool) -> None:
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise RobotFormatError(f"{self.path}: already exists and is not empty (pass overwrite=True)")
            if not self._layout.meta.is_file():
                raise RobotFormatError(f"{self.path}: refusing to overwrite a folder that is not a robot "
                                       "sequence (no meta.json)")
            log.info("overwriting robot sequence %s", self.path)
            shutil.rmtree(self.path)
        (self._layout.velodyne_dir).mkdir(parents=True, exist_ok=True)
        (self._layout.label_3d_dir).mkdir(parents=True, exist_ok=True)

    def __enter__(self) -> "RobotSequenceWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._ids)

    def write(self, sample: Sample) -> int:
        """Validate ``sample`` and write its files; returns its frame index. Nothing is written on error."""
        if self._closed:
            raise RuntimeError(f"{self.path}: writer is closed")
        fid, t, pose, files = self._prepare(sample)
        for path, data in files:
            _atomic_write_bytes(path, data)
        self._ids.append(fid)
        self._id_set.add(fid)
        self._times.append(t)
        self._poses.append(pose)
        if self.flush_every > 0 and len(self._ids) % self.flush_every == 0:
            self.flush()
        return len(self._ids) - 1

    def flush(self) -> None:
        """(Re)write the index files atomically: poses, timestamps, then meta.json."""
        _atomic_write_text(self._layout.poses, "".join(_format_pose_line(f, T) for f, T in zip(self._ids, self._poses)))
        _atomic_write_text(self._layout.timestamps,
                           "".join(_format_timestamp_line(f, t) for f, t in zip(self._ids, self._times)))
        meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "sequence": self.sequence,
                "cameras": self.rig.names, "num_frames": len(self._ids), "point_fields": list(POINT_FIELDS),
                "point_dtype": POINT_DTYPE.str, "depth_unit": "mm", "meta": self.meta}
        _atomic_write_text(self._layout.meta, json.dumps(meta, indent=2, default=_json_default))

    def close(self) -> None:
        """Flush the index; further writes raise. Idempotent."""
        if not self._closed:
            self.flush()
            self._closed = True
            log.info("wrote %d frames to %s", len(self._ids), self.path)

    # -- validation + encoding (no file system writes) --

    def _prepare(self, sample: Sample) -> tuple[str, float, np.ndarray, list[tuple[Path, bytes]]]:
        fid = _check_name(sample.frame_id, "frame id")
        where = f"{self.path}: frame {fid!r}"
        if fid in self._id_set:
            raise RobotFormatError(f"{where}: frame id already written")
        if sample.sequence != self.sequence and not self._warned_sequence:
            log.warning("%s: sample.sequence %r differs from the writer's sequence %r; the reader reports %r",
                        self.path, sample.sequence, self.sequence, self.sequence)
            self._warned_sequence = True
        self._check_calib(sample, where)
        t = self._check_timestamp(sample.timestamp, where)
        try:
            pose = check_rigid(sample.T_world_from_lidar, name=f"{where}: T_world_from_lidar")
        except ValueError as exc:
            raise RobotFormatError(str(exc)) from None
        files = [(self._layout.velodyne(fid), _points_bytes(sample.points, where)),
                 (self._layout.label_3d(fid), _label_bytes_3d(sample.boxes, where))]
        files += self._camera_files(sample, fid, where)
        return fid, t, pose, files

    def _check_timestamp(self, timestamp: float, where: str) -> float:
        t = float(timestamp)
        if not math.isfinite(t):
            raise RobotFormatError(f"{where}: timestamp {t!r} is not finite")
        if self._times and not t > self._times[-1]:
            raise RobotFormatError(f"{where}: timestamp {t!r} s is not after the previous frame "
                                   f"{self._ids[-1]!r} at {self._times[-1]!r} s")
        return t

    def _check_calib(self, sample: Sample, where: str) -> None:
        calib = sample.calib
        if calib is None or calib is self.rig:
            return
        if isinstance(calib, RigCalib):
            if _rig_json(calib) != _rig_json(self.rig):
                raise RobotFormatError(f"{where}: sample.calib differs from the sequence's rig (one rig per sequence)")
            return
        raise RobotFormatError(f"{where}: sample.calib is a {type(calib).__name__}; the robot format stores a "
                               "RigCalib (convert it first)")

    def _camera_files(self, sample: Sample, fid: str, where: str) -> list[tuple[Path, bytes]]:
        files: list[tuple[Path, bytes]] = []
        seen: set[str] = set()
        for cam in sample.cameras:
            if cam.name in seen:
                raise RobotFormatError(f"{where}: camera {cam.name!r} appears twice")
            seen.add(cam.name)
            try:
                calib = self.rig.camera(cam.name)
            except KeyError:
                raise RobotFormatError(f"{where}: camera {cam.name!r} is not in the rig {self.rig.names}") from None
            cw = f"{where}: camera {cam.name!r}"
            if cam.image is not None:
                img = _check_image(cam.image, calib.width, calib.height, f"{cw} image")
                files.append((self._layout.image(cam.name, fid),
                              _encode_png(cv2.cvtColor(img, cv2.COLOR_RGB2BGR), cw, self.png_compression)))
            if cam.depth_mm is not None:
                depth = _check_depth(cam.depth_mm, calib.width, calib.height, f"{cw} depth_mm")
                files.append((self._layout.depth(cam.name, fid), _encode_png(depth, cw, self.png_compression)))
            files.append((self._layout.label_2d(cam.name, fid), _label_bytes_2d(cam.boxes2d, cw)))
        return files


def _rig_json(rig: RigCalib) -> str:
    return json.dumps(rig.to_dict(), default=_json_default)


def _points_bytes(points: np.ndarray, where: str) -> bytes:
    pts = np.asarray(points)
    if pts.size == 0:
        pts = np.zeros((0, len(POINT_FIELDS)), dtype=POINT_DTYPE)
    if pts.ndim != 2 or pts.shape[1] != len(POINT_FIELDS) or pts.dtype.kind not in "fiu":
        raise RobotFormatError(f"{where}: points must be (N, 4) numeric x, y, z, intensity, "
                               f"got dtype {pts.dtype} shape {pts.shape}")
    return np.ascontiguousarray(pts, dtype=POINT_DTYPE).tobytes()


def _label_bytes_3d(boxes: Boxes3D, where: str) -> bytes:
    try:
        return format_label_3d(boxes).encode("utf-8")
    except RobotFormatError as exc:
        raise RobotFormatError(f"{where}: {exc}") from None


def _label_bytes_2d(boxes: Boxes2D, where: str) -> bytes:
    try:
        return format_label_2d(boxes).encode("utf-8")
    except RobotFormatError as exc:
        raise RobotFormatError(f"{where}: {exc}") from None



def _validated_rig(rig: RigCalib) -> RigCalib:
    """Check that the rig survives a JSON round trip (rigid extrinsics) and has unique, safe camera names."""
    if not isinstance(rig, RigCalib):
        raise RobotFormatError(f"rig must be a RigCalib, got {type(rig).__name__}")
    try:
        RigCalib.from_dict(json.loads(_rig_json(rig)), where="rig")
    except CalibError as exc:
        raise RobotFormatError(str(exc)) from None
    names = rig.names
    for name in names:
        _check_name(name, "camera name")
    if len(set(names)) != len(names):
        raise RobotFormatError(f"rig: camera names are not unique: {names}")
    return rig
