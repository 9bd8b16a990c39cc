# YOLOv4-tiny, person class only, on the RGB images. Defaults: YoloPersonConfig in configs/schema.py.
defaults:
  - /schema/detector/yolo_person@_here_
  - _self_

name: yolo_person_tiny
variant: yolov4-tiny
# Anchors: the cfg's COCO ones (detector.anchors empty). Person-shaped k-means anchors of the simulator train split,
#   python -m datasets.yolo_anchors --json data_cache/sim/<hash>/train/coco.json --variant yolov4-tiny
#   -> detector.anchors=[7.8,37.7,7.8,37.7,16.9,73.4,29.9,118.9,52,200.8,94.9,295.1]
# fit the boxes far better (mean best IoU 0.686 vs 0.400) but did not train better with trainer=yolo_cpu
# (measured 2026-12-15, val AP50 0.671 / AP 0.336 vs 0.678 / 0.373 with the cfg's anchors), so they are not the default.
