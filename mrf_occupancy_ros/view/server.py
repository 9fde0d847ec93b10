"""The Foxglove live view: a Foxglove SDK WebSocket server (``ws://host:port``, protocol
``foxglove.sdk.v1``) that the Foxglove app opens as a live connection.

Every channel carries ROS 2 messages as foxglove_bridge serves them: encoding ``cdr`` and a
``ros2msg`` schema, the type's definition followed by one ``MSG: pkg/Type`` section per type
it uses (rosbag2's concatenated format, from rosbags' Jazzy type store). The callers give
the CDR payloads (rclpy's serialize_message in the node, rosbags' serialize_cdr in the
replay); the view builds the laser's transforms itself, on ``/tf`` as tf2_msgs/TFMessage.
A latched channel (the maps) keeps its last message and sends it to each client that
subscribes, to that client alone, as a transient_local topic does for a late subscriber.
Logging never waits for clients: the SDK queues messages per client (dropping the oldest
data message of a slow one), and a client that disconnects only ends its queue. Log times
are integer nanoseconds; poses are metres and radians in the map frame.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from rosbags.typesys import Stores, get_typestore

from ..core.scan import Pose2D
from ..errors import ViewError

ALL_INTERFACES = "0.0.0.0"
"""The server listens on every interface (foxglove_bridge's default): the view is for a
machine other than the robot's."""
ENCODING, SCHEMA_ENCODING = "cdr", "ros2msg"
TF_TOPIC, TF_TYPE = "/tf", "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
NS = 1_000_000_000
CLOSE_AFTER = 0.5
"""Seconds a server with subscribed clients stays up after its last messages."""
INSTALL_HINT = "pip install 'mrf_occupancy_ros[foxglove]'"


def ros2msg_definition(type_name: str) -> str:
    """The concatenated message definition of ``type_name`` (``pkg/msg/Type``)."""
    return TYPESTORE.generate_msgdef(type_name, ros_version=2)[0]


def foxglove_sdk() -> ModuleType:
    """The ``foxglove`` module; raises ViewError if the SDK is not installed."""
    try:
        return importlib.import_module("foxglove")
    except ImportError:
        raise ViewError(f"the Foxglove SDK is not installed ({INSTALL_HINT})") from None


def laser_transform(stamp_ns: int, parent: str, child: str, pose: Pose2D, mirrored: bool) -> bytes:
    """A TFMessage (CDR) of ``child`` (a scan's frame) at ``pose`` in ``parent`` at
    ``stamp_ns``; a ``mirrored`` laser (mounted upside down) is turned by pi about its x axis."""
    types = TYPESTORE.types
    half = 0.5 * pose.yaw
    # yaw about z, then for a mirrored laser roll by pi: (cos, sin, 0, 0) instead of (0, 0, sin, cos)
    qx, qy, qz, qw = (
        (math.cos(half), math.sin(half), 0.0, 0.0) if mirrored else (0.0, 0.0, math.sin(half), math.cos(half))
    )
    sec, nanosec = divmod(int(stamp_ns), NS)
    transform = types["geometry_msgs/msg/TransformStamped"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=parent
        ),
        child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=float(pose.x), y=float(pose.y), z=0.0),
            rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )
    return bytes(TYPESTORE.serialize_cdr(types[TF_TYPE](transforms=[transform]), TF_TYPE))


@contextlib.contextmanager
def closed_on_error(view: LiveView) -> Iterator[None]:
    """Set up a started ``view`` in the block: on any error the server is stopped and the
    error raised as ViewError (one line), so that no server outlives a failed set-up."""
    try:
        yield
    except Exception as error:
        view.close()
        message = " ".join(str(error).split()) or type(error).__name__
        raise ViewError(f"cannot set up the Foxglove view: {message}") from None


@dataclass(frozen=True)
class Latched:
    """The last message of a latched channel."""

    payload: bytes
    log_time_ns: int


