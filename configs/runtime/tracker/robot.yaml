# The robot's tracker, the runtime's default (runtime/default.yaml): the best setting on the simulator's val
# split (10 Hz sweeps, crowds, TANet-ped + camera detections fused), from the thesis setting plus
#  * Kalman noise fitted on the simulator's train split with the fast CPU presets' models (diagonals, per frame;
#    refitted on v4 with the models below, see the noise comment further down; the detector's yaw error is
#    0.76 rad);
#  * association on 3D GIoU >= 0.0 (Hungarian; -0.2 until 2026-12-18): noisy boxes that barely overlap their
#    track still match; two-stage: detections scoring >= 0.6 are matched first, the rest only to the tracks left;
#  * a lost-track pool of 1.5 s, recovery within 0.5 m + 0.5 m/s x the time since the last match.
#  * birth suppression within 0.3 m of an active track (below).
# History: on simulator v3 (val, fused detections, against thesis): sAMOTA 61.1 vs 57.1, recall
# 0.816 vs 0.754, HOTA 25.0 vs 20.2, IDS 98 vs 86, MOTA 38.4 vs 39.3 (docs/tracker.md). Refit the noise for your
# own detector and robot data with the command below.
# Re-tuned 2026-12-18 on the simulator v4 val split with the domain-randomised tanet_cpu model (LiDAR cut-off
# 0.407, its best F1 on val) + yolo_cpu, `python -m evaluation.sim_tracker_sweep --export-dir ... preset=robot
# iou_threshold=-0.2,0.0,0.2 two_stage_score=null,0.6 lost_gate_m=0.3,0.5` (and n_init, n_term, lost_max_age_s,
# Mahalanobis gates): sAMOTA 53.2 vs thesis 49.3, recall 0.851 vs 0.801, HOTA 26.1 vs 19.1, IDS 135 vs 131
# (the old robot setting: 52.2, 0.859, 25.9, IDS 146). No setting halved the thesis preset's ID switches.
# Birth suppression added 2026-12-18 (issue 16's ID switches): of the val split's ID switches, 107 of 130
# (thesis preset) were a second, fresh track on a person already tracked (median 0.07 m from the old track's
# centre: a second box of the same person, LiDAR and camera or two yaws), which then took the person over.
# No birth within 0.3 m of an active track: `python -m evaluation.sim_tracker_sweep --export-dir
# outputs/final_export_f1 -o dataset=robot -o dataset.root=data_cache/sim/102617f9c36b preset=thesis,robot
# birth_min_dist_m=0.0,0.2,0.3,0.4 fallback_dist_m=0.0,0.5`: val sAMOTA 56.71 vs thesis 49.25, IDS 11 vs 131,
# recall 0.849 vs 0.801, precision 0.834 vs 0.757, HOTA 29.9 vs 19.1 (0.2 and 0.4 m: sAMOTA within 0.03, IDS
# 15 and 11; the centre-distance fallback of 0.5 m raised IDS to 20 and is left off).
# Noise refitted the same day with the detector the preset is tuned for (26,822 transitions, 16,849 matched
# detections): python -m evaluation.fit_tracker_noise --robot-dir data_cache/sim/102617f9c36b/train
#   --export-dir outputs/final_export_f1 --diagonal ; val with it: sAMOTA 56.74, IDS 10, HOTA 30.08 (the older
# v3-detector fit: 56.71, 11, 29.89).
birth_min_dist_m: 0.3
metric: giou_3d
iou_threshold: 0.0
two_stage_score: 0.6
lost_max_age_s: 1.5
lost_gate_m: 0.5
lost_gate_speed: 0.5
noise_p0: [0.0106589, 0.00856641, 0.0120485, 0.582402, 0.0433845, 0.00468969, 0.0134736, 0.00490315, 0.00477774, 2.52681e-05]
noise_q: [1e-06, 1e-06, 1e-06, 0.00922012, 0.0163083, 3.4934e-06, 2.07196e-05, 0.001529, 0.00152133, 1.54465e-05]
noise_r: [0.0106589, 0.00856641, 0.0120485, 0.582402, 0.0433845, 0.00468969, 0.0134736]
