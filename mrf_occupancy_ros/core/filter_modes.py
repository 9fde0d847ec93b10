"""Filter modes: which log-odds the published (``map``) layer shows, from L, F and observed.

- ``linear`` (the paper): G = F = v_n (*) L (eq. 17, updated per scan by eq. 19).
- ``gated``: the linear filter, except that a *kept* cell stays occupied: G_i = max(F_i, t+)
  for i in K, G_i = F_i elsewhere, where t+ is the least float32 log-odds above t_occ (the
  smallest change to F that keeps the cell's raw classification). With O the observed cells
  with L > t_occ (the raw map calls them occupied), C those of O with L > (1 + m) l_occ
  (confident: hit in at least two scans, net) and N_8 the 8 neighbours,

      K = { i in O : i in C, or some j in N_8(i) is in C, or
                     (some j in N_8(i) is in O, and i continues a line) }

  where i *continues a line* if, on one of the four lines through it (row, column, the two
  diagonals), neither neighbour is *seen free*: observed with L < -(1 + m) l_occ, the
  misses outweighing more than one hit (with L clamped above that: L at the clamp floor).
  t_occ = logit(occupied_thresh), l_occ = logit(p_hit), the most one hit adds; the margin
  m keeps a net single hit (two hits and a miss at p = 0.9 / 0.1) from passing as
  confident by rounding.

  So a weak hit is kept where it is part of a structure: it touches a surface hit
  repeatedly, or it touches another hit and the structure can go on through it. A wall's
  cells, even one cell thick and seen from both sides, have wall on both sides along the
  wall; a noise hit standing in front of a wall, in the free space it was seen across, has
  a seen-free cell at one end of every line through it. An isolated hit touches nothing:
  it is what the paper's filter is for, and gets F. Kept cells get the threshold, not L:
  where F already says occupied it is kept as it is, and elsewhere the probability is the
  least that a planner reads as occupied (docs/filtering.md).

- ``edge``: the paper's filter with the MRF's cliques cut where a structure meets free space
  (a line process fixed by the gate; filter_edge): structure cells S (K, and unobserved
  cells that F calls occupied or that lie between two raw-occupied cells on a line) get
  max(F, t+) as in ``gated``, cells beside S min(F, t-) (never occupied), and every other
  cell the kernel's normalised average over itself (if observed) and its observed
  neighbours that the raw map does not call occupied. So only structures are occupied,
  free space is smoothed with free space only, and an unobserved cell has no data term.

G is a function of the accumulated layers alone (no extra layer, no history), so a batch
recomputation equals the online result, and G_i depends on cells within 1 of i: after a
scan, only cells within max(r, 1) of the scan's cells can change (``value_radius``; in the
edge mode max(r + 1, 2), filter_edge).
``published_log_odds`` computes G over whole arrays (the batch reference), and
``published_at`` at listed cells of the grid's flat layers (the per-scan numpy path); both
decide K with ``kept_at``, and compiled.apply_cells does the same float32 comparisons.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .conversions import log_odds
from .modes import FilterMode

CONFIDENCE_MARGIN = 1e-3
"""Relative margin m beyond l_occ that a confident (or seen-free) cell's log-odds must pass."""
NEIGHBOUR_OFFSETS = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx)
"""The second-order neighbourhood (Fig. 1 of the paper), as (row, column) offsets."""
LINE_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))
"""One end of each line through a cell (row, column, diagonals); the other end is minus it."""


class GateThresholds(NamedTuple):
    """The gated mode's float32 log-odds bounds, as both engines compare them."""

    occupied_above: np.float32  # t_occ: the raw map calls a cell occupied above it
    confident_above: np.float32  # (1 + m) l_occ
    seen_free_below: np.float32  # -(1 + m) l_occ
    kept_floor: np.float32  # t+, the least float32 above t_occ
    beside_ceiling: np.float32  # t-, the greatest float32 below t_occ (the edge mode's)


def value_radius(mode: str, kernel_radius: int) -> int:
    """Cells farther than this from a scan's cells keep their published value."""
    if mode == FilterMode.EDGE:  # S of a neighbour reads F there and L within 1 of it
        return max(kernel_radius + 1, 2)
    return kernel_radius if mode == FilterMode.LINEAR else max(kernel_radius, 1)


