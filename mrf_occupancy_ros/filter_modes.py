"""Filter modes: which log-odds the published (``map``) layer shows, from L, F and observed.

- ``linear`` (the paper): G = F = v_n (*) L (eq. 17, updated per scan by eq. 19).
- ``gated``: the linear filter, except that a *kept* cell stays occupied: G_i = max(F_i, t+)
  for i in K, G_i = F_i elsewhere, where t+ is the least float32 log-odds above t_occ (the
  smallest change to F that keeps the cell's raw classification), with

      K = { i : i observed, L_i > t_occ, and (L_i > (1 + CONFIDENCE_MARGIN) l_occ, or some
                8-neighbour j is observed with L_j > t_occ) }

  t_occ = logit(occupied_thresh) (the raw map calls the cell occupied) and l_occ =
  logit(p_hit), the most one hit can add: L_i > l_occ means the cell was hit in at least
  two scans (confident), and a raw-occupied neighbour means the hit is part of a
  structure (supported). An isolated cell the raw map holds as occupied on the strength
  of one hit is what the paper's filter is for, and it gets F there; a wall, even one
  cell thick, stays occupied. Kept cells get the threshold, not L: where F already says
  occupied it is kept as it is, and elsewhere the probability is the least that a planner
  reads as occupied, which (docs/filtering.md) scores better against ground truth than L
  because some kept cells are noise next to walls. The margin keeps a net single hit (two
  hits and a miss at p = 0.9 / 0.1) from passing as confident by rounding.

G is a function of the accumulated layers alone (no extra layer, no history), so a batch
recomputation equals the online result, and G_i depends on cells within 1 of i: after a
scan, only cells within max(r, 1) of the scan's cells can change (``value_radius``).
``published_log_odds`` computes G over whole arrays (the batch reference), and
``published_at`` at listed cells of the grid's flat layers (the per-scan numpy path;
compiled.apply_cells does the same float32 operations).
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage

from .conversions import log_odds

FILTER_MODES = ("linear", "gated")
CONFIDENCE_MARGIN = 1e-3
"""Relative margin above l_occ that a confident cell's log-odds must exceed."""
NEIGHBOURS = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=np.uint8)
"""The second-order neighbourhood (Fig. 1 of the paper), centre excluded."""


def validate_filter_mode(mode: str) -> None:
    if mode not in FILTER_MODES:
        raise ValueError(f"filter mode must be one of {FILTER_MODES}, got {mode!r}")


def value_radius(mode: str, kernel_radius: int) -> int:
    """Cells farther than this from a scan's cells keep their published value."""
    return max(kernel_radius, 1) if mode == "gated" else kernel_radius


def gate_thresholds(occupied_thresh: float, l_occ: float) -> tuple[np.float32, np.float32, np.float32]:
    """(t_occ, confident log-odds, kept floor t+) as the float32 values both engines use."""
    occupied_above = np.float32(log_odds(occupied_thresh))
    kept_floor = np.nextafter(occupied_above, np.float32(np.inf))
    return occupied_above, np.float32((1.0 + CONFIDENCE_MARGIN) * l_occ), kept_floor


def published_log_odds(
    mode: str,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    occupied_above: np.float32,
    confident_above: np.float32,
    kept_floor: np.float32,
    min_support: int = 1,
) -> np.ndarray:
    """G over whole (rows, cols) layers; cells beyond the arrays count as unobserved.

    ``min_support`` (raw-occupied neighbours a kept, not confident cell needs) is 1 in the
    mode; filter_study also measures 2.
    """
    validate_filter_mode(mode)
    if mode == "linear":
        return filtered.copy()
    occupied = observed & (raw > occupied_above)
    support = scipy.ndimage.correlate(occupied.view(np.uint8), NEIGHBOURS, mode="constant", cval=0)
    kept = occupied & ((raw > confident_above) | (support >= min_support))
    return np.where(kept, np.maximum(filtered, kept_floor), filtered)


def published_at(
    mode: str,
    cells: np.ndarray,
    raw: np.ndarray,
    filtered: np.ndarray,
    observed: np.ndarray,
    width: int,
    occupied_above: np.float32,
    confident_above: np.float32,
    kept_floor: np.float32,
) -> np.ndarray:
    """G at flat indices ``cells`` of flat (row-major, ``width`` cells a row) layers.

    Every observed cell lies at least 1 cell inside the grid (the mapper keeps a margin of
    value_radius around each scan), so the neighbours of a raw-occupied cell are in it.
    """
    value = filtered[cells]
    if mode == "linear":
        return value
    centre = raw[cells]
    occupied = np.flatnonzero(observed[cells] & (centre > occupied_above))
    candidates = cells[occupied]
    kept = centre[occupied] > confident_above
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                neighbour = candidates + (dy * width + dx)
                kept |= observed[neighbour] & (raw[neighbour] > occupied_above)
    chosen = occupied[kept]
    value[chosen] = np.maximum(value[chosen], kept_floor)
    return value
