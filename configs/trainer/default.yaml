# Full training run. All values are the defaults of TrainerConfig in configs/schema/: see docs/config.md.
defaults:
  - /schema/trainer/base@_here_
  - _self_
