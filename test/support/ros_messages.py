"""rclpy messages the tests send to the node: stamps, headers, poses of each pose type and
laser scans holding exactly a core scan's fields (no rclpy context is needed to build them)."""

from __future__ import annotations

import array
import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseStamped,
    PoseWithCovariance,
    PoseWithCovarianceStamped,
    Quaternion,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header

from mrf_occupancy_ros.core.scan import LaserScan as CoreScan
from mrf_occupancy_ros.core.scan import Pose2D
from support.messages import seconds_fields, stamp_fields


def time_msg(seconds: float) -> Time:
    """builtin_interfaces/Time of ``seconds`` (rounded to the nanosecond)."""
    sec, nanosec = seconds_fields(seconds)
    return Time(sec=sec, nanosec=nanosec)


def time_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time of ``stamp_ns`` nanoseconds, exactly (sec clamped to int32)."""
    sec, nanosec = stamp_fields(stamp_ns)
    return Time(sec=sec, nanosec=nanosec)


def header(stamp: float | Time, frame_id: str) -> Header:
    return Header(stamp=stamp if isinstance(stamp, Time) else time_msg(stamp), frame_id=frame_id)


def quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def pose_stamped(
    msg_header: Header, x: float, y: float, z: float = 0.0, orientation: Quaternion | None = None
) -> PoseStamped:
    """A PoseStamped at (x, y, z) with ``orientation`` (identity if None)."""
    return PoseStamped(
        header=msg_header,
        pose=Pose(position=Point(x=x, y=y, z=z), orientation=orientation or Quaternion(w=1.0)),
    )


def pose_msg(pose_type: str, stamp: float, pose: Pose2D, frame: str = "map") -> Any:
    """The base pose as a PoseStamped, PoseWithCovarianceStamped or Odometry message."""
    msg_header = header(stamp, frame)
    geometry = Pose(position=Point(x=pose.x, y=pose.y, z=0.0), orientation=quaternion(pose.yaw))
    if pose_type == "geometry_msgs/msg/PoseStamped":
        return PoseStamped(header=msg_header, pose=geometry)
    if pose_type == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return PoseWithCovarianceStamped(header=msg_header, pose=PoseWithCovariance(pose=geometry))
    if pose_type == "nav_msgs/msg/Odometry":
        return Odometry(header=msg_header, child_frame_id="base_link", pose=PoseWithCovariance(pose=geometry))
    raise ValueError(f"unknown pose type {pose_type}")


def laser_scan(msg_header: Header, scan: CoreScan) -> LaserScan:
    """A sensor_msgs/LaserScan with ``msg_header`` holding exactly ``scan``'s fields."""
    msg = LaserScan(
        header=msg_header,
        angle_min=scan.angle_min,
        angle_max=scan.angle_max,
        angle_increment=scan.angle_increment,
        range_min=scan.range_min,
        range_max=scan.range_max,
    )
    msg.ranges = array.array("f", np.asarray(scan.ranges, dtype=np.float32).tobytes())
    return msg


def scan_msg(stamp: float, scan: CoreScan, frame: str = "laser") -> LaserScan:
    """A sensor_msgs/LaserScan holding exactly ``scan`` (whose floats are float32 values)."""
    return laser_scan(header(stamp, frame), scan)
