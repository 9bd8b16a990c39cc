# @package _global_
# TANet-ped on a 2-core CPU at twice the tanet_cpu schedule: the preset that reaches the accuracy targets
# (val +-10 m AP3D@0.25 >= 0.85 and @0.50 >= 0.60), not the 15-minute one.
#   python train.py detector=tanet_ped trainer=tanet_cpu_long
# Measured 2026-12-18 on simulator v4 from step 0 (docs/training.md, session 14): val AP3D 0.878 / 0.602, APBEV
# 0.879 / 0.691 (steps 1600 / 3200 / 4800: 0.646 / 0.238, 0.768 / 0.343, 0.867 / 0.534). That run took 40 min 56 s
# with other jobs beside it; alone it takes about 28 min (4.0-4.7 steps/s and four evaluations of ~65 s).
# Everything else is tanet_cpu's (see that file).
defaults:
  - /trainer/tanet_cpu
  - _self_

trainer:
  steps: 6400
  eval_every: 1600
