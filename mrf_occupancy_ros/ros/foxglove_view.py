"""The node's Foxglove live view (``foxglove_port`` > 0): what the node publishes, served
through view.server as foxglove_bridge would serve the node's topics, under their resolved
names and with the very bytes rclpy sends (serialize_message): ``map`` and ``map_raw``
(latched), ``scan`` as received, ``/diagnostics``, and on ``/tf`` the laser's pose in
``map_frame`` at each integrated scan's stamp. Log times are the node's clock. Imported
by the node only when the port is set, so the SDK is loaded only then.
"""

from __future__ import annotations

from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import LaserScan

from ..errors import ViewError
from ..ingest.pipeline import StampedScan
from ..ingest.pose_sync import Placement
from ..view.server import DIAGNOSTIC_ARRAY, LASER_SCAN, OCCUPANCY_GRID, TF_TOPIC, LiveView, closed_on_error
from .health import WARN_THROTTLE

DIAGNOSTICS_TOPIC = "/diagnostics"


class NodeView:
    """The live view of ``node`` on ``port``; raises ViewError if it cannot be served."""

    def __init__(self, node: Node, port: int, map_frame: str):
        self._node = node
        self._map_frame = map_frame
        self.map_topic, self.raw_topic, self.scan_topic = (
            node.resolve_topic_name(name) for name in ("map", "map_raw", "scan")
        )
        self.view = LiveView(port, node.get_fully_qualified_name())
        with closed_on_error(self.view):
            self.view.add_channel(self.map_topic, OCCUPANCY_GRID, latched=True)
            self.view.add_channel(self.raw_topic, OCCUPANCY_GRID, latched=True)
            self.view.add_channel(self.scan_topic, LASER_SCAN)
            self.view.add_channel(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY)

    def maps(self, filtered: OccupancyGrid, raw: OccupancyGrid) -> None:
        """The maps just published on map and map_raw."""

        def send() -> None:
            now = self._now()
            self.view.log(self.map_topic, serialize_message(filtered), now)
            self.view.log(self.raw_topic, serialize_message(raw), now)

        self._safely(send)

    def scan(self, msg: LaserScan) -> None:
        """A scan as received (integrated or not), if a client listens."""
        if self.view.wanted(self.scan_topic):
            self._safely(lambda: self.view.log(self.scan_topic, serialize_message(msg), self._now()))

    def laser_pose(self, item: StampedScan, placement: Placement) -> None:
        """Where an integrated scan was taken (ScanPipeline.on_integrated), if a client listens."""
        if not self.view.wanted(TF_TOPIC):
            return
        pose, mirrored = placement.pose, placement.mirrored
        self._safely(
            lambda: self.view.log_laser_pose(
                item.stamp_ns, self._map_frame, item.frame, pose, mirrored, self._now()
            )
        )

    def diagnostics(self, msg: DiagnosticArray) -> None:
        """The diagnostics just published, if a client listens."""
        if self.view.wanted(DIAGNOSTICS_TOPIC):
            self._safely(lambda: self.view.log(DIAGNOSTICS_TOPIC, serialize_message(msg), self._now()))

    def close(self) -> None:
        self._safely(self.view.close)

    def _now(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def _safely(self, action: Callable[[], None]) -> None:
        """``action()``; a failure is a throttled error line, never an exception."""
        try:
            action()
        except Exception as error:
            message = " ".join(str(error).split()) or type(error).__name__
            self._node.get_logger().error(f"Foxglove view: {message}", throttle_duration_sec=WARN_THROTTLE)


def start_view(node: Node, port: int, map_frame: str) -> NodeView | None:
    """The node's live view on ``port``, or None after one error line if it cannot be
    served (the SDK missing, the port taken): the node maps on without it."""
    try:
        view = NodeView(node, port, map_frame)
    except ViewError as error:
        node.get_logger().error(f"no Foxglove view, mapping without it: {error}")
        return None
    node.get_logger().info(f"Foxglove view on ws://<this host>:{view.view.port} (Foxglove: Open connection)")
    return view
