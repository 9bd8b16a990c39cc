# YOLOv4-tiny person detector on a 2-core CPU (target: under an hour, simulator val AP50 >= 0.70):
#   python train.py detector=yolo_person_tiny trainer=yolo_cpu
# Measured 2026-12-15, alone: 3000 steps (eval every 250) 46 min 26 s, 1.2-1.3 steps/s, val AP50 0.678, AP 0.373
# (0.610 / 0.281 with 1500 steps in 22 min 46 s): under the hour, short of the AP50 target. Person-shaped anchors
# (datasets.yolo_anchors) gave 0.671 / 0.336 with this preset (47 min 56 s, partly shared with a test run).
# trainer.steps=3800 trainer.eval_every=950 detector.augment.mosaic_scale=[0.4,1.2] (smaller mosaic tiles: val has
# more distant people than train), alone, with the trainer's one-BLAS-thread workers: 49 min 35 s, AP50 0.687,
# AP 0.398 (0.496 / 0.608 / 0.672 at steps 950 / 1900 / 2850): better, still short of 0.70; not made the preset.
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
