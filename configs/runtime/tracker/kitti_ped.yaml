# Best tracker on KITTI pedestrians (PointRCNN detections, 10 Hz, no ego-motion): AB3DMOT's setting plus
#  * Kalman noise fitted to KITTI tracking pedestrians (Chiu et al. 2020), diagonals, per frame:
#      python -m evaluation.fit_tracker_noise --kitti-root ../shared/data/kitti_tracking_dev --diagonal
#    (862 ground-truth transitions, 747 matched detections of the three dev sequences 0001 0010 0015);
#  * a lost-track pool: a track missed for n_term sweeps keeps predicting for 2 s and is recovered, with its id,
#    by a detection within 0.5 m + 0.5 m/s x the time since its last match of its prediction.
# Measured on the dev sequences and the ablation of each switch: docs/tracker.md.
#   python -m evaluation.kitti_tracking --kitti-root ../shared/data/kitti_tracking_dev --configs ab3dmot kitti_ped
defaults:
  - ab3dmot
  - _self_

lost_max_age_s: 2.0
lost_gate_m: 0.5
lost_gate_speed: 0.5
noise_p0: [0.00698584, 0.00523708, 0.00500769, 0.0190468, 0.019044, 0.0152343, 0.00805618, 0.328452, 0.018022, 0.000750826]
noise_q: [1e-06, 1e-06, 1e-06, 0.000344663, 1e-06, 1e-06, 1e-06, 0.000802898, 0.000161056, 0.000687947]
noise_r: [0.00698584, 0.00523708, 0.00500769, 0.0190468, 0.019044, 0.0152343, 0.00805618]
