"""Applying one scan's cells to the mapper's layers: the per-scan hot path of eq. 19.

For the cells c of a ScanCells with update D (grid layers as in mapper.LAYERS):

1. L[c] += D[c] (with clamping, L[c] = clip(L[c] + D[c]) and the change actually made is
   what is filtered), observed[c] = True, raw_values[c] refreshed;
2. every cell t within the kernel radius of a scan cell gets F[t] += float32(S[t]) with
   S[t] = sum over taps (a, b) in C order of v_n[a, b] * D_applied[t + (a - r, b - r)]
   in float64 (a correlation, like filtering.filter_update), filtered_known[t] = True and
   filtered_values[t] refreshed. So F += v_n (*) D touches only the scan's cells and their
   kernel neighbourhood, never the rest of the scan's bounding box.
3. filtered_values shows the filter mode's log-odds G (filter_modes): F itself (linear)
   or the gated map, which also depends on L within 1 cell, so its values are refreshed
   within filter_modes.value_radius (max(r, 1)) of the scan's cells.

Two engines do exactly the same float operations in the same order per cell, so their
maps are bit-identical: ``apply_cells_numpy`` (the reference) and compiled.apply_cells,
which implements the ``linear`` and ``gated`` modes (COMPILED_FILTER_MODES); a rule of
another mode (``edge``) always takes the numpy path.
The grid must already hold the scan's box dilated by the kernel radius.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from types import ModuleType

import numpy as np

from .conversions import log_odds, occupancy_values
from .filter_modes import GateThresholds, gate_thresholds, published_at, value_radius
from .grid import CellBox
from .sensor_model import ScanCells

COMPILED_FILTER_MODES = ("linear", "gated")
"""The filter modes compiled.apply_cells implements; a rule of any other mode is applied by
the numpy reference, whatever the engine."""
FLAT_LAYERS = ("raw", "observed", "raw_values", "filtered", "filtered_known", "filtered_values")
"""The layers compiled.apply_cells updates, in its argument order."""
_NO_DELTA = np.empty(0, np.float32)  # the delta of a cell list that only names cells


@dataclass(frozen=True)
class UpdateRule:
    """What a scan does to the layers: the kernel, whether F is kept, clamping, values and
    the filter mode (``l_occ``: the sensor's hit log-odds, for the gated mode)."""

    kernel: np.ndarray  # float64 v_n, odd square
    filter_enabled: bool = True
    clamp: tuple[float, float] | None = None  # (clamp_min, clamp_max) of L, log-odds
    output_mode: str = "trinary"
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25
    filter_mode: str = "linear"
    l_occ: float = log_odds(0.9)

    @cached_property
    def gate(self) -> GateThresholds:
        """The gated mode's bounds (filter_modes)."""
        return gate_thresholds(self.occupied_thresh, self.l_occ, self.clamp[0] if self.clamp else None)

    @property
    def value_radius(self) -> int:
        return value_radius(self.filter_mode, self.kernel.shape[0] // 2)

    def published(self, layers: Mapping[str, np.ndarray], width: int, cells: np.ndarray) -> np.ndarray:
        """The filter mode's log-odds G at flat grid indices ``cells`` (filter_modes)."""
        names = ("raw", "filtered", "observed")
        return published_at(
            self.filter_mode, cells, *(_flat(layers[name]) for name in names), width,
            self.gate, self.kernel,
        )  # fmt: skip

    def values(self, log_odds_values: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
        """OccupancyGrid values (conversions.occupancy_values); every cell known by default."""
        if known is None:
            known = np.ones(log_odds_values.shape, dtype=bool)
        return occupancy_values(
            log_odds_values, known, self.output_mode, self.occupied_thresh, self.free_thresh
        )


def _flat(layer: np.ndarray) -> np.ndarray:
    """A row-major 1-D view of a grid layer (never a copy: updates must reach the layer)."""
    if not layer.flags.c_contiguous:
        raise ValueError("grid layers must be C-contiguous")
    return layer.reshape(-1)


def grid_index(cells: ScanCells, grid_box: CellBox) -> np.ndarray:
    """Flat indices into the grid's layers (row-major) of the cells of ``cells``."""
    rows, cols = np.divmod(cells.index, cells.box.x1 - cells.box.x0)
    width = grid_box.x1 - grid_box.x0
    return (rows + (cells.box.y0 - grid_box.y0)) * width + cols + (cells.box.x0 - grid_box.x0)


def apply_cells(
    layers: Mapping[str, np.ndarray],
    grid_box: CellBox,
    cells: ScanCells,
    rule: UpdateRule,
    kernels: ModuleType | None = None,
) -> None:
    """Apply one scan's cells to the layers (see the module docstring) with the compiled
    ``kernels`` (engine.kernels()) for the filter modes they implement
    (COMPILED_FILTER_MODES), else the numpy reference."""
    if kernels is None or rule.filter_mode not in COMPILED_FILTER_MODES:
        apply_cells_numpy(layers, grid_box, cells, rule)
        return
    box, kernel = cells.box, rule.kernel
    trinary = rule.output_mode == "trinary"
    clamp_min, clamp_max = rule.clamp or (0.0, 0.0)
    gate = rule.gate
    kernels.apply_cells(
        cells.index, cells.delta, box.x0, box.y0, box.x1 - box.x0, box.y1 - box.y0,
        grid_box.x0, grid_box.y0, grid_box.x1 - grid_box.x0,
        *(_flat(layers[name]) for name in FLAT_LAYERS),
        kernel, rule.filter_enabled, rule.clamp is not None, np.float32(clamp_min), np.float32(clamp_max),
        trinary, gate.occupied_above, np.float32(log_odds(rule.free_thresh)),
        rule.filter_mode == "gated", gate.confident_above, gate.seen_free_below, gate.kept_floor,
    )  # fmt: skip
    if not trinary:
        flat = grid_index(cells, grid_box)
        _flat(layers["raw_values"])[flat] = rule.values(_flat(layers["raw"])[flat])
    # The compiled kernel wrote trinary values within the kernel radius; the rest here.
    if rule.filter_enabled and not (trinary and rule.value_radius == kernel.shape[0] // 2):
        radius = rule.value_radius
        dilated = kernels.dilated_cells(cells.index, box.x1 - box.x0, box.y1 - box.y0, radius)
        _refresh_filtered_values(layers, grid_box, ScanCells(box.dilated(radius), dilated, _NO_DELTA), rule)


def _refresh_filtered_values(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, targets: ScanCells, rule: UpdateRule
) -> None:
    """filtered_values at the cells of ``targets`` (their delta unused) from the layers."""
    flat = grid_index(targets, grid_box)
    published = rule.published(layers, grid_box.x1 - grid_box.x0, flat)
    # Beyond the kernel radius (the gate's margin when r = 0) a target may be unknown.
    _flat(layers["filtered_values"])[flat] = rule.values(published, _flat(layers["filtered_known"])[flat])


def apply_cells_numpy(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, cells: ScanCells, rule: UpdateRule
) -> None:
    """The numpy reference of apply_cells: one vectorised pass per kernel tap, summed over
    the scan's box grown by the kernel radius."""
    flat = grid_index(cells, grid_box)
    raw = _flat(layers["raw"])
    old = raw[flat]
    if rule.clamp is None:
        new = old + cells.delta
        applied = cells.delta
    else:
        new = np.clip(old + cells.delta, np.float32(rule.clamp[0]), np.float32(rule.clamp[1]))
        applied = new - old
    raw[flat] = new
    _flat(layers["observed"])[flat] = True
    _flat(layers["raw_values"])[flat] = rule.values(new)
    if not rule.filter_enabled:
        return
    size = rule.kernel.shape[0]
    radius = size // 2
    box = cells.box
    wide = box.dilated(radius)
    wide_width = wide.x1 - wide.x0
    rows, cols = np.divmod(cells.index, box.x1 - box.x0)
    source = (rows + radius) * wide_width + cols + radius  # flat in the wide box
    sums = np.zeros(wide.cells, dtype=np.float64)
    reached = np.zeros(wide.cells, dtype=bool)
    for a in range(size):
        for b in range(size):
            target = source - (a - radius) * wide_width - (b - radius)
            sums[target] += rule.kernel[a, b] * applied
            reached[target] = True
    local = np.flatnonzero(reached)
    flat = grid_index(ScanCells(wide, local, _NO_DELTA), grid_box)
    _flat(layers["filtered"])[flat] += sums[local].astype(np.float32)
    _flat(layers["filtered_known"])[flat] = True
    near = rule.value_radius
    targets = ScanCells(wide, local, _NO_DELTA) if near == radius else _within(cells, near)
    _refresh_filtered_values(layers, grid_box, targets, rule)


def _within(cells: ScanCells, radius: int) -> ScanCells:
    """The cells within ``radius`` (Chebyshev) of the cells of ``cells``, ascending in the
    row-major order of its box grown by ``radius`` (delta unused)."""
    box = cells.box
    wide = box.dilated(radius)
    wide_width = wide.x1 - wide.x0
    rows, cols = np.divmod(cells.index, box.x1 - box.x0)
    source = (rows + radius) * wide_width + cols + radius
    reached = np.zeros(wide.cells, dtype=bool)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            reached[source + dy * wide_width + dx] = True
    return ScanCells(wide, np.flatnonzero(reached), _NO_DELTA)
