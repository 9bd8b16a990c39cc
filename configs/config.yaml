# Root config of train.py / export.py / eval.py. Every key, its default and unit: docs/config.md.
# The schema (configs/schema/, stored as `base_config` by configs.schema.register_configs()) is the base;
# this file's own keys come next (_self_), then one option of each group.
defaults:
  - base_config
  - _self_
  - dataset: sim
  - detector: tanet_ped
  - trainer: default
  - runtime: default

# Seed of the training RNGs (torch, numpy, python); the dataset splits have their own seeds.
seed: 0
# Which split eval.py evaluates (train | val | test).
split: train
# Root of all run outputs (relative paths are relative to the directory the command is started from).
work_dir: outputs
# Root of downloaded / generated / cached data; dataset roots default below it.
data_root: data_cache

hydra:
  callbacks:
    # after `eval.py -m eval.kitti_tracking_root=...`: one table of the tracker sweep (evaluation/tracker_sweep.py)
    tracker_sweep:
      _target_: evaluation.tracker_sweep.SweepTable
  run:
    dir: ${work_dir}/logs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${work_dir}/multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
