"""ROS 2 messages of one pipeline step (``rosbags``' typestore, no ROS installation): what the MCAP bag and the live
Foxglove view publish.

Channels (topic -> type), per LiDAR sweep, stamped with the sweep's timestamp:

* ``/lidar/points`` ``sensor_msgs/msg/PointCloud2`` (frame ``lidar``): x, y, z, intensity float32;
* ``/detections/markers`` ``visualization_msgs/msg/MarkerArray`` (frame ``lidar``): namespaces ``lidar`` (green),
  ``camera`` (blue), ``fused`` (white wireframe) boxes;
* ``/tracks/markers`` ``visualization_msgs/msg/MarkerArray`` (frame ``world``): namespace ``tracks`` (a box per
  track coloured by id), ``track_ids`` (its id as text), ``track_velocity`` (arrows, m/s over 1 s);
* ``/tracks`` ``jackal_ped_msgs/msg/TrackArray`` (frame ``world``): the typed tracks for a planner
  (:data:`TRACK_MSG`, :data:`TRACK_ARRAY_MSG`);
* ``/tf`` ``tf2_msgs/msg/TFMessage``: ``world -> lidar`` from the frame's pose; ``/tf_static``: ``lidar -> cam<i>``
  from the rig (once);
* ``/cam<i>/image/compressed`` ``sensor_msgs/msg/CompressedImage`` (frame ``cam<i>``): JPEG with the camera
  detector's 2D boxes drawn, on the sweeps that have camera images.

Frames: ``world`` (the poses' frame), ``lidar`` (the LiDAR frame, x forward, y left, z up), ``cam<i>`` (optical:
x right, y down, z forward). Boxes are the project convention (x, y, z, l, w, h, yaw), z at the centre.
"""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from ..style import id_rgb
from ..transforms import rot_to_quat, yaw_to_quat

__all__ = ["TRACK_MSG", "TRACK_ARRAY_MSG", "TOPICS", "make_typestore", "default_msg", "stamp", "header",
           "point_cloud2", "box_markers", "track_markers", "track_array", "tf_message", "static_tfs",
           "compressed_image", "msgdef"]

