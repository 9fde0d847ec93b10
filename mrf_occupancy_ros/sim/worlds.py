"""Ground-truth worlds and robot trajectories for the simulator (pure numpy).

A World is a boolean occupancy grid (rows = +y, cols = +x, row 0 = lowest y) with its
cell size and the map-frame position of cell [0, 0]'s lower-left corner, an integer
multiple of the cell size so the mapper's lattice and the world's coincide. A Trajectory
is the robot base's planar path, sampled densely: at constant speed along a smoothed
polyline (``smooth_path``, heading along the path), or pacing a line back and forth with
turns in place (``pacing``); ``pose_at`` interpolates it at any time.

- ``corridor``: the paper's Fig. 4 at cell scale (0.1 m cells): a corridor seven cells
  wide with an open door into a shallow room, driven straight from left to right.
- ``office``: a 16 m x 10 m floor at 0.05 m cells: a central corridor, seven rooms
  behind doors, outer and corridor walls two cells thick, partitions one cell thick,
  desks, tables, shelves, cabinets and a pillar; a tour along the corridor, around the
  meeting table of one room and into another.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..evaluation.truth import World


@dataclass(frozen=True)
class Trajectory:
    """Base poses at ``times`` (s from the start): x, y (m), yaw (rad, unwrapped)."""

    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def pose_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, yaw) at times ``t`` (s), linearly interpolated; yaw wrapped to (-pi, pi]."""
        x = np.interp(t, self.times, self.x)
        y = np.interp(t, self.times, self.y)
        yaw = np.interp(t, self.times, self.yaw)
        return x, y, np.arctan2(np.sin(yaw), np.cos(yaw))

    def velocity_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forward speed m/s, yaw rate rad/s) at times ``t``."""
        dt = np.gradient(self.times)
        speed = np.hypot(np.gradient(self.x), np.gradient(self.y)) / dt
        yaw_rate = np.gradient(self.yaw) / dt
        return np.interp(t, self.times, speed), np.interp(t, self.times, yaw_rate)


def smooth_path(waypoints: list[tuple[float, float]], speed: float, step: float = 0.005) -> Trajectory:
    """A constant-speed trajectory along the waypoints with corners rounded (Chaikin)."""
    points = np.asarray(waypoints, dtype=np.float64)
    for _ in range(4):
        q = 0.75 * points[:-1] + 0.25 * points[1:]
        r = 0.25 * points[:-1] + 0.75 * points[1:]
        middle = np.empty((2 * len(q), 2))
        middle[0::2], middle[1::2] = q, r
        points = np.vstack([points[:1], middle, points[-1:]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    samples = np.arange(0.0, arc[-1], step)
    x = np.interp(samples, arc, points[:, 0])
    y = np.interp(samples, arc, points[:, 1])
    heading = np.arctan2(np.gradient(y), np.gradient(x))
    return Trajectory(samples / speed, x, y, np.unwrap(heading))


def pacing(
    a: tuple[float, float], b: tuple[float, float], duration: float, speed: float, turn_rate: float,
    dt: float = 0.01,
) -> Trajectory:  # fmt: skip
    """Back and forth between ``a`` and ``b`` (m) for ``duration`` s: legs at ``speed`` m/s,
    turns in place at ``turn_rate`` rad/s at each end, always through the heading to the
    right of a -> b (so the yaw stays within [heading - pi, heading]). Sampled every ``dt`` s
    and at every corner (so ``pose_at`` is exact) from the phase within one back-and-forth
    period: any duration costs only its samples."""
    start, end = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    length = float(np.hypot(*(end - start)))
    direction = (end - start) / length
    leg, turn = length / speed, math.pi / turn_rate
    period = 2.0 * (leg + turn)
    laps = period * np.arange(math.ceil(duration / period))
    corners = (laps[:, None] + np.array([leg, leg + turn, 2.0 * leg + turn, period])).ravel()
    times = np.unique(np.concatenate([np.arange(0.0, duration, dt), corners[corners < duration], [duration]]))
    phase = times % period
    out = np.clip(phase, 0.0, leg)
    back = np.clip(phase - leg - turn, 0.0, leg)
    turned = np.clip(phase - leg, 0.0, turn) - np.clip(phase - 2.0 * leg - turn, 0.0, turn)
    travelled = speed * (out - back)
    heading = math.atan2(direction[1], direction[0])
    return Trajectory(
        times, start[0] + travelled * direction[0], start[1] + travelled * direction[1],
        heading - turn_rate * turned,
    )  # fmt: skip


class Canvas:
    """Paints rectangles and discs, given in metres, into a boolean grid."""

    def __init__(self, width: float, height: float, resolution: float):
        self.resolution = resolution
        self.occupied = np.zeros((round(height / resolution), round(width / resolution)), dtype=bool)

    def _index(self, value: float) -> int:
        return round(value / self.resolution)

    def box(self, x0: float, y0: float, x1: float, y1: float, value: bool = True) -> None:
        """Cells of [x0, x1) x [y0, y1) (metres, snapped to cell edges)."""
        rows = slice(self._index(y0), self._index(y1))
        cols = slice(self._index(x0), self._index(x1))
        self.occupied[rows, cols] = value

    def disc(self, cx: float, cy: float, radius: float) -> None:
        rows, cols = np.indices(self.occupied.shape)
        centre_x = (cols + 0.5) * self.resolution
        centre_y = (rows + 0.5) * self.resolution
        self.occupied |= np.hypot(centre_x - cx, centre_y - cy) <= radius


def corridor() -> tuple[World, Trajectory]:
    """Fig. 4 of the paper: corridor, open door, robot driving left to right (0.1 m cells)."""
    cell = 0.1
    canvas = Canvas(104 * cell, 18 * cell, cell)
    canvas.box(0.1, 0.2, 10.3, 1.1)  # wall band around the corridor
    canvas.box(0.2, 0.3, 10.2, 1.0, False)  # corridor: rows 3..9, cols 2..101
    canvas.box(3.9, 1.0, 5.9, 1.6)  # room walls
    canvas.box(4.0, 1.1, 5.8, 1.5, False)  # room: rows 11..14, cols 40..57
    canvas.box(4.6, 1.0, 5.2, 1.1, False)  # the open door: cols 46..51 of the top wall
    world = World("corridor", canvas.occupied, cell, (0.0, 0.0))
    return world, smooth_path([(0.4, 0.65), (9.95, 0.65)], speed=0.5)


OFFICE_WIDTH, OFFICE_HEIGHT = 16.0, 10.0
OUTER, INNER = 0.10, 0.05  # wall thickness (m): two cells, one cell
CORRIDOR_Y = (4.4, 5.6)  # corridor walls' outer faces; its free width is 1.0 m


def _office_walls(canvas: Canvas) -> None:
    w, h = OFFICE_WIDTH, OFFICE_HEIGHT
    low, high = CORRIDOR_Y
    canvas.box(0.0, 0.0, w, h)
    canvas.box(OUTER, OUTER, w - OUTER, h - OUTER, False)
    canvas.box(OUTER, low, w - OUTER, low + OUTER)  # corridor walls, two cells thick
    canvas.box(OUTER, high - OUTER, w - OUTER, high)
    for x in (4.0, 8.0, 12.0):  # partitions of the north rooms, one cell thick
        canvas.box(x, high, x + INNER, h - OUTER)
    for x in (5.5, 10.5):  # partitions of the south rooms
        canvas.box(x, OUTER, x + INNER, low)
    for x in (1.6, 5.6, 9.6, 13.6):  # doors into the north rooms, 0.9 m wide
        canvas.box(x, high - OUTER, x + 0.9, high, False)
    for x in (2.3, 7.6, 13.0):  # doors into the south rooms
        canvas.box(x, low, x + 0.9, low + OUTER, False)


def _office_furniture(canvas: Canvas) -> None:
    box, disc = canvas.box, canvas.disc
    box(0.5, 8.7, 1.9, 9.4)  # room A (north-west): two desks and a cabinet
    box(2.3, 8.7, 3.7, 9.4)
    box(0.1, 6.2, 0.5, 7.4)
    box(5.0, 7.3, 7.0, 8.3)  # room B: meeting table and four chairs
    for cx, cy in ((5.4, 7.05), (6.6, 7.05), (5.4, 8.55), (6.6, 8.55)):
        box(cx - 0.15, cy - 0.15, cx + 0.15, cy + 0.15)
    box(8.5, 9.5, 11.5, 9.9)  # room C: bookshelf, pillar, round table
    box(11.2, 6.5, 11.5, 6.8)
    disc(9.6, 7.6, 0.45)
    box(12.4, 8.8, 15.6, 9.5)  # room D: row of desks, filing cabinet
    box(15.4, 6.0, 15.9, 7.0)
    box(0.6, 0.6, 2.0, 1.3)  # room E (south-west): desks
    box(3.0, 0.6, 4.4, 1.3)
    box(4.8, 2.4, 5.5, 3.6)
    box(6.2, 1.6, 9.8, 2.4)  # room F: lab bench and a cupboard
    box(10.0, 0.1, 10.5, 0.9)
    box(14.4, 0.6, 15.6, 2.6)  # room G: sofa, round table, plant
    disc(12.2, 1.8, 0.35)
    disc(11.2, 3.7, 0.15)


def office() -> tuple[World, Trajectory]:
    """A realistic floor at 0.05 m cells and a 0.5 m/s tour of it."""
    canvas = Canvas(OFFICE_WIDTH, OFFICE_HEIGHT, 0.05)
    _office_walls(canvas)
    _office_furniture(canvas)
    world = World("office", canvas.occupied, 0.05, (0.0, 0.0))
    waypoints = [
        (0.8, 5.0), (5.5, 5.0), (6.05, 5.5), (6.05, 6.5), (4.5, 6.5), (4.5, 9.2),  # room B
        (7.5, 9.2), (7.5, 6.5), (6.05, 6.5), (6.05, 5.5), (6.6, 5.0), (12.9, 5.0),
        (13.45, 4.5), (13.45, 3.2), (12.6, 3.2),  # room G
    ]  # fmt: skip
    return world, smooth_path(waypoints, speed=0.5)


WORLDS: dict[str, Callable[[], tuple[World, Trajectory]]] = {"corridor": corridor, "office": office}
"""World builders by name."""


def minimum_clearance(world: World, trajectory: Trajectory) -> float:
    """Smallest distance (m) from the trajectory to an occupied cell centre."""
    return float(world.clearance(trajectory.x, trajectory.y).min())
