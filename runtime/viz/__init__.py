"""Visualisation and middleware output of the pipeline: ROS 2 messages (:mod:`.ros2`), an MCAP bag and a live
Foxglove view (:mod:`.sinks`). Optional: ``rosbags`` and ``foxglove-sdk`` are imported only when used."""