def gate_thresholds(occupied_thresh: float, l_occ: float, clamp_min: float | None = None) -> GateThresholds:
    """The bounds for a map's occupied_thresh and a sensor's hit log-odds l_occ. With L
    clamped at ``clamp_min`` above -(1 + m) l_occ, a cell at the clamp floor is seen free
    (the map records no more free evidence than that)."""
    occupied_above = np.float32(log_odds(occupied_thresh))
    confident = np.float32((1.0 + CONFIDENCE_MARGIN) * l_occ)
    seen_free_below = -confident
    if clamp_min is not None:
        seen_free_below = max(seen_free_below, np.nextafter(np.float32(clamp_min), np.float32(np.inf)))
    kept_floor = np.nextafter(occupied_above, np.float32(np.inf))
    beside_ceiling = np.nextafter(occupied_above, np.float32(-np.inf))
    return GateThresholds(occupied_above, confident, seen_free_below, kept_floor, beside_ceiling)


def published_log_odds(
    mode: str,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    gate: GateThresholds,
    line_test: bool = True,
    kernel: np.ndarray | None = None,
) -> np.ndarray:
    """G over whole (rows, cols) layers; cells beyond the arrays count as unobserved.

    ``line_test`` False keeps every weak hit with an occupied neighbour (the rule before the
    line test, which filter_study still measures); ``kernel``: v_n of the edge mode's
    average (default: the paper's 3 x 3)."""
    mode = FilterMode.of(mode)
    if mode == FilterMode.LINEAR:
        return filtered.copy()
    if mode == FilterMode.EDGE:
        from .filter_edge import edge_log_odds  # imported here: filter_edge builds on this module

        return edge_log_odds(raw, filtered, observed, gate, kernel, line_test)
    kept = kept_mask(raw, observed, gate, line_test)
    return np.where(kept, np.maximum(filtered, gate.kept_floor), filtered)


def kept_mask(
    raw: np.ndarray, observed: np.ndarray, gate: GateThresholds, line_test: bool = True
) -> np.ndarray:
    """K over whole layers: kept_at on every raw-occupied cell, the layers padded by one
    unobserved cell (neither occupied nor seen free) so that every cell has 8 neighbours."""
    rows, cols = raw.shape
    padded_raw, padded_observed = np.pad(raw, 1).reshape(-1), np.pad(observed, 1).reshape(-1)
    candidates = np.flatnonzero(padded_observed & (padded_raw > gate.occupied_above))
    kept = np.zeros(padded_raw.size, dtype=bool)
    kept[candidates] = kept_at(candidates, padded_raw, padded_observed, cols + 2, gate, line_test)
    return kept.reshape(rows + 2, cols + 2)[1:-1, 1:-1]


def published_at(
    mode: str,
    cells: np.ndarray,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    width: int,
    gate: GateThresholds,
    kernel: np.ndarray | None = None,
) -> np.ndarray:
    """G at flat indices ``cells`` of flat (row-major, ``width`` cells a row) layers.

    Every observed cell lies at least 1 cell inside the grid (the mapper keeps a margin of
    value_radius around each scan), so the neighbours of a raw-occupied cell are in it.
    """
    value = filtered[cells]
    if mode == FilterMode.LINEAR:
        return value
    if mode == FilterMode.EDGE:
        from .filter_edge import edge_at  # imported here: filter_edge builds on this module

        return edge_at(cells, raw, filtered, observed, width, gate, kernel)
    occupied = np.flatnonzero(observed[cells] & (raw[cells] > gate.occupied_above))
    chosen = occupied[kept_at(cells[occupied], raw, observed, width, gate)]
    value[chosen] = np.maximum(value[chosen], gate.kept_floor)
    return value


def kept_at(
    candidates: np.ndarray,
    raw: np.ndarray,
    observed: np.ndarray,
    width: int,
    gate: GateThresholds,
    line_test: bool = True,
) -> np.ndarray:
    """Whether each of ``candidates`` (flat indices of observed raw-occupied cells, at least
    1 cell inside the grid) is in K: the gate rule of the numpy engine (compiled._kept is
    the same rule, per cell)."""
    kept = raw[candidates] > gate.confident_above
    supported = np.zeros_like(kept)
    not_seen_free = {}  # by offset: each candidate's neighbour there is not seen free
    for dy, dx in NEIGHBOUR_OFFSETS:
        index = candidates + (dy * width + dx)
        seen, log_odds_there = observed[index], raw[index]
        occupied_there = seen & (log_odds_there > gate.occupied_above)
        supported |= occupied_there
        kept |= occupied_there & (log_odds_there > gate.confident_above)
        not_seen_free[dy, dx] = ~seen | (log_odds_there >= gate.seen_free_below)
    if not line_test:
        return kept | supported
    continues_a_line = np.zeros_like(kept)
    for dy, dx in LINE_OFFSETS:
        continues_a_line |= not_seen_free[dy, dx] & not_seen_free[-dy, -dx]
    return kept | (supported & continues_a_line)
