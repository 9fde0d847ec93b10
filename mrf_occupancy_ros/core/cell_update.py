"""Writing the mapper's layers: the per-scan hot path of eq. 19, and the refreshes after a
configuration change. This is the only module that writes the layers (mapper.LAYERS).

For the cells c of a ScanCells with update D:

1. L[c] += D[c] (with change detection, a cell whose last N observations all contradicted
   L forgets its past: L[c] = N * D[c]; with clamping, L[c] = clip(...); either way the
   change actually made is what is filtered: ``changed_sum``), c becomes observed,
   raw_values[c] refreshed;
2. every cell t within the kernel radius of a scan cell gets F[t] += float32(S[t]) with
   S[t] = sum over taps (a, b) in C order of v_n[a, b] * D_applied[t + (a - r, b - r)]
   in float64 (a correlation, like filtering.filter_update), t becomes filtered known and
   filtered_values[t] refreshed. So F += v_n (*) D touches only the scan's cells and their
   kernel neighbourhood, never the rest of the scan's bounding box.
3. filtered_values shows the filter mode's log-odds G (filter_modes): F itself (linear)
   or a map that also depends on L near the cell, so its values are refreshed within
   filter_modes.value_radius of the scan's cells.

Which cells are known (observed; filtered known) is told by the bits of L and F (known.py):
every write of L or F here keeps a known cell's zero log-odds as -0.0.

Two engines do exactly the same float operations in the same order per cell, so their
maps are bit-identical: ``apply_cells_numpy`` (the reference) and compiled.apply_cells,
which implements the modes of COMPILED_FILTER_MODES; a rule of another mode always takes
the numpy path. Kernels larger than filtering.DIRECT_MAX_TAPS are applied to the scan's
whole box by FFT instead (``apply_dense``). The grid must already hold the scan's box
dilated by the rule's value radius.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from .config import MapperConfig
from .conversions import log_odds, occupancy_values
from .filter_modes import GateThresholds, gate_thresholds, published_at, published_log_odds, value_radius
from .filtering import dilate_known, filter_map, filter_update
from .grid import CellBox, box_slices
from .known import KnownCells, as_known, known, settled
from .modes import FilterMode, OutputMode
from .sensor_model import ScanCells, ScanUpdate

COMPILED_FILTER_MODES = frozenset({FilterMode.LINEAR, FilterMode.GATED, FilterMode.EDGE})
"""The filter modes the compiled kernels implement (the edge mode's values by
compiled.edge_values); a rule of any other mode is applied by the numpy reference,
whatever the engine."""
SETTLED_CHANGES = 2
"""A cell holds settled free space when its L is below this many changes' worth of misses
(SETTLED_CHANGES * change_scans * l_free): free before the last change it may have seen."""
NEAR_HIT_CELLS = 1
"""A miss within this many cells of one of the scan's hits never counts as a removal
(changed_sum)."""
_NO_DELTA = np.empty(0, np.float32)  # the delta of a cell list that only names cells
_NO_COUNTS = np.empty(0, np.uint8)  # changed_sum's counts when change detection is off
_NO_ORIGIN = np.empty(0, np.float64)  # compiled.apply_cells' origin of a scan without one


@dataclass(frozen=True)
class UpdateRule:
    """What a scan does to the layers under one configuration and kernel, with every
    threshold derived once (``UpdateRule.of``). Log-odds bounds are float32, as both
    engines compare them."""

    kernel: np.ndarray  # float64 v_n, odd square
    filter_enabled: bool
    clamp: tuple[np.float32, np.float32] | None  # (clamp_min, clamp_max) of L
    change_scans: int  # contradicting observations after which a cell forgets; 0 = never
    settled_free: np.float32  # L below this: free for longer than a change (2 N l_free)
    output_mode: OutputMode
    occupied_thresh: float
    free_thresh: float
    filter_mode: FilterMode
    gate: GateThresholds  # the gated and edge modes' bounds (filter_modes)
    free_below: np.float32  # a trinary value is free below this log-odds

    @classmethod
    def of(cls, config: MapperConfig, kernel: np.ndarray) -> UpdateRule:
        output, bounds = config.output, config.clamp_bounds
        return cls(
            kernel=kernel,
            filter_enabled=config.filter_enabled,
            clamp=None if bounds is None else (np.float32(bounds[0]), np.float32(bounds[1])),
            change_scans=config.change_scans,
            settled_free=np.float32(SETTLED_CHANGES * config.change_scans * config.sensor.l_free),
            output_mode=output.output_mode,
            occupied_thresh=output.occupied_thresh,
            free_thresh=output.free_thresh,
            filter_mode=config.filter.filter_mode,
            gate=gate_thresholds(
                output.occupied_thresh, config.sensor.l_occ, None if bounds is None else bounds[0]
            ),
            free_below=np.float32(log_odds(output.free_thresh)),
        )

    @property
    def radius(self) -> int:
        return self.kernel.shape[0] // 2

    @property
    def value_radius(self) -> int:
        """Cells farther than this from a scan's cells keep their published value."""
        return value_radius(self.filter_mode, self.radius)

    @property
    def compiled(self) -> bool:
        """Whether compiled.apply_cells implements this rule's filter mode."""
        return self.filter_mode in COMPILED_FILTER_MODES

    def switches_and_bounds(self) -> tuple[tuple[bool | int, ...], tuple[np.float32, ...]]:
        """compiled.apply_cells' ``switches`` (change_scans, NEAR_HIT_CELLS and
        raw_enabled True last) and ``bounds``."""
        clamp_min, clamp_max = self.clamp or (np.float32(0.0), np.float32(0.0))
        gate = self.gate
        switches = (
            bool(self.filter_enabled),
            self.clamp is not None,
            self.output_mode == OutputMode.TRINARY,
            self.filter_mode == FilterMode.GATED,
            self.change_scans,
            NEAR_HIT_CELLS,
            True,
        )
        bounds = (
            clamp_min, clamp_max, gate.occupied_above, self.free_below,
            gate.confident_above, gate.seen_free_below, gate.kept_floor, self.settled_free,
        )  # fmt: skip
        return switches, bounds

    def values(self, log_odds_values: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
        """OccupancyGrid values (conversions.occupancy_values); every cell known by default."""
        if known is None:
            known = np.ones(log_odds_values.shape, dtype=bool)
        return occupancy_values(
            log_odds_values, known, self.output_mode, self.occupied_thresh, self.free_thresh
        )


def changed_sum(
    old: np.ndarray,
    cells: ScanCells,
    counts: np.ndarray,
    rule: UpdateRule,
    in_front: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """(new L, the change actually made, cells that forgot their past), in float32, for
    the cells of ``cells`` with L ``old``; ``counts`` (uint8, the cells' contradiction
    counts; unread without detection) is updated in place; ``in_front``
    (in_front_of_structure) marks the hits just in front of standing structure (None:
    none). The one per-cell rule of the numpy engine (compiled.apply_cells does the same
    per cell).

    Change detection (change_scans N > 0): an update contradicts a cell whose L has the
    other sign, unless the pose's or the range's error of a cell explains it: a hit in a
    cell the map holds free counts unless the cell is settled free space (SETTLED_CHANGES)
    and the cell behind it along the beam holds occupied (a wall seen a cell nearer; a
    new obstacle has free space behind it, a wall cell forgotten lately is not settled), a miss
    in a cell it holds occupied unless a hit of the same scan lies within NEAR_HIT_CELLS
    of it (a beam through a surface beside the scan's own hits on it; the beams through a
    removed obstacle end far behind it). The count of consecutive contradicting updates
    grows by one, and falls to 0 with any other update but one: a miss beside a hit in
    settled free space keeps a running count (the face of a new obstacle, passed by a beam
    that ends a cell behind it through range noise). The N-th in a row makes the cell
    forget what came before them: L = N * D (all N updates are the same D, l_free or
    l_occ), however long the history was; a run counted under a larger N (change_scans
    lowered at run time or in a state file) ends at its next contradiction the same way.
    Then, with clamping, L is clipped to the rule's bounds."""
    delta = cells.delta
    forgotten = 0
    if rule.change_scans:
        asked = (delta < 0) & ((old > 0) | (counts > 0))
        beside = np.zeros(old.size, dtype=bool)
        beside[asked] = near_hits(cells, np.flatnonzero(asked))
        removed = (old > 0) & (delta < 0) & ~beside
        added = (old < 0) & (delta > 0)
        contradicts = removed | (added if in_front is None else added & ~in_front)
        kept = beside & (old < rule.settled_free)  # a new obstacle's face seen through range noise
        counted = np.where(contradicts, counts + np.uint8(1), np.where(kept, counts, np.uint8(0)))
        forget = contradicts & (counted >= rule.change_scans)  # a count kept from a larger N waits
        forgotten = int(np.count_nonzero(forget))
        counts[...] = np.where(forget, np.uint8(0), counted)
        if forgotten:
            new = np.where(forget, np.float32(rule.change_scans) * delta, old + delta)
            if rule.clamp is not None:
                new = np.clip(new, rule.clamp[0], rule.clamp[1])
            return new, np.where(forget | (rule.clamp is not None), new - old, delta), forgotten
    if rule.clamp is None:
        return old + delta, delta, forgotten
    new = np.clip(old + delta, rule.clamp[0], rule.clamp[1])
    return new, new - old, forgotten


def in_front_of_structure(
    cells: ScanCells, raw: np.ndarray, grid_box: CellBox, settled_free: np.float32
) -> np.ndarray:
    """Per cell of ``cells``: a hit (D > 0) in settled free space (L, the grid's 2-D raw
    layer before the scan, below ``settled_free``) whose cell behind it, one cell on along
    the ray from the laser (cells.origin) through its centre, holds L > 0. All False
    without an origin."""
    front = np.zeros(cells.index.size, dtype=bool)
    if cells.origin is None:
        return front
    values = raw.reshape(-1)
    which = np.flatnonzero((cells.delta > 0) & (values[grid_index(cells, grid_box)] < settled_free))
    if which.size == 0:
        return front
    box = cells.box
    rows, cols = np.divmod(cells.index[which], box.x1 - box.x0)
    centre_x, centre_y = (cols + box.x0) + 0.5, (rows + box.y0) + 0.5
    dx, dy = centre_x - cells.origin[0], centre_y - cells.origin[1]
    norm = np.sqrt(dx * dx + dy * dy)
    safe = np.where(norm > 0.0, norm, 1.0)
    behind_x = np.floor(centre_x + dx / safe).astype(np.int64) - grid_box.x0
    behind_y = np.floor(centre_y + dy / safe).astype(np.int64) - grid_box.y0
    height, width = raw.shape
    inside = (norm > 0.0) & (behind_x >= 0) & (behind_x < width) & (behind_y >= 0) & (behind_y < height)
    front[which] = inside & (values[np.where(inside, behind_y * width + behind_x, 0)] > 0)
    return front


def near_hits(cells: ScanCells, which: np.ndarray) -> np.ndarray:
    """Whether a hit of the scan (D > 0) lies within NEAR_HIT_CELLS (Chebyshev, inside the
    scan box) of each cell ``cells.index[which]``."""
    hits = cells.index[cells.delta > 0]
    width, height = cells.box.x1 - cells.box.x0, cells.box.y1 - cells.box.y0
    rows, cols = np.divmod(cells.index[which], width)
    near = np.zeros(which.size, dtype=bool)
    if hits.size == 0:
        return near
    reach = range(-NEAR_HIT_CELLS, NEAR_HIT_CELLS + 1)
    for dy, dx in itertools.product(reach, reach):
        inside = (rows + dy >= 0) & (rows + dy < height) & (cols + dx >= 0) & (cols + dx < width)
        target = (rows + dy) * width + cols + dx
        found = np.minimum(np.searchsorted(hits, target), hits.size - 1)
        near |= inside & (hits[found] == target)
    return near


def flat_layers(layers: Mapping[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """compiled.apply_cells' ``layers``: flat views of L, L's bits (uint32), the raw values,
    F, F's bits, the filtered values and the contradiction counts."""
    raw, filtered = _flat(layers["raw"]), _flat(layers["filtered"])
    return (
        raw, raw.view(np.uint32), _flat(layers["raw_values"]), filtered, filtered.view(np.uint32),
        _flat(layers["filtered_values"]), _flat(layers["contradictions"]),
    )  # fmt: skip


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
) -> int:
    """Apply one scan's cells to the layers (see the module docstring) with the compiled
    ``kernels`` (engine.kernels()) if they implement the rule's mode, else the numpy
    reference; the number of cells that forgot their past (changed_sum)."""
    if kernels is None or not rule.compiled:
        return apply_cells_numpy(layers, grid_box, cells, rule)
    box = cells.box
    geometry = (
        box.x0,
        box.y0,
        box.x1 - box.x0,
        box.y1 - box.y0,
        grid_box.x0,
        grid_box.y0,
        grid_box.x1 - grid_box.x0,
    )
    switches, bounds = rule.switches_and_bounds()
    origin = _NO_ORIGIN if cells.origin is None else np.asarray(cells.origin, dtype=np.float64)
    forgotten = kernels.apply_cells(
        cells.index, cells.delta, geometry, flat_layers(layers), rule.kernel, switches, bounds, origin
    )
    trinary = rule.output_mode == OutputMode.TRINARY
    if not trinary:
        flat = grid_index(cells, grid_box)
        _flat(layers["raw_values"])[flat] = rule.values(_flat(layers["raw"])[flat])
    # The compiled kernel wrote trinary values within the kernel radius; the rest here.
    if rule.filter_enabled and not (trinary and rule.value_radius == rule.radius):
        radius = rule.value_radius
        dilated = kernels.dilated_cells(cells.index, box.x1 - box.x0, box.y1 - box.y0, radius)
        targets = ScanCells(box.dilated(radius), dilated, _NO_DELTA)
        _refresh_filtered_values(layers, grid_box, targets, rule, kernels)
    return int(forgotten)


def apply_cells_numpy(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, cells: ScanCells, rule: UpdateRule
) -> int:
    """The numpy reference of apply_cells: one vectorised pass per kernel tap, summed over
    the scan's box grown by the kernel radius."""
    flat = grid_index(cells, grid_box)
    raw, contradictions = _flat(layers["raw"]), _flat(layers["contradictions"])
    detect = bool(rule.change_scans)
    counts = contradictions[flat] if detect else _NO_COUNTS
    in_front = in_front_of_structure(cells, layers["raw"], grid_box, rule.settled_free) if detect else None
    new, applied, forgotten = changed_sum(raw[flat], cells, counts, rule, in_front)
    if detect:
        contradictions[flat] = counts
    raw[flat] = as_known(new)
    _flat(layers["raw_values"])[flat] = rule.values(new)
    if not rule.filter_enabled:
        return forgotten
    size, radius = rule.kernel.shape[0], rule.radius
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
    filtered = _flat(layers["filtered"])
    filtered[flat] = as_known(filtered[flat] + sums[local].astype(np.float32))
    near = rule.value_radius
    targets = ScanCells(wide, local, _NO_DELTA) if near == radius else _within(cells, near)
    _refresh_filtered_values(layers, grid_box, targets, rule)
    return forgotten


def apply_dense(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, update: ScanUpdate, rule: UpdateRule
) -> int:
    """Apply an update over its whole box (D is 0 where ``update.observed`` is False): the
    path of kernels too large to sum tap by tap, F += v_n (*) D by FFT (filtering). The
    number of cells that forgot their past (changed_sum)."""
    rows, cols = box_slices(grid_box, update.box)
    raw = layers["raw"][rows, cols]
    seen = update.observed
    forgotten = 0
    if rule.change_scans:
        counts = layers["contradictions"][rows, cols][seen]
        cells = ScanCells.of_update(update)
        in_front = in_front_of_structure(cells, layers["raw"], grid_box, rule.settled_free)
        new, applied_seen, forgotten = changed_sum(raw[seen], cells, counts, rule, in_front)
        layers["contradictions"][rows, cols][seen] = counts
        raw[seen] = as_known(new)
        applied = np.zeros_like(update.delta)
        applied[seen] = applied_seen
    else:  # changed_sum without detection, over the whole box (D = 0 where not observed)
        new = raw + update.delta
        if rule.clamp is not None:
            new = np.where(seen, np.clip(new, rule.clamp[0], rule.clamp[1]), raw)
        applied = update.delta if rule.clamp is None else new - raw
        raw[...] = settled(new, known(raw) | seen)  # a known zero that D = 0 made +0.0: -0.0 again
    wide_rows, wide_cols = box_slices(grid_box, update.box.dilated(rule.radius))
    filtered = layers["filtered"][wide_rows, wide_cols]
    reached = known(filtered) | dilate_known(update.observed, rule.radius, pad=True)
    filtered[...] = settled(filtered + filter_update(applied, rule.kernel), reached)
    refresh_values(layers, grid_box, update.box.dilated(rule.value_radius), rule)
    return forgotten


def refilter(layers: Mapping[str, np.ndarray], grid_box: CellBox, rule: UpdateRule) -> None:
    """F = v_n (*) L and filtered known recomputed in one pass (after a change of kernel),
    then every value."""
    reached = dilate_known(known(layers["raw"]), rule.radius, pad=False)
    layers["filtered"][...] = settled(filter_map(layers["raw"], rule.kernel), reached)
    refresh_values(layers, grid_box, grid_box, rule)


def add_layers(
    layers: Mapping[str, np.ndarray],
    grid_box: CellBox,
    other: Mapping[str, np.ndarray],
    other_box: CellBox,
) -> None:
    """Add another map's log-odds layers to these and unite its known cells (the grid must
    hold ``other_box``); the values are left to refresh_values."""
    rows, cols = box_slices(grid_box, other_box)
    for name in ("raw", "filtered"):
        here = layers[name][rows, cols]
        here[...] = settled(here + other[name], known(here) | known(other[name]))


def published_over(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, box: CellBox, rule: UpdateRule
) -> np.ndarray:
    """The filter mode's log-odds G over ``box`` (within the grid), from the layers within
    the value radius around it (beyond the grid: unobserved)."""
    wide = box.dilated(rule.value_radius)
    outer = CellBox(
        max(wide.x0, grid_box.x0),
        max(wide.y0, grid_box.y0),
        min(wide.x1, grid_box.x1),
        min(wide.y1, grid_box.y1),
    )
    rows, cols = box_slices(grid_box, outer)
    published = published_log_odds(
        rule.filter_mode,
        layers["raw"][rows, cols],
        layers["filtered"][rows, cols],
        known(layers["raw"][rows, cols]),
        rule.gate,
        kernel=rule.kernel,
    )
    return published[box.y0 - outer.y0 : box.y1 - outer.y0, box.x0 - outer.x0 : box.x1 - outer.x0]


def refresh_values(
    layers: Mapping[str, np.ndarray], grid_box: CellBox, box: CellBox, rule: UpdateRule
) -> None:
    """raw_values and filtered_values over ``box`` (within the grid) from the other layers."""
    rows, cols = box_slices(grid_box, box)
    raw = layers["raw"][rows, cols]
    layers["raw_values"][rows, cols] = rule.values(raw, known(raw))
    layers["filtered_values"][rows, cols] = rule.values(
        published_over(layers, grid_box, box, rule), known(layers["filtered"][rows, cols])
    )


def _refresh_filtered_values(
    layers: Mapping[str, np.ndarray],
    grid_box: CellBox,
    targets: ScanCells,
    rule: UpdateRule,
    kernels: ModuleType | None = None,
) -> None:
    """filtered_values at the cells of ``targets`` (their delta unused) from the layers, the
    edge mode's by the compiled ``kernels`` when given."""
    flat = grid_index(targets, grid_box)
    raw, filtered = _flat(layers["raw"]), _flat(layers["filtered"])
    width = grid_box.x1 - grid_box.x0
    if kernels is not None and rule.filter_mode == FilterMode.EDGE:
        bits = raw.view(np.uint32)
        published = kernels.edge_values(flat, raw, filtered, bits, width, rule.kernel, tuple(rule.gate))
    else:
        mode = rule.filter_mode
        published = published_at(mode, flat, raw, filtered, KnownCells(raw), width, rule.gate, rule.kernel)
    # Beyond the kernel radius (the gate's margin when r = 0) a target may be unknown.
    _flat(layers["filtered_values"])[flat] = rule.values(published, known(filtered[flat]))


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
