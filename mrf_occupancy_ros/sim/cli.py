"""``mrf_sim``: simulate a robot mapping a world and record it as a bag.

    mrf_sim WORLD OUT [--storage mcap|sqlite3] [--seed N] [--pose-type pose|odom|tf]
            [--scan-topic T] [--laser-mount X Y YAW] [--clock-offset S] [--ros1] [--no-localiser]
            [--duration S] [--change-time S]
            [--late-localiser S] [--no-laser-mount] [--decoy-goal] [--second-laser]

Worlds: ``corridor`` and ``office`` (worlds.py) never change; ``changing_room`` changes at
``--change-time`` (default: the middle of its ``--duration``), and people walk through
``people_corridor`` (changes.py). Scans are measured in the world as it is at their time,
people included.

Topics: the scan topic (``/scan``; sensor_msgs/LaserScan, frame ``laser``, mounted on the
base at X, Y, YAW: the base origin by default), ``/ground_truth`` (nav_msgs/OccupancyGrid
of the world in ``map``, offered transient_local: once before the first scan, and again at
each time the world changes, as it is from then on; people are not ground truth, a
planner's map should not hold them) and the poses:

- ``pose``: ``/pose``, geometry_msgs/PoseStamped of the base in ``map``;
- ``odom``: ``/odom``, nav_msgs/Odometry of the base in ``map`` (child ``base_link``);
- ``tf``: shaped like a real robot's bag: ``/tf`` with ``odom -> base_link`` from an
  odometry that drifts (DRIFT per second) and the ``map -> odom`` correction of a
  localiser (at LOCALISER_RATE; none with ``--no-localiser``), ``/tf_static`` with
  ``base_link -> laser``, and ``/odom`` (the odometry, in ``odom``).

Poses come at a higher rate than scans, with their own phase and jitter, as on a robot.
Stamps are bag time (nonzero) and log times equal them, but with ``--clock-offset S`` the
robot's clock (its scans, odometry and odom -> base_link) reads S seconds ahead of the
recorder's, which stamps map -> odom and logs every message. ``--ros1`` writes a ROS 1
.bag file, converted from the rosbag2 with rosbags. The same world, seed and options give
the same messages.

Decoys, as in bags nobody on the team made: ``--late-localiser S`` starts map -> odom S s
into the run (a localiser started late); ``--no-laser-mount`` records no /tf_static mount
(the scans' frame is in no transform); ``--decoy-goal`` adds ``/pose_goal``, two
navigation goals (PoseStamped in ``map``); ``--second-laser`` a rear laser on
``/scan_rear`` (frame ``laser_rear``, mounted backwards, in /tf_static with ``tf``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bags.typestore import TF_STATIC_TOPIC, TF_TOPIC, laser_scan, odometry, planar_transform, pose_stamped
from ..bags.writer import OFFERED_SENSOR, BagWriter
from ..core.scan import Pose2D
from ..errors import BagError
from ..evaluation.truth import World
from .changes import ChangingWorld, changing_room, people_corridor
from .lidar import CORRIDOR_LIDAR, OFFICE_LIDAR, ROOM_LIDAR, Lidar, measure
from .worlds import Trajectory, corridor, office

START_NS = 1_700_000_000 * 1_000_000_000
"""Bag time of the trajectory's start (2023-11-14T22:13:20Z)."""
LEAD_TIME = 0.25
"""Seconds of poses before the first scan and after the last one."""
NS = 1_000_000_000
POSE_KINDS = ("pose", "odom", "tf")
DRIFT = (0.02, -0.01, 0.004)
"""Odometry drift of the ``tf`` shape: metres, metres, radians per second of driving."""
LOCALISER_RATE = 10.0
"""Hz of the ``map -> odom`` correction of the ``tf`` shape."""
ROOM_DURATION, PEOPLE_DURATION = 120.0, 60.0
"""Default seconds of the changing_room and people_corridor trajectories."""
REAR_MOUNT = (-0.1, 0.0, float(np.pi))
"""The ``--second-laser`` on the base (m, m, rad): at the back, looking back."""
REAR_FRAME = "laser_rear"


