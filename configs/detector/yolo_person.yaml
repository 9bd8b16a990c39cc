# YOLOv4, person class only, on the RGB images. Defaults: YoloPersonConfig in configs/schema/.
defaults:
  - /schema/detector/yolo_person@_here_
  - _self_

name: yolo_person
variant: yolov4
