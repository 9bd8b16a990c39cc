"""ROS message contents <-> the runtime's arrays, in plain numpy (no rospy: testable anywhere).

Decoders take any object with the message's attributes (a rospy message, or a :class:`CloudSpec` /
:class:`ImageSpec`, or a ``SimpleNamespace``):

* :func:`cloud_to_points`: ``sensor_msgs/PointCloud2`` -> ``(N, 4)`` float32 ``x, y, z, intensity`` (LiDAR frame,
  m), or ``(N, 3)`` when the cloud has no ``intensity`` field (the pipeline pads it, counted ``no_intensity``).
  Honours each field's ``offset`` / ``datatype``, ``point_step``, ``row_step`` (padded rows), ``height`` x
  ``width`` (organised clouds) and ``is_bigendian``.
* :func:`image_to_rgb`: ``sensor_msgs/Image`` ``rgb8`` / ``bgr8`` / ``rgba8`` / ``bgra8`` -> ``(H, W, 3)`` uint8 RGB.
* :func:`image_to_depth`: ``16UC1`` / ``mono16`` (already in the pipeline's depth units, mm by default) or
  ``32FC1`` (metres, NaN / inf / <= 0 invalid) -> ``(H, W)`` uint16 in units of ``depth_scale`` m (0 = invalid).

Malformed input raises :class:`ConversionError` whose ``kind`` is the node's skip key. Encoders
(:func:`points_to_cloud`, :func:`rgb_to_image`, :func:`depth_to_image`) build the same contents for tests and
players. :func:`track_markers` / :func:`track_poses` turn the tracker's array into marker and pose specs (world
frame) that the node copies into ``visualization_msgs/MarkerArray`` and ``geometry_msgs/PoseArray``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..style import id_rgb
from ..transforms import quat_to_yaw, yaw_to_quat

__all__ = ["ConversionError", "PointFieldSpec", "CloudSpec", "ImageSpec", "MarkerSpec", "POINT_FIELD_TYPES",
           "COLOR_ENCODINGS", "DEPTH_ENCODINGS", "cloud_to_points", "image_to_rgb", "image_to_depth",
           "points_to_cloud", "rgb_to_image", "depth_to_image", "track_markers", "track_poses", "yaw_to_quaternion",
           "quaternion_to_yaw", "stamp_to_sec", "MARKER_ARROW", "MARKER_CUBE", "MARKER_TEXT", "MARKER_DELETEALL"]

#: sensor_msgs/PointField datatype -> numpy type code (byte order added per message).
POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: colour encodings accepted: bytes per pixel and the source channels of R, G, B.
COLOR_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0))}
#: depth encodings accepted: numpy type code (byte order added per message).
DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
#: visualization_msgs/Marker types and actions used.
MARKER_ARROW, MARKER_CUBE, MARKER_TEXT, MARKER_DELETEALL = 0, 1, 9, 3


class ConversionError(ValueError):
    """A message that cannot be converted; ``kind`` is the skip key (``bad_cloud``, ``bad_image``,
    ``bad_image_encoding``)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class PointFieldSpec:
    """``sensor_msgs/PointField``: ``offset`` bytes into the point, ``datatype`` (:data:`POINT_FIELD_TYPES`)."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass
class CloudSpec:
    """The contents of a ``sensor_msgs/PointCloud2`` (header excluded)."""

    fields: list[PointFieldSpec]
    height: int
    width: int
    point_step: int
    row_step: int
    is_bigendian: bool
    data: bytes
    is_dense: bool = True


@dataclass
class ImageSpec:
    """The contents of a ``sensor_msgs/Image`` (header excluded); ``step`` bytes per row."""

    height: int
    width: int
    encoding: str
    is_bigendian: bool
    step: int
    data: bytes


def stamp_to_sec(stamp: Any) -> float:
    """A ROS 1 time (``secs``, ``nsecs``) -> seconds, exactly as ``rospy.Time.to_sec``."""
    return float(stamp.secs) + float(stamp.nsecs) / 1e9


# ------------------------------------------------------------------------------------------------ clouds
def _cloud_dtype(msg: Any) -> tuple[np.dtype, bool]:
    """Structured dtype of one point (``x``, ``y``, ``z`` and ``intensity`` when present) and whether the cloud has
    intensity; ConversionError ``bad_cloud`` on missing / unsupported / overlapping-the-end fields."""
    step = int(msg.point_step)
    if step <= 0:
        raise ConversionError("bad_cloud", f"PointCloud2 point_step={step}: must be > 0")
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise ConversionError("bad_cloud", f"PointCloud2 has no field(s) {missing} (fields {sorted(fields)})")
    names = ["x", "y", "z"] + (["intensity"] if "intensity" in fields else [])
    order = ">" if msg.is_bigendian else "<"
    formats, offsets = [], []
    for n in names:
        f = fields[n]
        code = POINT_FIELD_TYPES.get(int(f.datatype))
        if code is None or int(f.count) < 1:
            raise ConversionError("bad_cloud", f"PointCloud2 field {n!r}: datatype {f.datatype} count {f.count} "
                                               f"not supported (datatypes {sorted(POINT_FIELD_TYPES)}, count >= 1)")
        if not 0 <= int(f.offset) <= step - np.dtype(code).itemsize:
            raise ConversionError("bad_cloud", f"PointCloud2 field {n!r} at offset {f.offset} does not fit in "
                                               f"point_step={step}")
        formats.append(order + code)
        offsets.append(int(f.offset))
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    return dt, "intensity" in fields


def _cloud_bytes(msg: Any) -> np.ndarray:
    """The points' bytes without row padding: ``(height * width * point_step,)`` uint8."""
    h, w, step, row = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    buf = np.frombuffer(msg.data, np.uint8)
    packed = w * step
    if h < 0 or w < 0 or (h * w and row < packed):
        raise ConversionError("bad_cloud", f"PointCloud2 {h} x {w} points, point_step={step}, row_step={row}: "
                                           f"row_step must be >= width * point_step = {packed}")
    need = (h - 1) * row + packed if h * w else 0
    if len(buf) < need:
        raise ConversionError("bad_cloud", f"PointCloud2 data has {len(buf)} bytes, {h} x {w} points with "
                                           f"point_step={step}, row_step={row} need {need}")
    if row == packed or h <= 1:
        return buf[:h * packed]
    rows = np.lib.stride_tricks.as_strided(buf, shape=(h, packed), strides=(row, 1), writeable=False)
    return rows.reshape(-1)  # copies: the rows are not contiguous


