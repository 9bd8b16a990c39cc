"""The robot format's constants, its error type and the checks of what is read and written (names, fields,
image sizes, the index files, the rig).
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np


__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "POINT_FIELDS", "POINT_DTYPE", "POINT_BYTES", "LABEL_3D_FIELDS", "LABEL_2D_FIELDS", "RobotFormatError"]

log = logging.getLogger(__name__)

FORMAT_NAME = "jackal-robot"
FORMAT_VERSION = 1
POINT_FIELDS = ("x", "y", "z", "intensity")
POINT_DTYPE = np.dtype("<f4")
POINT_BYTES = POINT_DTYPE.itemsize * len(POINT_FIELDS)  # 16 bytes per point
LABEL_3D_FIELDS = ("class", "track_id", "ignore", "x", "y", "z", "l", "w", "h", "yaw",
                   "num_points", "truncation", "occlusion", "score")
LABEL_2D_FIELDS = ("class", "track_id", "ignore", "x1", "y1", "x2", "y2", "truncation", "occlusion", "score")
_POSE_FIELDS = 13  # frame_id + 3 x 4
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")  # frame ids, camera and sequence names
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


class RobotFormatError(ValueError):
    """A robot-format sequence (or a sample given to the writer) is malformed; the message names the file
    (and line, or frame) at fault."""


@dataclass(frozen=True)
class _Layout:
    """File paths of one sequence folder."""

    root: Path

    @property
    def meta(self) -> Path:
        return self.root / "meta.json"

    @property
    def rig(self) -> Path:
        return self.root / "calib" / "rig.json"

    @property
    def poses(self) -> Path:
        return self.root / "poses.txt"

    @property
    def timestamps(self) -> Path:
        return self.root / "timestamps.txt"

    @property
    def velodyne_dir(self) -> Path:
        return self.root / "velodyne"

    @property
    def label_3d_dir(self) -> Path:
        return self.root / "label_3d"

    def velodyne(self, fid: str) -> Path:
        return self.velodyne_dir / f"{fid}.bin"

    def label_3d(self, fid: str) -> Path:
        return self.label_3d_dir / f"{fid}.txt"

    def image(self, cam: str, fid: str) -> Path:
        return self.root / f"image_{cam}" / f"{fid}.png"

    def depth(self, cam: str, fid: str) -> Path:
        return self.root / f"depth_{cam}" / f"{fid}.png"

    def label_2d(self, cam: str, fid: str) -> Path:
        return self.root / f"label_2d_{cam}" / f"{fid}.txt"


def _check_name(name: str, what: str) -> str:
    """Return ``name`` when it is safe as a file stem / folder suffix, else raise."""
    if not isinstance(name, str) or not _SAFE_NAME.match(name):
        raise RobotFormatError(f"{what} {name!r} is not a valid name (letters, digits, '_', '-', '.'; "
                               "not starting with '.')")
    return name


def _data_lines(path: Path) -> Iterator[tuple[int, list[str]]]:
    """``(line number, whitespace-split fields)`` of the non-blank, non-``#`` lines of a text file."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise RobotFormatError(f"{path}: not UTF-8 text ({exc})") from None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            yield lineno, line.split()


def _expect_fields(fields: list[str], names: tuple[str, ...] | int, where: str) -> None:
    n = names if isinstance(names, int) else len(names)
    if len(fields) != n:
        hint = "" if isinstance(names, int) else f" ({' '.join(names)})"
        raise RobotFormatError(f"{where}: expected {n} fields{hint}, got {len(fields)}")


def _parse_float(token: str, where: str, field: str) -> float:
    """A finite float, or raise naming ``where`` and ``field``."""
    try:
        value = float(token)
    except ValueError:
        raise RobotFormatError(f"{where}: field {field!r} is not a number: {token!r}") from None
    if not math.isfinite(value):
        raise RobotFormatError(f"{where}: field {field!r} is not finite: {token!r}")
    return value


def _parse_int(token: str, where: str, field: str) -> int:
    """An int64 integer, or raise naming ``where`` and ``field``."""
    try:
        value = int(token)
    except ValueError:
        raise RobotFormatError(f"{where}: field {field!r} is not an integer: {token!r}") from None
    if not _INT64_MIN <= value <= _INT64_MAX:
        raise RobotFormatError(f"{where}: field {field!r} is outside int64: {token!r}")
    return value


def _parse_flag(token: str, where: str, field: str) -> bool:
    if token not in ("0", "1"):
        raise RobotFormatError(f"{where}: field {field!r} must be 0 or 1, got {token!r}")
    return token == "1"


def _check_size(img: np.ndarray, width: int, height: int, what: str) -> None:
    if img.shape[:2] != (height, width):
        raise RobotFormatError(f"{what}: image is {img.shape[1]}x{img.shape[0]} (W x H), "
                               f"calibration says {width}x{height}")


def _check_index_id(fid: str, where: str, seen: set[str]) -> str:
    """Validate an index file's frame id (safe file stem, not listed before) and add it to ``seen``."""
    if not _SAFE_NAME.match(fid):
        raise RobotFormatError(f"{where}: frame id {fid!r} is not a valid file stem")
    if fid in seen:
        raise RobotFormatError(f"{where}: frame {fid!r} is listed twice")
    seen.add(fid)
    return fid



def _check_image(image: np.ndarray, width: int, height: int, what: str) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise RobotFormatError(f"{what}: expected (H, W, 3) uint8 RGB, got dtype {img.dtype} shape {img.shape}")
    _check_size(img, width, height, what)
    return img


def _check_depth(depth: np.ndarray, width: int, height: int, what: str) -> np.ndarray:
    d = np.asarray(depth)
    if d.dtype != np.uint16 or d.ndim != 2:
        raise RobotFormatError(f"{what}: expected (H, W) uint16 millimetres, got dtype {d.dtype} shape {d.shape}")
    _check_size(d, width, height, what)
    return d


def _check_index(ids: list[str], pose_ids: list[str], layout: _Layout) -> None:
    """timestamps.txt and poses.txt (each free of duplicates) must list the same frames in the same order."""
    for k, (a, b) in enumerate(zip(ids, pose_ids)):
        if a != b:
            raise RobotFormatError(f"{layout.poses}: entry {k + 1} is frame {b!r} but {layout.timestamps} "
                                   f"entry {k + 1} is frame {a!r} (both files must list the same frames in order)")
    if len(ids) != len(pose_ids):
        longer, extra = ((layout.timestamps, ids[len(pose_ids):]) if len(ids) > len(pose_ids)
                         else (layout.poses, pose_ids[len(ids):]))
        raise RobotFormatError(f"{longer}: frames {extra[:5]} have no entry in the other index file "
                               f"({len(ids)} timestamps, {len(pose_ids)} poses)")


def _require_files(ids: list[str], folder: Path, suffix: str) -> None:
    """Every frame id must have ``folder/<id><suffix>``; extra files are logged, not fatal."""
    present = {p.name for p in folder.iterdir()} if folder.is_dir() else set()
    missing = [f for f in ids if f + suffix not in present]
    if missing:
        raise RobotFormatError(f"{folder}: {len(missing)} frame(s) listed in timestamps.txt/poses.txt have no "
                               f"{suffix} file, e.g. {[m + suffix for m in missing[:5]]}")
    wanted = {f + suffix for f in ids}
    extra = sorted(n for n in present if n.endswith(suffix) and not n.startswith(".") and n not in wanted)
    if extra:
        log.warning("%s: %d %s file(s) not listed in the index are ignored, e.g. %s", folder, len(extra), suffix,
                    extra[:5])
