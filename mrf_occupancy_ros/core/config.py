"""What shapes the maps, checked once when built: the filter, the OccupancyGrid values and
the mapper. Resolution in metres per cell; thresholds are probabilities; clamp bounds and
sensor terms are log-odds. Mode fields accept their parameter strings and hold enum members.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .conversions import validate_thresholds
from .kernel import make_kernel
from .modes import Engine, FilterMode, KernelMode, Mode, OutputMode
from .sensor_model import SensorModel

MAX_CHANGE_SCANS = 100
"""Largest change_scans: contradiction counts are kept in a uint8 layer."""


def _set_mode(config: object, name: str, kind: type[Mode]) -> None:
    """Store field ``name`` of a frozen dataclass as a member of ``kind`` (ValueError if none)."""
    object.__setattr__(config, name, kind.of(getattr(config, name)))


@dataclass(frozen=True)
class FilterConfig:
    """Which kernel v_n: ``paper`` (n_v = size) or ``exact`` (cut at 1 - exact_eps mass),
    and what the filtered map shows (``filter_mode``, filter_modes)."""

    kernel_mode: KernelMode = KernelMode.PAPER
    size: int = 3
    sigma2: float = 0.25
    exact_eps: float = 1e-3
    filter_mode: FilterMode = FilterMode.LINEAR

    def __post_init__(self) -> None:
        _set_mode(self, "kernel_mode", KernelMode)
        _set_mode(self, "filter_mode", FilterMode)

    def kernel(self) -> np.ndarray:
        """v_n (float64, odd square); ValueError for an unusable size or sigma2."""
        return make_kernel(self.kernel_mode, self.size, self.sigma2, self.exact_eps)


@dataclass(frozen=True)
class OutputConfig:
    """How log-odds become OccupancyGrid values (conversions)."""

    output_mode: OutputMode = OutputMode.TRINARY
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25

    def __post_init__(self) -> None:
        _set_mode(self, "output_mode", OutputMode)
        validate_thresholds(self.occupied_thresh, self.free_thresh)


@dataclass(frozen=True)
class MapperConfig:
    """Everything that shapes the maps, and the engine that computes them.

    ``change_scans`` N > 0 lets the map follow a changing world (cell_update.changed_sum):
    a cell whose last N observations all contradicted L forgets what came before them.
    0 keeps every observation forever (the paper's accumulation).

    ``filter_enabled`` False keeps only the raw map: F, filtered known and the filtered
    values stay empty (used to measure what the filter costs). ``engine`` numpy keeps the
    mapper on the numpy reference even when the compiled kernels are loaded.
    """

    resolution: float = 0.05
    sensor: SensorModel = field(default_factory=SensorModel)
    filter: FilterConfig = field(default_factory=FilterConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    clamp: bool = False
    clamp_min: float = -2.0
    clamp_max: float = 3.5
    change_scans: int = 0
    max_cells: int = 100_000_000
    grow_chunk: int = 64
    filter_enabled: bool = True
    engine: Engine = Engine.NUMBA

    def __post_init__(self) -> None:
        _set_mode(self, "engine", Engine)
        if self.clamp and not self.clamp_min < 0.0 < self.clamp_max:
            raise ValueError(f"need clamp_min < 0 < clamp_max, got {self.clamp_min}, {self.clamp_max}")
        if not 0 <= self.change_scans <= MAX_CHANGE_SCANS:
            raise ValueError(f"change_scans must be in [0, {MAX_CHANGE_SCANS}], got {self.change_scans}")

    @property
    def clamp_bounds(self) -> tuple[float, float] | None:
        """(clamp_min, clamp_max) of L when clamping, else None."""
        return (self.clamp_min, self.clamp_max) if self.clamp else None

    @property
    def additive(self) -> bool:
        """Whether maps of separate scan sets add up to the map of all of them (OnlineMapper.add):
        neither clamping nor change detection, which both depend on the order of scans."""
        return not self.clamp and self.change_scans == 0
