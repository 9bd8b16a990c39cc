"""Shared pieces of the schemas: the enums of the root keys and a few facts and choice lists."""
import re
from enum import Enum
from typing import Any

try:  # OmegaConf's marker for a mandatory value is the literal string "???"
    from omegaconf import MISSING
except ImportError:  # pragma: no cover
    MISSING: Any = "???"

__all__ = ["KITTI_LIDAR_HEIGHT", "YOLO_VARIANTS", "Split", "DatasetKind", "MISSING"]

#: Height of the KITTI Velodyne HDL-64E above the road (m); a fact of the KITTI rig, not a parameter.
KITTI_LIDAR_HEIGHT = 1.73
YOLO_VARIANTS = ("yolov4", "yolov4-tiny")

_DEVICE_RE = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


class _StrEnum(str, Enum):
    """A str-valued enum: ``Split.test == "test"`` and ``f"{Split.test}" == "test"``.

    OmegaConf validates an enum field at compose time against the member *names* (here equal to the values),
    so ``split=tset`` fails naming the key and listing the valid values.
    """

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class Split(_StrEnum):
    train = "train"
    val = "val"
    test = "test"
    #: the simulator's KITTI-AGV-geometry test split (``generation.splits.test_kitti``, docs/sim.md); for robot
    #: data, a ``<root>/test_kitti`` folder
    test_kitti = "test_kitti"


class DatasetKind(_StrEnum):
    sim = "sim"              # simulated sequences (numpy only, the embedded default)
    kitti_agv = "kitti_agv"  # KITTI object data shifted / rotated to look like the Jackal's sensor
    robot = "robot"          # recordings from the Jackal (rosbags)
