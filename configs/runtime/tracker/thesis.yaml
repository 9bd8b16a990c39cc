# The thesis tracker (section 5.5), the runtime's default: the schema defaults of runtime.tracker
# (TrackerConfig in configs/schema/): Hungarian on 3D IoU >= 0.25, n_init 3, n_term 3, AB3DMOT's noise,
# every option beyond AB3DMOT off. Kept exactly as published, for comparison (docs/tracker.md).
