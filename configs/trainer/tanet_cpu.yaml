# @package _global_
# TANet-ped on a 2-core CPU (target: under an hour, val +-10 m AP3D@0.25 >= 0.85 and @0.50 >= 0.60). Measured
# 2026-12-15 on the simulator val split: 6000 steps -> AP3D@0.25 0.886, @0.50 0.719 (0.716 / 0.407 at 3000), but
# ~70 min with the CPU to itself (the measured run shared it: 1 h 46 min); 4000 steps (trainer.steps=4000) ->
# 0.799 / 0.619 in 45.7 min alone (1.5-1.7 steps/s). Neither meets both targets: not yet an under-an-hour preset.
#   python train.py detector=tanet_ped trainer=tanet_cpu
# A trainer option that also narrows the network (TANet-ped only: with another detector `detector.arch` is an
# unknown key and composition fails). Command-line overrides still win, e.g. detector.arch.num_filters=[...].
# Fields: TrainerConfig and TANetPedConfig in configs/schema.py (docs/config.md).
defaults:
  - /schema/trainer/base@trainer
  - _self_

trainer:
  steps: 6000
  eval_every: 3000
  ckpt_every: 500
  log_every: 50
  num_workers: 1
  # One intra-op thread beside the one DataLoader worker (two OpenMP threads spin against the worker on two cores).
  num_threads: 1
  device: cpu

detector:
  arch:
    ta_boost_channels: 16
    pillar_channels: 16
    layer_nums: [1, 2, 2]
    num_filters: [16, 32, 64]
    upsample_filters: 32
    psa_reduce_channels: 8
