"""A synthetic drive through a square room (base poses and laser scans, with their rclpy
messages), and the bit-for-bit fingerprints of a mapper the tests compare."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan as CoreScan
from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.ingest.pose_sync import interpolate
from support.ros_messages import pose_msg, scan_msg

ROOM_HALF_WIDTH = 2.0
"""The synthetic room's walls are at x, y = +-2 m (map frame)."""


def room_ranges(laser: Pose2D, angles: np.ndarray) -> np.ndarray:
    """Distances (m) from ``laser`` to the room's walls along map-frame beam ``angles``."""
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    position = np.array([laser.x, laser.y])
    with np.errstate(divide="ignore"):
        to_wall = (np.sign(directions) * ROOM_HALF_WIDTH - position) / directions
    return np.min(np.where(directions != 0.0, to_wall, np.inf), axis=1)


@dataclass(frozen=True)
class Drive:
    """A synthetic run around the room: base poses in the map frame and laser scans."""

    pose_stamps: list[float]
    poses: list[Pose2D]  # of the base
    scan_stamps: list[float]
    scans: list[CoreScan]
    scan_base_poses: list[Pose2D]  # the base at each scan's stamp

    def pose_msgs(self, pose_type: str = "geometry_msgs/msg/PoseStamped") -> list[Any]:
        return [pose_msg(pose_type, t, p) for t, p in zip(self.pose_stamps, self.poses, strict=True)]

    def scan_msgs(self) -> list[LaserScan]:
        return [scan_msg(t, s) for t, s in zip(self.scan_stamps, self.scans, strict=True)]


def drive(
    count: int = 20,
    laser_offset: Pose2D | None = None,
    between_poses: bool = True,
    start: float = 1000.0,
    period: float = 0.1,
    beams: int = 121,
    seed: int = 7,
) -> Drive:
    """``count`` poses on a circle of 0.6 m radius; one scan per pose (at the pose's stamp)
    or, with ``between_poses``, half way between consecutive poses (count - 1 scans)."""
    rng = np.random.default_rng(seed)
    laser_offset = laser_offset or Pose2D(0.0, 0.0, 0.0)
    pose_stamps = [start + period * i for i in range(count)]
    turn = [0.2 * i for i in range(count)]
    poses = [Pose2D(0.6 * math.cos(a), 0.6 * math.sin(a), a + math.pi / 2.0) for a in turn]
    if between_poses:
        scan_stamps = [start + period * (i + 0.5) for i in range(count - 1)]
        scan_base = [interpolate(poses[i], poses[i + 1], 0.5) for i in range(count - 1)]
    else:
        scan_stamps, scan_base = list(pose_stamps), list(poses)
    angle_min = float(np.float32(-0.75 * math.pi))
    increment = float(np.float32(1.5 * math.pi / (beams - 1)))
    angle_max = float(np.float32(angle_min + increment * (beams - 1)))
    scans = []
    for base in scan_base:
        laser = base.compose(laser_offset)
        angles = laser.yaw + angle_min + increment * np.arange(beams)
        ranges = room_ranges(laser, angles) + rng.normal(0.0, 0.01, beams)
        ranges[rng.random(beams) < 0.05] = np.inf  # some beams without a return
        scans.append(
            CoreScan(ranges.astype(np.float32), angle_min, angle_max, increment, float(np.float32(0.05)), 8.0)
        )
    return Drive(pose_stamps, poses, scan_stamps, scans, scan_base)


def snapshot(mapper: OnlineMapper) -> dict[str, Any]:
    """Every layer's bytes, the grid's window and the revision: equal means bit-for-bit."""
    layers = {name: layer.tobytes() for name, layer in mapper.grid.layers.items()}
    return {**layers, "box": mapper.grid.box, "revision": mapper.revision}


def layers_of(mapper: OnlineMapper) -> dict[str, Any]:
    """Every layer's bytes and the grid's window (not the revision counter)."""
    return {key: value for key, value in snapshot(mapper).items() if key != "revision"}


def assert_nontrivial(values: np.ndarray) -> None:
    assert {-1, 0, 100} <= set(np.unique(values).tolist()), "the map should hold free, occupied and unknown"
