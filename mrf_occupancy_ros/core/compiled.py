"""Compiled (numba) kernels of the per-scan hot path, bit-identical to the numpy reference.

- ``scan_cells``: the cells a scan's rays visit, each once, ascending in the scan box's
  row-major order, and which of them are hit end points (``walk_rays`` on parts of the
  rays and ``merged_cells`` give the same, for two threads). Rays are walked with exactly the
  arithmetic of raycast.traverse (the y crossings before the k-th x crossing are
  ceil((first_x + k) * dist_y / dist_x - first_y)), so the cells are the same, ties at
  lattice corners included; sensor_model.rasterize is the numpy reference.
- ``apply_cells``: L += D (with change detection and clamping, as cell_update.changed_sum),
  the contradiction counts, F += v_n (*) D and the trinary OccupancyGrid values (a known
  cell's zero log-odds stored as -0.0: known.py), touching only the scan's cells and their kernel
  neighbourhood. Every float operation is the one cell_update.apply_cells_numpy does, in
  the same order per cell (L in float32; v_n (*) D summed in float64, taps in C order,
  then added to F once in float32). With ``gated`` the filtered values show the gated
  map of filter_modes (max(F, t+) at kept cells, float32 comparisons) instead of F.
- ``edge_values``: the edge mode's published log-odds at listed cells (filter_edge), the
  per-cell float operations of filter_edge.edge_at.
- ``dilated_cells``: the scan's cells grown by the kernel radius, each once.
- ``beam_ends``: sensor_model.beam_ends after numpy's cos and sin (the same floats).
- ``walk_scans`` and ``apply_scans``: scan_cells and apply_cells (with the edge mode's
  values) of a batch of scans in one call each (scan_queue: offline, two worker threads).

A scan's cells are tracked in bitmaps over the scan box (one bit per cell), the filter's
target columns in one bitmap row per source row, so nothing is allocated per map cell.
The per-cell loops index with unsigned integers: numba then skips its check for negative
(wrap-around) indices, about a third of a tight loop's instructions. With the filter,
each source row is added to L in the same pass that feeds the filter, and the cache
lines its targets will write are prefetched as it enters (r rows ahead of the target
row; with no-return clearing most target runs are a few cells on lines no other run
touches). Without numba (``AVAILABLE``
False) the numpy reference path is used.
Compiled code is cached on disk (numba ``cache=True``); ``warm_up`` loads or compiles it.
Every kernel and helper lives in this one module on purpose: numba invalidates a cached
function when its own source file changes, not when a helper in another module does, so
a split would let an edited helper leave stale machine code behind.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.cpython.unsafe.numbers import trailing_zeros  # LLVM cttz: one instruction
    from numba.extending import intrinsic, overload
except ImportError:  # the numpy reference path is used instead
    numba = None

AVAILABLE = numba is not None
_ONE = np.uint64(1)


def _jit(function):
    return numba.njit(cache=True, nogil=True)(function) if AVAILABLE else function


def _jit_inline(function):
    """_jit, inlined into its callers (per-cell helpers of hot loops)."""
    return numba.njit(cache=True, nogil=True, inline="always")(function) if AVAILABLE else function


def _prefetch(array: np.ndarray, index: int) -> None:
    """Ask for the cache line of array[index], to be written soon: llvm.prefetch when
    compiled, nothing in plain Python. A hint: it never faults and changes no value."""


def _lowest_bit(word: np.uint64) -> int:
    """Index of the lowest set bit of a non-zero word (compiled: LLVM cttz, one instruction)."""
    word = int(word)
    return (word & -word).bit_length() - 1


if AVAILABLE:

    @intrinsic
    def _prefetch_line(typing_context, array, index):
        """llvm.prefetch of the address of array[index] (C-contiguous 1-D arrays only)."""

        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            byte_pointer = ir.IntType(8).as_pointer()
            int32 = ir.IntType(32)
            function_type = ir.FunctionType(ir.VoidType(), [byte_pointer, int32, int32, int32])
            function = cgutils.get_or_insert_function(builder.module, function_type, "llvm.prefetch.p0")
            address = builder.bitcast(builder.gep(data, [args[1]], inbounds=True), byte_pointer)
            builder.call(function, [address, int32(1), int32(3), int32(1)])  # write, keep, data cache
            return context.get_dummy_value()

        return types.void(array, index), codegen

    @overload(_prefetch)
    def _prefetch_compiled(array, index):
        return lambda array, index: _prefetch_line(array, index)

    @overload(_lowest_bit)
    def _lowest_bit_compiled(word):
        return lambda word: trailing_zeros(word)


@_jit
def _mark(bitmap: np.ndarray, index: int) -> bool:
    """Set bit ``index``; True if it was clear."""
    word, bit = np.uint64(index >> 6), _ONE << np.uint64(index & 63)  # unsigned: no wraparound check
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
            out[n] = (word_index << 6) + _lowest_bit(word)
            n += 1
            word &= word - _ONE  # clear the lowest set bit
    return out


@_jit
def _walk_ray(
    start_x: float, start_y: float, end_x: float, end_y: float, box_x0: int, box_y0: int, width: int,
    seen: np.ndarray,
) -> int:  # fmt: skip
    """Mark the cells of one ray (raycast.traverse's order and arithmetic); new cells marked.
    The flat index into the box moves with the cell (+-1 a column, +-width a row)."""
    cell_x, cell_y = math.floor(start_x), math.floor(start_y)
    delta_x, delta_y = math.floor(end_x) - cell_x, math.floor(end_y) - cell_y
    step_x = (delta_x > 0) - (delta_x < 0)
    step_y = (delta_y > 0) - (delta_y < 0)
    count_x, count_y = abs(delta_x), abs(delta_y)
    distance_x, distance_y = abs(end_x - start_x), abs(end_y - start_y)
    first_x = (cell_x + 1 - start_x) if step_x > 0 else (start_x - cell_x)
    first_y = (cell_y + 1 - start_y) if step_y > 0 else (start_y - cell_y)
    index = (cell_y - box_y0) * width + cell_x - box_x0
    row_step = step_y * width
    new = int(_mark(seen, index))
    steps_y = 0
    for k in range(count_x):
        along_y = (first_x + k) * distance_y / distance_x
        before = min(max(np.ceil(along_y - first_y), 0.0), float(count_y))
        while steps_y < before:
            index += row_step
            steps_y += 1
            new += _mark(seen, index)
        index += step_x
        new += _mark(seen, index)
    while steps_y < count_y:
        index += row_step
        steps_y += 1
        new += _mark(seen, index)
    return new


@_jit
def walk_rays(
    origin: np.ndarray, ends: np.ndarray, hit: np.ndarray, first: int, last: int, box_x0: int, box_y0: int,
    width: int, seen: np.ndarray, hits: np.ndarray,
) -> int:  # fmt: skip
    """Mark in ``seen`` the cells of rays ``first`` to ``last`` - 1 (and their hit end
    cells in ``hits``): bitmaps over the box, one bit a cell. Returns the cells newly
    marked. Two parts of a scan can be walked at once, into bitmaps of their own."""
    count = 0
    for b in range(first, last):
        count += _walk_ray(origin[0], origin[1], ends[b, 0], ends[b, 1], box_x0, box_y0, width, seen)
        if hit[b]:
            _mark(hits, (math.floor(ends[b, 1]) - box_y0) * width + math.floor(ends[b, 0]) - box_x0)
    return count


@_jit
def marked_cells(seen: np.ndarray, hits: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(index, occupied) of the ``count`` cells marked in ``seen``, ascending, and whether
    each is marked in ``hits``."""
    index = _set_bits(seen, count)
    occupied = np.empty(count, dtype=np.bool_)
    for i in range(count):
        occupied[i] = (hits[index[i] >> 6] >> np.uint64(index[i] & 63)) & _ONE
    return index, occupied


@_jit
def merged_cells(
    seen: np.ndarray, hits: np.ndarray, other_seen: np.ndarray, other_hits: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """marked_cells of the union of two parts' bitmaps (``seen`` and ``hits`` get it)."""
    count = 0
    for w in range(seen.size):
        seen[w] |= other_seen[w]
        hits[w] |= other_hits[w]
        word = seen[w]
        while word:
            count += 1
            word &= word - _ONE
    return marked_cells(seen, hits, count)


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
    count = walk_rays(origin, ends, hit, 0, ends.shape[0], box_x0, box_y0, width, seen, hits)
    return marked_cells(seen, hits, count)


@_jit
def _trinary(log_odds: np.float32, occupied_above: np.float32, free_below: np.float32) -> int:
    # -1, or 100 above occupied_above, or 0 below free_below (free_below <= occupied_above).
    return 101 * (log_odds > occupied_above) + (log_odds < free_below) - 1


@_jit_inline
def _as_known(value: np.float32) -> np.float32:
    """Log-odds as a known cell holds them: zero as -0.0 (known.as_known)."""
    return value if value != 0 else np.float32(-0.0)


@_jit_inline
def _near_hit(hits: np.ndarray, cell: int, width: int, height: int, radius: int) -> bool:
    """Whether one of ``hits`` (ascending box indices) lies within ``radius`` (Chebyshev,
    inside the box) of box cell ``cell`` (cell_update.near_hits)."""
    if hits.size == 0:
        return False
    row, col = cell // width, cell % width
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if 0 <= row + dy < height and 0 <= col + dx < width:
                target = (row + dy) * width + col + dx
                found = min(np.searchsorted(hits, target), hits.size - 1)
                if hits[found] == target:
                    return True
    return False


@_jit
def _in_front(
    index: np.ndarray, delta: np.ndarray, geometry: tuple, raw: np.ndarray, origin: np.ndarray,
    settled_free: np.float32, enabled: bool,
) -> np.ndarray:  # fmt: skip
    """Per cell of the scan, whether it is a hit in settled free space (L below
    ``settled_free``) with L > 0 in the cell behind it along the ray from ``origin``, read
    before the scan changes L (cell_update.in_front_of_structure, the same float operations)."""
    if not enabled:  # apply_cells reads it only when detecting changes
        return np.zeros(0, dtype=np.bool_)
    front = np.zeros(index.size, dtype=np.bool_)
    if origin.size == 0:
        return front
    box_x0, box_y0, width, _, grid_x0, grid_y0, grid_width = geometry
    grid_height = raw.size // grid_width
    for i in range(index.size):
        if delta[i] <= 0:
            continue
        row, col = index[i] // width, index[i] % width
        if not raw[(row + box_y0 - grid_y0) * grid_width + col + box_x0 - grid_x0] < settled_free:
            continue
        centre_x, centre_y = (col + box_x0) + 0.5, (row + box_y0) + 0.5
        dx, dy = centre_x - origin[0], centre_y - origin[1]
        norm = math.sqrt(dx * dx + dy * dy)
        if norm <= 0.0:
            continue
        behind_x = math.floor(centre_x + dx / norm) - grid_x0
        behind_y = math.floor(centre_y + dy / norm) - grid_y0
        if 0 <= behind_x < grid_width and 0 <= behind_y < grid_height:
            front[i] = raw[behind_y * grid_width + behind_x] > 0
    return front


@_jit
def apply_cells(
    index: np.ndarray, delta: np.ndarray, geometry: tuple, layers: tuple, kernel: np.ndarray,
    switches: tuple, bounds: tuple, origin: np.ndarray,
) -> int:  # fmt: skip
    """Add D (float32, cells ascending in the box) to L and, with ``filter_enabled``,
    v_n (*) D to F (see the module docstring); the number of cells that forgot their past.
    With ``trinary`` the raw values of the scan's cells are written, and the filtered ones
    within the kernel radius (of the gated map with ``gated``; with r = 0 the caller writes
    those again, as it does with scale output).

    The arguments as cell_update.UpdateRule and apply_cells pack them: ``geometry`` the
    scan box and the grid in cells (box_x0, box_y0, width, height, grid_x0, grid_y0,
    grid_width); ``layers`` flat (row-major) views of the grid's arrays, cell_update.flat_layers
    (L and F also as uint32 bits: a cell is known where they are not 0);
    ``switches`` (filter_enabled, clamp, trinary, gated, change_scans, near_hit_cells,
    raw_enabled: False leaves L and the raw values alone and filters D itself,
    which is what is applied to L without clamping or change detection);
    ``bounds`` the float32 log-odds (clamp_min, clamp_max, occupied_above, free_below,
    confident_above, seen_free_below, kept_floor, settled_free); ``origin`` the laser's position in
    global cells (float64, empty if not known).

    One sweep over the target rows y. Source row y + r enters: its cells are added to L and
    their D kept dense in a ring of the 2r + 1 source rows around y (rows beyond the box
    are zero, and adding their zero products changes no sum), with a bitmap per ring slot
    of the target columns within r of the row's cells. The target row's cells are the
    union of the slots' bitmaps, taken run by run."""
    box_x0, box_y0, width, height, grid_x0, grid_y0, grid_width = geometry
    raw, raw_bits, raw_values, filtered, _, filtered_values, contradictions = layers
    filter_enabled, clamp, trinary, gated, change_scans, near_hit_cells, raw_enabled = switches
    forgotten = 0
    hits = index[delta > 0] if change_scans > 0 else index[:0]  # ascending, as index
    (
        clamp_min,
        clamp_max,
        occupied_above,
        free_below,
        confident_above,
        seen_free_below,
        kept_floor,
        settled_free,
    ) = bounds
    in_front = _in_front(index, delta, geometry, raw, origin, settled_free, change_scans > 0)
    starts = np.searchsorted(index, np.arange(height + 1) * width)  # first cell of each box row
    size = kernel.shape[0]
    radius = size // 2
    stride = width + 4 * radius
    ring = np.zeros(size * stride, dtype=np.float64)  # D of row y, column x: [(y % size) * stride + x + 2r]
    columns = width + 2 * radius  # target columns + r
    spans = np.zeros((size, (columns >> 6) + 1), dtype=np.uint64)  # by slot; bits past columns stay 0
    runs = np.empty((columns // 2 + 2, 2), dtype=np.int64)  # [start, stop) of a target row's runs
    bases = np.empty(size, dtype=np.int64)
    for y in range(-radius, height + radius):
        entering = y + radius  # source row y + r joins the ring, row y - r - 1 leaves it
        slot = entering % size
        base = slot * stride + 2 * radius
        leaving = entering - size
        if filter_enabled and 0 <= leaving < height:
            for i in range(np.uint64(starts[leaving]), np.uint64(starts[leaving + 1])):
                ring[np.uint64(base + index[i] - leaving * width)] = 0.0
        if entering < height:
            to_grid = (entering + box_y0 - grid_y0) * grid_width + box_x0 - grid_x0 - entering * width
            run_low, run_high = -2, -2  # the current run of consecutive source columns
            for i in range(np.uint64(starts[entering]), np.uint64(starts[entering + 1])):
                cell = np.uint64(index[i] + to_grid)
                update = applied = delta[i]
                if raw_enabled:
                    old = raw[cell]
                    forget = False
                    count = 0
                    if change_scans > 0:  # cell_update.changed_sum
                        beside = False
                        if update < 0 and (old > 0 or contradictions[cell] > 0):
                            beside = _near_hit(hits, index[i], width, height, near_hit_cells)
                        if (old > 0 and update < 0 and not beside) or (
                            old < 0 and update > 0 and not in_front[i]
                        ):
                            count = contradictions[cell] + 1
                            forget = count >= change_scans
                        elif beside and old < settled_free:
                            count = contradictions[cell]
                        contradictions[cell] = 0 if forget else count
                        if forget:
                            forgotten += 1
                    new = np.float32(change_scans) * update if forget else old + update
                    if clamp:
                        new = min(max(new, clamp_min), clamp_max)
                    if clamp or forget:
                        applied = new - old
                    raw[cell] = _as_known(new)
                    if trinary:
                        raw_values[cell] = _trinary(new, occupied_above, free_below)
                if not filter_enabled:
                    continue
                x = index[i] - entering * width
                ring[np.uint64(base + x)] = applied
                if x != run_high + 1:
                    if run_low >= 0:
                        _mark_range(spans[slot], run_low, run_high + 2 * radius)
                    run_low = x
                    # Row y + r's targets are written r sweep steps on: have the lines on the way.
                    _prefetch(filtered, cell)
                    _prefetch(filtered_values, cell)
                run_high = x
            if run_low >= 0:
                _mark_range(spans[slot], run_low, run_high + 2 * radius)
        if not filter_enabled:
            continue
        for a in range(size):
            bases[a] = ((y + a - radius) % size) * stride
        shift = (y + box_y0 - grid_y0) * grid_width + box_x0 - grid_x0 - radius  # column + r -> grid
        for k in range(_target_runs(spans, (entering + 1) % size, runs)):  # the slot of row y - r
            start, stop = runs[k, 0], runs[k, 1]
            if size == 3:
                _filter_run_3x3(
                    ring, kernel, bases, start, stop, shift, filtered, filtered_values, occupied_above,
                    free_below,
                )  # fmt: skip
            else:
                _filter_run(
                    ring, kernel, bases, start, stop, shift, filtered, filtered_values, occupied_above,
                    free_below,
                )  # fmt: skip
            if trinary and gated:  # after the run's F: a gated value reads F and L
                _gate_run(
                    start + shift, stop + shift, raw, raw_bits, filtered, filtered_values, grid_width,
                    occupied_above, free_below, confident_above, seen_free_below, kept_floor,
                )  # fmt: skip
    return forgotten


@_jit
def _kept(
    raw: np.ndarray, raw_bits: np.ndarray, cell: int, grid_width: int,
    occupied_above: np.float32, confident_above: np.float32, seen_free_below: np.float32,
) -> bool:  # fmt: skip
    """Whether a cell the raw map calls occupied is kept by the gated mode (filter_modes):
    it or an 8-neighbour is confident, or a neighbour is raw-occupied and the cell continues
    a line: on one of the four lines through it (filter_modes.LINE_OFFSETS, written out for
    numba's cache) neither neighbour is seen free. ``raw_bits``: L's bits (0: unobserved)."""
    if raw[cell] > confident_above:
        return True
    supported = False
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            neighbour = np.uint64(cell + dy * grid_width + dx)
            if (dy or dx) and raw_bits[neighbour] != 0 and raw[neighbour] > occupied_above:
                if raw[neighbour] > confident_above:
                    return True
                supported = True
    if not supported:
        return False
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        step = dy * grid_width + dx
        ahead, behind = np.uint64(cell + step), np.uint64(cell - step)
        if (raw_bits[ahead] == 0 or raw[ahead] >= seen_free_below) and (
            raw_bits[behind] == 0 or raw[behind] >= seen_free_below
        ):
            return True
    return False


@_jit
def _target_runs(spans: np.ndarray, oldest: int, runs: np.ndarray) -> int:
    """The runs of set bits of the OR of the slots' bitmaps (rows of ``spans``), as
    [start, stop) in ``runs`` (k, 2), ascending; their count. Slot ``oldest`` is read for
    the last time and cleared. The last word's top bit must be clear (the bitmaps have a
    word to spare), so every run ends."""
    count = 0
    open_start = -1  # the start of a run that reached the previous word's last bit
    for word_index in range(spans.shape[1]):
        bits = spans[0, word_index]
        for slot in range(1, spans.shape[0]):
            bits |= spans[slot, word_index]
        spans[oldest, word_index] = 0
        position = word_index << 6
        if open_start >= 0:
            if bits == ~np.uint64(0):
                continue
            end = _lowest_bit(~bits)
            runs[count, 0], runs[count, 1] = open_start, position + end
            count += 1
            open_start = -1
            bits &= ~((_ONE << np.uint64(end)) - _ONE)
        while bits:
            low = _lowest_bit(bits)
            filled = bits | ((_ONE << np.uint64(low)) - _ONE)
            if filled == ~np.uint64(0):
                open_start = position + low
                break
            end = _lowest_bit(~filled)
            runs[count, 0], runs[count, 1] = position + low, position + end
            count += 1
            bits &= ~((_ONE << np.uint64(end)) - _ONE)
    return count


@_jit_inline
def _low_ones(count_less_one: np.uint64) -> np.uint64:
    """A word whose lowest ``count_less_one`` + 1 bits are set (1 to 64 bits)."""
    return (_ONE << count_less_one) - _ONE + (_ONE << count_less_one)


@_jit_inline
def _mark_range(bits: np.ndarray, low: int, high: int) -> None:
    """Set bits ``low`` to ``high``, both included."""
    low_word, high_word = low >> 6, high >> 6
    if low_word == high_word:  # the usual case: one word
        bits[np.uint64(low_word)] |= _low_ones(np.uint64(high - low)) << np.uint64(low & 63)
        return
    bits[np.uint64(low_word)] |= ~np.uint64(0) << np.uint64(low & 63)
    for word_index in range(low_word + 1, high_word):
        bits[np.uint64(word_index)] = ~np.uint64(0)
    bits[np.uint64(high_word)] |= _low_ones(np.uint64(high & 63))


@_jit_inline
def _store_target(
    cell: int, total: float, filtered: np.ndarray, filtered_values: np.ndarray, occupied_above: np.float32,
    free_below: np.float32,
) -> None:  # fmt: skip
    """F[cell] += float32(total), as a known cell holds it; its value the trinary one of F
    (which the gated mode and the scale output overwrite afterwards)."""
    value = filtered[cell] + np.float32(total)
    filtered[cell] = _as_known(value)
    filtered_values[cell] = _trinary(value, occupied_above, free_below)


@_jit
def _filter_run_3x3(
    ring: np.ndarray, kernel: np.ndarray, bases: np.ndarray, start: int, stop: int, shift: int,
    filtered: np.ndarray, filtered_values: np.ndarray, occupied_above: np.float32, free_below: np.float32,
) -> None:  # fmt: skip
    """_filter_run for a 3 x 3 kernel, unrolled (the same operations in the same order),
    the 3 x 3 window of D slid along the row in registers."""
    k00, k01, k02 = kernel[0, 0], kernel[0, 1], kernel[0, 2]
    k10, k11, k12 = kernel[1, 0], kernel[1, 1], kernel[1, 2]
    k20, k21, k22 = kernel[2, 0], kernel[2, 1], kernel[2, 2]
    u = np.uint64
    one, two = u(1), u(2)
    r0, r1, r2 = u(bases[0]), u(bases[1]), u(bases[2])
    first, offset = u(start), u(shift)
    a0, a1 = ring[r0 + first], ring[r0 + first + one]
    b0, b1 = ring[r1 + first], ring[r1 + first + one]
    c0, c1 = ring[r2 + first], ring[r2 + first + one]
    for t in range(first, u(stop)):
        a2, b2, c2 = ring[r0 + t + two], ring[r1 + t + two], ring[r2 + t + two]
        total = 0.0
        total += k00 * a0
        total += k01 * a1
        total += k02 * a2
        total += k10 * b0
        total += k11 * b1
        total += k12 * b2
        total += k20 * c0
        total += k21 * c1
        total += k22 * c2
        cell = t + offset
        _store_target(cell, total, filtered, filtered_values, occupied_above, free_below)
        a0, a1, b0, b1, c0, c1 = a1, a2, b1, b2, c1, c2


@_jit
def _filter_run(
    ring: np.ndarray, kernel: np.ndarray, bases: np.ndarray, start: int, stop: int, shift: int,
    filtered: np.ndarray, filtered_values: np.ndarray, occupied_above: np.float32, free_below: np.float32,
) -> None:  # fmt: skip
    """F at the targets ``start`` to ``stop`` - 1 (column + r) of one row: the sum over
    taps (a, b) in C order of kernel[a, b] * ring[bases[a] + t + b], by _store_target."""
    size = kernel.shape[0]
    for t in range(np.uint64(start), np.uint64(stop)):
        total = 0.0
        for a in range(size):
            offset = np.uint64(bases[a]) + t
            for b in range(size):
                total += kernel[a, b] * ring[offset + np.uint64(b)]
        cell = t + np.uint64(shift)
        _store_target(cell, total, filtered, filtered_values, occupied_above, free_below)


@_jit
def _gate_run(
    first: int, stop: int, raw: np.ndarray, raw_bits: np.ndarray, filtered: np.ndarray,
    filtered_values: np.ndarray, grid_width: int, occupied_above: np.float32, free_below: np.float32,
    confident_above: np.float32, seen_free_below: np.float32, kept_floor: np.float32,
) -> None:  # fmt: skip
    """The trinary values of the gated map (max(F, t+) at kept cells, else F) at grid cells
    ``first`` to ``stop`` - 1, the float32 comparisons of filter_modes.published_at."""
    for cell in range(np.uint64(first), np.uint64(stop)):
        value = filtered[cell]
        if (
            raw_bits[cell] != 0
            and raw[cell] > occupied_above
            and _kept(raw, raw_bits, cell, grid_width, occupied_above, confident_above, seen_free_below)
        ):
            value = max(value, kept_floor)
        filtered_values[cell] = _trinary(value, occupied_above, free_below)


@_jit_inline
def _near(cell: int, dy: int, dx: int, grid_width: int, last: int) -> np.uint64:
    """The flat index (dy, dx) from ``cell``, clipped into the layers as filter_edge.edge_at
    clips it (a clipped index lands on an unobserved border cell)."""
    return np.uint64(min(max(cell + dy * grid_width + dx, 0), last))


@_jit
def edge_values(
    cells: np.ndarray, raw: np.ndarray, filtered: np.ndarray, raw_bits: np.ndarray, grid_width: int,
    kernel: np.ndarray, bounds: tuple,
) -> np.ndarray:  # fmt: skip
    """G of the edge mode (filter_edge) at flat indices ``cells`` of the flat layers, with
    the float operations of filter_edge.edge_at in its order: max(F, t+) on the structure S,
    min(F, t-) beside S, else the kernel's float64 average (taps in C order) over the cell
    (if observed) and its observed neighbours the raw map does not call occupied, in float32.
    ``bounds``: filter_modes.GateThresholds as a tuple; ``raw_bits``: L's bits (0: unobserved).

    S is a raw-occupied cell the gate keeps (_kept), or an unobserved cell that F calls
    occupied or that lies between two raw-occupied cells on a row, column or diagonal. It is
    tested in this loop's body, not in a helper taking the layers: numba counts references
    to arrays passed to a helper, which here cost more than the test itself."""
    occupied_above, confident_above, seen_free_below, kept_floor, beside_ceiling = bounds
    last = raw.size - 1
    size = kernel.shape[0]
    radius = size // 2
    values = np.empty(cells.size, dtype=np.float32)
    for i in range(cells.size):
        cell = cells[i]
        in_structure = beside = False
        for k in range(10):  # k = 0: the cell itself, then its 8 neighbours
            if beside or (k > 0 and in_structure) or k == 5:
                continue
            dy, dx = (0, 0) if k == 0 else ((k - 1) // 3 - 1, (k - 1) % 3 - 1)
            at = _near(cell, dy, dx, grid_width, last)
            if raw_bits[at] != 0:
                found = raw[at] > occupied_above and _kept(
                    raw, raw_bits, int(at), grid_width, occupied_above, confident_above, seen_free_below
                )
            else:
                found = filtered[at] > occupied_above
                for ly, lx in ((0, 1), (1, 0), (1, 1), (1, -1)):
                    ahead = _near(int(at), ly, lx, grid_width, last)
                    behind = _near(int(at), -ly, -lx, grid_width, last)
                    found |= (raw_bits[ahead] != 0 and raw[ahead] > occupied_above) and (
                        raw_bits[behind] != 0 and raw[behind] > occupied_above
                    )
            if k == 0:
                in_structure = found
            else:
                beside = found
        value = filtered[np.uint64(cell)]
        if in_structure:
            values[i] = max(value, kept_floor)
        elif beside:
            values[i] = min(value, beside_ceiling)
        else:
            total = 0.0
            weight = 0.0
            for a in range(size):
                for b in range(size):
                    at = _near(cell, a - radius, b - radius, grid_width, last)
                    if raw_bits[at] != 0 and ((a == radius and b == radius) or raw[at] <= occupied_above):
                        total += kernel[a, b] * np.float64(raw[at])
                        weight += kernel[a, b]
            values[i] = np.float32(total / weight) if weight > 0.0 else np.float32(0.0)
    return values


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


@_jit
def beam_ends(
    ranges: np.ndarray, cos: np.ndarray, sin: np.ndarray, x: float, y: float, resolution: float,
    range_min: float, range_max: float, max_range: float, no_return_length: float, length_limit: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """sensor_model.beam_ends after its angles' cos and sin (numpy's, so both engines place
    the beams alike), with its float operations: (origin (2,), ends (n, 2) of the used beams
    in continuous cells, hit (n,), box (4,): x0, y0, x1, y1). ``no_return_length`` is the
    length a no-return beam clears (negative: it is not used)."""
    cut = min(max_range, range_max)
    count = 0
    for b in range(ranges.size):
        r = ranges[b]
        inside = r >= range_min and r <= range_max
        no_return = r == math.inf or (r > range_max and math.isfinite(r))
        count += inside or (no_return and no_return_length >= 0.0)
    origin = np.empty(2, dtype=np.float64)
    origin[0], origin[1] = x / resolution, y / resolution
    ends = np.empty((count, 2), dtype=np.float64)
    hit = np.empty(count, dtype=np.bool_)
    low_x = high_x = math.floor(origin[0])
    low_y = high_y = math.floor(origin[1])
    n = 0
    for b in range(ranges.size):
        r = ranges[b]
        inside = r >= range_min and r <= range_max
        no_return = r == math.inf or (r > range_max and math.isfinite(r))
        if inside:
            hit[n] = r <= max_range
            length = r if hit[n] else cut
        elif no_return and no_return_length >= 0.0:
            hit[n] = False
            length = no_return_length
        else:
            continue
        scale = min(length, length_limit) / resolution
        ends[n, 0], ends[n, 1] = origin[0] + scale * cos[b], origin[1] + scale * sin[b]
        low_x, high_x = min(low_x, math.floor(ends[n, 0])), max(high_x, math.floor(ends[n, 0]))
        low_y, high_y = min(low_y, math.floor(ends[n, 1])), max(high_y, math.floor(ends[n, 1]))
        n += 1
    box = np.array([low_x, low_y, high_x + 1, high_y + 1], dtype=np.int64)
    return origin, ends, hit, box


@_jit
def walk_scans(
    origins: np.ndarray, ends: np.ndarray, hit: np.ndarray, offsets: np.ndarray, boxes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scan_cells of scans 0, 1, ... in one call: scan s has the laser at ``origins[s]``,
    the beams ``offsets[s]`` to ``offsets[s + 1]`` - 1 of ``ends`` and ``hit`` (continuous
    global cells) and the box ``boxes[s]`` (x0, y0, x1, y1). Returns every scan's (index,
    occupied) one after another, and where each scan's cells start (n + 1,)."""
    bound = 0  # a ray visits |cells along x| + |cells along y| + 1 cells
    for s in range(boxes.shape[0]):
        for b in range(offsets[s], offsets[s + 1]):
            bound += abs(math.floor(ends[b, 0]) - math.floor(origins[s, 0])) + 1
            bound += abs(math.floor(ends[b, 1]) - math.floor(origins[s, 1]))
    index = np.empty(bound, dtype=np.int64)
    occupied = np.empty(bound, dtype=np.bool_)
    starts = np.zeros(boxes.shape[0] + 1, dtype=np.int64)
    for s in range(boxes.shape[0]):
        box_x0, box_y0 = boxes[s, 0], boxes[s, 1]
        first, last = offsets[s], offsets[s + 1]
        cells, hits = scan_cells(
            origins[s], ends[first:last], hit[first:last], box_x0, box_y0, boxes[s, 2] - box_x0,
            boxes[s, 3] - box_y0,
        )  # fmt: skip
        starts[s + 1] = starts[s] + cells.size
        index[starts[s] : starts[s + 1]] = cells
        occupied[starts[s] : starts[s + 1]] = hits
    return index[: starts[-1]], occupied[: starts[-1]], starts


@_jit
def apply_scans(
    index: np.ndarray, occupied: np.ndarray, starts: np.ndarray, boxes: np.ndarray, origins: np.ndarray,
    grid: tuple, layers: tuple, kernel: np.ndarray, switches: tuple, bounds: tuple, deltas: tuple,
    edge_radius: int, edge_bounds: tuple,
) -> np.ndarray:  # fmt: skip
    """apply_cells of the scans walk_scans walked (``index``, ``occupied``, ``starts``), in
    turn. ``grid`` is (grid_x0, grid_y0, grid_width), ``deltas`` (l_occ, l_free) in float32,
    the rest as apply_cells takes them (trinary values only). With ``edge_radius`` > 0 the
    edge mode's filtered values are refreshed within it of the batch's cells afterwards
    (``edge_bounds``: filter_modes.GateThresholds): cell_update.apply_cells refreshes them
    after each scan, but a value depends only on the layers within edge_radius, so a cell's
    last refresh there, after the last scan near it, reads the layers as the batch leaves
    them: once per cell over the union gives the same bits. Returns (observed cells, cells
    that forgot their past) per scan, (n, 2)."""
    grid_x0, grid_y0, grid_width = grid
    l_occ, l_free = deltas
    raw, raw_bits, _, filtered, filtered_bits, filtered_values, _ = layers
    occupied_above, free_below = bounds[2], bounds[3]
    done = np.zeros((boxes.shape[0], 2), dtype=np.int64)
    for s in range(boxes.shape[0]):
        box_x0, box_y0 = boxes[s, 0], boxes[s, 1]
        width, height = boxes[s, 2] - box_x0, boxes[s, 3] - box_y0
        cells = index[starts[s] : starts[s + 1]]
        delta = np.empty(cells.size, dtype=np.float32)
        for i in range(cells.size):
            delta[i] = l_occ if occupied[starts[s] + i] else l_free
        geometry = (box_x0, box_y0, width, height, grid_x0, grid_y0, grid_width)
        done[s, 0] = cells.size
        done[s, 1] = apply_cells(cells, delta, geometry, layers, kernel, switches, bounds, origins[s])
    if edge_radius == 0 or boxes.shape[0] == 0:
        return done
    union_x0, union_y0 = boxes[:, 0].min(), boxes[:, 1].min()
    width, height = boxes[:, 2].max() - union_x0, boxes[:, 3].max() - union_y0
    seen = np.zeros((width * height + 63) >> 6, dtype=np.uint64)
    count = 0
    for s in range(boxes.shape[0]):  # every scan's cells, flat in the batch's box
        scan_width = boxes[s, 2] - boxes[s, 0]
        shift_x, shift_y = boxes[s, 0] - union_x0, boxes[s, 1] - union_y0
        for i in range(starts[s], starts[s + 1]):
            count += _mark(seen, (index[i] // scan_width + shift_y) * width + index[i] % scan_width + shift_x)
    targets = dilated_cells(_set_bits(seen, count), width, height, edge_radius)
    wide = width + 2 * edge_radius
    shift_x, shift_y = union_x0 - edge_radius - grid_x0, union_y0 - edge_radius - grid_y0
    for i in range(targets.size):
        targets[i] = (targets[i] // wide + shift_y) * grid_width + targets[i] % wide + shift_x
    values = edge_values(targets, raw, filtered, raw_bits, grid_width, kernel, edge_bounds)
    for i in range(targets.size):
        cell = np.uint64(targets[i])
        known = filtered_bits[cell] != 0
        filtered_values[cell] = _trinary(values[i], occupied_above, free_below) if known else -1
    return done


def warm_up() -> None:
    """Load (or compile, the first time) every kernel for the mapper's array types."""
    if not AVAILABLE:
        return
    index, occupied = scan_cells(np.array([0.5, 0.5]), np.array([[2.5, 1.5]]), np.array([True]), 0, 0, 3, 2)
    layer32 = np.zeros(20, dtype=np.float32)
    bits = layer32.view(np.uint32)
    values = np.full(20, -1, dtype=np.int8)
    delta = np.where(occupied, np.float32(1.0), np.float32(-1.0)).astype(np.float32)
    one = np.float32(1.0)
    kernel = np.full((3, 3), 0.1)
    counts = np.zeros(20, dtype=np.uint8)
    filtered = layer32.copy()
    layers = (layer32, bits, values, filtered, filtered.view(np.uint32), values.copy(), counts)
    bounds = (-one, one, one, -one, one, -one, one, -one)
    apply_cells(
        index, delta, (0, 0, 3, 2, -1, -1, 5), layers, kernel, (True, False, True, True, 1, 1, True), bounds,
        np.array([0.5, 0.5]),
    )  # fmt: skip
    dilated = dilated_cells(index, 3, 2, 1)
    edge_values(dilated, layer32, layer32, bits, 5, kernel, (one, one, -one, one, one))
    ranges = np.array([1.0, math.inf])
    origin, ends, hit, box = beam_ends(
        ranges, np.ones(2), np.zeros(2), 0.5, 0.5, 1.0, 0.0, 5.0, 5.0, 1.0, 1e9
    )
    origins, boxes = origin.reshape(1, 2), box.reshape(1, 4)
    walked = walk_scans(origins, ends, hit, np.array([0, ends.shape[0]]), boxes)
    apply_scans(
        *walked, boxes, origins, (-1, -1, 5), layers, kernel, (True, False, True, False, 0, 1, True), bounds,
        (one, -one), 1, (one, one, -one, one, one),
    )  # fmt: skip
    bitmaps = [np.zeros(1, dtype=np.uint64) for _ in range(4)]
    walk_rays(np.array([0.5, 0.5]), np.array([[2.5, 1.5]]), np.array([True]), 0, 1, 0, 0, 3, *bitmaps[:2])
    merged_cells(*bitmaps)
