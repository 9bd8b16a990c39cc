# The torch-free robot pipeline (ONNX sessions, thresholds, 2D-to-3D conversion, fusion, tracker).
# All values are the defaults of RuntimeConfig in configs/schema/: see docs/config.md.
defaults:
  - /schema/runtime/base@_here_
  # tracker preset (configs/runtime/tracker/): robot (default) | thesis | ab3dmot | kitti_ped, e.g. runtime/tracker=thesis
  - tracker: robot
  - _self_
