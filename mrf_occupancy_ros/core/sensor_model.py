"""The inverse sensor model of a laser scan: which cells one scan sees free or occupied.

For each beam, cells from the laser's cell to the endpoint cell are traversed exactly
(raycast.traverse, or its compiled twin in compiled.scan_cells: the same cells, bit for
bit); cells before the endpoint are free (log-odds l_free = logit(p_miss)),
the endpoint cell is occupied (l_occ = logit(p_hit)). Within one scan a cell is updated at
most once and occupied wins (OctoMap's rule). Readings follow REP 117:

- NaN and -inf, and finite r < range_min, are skipped;
- +inf and r > range_max mean "no return": with ``clear_on_no_return`` the beam clears
  cells out to ``no_return_range`` (capped by range_max and max_range), with no endpoint;
- a hit beyond ``max_range`` is cut: cleared out to max_range, no endpoint.

Log-odds are natural logarithms: l = ln(p / (1 - p)). The paper's +-3.17 are the same
p = 0.9 / 0.1 in base 2.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import engine
from .conversions import log_odds
from .grid import CellBox
from .raycast import ray_lengths, traverse
from .scan import MAX_COORDINATE, LaserScan, Pose2D

PARALLEL_RAYS = 256
"""Beams from which a scan's rays are walked by two threads (fewer: not worth a hand-off)."""
MAX_CELLS_PER_BATCH = 1 << 21
"""Ray cells traversed per vectorised batch; bounds the memory of one huge scan."""


@dataclass(frozen=True)
class SensorModel:
    """Inverse sensor model parameters (probabilities; ranges in metres)."""

    p_hit: float = 0.9
    p_miss: float = 0.1
    clear_on_no_return: bool = False
    no_return_range: float = math.inf
    max_range: float = math.inf

    def __post_init__(self) -> None:
        if not (0.5 < self.p_hit < 1.0):
            raise ValueError(f"p_hit must be in (0.5, 1), got {self.p_hit}")
        if not (0.0 < self.p_miss < 0.5):
            raise ValueError(f"p_miss must be in (0, 0.5), got {self.p_miss}")
        if not (self.no_return_range > 0.0 and self.max_range > 0.0):
            raise ValueError("no_return_range and max_range must be > 0")

    @property
    def l_occ(self) -> float:
        return log_odds(self.p_hit)

    @property
    def l_free(self) -> float:
        return log_odds(self.p_miss)


@dataclass(frozen=True)
class BeamEnds:
    """The usable beams of a scan in continuous global cell coordinates."""

    origin: np.ndarray  # (2,) laser position, cells
    ends: np.ndarray  # (n, 2) ray end points, cells
    hit: np.ndarray  # (n,) bool: the end point is an obstacle
    box: CellBox  # every cell any ray visits

    @property
    def count(self) -> int:
        return int(self.hit.size)


@dataclass(frozen=True)
class ScanUpdate:
    """One scan's log-odds update D over ``box`` (array rows = y, cols = x)."""

    box: CellBox
    delta: np.ndarray  # float32: l_occ, l_free or 0 per cell
    observed: np.ndarray  # bool: the scan says something about the cell
    origin: np.ndarray | None = None  # (2,) the laser's position, global cells (None: not known)


@dataclass(frozen=True)
class ScanCells:
    """One scan's update D as a cell list: every cell it observed, once, ascending in the
    row-major order of ``box`` (index = row * width + col; rows = y, cols = x)."""

    box: CellBox
    index: np.ndarray  # int64 flat indices into the box
    delta: np.ndarray  # float32 D of each cell: l_occ or l_free
    origin: np.ndarray | None = None  # (2,) the laser's position, global cells (None: not known)

    @classmethod
    def of_update(cls, update: ScanUpdate) -> ScanCells:
        """The observed cells of a dense update (D must be 0 on the others)."""
        index = np.flatnonzero(update.observed)
        return cls(update.box, index, update.delta.reshape(-1)[index], update.origin)

    def dense(self) -> ScanUpdate:
        """The same update as arrays over the box."""
        shape = (self.box.y1 - self.box.y0, self.box.x1 - self.box.x0)
        delta = np.zeros(shape, dtype=np.float32)
        observed = np.zeros(shape, dtype=bool)
        delta.reshape(-1)[self.index] = self.delta
        observed.reshape(-1)[self.index] = True
        return ScanUpdate(self.box, delta, observed, self.origin)