def cloud_to_points(msg: Any) -> np.ndarray:
    """``PointCloud2`` -> ``(N, 4)`` float32 ``x, y, z, intensity`` (LiDAR frame, m), ``(N, 3)`` without an
    ``intensity`` field. NaN points of non-dense clouds are kept (the pipeline drops them).

    Raises:
        ConversionError: ``bad_cloud`` (no x / y / z, unsupported datatype, a field past ``point_step``, data
            shorter than ``height``, ``width``, ``point_step`` and ``row_step`` say).
    """
    dt, _ = _cloud_dtype(msg)
    raw = _cloud_bytes(msg)
    pts = np.frombuffer(raw.tobytes() if not raw.flags.c_contiguous else raw, dtype=dt)
    return np.column_stack([pts[n].astype(np.float32) for n in dt.names]).astype(np.float32, copy=False)


def points_to_cloud(points: np.ndarray, *, big_endian: bool = False, point_step: int | None = None,
                    intensity_offset: int | None = None, height: int = 1, row_pad: int = 0,
                    intensity_type: int = 7) -> CloudSpec:
    """``(N, 3)`` / ``(N, 4)`` points -> :class:`CloudSpec`: float32 x, y, z at offsets 0, 4, 8, intensity (if any
    column) at ``intensity_offset`` (default 12) with datatype ``intensity_type``, points padded to ``point_step``
    bytes, ``height`` rows (``N`` divisible by it) each padded by ``row_pad`` bytes."""
    pts = np.asarray(points, dtype=np.float64)
    has_i = pts.shape[1] >= 4
    i_off = 12 if intensity_offset is None else int(intensity_offset)
    i_code = POINT_FIELD_TYPES[intensity_type]
    minimal = max(12, i_off + np.dtype(i_code).itemsize) if has_i else 12
    step = minimal if point_step is None else int(point_step)
    order = ">" if big_endian else "<"
    fields = [PointFieldSpec(n, 4 * k, 7) for k, n in enumerate("xyz")]
    names, formats, offsets = ["x", "y", "z"], [order + "f4"] * 3, [0, 4, 8]
    if has_i:
        fields.append(PointFieldSpec("intensity", i_off, intensity_type))
        names, formats, offsets = names + ["intensity"], formats + [order + i_code], offsets + [i_off]
    arr = np.zeros(len(pts), np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step}))
    for k, n in enumerate(names):
        arr[n] = pts[:, k]
    if len(pts) % height:
        raise ValueError(f"points_to_cloud: {len(pts)} points do not fill {height} rows")
    width = len(pts) // height
    rows = arr.view(np.uint8).reshape(height, width * step)
    data = np.concatenate([rows, np.zeros((height, row_pad), np.uint8)], axis=1).tobytes()
    return CloudSpec(fields=fields, height=height, width=width, point_step=step, row_step=width * step + row_pad,
                     is_bigendian=big_endian, data=data)


