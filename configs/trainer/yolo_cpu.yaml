# @package _global_
# YOLOv4-tiny person detector on a 2-core CPU in under 15 minutes (target: simulator val AP50 >= 0.70):
#   python train.py detector=yolo_person_tiny trainer=yolo_cpu
# What makes it fast (profile: docs/training.md, bench/bench_train_step.py):
# * 320 px network input (detector.input_size; the default is 416): 0.59x the pixels, and the exported model runs
#   at 320 on the robot as well (the simulator's val people are 123 px tall at the median in the 640 x 480
#   images, ~61 px at 320);
# * channels-last weights with bfloat16 autocast (oneDNN's AMX path): forward + backward of a batch of 8 at 416 px
#   447 -> 312 ms;
# * the decoded training images cached in memory (yolo_person_tiny.yaml's cache_images_gb).
# Before (4200 steps at 416 px, NCHW, measured 2026-12-15): 43 min 26 s, val AP50 0.721.
# A trainer option that also sets the detector's input size (YOLO only: with TANet `detector.input_size` is an
# unknown key and composition fails). Fields: TrainerConfig and YoloPersonConfig in configs/schema.py.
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

