"""Changing worlds (pure numpy): a ground-truth World that changes at given times, and
people walking through it.

A ChangingWorld is its ``base`` World at t = 0, the WorldChanges that set cells occupied
or free from their time on, and Walkers: people, discs that move along a path while they
are there. Times are seconds from the robot trajectory's start; positions are metres in
the map frame (the World's); masks are bool arrays of the world's shape (row 0 = lowest y).

The ground truth at time t is ``static_at(t)``: the walls and furniture as they are then,
with no people. People are not ground truth: they are in the scans (``at(t)``), but a
planner's map should not hold them, so a map is scored against the static world, and the
cells people crossed (``people_cells``) can be left out of the score.

- ``changing_room``: a 12 m x 8 m room split by a partition with a doorway, a box and a
  cabinet; at ``change_time`` the door closes, the box is taken away and the cabinet moves
  1.5 m along its wall, while the robot paces a line in view of all three.
- ``people_corridor``: a 20 m x 3 m stretch of corridor (open at both ends) that people
  walk along, beside the line a slow robot paces; the corridor itself never changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..evaluation.truth import World
from .worlds import Canvas, Trajectory, pacing, smooth_path

PEOPLE_SAMPLING = 0.02
"""Seconds between the walker positions ``people_cells`` rasterises."""


@dataclass(frozen=True)
class WorldChange:
    """At ``time`` (s from the trajectory start) the cells of ``mask`` (bool, world shape)
    become ``occupied``."""

    time: float
    mask: np.ndarray
    occupied: bool
    label: str  # e.g. "door_closed", "box_removed", "box_moved_from", "box_moved_to"


@dataclass(frozen=True)
class Walker:
    """A person: a disc of ``radius`` (m) walking along ``path`` (a sim.worlds.Trajectory,
    times from its own start) starting at ``start`` (s); absent before start and after
    start + path.duration."""

    radius: float
    path: Trajectory
    start: float

    @property
    def end(self) -> float:
        """When the walker leaves (s from the trajectory start)."""
        return self.start + self.path.duration

    def positions(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Disc centres (m, map frame) at times ``t`` (s from the trajectory start)."""
        x, y, _ = self.path.pose_at(np.asarray(t, dtype=np.float64) - self.start)
        return x, y


