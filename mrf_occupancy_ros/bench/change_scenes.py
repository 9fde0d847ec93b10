"""The simulated scenes of ``mrf_bench`` item 8 (bench.changes): the changing room and
the people corridor of sim.changes, scanned once by the room's 1081-beam lidar at
SCAN_RATE, each scan measured in the world as it is at its time, so that every mode is fed
the same beams. Times are seconds from the scene's start; poses are the laser's, in metres
and radians in the world frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.scan import LaserScan, Pose2D
from ..sim.changes import ChangingWorld, changing_room, people_corridor
from ..sim.lidar import ROOM_LIDAR, Lidar, measure, true_ranges
from ..sim.worlds import Trajectory

SCAN_RATE = 10.0
"""Hz of the simulated scans."""
SCANS_AFTER = 40
"""Scans simulated after a change (the window in which it must show)."""
HISTORY_CYCLE = 600
"""Scans of history simulated (longer histories repeat them)."""
PEOPLE_DURATION = 60.0
"""Seconds of the people corridor scenario (its walkers are gone by 80 % of it)."""
PEOPLE_SETTLE_SCANS = 20
"""Scans after the last walker has gone at which people's traces are counted."""


@dataclass(frozen=True)
class Recording:
    """Simulated scans of a changing world: times (s), laser poses and ranges."""

    world: ChangingWorld
    times: np.ndarray
    poses: list[Pose2D]
    ranges: np.ndarray  # (scans, beams) float32
    lidar: Lidar

    def scan(self, i: int) -> LaserScan:
        return self._scan(self.ranges[i])

    def true_scan(self, i: int) -> LaserScan:
        """Scan ``i`` without noise, in the static world (what an object's cells are: its
        surface, where it stands; everything, where it left)."""
        pose = self.poses[i]
        world = self.world.static_at(float(self.times[i]))
        return self._scan(true_ranges(self.lidar, world, pose.x, pose.y, pose.yaw).astype(np.float32))

    def _scan(self, ranges: np.ndarray) -> LaserScan:
        lidar = self.lidar
        last = lidar.angle_min + lidar.angle_increment * (lidar.count - 1)
        return LaserScan(
            ranges, lidar.angle_min, last, lidar.angle_increment, lidar.range_min, lidar.range_max
        )


def record(world: ChangingWorld, trajectory: Trajectory, times: np.ndarray, seed: int = 0) -> Recording:
    """Scans at ``times`` (s), each measured in the world as it is then."""
    rng = np.random.default_rng(seed)
    x, y, yaw = trajectory.pose_at(times)
    poses = [Pose2D(float(a), float(b), float(c)) for a, b, c in zip(x, y, yaw, strict=True)]
    ranges = np.stack(
        [measure(ROOM_LIDAR, world.at(t), p.x, p.y, p.yaw, rng) for t, p in zip(times, poses, strict=True)]
    )
    return Recording(world, times, poses, ranges, ROOM_LIDAR)


def room_recording(history: int) -> Recording:
    """The changing room with its change after ``history`` scans, and SCANS_AFTER scans
    after it. Histories longer than HISTORY_CYCLE repeat its HISTORY_CYCLE scans, ending
    with its last (the robot paces the same line; the evidence grows as it would,
    simulated once), so the scans after the change are the same whatever the history."""
    simulated = min(history, HISTORY_CYCLE)
    change_time = 0.05 + (simulated - 0.5) / SCAN_RATE
    world, trajectory = changing_room(
        change_time=change_time, duration=change_time + SCANS_AFTER / SCAN_RATE + 1
    )
    before = 0.05 + np.arange(simulated) / SCAN_RATE
    after = change_time + (0.5 + np.arange(SCANS_AFTER)) / SCAN_RATE
    scans = record(world, trajectory, np.concatenate([before, after]))
    order = np.concatenate([(np.arange(history) - history) % simulated, simulated + np.arange(SCANS_AFTER)])
    times = scans.times[order]  # each repeated scan keeps the world time it was measured at
    return Recording(world, times, [scans.poses[i] for i in order], scans.ranges[order], scans.lidar)


def people_recording(duration: float = PEOPLE_DURATION) -> Recording:
    """Scans of the people corridor until PEOPLE_SETTLE_SCANS after the last walker has gone."""
    world, trajectory = people_corridor(duration)
    scans = int((world.walkers_gone_at() - 0.05) * SCAN_RATE) + 1 + PEOPLE_SETTLE_SCANS
    return record(world, trajectory, 0.05 + np.arange(scans) / SCAN_RATE)
