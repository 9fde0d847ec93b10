"""Recorded bags offline: reader (rosbag2 mcap / sqlite3, ROS 1, folders), typestore and
writer, survey and plan (what to map and how: topics, frames, clocks), mapping (the same
pipeline as the node), timeline and outputs (maps.mcap, map files, metrics, summary), cluster
(Dask workers), live (``mrf_replay --live``: the bag played into the node over DDS; the
only module here that reaches ros/, and only when called) and replay (the mrf_replay command).
"""