TRACK_MSG = """# One tracked pedestrian (frame: the TrackArray's header).
uint64 id
geometry_msgs/Pose pose
geometry_msgs/Vector3 size
geometry_msgs/Vector3 velocity
float32 confidence
uint32 hits
uint32 age
uint32 time_since_update
"""
# pose: box centre (m) and orientation (yaw about +z); size: l, w, h (m); velocity: m/s in the header's frame;
# confidence: score of the last matched detection; hits / age / time_since_update: sweeps (runtime.tracker).
TRACK_ARRAY_MSG = """std_msgs/Header header
jackal_ped_msgs/Track[] tracks
"""
#: topic -> message type of the fixed channels (cameras add ``/cam<i>/image/compressed``).
TOPICS = {
    "/lidar/points": "sensor_msgs/msg/PointCloud2",
    "/detections/markers": "visualization_msgs/msg/MarkerArray",
    "/tracks/markers": "visualization_msgs/msg/MarkerArray",
    "/tracks": "jackal_ped_msgs/msg/TrackArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
_NS_COLOUR = {"lidar": (0.2, 0.9, 0.2, 0.6), "camera": (0.2, 0.5, 1.0, 0.6), "fused": (1.0, 1.0, 1.0, 0.9)}


def make_typestore() -> Any:
    """ROS 2 Humble's types plus ``jackal_ped_msgs/msg/Track`` and ``TrackArray``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(TRACK_MSG, "jackal_ped_msgs/msg/Track"))
    types.update(get_types_from_msg(TRACK_ARRAY_MSG, "jackal_ped_msgs/msg/TrackArray"))
    ts.register(types)
    return ts


def msgdef(ts: Any, typename: str) -> str:
    """The concatenated ``ros2msg`` definition (with dependencies) of ``typename``, as MCAP / Foxglove expect."""
    return ts.generate_msgdef(typename, ros_version=2)[0]


_BASE_DEFAULT = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}


def default_msg(ts: Any, typename: str) -> Any:
    """A message of ``typename`` with every field at its zero value (nested messages built the same way)."""

    _consts, fields = ts.fielddefs[typename]  # kinds: 1 base, 2 message, 3 fixed array, 4 sequence
    values = {}
    for name, (kind, spec) in fields:
        kind = int(kind)
        if kind == 1:  # BASE
            base = spec[0]
            values[name] = _BASE_DEFAULT.get(base, 0)
        elif kind == 2:  # NAME: a nested message
            values[name] = default_msg(ts, spec)
        elif kind == 3:  # ARRAY (fixed size)
            (sub_kind, sub), n = spec
            if int(sub_kind) == 1:
                values[name] = np.zeros(n, dtype=_np_dtype(sub[0]))
            else:
                values[name] = [default_msg(ts, sub) for _ in range(n)]
        else:  # SEQUENCE
            (sub_kind, sub), _ = spec
            values[name] = np.zeros(0, dtype=_np_dtype(sub[0])) if int(sub_kind) == 1 and sub[0] != "string" else []
    return ts.types[typename](**values)


def _np_dtype(base: str) -> Any:
    return {"float32": np.float32, "float64": np.float64, "uint8": np.uint8, "int8": np.int8, "uint16": np.uint16,
            "int16": np.int16, "uint32": np.uint32, "int32": np.int32, "uint64": np.uint64, "int64": np.int64,
            "bool": np.bool_, "byte": np.uint8, "char": np.uint8}.get(base, np.float64)


def stamp(ts: Any, t: float) -> Any:
    """``builtin_interfaces/msg/Time`` of ``t`` seconds."""
    ns = int(round(t * 1e9))
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ts: Any, t: float, frame: str) -> Any:
    return ts.types["std_msgs/msg/Header"](stamp=stamp(ts, t), frame_id=frame)


def _quat_yaw(ts: Any, yaw: float) -> Any:
    x, y, z, w = yaw_to_quat(yaw)
    return ts.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _quat_matrix(ts: Any, R: np.ndarray) -> Any:
    x, y, z, w = (float(v) for v in rot_to_quat(R))
    return ts.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def point_cloud2(ts: Any, t: float, points: np.ndarray, frame: str = "lidar") -> Any:
    """``(N, >=3)`` points (x, y, z[, intensity]) -> PointCloud2 with float32 x, y, z, intensity (little-endian)."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, np.shape(points)[1] if np.ndim(points) == 2 else 4)
    if pts.shape[1] < 4:
        pts = np.column_stack([pts[:, :3], np.zeros(len(pts), np.float32)])
    pts = np.ascontiguousarray(pts[:, :4])
    PF = ts.types["sensor_msgs/msg/PointField"]
    fields = [PF(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(("x", "y", "z", "intensity"))]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=header(ts, t, frame), height=1, width=len(pts), fields=fields, is_bigendian=False, point_step=16,
        row_step=16 * len(pts), data=pts.view(np.uint8).reshape(-1), is_dense=True)


def _marker(ts: Any, t: float, frame: str, ns: str, mid: int, mtype: int, rgba: tuple, **fields: Any) -> Any:
    m = default_msg(ts, "visualization_msgs/msg/Marker")
    m.header, m.ns, m.id, m.type, m.action = header(ts, t, frame), ns, int(mid), int(mtype), 0
    m.color = ts.types["std_msgs/msg/ColorRGBA"](r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]),
                                                  a=float(rgba[3]))
    m.lifetime = ts.types["builtin_interfaces/msg/Duration"](sec=0, nanosec=200_000_000)  # 2 sweeps at 10 Hz
    for k, v in fields.items():
        setattr(m, k, v)
    return m


def _box_pose(ts: Any, box: np.ndarray) -> Any:
    P = ts.types["geometry_msgs/msg/Point"]
    return ts.types["geometry_msgs/msg/Pose"](position=P(x=float(box[0]), y=float(box[1]), z=float(box[2])),
                                              orientation=_quat_yaw(ts, float(box[6])))


def _vec(ts: Any, x: float, y: float, z: float) -> Any:
    return ts.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _deleteall(ts: Any, t: float, frame: str) -> Any:
    m = default_msg(ts, "visualization_msgs/msg/Marker")
    m.header, m.action = header(ts, t, frame), 3
    return m


def box_markers(ts: Any, t: float, boxes_by_ns: dict[str, np.ndarray], frame: str = "lidar") -> Any:
    """MarkerArray: a DELETEALL, then one CUBE per box of each namespace (``lidar``, ``camera``, ``fused``)."""
    markers = [_deleteall(ts, t, frame)]
    for ns, boxes in boxes_by_ns.items():
        rgba = _NS_COLOUR.get(ns, (1.0, 0.6, 0.0, 0.6))
        for i, b in enumerate(np.asarray(boxes, np.float64).reshape(-1, 7)):
            markers.append(_marker(ts, t, frame, ns, i, 1, rgba, pose=_box_pose(ts, b), scale=_vec(ts, *b[3:6])))
    return ts.types["visualization_msgs/msg/MarkerArray"](markers=markers)


