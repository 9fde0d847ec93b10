"""Compiled (numba) kernels of the per-scan hot path, bit-identical to the numpy reference.

- ``scan_cells``: the cells a scan's rays visit, each once, ascending in the scan box's
  row-major order, and which of them are hit end points. Rays are walked with exactly the
  arithmetic of raycast.traverse (the y crossings before the k-th x crossing are
  ceil((first_x + k) * dist_y / dist_x - first_y)), so the cells are the same, ties at
  lattice corners included; sensor_model.rasterize is the numpy reference.
- ``apply_cells``: L += D (clamped or not), observed, F += v_n (*) D, filtered known and
  the trinary OccupancyGrid values, touching only the scan's cells and their kernel
  neighbourhood. Every float operation is the one cell_update.apply_cells_numpy does, in
  the same order per cell (L in float32; v_n (*) D summed in float64, taps in C order,
  then added to F once in float32). With ``gated`` the filtered values show the gated
  map of filter_modes (max(F, t+) at kept cells, float32 comparisons) instead of F.
- ``dilated_cells``: the scan's cells grown by the kernel radius, each once.

Cells are tracked in bitmaps over the scan box (one bit per cell), so nothing is allocated
per map cell. Without numba (``AVAILABLE`` False) the numpy reference path is used.
Compiled code is cached on disk (numba ``cache=True``); ``warm_up`` loads or compiles it.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # the numpy reference path is used instead
    numba = None

AVAILABLE = numba is not None
_ONE = np.uint64(1)
_DE_BRUIJN = np.uint64(0x03F79D71B4CB0A89)
_DE_BRUIJN_SHIFT = np.uint64(58)
_DE_BRUIJN_BITS = np.array(
    [0, 1, 48, 2, 57, 49, 28, 3, 61, 58, 50, 42, 38, 29, 17, 4, 62, 55, 59, 36, 53, 51, 43, 22, 45, 39, 33,
     30, 24, 18, 12, 5, 63, 47, 56, 27, 60, 41, 37, 16, 54, 35, 52, 21, 44, 32, 23, 11, 46, 26, 40, 15, 34,
     20, 31, 10, 25, 14, 19, 9, 13, 8, 7, 6],
    dtype=np.int64,
)  # fmt: skip
"""Index of the set bit of a power of two p: _DE_BRUIJN_BITS[(p * _DE_BRUIJN) >> 58]."""


def _jit(function):
    return numba.njit(cache=True, nogil=True)(function) if AVAILABLE else function


@_jit
def _mark(bitmap: np.ndarray, index: int) -> bool:
    """Set bit ``index``; True if it was clear."""
    word, bit = index >> 6, _ONE << np.uint64(index & 63)
    if bitmap[word] & bit:
        return False
    bitmap[word] |= bit
    return True


@_jit
def _set_bits(bitmap: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` set bits of ``bitmap``, ascending."""
    out = np.empty(count, dtype=np.int64)
    n = 0
    for word_index in range(bitmap.size):
        word = bitmap[word_index]
        while word:
            lowest = word & (~word + _ONE)
            out[n] = (word_index << 6) + _DE_BRUIJN_BITS[(lowest * _DE_BRUIJN) >> _DE_BRUIJN_SHIFT]
            n += 1
            word ^= lowest
    return out


@_jit
def _walk_ray(
    start_x: float, start_y: float, end_x: float, end_y: float, box_x0: int, box_y0: int, width: int,
    seen: np.ndarray,
) -> int:  # fmt: skip
    """Mark the cells of one ray (raycast.traverse's order and arithmetic); new cells marked."""
    cell_x, cell_y = math.floor(start_x), math.floor(start_y)
    delta_x, delta_y = math.floor(end_x) - cell_x, math.floor(end_y) - cell_y
    step_x = (delta_x > 0) - (delta_x < 0)
    step_y = (delta_y > 0) - (delta_y < 0)
    count_x, count_y = abs(delta_x), abs(delta_y)
    distance_x, distance_y = abs(end_x - start_x), abs(end_y - start_y)
    first_x = (cell_x + 1 - start_x) if step_x > 0 else (start_x - cell_x)
    first_y = (cell_y + 1 - start_y) if step_y > 0 else (start_y - cell_y)
    new = int(_mark(seen, (cell_y - box_y0) * width + cell_x - box_x0))
    steps_y = 0
    for k in range(count_x):
        along_y = (first_x + k) * distance_y / distance_x
        before = min(max(np.ceil(along_y - first_y), 0.0), float(count_y))
        while steps_y < before:
            cell_y += step_y
            steps_y += 1
            new += _mark(seen, (cell_y - box_y0) * width + cell_x - box_x0)
        cell_x += step_x
        new += _mark(seen, (cell_y - box_y0) * width + cell_x - box_x0)
    while steps_y < count_y:
        cell_y += step_y
        steps_y += 1
        new += _mark(seen, (cell_y - box_y0) * width + cell_x - box_x0)
    return new


