# @package _global_
# YOLOv4-tiny person detector on a 2-core CPU in under 15 minutes (target: simulator val AP50 >= 0.70, not met):
#   python train.py detector=yolo_person_tiny trainer=yolo_cpu
# Measured 2026-12-17 alone on the machine from step 0: 1900 steps in 13 min 50 s (2.3-2.6 steps/s, two
# evaluations of ~15 s), val (300 images) AP50 0.662, AP 0.339, AP small / medium / large 0.039 / 0.349 / 0.531
# (0.618 at step 950); the test split's 600 images AP50 0.713. On the v4 simulator (props, outdoor scenes; 2026-12-18,
# alone): 15 min 02 s (session 15; 17 min 17 s in session 14, same code), val AP50 0.629, AP 0.296; it finds 0.706 of
# val's people even at score 0.05 and 30 % of the small ones (evaluation.camera_recall), so AP50 0.70 is out of reach
# at 416 px. docs/training.md has the profile and the other runs.
# What makes it fast: channels-last weights with bfloat16 autocast (oneDNN's AMX path; forward + backward of a batch
# of 8 at 416 px 447 -> 312 ms) and the decoded training images cached in memory (yolo_person_tiny.yaml).
# Before (4200 steps, NCHW, measured 2026-12-15): 43 min 26 s, val AP50 0.721 (trainer.steps=4200
# trainer.eval_every=1050 gives that run's schedule). Training at 320 px (detector.input_size=320) was not faster
# per AP: 3000 steps in 15 min 49 s, AP50 0.634.
# Fields: TrainerConfig in configs/schema/ (docs/config.md).
defaults:
  - /schema/trainer/base@trainer
  - _self_

trainer:
  steps: 1900
  batch_size: 8
  lr: 0.002
  weight_decay: 0.05
  one_cycle:
    pct_start: 0.15
  eval_every: 950
  ckpt_every: 250
  log_every: 10
  num_workers: 1
  device: cpu
  cpu_bf16: true
  channels_last: true
  # evaluate / select / export an exponential moving average of the weights (spans ~500 steps at the end)
  ema_decay: 0.998
  ema_ramp_steps: 200

