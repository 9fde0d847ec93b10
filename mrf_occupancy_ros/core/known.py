"""Known cells, told apart by the bits of their log-odds: no layer of flags.

A cell never observed holds +0.0 in L (all bits clear, the grid's fill); an observed cell
never does: log-odds that come to exactly zero are stored as -0.0 (``KNOWN_ZERO``), which
compares, adds and converts as 0.0. So "observed" is "L has a bit set", and "filtered
known" (an observed cell within the kernel's support) is the same test on F. The two bool
layers this replaces were 2 of the mapper's 12 bytes a cell.

Every writer of L or F keeps the rule: the cells a scan reaches get ``as_known`` values
(compiled._as_known per cell), and a whole-box write (FFT, a refilter, a sum of maps)
is set with ``settled``: ``as_known`` where known, +0.0 elsewhere.
"""

from __future__ import annotations

import numpy as np

KNOWN_ZERO = np.float32(-0.0)
"""What a known cell whose log-odds are zero holds."""


def known(layer: np.ndarray) -> np.ndarray:
    """Whether each cell of a float32 log-odds layer (L or F, or a view of one) is known."""
    return layer.view(np.uint32) != 0


def as_known(values: np.ndarray) -> np.ndarray:
    """Log-odds (float32) as known cells hold them: zero as -0.0, the rest unchanged."""
    return np.where(values == 0, KNOWN_ZERO, values).astype(np.float32, copy=False)


def settled(values: np.ndarray, is_known: np.ndarray) -> np.ndarray:
    """Log-odds for cells of which ``is_known`` says which are known: as_known there, +0.0
    (unknown) elsewhere, whatever ``values`` held there (an FFT's rounding noise)."""
    return np.where(is_known, as_known(values), np.float32(0.0)).astype(np.float32, copy=False)


class KnownCells:
    """``known`` of a flat log-odds layer, read as the numpy reference reads observed:
    ``cells[index]`` for arrays of flat indices, without a map-sized mask."""

    def __init__(self, layer: np.ndarray):
        self._bits = layer.view(np.uint32)

    def __getitem__(self, index: np.ndarray) -> np.ndarray:
        return self._bits[index] != 0