@dataclass(frozen=True)
class Shape:
    """How the recording is shaped (see the module docstring); the defaults make the
    bundled bags."""

    pose_type: str = "pose"
    scan_topic: str = "/scan"
    laser_mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    clock_offset: float = 0.0
    ros1: bool = False
    localiser: bool = True
    late_localiser: float = 0.0
    laser_mount_recorded: bool = True
    decoy_goal: bool = False
    second_laser: bool = False

    def label(self, world: str, seed: int) -> str:
        """The bag's ``mrf_sim`` custom data: the defaults' fields, then what differs."""
        extra = [
            f"{name}={value}"
            for name, value, default in (
                ("scan_topic", self.scan_topic, "/scan"),
                ("laser_mount", ",".join(map(str, self.laser_mount)), "0.0,0.0,0.0"),
                ("clock_offset", self.clock_offset, 0.0),
                ("localiser", self.localiser, True),
                ("late_localiser", self.late_localiser, 0.0),
                ("laser_mount_recorded", self.laser_mount_recorded, True),
                ("decoy_goal", self.decoy_goal, False),
                ("second_laser", self.second_laser, False),
            )
            if value != default
        ]
        return " ".join([f"world={world} seed={seed} pose_type={self.pose_type}", *extra])


@dataclass(frozen=True)
class Scenario:
    """A world builder, its trajectory's sensor and the message rates (Hz); ``options``
    are the keyword arguments ``build`` takes (``duration``, ``change_time``: seconds)."""

    build: Callable[..., tuple[ChangingWorld, Trajectory]]
    lidar: Lidar
    scan_rate: float
    pose_rate: float
    options: tuple[str, ...] = ()


def _unchanging(
    build: Callable[[], tuple[World, Trajectory]],
) -> Callable[[], tuple[ChangingWorld, Trajectory]]:
    """The builder of a world that never changes, as a ChangingWorld's."""

    def built() -> tuple[ChangingWorld, Trajectory]:
        world, trajectory = build()
        return ChangingWorld(world, ()), trajectory

    return built


def _changing_room(
    duration: float = ROOM_DURATION, change_time: float | None = None
) -> tuple[ChangingWorld, Trajectory]:
    """changes.changing_room, by default changing in the middle of the trajectory."""
    return changing_room(duration / 2.0 if change_time is None else change_time, duration)


def _people_corridor(duration: float = PEOPLE_DURATION) -> tuple[ChangingWorld, Trajectory]:
    """changes.people_corridor with its default walkers."""
    return people_corridor(duration)


