"""The root config (``seed``, ``split``, ``work_dir``, ``data_root`` and the groups) and its Hydra registration.
"""
import math
from dataclasses import dataclass, field
from typing import Any

from .common import KITTI_LIDAR_HEIGHT, MISSING, DatasetKind, Split
from runtime.schema_checks import fail
from .dataset import DatasetConfig
from .detector import DetectorConfig, TANetPedConfig, YoloPersonConfig
from .trainer import TrainerConfig
from .export import ExportConfig
from .eval import EvalConfig
from runtime.config import RuntimeConfig

__all__ = ["Config", "register_configs"]


@dataclass
class Config:
    """The root. Scalars are valued in ``configs/config.yaml``; the groups come from the defaults list."""

    #: Seed of the training RNGs (torch, numpy, python); the dataset splits have their own seeds.
    seed: int = MISSING
    split: Split = MISSING
    #: Root of all run outputs (Hydra run directories, checkpoints, exports, reports).
    work_dir: str = MISSING
    #: Root of the downloaded / generated / cached data.
    data_root: str = MISSING
    dataset: DatasetConfig = MISSING
    detector: DetectorConfig = MISSING
    trainer: TrainerConfig = MISSING
    runtime: RuntimeConfig = MISSING
    #: ``export.py`` settings (not a group: always present).
    export: ExportConfig = field(default_factory=ExportConfig)
    #: ``eval.py`` settings (not a group: always present).
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.dataset, DatasetConfig):  # built by hand, groups left MISSING
            return
        lidar_height = getattr(self.detector, "lidar_height", None)
        if self.dataset.kind == DatasetKind.kitti_agv and lidar_height is not None:
            expected = KITTI_LIDAR_HEIGHT - lidar_height
            if not math.isclose(self.dataset.kitti.height_shift, expected, abs_tol=1e-6):
                fail("dataset.kitti.height_shift", self.dataset.kitti.height_shift,
                      f"KITTI data shifted by this would not put the floor at detector.lidar_height={lidar_height:g}"
                      f" below the sensor; expected {KITTI_LIDAR_HEIGHT:g} - {lidar_height:g} = {expected:g}")


#: ConfigStore entries: (group, name, node). Option YAMLs extend them with ``- /schema/<group>/<name>@_here_``.
_SCHEMAS = (
    (None, "base_config", Config),
    ("schema/dataset", "base", DatasetConfig),
    ("schema/detector", "tanet_ped", TANetPedConfig),
    ("schema/detector", "yolo_person", YoloPersonConfig),
    ("schema/trainer", "base", TrainerConfig),
    ("schema/runtime", "base", RuntimeConfig),
)


def register_configs(cs: Any = None) -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent: storing again overwrites the same entries).

    Call it once before ``@hydra.main`` runs (``if __name__ == "__main__": register_configs(); main()``) or
    use :func:`configs.compose_config`, which calls it.
    """
    if cs is None:
        from hydra.core.config_store import ConfigStore

        cs = ConfigStore.instance()
    for group, name, node in _SCHEMAS:
        cs.store(group=group, name=name, node=node)
