"""ROS 2 Jazzy message objects of ``rosbags`` (no ROS install): the types the package reads
and writes, and builders for the ones it records (scans, poses, odometry, transforms, maps).

Stamps are integer nanoseconds; positions metres, angles radians; a planar pose's
quaternion is a rotation about +z.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""Message classes and definitions of ROS 2 Jazzy."""

LASER_SCAN = "sensor_msgs/msg/LaserScan"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
ROS1_TF_MESSAGE = "tf/msg/tfMessage"
"""ROS 1's older transform list (tf, before tf2): the same fields as TFMessage."""
TF_TYPES = (TF_MESSAGE, ROS1_TF_MESSAGE)
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"

NS = 1_000_000_000


def time_msg(stamp_ns: int) -> Any:
    """builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = divmod(int(stamp_ns), NS)
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=time_msg(stamp_ns), frame_id=frame_id)


def quaternion_z(yaw: float) -> Any:
    """geometry_msgs/Quaternion of a rotation by ``yaw`` about +z."""
    return TYPESTORE.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)
    )


def planar_pose(x: float, y: float, yaw: float) -> Any:
    types = TYPESTORE.types
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=quaternion_z(yaw),
    )


def vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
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
        header=header(stamp_ns, frame_id),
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
    """geometry_msgs/PoseStamped of a planar pose."""
    return TYPESTORE.types[POSE_STAMPED](header=header(stamp_ns, frame_id), pose=planar_pose(x, y, yaw))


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
        header=header(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=planar_pose(x, y, yaw), covariance=covariance
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=vector3(speed), angular=vector3(z=yaw_rate)),
            covariance=covariance.copy(),
        ),
    )


def transform_stamped(
    stamp_ns: int,
    parent: str,
    child: str,
    translation: tuple[float, float, float],
    rotation: tuple[float, float, float, float],
) -> Any:
    """geometry_msgs/TransformStamped of ``child`` in ``parent``; rotation (x, y, z, w)."""
    types = TYPESTORE.types
    qx, qy, qz, qw = (float(value) for value in rotation)
    return types["geometry_msgs/msg/TransformStamped"](
        header=header(stamp_ns, parent),
        child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](
            translation=vector3(*translation),
            rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )


def planar_transform(stamp_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    """geometry_msgs/TransformStamped of a planar pose of ``child`` in ``parent``."""
    return transform_stamped(
        stamp_ns, parent, child, (x, y, 0.0), (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
    )


def tf_message(transforms: list[Any]) -> Any:
    """tf2_msgs/TFMessage of TransformStamped messages."""
    return TYPESTORE.types[TF_MESSAGE](transforms=list(transforms))


def occupancy_grid(
    stamp_ns: int, frame_id: str, values: np.ndarray, resolution: float, origin: tuple[float, float]
) -> Any:
    """nav_msgs/OccupancyGrid of int8 values (row 0 = lowest y), origin = cell [0, 0] corner."""
    values = np.ascontiguousarray(values, dtype=np.int8)
    height, width = values.shape
    info = TYPESTORE.types["nav_msgs/msg/MapMetaData"](
        map_load_time=time_msg(stamp_ns),
        resolution=float(resolution),
        width=int(width),
        height=int(height),
        origin=planar_pose(origin[0], origin[1], 0.0),
    )
    return TYPESTORE.types[OCCUPANCY_GRID](header=header(stamp_ns, frame_id), info=info, data=values.ravel())


def grid_values(message: Any) -> np.ndarray:
    """The int8 (height, width) array of an OccupancyGrid message, row 0 = lowest y."""
    data = np.asarray(message.data, dtype=np.int8)
    return data.reshape(int(message.info.height), int(message.info.width))
