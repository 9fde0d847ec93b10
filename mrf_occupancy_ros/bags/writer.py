"""Writing rosbag2 bags with ``rosbags`` (no ROS install).

``BagWriter`` creates a new rosbag2 directory (mcap or sqlite3 storage) with one method per
message kind the package records: LaserScan, PoseStamped, Odometry, transforms and
OccupancyGrid. A topic's connection (type, message definition and offered QoS) is added on
its first message. Stamps are integer nanoseconds of bag time; the log time is the stamp
unless given. ``mcap_file`` makes a single self-describing .mcap file, chunk-compressed
with zstd (what Foxglove, the ``mcap`` library and rosbags read). Every failure to write
is a BagError with a one-line message.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from ..errors import BagError
from .reader import one_line
from .typestore import (
    TF_STATIC_TOPIC,
    TYPESTORE,
    laser_scan,
    occupancy_grid,
    odometry,
    pose_stamped,
    tf_message,
)

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

_INFINITE = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE as rosbag2 records it


def _qos(reliability: QosReliability, durability: QosDurability, depth: int) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST, depth, reliability, durability, _INFINITE, _INFINITE,
        QosLiveliness.AUTOMATIC, _INFINITE, False,
    )  # fmt: skip


OFFERED_SENSOR = _qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5)
"""rclpy's qos_profile_sensor_data: what a laser driver offers."""
OFFERED_STREAM = _qos(QosReliability.RELIABLE, QosDurability.VOLATILE, 10)
"""A reliable stream (poses, odometry)."""
OFFERED_TF = _qos(QosReliability.RELIABLE, QosDurability.VOLATILE, 100)
"""tf2_ros's /tf publisher QoS."""
OFFERED_LATCHED = _qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)
"""map_server's map QoS (and tf2_ros's /tf_static): reliable, transient_local, depth 1."""


class BagWriter:
    """A new rosbag2 directory of scans, poses, transforms and maps (context manager).

    ``custom_data`` goes into metadata.yaml; ``compress`` zstd-compresses mcap chunks. On an
    exception inside the ``with`` block the partial bag is aborted.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        custom_data: dict[str, str] | None = None,
        compress: bool = False,
    ):
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage])
            if compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        except WriterError as error:
            raise BagError(one_line(error)) from None
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f"cannot create bag {self.path}: {one_line(error)}") from None
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._writer.__exit__(exc_type, exc, tb)

    def write(
        self, topic: str, message: Any, log_time_ns: int | None = None, qos: Qos = OFFERED_STREAM
    ) -> None:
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
        self, topic: str, msgtype: str, log_time_ns: int, data: bytes, qos: Qos = OFFERED_STREAM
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
        self.write(topic, laser_scan(stamp_ns, frame_id, ranges, **geometry), qos=OFFERED_SENSOR)

    def write_pose(self, topic: str, stamp_ns: int, frame_id: str, x: float, y: float, yaw: float) -> None:
        """A PoseStamped of a planar pose."""
        self.write(topic, pose_stamped(stamp_ns, frame_id, x, y, yaw))

    def write_odometry(
        self, topic: str, stamp_ns: int, frame_id: str, child_frame_id: str, x: float, y: float, yaw: float,
        speed: float = 0.0, yaw_rate: float = 0.0,
    ) -> None:  # fmt: skip
        """An Odometry message of a planar pose and velocity."""
        self.write(topic, odometry(stamp_ns, frame_id, child_frame_id, x, y, yaw, speed, yaw_rate))

    def write_transforms(self, topic: str, log_time_ns: int, transforms: list[Any]) -> None:
        """A TFMessage of TransformStamped messages; ``/tf_static`` is offered latched."""
        qos = OFFERED_LATCHED if topic == TF_STATIC_TOPIC else OFFERED_TF
        self.write(topic, tf_message(transforms), log_time_ns=log_time_ns, qos=qos)

    def write_grid(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        values: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        latched: bool = True,
        log_time_ns: int | None = None,
    ) -> None:
        """An OccupancyGrid; ``latched`` offers it reliable + transient_local, like a map."""
        message = occupancy_grid(stamp_ns, frame_id, values, resolution, origin)
        self.write(topic, message, log_time_ns, qos=OFFERED_LATCHED if latched else OFFERED_STREAM)


@contextmanager
def mcap_file(path: str | Path) -> Iterator[BagWriter]:
    """A BagWriter whose bag becomes the single file ``path``: an .mcap with the ros2
    profile and zstd-compressed chunks (readable as a bag without metadata.yaml). Nothing
    is left if writing fails."""
    path = Path(path)
    staging = path.with_name(path.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        with BagWriter(staging, "mcap", compress=True) as writer:
            yield writer
        (staging / f"{staging.name}.mcap").replace(path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
