"""Ground truth: a World (a boolean occupancy grid with its lattice), rays cast into it,
and a World read from an OccupancyGrid. Shared by the simulator (which measures scans in a
World) and the evaluation (which works out what a laser could see of it), so neither
depends on the other. Units: metres, radians; row 0 = lowest y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.raycast import RayCells, traverse


@dataclass(frozen=True)
class World:
    """A ground-truth occupancy grid: ``occupied[row, col]``, row 0 = lowest y."""

    name: str
    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float]

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def values(self) -> np.ndarray:
        """OccupancyGrid int8 values: 100 occupied, 0 free."""
        return np.where(self.occupied, 100, 0).astype(np.int8)

    def clearance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m) from world points to the nearest occupied cell centre."""
        import scipy.ndimage  # on first use: a slow import

        distance = scipy.ndimage.distance_transform_edt(~self.occupied) * self.resolution
        cols = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(int)
        rows = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(int)
        return distance[rows, cols]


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


def truth_from_grid(values: np.ndarray, resolution: float, origin: tuple[float, float]) -> World:
    """A World from OccupancyGrid values (row 0 = lowest y): occupied where value >= 50.

    The message's float32 resolution is taken as the shortest decimal that rounds to it."""
    resolution = float(str(np.float32(resolution)))
    return World(
        "ground_truth", np.asarray(values) >= 50, float(resolution), (float(origin[0]), float(origin[1]))
    )
