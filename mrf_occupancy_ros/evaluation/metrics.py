"""Map quality against a ground-truth grid, over the cells the robot could observe.

The observable cells are those a noise-free copy of the robot's laser, with the same
beams from the same poses, would see: every cell a ray crosses up to and including the
first occupied one (``cast_rays``), within the sensor's range. The first occupied cells
are the wall surface the laser can see. With a map's OccupancyGrid values (100 occupied,
0 free, -1 unknown) and occupancy probabilities, aligned to the truth grid:

- speckle rate: share of observable true-free cells at least 2 cells (Chebyshev) from any
  occupied cell that the map classifies occupied (noise in free space);
- false occupied rate: share of all observable true-free cells classified occupied (the
  speckle rate without the distance to the walls: noise next to walls counts too);
- free recall: share of observable true-free cells classified free;
- wall recall: share of visible wall-surface cells classified occupied;
- wall recall within one cell: share of visible wall-surface cells that are, or have an
  occupied 8-neighbour in the truth that is, classified occupied (a wall drawn one cell
  deeper than its surface still counts);
- Brier score: mean squared error of the occupancy probability against the truth (0 or 1)
  over all observable cells (0.25 for a map that knows nothing).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from ..core.scan import Pose2D
from .truth import World, cast_rays, truth_from_grid


@dataclass(frozen=True)
class ScanView:
    """Where a scan was taken and which beams it has: the laser pose in the map frame, the
    beam angles relative to the laser heading (rad) and how far the beams reach (m)."""

    pose: Pose2D
    angles: np.ndarray
    reach: float


@dataclass(frozen=True)
class Visibility:
    """Observable cells of the truth grid: free ones crossed by rays, and hit surfaces."""

    free: np.ndarray
    surface: np.ndarray

    @property
    def observable(self) -> np.ndarray:
        return self.free | self.surface


@dataclass(frozen=True)
class MapMetrics:
    speckle_rate: float
    false_occupied_rate: float
    free_recall: float
    wall_recall: float
    wall_recall_1cell: float
    brier: float
    far_free_cells: int
    free_cells: int
    surface_cells: int
    observable_cells: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def truth_values(
    truth: World, shape: tuple[int, int], resolution: float, origin: tuple[float, float]
) -> np.ndarray:
    """The truth as OccupancyGrid values (100 / 0, -1 outside it) on a map's lattice: ``shape``
    cells of ``resolution`` m from ``origin`` (m, the map frame)."""
    window = truth_from_grid(np.zeros(shape), resolution, origin)
    values = np.where(truth.occupied, 100, 0).astype(np.int8)
    return align(values, truth.origin, truth.resolution, window, -1)


def visibility(truth: World, views: Iterable[ScanView]) -> Visibility:
    """The cells a noise-free laser would observe from every view."""
    free = np.zeros(truth.shape, dtype=bool)
    surface = np.zeros(truth.shape, dtype=bool)
    for view in views:
        hits = cast_rays(truth, view.pose.x, view.pose.y, view.pose.yaw + view.angles, view.reach)
        offsets = hits.cells.offsets
        stop = np.where(hits.first_hit >= 0, hits.first_hit, offsets[1:])  # cells before it are free
        ray = np.repeat(np.arange(stop.size), np.diff(offsets))
        crossed = hits.inside & (np.arange(offsets[-1]) < stop[ray])
        ends = hits.first_hit[hits.first_hit >= 0]
        free[hits.cells.y[crossed], hits.cells.x[crossed]] = True
        surface[hits.cells.y[ends], hits.cells.x[ends]] = True
    return Visibility(free, surface)


def align(
    array: np.ndarray, origin: tuple[float, float], resolution: float, truth: World, fill: float
) -> np.ndarray:
    """``array`` (row 0 = lowest y, cell [0, 0] corner at ``origin``) on the truth's grid.

    Raises ValueError unless both grids share the cell size and lattice.
    """
    if not np.isclose(resolution, truth.resolution, rtol=1e-6, atol=0.0):
        raise ValueError(
            f"map resolution {resolution} m differs from the ground truth's {truth.resolution} m"
        )
    shift = (np.asarray(origin) - np.asarray(truth.origin)) / truth.resolution
    if not np.allclose(shift, np.round(shift), atol=1e-3):
        raise ValueError("map and ground truth cells are not on the same lattice")
    col0, row0 = (int(v) for v in np.round(shift))
    out = np.full(truth.shape, fill, dtype=np.result_type(array.dtype, np.asarray(fill).dtype))
    rows, cols = array.shape
    r0, c0 = max(row0, 0), max(col0, 0)
    r1, c1 = min(row0 + rows, truth.shape[0]), min(col0 + cols, truth.shape[1])
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = array[r0 - row0 : r1 - row0, c0 - col0 : c1 - col0]
    return out


def map_metrics(values: np.ndarray, probability: np.ndarray, truth: World, seen: Visibility) -> MapMetrics:
    """Metrics of one map (values and probabilities already aligned to the truth grid)."""
    import scipy.ndimage  # on first use: a slow import

    near_wall = scipy.ndimage.binary_dilation(truth.occupied, structure=np.ones((3, 3), dtype=bool))
    far_free = seen.free & ~near_wall
    observable = seen.observable
    target = truth.occupied.astype(np.float64)
    wall_marked = (values == 100) & truth.occupied
    wall_near = scipy.ndimage.binary_dilation(wall_marked, structure=np.ones((3, 3), dtype=bool))
    return MapMetrics(
        speckle_rate=_share(values[far_free] == 100),
        false_occupied_rate=_share(values[seen.free] == 100),
        free_recall=_share(values[seen.free] == 0),
        wall_recall=_share(values[seen.surface] == 100),
        wall_recall_1cell=_share(wall_near[seen.surface]),
        brier=float(np.mean((probability[observable] - target[observable]) ** 2))
        if observable.any()
        else 0.0,
        far_free_cells=int(far_free.sum()),
        free_cells=int(seen.free.sum()),
        surface_cells=int(seen.surface.sum()),
        observable_cells=int(observable.sum()),
    )


def _share(flags: np.ndarray) -> float:
    return float(flags.mean()) if flags.size else 0.0
