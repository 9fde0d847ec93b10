"""Exact 2-D grid traversal (Amanatides & Woo) of many rays at once, without a loop per ray.

Coordinates are continuous cell coordinates (metres / resolution) on the global lattice:
cell (i, j) covers [i, i + 1) x [j, j + 1). A ray from ``start`` to ``end`` visits every
cell its segment passes through, in order, moving one cell in x or y at each step; so no
cell on the beam is skipped and none off it is touched. Where the segment passes exactly
through a lattice corner, the x step is taken first.

For each ray the x-boundary crossings and the y-boundary crossings are each evenly
spaced along the ray, so the position of the k-th x crossing in the merged sequence is
k + (number of y crossings before it), a closed form. The steps of all rays are written
into one flat array and a segmented cumulative sum turns them into cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RayCells:
    """Cells of many rays, flattened: ray b owns ``x[offsets[b]:offsets[b + 1]]`` (and y).

    The first cell of each ray is the start cell, the last is the end cell.
    """

    x: np.ndarray
    y: np.ndarray
    offsets: np.ndarray

    @property
    def last(self) -> np.ndarray:
        """Flat index of each ray's end cell."""
        return self.offsets[1:] - 1


def ray_lengths(start: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Number of cells each ray from ``start`` (2,) to ``ends`` (n, 2) visits."""
    start_cell = np.floor(start)
    end_cells = np.floor(ends)
    return (np.abs(end_cells - start_cell).sum(axis=1) + 1).astype(np.int64)


def traverse(start: np.ndarray, ends: np.ndarray) -> RayCells:
    """All cells visited by the rays from ``start`` (2,) to each of ``ends`` (n, 2)."""
    start = np.asarray(start, dtype=np.float64)
    ends = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
    start_cell = np.floor(start).astype(np.int64)
    end_cells = np.floor(ends).astype(np.int64)
    delta_cells = end_cells - start_cell
    step = np.sign(delta_cells)
    crossings = np.abs(delta_cells)  # (n, 2): x and y boundaries crossed
    distance = np.abs(ends - start)  # (n, 2): extent of the ray along x and y, in cells
    # Distance along each axis from the start to the first boundary in the ray's direction.
    first = np.where(step > 0, start_cell + 1 - start, start - start_cell)

    lengths = crossings.sum(axis=1) + 1
    offsets = np.zeros(lengths.size + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    total = int(offsets[-1])

    # Where each ray's x steps fall in its merged step sequence.
    x_count = crossings[:, 0]
    x_ray = np.repeat(np.arange(x_count.size), x_count)
    x_first = np.zeros(x_count.size, dtype=np.int64)
    np.cumsum(x_count[:-1], out=x_first[1:])
    k = np.arange(x_ray.size) - x_first[x_ray]
    # Multiply before dividing: dy / dx alone can overflow for a nearly vertical ray.
    with np.errstate(over="ignore"):
        along_y = (first[x_ray, 0] + k) * distance[x_ray, 1] / distance[x_ray, 0]
    y_before = np.clip(np.ceil(along_y - first[x_ray, 1]), 0, crossings[x_ray, 1]).astype(np.int64)
    x_position = offsets[x_ray] + 1 + k + y_before

    is_x_step = np.zeros(total, dtype=bool)
    is_x_step[x_position] = True
    ray_of_cell = np.repeat(np.arange(lengths.size), lengths)
    is_step = np.ones(total, dtype=bool)
    is_step[offsets[:-1]] = False

    step_x = np.where(is_x_step, step[ray_of_cell, 0], 0)
    step_y = np.where(is_step & ~is_x_step, step[ray_of_cell, 1], 0)
    cells_x = np.cumsum(step_x)
    cells_y = np.cumsum(step_y)
    cells_x += start_cell[0] - np.repeat(cells_x[offsets[:-1]], lengths)
    cells_y += start_cell[1] - np.repeat(cells_y[offsets[:-1]], lengths)
    return RayCells(cells_x, cells_y, offsets)
