"""The QoS profiles of every topic the package publishes or subscribes, stated once.

The node subscribes scans and poses best effort (any publisher matches, reliable or not) and
/tf and /tf_static as tf2_ros's listener does, with deeper pose and /tf queues; it publishes
the maps latched, so a planner that starts later (Nav2's map subscribers are transient
local) gets the current map. The
replay's live mode and the benchmark publish reliably, so that none of their input is lost
on loopback, and subscribe the maps latched.
"""

from __future__ import annotations

from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

RELIABLE_QOS = QoSProfile(
    depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE
)
"""Reliable, depth 100: tf2_ros's DynamicListenerQoS, and what the replay publishes with."""
LATCHED_QOS = QoSProfile(
    depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
)
"""Reliable and transient local: tf2_ros's StaticListenerQoS (a late joiner gets every mount)."""
INPUT_DEPTH = 1000
"""Queue depth of the node's pose and /tf readers: 10 s of 100 Hz odometry or transforms
kept while the node is busy (loading its numba kernels, integrating a scan into a large
map), where 100 last a second. A full queue of Odometry holds about 1 MB."""
TF_QOS = QoSProfile(
    depth=INPUT_DEPTH, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE
)
"""tf2_ros's DynamicListenerQoS (reliable, volatile) with the node's deeper queue."""
TF_STATIC_QOS = LATCHED_QOS
MAP_QOS = QoSProfile(
    depth=1, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
)
"""map, map_raw and map_metadata: the latest one, latched."""
SCAN_QOS = QoSProfile(
    depth=50, reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.VOLATILE
)
"""Sensor-data QoS (best effort: any publisher matches) with a deeper queue than its 5, so
a slow integration (the map growing) drops no scans of a 40 Hz laser."""
POSE_QOS = QoSProfile(
    depth=INPUT_DEPTH, reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.VOLATILE
)
"""Best effort, like the scans, so reliable and best-effort pose publishers both match."""
DIAGNOSTICS_DEPTH = 10
