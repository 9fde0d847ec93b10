"""The ``edge`` filter mode: the paper's MRF with its cliques cut where a structure meets
free space, the line process fixed by the gate of filter_modes.

The prior of eq. 9 couples every cell to its neighbours, so the paper's filter blurs a wall
into the free space beside it (a planner's beams then look blocked there) and free space
into the wall. Cut the cliques between the two sides, and give an unobserved cell no data
term (eq. 11 sums over observed cells; the paper's filter takes an unobserved cell for one
observed at p = 0.5), and the filter's estimate is, with t+ and K as in filter_modes:

- structure cells S: K (raw obstacles the gate keeps) and the unobserved cells that lie
  between two raw-occupied cells on a row, column or diagonal (inside a wall no beam has
  reached): G = max(F, t+), as in the gated mode;
- every other cell i: the kernel's normalised average over its free side,

      G_i = sum_j v_j w_j L_j / sum_j v_j w_j,   w_j = 1 for j = i if i is observed, and
      for a neighbour j (within r) that is observed and not raw-occupied; 0 otherwise,

  and G_i = 0 (p = 0.5) where no cell has weight. A noise hit the gate drops is averaged
  with the free space around it; free space beside a wall is not pulled toward it.

G_i depends on L and observed within max(r, 1) of i and on F_i, so the per-scan refresh of
filter_modes.value_radius gives the batch map of the final layers. ``edge_log_odds`` is the
batch reference, ``edge_at`` the per-cell numpy path: the same float64 sums, taps in C
order, then float32, so both give the same bits.
"""

from __future__ import annotations

import numpy as np

from .filter_modes import LINE_OFFSETS, GateThresholds, kept_at, kept_mask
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
    padded_raw = np.pad(raw, pad).astype(np.float64)
    padded_observed = np.pad(observed, pad)
    padded_occupied = np.pad(occupied, pad)

    def at(layer: np.ndarray, dy: int, dx: int) -> np.ndarray:
        return layer[pad + dy : pad + dy + rows, pad + dx : pad + dx + cols]

    between = np.zeros_like(occupied)
    for dy, dx in LINE_OFFSETS:
        between |= at(padded_occupied, dy, dx) & at(padded_occupied, -dy, -dx)
    structure = kept_mask(raw, observed, gate, line_test) | (~observed & between)
    total = np.zeros(raw.shape)
    weight = np.zeros(raw.shape)
    for a in range(kernel.shape[0]):
        for b in range(kernel.shape[1]):
            dy, dx = a - radius, b - radius
            free_side = at(padded_observed, dy, dx) & ~at(padded_occupied, dy, dx)
            counted = free_side if dy or dx else observed  # a cell's own L: its data term
            total += kernel[a, b] * counted * at(padded_raw, dy, dx)
            weight += kernel[a, b] * counted
    average = _ratio(total, weight)
    return np.where(structure, np.maximum(filtered, gate.kept_floor), average)


def edge_at(
    cells: np.ndarray,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    width: int,
    gate: GateThresholds,
    kernel: np.ndarray | None = None,
) -> np.ndarray:
    """G of the edge mode at flat indices ``cells`` of flat (row-major) layers. A target may
    lie on the grid's border (cells beyond it are unobserved); observed cells lie at least
    1 cell inside it (the mapper's margin)."""
    kernel = mrf_kernel() if kernel is None else kernel
    radius = kernel.shape[0] // 2
    height = raw.size // width
    rows, cols = np.divmod(cells, width)

    def neighbour(dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
        """(flat index, inside the grid) of each target's neighbour at (dy, dx)."""
        inside = (rows + dy >= 0) & (rows + dy < height) & (cols + dx >= 0) & (cols + dx < width)
        return np.where(inside, cells + dy * width + dx, 0), inside

    def occupied_at(index: np.ndarray, inside: np.ndarray) -> np.ndarray:
        return inside & observed[index] & (raw[index] > gate.occupied_above)

    seen = observed[cells]
    centre_occupied = seen & (raw[cells] > gate.occupied_above)
    structure = np.zeros(cells.size, dtype=bool)
    candidates = np.flatnonzero(centre_occupied)
    structure[candidates] = kept_at(cells[candidates], raw, observed, width, gate)
    between = np.zeros(cells.size, dtype=bool)
    for dy, dx in LINE_OFFSETS:
        between |= occupied_at(*neighbour(dy, dx)) & occupied_at(*neighbour(-dy, -dx))
    structure |= ~seen & between
    total = np.zeros(cells.size)
    weight = np.zeros(cells.size)
    for a in range(kernel.shape[0]):
        for b in range(kernel.shape[1]):
            dy, dx = a - radius, b - radius
            index, inside = neighbour(dy, dx)
            free_side = inside & observed[index] & ~occupied_at(index, inside)
            counted = free_side if dy or dx else seen
            there = np.where(inside, raw[index], np.float32(0.0)).astype(np.float64)
            total += kernel[a, b] * counted * there
            weight += kernel[a, b] * counted
    average = _ratio(total, weight)
    return np.where(structure, np.maximum(filtered[cells], gate.kept_floor), average)


def _ratio(total: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """total / weight in float64, then float32; 0 where no cell has weight."""
    counted = weight > 0.0
    return np.where(counted, total / np.where(counted, weight, 1.0), 0.0).astype(np.float32)
