"""The ROS 2 edge: the mrf_mapper node, its main, session (context and executor), QoS,
messages, health (rejection warnings and diagnostics status) and node_state (its state file).
bags.live plays a bag into the node through session, qos and ros_messages.
"""
