"""The big map of the user-path item: a simulated 300 m x 300 m campus seen by a long-range
lidar, for scans whose cost is in their cells (hundreds of thousands per scan).

Nine 75 m blocks between 20 m streets hold two to four buildings each (axis-aligned boxes)
and trees (0.6 m squares) line the streets. The robot drives a serpentine along the four
east-west streets at 1 m/s. The lidar has 360 beams over the full circle out to 80 m with
3 cm noise and 1 % dropouts; a beam that meets nothing within 80 m reads +inf. Ranges are
cast analytically against the boxes (slab test), so simulating costs far less than mapping.
Units: metres and radians; poses are the laser's in the map frame.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.scan import LaserScan, Pose2D
from ..sim.worlds import smooth_path

SIZE = 300.0
BLOCK, STREET = 75.0, 20.0
BEAMS = 360
RANGE_MAX = 80.0
NOISE, DROPOUT = 0.03, 0.01


def campus_boxes(seed: int = 300) -> np.ndarray:
    """Buildings and trees as (n, 4) boxes x0, y0, x1, y1 (m)."""
    rng = np.random.default_rng(seed)
    boxes = []
    for i in range(3):
        for j in range(3):
            x0, y0 = STREET + i * (BLOCK + STREET) + 2.0, STREET + j * (BLOCK + STREET) + 2.0
            for k in range(int(rng.integers(2, 5))):  # buildings in strips across the block
                strip = (BLOCK - 4.0) / 4
                bx = x0 + k * strip + rng.uniform(0.0, 3.0)
                south, north = y0 + rng.uniform(0, 10), y0 + rng.uniform(45, 71)
                boxes.append((bx, south, bx + rng.uniform(8, strip), north))
    for street in range(4):  # trees along both sides of each east-west street
        y = street * (BLOCK + STREET) + STREET / 2
        for x in np.arange(8.0, SIZE - 4.0, 12.0):
            for side in (-7.0, 7.0):
                boxes.append((x - 0.3, y + side - 0.3, x + 0.3, y + side + 0.3))
    return np.array(boxes, dtype=np.float64)


def cast(boxes: np.ndarray, x: float, y: float, angles: np.ndarray) -> np.ndarray:
    """Distance (m) from (x, y) along each angle to the nearest box, +inf beyond RANGE_MAX."""
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx0, tx1 = (boxes[:, 0] - x) / dx, (boxes[:, 2] - x) / dx
        ty0, ty1 = (boxes[:, 1] - y) / dy, (boxes[:, 3] - y) / dy
    enter = np.maximum(np.minimum(tx0, tx1), np.minimum(ty0, ty1))
    leave = np.minimum(np.maximum(tx0, tx1), np.maximum(ty0, ty1))
    enter = np.where((leave >= enter) & (enter > 0.0), enter, np.inf)
    distance = np.nan_to_num(enter, nan=np.inf).min(axis=1)
    return np.where(distance <= RANGE_MAX, distance, np.inf)


def campus_scans(count: int, seed: int = 6) -> list[tuple[LaserScan, Pose2D]]:
    """``count`` scans evenly spaced along the serpentine, with noise from ``seed``."""
    streets = [street * (BLOCK + STREET) + STREET / 2 for street in range(4)]
    west, east = STREET / 2, SIZE - STREET / 2
    waypoints = []
    for k, y in enumerate(streets):
        waypoints += [(west, y), (east, y)] if k % 2 == 0 else [(east, y), (west, y)]
    path = smooth_path(waypoints, speed=1.0, step=0.05)
    xs, ys, yaws = path.pose_at(np.linspace(0.0, path.duration, count))
    boxes, rng = campus_boxes(), np.random.default_rng(seed)
    increment = 2.0 * math.pi / BEAMS
    offsets = -math.pi + increment * np.arange(BEAMS)
    scans = []
    for x, y, yaw in zip(xs.tolist(), ys.tolist(), yaws.tolist(), strict=True):
        ranges = cast(boxes, x, y, yaw + offsets)
        ranges = ranges + rng.normal(0.0, NOISE, BEAMS)
        ranges[rng.random(BEAMS) < DROPOUT] = np.inf
        scan = LaserScan(ranges.astype(np.float32), -math.pi, math.pi - increment, increment, 0.1, RANGE_MAX)
        scans.append((scan, Pose2D(x, y, yaw)))
    return scans