@dataclass(frozen=True)
class ChangingWorld:
    """A World that changes at the changes' times, with people walking through it."""

    base: World  # evaluation.truth.World at t = 0, no people
    changes: tuple[WorldChange, ...]  # sorted by time
    walkers: tuple[Walker, ...] = ()

    def __post_init__(self) -> None:
        times = [change.time for change in self.changes]
        if times != sorted(times):
            raise ValueError("the changes must be sorted by time")
        for change in self.changes:
            if change.mask.shape != self.base.shape or change.mask.dtype != bool:
                raise ValueError(f"change {change.label!r}: its mask must be bool of shape {self.base.shape}")

    def static_at(self, t: float) -> World:
        """The base with every change of time <= t (s) applied, no people."""
        applied = [change for change in self.changes if change.time <= t]
        if not applied:
            return self.base
        occupied = self.base.occupied.copy()
        for change in applied:
            occupied[change.mask] = change.occupied
        return World(self.base.name, occupied, self.base.resolution, self.base.origin)

    def at(self, t: float) -> World:
        """``static_at(t)`` plus the discs of the walkers present at t (s): what a lidar sees."""
        static = self.static_at(t)
        present = [walker for walker in self.walkers if walker.start <= t <= walker.end]
        if not present:
            return static
        occupied = static.occupied.copy()
        for walker in present:
            occupied |= self._discs(*walker.positions(np.array([t])), walker.radius)
        return World(static.name, occupied, static.resolution, static.origin)

    def change_times(self) -> tuple[float, ...]:
        """The sorted distinct times (s) of the changes."""
        return tuple(sorted({change.time for change in self.changes}))

    def people_cells(self, t0: float, t1: float) -> np.ndarray:
        """Bool mask of the cells any walker's disc covered at some time in [t0, t1] (s),
        from its positions every PEOPLE_SAMPLING s (and at both ends of its stay)."""
        covered = np.zeros(self.base.shape, dtype=bool)
        for walker in self.walkers:
            low, high = max(t0, walker.start), min(t1, walker.end)
            if low > high:
                continue
            times = np.linspace(low, high, math.ceil((high - low) / PEOPLE_SAMPLING) + 1)
            covered |= self._discs(*walker.positions(times), walker.radius)
        return covered

    def walkers_gone_at(self) -> float:
        """When the last walker leaves (s from the trajectory start); 0 if there are none."""
        return max((walker.end for walker in self.walkers), default=0.0)

    def _discs(self, x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
        """Bool mask of the cells whose centres lie within ``radius`` (m) of any of the
        points (x, y) (m, map frame); the parts of discs outside the grid are cut off."""
        resolution, (origin_x, origin_y) = self.base.resolution, self.base.origin
        reach = np.arange(-math.ceil(radius / resolution) - 1, math.ceil(radius / resolution) + 2)
        cols = np.floor((x - origin_x) / resolution).astype(np.int64)[:, None, None] + reach[None, None, :]
        rows = np.floor((y - origin_y) / resolution).astype(np.int64)[:, None, None] + reach[None, :, None]
        dx = origin_x + (cols + 0.5) * resolution - x[:, None, None]
        dy = origin_y + (rows + 0.5) * resolution - y[:, None, None]
        height, width = self.base.shape
        inside = (np.hypot(dx, dy) <= radius) & (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
        rows, cols = np.broadcast_arrays(rows, cols)
        mask = np.zeros(self.base.shape, dtype=bool)
        mask[rows[inside], cols[inside]] = True
        return mask


CELL = 0.05
OUTER = 0.10  # outer wall thickness (m): two cells
ROOM_SIZE = (12.0, 8.0)
PARTITION_X = 8.0  # the partition wall's west face (m); it is two cells thick
DOORWAY_Y = (3.55, 4.45)  # the doorway in it, 0.9 m
BOX = (3.2, 3.7, 3.8, 4.3)  # x0, y0, x1, y1 (m): 0.6 m x 0.6 m, free-standing
CABINET = (1.5, 7.4, 2.7, 7.9)  # 1.2 m x 0.5 m against the north wall
CABINET_MOVE = 1.5  # metres east along the wall
ROOM_PACE = ((6.0, 1.5), (6.0, 6.5))  # the robot's line: turns facing the partition


def _rectangle(size: tuple[float, float], x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Bool mask of the cells of [x0, x1) x [y0, y1) (m) in a world of ``size`` (m)."""
    canvas = Canvas(*size, CELL)
    canvas.box(x0, y0, x1, y1)
    return canvas.occupied


def changing_room(change_time: float, duration: float) -> tuple[ChangingWorld, Trajectory]:
    """The changing room (module docstring), changing at ``change_time`` (s), and the
    robot pacing its line at 0.5 m/s (turns at 1 rad/s) for ``duration`` s."""
    if not 0.0 < change_time < duration:
        raise ValueError(f"the change time must lie within the trajectory (0 < S < {duration:g} s)")
    width, height = ROOM_SIZE
    canvas = Canvas(width, height, CELL)
    canvas.box(0.0, 0.0, width, height)
    canvas.box(OUTER, OUTER, width - OUTER, height - OUTER, False)
    canvas.box(PARTITION_X, OUTER, PARTITION_X + OUTER, height - OUTER)
    doorway = (PARTITION_X, DOORWAY_Y[0], PARTITION_X + OUTER, DOORWAY_Y[1])
    canvas.box(*doorway, False)
    canvas.box(0.1, 2.0, 0.5, 3.5)  # a shelf on the west wall, never moved
    canvas.box(*BOX)
    canvas.box(*CABINET)
    x0, y0, x1, y1 = CABINET
    was = _rectangle(ROOM_SIZE, *CABINET)
    now = _rectangle(ROOM_SIZE, x0 + CABINET_MOVE, y0, x1 + CABINET_MOVE, y1)
    changes = (
        WorldChange(change_time, _rectangle(ROOM_SIZE, *doorway), True, "door_closed"),
        WorldChange(change_time, _rectangle(ROOM_SIZE, *BOX), False, "box_removed"),
        WorldChange(change_time, was & ~now, False, "box_moved_from"),
        WorldChange(change_time, now & ~was, True, "box_moved_to"),
    )
    world = ChangingWorld(World("changing_room", canvas.occupied, CELL, (0.0, 0.0)), changes)
    return world, pacing(*ROOM_PACE, duration, speed=0.5, turn_rate=1.0)


CORRIDOR_SIZE = (20.0, 3.0)  # walls along y = 0 and y = 3, two cells thick; open ends
CORRIDOR_PACE = ((12.0, 0.75), (8.0, 0.75))  # the robot's line: turns facing the people
LANES = (1.75, 2.4)  # walkers' y (m): eastbound, westbound; discs >= 0.5 m off the robot's line
PERSON_RADIUS = 0.25
WALKING_SPEED = (1.0, 1.5)  # m/s
GONE_BY = 0.8  # share of the duration by which every walker has left


def people_corridor(duration: float, walkers: int = 6, seed: int = 0) -> tuple[ChangingWorld, Trajectory]:
    """The people corridor (module docstring) for ``duration`` s: ``walkers`` people enter
    at one end at staggered times within the first half of it and walk to the other end
    at 1.0-1.5 m/s, the earlier ones faster (so none catches up with another in its lane),
    all gone by GONE_BY x duration; the robot paces its line at 0.2 m/s (turns at 0.5 rad/s).
    ``seed`` draws the walkers' directions, speeds and start times."""
    width, height = CORRIDOR_SIZE
    walk = width + 2.0 * PERSON_RADIUS  # from just outside one end to just outside the other
    window = min(duration / 2.0, GONE_BY * duration - walk / WALKING_SPEED[0])
    if window <= 0.0:
        shortest = walk / WALKING_SPEED[0] / GONE_BY
        raise ValueError(f"the walkers need a duration over {shortest:.1f} s, got {duration:g} s")
    rng = np.random.default_rng(seed)
    eastbound = rng.random(walkers) < 0.5
    speeds = np.sort(rng.uniform(*WALKING_SPEED, walkers))[::-1]
    starts = window * (np.arange(walkers) + rng.uniform(0.0, 0.5, walkers)) / walkers
    people = []
    for east, speed, start in zip(eastbound, speeds, starts, strict=True):
        lane = LANES[0] if east else LANES[1]
        ends = [(-PERSON_RADIUS, lane), (width + PERSON_RADIUS, lane)]
        path = smooth_path(ends if east else ends[::-1], speed=float(speed))
        people.append(Walker(PERSON_RADIUS, path, float(start)))
    canvas = Canvas(width, height, CELL)
    canvas.box(0.0, 0.0, width, height)
    canvas.box(0.0, OUTER, width, height - OUTER, False)
    world = ChangingWorld(World("people_corridor", canvas.occupied, CELL, (0.0, 0.0)), (), tuple(people))
    return world, pacing(*CORRIDOR_PACE, duration, speed=0.2, turn_rate=0.5)
