"""The robot's on-disk sequence format (KITTI-like, one folder per sequence) and its reader / writer.

Modules: :mod:`.reading`, :mod:`.writing`, :mod:`.validation` (constants, errors, checks); every public name is
re-exported here.

Layout of one sequence (see ``docs/formats.md`` for every column)::

    <root>/<sequence>/
      meta.json                     format name + version, camera names (rig order), frame count, free meta
      calib/rig.json                RigCalib: intrinsics, T_lidar_from_cam per camera, lidar_height (m)
      poses.txt                     frame_id + 12 numbers (3 x 4 T_world_from_lidar, row-major) per line
      timestamps.txt                frame_id + seconds per line, strictly increasing
      velodyne/<frame_id>.bin       little-endian float32 x, y, z, intensity (LiDAR frame, metres)
      label_3d/<frame_id>.txt       class track_id ignore x y z l w h yaw num_points truncation occlusion score
      image_<cam>/<frame_id>.png    colour (BGR on disk as cv2 writes it; RGB in memory)
      depth_<cam>/<frame_id>.png    uint16 depth in millimetres, 0 = invalid
      label_2d_<cam>/<frame_id>.txt class track_id ignore x1 y1 x2 y2 truncation occlusion score

The frame order is the order of ``timestamps.txt`` (and ``poses.txt``, which must list the same frames).
Floats are written with ``repr`` (shortest string that parses back to the same float64), so
``write -> read`` is bit-exact; points are binary float32. Every file is written to a hidden temporary file
then ``os.replace``-d; the index files (``poses.txt``, ``timestamps.txt``, ``meta.json``) are written after
the frames' data files, on :meth:`RobotSequenceWriter.flush` / :meth:`~RobotSequenceWriter.close`, so an
index never names a frame whose files are incomplete.

Optional streams: a missing ``image_<cam>`` / ``depth_<cam>`` file reads back as ``None``; a missing
``label_2d_<cam>`` file as no 2D boxes; a missing ``label_3d/`` folder as an unlabelled sequence (no boxes,
``meta['labelled'] = False``). ``velodyne/<frame_id>.bin`` is required for every indexed frame, and so is
``label_3d/<frame_id>.txt`` once ``label_3d/`` exists.
"""
from .reading import (RobotSequence, list_sequences, read_label_2d, read_label_3d, read_points, read_poses,
                      read_timestamps)
from .validation import (FORMAT_NAME, FORMAT_VERSION, LABEL_2D_FIELDS, LABEL_3D_FIELDS, POINT_BYTES, POINT_DTYPE,
                         POINT_FIELDS, RobotFormatError)
from .writing import RobotSequenceWriter, format_label_2d, format_label_3d

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LABEL_3D_FIELDS",
    "LABEL_2D_FIELDS",
    "POINT_FIELDS",
    "POINT_DTYPE",
    "POINT_BYTES",
    "RobotFormatError",
    "RobotSequenceWriter",
    "RobotSequence",
    "list_sequences",
    "format_label_3d",
    "format_label_2d",
    "read_label_3d",
    "read_label_2d",
    "read_points",
    "read_timestamps",
    "read_poses",
]
