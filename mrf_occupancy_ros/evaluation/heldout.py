"""Held-out beam agreement: how well a map predicts what the laser will see next.

The map is built from all scans but every k-th (``HOLDOUT_EVERY``); each held-out scan's
returns below its range_max (and the mapper's max_range) are then asked of it, beam by
beam, along the exact traversal the mapper itself uses (raycast.traverse):

- hit rate: share of end cells the map calls occupied; with slack: of end cells that are,
  or have an 8-neighbour that is, called occupied;
- blocked rate: share of the cells each beam crosses, each once per beam, from the laser's
  cell to the third cell before its end cell (the ``END_TOLERANCE`` = 2 cells just before
  the end are left out: range noise), that the map calls occupied (a beam went through
  them: calling them occupied would stop a planner where the laser passed);
- unknown rate: share of those crossed cells the map calls unknown;
- log-loss and Brier score of those observations (end cell occupied, crossed cells free)
  under the map's probabilities: value / 100 of a scale-mode map, 0.5 for unknown cells,
  clipped to [CLIP, 1 - CLIP] (half the OccupancyGrid's 1 % step) for the log-loss.

A cell is called occupied when its OccupancyGrid value is at least 100 * occupied_thresh,
free when at most 100 * free_thresh (0 <= value), unknown otherwise (-1, or in between for a
scale-mode map): what map_server makes of the map. Cells outside the map are unknown.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..core.raycast import traverse
from ..core.scan import LaserScan, Pose2D

HOLDOUT_EVERY = 10
CLIP = 0.005
END_TOLERANCE = 2
"""Cells just before a beam's end cell that are not asked (neither crossed nor hit)."""
SLACK_OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]


@dataclass(frozen=True)
class HeldOutScan:
    """A scan kept out of the map, with the pose of its laser in the map frame."""

    scan: LaserScan
    pose: Pose2D


@dataclass(frozen=True)
class Beams:
    """The held-out beams as cells of the global lattice: each beam's end cell, and the
    cells it crosses before it (up to END_TOLERANCE + 1 cells before the end), by beam."""

    end_cells: np.ndarray  # (n, 2) int64: x, y
    crossed_cells: np.ndarray  # (m, 2) int64
    crossed_beam: np.ndarray  # (m,) the beam of each crossed cell


@dataclass(frozen=True)
class BeamAgreement:
    beams: int
    hit_rate: float
    hit_rate_slack: float
    crossed_cells: int
    blocked_rate: float
    unknown_rate: float
    log_loss: float
    brier: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def held_out_beams(scans: list[HeldOutScan], resolution: float, max_range: float = np.inf) -> Beams:
    """The cells of every return of ``scans`` below range_max and ``max_range`` (m)."""
    ends, crossed, owner = [], [], []
    beam_count = 0
    for item in scans:
        scan, pose = item.scan, item.pose
        ranges = scan.ranges.astype(np.float64)
        angles = pose.yaw + scan.angle_min + scan.angle_increment * np.arange(ranges.size)
        reach = min(scan.range_max, max_range)
        returns = np.isfinite(ranges) & (ranges >= scan.range_min) & (ranges < reach)
        if not returns.any():
            continue
        r, a = ranges[returns], angles[returns]
        start = np.array([pose.x, pose.y]) / resolution
        stop = start + np.stack([r * np.cos(a), r * np.sin(a)], axis=1) / resolution
        cells = traverse(start, stop)
        lengths = np.diff(cells.offsets)
        ray = np.repeat(np.arange(lengths.size), lengths)
        position = np.arange(cells.x.size) - cells.offsets[ray]
        before_end = position < lengths[ray] - 1 - END_TOLERANCE
        ends.append(np.stack([cells.x[cells.last], cells.y[cells.last]], axis=1))
        crossed.append(np.stack([cells.x[before_end], cells.y[before_end]], axis=1))
        owner.append(ray[before_end] + beam_count)
        beam_count += lengths.size
    if not ends:
        empty = np.zeros((0, 2), dtype=np.int64)
        return Beams(empty, empty, np.zeros(0, dtype=np.int64))
    return Beams(np.concatenate(ends), np.concatenate(crossed), np.concatenate(owner))


def beam_agreement(
    values: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    beams: Beams,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> BeamAgreement:
    """How the OccupancyGrid ``values`` (row 0 = lowest y, cell [0, 0]'s corner at
    ``origin``) agree with the held-out ``beams``."""
    x0, y0 = round(origin[0] / resolution), round(origin[1] / resolution)

    def lookup(cells: np.ndarray) -> np.ndarray:
        """The values at global cells; -1 outside the map."""
        cols, rows = cells[:, 0] - x0, cells[:, 1] - y0
        inside = (rows >= 0) & (rows < values.shape[0]) & (cols >= 0) & (cols < values.shape[1])
        found = np.full(cells.shape[0], -1, dtype=np.int16)
        found[inside] = values[rows[inside], cols[inside]]
        return found

    def occupied(found: np.ndarray) -> np.ndarray:
        return found >= 100.0 * occupied_thresh

    def probability(found: np.ndarray) -> np.ndarray:
        return np.where(found >= 0, found / 100.0, 0.5)

    end = lookup(beams.end_cells)
    crossed = lookup(beams.crossed_cells)
    slack = np.zeros(end.size, dtype=bool)
    for dy, dx in SLACK_OFFSETS:
        slack |= occupied(lookup(beams.end_cells + np.array([dx, dy])))
    unknown = (crossed < 0) | ((crossed > 100.0 * free_thresh) & ~occupied(crossed))
    p = np.concatenate([probability(end), probability(crossed)])
    y = np.concatenate([np.ones(end.size), np.zeros(crossed.size)])
    clipped = np.clip(p, CLIP, 1.0 - CLIP)
    log_loss = -np.mean(y * np.log(clipped) + (1.0 - y) * np.log(1.0 - clipped)) if p.size else np.nan
    return BeamAgreement(
        beams=int(end.size),
        hit_rate=_share(occupied(end)),
        hit_rate_slack=_share(slack),
        crossed_cells=int(crossed.size),
        blocked_rate=_share(occupied(crossed)),
        unknown_rate=_share(unknown),
        log_loss=float(log_loss),
        brier=float(np.mean((p - y) ** 2)) if p.size else float("nan"),
    )


def _share(flags: np.ndarray) -> float:
    return float(np.mean(flags)) if flags.size else float("nan")
