"""Edges shared by the node and the replay that show the mapping as it happens (the
Foxglove live view); they import neither rclpy nor bag code, and nothing imports them
unless a view is asked for."""

DEFAULT_PORT = 8765
"""Foxglove's usual port (foxglove_bridge's, and the app's default connection)."""
