"""The online MRF occupancy mapper: raw log-odds L (eq. 5) and filtered F (eq. 19).

Per scan with update D (sensor_model): L += D and F += v_n (*) D, touching only the cells
the scan observed (and their kernel neighbourhood for F), never the rest of its bounding
box or of the map (cell_update). With clamping, the change actually applied to L is what
is filtered, so F == v_n (*) L holds at all times. Kernels larger than 7 x 7 (the exact
kernel) are applied to the scan's box by FFT instead.

Known cells: raw known = observed by at least one scan; filtered known = an observed cell
within the kernel's support. OccupancyGrid values of both maps are kept in int8 layers,
refreshed only where a scan changed them, so publishing is a copy. The filtered values
show the filter mode's log-odds (filter_modes): F (``linear``), the ``gated`` map, which
keeps confident raw obstacles and structures that F would erode, or the ``edge`` map (the
filter with its cliques cut at structures' edges); they are refreshed within ``margin``
(max(r, 1) unless linear) of the cells a scan observed. The compiled engine is used for the
modes it implements (cell_update.COMPILED_FILTER_MODES), the numpy reference otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import ModuleType

import numpy as np

from . import engine
from .cell_update import UpdateRule, apply_cells
from .conversions import OUTPUT_MODES, occupancy_values, validate_thresholds
from .filter_modes import (
    GateThresholds,
    gate_thresholds,
    published_log_odds,
    validate_filter_mode,
    value_radius,
)
from .filtering import DIRECT_MAX_TAPS, dilate_known, filter_map, filter_update
from .grid import CellBox, GrowingGrid, Layer, MapCapacityError
from .kernel import make_kernel
from .scan import MAP_TOO_LARGE, LaserScan, Pose2D, ScanRejected, validate_pose, validate_scan
from .sensor_model import ScanCells, ScanUpdate, SensorModel, beam_ends, scan_cells

LAYERS = {
    "raw": Layer(np.float32, 0.0),  # L, log-odds
    "filtered": Layer(np.float32, 0.0),  # F = v_n (*) L, log-odds
    "observed": Layer(np.bool_, False),  # raw known
    "filtered_known": Layer(np.bool_, False),
    "raw_values": Layer(np.int8, -1),  # OccupancyGrid values of L
    "filtered_values": Layer(np.int8, -1),  # OccupancyGrid values of F
}


@dataclass(frozen=True)
class FilterConfig:
    """Which kernel v_n: ``paper`` (n_v = size) or ``exact`` (cut at 1 - exact_eps mass),
    and what the filtered map shows: ``filter_mode`` (filter_modes.FILTER_MODES)."""

    mode: str = "paper"
    size: int = 3
    sigma2: float = 0.25
    exact_eps: float = 1e-3
    filter_mode: str = "linear"

    def __post_init__(self) -> None:
        validate_filter_mode(self.filter_mode)

    def kernel(self) -> np.ndarray:
        return make_kernel(self.mode, self.size, self.sigma2, self.exact_eps)


@dataclass(frozen=True)
class OutputConfig:
    """How log-odds become OccupancyGrid values (see conversions)."""

    mode: str = "trinary"
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25

    def __post_init__(self) -> None:
        if self.mode not in OUTPUT_MODES:
            raise ValueError(f"output mode must be one of {OUTPUT_MODES}, got {self.mode!r}")
        validate_thresholds(self.occupied_thresh, self.free_thresh)


@dataclass(frozen=True)
class MapperConfig:
    """Everything that shapes the maps. Resolution in metres per cell.

    ``filter_enabled`` False keeps only the raw map: F, filtered known and the filtered
    values stay empty (used to measure what the filter costs).
    """

    resolution: float = 0.05
    sensor: SensorModel = field(default_factory=SensorModel)
    filter: FilterConfig = field(default_factory=FilterConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    clamp: bool = False
    clamp_min: float = -2.0
    clamp_max: float = 3.5
    max_cells: int = 100_000_000
    grow_chunk: int = 64
    filter_enabled: bool = True

    def __post_init__(self) -> None:
        if self.clamp and not self.clamp_min < 0.0 < self.clamp_max:
            raise ValueError(f"need clamp_min < 0 < clamp_max, got {self.clamp_min}, {self.clamp_max}")

    @property
    def gate(self) -> GateThresholds:
        """The gated mode's bounds for these thresholds, sensor and clamping (filter_modes)."""
        clamp_min = self.clamp_min if self.clamp else None
        return gate_thresholds(self.output.occupied_thresh, self.sensor.l_occ, clamp_min)


@dataclass(frozen=True)
class InsertResult:
    """What one integrated scan did: cells it observed and the box of cells it changed."""

    observed_cells: int
    changed: CellBox | None


