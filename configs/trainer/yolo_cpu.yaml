# YOLOv4-tiny person detector on a 2-core CPU in under an hour:
#   python train.py detector=yolo_person_tiny trainer=yolo_cpu
# Measured 2026-12-15 (2 cores, alone): 22 min 46 s, 1.3 steps/s; simulator val AP50 0.610, AP 0.281 at step
# 1500 (0.525 at 1000), still rising: the 0.70 AP50 target needs more steps (e.g. trainer.steps=3000, untested).
# Fields: TrainerConfig in configs/schema.py (docs/config.md).
defaults:
  - /schema/trainer/base@_here_
  - _self_

steps: 3000
batch_size: 8
lr: 0.002
weight_decay: 0.05
one_cycle:
  pct_start: 0.15
eval_every: 500
ckpt_every: 250
log_every: 10
num_workers: 1
device: cpu
cpu_bf16: true
