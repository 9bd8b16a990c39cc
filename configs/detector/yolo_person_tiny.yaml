# YOLOv4-tiny, person class only, on the RGB images. Defaults: YoloPersonConfig in configs/schema/.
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
# Every training sample a mosaic, its tiles scaled by 0.4-1.2 x their letterbox scale: the simulator's val people are
# smaller than train's (median height 123 px vs 193 px in the 640 x 480 images, 21 % vs 10 % COCO-small).
# Measured together with trainer=yolo_cpu's EMA (see that file): val AP50 0.721 in 43 min.
augment:
  mosaic_prob: 1.0
  mosaic_scale: [0.4, 1.2]
# decoded training images kept in memory (the simulator's 2,000 take 1.8 GiB; PNG decoding was ~8 ms an image, 4 a mosaic)
cache_images_gb: 3.0
