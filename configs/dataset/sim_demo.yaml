# The simulated dataset of `make demo`: the default rig and scenes, fewer and shorter sequences, so a fresh clone
# generates it in a few minutes (the default `sim` splits take ~11 min on a 2-core CPU). Train 8 x 100 LiDAR frames
# (cameras every 4th: 1,000 images; domain-randomised LiDAR, docs/sim.md), val 2 x 100 (cameras every 10th), test
# 2 x 200 (cameras every 10th), test_kitti 1 x 100 (the KITTI-AGV geometry, LiDAR only).
# Generated into ${data_root}/sim/<its config hash>/. Fields: DatasetConfig in configs/schema/; `sim:` holds
# overrides of the simulator's parameters (datasets/sim/config.py, SimConfig).
defaults:
  - /schema/dataset/base@_here_
  - _self_

name: sim_demo
kind: sim
root: ${data_root}/sim
sim:
  generation:
    splits:
      train: {sequences: 8, frames: 100, camera_stride: 4, seed_base: 0}
      val: {sequences: 2, frames: 100, camera_stride: 10, seed_base: 1000000}
      test: {sequences: 2, frames: 200, camera_stride: 10, seed_base: 2000000}
      test_kitti: {sequences: 1, frames: 100, camera_stride: 0, seed_base: 3000000}
