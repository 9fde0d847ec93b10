"""LaserScan, pose and transform messages as plain namespaces, read by attribute as the
core reads rclpy and rosbags objects (stamps in seconds or nanoseconds)."""

from __future__ import annotations

import array
import math
from types import SimpleNamespace
from typing import Any

INT32_MAX = 2**31 - 1


def stamp_fields(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp, sec clamped to int32 (builtin_interfaces/Time)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return max(-(2**31), min(INT32_MAX, sec)), nanosec


def seconds_fields(t: float) -> tuple[int, int]:
    """(sec, nanosec) of ``t`` seconds, rounded to the nanosecond."""
    sec = math.floor(t)
    return sec, round((t - sec) * 1e9)


def stamp(t: float) -> SimpleNamespace:
    """The stamp of ``t`` seconds (rounded to the nanosecond)."""
    sec, nanosec = seconds_fields(t)
    return SimpleNamespace(sec=sec, nanosec=nanosec)


def stamp_ns(stamp_ns: int) -> SimpleNamespace:
    """The stamp of ``stamp_ns`` nanoseconds, exactly (clamped as stamp_fields says)."""
    sec, nanosec = stamp_fields(stamp_ns)
    return SimpleNamespace(sec=sec, nanosec=nanosec)


def header(t: float | SimpleNamespace, frame_id: str) -> SimpleNamespace:
    """A std_msgs/Header: ``t`` in seconds, or a stamp."""
    return SimpleNamespace(stamp=t if isinstance(t, SimpleNamespace) else stamp(t), frame_id=frame_id)


def scan_msg(
    t: float | SimpleNamespace, ranges: Any = None, frame: str = "laser", **fields: Any
) -> SimpleNamespace:
    """A LaserScan, by default 61 beams over [-pi/2, pi/2] from 0.1 to 8 m. ``ranges``: a
    list or tuple becomes float32 ranges in an array.array (as rclpy gives), anything else
    (an ndarray, an array.array) is kept as it is; ``fields`` override the geometry or add
    fields (``intensities``)."""
    geometry = {"angle_min": -math.pi / 2, "angle_max": math.pi / 2, "angle_increment": math.pi / 60}
    geometry.update({"range_min": 0.1, "range_max": 8.0})
    geometry.update(fields)
    if ranges is None:
        ranges = [2.0 + 0.5 * math.sin(k / 5) for k in range(61)]
    if isinstance(ranges, list | tuple):
        ranges = array.array("f", ranges)
    return SimpleNamespace(header=header(t, frame), ranges=ranges, **geometry)


def quaternion_of(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX (yaw, pitch, roll) rotation."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def geometry_pose(
    x: float, y: float, z: float = 0.0, orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
) -> SimpleNamespace:
    """A geometry_msgs/Pose at (x, y, z) with the quaternion ``orientation`` (x, y, z, w)."""
    qx, qy, qz, qw = orientation
    return SimpleNamespace(
        position=SimpleNamespace(x=x, y=y, z=z), orientation=SimpleNamespace(x=qx, y=qy, z=qz, w=qw)
    )


def pose_stamped(
    t: float | SimpleNamespace,
    x: float,
    y: float,
    z: float = 0.0,
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    frame: str = "map",
) -> SimpleNamespace:
    """A geometry_msgs/PoseStamped at (x, y, z) with the quaternion ``orientation`` in ``frame``."""
    return SimpleNamespace(header=header(t, frame), pose=geometry_pose(x, y, z, orientation))


def pose_msg(
    t: float | SimpleNamespace, x: float, y: float, yaw: float, frame: str = "map"
) -> SimpleNamespace:
    """A PoseStamped of the base at (x, y) heading ``yaw`` in ``frame``."""
    return pose_stamped(t, x, y, orientation=(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)), frame=frame)


def transform(
    t: float, parent: str, child: str, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, roll: float = 0.0
) -> SimpleNamespace:
    """A TransformStamped of ``child`` in ``parent``: rotated by ``roll`` about x, then ``yaw`` about z."""
    cr, sr, cy, sy = math.cos(roll / 2), math.sin(roll / 2), math.cos(yaw / 2), math.sin(yaw / 2)
    rotation = SimpleNamespace(x=cy * sr, y=-sy * sr, z=sy * cr, w=cy * cr)
    return SimpleNamespace(
        header=header(t, parent),
        child_frame_id=child,
        transform=SimpleNamespace(translation=SimpleNamespace(x=x, y=y, z=0.0), rotation=rotation),
    )


def tf_msg(*transforms: SimpleNamespace) -> SimpleNamespace:
    return SimpleNamespace(transforms=list(transforms))
