# Recordings from the Jackal (rosbags; Ouster OS1-64 + five RGB-D cameras). Fields: DatasetConfig in
# configs/schema/.
defaults:
  - /schema/dataset/base@_here_
  - _self_

name: robot
kind: robot
root: ${data_root}/robot
