"""A 2-D grid of named layers that grows, in chunks, to hold whatever is inserted.

Cells live on one global lattice anchored at the world origin: global cell (i, j) covers
x in [i * resolution, (i + 1) * resolution) and y in [j * resolution, (j + 1) * resolution),
in metres, in the map frame. The arrays hold a window of that lattice; array index
[row, col] is global cell (col + offset_x, row + offset_y), so row 0 is the lowest y, as in
nav_msgs/OccupancyGrid. Growing moves the window, never a cell's world position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MapCapacityError
from .layer_memory import move_rows, zeroed

WRITTEN_ROWS_BLOCK = 1 << 20
"""Bytes of a layer read at a time while looking for its first and last written row."""


@dataclass(frozen=True)
class CellBox:
    """A half-open box of global cell indices: x in [x0, x1), y in [y0, y1)."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def cells(self) -> int:
        return max(0, self.x1 - self.x0) * max(0, self.y1 - self.y0)

    def dilated(self, margin: int) -> CellBox:
        return CellBox(self.x0 - margin, self.y0 - margin, self.x1 + margin, self.y1 + margin)

    def union(self, other: CellBox) -> CellBox:
        return CellBox(
            min(self.x0, other.x0), min(self.y0, other.y0), max(self.x1, other.x1), max(self.y1, other.y1)
        )

    def contains(self, other: CellBox) -> bool:
        return self.x0 <= other.x0 and self.y0 <= other.y0 and other.x1 <= self.x1 and other.y1 <= self.y1


def box_slices(outer: CellBox, box: CellBox) -> tuple[slice, slice]:
    """Array (row, col) slices of ``box`` in arrays covering ``outer`` (global cell indices)."""
    return slice(box.y0 - outer.y0, box.y1 - outer.y0), slice(box.x0 - outer.x0, box.x1 - outer.x0)


@dataclass(frozen=True)
class Layer:
    """One per-cell array of the grid: its dtype and the value of a never-touched cell."""

    dtype: type
    fill: float | int | bool


class GrowingGrid:
    """Named, equally shaped layers over a window of the global cell lattice."""

    def __init__(self, resolution: float, layers: dict[str, Layer], max_cells: int, chunk: int = 64):
        if not np.isfinite(resolution) or resolution <= 0.0:
            raise ValueError(f"resolution must be > 0 metres, got {resolution!r}")
        if max_cells < 1 or chunk < 1:
            raise ValueError("max_cells and chunk must be positive")
        self.resolution = float(resolution)
        self.max_cells = int(max_cells)
        self.chunk = int(chunk)
        self._layer_specs = dict(layers)
        self.box = CellBox(0, 0, 0, 0)
        self.layers: dict[str, np.ndarray] = {
            name: np.full((0, 0), spec.fill, dtype=spec.dtype) for name, spec in layers.items()
        }

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (cells along y, cells along x)."""
        return (self.box.y1 - self.box.y0, self.box.x1 - self.box.x0)

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) in metres of the lower-left corner of array cell [0, 0]."""
        return (self.box.x0 * self.resolution, self.box.y0 * self.resolution)

    @property
    def nbytes(self) -> int:
        return sum(array.nbytes for array in self.layers.values())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.layers[name]

    def slices(self, box: CellBox) -> tuple[slice, slice]:
        """Array (row, col) slices of a box inside the grid."""
        return box_slices(self.box, box)

    def growth_for(self, box: CellBox, window: CellBox | None = None) -> CellBox | None:
        """The window the grid would grow to for ``box`` (None if it already fits), from its
        window or from ``window`` (one it is due to grow to).

        Raises MapCapacityError, allocating nothing, if no window within max_cells holds it.
        """
        window = self.box if window is None else window
        if window.cells and window.contains(box):
            return None
        needed = box if not window.cells else window.union(box)
        if needed.cells > self.max_cells:
            raise MapCapacityError(f"map would need {needed.cells} cells (max_cells is {self.max_cells})")
        generous = self._padded(needed, window)
        return generous if generous.cells <= self.max_cells else needed

    def ensure(self, box: CellBox) -> bool:
        """Grow so that ``box`` is inside the grid; True if the grid grew."""
        target = self.growth_for(box)
        if target is None:
            return False
        self.grow_to(target)
        return True

    def clear(self) -> None:
        """Set every layer of every cell back to its fill value (keeps the window)."""
        for name, spec in self._layer_specs.items():
            self.layers[name].fill(spec.fill)

    def _padded(self, needed: CellBox, old: CellBox) -> CellBox:
        """Needed box widened to chunk-aligned bounds, plus a quarter of the old window's
        size on each side that grows, so a robot driving away causes O(log) reallocations."""
        grow_x = max(self.chunk, (old.x1 - old.x0) // 4)
        grow_y = max(self.chunk, (old.y1 - old.y0) // 4)
        x0 = needed.x0 - (grow_x if old.cells and needed.x0 < old.x0 else 0)
        y0 = needed.y0 - (grow_y if old.cells and needed.y0 < old.y0 else 0)
        x1 = needed.x1 + (grow_x if old.cells and needed.x1 > old.x1 else 0)
        y1 = needed.y1 + (grow_y if old.cells and needed.y1 > old.y1 else 0)
        c = self.chunk
        return CellBox((x0 // c) * c, (y0 // c) * c, -((-x1) // c) * c, -((-y1) // c) * c)

    def grow_to(self, target: CellBox) -> None:
        """Move the layers into ``target`` (a window holding the grid's, from growth_for),
        one at a time, each in blocks of rows whose old pages are released as they are
        copied (layer_memory.move_rows): a growth holds the new layers and one block of an
        old one, not the old layers beside the new. Of a zero layer only the rows from its
        first to its last non-zero one are copied: the rest of the new array stays
        untouched memory (a layer never written, as the counts of change detection when it
        is off, costs nothing). A layer of another fill gets it a block of rows at a time,
        as they are copied. The old arrays, and views of them, are invalid after it."""
        rows, cols = box_slices(target, self.box)
        for name, spec in self._layer_specs.items():
            new = zeroed((target.y1 - target.y0, target.x1 - target.x0), spec.dtype)
            if not self.box.cells:
                if spec.fill != 0:
                    new.fill(spec.fill)
            else:
                old = self.layers[name]
                first, last = _written_rows(old, spec.fill)
                move_rows(old, new, first, last, rows.start, cols, spec.fill)
                if spec.fill != 0:  # the rows the copy did not write
                    new[: rows.start + first] = spec.fill
                    new[rows.start + last :] = spec.fill
            self.layers[name] = new
        self.box = target


def _written_rows(layer: np.ndarray, fill: float | int | bool) -> tuple[int, int]:
    """[first, last) of the rows of ``layer`` from its first to its last one holding a
    non-zero byte (a written cell); every row for a layer whose fill is not zero. Rows
    are read as bytes, a block at a time from each end, so a layer written all over is
    read only near its edges."""
    rows = layer.shape[0]
    if fill != 0:
        return 0, rows
    data = layer.reshape(rows, -1).view(np.uint8)
    block = max(1, WRITTEN_ROWS_BLOCK // max(1, data.shape[1]))
    first = next((start for start in range(0, rows, block) if data[start : start + block].any()), None)
    if first is None:
        return 0, 0
    first += int(np.argmax(data[first : first + block].any(axis=1)))
    last = next(stop for stop in range(rows, first, -block) if data[max(first, stop - block) : stop].any())
    tail = data[max(first, last - block) : last].any(axis=1)
    return first, last - int(np.argmax(tail[::-1]))
