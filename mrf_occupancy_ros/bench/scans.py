"""The benchmark's workload: Hokuyo-class scans simulated in a large building.

The building is 40 m x 40 m at 0.05 m cells: a 4 x 4 grid of 10 m rooms behind 0.1 m
walls, each wall pierced by a 2 m doorway at its middle, with desks, cabinets and pillars
in the rooms' corners. The robot tours every room on a serpentine through the room
centres and doorways, so most returns are 2 to 10 m away. The laser is a UTM-30LX-class
scanner: 1081 beams over 270 degrees, range_max 30 m, 2 cm noise, 3 % dropouts (no
return) and 0.5 % spurious short returns. Units: metres, radians; poses are the laser's
in the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.scan import LaserScan, Pose2D
from ..evaluation.truth import World
from ..sim.lidar import Lidar, measure
from ..sim.worlds import Trajectory, smooth_path

RESOLUTION = 0.05
BUILDING_SIZE = 40.0
"""Width and height of the building (m); its lower-left corner is the map origin."""
ROOMS = 4
"""Rooms along each side."""
WALL = 0.1
DOOR = 2.0

HOKUYO = Lidar(
    angle_min=-math.radians(135.0),
    angle_increment=math.radians(270.0) / 1080,
    count=1081,
    range_min=0.1,
    range_max=30.0,
    noise_std=0.02,
    spurious_rate=0.005,
    dropout_rate=0.03,
    frame_id="laser",
)
"""1081 beams over 270 degrees (0.25 degree steps), 0.1 to 30 m."""


@dataclass(frozen=True)
class Workload:
    """Scans with the laser poses they were taken from, and their range statistics."""

    scans: list[tuple[LaserScan, Pose2D]]
    median_return: float  # metres, over beams with a return
    share_2_to_10: float  # share of returns between 2 and 10 m
    share_no_return: float  # share of beams that read +inf

    def as_dict(self) -> dict[str, float | int]:
        return {
            "scans": len(self.scans),
            "beams_per_scan": HOKUYO.count,
            "median_return_m": round(self.median_return, 3),
            "share_returns_2_to_10_m": round(self.share_2_to_10, 4),
            "share_no_return": round(self.share_no_return, 4),
        }


def building() -> World:
    """The 40 m x 40 m building (see the module docstring)."""
    cells = round(BUILDING_SIZE / RESOLUTION)
    occupied = np.zeros((cells, cells), dtype=bool)

    def box(x0: float, y0: float, x1: float, y1: float, value: bool = True) -> None:
        rows = slice(round(y0 / RESOLUTION), round(y1 / RESOLUTION))
        cols = slice(round(x0 / RESOLUTION), round(x1 / RESOLUTION))
        occupied[rows, cols] = value

    room = BUILDING_SIZE / ROOMS
    for k in range(ROOMS + 1):  # walls, the outer ones included
        offset = min(max(k * room - WALL / 2, 0.0), BUILDING_SIZE - WALL)
        box(offset, 0.0, offset + WALL, BUILDING_SIZE)
        box(0.0, offset, BUILDING_SIZE, offset + WALL)
    for k in range(1, ROOMS):  # a doorway in the middle of every inner wall segment
        for m in range(ROOMS):
            middle = (m + 0.5) * room
            box(k * room - WALL, middle - DOOR / 2, k * room + WALL, middle + DOOR / 2, False)
            box(middle - DOOR / 2, k * room - WALL, middle + DOOR / 2, k * room + WALL, False)
    rng = np.random.default_rng(79)
    for i in range(ROOMS):
        for j in range(ROOMS):
            cx, cy = (i + 0.5) * room, (j + 0.5) * room
            for sx, sy in ((-1, -1), (-1, 1), (1, -1), (1, 1)):  # furniture off the tour's lines
                w, h = rng.uniform(0.4, 1.4, 2)
                x, y = cx + sx * rng.uniform(2.2, 3.6), cy + sy * rng.uniform(2.2, 3.6)
                box(x - w / 2, y - h / 2, x + w / 2, y + h / 2)
    return World("building", occupied, RESOLUTION, (0.0, 0.0))


def tour() -> Trajectory:
    """A serpentine through every room centre, row by row (0.5 m/s)."""
    room = BUILDING_SIZE / ROOMS
    waypoints = []
    for j in range(ROOMS):
        columns = range(ROOMS) if j % 2 == 0 else reversed(range(ROOMS))
        waypoints += [((i + 0.5) * room, (j + 0.5) * room) for i in columns]
    return smooth_path(waypoints, speed=0.5)


def hokuyo_scans(count: int, seed: int = 6) -> Workload:
    """``count`` scans evenly spaced along the tour, with noise from ``seed``."""
    world, path = building(), tour()
    rng = np.random.default_rng(seed)
    x, y, yaw = path.pose_at(np.linspace(0.0, path.duration, count))
    scans, ranges = [], []
    for px, py, pyaw in zip(x.tolist(), y.tolist(), yaw.tolist(), strict=True):
        reading = measure(HOKUYO, world, px, py, pyaw, rng)
        scan = LaserScan(
            reading,
            HOKUYO.angle_min,
            HOKUYO.angle_min + HOKUYO.angle_increment * (HOKUYO.count - 1),
            HOKUYO.angle_increment,
            HOKUYO.range_min,
            HOKUYO.range_max,
        )
        scans.append((scan, Pose2D(px, py, pyaw)))
        ranges.append(reading)
    every = np.concatenate(ranges)
    returns = every[np.isfinite(every)]
    return Workload(
        scans,
        float(np.median(returns)),
        float(np.mean((returns >= 2.0) & (returns <= 10.0))),
        float(np.mean(np.isinf(every))),
    )
