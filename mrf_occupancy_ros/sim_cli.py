"""``mrf_sim``: simulate a robot mapping a world and record it as a rosbag2.

    mrf_sim WORLD OUT [--storage mcap|sqlite3] [--seed N] [--pose-type pose|odom]

Topics: ``/scan`` (sensor_msgs/LaserScan, frame ``laser``, the laser at the base origin),
``/pose`` (geometry_msgs/PoseStamped of the base in ``map``) or, with ``--pose-type
odom``, ``/odom`` (nav_msgs/Odometry, frame ``map``, child ``base_link``), and
``/ground_truth`` (nav_msgs/OccupancyGrid of the world, once, offered transient_local).
Poses come at a higher rate than scans, with their own phase and jitter, as on a robot;
every stamp is bag time (nonzero) and the log time equals the stamp. The same world,
seed and options give the same messages.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bag_io import BagError, BagWriter
from .lidar_sim import CORRIDOR_LIDAR, OFFICE_LIDAR, Lidar, measure
from .worlds import Trajectory, World, corridor, office

START_NS = 1_700_000_000 * 1_000_000_000
"""Bag time of the trajectory's start (2023-11-14T22:13:20Z)."""
LEAD_TIME = 0.25
"""Seconds of poses before the first scan and after the last one."""
NS = 1_000_000_000


@dataclass(frozen=True)
class Scenario:
    """A world, its trajectory's sensor and the message rates (Hz)."""

    build: Callable[[], tuple[World, Trajectory]]
    lidar: Lidar
    scan_rate: float
    pose_rate: float


SCENARIOS = {
    "corridor": Scenario(corridor, CORRIDOR_LIDAR, scan_rate=5.0, pose_rate=20.0),
    "office": Scenario(office, OFFICE_LIDAR, scan_rate=10.0, pose_rate=30.0),
}


@dataclass(frozen=True)
class SimulationResult:
    path: Path
    scans: int
    poses: int
    duration: float


def event_times(
    scenario: Scenario, duration: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Scan and pose times (s from the trajectory start): scans on a jittered clock from
    0.05 s; poses on their own clock, phase-shifted and jittered, covering every scan."""
    scan_period, pose_period = 1.0 / scenario.scan_rate, 1.0 / scenario.pose_rate
    scans = 0.05 + scan_period * np.arange(int((duration - 0.05) / scan_period) + 1)
    scans = scans + rng.uniform(-0.002, 0.002, scans.size)
    count = int((duration + 2 * LEAD_TIME) / pose_period) + 1
    poses = -LEAD_TIME + 0.37 * pose_period + pose_period * np.arange(count)
    poses = poses + rng.uniform(-0.1, 0.1, poses.size) * pose_period
    return scans, poses


def simulate(
    world_name: str, out: str | Path, storage: str = "mcap", seed: int = 1, pose_type: str = "pose"
) -> SimulationResult:
    """Write the bag of ``world_name`` to the new directory ``out``; raises BagError."""
    scenario = SCENARIOS[world_name]
    world, trajectory = scenario.build()
    rng = np.random.default_rng(seed)
    scan_times, pose_times = event_times(scenario, trajectory.duration, rng)
    custom = {"mrf_sim": f"world={world_name} seed={seed} pose_type={pose_type}"}
    pose_x, pose_y, pose_yaw = trajectory.pose_at(pose_times)
    speed, yaw_rate = trajectory.velocity_at(pose_times)
    scan_x, scan_y, scan_yaw = trajectory.pose_at(scan_times)
    events = sorted(
        [(t, 0, i) for i, t in enumerate(pose_times)] + [(t, 1, i) for i, t in enumerate(scan_times)]
    )
    lidar = scenario.lidar
    with BagWriter(out, storage, custom_data=custom) as bag:
        truth_ns = START_NS - int(2 * LEAD_TIME * NS)
        bag.write_grid("/ground_truth", truth_ns, "map", world.values(), world.resolution, world.origin)
        for t, kind, i in events:
            stamp = START_NS + round(t * NS)
            if kind == 1:
                ranges = measure(lidar, world, scan_x[i], scan_y[i], scan_yaw[i], rng)
                bag.write_scan(
                    "/scan", stamp, lidar.frame_id, ranges,
                    angle_min=lidar.angle_min, angle_increment=lidar.angle_increment,
                    range_min=lidar.range_min, range_max=lidar.range_max, scan_time=1.0 / scenario.scan_rate,
                )  # fmt: skip
            elif pose_type == "odom":
                bag.write_odometry(
                    "/odom",
                    stamp,
                    "map",
                    "base_link",
                    pose_x[i],
                    pose_y[i],
                    pose_yaw[i],
                    speed[i],
                    yaw_rate[i],
                )
            else:
                bag.write_pose("/pose", stamp, "map", pose_x[i], pose_y[i], pose_yaw[i])
    return SimulationResult(Path(out), scan_times.size, pose_times.size, trajectory.duration)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mrf_sim", description="Simulate a robot mapping a world and record it as a rosbag2."
    )
    parser.add_argument("world", choices=sorted(SCENARIOS), help="world to simulate")
    parser.add_argument("out", type=Path, help="rosbag2 directory to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (mcap)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument(
        "--pose-type", choices=("pose", "odom"), default="pose", help="/pose PoseStamped or /odom Odometry"
    )
    args = parser.parse_args(argv)
    if args.out.exists():
        print(f"mrf_sim: {args.out} exists already; not overwriting", file=sys.stderr)
        return 2
    try:
        result = simulate(args.world, args.out, args.storage, args.seed, args.pose_type)
    except BagError as error:
        print(f"mrf_sim: {error}", file=sys.stderr)
        return 2
    print(f"{result.path}: {args.world}, {result.scans} scans, {result.poses} poses, {result.duration:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
