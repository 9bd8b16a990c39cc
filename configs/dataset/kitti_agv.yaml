# KITTI object data made Jackal-like: shifted down to a 0.50 m sensor and rotated copies to fill 360 deg
# (dataset.kitti.*). Fields: DatasetConfig in configs/schema/.
defaults:
  - /schema/dataset/base@_here_
  - _self_

name: kitti_agv
kind: kitti_agv
root: ${data_root}/kitti_agv
