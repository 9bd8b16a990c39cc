# TANet-ped on the LiDAR point cloud. All values are the defaults of TANetPedConfig in configs/schema/
# (voxel_size [0.2, 0.2, 3.0], point_cloud_range [-10, -10, -0.6, 10, 10, 2.4], ...): see docs/config.md.
defaults:
  - /schema/detector/tanet_ped@_here_
  - _self_

name: tanet_ped
