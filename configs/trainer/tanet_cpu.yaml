# @package _global_
# TANet-ped on a 2-core CPU in about 15 minutes (target: val +-10 m AP3D@0.25 >= 0.85 and @0.50 >= 0.60).
#   python train.py detector=tanet_ped trainer=tanet_cpu
# Measured figures and the profile: docs/training.md ("The CPU presets, from step 0").
# What makes it fast (profile: docs/training.md, bench/bench_train_step.py):
# * the coarse (CR) anchor targets are assigned in the DataLoader worker, beside the step (they depend on the
#   sample only); the training process assigns only the fine (FR) targets, which need the forward pass;
# * at most 32 points per pillar (PointPillars' value; the paper's TANet keeps 100): 62 % of the points of a
#   training sweep, the dense near-range pillars thinned;
# * one intra-op thread beside the one DataLoader worker (two OpenMP threads spin against the worker on two
#   cores; with OpenBLAS spinning in the worker the old preset fell from 2.0 to 1.4 steps/s);
# * bfloat16 autocast for the 2D part (backbone, PSA, heads; the pillar net stays float32: models/tanet/detector.py)
#   with channels-last weights, oneDNN's AMX path: the training process 282 -> 191-222 ms a step, 3 000 steps in
#   13 min 53 s instead of 19 min 12 s (docs/training.md, session 13). 3 200 steps keep it under 15 min.
# Output stride 1 (anchors 0.2 m apart, IoU 0.5 / 0.35 as the paper): stride 2 (layer_strides [2, 2, 1],
# upsample_strides [1, 2, 2], IoU 0.35 / 0.2) runs 1.5x more steps per second but its AP3D@0.50 stays near 0.5.
# A trainer option that also narrows the network (TANet-ped only: with another detector `detector.arch` is an
# unknown key and composition fails). Command-line overrides still win, e.g. detector.arch.num_filters=[...].
# Fields: TrainerConfig and TANetPedConfig in configs/schema/ (docs/config.md).
defaults:
  - /schema/trainer/base@trainer
  - _self_

trainer:
  steps: 3200
  eval_every: 1600
  ckpt_every: 500
  log_every: 50
  num_workers: 1
  num_threads: 1
  device: cpu
  cpu_bf16: true
  channels_last: true

detector:
  max_points_per_pillar: 32
  matched_threshold: 0.5
  unmatched_threshold: 0.35
  arch:
    ta_boost_channels: 16
    pillar_channels: 16
    layer_nums: [1, 2, 2]
    layer_strides: [1, 2, 2]
    num_filters: [16, 32, 64]
    upsample_strides: [1, 2, 4]
    upsample_filters: 32
    psa_reduce_channels: 8