@_jit
def scan_cells(
    origin: np.ndarray, ends: np.ndarray, hit: np.ndarray, box_x0: int, box_y0: int, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """(index, occupied): the cells the rays from ``origin`` (2,) to ``ends`` (n, 2) visit
    (continuous global cell coordinates), as ascending flat indices into the box
    (row * width + col), and whether each is the end cell of a ray with ``hit``."""
    words = (width * height + 63) >> 6
    seen = np.zeros(words, dtype=np.uint64)
    hits = np.zeros(words, dtype=np.uint64)
    count = 0
    for b in range(ends.shape[0]):
        count += _walk_ray(origin[0], origin[1], ends[b, 0], ends[b, 1], box_x0, box_y0, width, seen)
        if hit[b]:
            _mark(hits, (math.floor(ends[b, 1]) - box_y0) * width + math.floor(ends[b, 0]) - box_x0)
    index = _set_bits(seen, count)
    occupied = np.empty(count, dtype=np.bool_)
    for i in range(count):
        occupied[i] = (hits[index[i] >> 6] >> np.uint64(index[i] & 63)) & _ONE
    return index, occupied


@_jit
def _trinary(log_odds: np.float32, occupied_above: np.float32, free_below: np.float32) -> int:
    # -1, or 100 above occupied_above, or 0 below free_below (free_below <= occupied_above).
    return 101 * (log_odds > occupied_above) + (log_odds < free_below) - 1


@_jit
def apply_cells(
    index: np.ndarray, delta: np.ndarray, box_x0: int, box_y0: int, width: int, height: int,
    grid_x0: int, grid_y0: int, grid_width: int,
    raw: np.ndarray, observed: np.ndarray, raw_values: np.ndarray,
    filtered: np.ndarray, filtered_known: np.ndarray, filtered_values: np.ndarray,
    kernel: np.ndarray, filter_enabled: bool, clamp: bool, clamp_min: np.float32, clamp_max: np.float32,
    trinary: bool, occupied_above: np.float32, free_below: np.float32,
    gated: bool, confident_above: np.float32, kept_floor: np.float32,
) -> None:  # fmt: skip
    """Add D (float32, cells ascending in the box) to L and, with ``filter_enabled``,
    v_n (*) D to F (see the module docstring); with ``trinary`` also write the value layers
    (the filtered ones of the gated map with ``gated``, within the kernel radius).
    Layers are flat (row-major) views of the grid's arrays, ``grid_width`` cells a row."""
    starts = np.searchsorted(index, np.arange(height + 1) * width)  # first cell of each box row
    applied = np.empty(index.size, dtype=np.float32)
    for y in range(height):
        shift = (y + box_y0 - grid_y0) * grid_width + box_x0 - grid_x0 - y * width  # box -> grid
        for i in range(starts[y], starts[y + 1]):
            cell = index[i] + shift
            old = raw[cell]
            if clamp:
                new = min(max(old + delta[i], clamp_min), clamp_max)
                applied[i] = new - old
            else:
                new = old + delta[i]
                applied[i] = delta[i]
            raw[cell] = new
            observed[cell] = True
            if trinary:
                raw_values[cell] = _trinary(new, occupied_above, free_below)
    if filter_enabled:
        _filter_cells(
            index, applied, starts, box_x0, box_y0, width, height, grid_x0, grid_y0, grid_width,
            filtered, filtered_known, filtered_values, kernel, trinary, occupied_above, free_below,
            raw, observed, gated, confident_above, kept_floor,
        )  # fmt: skip


@_jit
def _gated(
    raw: np.ndarray, observed: np.ndarray, filtered: np.ndarray, cell: int, grid_width: int,
    occupied_above: np.float32, confident_above: np.float32, kept_floor: np.float32,
) -> np.float32:  # fmt: skip
    """filter_modes.published_at of one cell, mode gated: max(F, t+) if the cell is kept."""
    value, centre = filtered[cell], raw[cell]
    if not (observed[cell] and centre > occupied_above):
        return value
    kept = centre > confident_above
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            neighbour = cell + dy * grid_width + dx
            if neighbour != cell and observed[neighbour] and raw[neighbour] > occupied_above:
                kept = True
    return max(value, kept_floor) if kept else value


@_jit
def _row_runs(index: np.ndarray, starts: np.ndarray, width: int, height: int, radius: int) -> tuple:
    """Per box row y, the runs [low[k], high[k]] (k from run_starts[y] to run_starts[y + 1])
    of target columns + r within ``radius`` columns of a cell of the row."""
    low = np.empty(index.size, dtype=np.int64)
    high = np.empty(index.size, dtype=np.int64)
    run_starts = np.empty(height + 1, dtype=np.int64)
    count = 0
    for y in range(height):
        run_starts[y] = count
        for i in range(starts[y], starts[y + 1]):
            x = index[i] - y * width
            if count > run_starts[y] and x <= high[count - 1] + 1:
                high[count - 1] = x + 2 * radius
            else:
                low[count], high[count] = x, x + 2 * radius
                count += 1
    run_starts[height] = count
    return low, high, run_starts


@_jit
def _correlate_run(
    sums: np.ndarray, ring: np.ndarray, kernel: np.ndarray, bases: np.ndarray, start: int, stop: int
) -> None:
    """sums[t] = sum over taps (a, b) in C order of kernel[a, b] * ring[bases[a] + t + b]."""
    size = kernel.shape[0]
    for target in range(start, stop):
        total = 0.0
        for a in range(size):
            offset = bases[a] + target
            for b in range(size):
                total += kernel[a, b] * ring[offset + b]
        sums[target] = total


@_jit
def _correlate_run_3x3(
    sums: np.ndarray, ring: np.ndarray, kernel: np.ndarray, bases: np.ndarray, start: int, stop: int
) -> None:
    """_correlate_run for a 3 x 3 kernel, unrolled (the same operations in the same order)."""
    k00, k01, k02 = kernel[0, 0], kernel[0, 1], kernel[0, 2]
    k10, k11, k12 = kernel[1, 0], kernel[1, 1], kernel[1, 2]
    k20, k21, k22 = kernel[2, 0], kernel[2, 1], kernel[2, 2]
    r0, r1, r2 = bases[0], bases[1], bases[2]
    for t in range(start, stop):
        total = 0.0
        total += k00 * ring[r0 + t]
        total += k01 * ring[r0 + t + 1]
        total += k02 * ring[r0 + t + 2]
        total += k10 * ring[r1 + t]
        total += k11 * ring[r1 + t + 1]
        total += k12 * ring[r1 + t + 2]
        total += k20 * ring[r2 + t]
        total += k21 * ring[r2 + t + 1]
        total += k22 * ring[r2 + t + 2]
        sums[t] = total


@_jit
def _filter_cells(
    index: np.ndarray, applied: np.ndarray, starts: np.ndarray, box_x0: int, box_y0: int, width: int,
    height: int, grid_x0: int, grid_y0: int, grid_width: int,
    filtered: np.ndarray, filtered_known: np.ndarray, filtered_values: np.ndarray,
    kernel: np.ndarray, trinary: bool, occupied_above: np.float32, free_below: np.float32,
    raw: np.ndarray, observed: np.ndarray, gated: bool, confident_above: np.float32, kept_floor: np.float32,
) -> None:  # fmt: skip
    """F += v_n (*) D over the cells within the kernel radius of a scan cell, row by row.

    The 2r + 1 source rows of D around a target row are kept dense in a ring of row
    buffers (rows beyond the box are zero, and adding their zero products changes no sum);
    the target cells of the row are the union of the source rows' runs."""
    size = kernel.shape[0]
    radius = size // 2
    stride = width + 4 * radius
    ring = np.zeros(size * stride, dtype=np.float64)  # D of row y, column x: [(y % size) * stride + x + 2r]
    sums = np.empty(width + 2 * radius, dtype=np.float64)  # of one target row, by column + r
    low, high, run_starts = _row_runs(index, starts, width, height, radius)
    merged_low = np.empty(low.size, dtype=np.int64)
    merged_high = np.empty(low.size, dtype=np.int64)
    heads = np.empty(size, dtype=np.int64)
    bases = np.empty(size, dtype=np.int64)
    for y in range(-radius, height + radius):
        entering = y + radius  # source row y + r joins the ring, row y - r - 1 leaves it
        base = (entering % size) * stride + 2 * radius
        leaving = entering - size
        if 0 <= leaving < height:
            for i in range(starts[leaving], starts[leaving + 1]):
                ring[base + index[i] - leaving * width] = 0.0
        if entering < height:
            for i in range(starts[entering], starts[entering + 1]):
                ring[base + index[i] - entering * width] = applied[i]
        first, last = max(0, y - radius), min(height - 1, y + radius)
        for k in range(last - first + 1):
            heads[k] = run_starts[first + k]
        merged = 0
        while True:  # merge the source rows' runs, ascending
            best, best_low = -1, 1 << 62
            for k in range(last - first + 1):
                if heads[k] < run_starts[first + k + 1] and low[heads[k]] < best_low:
                    best, best_low = k, low[heads[k]]
            if best < 0:
                break
            run_high = high[heads[best]]
            heads[best] += 1
            if merged > 0 and best_low <= merged_high[merged - 1] + 1:
                merged_high[merged - 1] = max(merged_high[merged - 1], run_high)
            else:
                merged_low[merged], merged_high[merged] = best_low, run_high
                merged += 1
        for a in range(size):
            bases[a] = ((y + a - radius) % size) * stride
        shift = (y + box_y0 - grid_y0) * grid_width + box_x0 - grid_x0 - radius  # column + r -> grid
        for m in range(merged):
            start, stop = merged_low[m], merged_high[m] + 1
            if size == 3:
                _correlate_run_3x3(sums, ring, kernel, bases, start, stop)
            else:
                _correlate_run(sums, ring, kernel, bases, start, stop)
            for t in range(start, stop):
                filtered[t + shift] += np.float32(sums[t])
            for t in range(start, stop):
                filtered_known[t + shift] = True
            if trinary and gated:
                for t in range(start, stop):
                    cell = t + shift
                    value = _gated(
                        raw, observed, filtered, cell, grid_width, occupied_above, confident_above, kept_floor
                    )
                    filtered_values[cell] = _trinary(value, occupied_above, free_below)
            elif trinary:
                for t in range(start, stop):
                    filtered_values[t + shift] = _trinary(filtered[t + shift], occupied_above, free_below)


@_jit
def dilated_cells(index: np.ndarray, width: int, height: int, radius: int) -> np.ndarray:
    """Ascending flat indices, in the box grown by ``radius`` on every side, of the cells
    within ``radius`` (Chebyshev) of a cell of ``index`` (flat indices into the box)."""
    wide = width + 2 * radius
    words = (wide * (height + 2 * radius) + 63) >> 6
    seen = np.zeros(words, dtype=np.uint64)
    count = 0
    for i in range(index.size):
        row, col = index[i] // width, index[i] % width
        for a in range(2 * radius + 1):
            for b in range(2 * radius + 1):
                count += _mark(seen, (row + a) * wide + col + b)
    return _set_bits(seen, count)


def warm_up() -> None:
    """Load (or compile, the first time) every kernel for the mapper's array types."""
    if not AVAILABLE:
        return
    index, occupied = scan_cells(np.array([0.5, 0.5]), np.array([[2.5, 1.5]]), np.array([True]), 0, 0, 3, 2)
    layer32 = np.zeros(20, dtype=np.float32)
    flags = np.zeros(20, dtype=np.bool_)
    values = np.full(20, -1, dtype=np.int8)
    delta = np.where(occupied, np.float32(1.0), np.float32(-1.0)).astype(np.float32)
    one = np.float32(1.0)
    kernel = np.full((3, 3), 0.1)
    apply_cells(
        index, delta, 0, 0, 3, 2, -1, -1, 5,
        layer32, flags, values, layer32.copy(), flags.copy(), values.copy(),
        kernel, True, False, -one, one, True, one, -one, True, one, one,
    )  # fmt: skip
    dilated_cells(index, 3, 2, 1)
