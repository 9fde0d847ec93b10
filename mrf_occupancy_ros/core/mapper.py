"""The online MRF occupancy mapper: raw log-odds L (eq. 5) and filtered F (eq. 19).

Per scan with update D (sensor_model): L += D and F += v_n (*) D, touching only the cells
the scan observed (and their kernel neighbourhood for F), never the rest of its bounding
box or of the map (cell_update, the one writer of the layers). With change detection
(``change_scans``: a cell whose last N observations all contradicted it forgets its past)
or clamping, the change actually applied to L is what is filtered, so F == v_n (*) L holds
at all times. Kernels
larger than 7 x 7 (the exact kernel) are applied to the scan's box by FFT instead.

Known cells: raw known = observed by at least one scan; filtered known = an observed cell
within the kernel's support, told by the bits of L and F (known.py: a known cell's zero
log-odds are -0.0), so no layer holds flags. OccupancyGrid values of both maps are kept
in int8 layers, refreshed only where a scan changed them, so publishing is a copy. The filtered values
show the filter mode's log-odds (filter_modes): F (``linear``), the ``gated`` map, which
keeps confident raw obstacles and structures that F would erode, or the ``edge`` map (the
filter with its cliques cut at structures' edges); they are refreshed within ``margin``
(filter_modes.value_radius) of the cells a scan observed.

Offline, ``queue_scan`` places each scan at once and integrates them in batches beside the
caller (scan_queue), with the same maps.

The per-scan rule (cell_update.UpdateRule: kernel, thresholds, modes) is built once per
configuration; the engine is the configuration's ``engine``: the compiled kernels for the
modes they implement once loaded (engine), the numpy reference otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import ModuleType

import numpy as np

from ..errors import MapCapacityError, Reason, ScanRejected
from . import engine
from .cell_update import (
    UpdateRule,
    add_layers,
    apply_cells,
    apply_dense,
    published_over,
    refilter,
    refresh_values,
)
from .config import FilterConfig, MapperConfig, OutputConfig
from .filtering import DIRECT_MAX_TAPS
from .grid import CellBox, GrowingGrid, Layer
from .known import known, settled
from .modes import Engine
from .scan import LaserScan, Pose2D, validate_pose, validate_scan
from .scan_queue import ScanQueue, batchable
from .sensor_model import ScanCells, ScanUpdate, beam_ends, scan_cells

LAYERS = {
    "raw": Layer(np.float32, 0.0),  # L, log-odds
    "filtered": Layer(np.float32, 0.0),  # F = v_n (*) L, log-odds
    "raw_values": Layer(np.int8, -1),  # OccupancyGrid values of L
    "filtered_values": Layer(np.int8, -1),  # OccupancyGrid values of F
    "contradictions": Layer(np.uint8, 0),  # consecutive updates against L (change detection)
}


@dataclass(frozen=True)
class InsertResult:
    """What one integrated scan did: cells it observed, the box of cells it changed and the
    cells that forgot their past (change detection: the world changed there)."""

    observed_cells: int
    changed: CellBox | None
    changed_cells: int = 0


class OnlineMapper:
    """Raw and MRF-filtered occupancy maps, updated one scan at a time."""

    def __init__(self, config: MapperConfig | None = None):
        self.config = config or MapperConfig()
        self._grid = GrowingGrid(
            self.config.resolution, LAYERS, self.config.max_cells, self.config.grow_chunk
        )
        self._queue = ScanQueue()
        self.kernel = self.config.filter.kernel()
        self.rule = UpdateRule.of(self.config, self.kernel)
        """What a scan does to the layers (built again by set_filter and set_output)."""
        self.revision = 0  # incremented whenever any cell value may have changed
        self.compiled_scans = 0
        """Scans integrated by the compiled kernels (the others by the numpy engine)."""
        self.changed_cells = 0
        """Cells that forgot their past since start (change detection, InsertResult)."""
        if self.config.engine == Engine.NUMBA:
            engine.kernels()  # loads them now, unless a background load was started

    @property
    def grid(self) -> GrowingGrid:
        """The layers, with every queued scan integrated (queue_scan)."""
        self.flush()
        return self._grid

    def __getstate__(self) -> dict[str, object]:
        """Copied or pickled with every queued scan integrated."""
        self.flush()
        return self.__dict__.copy()

    # -- geometry -------------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self._grid.resolution

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) in metres of the lower-left corner of cell [0, 0]."""
        return self.grid.origin

    @property
    def shape(self) -> tuple[int, int]:
        """(rows along y, cols along x)."""
        return self.grid.shape

    @property
    def radius(self) -> int:
        return self.kernel.shape[0] // 2

    @property
    def margin(self) -> int:
        """Cells around a scan's cells whose filtered values the scan may change."""
        return self.rule.value_radius

    # -- layers ---------------------------------------------------------------------
    @property
    def raw(self) -> np.ndarray:
        return self.grid["raw"]

    @property
    def filtered(self) -> np.ndarray:
        return self.grid["filtered"]

    @property
    def observed(self) -> np.ndarray:
        """Whether each cell was observed (a new bool array: known.known of L)."""
        return known(self.grid["raw"])

    @property
    def filtered_known(self) -> np.ndarray:
        """Whether each cell has an observed cell within the kernel's support (a new array)."""
        return known(self.grid["filtered"])

    @property
    def raw_values(self) -> np.ndarray:
        """OccupancyGrid values (int8) of the raw map, row 0 = lowest y."""
        return self.grid["raw_values"]

    @property
    def filtered_values(self) -> np.ndarray:
        """OccupancyGrid values (int8) of the filtered map, row 0 = lowest y."""
        return self.grid["filtered_values"]

    # -- updates --------------------------------------------------------------------
    def insert_scan(self, scan: LaserScan, laser_pose: Pose2D) -> InsertResult:
        """Integrate one scan taken from ``laser_pose`` (the laser in the map frame).

        Raises ScanRejected (a bad scan, or one that would grow the map past max_cells) or
        PoseRejected (a bad pose), leaving both maps unchanged.
        """
        validate_scan(scan)
        validate_pose(laser_pose)
        kernels = self._kernels()
        beams = beam_ends(scan, laser_pose, self.config.sensor, self.resolution, kernels)
        if beams.count == 0:
            return InsertResult(0, None)
        try:
            self.grid.ensure(beams.box.dilated(self.margin))
        except MapCapacityError as error:
            raise ScanRejected(Reason.MAP_TOO_LARGE, str(error)) from None
        self.compiled_scans += kernels is not None
        cells = scan_cells(beams, self.config.sensor, kernels)
        return self._apply_cells(cells, kernels) if self._sparse else self._apply_dense(cells.dense())

    def queue_scan(self, scan: LaserScan, laser_pose: Pose2D) -> None:
        """insert_scan, integrated later with other queued scans, a batch per compiled call
        on the engine's worker threads (scan_queue), for callers that read the maps only
        now and then (offline replay); reading any layer, ``grid`` or a map first
        integrates every queued scan. Raises as insert_scan does, at once, queueing nothing. Without
        the compiled kernels, or with a rule they do not implement wholly, the scan is
        integrated at once."""
        kernels = self._kernels()
        if kernels is None or not batchable(self.rule, self._sparse):
            self.insert_scan(scan, laser_pose)
            return
        validate_scan(scan)
        validate_pose(laser_pose)
        beams = beam_ends(scan, laser_pose, self.config.sensor, self.resolution, kernels)
        if beams.count == 0:
            return
        grid, needed = self._grid, beams.box.dilated(self.margin)
        try:
            growth = grid.growth_for(needed, self._queue.window)
        except MapCapacityError as error:
            raise ScanRejected(Reason.MAP_TOO_LARGE, str(error)) from None
        if growth is not None:  # after the batches submitted, before those to come
            self._queue.grow(grid, growth)
        self.compiled_scans += 1
        if self._queue.add(beams):
            self._queue.submit(grid, self.rule, self.config.sensor, kernels)

    def flush(self) -> None:
        """Integrate every queued scan (queue_scan) and wait until they are in the maps."""
        if self._queue.idle:
            return
        kernels = engine.kernels()
        assert kernels is not None  # scans are queued only with the kernels loaded
        self._queue.submit(self._grid, self.rule, self.config.sensor, kernels)
        scans, forgotten = self._queue.wait()
        self.revision += scans
        self.changed_cells += forgotten

    def apply_update(self, update: ScanUpdate) -> InsertResult:
        """Add one update D to L and v_n (*) D to F (the grid must already hold the update's
        box dilated by ``margin``; D is 0 where ``update.observed`` is False)."""
        cells = ScanCells.of_update(update)
        return self._apply_cells(cells, self._kernels()) if self._sparse else self._apply_dense(update)

    def _kernels(self) -> ModuleType | None:
        """The compiled kernels if the configured engine is numba and they are loaded."""
        return engine.kernels() if self.config.engine == Engine.NUMBA else None

    @property
    def _sparse(self) -> bool:
        """Updates touch only the scan's cells (else: its whole box, by FFT)."""
        return self.kernel.size <= DIRECT_MAX_TAPS or not self.config.filter_enabled

    def _apply_cells(self, cells: ScanCells, kernels: ModuleType | None) -> InsertResult:
        changed = apply_cells(self.grid.layers, self.grid.box, cells, self.rule, kernels)
        self.revision += 1
        self.changed_cells += changed
        return InsertResult(int(cells.index.size), cells.box.dilated(self.margin), changed)

    def _apply_dense(self, update: ScanUpdate) -> InsertResult:
        changed = apply_dense(self.grid.layers, self.grid.box, update, self.rule)
        self.revision += 1
        self.changed_cells += changed
        observed = int(np.count_nonzero(update.observed))
        return InsertResult(observed, update.box.dilated(self.margin), changed)

    def set_filter(self, filter_config: FilterConfig) -> None:
        """Use another kernel: F is recomputed from L in one pass (F == v_n (*) L); with
        only another filter mode, F is kept and the filtered values are recomputed.

        Raises ValueError (bad parameters) or MapCapacityError, changing nothing.
        """
        self.flush()
        kernel = filter_config.kernel()
        config = replace(self.config, filter=filter_config)
        rule = UpdateRule.of(config, kernel)
        observed_box = self._observed_box()
        if observed_box is not None:
            self.grid.ensure(observed_box.dilated(rule.value_radius))
        same_kernel = replace(filter_config, filter_mode=self.config.filter.filter_mode) == self.config.filter
        self.config, self.kernel, self.rule = config, kernel, rule
        if not config.filter_enabled:
            return
        if same_kernel:
            refresh_values(self.grid.layers, self.grid.box, self.grid.box, rule)
        else:
            refilter(self.grid.layers, self.grid.box, rule)
        self.revision += 1

    def set_output(self, output: OutputConfig) -> None:
        """Use another OccupancyGrid value mapping; all values are recomputed."""
        self.flush()
        self.config = replace(self.config, output=output)
        self.rule = UpdateRule.of(self.config, self.kernel)
        refresh_values(self.grid.layers, self.grid.box, self.grid.box, self.rule)
        self.revision += 1

    def set_change_scans(self, change_scans: int) -> None:
        """Detect changes after ``change_scans`` contradicting observations (0 = never) from
        the next scan on. The maps stay as they are (the rule reads only future updates);
        switching detection on or off starts every count afresh.

        Raises ValueError (out of range), changing nothing."""
        self.flush()
        config = replace(self.config, change_scans=change_scans)
        if (change_scans == 0) != (self.config.change_scans == 0):
            self.grid["contradictions"][...] = 0
        self.config = config
        self.rule = UpdateRule.of(config, self.kernel)

    def set_engine(self, engine_choice: Engine) -> None:
        """Map the next scans with another engine (the maps are the same, bit for bit)."""
        self.flush()
        self.config = replace(self.config, engine=engine_choice)

    def add(self, other: OnlineMapper) -> None:
        """This map += ``other``: raw and filtered log-odds summed, known cells united, every
        value recomputed. Exact for mappers of the same resolution and kernel whose
        configuration is ``additive`` (F of the sum is the sum of the Fs); contradiction
        counts are not summed (they are kept as they are here)."""
        if other.grid.box.cells == 0:
            return
        self.grid.ensure(other.grid.box)
        add_layers(self.grid.layers, self.grid.box, other.grid.layers, other.grid.box)
        refresh_values(self.grid.layers, self.grid.box, self.grid.box, self.rule)
        self.revision += 1

    def reset(self) -> None:
        """Forget every observation (the map keeps its extent)."""
        self.grid.clear()
        self.revision += 1

    def restore(self, box: CellBox, layers: dict[str, np.ndarray]) -> None:
        """Replace the map by saved layers (state.py): ``raw`` and ``filtered`` over ``box``
        (global cell indices), each shaped (rows, cols) of the box, with ``observed`` and
        ``filtered_known`` (bool) if saved (else the layers' bits say which cells are known:
        known.py), and ``contradictions`` if saved (else every count 0); the OccupancyGrid
        values are recomputed from them; any other layer given is ignored. The mapper takes
        ``raw``, ``filtered`` and ``contradictions`` over (copied only if of another dtype or
        not C-contiguous; L and F are new arrays when flags are given, which then win over
        the bits of an older writer).

        Raises ValueError (a layer missing or of another shape) or MapCapacityError,
        changing nothing.
        """
        shape = (box.y1 - box.y0, box.x1 - box.x0)
        if box.cells > self.config.max_cells:
            raise MapCapacityError(
                f"the saved map has {box.cells} cells (max_cells is {self.config.max_cells})"
            )
        names = ("raw", "filtered")
        if any(name not in layers or np.shape(layers[name]) != shape for name in names):
            raise ValueError(f"need the layers {', '.join(names)}, each shaped {shape}")
        for name in ("observed", "filtered_known", "contradictions"):
            if name in layers and np.shape(layers[name]) != shape:
                raise ValueError(f"the {name} layer must be shaped {shape}")
        taken = {*names, "contradictions"} & layers.keys()
        restored = {
            name: np.ascontiguousarray(layers[name], dtype=spec.dtype)
            if name in taken
            else np.full(shape, spec.fill, dtype=spec.dtype)
            for name, spec in LAYERS.items()
        }
        for name, flags in (("raw", "observed"), ("filtered", "filtered_known")):
            if flags in layers:
                restored[name] = settled(restored[name], np.asarray(layers[flags], dtype=bool))
        previous = (self.grid.box, self.grid.layers)
        self.grid.box = box
        self.grid.layers = restored
        observed_box = self._observed_box()
        try:  # a mode that reads beyond the kernel (edge) needs its margin around the cells
            if observed_box is not None and self.margin > self.radius:
                self.grid.ensure(observed_box.dilated(self.margin))
        except MapCapacityError:
            self.grid.box, self.grid.layers = previous
            raise
        refresh_values(self.grid.layers, self.grid.box, self.grid.box, self.rule)
        self.revision += 1

    def published_log_odds(self, box: CellBox | None = None) -> np.ndarray:
        """The log-odds behind ``filtered_values`` over ``box`` (default: the whole map):
        F in the linear filter mode, else that mode's map (filter_modes)."""
        return published_over(
            self.grid.layers, self.grid.box, self.grid.box if box is None else box, self.rule
        )

    # -- internals ------------------------------------------------------------------
    def _observed_box(self) -> CellBox | None:
        observed = self.observed
        if not observed.any():
            return None
        ys = np.flatnonzero(observed.any(axis=1))
        xs = np.flatnonzero(observed.any(axis=0))
        x0, y0 = self.grid.box.x0, self.grid.box.y0
        return CellBox(x0 + int(xs[0]), y0 + int(ys[0]), x0 + int(xs[-1]) + 1, y0 + int(ys[-1]) + 1)