def track_markers(ts: Any, t: float, tracks: np.ndarray, frame: str = "world") -> Any:
    """MarkerArray of the tracks: a box coloured by id, the id as text above it, the velocity as an arrow."""
    P = ts.types["geometry_msgs/msg/Point"]
    markers = [_deleteall(ts, t, frame)]
    for tr in tracks:
        tid, b, v = int(tr["id"]), np.asarray(tr["box"], np.float64), np.asarray(tr["velocity"], np.float64)
        rgb = id_rgb(tid)
        markers.append(_marker(ts, t, frame, "tracks", tid, 1, (*rgb, 0.8), pose=_box_pose(ts, b),
                               scale=_vec(ts, *b[3:6])))
        top = b.copy()
        top[2] += b[5] / 2 + 0.3
        markers.append(_marker(ts, t, frame, "track_ids", tid, 9, (1.0, 1.0, 1.0, 1.0), pose=_box_pose(ts, top),
                               scale=_vec(ts, 0.0, 0.0, 0.3), text=str(tid)))
        start = P(x=float(b[0]), y=float(b[1]), z=float(b[2]))
        end = P(x=float(b[0] + v[0]), y=float(b[1] + v[1]), z=float(b[2] + v[2]))
        markers.append(_marker(ts, t, frame, "track_velocity", tid, 0, (*rgb, 1.0), scale=_vec(ts, 0.05, 0.1, 0.1),
                               points=[start, end]))
    return ts.types["visualization_msgs/msg/MarkerArray"](markers=markers)


def track_array(ts: Any, t: float, tracks: np.ndarray, frame: str = "world") -> Any:
    """``jackal_ped_msgs/msg/TrackArray`` of the reported tracks (:data:`runtime.tracker.TRACK_DTYPE`)."""
    T = ts.types["jackal_ped_msgs/msg/Track"]
    out = []
    for tr in tracks:
        b, v = np.asarray(tr["box"], np.float64), np.asarray(tr["velocity"], np.float64)
        out.append(T(id=int(tr["id"]), pose=_box_pose(ts, b), size=_vec(ts, *b[3:6]), velocity=_vec(ts, *v),
                     confidence=float(tr["confidence"]), hits=int(tr["hits"]), age=int(tr["age"]),
                     time_since_update=int(tr["time_since_update"])))
    return ts.types["jackal_ped_msgs/msg/TrackArray"](header=header(ts, t, frame), tracks=out)


def _transform(ts: Any, t: float, parent: str, child: str, T: np.ndarray) -> Any:
    M = np.asarray(T, dtype=np.float64)
    tf = ts.types["geometry_msgs/msg/Transform"](translation=_vec(ts, *M[:3, 3]), rotation=_quat_matrix(ts, M[:3, :3]))
    return ts.types["geometry_msgs/msg/TransformStamped"](header=header(ts, t, parent), child_frame_id=child,
                                                          transform=tf)


def tf_message(ts: Any, t: float, pose: np.ndarray, world: str = "world", lidar: str = "lidar") -> Any:
    """``/tf``: ``world -> lidar`` from ``pose`` (``T_world_from_lidar``)."""
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=[_transform(ts, t, world, lidar, pose)])


def static_tfs(ts: Any, t: float, rig: Any, lidar: str = "lidar") -> Any:
    """``/tf_static``: ``lidar -> <camera name>`` of every rig camera (``T_lidar_from_cam``)."""
    return ts.types["tf2_msgs/msg/TFMessage"](
        transforms=[_transform(ts, t, lidar, cam.name, cam.T_lidar_from_cam) for cam in rig.cameras])


def compressed_image(ts: Any, t: float, image_rgb: np.ndarray, boxes_uvwh: np.ndarray | None, frame: str,
                     quality: int = 80) -> Any:
    """JPEG ``CompressedImage`` of an RGB image with the 2D boxes (u, v, w, h px) drawn in orange."""
    bgr = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2BGR)
    for u, v, w, h in np.asarray(boxes_uvwh if boxes_uvwh is not None else np.zeros((0, 4))).reshape(-1, 4):
        cv2.rectangle(bgr, (int(u), int(v)), (int(u + w), int(v + h)), (0, 140, 255), 2)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"{frame}: JPEG encoding failed for an image of shape {np.shape(image_rgb)}")
    return ts.types["sensor_msgs/msg/CompressedImage"](header=header(ts, t, frame), format="jpeg",
                                                       data=np.frombuffer(buf.tobytes(), np.uint8))
