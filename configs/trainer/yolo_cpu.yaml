# YOLOv4-tiny person detector on a 2-core CPU (target: under an hour, simulator val AP50 >= 0.70):
#   python train.py detector=yolo_person_tiny trainer=yolo_cpu
# Measured 2026-12-15 alone on the machine (with yolo_person_tiny.yaml's mosaic 1.0 / [0.4, 1.2] and 3 GiB image
# cache): 4200 steps in 43 min 26 s (median 1.72 steps/s, four evaluations of ~21 s), val (300 images, 789 people)
# AP50 0.721, AP@[.5:.95] 0.421, AP75 0.417, AP small / medium / large 0.101 / 0.421 / 0.627; AP50 of the EMA
# weights 0.613 / 0.676 / 0.708 / 0.721 at steps 1050 / 2100 / 3150 / 4200.
# Earlier, without EMA, mosaic 0.5, image cache: 3000 steps 46 min 26 s AP50 0.678; 3800 steps with mosaic_scale
# [0.4, 1.2] 49 min 35 s AP50 0.687 (0.496 at step 950: the EMA mostly speeds the middle of the run up).
# Person-shaped anchors (datasets.yolo_anchors) did not help (0.671 vs 0.678 at 3000 steps).
# Fields: TrainerConfig in configs/schema.py (docs/config.md).
defaults:
  - /schema/trainer/base@_here_
  - _self_

steps: 4200
batch_size: 8
lr: 0.002
weight_decay: 0.05
one_cycle:
  pct_start: 0.15
eval_every: 1050
ckpt_every: 250
log_every: 10
num_workers: 1
device: cpu
cpu_bf16: true
# evaluate / select / export an exponential moving average of the weights (spans ~500 steps at the end)
ema_decay: 0.998
ema_ramp_steps: 200
