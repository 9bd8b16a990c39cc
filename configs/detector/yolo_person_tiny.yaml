# YOLOv4-tiny, person class only, on the RGB images. Defaults: YoloPersonConfig in configs/schema.py.
defaults:
  - /schema/detector/yolo_person@_here_
  - _self_

name: yolo_person_tiny
variant: yolov4-tiny
# Person-shaped anchors (w, h pairs, 416 px input): k-means of the simulator train split's person boxes,
#   python -m datasets.yolo_anchors --json data_cache/sim/<hash>/train/coco.json --variant yolov4-tiny
# mean best IoU with those boxes 0.686 (the cfg's COCO anchors: 0.400). Slot 0 is used by no head (as in the cfg).
# Recompute them for other cameras; `detector.anchors=[]` restores the cfg's anchors (e.g. with init_weights).
anchors: [7.8, 37.7, 7.8, 37.7, 16.9, 73.4, 29.9, 118.9, 52, 200.8, 94.9, 295.1]
