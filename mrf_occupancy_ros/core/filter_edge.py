"""The ``edge`` filter mode: the paper's MRF with its cliques cut where a structure meets
free space, the line process fixed by the gate of filter_modes.

The prior of eq. 9 couples every cell to its neighbours, so the paper's filter blurs a wall
into the free space beside it (which a planner's beams then find blocked) and free space
into the wall. Here the structure alone says what is occupied, the paper's filter gives the
probabilities at the structure and beside it, and free space away from structures is
smoothed with free space only. With t+ and K as in filter_modes and t- the greatest float32
below t_occ:

- structure cells S: K (raw obstacles the gate keeps) and the unobserved cells (no beam
  has reached them) that the paper's filter calls occupied (F > t_occ: the back of a wall)
  or that lie between two raw-occupied cells on a row, column or diagonal: G = max(F, t+),
  as in the gated mode;
- cells beside S (an 8-neighbour in S): G = min(F, t-), the paper's estimate, never
  occupied (a noise hit the gate drops, or free space in front of a wall);
- every other cell i: the kernel's normalised average over its free side,

      G_i = sum_j v_j w_j L_j / sum_j v_j w_j,   w_j = 1 for j = i if i is observed, and
      for a neighbour j (within r) that is observed and not raw-occupied; 0 otherwise,

  and G_i = 0 (p = 0.5) where no cell has weight: an unobserved cell has no data term
  (eq. 11 sums over observed cells; the paper's filter takes it for one seen at p = 0.5).

S at a cell depends on L and observed within 1 of it and on F there, so G_i depends on L
and observed within max(r, 2) of i and on F within 1: after a scan, cells within
max(r + 1, 2) of its cells can change (filter_modes.value_radius), and the per-scan refresh
gives the batch map of the final layers. ``edge_log_odds`` is the batch reference,
``edge_at`` the per-cell numpy path: the same float64 sums, taps in C order, then float32,
so both give the same bits.
"""

from __future__ import annotations

import numpy as np

from .filter_modes import LINE_OFFSETS, NEIGHBOUR_OFFSETS, GateThresholds, kept_at, kept_mask
from .kernel import mrf_kernel


def edge_log_odds(
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    gate: GateThresholds,
    kernel: np.ndarray | None = None,
    line_test: bool = True,
) -> np.ndarray:
    """G of the edge mode over whole (rows, cols) layers (beyond them: unobserved)."""
    kernel = mrf_kernel() if kernel is None else kernel
    occupied = observed & (raw > gate.occupied_above)
    radius = kernel.shape[0] // 2
    pad = max(radius, 1)
    rows, cols = raw.shape

    def padded(layer: np.ndarray) -> np.ndarray:
        return np.pad(layer, pad)

    def at(layer: np.ndarray, dy: int, dx: int) -> np.ndarray:
        return layer[pad + dy : pad + dy + rows, pad + dx : pad + dx + cols]

    padded_occupied = padded(occupied)
    between = np.zeros_like(occupied)
    for dy, dx in LINE_OFFSETS:
        between |= at(padded_occupied, dy, dx) & at(padded_occupied, -dy, -dx)
    unreached = ~observed & ((filtered > gate.occupied_above) | between)
    structure = kept_mask(raw, observed, gate, line_test) | unreached
    padded_structure = padded(structure)
    beside = np.zeros_like(structure)
    for dy, dx in NEIGHBOUR_OFFSETS:
        beside |= at(padded_structure, dy, dx)
    padded_raw, padded_observed = padded(raw).astype(np.float64), padded(observed)
    total = np.zeros(raw.shape)
    weight = np.zeros(raw.shape)
    for a in range(kernel.shape[0]):
        for b in range(kernel.shape[1]):
            dy, dx = a - radius, b - radius
            free_side = at(padded_observed, dy, dx) & ~at(padded_occupied, dy, dx)
            counted = free_side if dy or dx else observed  # a cell's own L: its data term
            total += kernel[a, b] * counted * at(padded_raw, dy, dx)
            weight += kernel[a, b] * counted
    return _combine(structure, beside, filtered, _ratio(total, weight), gate)


