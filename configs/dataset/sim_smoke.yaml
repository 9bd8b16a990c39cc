# A tiny simulated dataset for smoke runs (trainer=smoke selects it when no dataset is given on the command
# line): 2 train sequences x 6 frames, 1 val sequence x 4 frames, 4-8 people, small camera images, one
# generation process. Generated in seconds into ${data_root}/sim/<its config hash>/. `sim:` holds overrides of
# the simulator's own parameters (datasets/sim/config.py, SimConfig); fields: DatasetConfig in configs/schema/.
defaults:
  - /schema/dataset/base@_here_
  - _self_

name: sim_smoke
kind: sim
root: ${data_root}/sim
sim:
  crowd:
    count: [4, 8]
    hard_negative_ratio: 0.0
  camera:
    width: 160
    height: 120
  generation:
    workers: 1
    progress: false
    splits:
      train: {sequences: 2, frames: 6, camera_stride: 3}
      val: {sequences: 1, frames: 4, camera_stride: 2}
      test: {sequences: 1, frames: 4, camera_stride: 2}
      test_kitti: {sequences: 1, frames: 2, camera_stride: 0}
