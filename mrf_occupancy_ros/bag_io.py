"""rosbag2 reading and writing of the package's topics, with ``rosbags`` (no ROS install).

Reading: a rosbag2 directory (metadata.yaml), or a single ``.mcap`` or ``.db3`` file;
messages come in log-time order as (topic, msgtype, log time ns, message) where the
message is a rosbags object that ``messages`` reads like an rclpy one.

Writing: ``BagWriter`` creates a new rosbag2 directory (mcap or sqlite3 storage) and has
one method per message kind: LaserScan, PoseStamped, Odometry, OccupancyGrid. A topic's
connection (type, message definition and offered QoS) is added on its first message.
Stamps are integer nanoseconds of bag time; the log time is the stamp unless given.
Every failure to read or write a bag is a BagError with a one-line message.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""Message classes and definitions of ROS 2 Jazzy."""

LASER_SCAN = "sensor_msgs/msg/LaserScan"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

_INFINITE = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE as rosbag2 records it


def _qos(reliability: QosReliability, durability: QosDurability, depth: int) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST, depth, reliability, durability, _INFINITE, _INFINITE,
        QosLiveliness.AUTOMATIC, _INFINITE, False,
    )  # fmt: skip


SENSOR_QOS = _qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5)
"""rclpy's qos_profile_sensor_data: what a laser driver offers."""
STREAM_QOS = _qos(QosReliability.RELIABLE, QosDurability.VOLATILE, 10)
"""A reliable stream (poses, odometry)."""
LATCHED_QOS = _qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)
"""map_server's map QoS: reliable, transient_local, depth 1."""

_READ_ERRORS = (Exception,)
"""What reading may raise: rosbags' own errors, and on corrupt data whatever its parsers
hit (struct.error, OverflowError, UnicodeDecodeError, ...). Only rosbags code runs inside
the guarded blocks, so this does not hide errors of ours."""


class BagError(Exception):
    """A bag that cannot be opened, read or written (message: one line)."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its topic, type, log time (ns) and deserialised object."""

    topic: str
    msgtype: str
    log_time_ns: int
    message: Any


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__


class BagReader:
    """An open bag (context manager): its topics and its messages in log-time order."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"no such bag: {self.path}")
        if self.path.is_file() and self.path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{self.path} is not a rosbag2 directory, .mcap or .db3 file")
        try:
            self._reader = AnyReader([self.path], default_typestore=TYPESTORE)
            self._reader.open()
        except _READ_ERRORS as error:
            raise BagError(f"cannot open bag {self.path}: {_one_line(error)}") from None
        self._open = True

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def close(self) -> None:
        if self._open:
            self._open = False
            self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Message type of every topic in the bag."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    def offered_qos(self, topic: str) -> list[Qos]:
        """The QoS profiles the recorded publishers of ``topic`` offered (bag metadata)."""
        return [
            profile
            for c in self._reader.connections
            if c.topic == topic
            for profile in getattr(c.ext, "offered_qos_profiles", [])
        ]

    def message_count(self, topics: Iterable[str] | None = None) -> int:
        """Messages on ``topics`` (all topics if None), from the bag's index."""
        return sum(c.msgcount for c in self._connections(topics))

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages on ``topics`` (all if None) in log-time order; raises BagError."""
        for connection, log_time, message in self._records(topics, decode=True):
            yield BagMessage(connection.topic, connection.msgtype, log_time, message)

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, serialised CDR bytes) in log-time order; raises BagError."""
        for connection, log_time, raw in self._records(topics, decode=False):
            yield connection.topic, log_time, raw

    def _connections(self, topics: Iterable[str] | None) -> list[Any]:
        wanted = None if topics is None else set(topics)
        return [c for c in self._reader.connections if wanted is None or c.topic in wanted]

    def _records(self, topics: Iterable[str] | None, decode: bool) -> Iterator[tuple[Any, int, Any]]:
        """(connection, log time ns, the message or its CDR bytes) on ``topics``; read and
        decode errors become BagError."""
        connections = self._connections(topics)
        if not connections:
            return
        try:
            for connection, log_time, raw in self._reader.messages(connections=connections):
                payload = self._reader.deserialize(raw, connection.msgtype) if decode else bytes(raw)
                yield connection, int(log_time), payload
        except _READ_ERRORS as error:
            raise BagError(f"cannot read bag {self.path}: {_one_line(error)}") from None


def read_messages(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """All messages on ``topics`` of the bag at ``path``, in log-time order."""
    with BagReader(path) as reader:
        yield from reader.messages(topics)


# -- message construction -------------------------------------------------------------
def _time(stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str) -> Any:
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _pose(x: float, y: float, yaw: float) -> Any:
    types = TYPESTORE.types
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)
        ),
    )


