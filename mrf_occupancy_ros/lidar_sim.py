"""A simulated 2-D lidar: ranges cast into a ground-truth World, then made noisy.

Rays are traversed exactly through the world's cells (raycast.traverse, all beams of a
scan at once); a ray's true range is the distance from the laser to where it enters its
first occupied cell, +inf if there is none within the maximum range. Measured ranges add
Gaussian noise, spurious short returns (uniform between range_min and the true range)
and dropouts (+inf), in that order of precedence: dropout, spurious, noise. Anything
beyond range_max reads +inf ("no return", REP 117). Beams a lidar does not use read NaN.
Units: metres and radians; poses are the laser's in the world (map) frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .raycast import RayCells, traverse
from .worlds import World


@dataclass(frozen=True)
class Lidar:
    """Beam geometry and noise of a planar laser scanner."""

    angle_min: float
    angle_increment: float
    count: int
    range_min: float
    range_max: float
    noise_std: float = 0.0
    spurious_rate: float = 0.0
    dropout_rate: float = 0.0
    unused_beams: tuple[int, ...] = ()
    frame_id: str = "laser"

    @property
    def angles(self) -> np.ndarray:
        """Beam angles relative to the laser heading (rad)."""
        return self.angle_min + self.angle_increment * np.arange(self.count)


CORRIDOR_LIDAR = Lidar(
    angle_min=-math.pi / 2,
    angle_increment=math.pi / 4,
    count=5,
    range_min=0.01,
    range_max=0.9,
    noise_std=0.1,
    unused_beams=(2,),
)
"""The paper's sensor at 0.1 m cells: beams at -pi/2, -pi/4, +pi/4, +pi/2 (the straight-ahead
beam a LaserScan needs for even spacing reads NaN), 9 cells range, noise of one cell."""

OFFICE_LIDAR = Lidar(
    angle_min=-math.pi,
    angle_increment=2.0 * math.pi / 360,
    count=360,
    range_min=0.1,
    range_max=12.0,
    noise_std=0.015,
    spurious_rate=0.01,
    dropout_rate=0.02,
)
"""A typical 360-beam, 12 m indoor lidar: 1.5 cm range noise, 1 % spurious short returns
(dust, glass, crosstalk) and 2 % dropouts (dark or specular surfaces)."""


@dataclass(frozen=True)
class RayHits:
    """The cells of rays cast into a world, and where each ray stops."""

    cells: RayCells
    first_hit: np.ndarray  # (n,) flat index into cells of the first occupied cell, -1 if none
    distance: np.ndarray  # (n,) metres to the entry of that cell, +inf if none
    inside: np.ndarray  # (cells,) bool: the cell lies inside the world grid


def cast_rays(world: World, x: float, y: float, angles: np.ndarray, max_range: float) -> RayHits:
    """Rays from the laser at (x, y) along world-frame ``angles`` up to ``max_range`` metres.

    Rays are cut where they leave the world's grid (outside is free and unobservable).
    """
    resolution = world.resolution
    start = np.array([(x - world.origin[0]) / resolution, (y - world.origin[1]) / resolution])
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    length = np.full(angles.size, max_range / resolution)
    rows, cols = world.shape
    with np.errstate(divide="ignore"):
        for axis, size in ((0, cols), (1, rows)):
            d = direction[:, axis]
            exit_t = np.where(d > 0, (size - start[axis]) / d, np.where(d < 0, -start[axis] / d, np.inf))
            length = np.minimum(length, np.maximum(exit_t - 1e-9, 0.0))
    cells = traverse(start, start + length[:, None] * direction)
    inside = (cells.x >= 0) & (cells.x < cols) & (cells.y >= 0) & (cells.y < rows)
    occupied = np.zeros(cells.x.size, dtype=bool)
    occupied[inside] = world.occupied[cells.y[inside], cells.x[inside]]
    big = np.iinfo(np.int64).max
    candidate = np.where(occupied, np.arange(cells.x.size), big)
    first = np.minimum.reduceat(candidate, cells.offsets[:-1])
    has_hit = first != big
    first_hit = np.where(has_hit, first, -1)
    distance = np.full(angles.size, np.inf)
    if has_hit.any():
        hit_x = cells.x[first[has_hit]].astype(np.float64)
        hit_y = cells.y[first[has_hit]].astype(np.float64)
        distance[has_hit] = resolution * _entry_distance(start, direction[has_hit], hit_x, hit_y)
    return RayHits(cells, first_hit, distance, inside)


def _entry_distance(
    start: np.ndarray, direction: np.ndarray, cell_x: np.ndarray, cell_y: np.ndarray
) -> np.ndarray:
    """Distance (cells) along unit ``direction`` from ``start`` to where a ray enters a cell."""
    entries = []
    for axis, cell in ((0, cell_x), (1, cell_y)):
        d = direction[:, axis]
        near = np.where(d > 0, cell, cell + 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d != 0.0, (near - start[axis]) / d, -np.inf)
        entries.append(t)
    return np.maximum(np.maximum(entries[0], entries[1]), 0.0)


def true_ranges(lidar: Lidar, world: World, x: float, y: float, yaw: float) -> np.ndarray:
    """Noise-free ranges (m) of every beam from the laser pose; +inf beyond range_max."""
    hits = cast_rays(world, x, y, yaw + lidar.angles, lidar.range_max)
    return np.where(hits.distance <= lidar.range_max, hits.distance, np.inf)


def measure(
    lidar: Lidar, world: World, x: float, y: float, yaw: float, rng: np.random.Generator
) -> np.ndarray:
    """One noisy scan (float32 ranges) from the laser pose; draws 4 x count numbers from rng."""
    truth = true_ranges(lidar, world, x, y, yaw)
    noise = rng.normal(0.0, lidar.noise_std, lidar.count) if lidar.noise_std > 0 else np.zeros(lidar.count)
    spurious = rng.random(lidar.count) < lidar.spurious_rate
    spurious_at = rng.random(lidar.count)
    dropout = rng.random(lidar.count) < lidar.dropout_rate
    ranges = truth + noise
    reach = np.minimum(truth, lidar.range_max)
    ranges = np.where(spurious, lidar.range_min + spurious_at * (reach - lidar.range_min), ranges)
    ranges = np.where(dropout | (ranges > lidar.range_max), np.inf, ranges)
    ranges[list(lidar.unused_beams)] = np.nan
    return ranges.astype(np.float32)
