"""Reading LaserScan, pose and transform messages into core types, for rclpy and rosbags
alike (ROS 1 messages read from bags too: their stamps are sec / nanosec as well).

Functions read attributes only (no rclpy import), so the node's messages and the message
objects rosbags deserialises from a bag go through the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..core.scan import LaserScan, Pose2D
from ..errors import PoseRejected, Reason, Rejected
from .frame_tree import Rigid

POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)


@dataclass(frozen=True)
class TransformSample:
    """One transform of a TFMessage: ``child`` in ``parent`` at ``stamp_ns``."""

    parent: str
    child: str
    stamp_ns: int
    value: Rigid

    @property
    def stamp(self) -> float:
        """The stamp in seconds, as ``stamp_seconds`` reads it from a message."""
        sec, nanosec = divmod(self.stamp_ns, 1_000_000_000)
        return float(sec) + 1e-9 * float(nanosec)


def stamp_seconds(stamp: Any) -> float:
    """builtin_interfaces/Time as float seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _set_stamp(msg: Any) -> Any:
    """The header stamp; a zero stamp is rejected (it means "unset")."""
    stamp = msg.header.stamp
    if stamp.sec == 0 and stamp.nanosec == 0:
        raise Rejected(Reason.ZERO_STAMP, "header stamp is zero")
    return stamp


def header_stamp_ns(msg: Any) -> int:
    """The header stamp in integer nanoseconds (zero rejected)."""
    stamp = _set_stamp(msg)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp(msg: Any) -> float:
    """The header stamp in seconds (zero rejected)."""
    return stamp_seconds(_set_stamp(msg))


def scan_from_msg(msg: Any) -> LaserScan:
    """sensor_msgs/LaserScan as a core LaserScan (ranges float32, not yet validated)."""
    ranges = msg.ranges
    if isinstance(ranges, np.ndarray):
        ranges = ranges.astype(np.float32, copy=False)
    elif len(ranges):  # rclpy gives array.array('f'): wrap its buffer, no per-element copy
        ranges = np.frombuffer(memoryview(ranges), dtype=np.float32)
    else:
        ranges = np.zeros(0, dtype=np.float32)
    return LaserScan(
        ranges=ranges,
        angle_min=float(msg.angle_min),
        angle_max=float(msg.angle_max),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
    )


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about +z) of a quaternion; rejects non-finite or zero-norm ones."""
    norm = math.sqrt(x * x + y * y + z * z + w * w) if all(map(math.isfinite, (x, y, z, w))) else math.nan
    if not math.isfinite(norm) or norm < 1e-9:
        raise PoseRejected(Reason.BAD_POSE, f"quaternion ({x}, {y}, {z}, {w}) is not a rotation")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_from_msg(msg: Any) -> Pose2D:
    """The planar pose of PoseStamped, PoseWithCovarianceStamped or Odometry."""
    pose = msg.pose
    if hasattr(pose, "pose"):  # PoseWithCovariance inside PoseWithCovarianceStamped / Odometry
        pose = pose.pose
    position, orientation = pose.position, pose.orientation
    x, y = float(position.x), float(position.y)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(float(position.z))):
        raise PoseRejected(Reason.BAD_POSE, f"position ({x}, {y}, {position.z}) is not finite")
    yaw = yaw_from_quaternion(
        float(orientation.x), float(orientation.y), float(orientation.z), float(orientation.w)
    )
    return Pose2D(x, y, yaw)


def check_frame(msg: Any, expected: str) -> None:
    """Reject a message whose header.frame_id is not ``expected`` (a leading '/' is ignored)."""
    frame = msg.header.frame_id.lstrip("/")
    if frame != expected.lstrip("/"):
        raise Rejected(Reason.WRONG_FRAME, f"frame '{msg.header.frame_id}' is not '{expected}'")


def frame_id(msg: Any) -> str:
    """The header's frame id without the leading '/' ROS 1 frames often have."""
    return str(msg.header.frame_id).lstrip("/")


class TransformFields(NamedTuple):
    """The fields of one geometry_msgs/TransformStamped as sent: frames as written (a
    leading '/' kept), the stamp, and translation (x, y, z) then rotation (x, y, z, w)."""

    parent: str
    child: str
    sec: int
    nanosec: int
    values: tuple[float, ...]


def transform_fields(transform: Any) -> TransformFields:
    """The TransformFields of a geometry_msgs/TransformStamped message."""
    stamp, move, turn = transform.header.stamp, transform.transform.translation, transform.transform.rotation
    values = tuple(float(v) for v in (move.x, move.y, move.z, turn.x, turn.y, turn.z, turn.w))
    frames = str(transform.header.frame_id), str(transform.child_frame_id)
    return TransformFields(*frames, int(stamp.sec), int(stamp.nanosec), values)


def transform_from_msg(transform: Any, static: bool = False) -> TransformSample:
    """A geometry_msgs/TransformStamped; a zero stamp is accepted only for a static one."""
    return transform_sample(*transform_fields(transform), static)


def transform_sample(
    parent: str, child: str, sec: int, nanosec: int, values: tuple[float, ...], static: bool = False
) -> TransformSample:
    """transform_from_msg of a TransformStamped's fields (TransformFields; the leading '/'
    of a frame is dropped)."""
    parent, child = parent.lstrip("/"), child.lstrip("/")
    if not parent or not child:
        raise PoseRejected(Reason.BAD_TRANSFORM, f"frames '{parent}' -> '{child}' are not both named")
    if not static and sec == 0 and nanosec == 0:
        raise PoseRejected(Reason.ZERO_STAMP, f"transform {parent} -> {child} has a zero stamp")
    translation, rotation = values[:3], values[3:]
    norm = math.sqrt(sum(v * v for v in rotation)) if all(map(math.isfinite, rotation)) else math.nan
    if not all(map(math.isfinite, translation)) or not norm > 1e-9:
        raise PoseRejected(Reason.BAD_TRANSFORM, f"transform {parent} -> {child} is not a rigid transform")
    unit = (rotation[0] / norm, rotation[1] / norm, rotation[2] / norm, rotation[3] / norm)
    return TransformSample(parent, child, sec * 1_000_000_000 + nanosec, Rigid(translation, unit))
