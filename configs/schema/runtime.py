"""``runtime``: the torch-free robot pipeline (ONNX sessions, thresholds, conversion, fusion, tracker).

Its schema lives in :mod:`runtime.config` (the ground floor: the robot's runtime reads and validates
``runtime.json`` with it and must not import ``configs``); this module re-exports it for the Hydra side.
"""
from runtime.config import (MODEL_VARIANTS, TRACKER_KALMAN_PRESETS, TRACKER_MATCHERS, TRACKER_METRICS,
                            TRACKER_MODES, TRACKER_ORIENTATION_FLIPS, ConversionConfig, FusionConfig, OnnxConfig,
                            PipelineConfig, RuntimeConfig, TrackerClassConfig, TrackerConfig)

__all__ = ["MODEL_VARIANTS", "TRACKER_KALMAN_PRESETS", "TRACKER_MATCHERS", "TRACKER_METRICS", "TRACKER_MODES",
           "TRACKER_ORIENTATION_FLIPS", "ConversionConfig", "FusionConfig", "OnnxConfig", "PipelineConfig",
           "RuntimeConfig", "TrackerClassConfig", "TrackerConfig"]
