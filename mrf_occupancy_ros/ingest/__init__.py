"""From messages to integrated scans: messages (ROS message fields to core values),
time_series and frame_tree (poses and transforms over time), pose_sync (pairing scans with
poses), pipeline (ScanPipeline: checks, sync, integration, counters) and publication (when
the maps are published, and with which stamp). Messages are duck-typed: rclpy's and
rosbags' classes both work, so the node and the replay share this layer.
"""
