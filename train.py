"""Train a detector with the generic trainer (:mod:`training.trainer`).

    python train.py detector=tanet_ped                                  # one process
    torchrun --nproc_per_node=2 train.py detector=tanet_ped trainer=smoke   # DDP, one process per GPU/CPU
    python train.py detector=tanet_ped trainer=tanet_cpu                # trainer.cpu_processes=2: reruns as the line above

The run folder is ``${work_dir}/train/<detector.name>/<trainer.run_name or <trainer option>-<config hash>>``
(not Hydra's timestamped directory), so running the same command again resumes from its ``last.pt``.
``detector=toy`` is the tiny regression task used by the tests (:mod:`training.toy_task`).
"""
from __future__ import annotations

import json
import logging
import subprocess
import sys
from typing import Dict

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import configs

log = logging.getLogger("train")


@hydra.main(config_path="configs", config_name="config", version_base=configs.VERSION_BASE)
def main(cfg: DictConfig) -> Dict[str, float]:
    """Compose, build the task of ``detector.name``, train (or resume), log the final metrics."""
    conf = configs.to_dataclass(cfg)
    from training.launch import relaunch_command

    relaunch = relaunch_command(conf.trainer.cpu_processes, conf.trainer.device, __file__, sys.argv[1:])
    if relaunch is not None:  # trainer.cpu_processes > 1: the same command as DDP ranks (training/launch.py)
        log.info("trainer.cpu_processes=%d: %s", conf.trainer.cpu_processes, " ".join(relaunch))
        raise SystemExit(subprocess.run(relaunch).returncode)
    from training.checkpoint import config_hash
    from training.registry import build_task
    from training.trainer import Trainer, run_folder

    plain = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    plain.pop("hydra", None)  # type: ignore[union-attr]
    run_hash = config_hash(plain)  # type: ignore[arg-type]
    trainer_option = HydraConfig.get().runtime.choices.get("trainer") or "trainer"
    out_dir = run_folder(conf.work_dir, conf.detector.name, conf.trainer.run_name, trainer_option, run_hash)
    task = build_task(conf)
    metrics = Trainer(task, conf.trainer, out_dir, conf.seed, config=plain, run_hash=run_hash).fit()  # type: ignore[arg-type]
    log.info("final metrics (%s): %s", out_dir, json.dumps(metrics, sort_keys=True))
    return metrics


if __name__ == "__main__":
    configs.register_configs()
    from training.toy_task import register_toy_config

    register_toy_config()  # detector=toy (tests, CI); not a YAML option, see training/toy_task.py
    main()