class OnlineMapper:
    """Raw and MRF-filtered occupancy maps, updated one scan at a time."""

    def __init__(self, config: MapperConfig | None = None):
        self.config = config or MapperConfig()
        self.grid = GrowingGrid(self.config.resolution, LAYERS, self.config.max_cells, self.config.grow_chunk)
        self.kernel = self.config.filter.kernel()
        self.revision = 0  # incremented whenever any cell value may have changed
        self.use_compiled = True
        """Map with the numba kernels when the engine has them (bit-identical to numpy)."""
        self.compiled_scans = 0
        """Scans integrated by the compiled kernels (the others by the numpy engine)."""
        self._rule: UpdateRule | None = None
        self._rule_for: tuple[MapperConfig | None, np.ndarray | None] = (None, None)
        engine.kernels()  # loads them now, unless a background load was started

    # -- geometry -------------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self.grid.resolution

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
        return value_radius(self.config.filter.filter_mode, self.radius)

    # -- layers ---------------------------------------------------------------------
    @property
    def raw(self) -> np.ndarray:
        return self.grid["raw"]

    @property
    def filtered(self) -> np.ndarray:
        return self.grid["filtered"]

    @property
    def observed(self) -> np.ndarray:
        return self.grid["observed"]

    @property
    def filtered_known(self) -> np.ndarray:
        return self.grid["filtered_known"]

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

        Raises ScanRejected, leaving both maps unchanged, for a bad scan or pose or a scan
        that would grow the map past max_cells.
        """
        validate_scan(scan)
        validate_pose(laser_pose)
        beams = beam_ends(scan, laser_pose, self.config.sensor, self.resolution)
        if beams.count == 0:
            return InsertResult(0, None)
        try:
            self.grid.ensure(beams.box.dilated(self.margin))
        except MapCapacityError as error:
            raise ScanRejected(MAP_TOO_LARGE, str(error)) from None
        kernels = self._kernels()
        self.compiled_scans += kernels is not None
        cells = scan_cells(beams, self.config.sensor, kernels)
        return self._apply_cells(cells, kernels) if self._sparse else self._apply_dense(cells.dense())

    def apply_update(self, update: ScanUpdate) -> InsertResult:
        """Add one update D to L and v_n (*) D to F (the grid must already hold the update's
        box dilated by ``margin``; D is 0 where ``update.observed`` is False)."""
        cells = ScanCells.of_update(update)
        return self._apply_cells(cells, self._kernels()) if self._sparse else self._apply_dense(update)

    def _kernels(self) -> ModuleType | None:
        """The engine's compiled kernels if this mapper uses them and they are loaded."""
        return engine.kernels() if self.use_compiled else None

    @property
    def _sparse(self) -> bool:
        """Updates touch only the scan's cells (else: its whole box, by FFT)."""
        return self.kernel.size <= DIRECT_MAX_TAPS or not self.config.filter_enabled

    @property
    def rule(self) -> UpdateRule:
        """What a scan does to the layers under the current configuration and kernel
        (built again only after set_filter or set_output)."""
        config_for, kernel_for = self._rule_for
        if self._rule is None or config_for is not self.config or kernel_for is not self.kernel:
            config, output = self.config, self.config.output
            self._rule = UpdateRule(
                self.kernel,
                config.filter_enabled,
                (config.clamp_min, config.clamp_max) if config.clamp else None,
                output.mode,
                output.occupied_thresh,
                output.free_thresh,
                config.filter.filter_mode,
                config.sensor.l_occ,
            )
            self._rule_for = (self.config, self.kernel)
        return self._rule

    def _apply_cells(self, cells: ScanCells, kernels: ModuleType | None) -> InsertResult:
        rule = self.rule
        apply_cells(self.grid.layers, self.grid.box, cells, rule, kernels)
        self.revision += 1
        return InsertResult(int(cells.index.size), cells.box.dilated(self.margin))

    def _apply_dense(self, update: ScanUpdate) -> InsertResult:
        rows, cols = self.grid.slices(update.box)
        raw = self.raw[rows, cols]
        if self.config.clamp:
            clamped = np.clip(raw + update.delta, self.config.clamp_min, self.config.clamp_max)
            applied = clamped - raw
            raw[...] = clamped
        else:
            applied = update.delta
            raw += applied
        self.observed[rows, cols] |= update.observed
        wide = update.box.dilated(self.radius)
        wide_rows, wide_cols = self.grid.slices(wide)
        self.filtered[wide_rows, wide_cols] += filter_update(applied, self.kernel)
        self.filtered_known[wide_rows, wide_cols] |= dilate_known(update.observed, self.radius, pad=True)
        changed = update.box.dilated(self.margin)
        self._refresh_values(changed)
        self.revision += 1
        return InsertResult(int(np.count_nonzero(update.observed)), changed)

    def set_filter(self, filter_config: FilterConfig) -> None:
        """Use another kernel: F is recomputed from L in one pass (F == v_n (*) L); with
        only another filter mode, F is kept and the filtered values are recomputed.

        Raises ValueError (bad parameters) or MapCapacityError, changing nothing.
        """
        kernel = filter_config.kernel()
        observed_box = self._observed_box()
        margin = value_radius(filter_config.filter_mode, kernel.shape[0] // 2)
        if observed_box is not None:
            self.grid.ensure(observed_box.dilated(margin))
        same_kernel = replace(filter_config, filter_mode=self.config.filter.filter_mode) == self.config.filter
        self.kernel = kernel
        self.config = replace(self.config, filter=filter_config)
        if not self.config.filter_enabled:
            return
        if not same_kernel:
            self.grid["filtered"][...] = filter_map(self.raw, kernel)
            self.grid["filtered_known"][...] = dilate_known(self.observed, self.radius, pad=False)
        self._refresh_values(self.grid.box)
        self.revision += 1

    def set_output(self, output: OutputConfig) -> None:
        """Use another OccupancyGrid value mapping; all values are recomputed."""
        self.config = replace(self.config, output=output)
        self._refresh_values(self.grid.box)
        self.revision += 1

    def reset(self) -> None:
        """Forget every observation (the map keeps its extent)."""
        self.grid.clear()
        self.revision += 1

    def restore(self, box: CellBox, layers: dict[str, np.ndarray]) -> None:
        """Replace the map by saved layers (state.py): ``raw``, ``filtered``, ``observed``
        and ``filtered_known`` over ``box`` (global cell indices), each shaped (rows, cols)
        of the box; the OccupancyGrid values are recomputed from them. The mapper takes the
        arrays over (copied only if of another dtype or not C-contiguous).

        Raises ValueError (a layer missing or of another shape) or MapCapacityError,
        changing nothing.
        """
        shape = (box.y1 - box.y0, box.x1 - box.x0)
        if box.cells > self.config.max_cells:
            raise MapCapacityError(
                f"the saved map has {box.cells} cells (max_cells is {self.config.max_cells})"
            )
        names = ("raw", "filtered", "observed", "filtered_known")
        if any(name not in layers or np.shape(layers[name]) != shape for name in names):
            raise ValueError(f"need the layers {', '.join(names)}, each shaped {shape}")
        previous = (self.grid.box, self.grid.layers)
        self.grid.box = box
        self.grid.layers = {
            name: np.ascontiguousarray(layers[name], dtype=spec.dtype)
            if name in names
            else np.full(shape, spec.fill, dtype=spec.dtype)
            for name, spec in LAYERS.items()
        }
        observed_box = self._observed_box()
        try:  # a mode that reads beyond the kernel (edge) needs its margin around the cells
            if observed_box is not None and self.margin > self.radius:
                self.grid.ensure(observed_box.dilated(self.margin))
        except MapCapacityError:
            self.grid.box, self.grid.layers = previous
            raise
        self._refresh_values(self.grid.box)
        self.revision += 1

    def published_log_odds(self, box: CellBox | None = None) -> np.ndarray:
        """The log-odds behind ``filtered_values`` over ``box`` (default: the whole map):
        F in the linear filter mode, else that mode's map (filter_modes)."""
        grid = self.grid.box
        box = grid if box is None else box
        wide = box.dilated(self.margin)  # what G depends on (value_radius); beyond the grid: unobserved
        outer = CellBox(
            max(wide.x0, grid.x0), max(wide.y0, grid.y0), min(wide.x1, grid.x1), min(wide.y1, grid.y1)
        )
        rows, cols = self.grid.slices(outer)
        published = published_log_odds(
            self.config.filter.filter_mode,
            self.raw[rows, cols],
            self.filtered[rows, cols],
            self.observed[rows, cols],
            self.config.gate,
            kernel=self.kernel,
        )
        return published[box.y0 - outer.y0 : box.y1 - outer.y0, box.x0 - outer.x0 : box.x1 - outer.x0]

    # -- internals ------------------------------------------------------------------
    def _refresh_values(self, box: CellBox) -> None:
        rows, cols = self.grid.slices(box)
        out = self.config.output
        for log_odds, known, values in (
            (self.raw[rows, cols], "observed", "raw_values"),
            (self.published_log_odds(box), "filtered_known", "filtered_values"),
        ):
            self.grid[values][rows, cols] = occupancy_values(
                log_odds,
                self.grid[known][rows, cols],
                out.mode,
                out.occupied_thresh,
                out.free_thresh,
            )

    def _observed_box(self) -> CellBox | None:
        observed = self.observed
        if not observed.any():
            return None
        ys = np.flatnonzero(observed.any(axis=1))
        xs = np.flatnonzero(observed.any(axis=0))
        x0, y0 = self.grid.box.x0, self.grid.box.y0
        return CellBox(x0 + int(xs[0]), y0 + int(ys[0]), x0 + int(xs[-1]) + 1, y0 + int(ys[-1]) + 1)