class LiveView:
    """A Foxglove WebSocket server on ``port`` (0: any free one) named ``name``, with a
    ``/tf`` channel; add the others with ``add_channel``. Raises ViewError (one line) if
    the SDK is missing or the port cannot be had."""

    def __init__(self, port: int, name: str, host: str = ALL_INTERFACES):
        foxglove = foxglove_sdk()
        self._sdk = foxglove
        self._context = foxglove.Context()  # ours alone: nothing else logged in the process is served
        self._channels: dict[str, Any] = {}
        self._latched: dict[int, Latched | None] = {}  # by channel id; None until the first message
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, server_listener=_Listener(self), context=self._context
            )
        except Exception as error:  # the SDK's own errors (port taken, bad host): one line
            message = " ".join(str(error).split()) or type(error).__name__
            raise ViewError(f"cannot serve the Foxglove view on {host}:{port}: {message}") from None
        self.add_channel(TF_TOPIC, TF_TYPE)

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    def add_channel(self, topic: str, type_name: str, latched: bool = False) -> None:
        """Serve ``topic`` of the ROS 2 type ``type_name`` (CDR); ``latched`` keeps its last
        message for clients that subscribe later."""
        if topic in self._channels:
            return
        schema = self._sdk.Schema(
            name=type_name, encoding=SCHEMA_ENCODING, data=ros2msg_definition(type_name).encode()
        )
        channel = self._sdk.Channel(topic, schema=schema, message_encoding=ENCODING, context=self._context)
        self._channels[topic] = channel
        if latched:
            self._latched[channel.id()] = None

    def wanted(self, topic: str) -> bool:
        """Whether a message on ``topic`` would go anywhere (latched, or a client subscribed):
        callers skip serialising the others."""
        channel = self._channels.get(topic)
        return channel is not None and (channel.id() in self._latched or channel.has_sinks())

    def log(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        """Send a CDR message on ``topic`` (added before) to every subscribed client."""
        channel = self._channels[topic]
        if channel.id() in self._latched:
            self._latched[channel.id()] = Latched(payload, log_time_ns)
        channel.log(payload, log_time=int(log_time_ns))

    def log_laser_pose(
        self, stamp_ns: int, parent: str, child: str, pose: Pose2D, mirrored: bool, log_time_ns: int
    ) -> None:
        """The transform of a scan's frame ``child`` in the map frame ``parent`` at its stamp,
        on /tf; nothing if no client listens or the frames are empty or the same."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if parent and child and parent != child and self.wanted(TF_TOPIC):
            self.log(TF_TOPIC, laser_transform(stamp_ns, parent, child, pose, mirrored), log_time_ns)

    def send_latched(self, client_id: int, channel_id: int) -> None:
        """Send a latched channel's last message to one client (just subscribed). Sent
        again if a newer one was stored meanwhile (a publication racing the subscription),
        so the client ends with the newest."""
        latest = self._latched.get(channel_id)
        channel = next((c for c in self._channels.values() if c.id() == channel_id), None)
        while latest is not None and channel is not None:
            channel.log(latest.payload, log_time=latest.log_time_ns, sink_id=client_id)
            newer = self._latched.get(channel_id)
            if newer is latest:
                return
            latest = newer

    def close(self) -> None:
        """Stop the server (clients are disconnected), CLOSE_AFTER s after the last
        messages if a client is subscribed, so that it gets what was queued for it."""
        if any(channel.has_sinks() for channel in self._channels.values()):
            time.sleep(CLOSE_AFTER)
        self._server.stop()


class _Listener:
    """The server's callbacks (the SDK's ServerListener protocol), on the SDK's thread."""

    def __init__(self, view: LiveView):
        self._view = view

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """Nothing to do: the SDK ends the client's queue."""

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with contextlib.suppress(Exception):  # a client gone meanwhile: nothing to send, nothing to say
            self._view.send_latched(client.id, channel.id)
