"""LaserScan, pose and transform messages as plain namespaces, read by attribute as the
core reads rclpy and rosbags objects (stamps in seconds)."""

from __future__ import annotations

import array
import math
from types import SimpleNamespace


def stamp(t: float) -> SimpleNamespace:
    sec = math.floor(t)
    return SimpleNamespace(sec=sec, nanosec=round((t - sec) * 1e9))


def scan_msg(t: float, ranges=None, **fields) -> SimpleNamespace:
    """A 61-beam LaserScan over [-pi/2, pi/2] (float32 ranges in an array.array, as rclpy gives)."""
    geometry = {"angle_min": -math.pi / 2, "angle_max": math.pi / 2, "angle_increment": math.pi / 60}
    geometry.update({"range_min": 0.1, "range_max": 8.0})
    geometry.update(fields)
    if ranges is None:
        ranges = [2.0 + 0.5 * math.sin(k / 5) for k in range(61)]
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp(t), frame_id="laser"), ranges=array.array("f", ranges), **geometry
    )


def pose_msg(t: float, x: float, y: float, yaw: float, frame: str = "map") -> SimpleNamespace:
    orientation = SimpleNamespace(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    pose = SimpleNamespace(position=SimpleNamespace(x=x, y=y, z=0.0), orientation=orientation)
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp(t), frame_id=frame), pose=pose)


def transform(
    t: float, parent: str, child: str, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, roll: float = 0.0
) -> SimpleNamespace:
    """A TransformStamped of ``child`` in ``parent``: rotated by ``roll`` about x, then ``yaw`` about z."""
    cr, sr, cy, sy = math.cos(roll / 2), math.sin(roll / 2), math.cos(yaw / 2), math.sin(yaw / 2)
    rotation = SimpleNamespace(x=cy * sr, y=-sy * sr, z=sy * cr, w=cy * cr)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp(t), frame_id=parent),
        child_frame_id=child,
        transform=SimpleNamespace(translation=SimpleNamespace(x=x, y=y, z=0.0), rotation=rotation),
    )


def tf_msg(*transforms: SimpleNamespace) -> SimpleNamespace:
    return SimpleNamespace(transforms=list(transforms))
