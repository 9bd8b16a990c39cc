# @package _global_
# TANet-ped on a 2-core CPU in under 15 minutes (target: val +-10 m AP3D@0.25 >= 0.85 and @0.50 >= 0.60, not met).
#   python train.py detector=tanet_ped trainer=tanet_cpu
# Measured 2026-12-17 alone on the machine from step 0: 4400 steps in 11 min 59 s (5.4-6.9 steps/s, one evaluation
# of 27 s), val AP3D@0.25 0.796, @0.50 0.429, APBEV 0.798 / 0.529; the test split AP3D 0.847 / 0.469.
# The earlier preset (stride 1, 100 points per pillar, IoU 0.5 / 0.35, 6000 steps: 44 min) reached 0.900 / 0.714;
# docs/training.md gives its overrides and the profile.
# What makes it fast (profile: docs/training.md, bench/bench_train_step.py):
# * output stride 2 (layer_strides [2, 2, 1], upsample_strides [1, 2, 2]): the heads, PSA and the target
#   assignment run on a 50 x 50 map (5 000 anchors, 0.4 m apart) instead of 100 x 100 (20 000) -- PointPillars'
#   0.32 m anchor spacing for KITTI pedestrians is of the same order;
# * at most 32 points per pillar (PointPillars' value; the paper's TANet keeps 100): 62 % of the points of a
#   training sweep, the dense near-range pillars thinned;
# * one intra-op thread beside the one DataLoader worker (two OpenMP threads spin against the worker on two
#   cores; with OpenBLAS spinning in the worker the old preset fell from 2.0 to 1.4 steps/s).
# A trainer option that also narrows the network (TANet-ped only: with another detector `detector.arch` is an
# unknown key and composition fails). Command-line overrides still win, e.g. detector.arch.num_filters=[...].
# Fields: TrainerConfig and TANetPedConfig in configs/schema/ (docs/config.md).
defaults:
  - /schema/trainer/base@trainer
  - _self_

trainer:
  steps: 4400
  eval_every: 4400
  ckpt_every: 500
  log_every: 50
  num_workers: 1
  num_threads: 1
  device: cpu

detector:
  max_points_per_pillar: 32
  # With anchors 0.4 m apart only 25 % of the simulator's val pedestrians have an anchor at BEV IoU >= 0.5
  # (0.35 per box on average; at stride 1: 57 %, 1.5), so the positives are SECOND's pedestrian thresholds
  # (0.35 / 0.2: 1.9 anchors per box, as many as stride 1 gets at 0.5).
  matched_threshold: 0.35
  unmatched_threshold: 0.2
  arch:
    ta_boost_channels: 16
    pillar_channels: 16
    layer_nums: [1, 2, 2]
    layer_strides: [2, 2, 1]
    num_filters: [16, 32, 64]
    upsample_strides: [1, 2, 2]
    upsample_filters: 32
    psa_reduce_channels: 8
