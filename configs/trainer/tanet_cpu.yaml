# @package _global_
# TANet-ped on a 2-core CPU (target: under an hour, val +-10 m AP3D@0.25 >= 0.85 and @0.50 >= 0.60). Measured
# 2026-12-15 alone on the machine, simulator val split, +-10 m RoI: 6000 steps in 44 min 01 s (2.3-2.7 steps/s,
# two evaluations of 71 s and 82 s included) -> AP3D@0.25 0.900, @0.50 0.714 (0.782 / 0.451 at step 3000).
# The speed needs num_threads 1 and the trainer's one-BLAS-thread DataLoader workers: with OpenBLAS spinning in the
# worker the same run fell from 2.0 to 1.4 steps/s after its first pass (~64 min projected), and with two OpenMP
# threads as well (earlier runs) it went at 1.5-1.7 steps/s.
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