SCENARIOS = {
    "corridor": Scenario(_unchanging(corridor), CORRIDOR_LIDAR, scan_rate=5.0, pose_rate=20.0),
    "office": Scenario(_unchanging(office), OFFICE_LIDAR, scan_rate=10.0, pose_rate=30.0),
    "changing_room": Scenario(_changing_room, ROOM_LIDAR, 10.0, 30.0, ("duration", "change_time")),
    "people_corridor": Scenario(_people_corridor, ROOM_LIDAR, 10.0, 30.0, ("duration",)),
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


def drift(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``tf`` shape's odometry error at times ``t`` (s): the pose of ``map`` in ``odom``."""
    return DRIFT[0] * t, DRIFT[1] * t, DRIFT[2] * t


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    pose = Pose2D(*a).compose(Pose2D(*b))
    return pose.x, pose.y, pose.yaw


def _inverse(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    c, s = np.cos(yaw), np.sin(yaw)
    return -c * x - s * y, s * x - c * y, -yaw


def simulate(
    world_name: str, out: str | Path, storage: str = "mcap", seed: int = 1, pose_type: str = "pose",
    shape: Shape | None = None, duration: float | None = None, change_time: float | None = None,
) -> SimulationResult:  # fmt: skip
    """Write the bag of ``world_name`` to ``out`` (a new rosbag2 directory, or with
    ``shape.ros1`` a ROS 1 .bag file); ``duration`` and ``change_time`` (s) are for the
    worlds whose Scenario.options name them (None: their defaults); raises BagError."""
    shape = shape or Shape(pose_type=pose_type)
    if shape.pose_type not in POSE_KINDS:
        raise BagError(f"pose type must be one of {', '.join(POSE_KINDS)}, got {shape.pose_type!r}")
    scenario = SCENARIOS[world_name]
    given = {
        name: value
        for name, value in (("duration", duration), ("change_time", change_time))
        if value is not None
    }
    refused = [name for name in given if name not in scenario.options]
    if refused:
        raise BagError(f"{world_name} takes no --{refused[0].replace('_', '-')}")
    try:
        world, trajectory = scenario.build(**given)
    except ValueError as error:
        raise BagError(f"{world_name}: {error}") from None
    out = Path(out)
    run = _Run(world_name, scenario, world, trajectory, storage, seed, shape)
    if not shape.ros1:
        return _simulate(run, out)
    from rosbags.convert.converter import ConverterError, convert  # a slow import, for ROS 1 only

    staging = out.with_name(f".{out.name}.rosbag2")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        result = _simulate(run, staging)
        convert([staging], out, "mcap", 9, None, "file", None, None, [], [], [], [])
    except ConverterError as error:
        out.unlink(missing_ok=True)
        raise BagError(f"cannot write {out}: {error}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return SimulationResult(out, result.scans, result.poses, result.duration)


@dataclass(frozen=True)
class _Run:
    """What one simulate call records."""

    world_name: str
    scenario: Scenario
    world: ChangingWorld
    trajectory: Trajectory
    storage: str
    seed: int
    shape: Shape

    def label(self) -> str:
        """The bag's ``mrf_sim`` custom data: Shape.label, then the scenario's options."""
        times = self.world.change_times()
        settings = {"duration": self.trajectory.duration, "change_time": min(times, default=0.0)}
        options = (f"{name}={settings[name]:g}" for name in self.scenario.options)
        return " ".join([self.shape.label(self.world_name, self.seed), *options])


def _simulate(run: _Run, out: Path) -> SimulationResult:
    scenario, world, trajectory, shape = run.scenario, run.world, run.trajectory, run.shape
    rng = np.random.default_rng(run.seed)
    scan_times, pose_times = event_times(scenario, trajectory.duration, rng)
    pose_x, pose_y, pose_yaw = trajectory.pose_at(pose_times)
    speed, yaw_rate = trajectory.velocity_at(pose_times)
    scan_x, scan_y, scan_yaw = trajectory.pose_at(scan_times)
    mounted = shape.laser_mount != (0.0, 0.0, 0.0)
    localiser = np.arange(-LEAD_TIME, trajectory.duration + LEAD_TIME, 1.0 / LOCALISER_RATE)
    localiser = localiser[localiser >= shape.late_localiser - LEAD_TIME]
    goals = trajectory.duration * np.array([0.3, 0.7]) if shape.decoy_goal else np.zeros(0)
    events = sorted(
        [(t, 0, i) for i, t in enumerate(pose_times)]
        + [(t, 1, i) for i, t in enumerate(scan_times)]
        + (
            [(t, 2, i) for i, t in enumerate(localiser)]
            if shape.pose_type == "tf" and shape.localiser
            else []
        )
        + [(t, 3, i) for i, t in enumerate(world.change_times())]
        + [(t, 4, i) for i, t in enumerate(goals)]
    )
    lidar = scenario.lidar
    robot_clock = round(shape.clock_offset * NS)
    with BagWriter(out, run.storage, custom_data={"mrf_sim": run.label()}) as bag:
        truth_ns = START_NS - int(2 * LEAD_TIME * NS)
        initial = world.base
        bag.write_grid("/ground_truth", truth_ns, "map", initial.values(), initial.resolution, initial.origin)
        if shape.pose_type == "tf" and shape.laser_mount_recorded:
            mount = planar_transform(truth_ns + robot_clock, "base_link", lidar.frame_id, *shape.laser_mount)
            rear = planar_transform(truth_ns + robot_clock, "base_link", REAR_FRAME, *REAR_MOUNT)
            bag.write_transforms(TF_STATIC_TOPIC, truth_ns, [mount, *([rear] if shape.second_laser else [])])
        for t, kind, i in events:
            log_ns = START_NS + round(t * NS)
            stamp = log_ns + robot_clock
            if kind == 1:
                base = (scan_x[i], scan_y[i], scan_yaw[i])
                laser = _compose(base, shape.laser_mount) if mounted else base
                ranges = measure(lidar, world.at(t), *laser, rng)
                geometry = {
                    "angle_min": lidar.angle_min,
                    "angle_increment": lidar.angle_increment,
                    "range_min": lidar.range_min,
                    "range_max": lidar.range_max,
                    "scan_time": 1.0 / scenario.scan_rate,
                }
                scan = laser_scan(stamp, lidar.frame_id, ranges, **geometry)
                bag.write(shape.scan_topic, scan, log_time_ns=log_ns, qos=OFFERED_SENSOR)
                if shape.second_laser:
                    ranges = measure(lidar, world.at(t), *_compose(base, REAR_MOUNT), rng)
                    scan = laser_scan(stamp, REAR_FRAME, ranges, **geometry)
                    bag.write("/scan_rear", scan, log_time_ns=log_ns, qos=OFFERED_SENSOR)
            elif kind == 4:
                goal = trajectory.pose_at(np.array([t]))
                message = pose_stamped(stamp, "map", *(float(v[0]) for v in goal))
                bag.write("/pose_goal", message, log_time_ns=log_ns)
            elif kind == 2:
                correction = _inverse(*(float(v) for v in drift(np.array(t))))
                bag.write_transforms(TF_TOPIC, log_ns, [planar_transform(log_ns, "map", "odom", *correction)])
            elif kind == 3:
                truth = world.static_at(t)
                bag.write_grid("/ground_truth", log_ns, "map", truth.values(), truth.resolution, truth.origin)
            elif shape.pose_type == "tf":
                odom = _compose(
                    tuple(float(v) for v in drift(np.array(t))), (pose_x[i], pose_y[i], pose_yaw[i])
                )
                bag.write_transforms(TF_TOPIC, log_ns, [planar_transform(stamp, "odom", "base_link", *odom)])
                message = odometry(stamp, "odom", "base_link", *odom, speed[i], yaw_rate[i])
                bag.write("/odom", message, log_time_ns=log_ns)
            elif shape.pose_type == "odom":
                message = odometry(
                    stamp, "map", "base_link", pose_x[i], pose_y[i], pose_yaw[i], speed[i], yaw_rate[i]
                )
                bag.write("/odom", message, log_time_ns=log_ns)
            else:
                bag.write(
                    "/pose", pose_stamped(stamp, "map", pose_x[i], pose_y[i], pose_yaw[i]), log_time_ns=log_ns
                )
    return SimulationResult(out, scan_times.size, pose_times.size, trajectory.duration)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mrf_sim", description="Simulate a robot mapping a world and record it as a bag."
    )
    parser.add_argument("world", choices=sorted(SCENARIOS), help="world to simulate")
    parser.add_argument(
        "out", type=Path, help="bag to create (must not exist): a rosbag2 directory, or with --ros1 a .bag"
    )
    parser.add_argument(
        "--storage", choices=("mcap", "sqlite3"), default="mcap", help="rosbag2 storage (mcap)"
    )
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument(
        "--pose-type", choices=POSE_KINDS, default="pose",
        help="/pose PoseStamped, /odom Odometry, or tf: /tf and /tf_static as a real robot records them",
    )  # fmt: skip
    parser.add_argument("--scan-topic", default="/scan", help="LaserScan topic (/scan)")
    parser.add_argument(
        "--laser-mount", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "YAW"),
        help="the laser on the base (m, m, rad)",
    )  # fmt: skip
    parser.add_argument(
        "--clock-offset", type=float, default=0.0, metavar="S", help="robot clock minus recorder clock (s)"
    )
    parser.add_argument("--ros1", action="store_true", help="write a ROS 1 .bag file")
    parser.add_argument("--no-localiser", action="store_true", help="tf: no map -> odom (odometry only)")
    parser.add_argument(
        "--duration", type=float, metavar="S",
        help=f"changing_room, people_corridor: seconds to drive ({ROOM_DURATION:g}, {PEOPLE_DURATION:g})",
    )  # fmt: skip
    parser.add_argument(
        "--change-time", type=float, metavar="S", help="changing_room: when it changes (s; the middle)"
    )
    parser.add_argument(
        "--late-localiser",
        type=float,
        default=0.0,
        metavar="S",
        help="tf: map -> odom starts S s into the run",
    )
    parser.add_argument("--no-laser-mount", action="store_true", help="tf: no /tf_static laser mount")
    parser.add_argument(
        "--decoy-goal", action="store_true", help="add /pose_goal: two navigation goals in map"
    )
    parser.add_argument("--second-laser", action="store_true", help="add a rear laser on /scan_rear")
    args = parser.parse_args(argv)
    if args.out.exists():
        print(f"mrf_sim: {args.out} exists already; not overwriting", file=sys.stderr)
        return 2
    shape = Shape(
        args.pose_type,
        args.scan_topic,
        tuple(args.laser_mount),
        args.clock_offset,
        args.ros1,
        not args.no_localiser,
        args.late_localiser,
        not args.no_laser_mount,
        args.decoy_goal,
        args.second_laser,
    )
    try:
        result = simulate(
            args.world, args.out, args.storage, args.seed, shape=shape, duration=args.duration,
            change_time=args.change_time,
        )  # fmt: skip
    except BagError as error:
        print(f"mrf_sim: {error}", file=sys.stderr)
        return 2
    print(f"{result.path}: {args.world}, {result.scans} scans, {result.poses} poses, {result.duration:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
