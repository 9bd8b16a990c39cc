"""Structured-config schemas (dataclasses) for every Hydra config group, and their registration.

One module per section, named as a user types it: :mod:`.dataset`, :mod:`.detector`, :mod:`.trainer`,
:mod:`.runtime` (a re-export of :mod:`runtime.config`, where the runtime section lives so the robot can validate
``runtime.json`` without ``configs``), :mod:`.export`, :mod:`.eval`, and :mod:`.root` (the root keys and
:func:`register_configs`); the shared range checks are :mod:`runtime.schema_checks`. Every name is re-exported
here, so ``from configs.schema import TrackerConfig`` works as before (docs/config.md points to each file).

Every parameter has exactly one home:

* group parameters (``dataset``, ``detector``, ``trainer``, ``runtime``) have their default in the dataclass
  field below; the option YAML files under ``configs/<group>/`` only select a schema and set what makes that
  option different (e.g. ``detector/yolo_person_tiny.yaml`` sets ``variant: yolov4-tiny``);
* the root keys (``seed``, ``split``, ``work_dir``, ``data_root``) are typed here and valued in
  ``configs/config.yaml`` (the root is only ever built by Hydra composition);
* derived values (``TANetPedConfig.floor_z``, ``.anchor_z_centre``, ``.grid_size``,
  ``YoloPersonConfig.num_classes``) are properties, never stored.

Nothing happens at import time: the schemas enter Hydra's ConfigStore only when :func:`register_configs` is
called (the entry points and :func:`configs.compose_config` do that). The dataclasses import without Hydra.

Type and key checks (unknown key, wrong type, bad enum value) are done by OmegaConf at compose time; the
semantic checks in the ``__post_init__`` methods run when the config becomes dataclasses
(:func:`configs.to_dataclass`, called by :func:`configs.compose_config` unless ``validate=False``) or when a
dataclass is constructed directly. Every error message names the full key, e.g. ``detector.voxel_size``.

Units: metres, seconds, radians unless the field name says otherwise (``_deg``); frames as in
:mod:`runtime.boxes` (LiDAR frame, x forward, y left, z up, origin at the sensor).
"""
from .common import KITTI_LIDAR_HEIGHT, MISSING, YOLO_VARIANTS, DatasetKind, Split
from .dataset import DatasetConfig, KittiConfig, apply_overrides
from .detector import (AnchorConfig, DetectorConfig, TANetArchConfig, TANetAugmentConfig, TANetLossConfig,
                       TANetPedConfig, ToyConfig, YoloAugmentConfig, YoloLossConfig, YoloPersonConfig)
from .eval import EvalConfig
from .export import ExportConfig, Int8Config
from .root import Config, register_configs
from .runtime import (MODEL_VARIANTS, TRACKER_KALMAN_PRESETS, TRACKER_MATCHERS, TRACKER_METRICS, TRACKER_MODES,
                      TRACKER_ORIENTATION_FLIPS, ConversionConfig, FusionConfig, OnnxConfig, PipelineConfig,
                      RuntimeConfig, TrackerClassConfig, TrackerConfig)
from .trainer import OneCycleConfig, TrainerConfig

__all__ = [
    "KITTI_LIDAR_HEIGHT", "TRACKER_METRICS", "TRACKER_MATCHERS", "TRACKER_MODES", "TRACKER_KALMAN_PRESETS",
    "TRACKER_ORIENTATION_FLIPS", "YOLO_VARIANTS", "MODEL_VARIANTS", "MISSING",
    "Split", "DatasetKind",
    "KittiConfig", "DatasetConfig", "apply_overrides",
    "DetectorConfig", "AnchorConfig", "TANetArchConfig", "TANetLossConfig", "TANetAugmentConfig",
    "TANetPedConfig", "YoloAugmentConfig", "YoloLossConfig", "YoloPersonConfig",
    "ToyConfig",
    "OneCycleConfig", "TrainerConfig",
    "OnnxConfig", "FusionConfig", "ConversionConfig", "TrackerClassConfig", "TrackerConfig", "PipelineConfig",
    "RuntimeConfig",
    "Int8Config", "ExportConfig", "EvalConfig",
    "Config", "register_configs",
]
