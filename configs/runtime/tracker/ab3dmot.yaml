# AB3DMOT's own KITTI pedestrian setting (= runtime.tracker.TrackerParams.ab3dmot_pedestrian()): greedy on
# 3D GIoU >= -0.4, min_hits 1, max_age 4, the track's yaw turns on a heading flip. Kept as published.
n_init: 1
n_term: 4
iou_threshold: -0.4
metric: giou_3d
matcher: greedy
orientation_flip: track