def beam_ends(
    scan: LaserScan, pose: Pose2D, model: SensorModel, resolution: float, kernels: ModuleType | None = None
) -> BeamEnds:
    """End points of the beams that update the map, for a validated scan and pose: by the
    compiled ``kernels`` (engine.kernels()) after numpy's cos and sin of the beam angles,
    or all in numpy (None); the same floats either way. The cos and sin of every beam are
    taken, used or not, so that both engines hand numpy the same array (a SIMD loop may
    round its tail elements otherwise than its body)."""
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    angles = pose.yaw + scan.angle_min + scan.angle_increment * np.arange(ranges.size)
    cos, sin = np.cos(angles), np.sin(angles)
    cut = min(model.max_range, scan.range_max)
    if kernels is not None:
        no_return_length = min(model.no_return_range, cut) if model.clear_on_no_return else -1.0
        origin, ends, hit, box = kernels.beam_ends(
            ranges, cos, sin, pose.x, pose.y, resolution,
            scan.range_min, scan.range_max, model.max_range, no_return_length, 2.0 * MAX_COORDINATE,
        )  # fmt: skip
        return BeamEnds(origin, ends, hit, CellBox(int(box[0]), int(box[1]), int(box[2]), int(box[3])))
    hit = (ranges >= scan.range_min) & (ranges <= scan.range_max) & (ranges <= model.max_range)
    cut_hit = (ranges >= scan.range_min) & (ranges <= scan.range_max) & (ranges > model.max_range)
    no_return = (ranges == np.inf) | ((ranges > scan.range_max) & np.isfinite(ranges))
    length = np.where(hit, ranges, np.where(cut_hit, cut, 0.0))
    if model.clear_on_no_return:
        length = np.where(no_return, min(model.no_return_range, cut), length)
    used = hit | cut_hit | (no_return & model.clear_on_no_return)
    # Beyond MAX_COORDINATE a beam cannot fit any map; capping keeps the cell cast finite.
    length = np.minimum(length[used], 2.0 * MAX_COORDINATE)
    hit = hit[used]
    origin = np.array([pose.x, pose.y]) / resolution
    ends = origin + (length / resolution)[:, None] * np.stack([cos[used], sin[used]], axis=1)
    cells = np.floor(np.vstack([ends, origin[None, :]])).astype(np.int64)
    lo, hi = cells.min(axis=0), cells.max(axis=0) + 1
    return BeamEnds(origin, ends, hit, CellBox(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])))


def rasterize(beams: BeamEnds, model: SensorModel) -> ScanUpdate:
    """The update D of a scan: free along each ray, occupied at hit end points."""
    box = beams.box
    rows, cols = box.y1 - box.y0, box.x1 - box.x0
    free = np.zeros(rows * cols, dtype=bool)
    occupied = np.zeros(rows * cols, dtype=bool)
    lengths = ray_lengths(beams.origin, beams.ends)
    for batch in _batches(lengths):
        rays = traverse(beams.origin, beams.ends[batch])
        flat = (rays.y - box.y0) * cols + (rays.x - box.x0)
        free[flat] = True
        occupied[flat[rays.last[beams.hit[batch]]]] = True
    delta = np.zeros(rows * cols, dtype=np.float32)
    delta[free] = model.l_free
    delta[occupied] = model.l_occ  # occupied wins
    return ScanUpdate(box, delta.reshape(rows, cols), free.reshape(rows, cols), beams.origin)


def scan_cells(beams: BeamEnds, model: SensorModel, kernels: ModuleType | None = None) -> ScanCells:
    """The update D of a scan as a cell list: what rasterize gives, cell for cell and bit for
    bit, by the compiled ``kernels`` (engine.kernels()) or, None, by rasterize itself. With
    the kernels, a scan of PARALLEL_RAYS beams or more is walked in two halves at once (the
    engine's helper thread takes one), into bitmaps of their own, then merged."""
    if kernels is None:
        return ScanCells.of_update(rasterize(beams, model))
    box = beams.box
    width, height, count = box.x1 - box.x0, box.y1 - box.y0, beams.count
    helper = engine.helper() if count >= PARALLEL_RAYS else None
    if helper is None:
        index, occupied = kernels.scan_cells(
            beams.origin, beams.ends, beams.hit, box.x0, box.y0, width, height
        )
    else:
        words = (width * height + 63) >> 6
        bitmaps = [np.zeros(words, dtype=np.uint64) for _ in range(4)]
        rays = (beams.origin, beams.ends, beams.hit)
        half = count // 2
        other = helper.submit(kernels.walk_rays, *rays, half, count, box.x0, box.y0, width, *bitmaps[2:])
        kernels.walk_rays(*rays, 0, half, box.x0, box.y0, width, *bitmaps[:2])
        other.result()
        index, occupied = kernels.merged_cells(*bitmaps)
    delta = np.where(occupied, np.float32(model.l_occ), np.float32(model.l_free))
    return ScanCells(box, index, delta, beams.origin)


def _batches(lengths: np.ndarray) -> list[slice]:
    """Consecutive beam slices whose ray cells add up to about MAX_CELLS_PER_BATCH each."""
    group = (np.cumsum(lengths) - 1) // MAX_CELLS_PER_BATCH
    edges = [0, *(np.flatnonzero(np.diff(group)) + 1).tolist(), int(lengths.size)]
    return [slice(a, b) for a, b in itertools.pairwise(edges) if b > a]
