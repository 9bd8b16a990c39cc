# Simulated sequences (numpy only; the embedded default dataset). Fields: DatasetConfig in configs/schema/.
defaults:
  - /schema/dataset/base@_here_
  - _self_

name: sim
kind: sim
root: ${data_root}/sim