def edge_at(
    cells: np.ndarray,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    width: int,
    gate: GateThresholds,
    kernel: np.ndarray | None = None,
) -> np.ndarray:
    """G of the edge mode at flat indices ``cells`` of flat (row-major) layers.

    The mapper keeps every observed cell at least value_radius (max(r + 1, 2)) inside the
    grid, and L and F are 0 more than r from an observed cell, so every cell within
    max(r, 2) of the grid's border is unobserved with L = F = 0: a target's neighbour index
    that leaves the grid (wrapping to another row, or clipped to the array) lands on such a
    cell, which reads as the batch rule reads a cell beyond the grid.
    """
    kernel = mrf_kernel() if kernel is None else kernel
    radius = kernel.shape[0] // 2
    last = raw.size - 1

    def layers_at(targets: np.ndarray, reach: int) -> tuple[dict, dict, dict]:
        """(flat index, observed, raw-occupied) at every offset within ``reach`` of each target
        (indices leaving the array are clipped into it: see above)."""
        offsets = [(dy, dx) for dy in range(-reach, reach + 1) for dx in range(-reach, reach + 1)]
        index = {(dy, dx): np.clip(targets + (dy * width + dx), 0, last) for dy, dx in offsets}
        seen = {offset: observed[at] for offset, at in index.items()}
        occupied = {offset: seen[offset] & (raw[at] > gate.occupied_above) for offset, at in index.items()}
        return index, seen, occupied

    index, seen, occupied = layers_at(cells, max(radius, 1))
    # Only a target that is unobserved, raw-occupied, or touches such a cell can be in S or
    # beside it; S is worked out (2 cells out) for those alone.
    near = occupied[0, 0] | ~seen[0, 0]
    for offset in NEIGHBOUR_OFFSETS:
        near |= occupied[offset] | ~seen[offset]
    chosen = np.flatnonzero(near)
    wide_index, wide_seen, wide_occupied = layers_at(cells[chosen], 2)
    inner = [(0, 0), *NEIGHBOUR_OFFSETS]
    # K once for each raw-occupied cell that is, or touches, a chosen target.
    candidates = np.unique(np.concatenate([wide_index[o][wide_occupied[o]] for o in inner]))
    kept = np.zeros(raw.size, dtype=bool)  # K at ``candidates`` only
    kept[candidates] = kept_at(candidates, raw, observed, width, gate)

    def structure_at(dy: int, dx: int) -> np.ndarray:
        """Whether each chosen target's neighbour at (dy, dx) (0, 0: the target) is in S."""
        between = np.zeros(chosen.size, dtype=bool)
        for ly, lx in LINE_OFFSETS:
            between |= wide_occupied[dy + ly, dx + lx] & wide_occupied[dy - ly, dx - lx]
        at = wide_index[dy, dx]
        unreached = (filtered[at] > gate.occupied_above) | between
        return (wide_occupied[dy, dx] & kept[at]) | (~wide_seen[dy, dx] & unreached)

    structure = np.zeros(cells.size, dtype=bool)
    beside = np.zeros(cells.size, dtype=bool)
    structure[chosen] = structure_at(0, 0)
    beside_chosen = np.zeros(chosen.size, dtype=bool)
    for dy, dx in NEIGHBOUR_OFFSETS:
        beside_chosen |= structure_at(dy, dx)
    beside[chosen] = beside_chosen
    total = np.zeros(cells.size)
    weight = np.zeros(cells.size)
    for a in range(kernel.shape[0]):
        for b in range(kernel.shape[1]):
            offset = (a - radius, b - radius)
            counted = seen[offset] & ~occupied[offset] if any(offset) else seen[offset]
            total += kernel[a, b] * counted * raw[index[offset]].astype(np.float64)
            weight += kernel[a, b] * counted
    return _combine(structure, beside, filtered[cells], _ratio(total, weight), gate)


def _combine(
    structure: np.ndarray, beside: np.ndarray, filtered: np.ndarray, average: np.ndarray, gate: GateThresholds
) -> np.ndarray:
    """max(F, t+) on S, min(F, t-) beside it, the free-side average elsewhere."""
    outside = np.where(beside, np.minimum(filtered, gate.beside_ceiling), average)
    return np.where(structure, np.maximum(filtered, gate.kept_floor), outside)


def _ratio(total: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """total / weight in float64, then float32; 0 where no cell has weight."""
    counted = weight > 0.0
    return np.where(counted, total / np.where(counted, weight, 1.0), 0.0).astype(np.float32)
