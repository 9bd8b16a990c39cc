"""The robot's runtime: everything numeric that training and deployment share.

Depends on numpy, scipy, opencv and onnxruntime only: never torch, never open3d (a test enforces it).
Box convention for the whole project: see :mod:`runtime.boxes`.
"""
from .boxes import as_boxes, box_corners, bev_corners, count_points_in_boxes, points_in_boxes
from .calib import CameraCalib, KittiCalib, RigCalib, default_jackal_rig
from .iou import giou_3d, intersection_volume, iou_3d, iou_bev
from .points import clean_points
from .transforms import apply_se3, invert_se3, make_se3
from .detector2d import Detector2D
from .detector3d import Detector3D
from .onnx_meta import ModelFileError
from .pipeline import Frame, Pipeline
from .realtime import paced_replay

__all__ = [
    "as_boxes", "box_corners", "bev_corners", "count_points_in_boxes", "points_in_boxes",
    "CameraCalib", "KittiCalib", "RigCalib", "default_jackal_rig",
    "giou_3d", "intersection_volume", "iou_3d", "iou_bev",
    "clean_points", "apply_se3", "invert_se3", "make_se3",
    "Detector2D", "Detector3D", "ModelFileError", "Frame", "Pipeline", "paced_replay",
]