def _vector(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return TYPESTORE.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def laser_scan(
    stamp_ns: int,
    frame_id: str,
    ranges: np.ndarray,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    scan_time: float = 0.0,
    time_increment: float = 0.0,
    intensities: np.ndarray | None = None,
) -> Any:
    """sensor_msgs/LaserScan; angle_max is the last beam's angle (ranges in metres)."""
    ranges = np.asarray(ranges, dtype=np.float32)
    return TYPESTORE.types[LASER_SCAN](
        header=_header(stamp_ns, frame_id),
        angle_min=float(angle_min),
        angle_max=float(angle_min + angle_increment * (ranges.size - 1)),
        angle_increment=float(angle_increment),
        time_increment=float(time_increment),
        scan_time=float(scan_time),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=ranges,
        intensities=np.asarray([] if intensities is None else intensities, dtype=np.float32),
    )


def pose_stamped(stamp_ns: int, frame_id: str, x: float, y: float, yaw: float) -> Any:
    """geometry_msgs/PoseStamped of a planar pose (metres, radians)."""
    return TYPESTORE.types[POSE_STAMPED](header=_header(stamp_ns, frame_id), pose=_pose(x, y, yaw))


def odometry(
    stamp_ns: int,
    frame_id: str,
    child_frame_id: str,
    x: float,
    y: float,
    yaw: float,
    speed: float = 0.0,
    yaw_rate: float = 0.0,
) -> Any:
    """nav_msgs/Odometry of a planar pose with forward speed (m/s) and yaw rate (rad/s)."""
    types = TYPESTORE.types
    covariance = np.zeros(36, dtype=np.float64)
    return types[ODOMETRY](
        header=_header(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, yaw), covariance=covariance),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=_vector(speed), angular=_vector(z=yaw_rate)),
            covariance=covariance.copy(),
        ),
    )


def occupancy_grid(
    stamp_ns: int, frame_id: str, values: np.ndarray, resolution: float, origin: tuple[float, float]
) -> Any:
    """nav_msgs/OccupancyGrid of int8 values (row 0 = lowest y), origin = cell [0, 0] corner."""
    values = np.ascontiguousarray(values, dtype=np.int8)
    height, width = values.shape
    info = TYPESTORE.types["nav_msgs/msg/MapMetaData"](
        map_load_time=_time(stamp_ns),
        resolution=float(resolution),
        width=int(width),
        height=int(height),
        origin=_pose(origin[0], origin[1], 0.0),
    )
    return TYPESTORE.types[OCCUPANCY_GRID](header=_header(stamp_ns, frame_id), info=info, data=values.ravel())


def grid_values(message: Any) -> np.ndarray:
    """The int8 (height, width) array of an OccupancyGrid message, row 0 = lowest y."""
    data = np.asarray(message.data, dtype=np.int8)
    return data.reshape(int(message.info.height), int(message.info.width))


# -- writing --------------------------------------------------------------------------
class BagWriter:
    """A new rosbag2 directory of LaserScan, pose and OccupancyGrid topics (context manager).

    ``custom_data`` goes into metadata.yaml. On an exception inside the ``with`` block the
    partial bag is aborted.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", custom_data: dict[str, str] | None = None):
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage])
        except WriterError as error:
            raise BagError(_one_line(error)) from None
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f"cannot create bag {self.path}: {_one_line(error)}") from None
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._writer.__exit__(exc_type, exc, tb)

    def write(self, topic: str, message: Any, log_time_ns: int | None = None, qos: Qos = STREAM_QOS) -> None:
        """Any message object of TYPESTORE; the log time defaults to its header stamp."""
        msgtype = message.__msgtype__
        connection = self._connections.get(topic)
        if connection is not None and connection.msgtype != msgtype:
            raise BagError(f"topic {topic} has type {connection.msgtype}, not {msgtype}")
        if log_time_ns is None:
            stamp = message.header.stamp
            log_time_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.write_serialized(topic, msgtype, log_time_ns, TYPESTORE.serialize_cdr(message, msgtype), qos)

    def write_serialized(
        self, topic: str, msgtype: str, log_time_ns: int, data: bytes, qos: Qos = STREAM_QOS
    ) -> None:
        """A message already serialised as CDR (e.g. by rclpy), of a type TYPESTORE knows."""
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[qos]
            )
            self._connections[topic] = connection
        self._writer.write(connection, int(log_time_ns), data)

    def write_scan(
        self, topic: str, stamp_ns: int, frame_id: str, ranges: np.ndarray, **geometry: Any
    ) -> None:
        """A LaserScan (keyword arguments of ``laser_scan``), offered with sensor-data QoS."""
        self.write(topic, laser_scan(stamp_ns, frame_id, ranges, **geometry), qos=SENSOR_QOS)

    def write_pose(self, topic: str, stamp_ns: int, frame_id: str, x: float, y: float, yaw: float) -> None:
        """A PoseStamped of a planar pose."""
        self.write(topic, pose_stamped(stamp_ns, frame_id, x, y, yaw))

    def write_odometry(
        self, topic: str, stamp_ns: int, frame_id: str, child_frame_id: str, x: float, y: float, yaw: float,
        speed: float = 0.0, yaw_rate: float = 0.0,
    ) -> None:  # fmt: skip
        """An Odometry message of a planar pose and velocity."""
        self.write(topic, odometry(stamp_ns, frame_id, child_frame_id, x, y, yaw, speed, yaw_rate))

    def write_grid(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        values: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        latched: bool = True,
    ) -> None:
        """An OccupancyGrid; ``latched`` offers it reliable + transient_local, like a map."""
        message = occupancy_grid(stamp_ns, frame_id, values, resolution, origin)
        self.write(topic, message, qos=LATCHED_QOS if latched else STREAM_QOS)


@contextmanager
def mcap_file(path: str | Path) -> Iterator[BagWriter]:
    """A BagWriter whose bag becomes the single file ``path``: an .mcap with the ros2
    profile (readable as a bag without metadata.yaml). Nothing is left if writing fails."""
    path = Path(path)
    staging = path.with_name(path.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        with BagWriter(staging, "mcap") as writer:
            yield writer
        (staging / f"{staging.name}.mcap").replace(path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
