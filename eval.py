"""Evaluate the exported robot pipeline on a split (library code: :mod:`evaluation.run_eval`).

    python eval.py split=test                                  # ${work_dir}/export on the simulator's test split
    python eval.py split=test eval.max_frames=100 eval.ablation=false
    python eval.py split=val eval.data_dir=/data/robot/val eval.export_dir=/tmp/robot
    python eval.py -m eval.kitti_tracking_root=../shared/data/kitti_tracking_dev runtime/tracker=ab3dmot \
        runtime.tracker.lost_max_age_s=0,1,2        # KITTI tracking mode: a tracker sweep, one table at the end

Writes ``${eval.out_dir}`` (default ``${work_dir}/eval/<split>``): ``metrics.json``, ``report.md`` and PNG figures
(see docs/config.md, ``eval``). Exits with status 2 and a one-line message when there is nothing to evaluate
(no export, no sequence).
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Dict

import hydra
from omegaconf import DictConfig

import configs

log = logging.getLogger("eval")


@hydra.main(config_path="configs", config_name="config", version_base=configs.VERSION_BASE)
def main(cfg: DictConfig) -> Dict[str, Any]:
    """Compose, run the pipeline over the split, write the metrics, report and figures."""
    conf = configs.to_dataclass(cfg)
    if conf.eval.kitti_tracking_root:
        from hydra.core.hydra_config import HydraConfig

        from evaluation.tracker_sweep import run_job

        hc = HydraConfig.get()
        try:
            return run_job(conf, Path(hc.runtime.output_dir), list(hc.overrides.task))
        except FileNotFoundError as exc:
            log.error("eval: %s", exc)
            sys.exit(2)
    from evaluation.run_eval import EvalInputError, run_eval

    try:
        return run_eval(conf)
    except EvalInputError as exc:
        log.error("eval: %s", exc)
        sys.exit(2)


if __name__ == "__main__":
    configs.register_configs()
    main()