# ------------------------------------------------------------------------------------------------ images
def _pixels(msg: Any, channels: int, code: str) -> np.ndarray:
    """``(H, W, channels)`` array of ``code`` (byte order from the message) without row padding."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dt = np.dtype((">" if msg.is_bigendian else "<") + code)
    row = w * channels * dt.itemsize
    if h <= 0 or w <= 0 or step < row:
        raise ConversionError("bad_image", f"Image {msg.encoding} {h} x {w}: step={step} must be >= {row} and the "
                                           f"size > 0")
    buf = np.frombuffer(msg.data, np.uint8)
    need = (h - 1) * step + row
    if len(buf) < need:
        raise ConversionError("bad_image", f"Image {msg.encoding} {h} x {w} step={step}: data has {len(buf)} bytes, "
                                           f"needs {need}")
    rows = np.lib.stride_tricks.as_strided(buf, shape=(h, row), strides=(step, 1), writeable=False)
    return np.ascontiguousarray(rows).view(dt).reshape(h, w, channels)


def image_to_rgb(msg: Any) -> np.ndarray:
    """Colour ``Image`` (:data:`COLOR_ENCODINGS`) -> ``(H, W, 3)`` uint8 RGB (a new, writeable array).

    Raises:
        ConversionError: ``bad_image_encoding`` (another encoding) or ``bad_image`` (sizes / step / data).
    """
    enc = COLOR_ENCODINGS.get(str(msg.encoding))
    if enc is None:
        raise ConversionError("bad_image_encoding", f"colour Image encoding {msg.encoding!r} not supported "
                                                    f"({sorted(COLOR_ENCODINGS)})")
    channels, rgb = enc
    return np.ascontiguousarray(_pixels(msg, channels, "u1")[:, :, list(rgb)])


def image_to_depth(msg: Any, depth_scale: float = 0.001) -> np.ndarray:
    """Depth ``Image`` aligned to the colour image -> ``(H, W)`` uint16 in units of ``depth_scale`` m (the
    pipeline's ``runtime.pipeline.depth_scale``; 0 = invalid). ``16UC1`` / ``mono16`` are taken as already in
    those units; ``32FC1`` is metres: NaN / inf / <= 0 -> 0, rounded, clipped to 65535.

    Raises:
        ConversionError: ``bad_image_encoding`` or ``bad_image``.
    """
    code = DEPTH_ENCODINGS.get(str(msg.encoding))
    if code is None:
        raise ConversionError("bad_image_encoding", f"depth Image encoding {msg.encoding!r} not supported "
                                                    f"({sorted(DEPTH_ENCODINGS)})")
    d = _pixels(msg, 1, code)[:, :, 0]
    if code == "u2":
        return d.astype(np.uint16)
    units = d.astype(np.float64) / float(depth_scale)
    units[~np.isfinite(units) | (units <= 0)] = 0.0
    return np.clip(np.rint(units), 0, 65535).astype(np.uint16)


def rgb_to_image(rgb: np.ndarray, encoding: str = "rgb8", row_pad: int = 0) -> ImageSpec:
    """``(H, W, 3)`` uint8 RGB -> :class:`ImageSpec` in a :data:`COLOR_ENCODINGS` encoding (alpha 255), rows
    padded by ``row_pad`` bytes."""
    channels, order = COLOR_ENCODINGS[encoding]
    h, w, _ = rgb.shape
    px = np.full((h, w, channels), 255, np.uint8)
    px[:, :, list(order)] = rgb
    return _image_spec(px.reshape(h, w * channels), encoding, False, row_pad)


def depth_to_image(depth: np.ndarray, encoding: str = "16UC1", big_endian: bool = False,
                   row_pad: int = 0) -> ImageSpec:
    """``(H, W)`` depth (uint16 units for ``16UC1`` / ``mono16``, float metres for ``32FC1``) -> :class:`ImageSpec`."""
    dt = np.dtype((">" if big_endian else "<") + DEPTH_ENCODINGS[encoding])
    h, w = depth.shape
    return _image_spec(np.asarray(depth).astype(dt).view(np.uint8).reshape(h, -1), encoding, big_endian, row_pad)


def _image_spec(rows: np.ndarray, encoding: str, big_endian: bool, row_pad: int) -> ImageSpec:
    h = rows.shape[0]
    data = np.concatenate([rows, np.zeros((h, row_pad), np.uint8)], axis=1)
    bpp = {"16UC1": 2, "mono16": 2, "32FC1": 4}.get(encoding) or COLOR_ENCODINGS[encoding][0]
    return ImageSpec(height=h, width=rows.shape[1] // bpp, encoding=encoding, is_bigendian=big_endian,
                     step=data.shape[1], data=data.tobytes())


# ------------------------------------------------------------------------------------------------ tracks
@dataclass
class MarkerSpec:
    """One ``visualization_msgs/Marker`` (world frame, m): ``orientation`` ``(qx, qy, qz, qw)``, ``color`` RGBA
    0-1, ``points`` for arrows (tail, head)."""

    ns: str
    id: int
    type: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]
    text: str = ""
    points: list[tuple[float, float, float]] = field(default_factory=list)


#: Rotation about +z <-> quaternion ``(qx, qy, qz, qw)``, and the per-id colour: the runtime's own
#: (:mod:`runtime.transforms`, :mod:`runtime.style`), under the names this module has always exported.
yaw_to_quaternion, quaternion_to_yaw, track_colour = yaw_to_quat, quat_to_yaw, id_rgb


def track_poses(tracks: np.ndarray) -> np.ndarray:
    """Tracker array (``runtime.tracker.TRACK_DTYPE``, world frame) -> ``(N, 7)`` ``x, y, z, qx, qy, qz, qw``
    (box centre, heading), in the tracks' order."""
    out = np.zeros((len(tracks), 7))
    for k, tr in enumerate(tracks):
        out[k, :3] = tr["box"][:3]
        out[k, 3:] = yaw_to_quaternion(float(tr["box"][6]))
    return out


def track_markers(tracks: np.ndarray, ns: str = "pedestrians", arrow_s: float = 1.0) -> list[MarkerSpec]:
    """Per track, in the tracks' order: a CUBE (namespace ``<ns>/boxes``, marker id = track id, ``text`` the id;
    alpha 0.6 when matched this sweep, 0.25 when coasting), an ARROW of the velocity over ``arrow_s`` seconds from
    the box centre (``<ns>/velocity``) and the id as TEXT above the box (``<ns>/ids``)."""
    out: list[MarkerSpec] = []
    for tr in tracks:
        tid = int(tr["id"])
        x, y, z, l, w, h, yaw = (float(v) for v in tr["box"])
        vx, vy, vz = (float(v) for v in tr["velocity"])
        r, g, b = track_colour(tid)
        alpha = 0.6 if int(tr["time_since_update"]) == 0 else 0.25
        out.append(MarkerSpec(f"{ns}/boxes", tid, MARKER_CUBE, (x, y, z), yaw_to_quaternion(yaw),
                              (max(l, 1e-3), max(w, 1e-3), max(h, 1e-3)), (r, g, b, alpha), text=str(tid)))
        out.append(MarkerSpec(f"{ns}/velocity", tid, MARKER_ARROW, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0),
                              (0.05, 0.1, 0.1), (r, g, b, 1.0),
                              points=[(x, y, z), (x + vx * arrow_s, y + vy * arrow_s, z + vz * arrow_s)]))
        out.append(MarkerSpec(f"{ns}/ids", tid, MARKER_TEXT, (x, y, z + h / 2.0 + 0.25), (0.0, 0.0, 0.0, 1.0),
                              (0.0, 0.0, 0.3), (1.0, 1.0, 1.0, 1.0), text=str(tid)))
    return out
