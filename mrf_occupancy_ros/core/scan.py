"""Laser scans and laser poses as the core sees them, and the checks every scan passes.

Units: metres and radians. A pose is the laser's pose in the map frame. Beam i of a scan
points at ``yaw + angle_min + i * angle_increment`` (sensor_msgs/LaserScan convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PoseRejected, Reason, ScanRejected

MAX_COORDINATE = 1.0e7
"""Largest |x| or |y| in metres the core accepts for a pose (10,000 km)."""


@dataclass(frozen=True)
class LaserScan:
    """The geometry and readings of one scan (sensor_msgs/LaserScan without the header)."""

    ranges: np.ndarray
    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position (x, y) in metres, heading yaw in radians."""

    x: float
    y: float
    yaw: float

    def compose(self, other: Pose2D) -> Pose2D:
        """This pose followed by ``other`` expressed in this pose's frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            math.atan2(math.sin(self.yaw + other.yaw), math.cos(self.yaw + other.yaw)),
        )


def validate_scan(scan: LaserScan) -> None:
    """Raise ScanRejected if the scan's geometry is inconsistent; return None if usable.

    The number of ranges must be (angle_max - angle_min) / angle_increment + 1, to within
    one beam (drivers differ in whether angle_max is the last beam or one past it).
    """
    count = int(np.size(scan.ranges))
    if count == 0:
        raise ScanRejected(Reason.EMPTY_SCAN, "scan has no ranges")
    inc = scan.angle_increment
    if not math.isfinite(inc) or inc <= 0.0:
        raise ScanRejected(Reason.BAD_INCREMENT, f"angle_increment must be finite and > 0, got {inc}")
    if not (math.isfinite(scan.angle_min) and math.isfinite(scan.angle_max)):
        raise ScanRejected(Reason.BAD_ANGLES, "angle_min and angle_max must be finite")
    if scan.angle_max < scan.angle_min or scan.angle_max - scan.angle_min > 4.0 * math.pi:
        raise ScanRejected(
            Reason.BAD_ANGLES, f"angle range [{scan.angle_min}, {scan.angle_max}] is not a laser's"
        )
    expected = (scan.angle_max - scan.angle_min) / inc + 1.0
    if abs(expected - count) > 1.0 + 1e-6 * expected:
        raise ScanRejected(
            Reason.RANGE_COUNT_MISMATCH,
            f"{count} ranges, but angle_min/angle_max/angle_increment describe {expected:.1f}",
        )
    if not (math.isfinite(scan.range_min) and math.isfinite(scan.range_max)):
        raise ScanRejected(Reason.BAD_RANGE_LIMITS, "range_min and range_max must be finite")
    if scan.range_min < 0.0 or scan.range_min > scan.range_max:
        raise ScanRejected(
            Reason.BAD_RANGE_LIMITS,
            f"need 0 <= range_min <= range_max, got {scan.range_min} and {scan.range_max}",
        )


def mirrored(scan: LaserScan) -> LaserScan:
    """The scan of a laser mounted upside down, as an upright one sees it: beam order
    reversed and angles negated (beam i at -(angle of beam n-1-i))."""
    last = scan.angle_min + scan.angle_increment * (scan.ranges.size - 1)
    return LaserScan(
        ranges=np.ascontiguousarray(scan.ranges[::-1]),
        angle_min=-last,
        angle_max=-scan.angle_min,
        angle_increment=scan.angle_increment,
        range_min=scan.range_min,
        range_max=scan.range_max,
    )


def validate_pose(pose: Pose2D) -> None:
    """Raise PoseRejected unless the pose is finite and within MAX_COORDINATE."""
    values = (pose.x, pose.y, pose.yaw)
    if not all(math.isfinite(v) for v in values):
        raise PoseRejected(Reason.BAD_POSE, f"pose has a non-finite value: {values}")
    if abs(pose.x) > MAX_COORDINATE or abs(pose.y) > MAX_COORDINATE:
        raise PoseRejected(Reason.BAD_POSE, f"pose ({pose.x}, {pose.y}) is beyond {MAX_COORDINATE} m")
