"""The simulator: worlds, the lidar model, the bags mrf_sim writes, and the bundled bags."""

from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.bags.reader import BagReader, read_messages
from mrf_occupancy_ros.bags.typestore import grid_values
from mrf_occupancy_ros.evaluation.truth import cast_rays
from mrf_occupancy_ros.files.params import defaults
from mrf_occupancy_ros.ingest.messages import header_stamp
from mrf_occupancy_ros.sim.changes import changing_room
from mrf_occupancy_ros.sim.cli import LEAD_TIME, NS, START_NS, main, simulate
from mrf_occupancy_ros.sim.lidar import CORRIDOR_LIDAR, OFFICE_LIDAR, ROOM_LIDAR, measure, true_ranges
from mrf_occupancy_ros.sim.worlds import corridor, minimum_clearance, office
from support.paths import BAGS

MAX_BUNDLED_BYTES = 2 * 1024 * 1024
BUNDLED = ("corridor", "office")
"""The worlds of the bundled bags (bags/)."""


def test_corridor_is_the_papers_fig_4_at_cell_scale():
    world, trajectory = corridor()
    assert world.resolution == 0.1 and world.origin == (0.0, 0.0)
    column = world.occupied[:, 20]  # away from the room: wall, 7 free cells, wall
    assert column[2] and column[10] and not column[3:10].any()
    door = world.occupied[10, 40:58]  # the top wall under the room has an opening of 6 cells
    assert np.count_nonzero(~door) == 6
    assert world.occupied[15, 40:58].all() and not world.occupied[11:15, 40:58].any()  # the room
    assert trajectory.x[0] < trajectory.x[-1]  # left to right
    np.testing.assert_allclose(trajectory.y, 0.65)
    np.testing.assert_allclose(trajectory.yaw, 0.0, atol=1e-12)


def test_corridor_lidar_sees_the_walls_at_the_papers_distances():
    world, _ = corridor()
    ranges = true_ranges(CORRIDOR_LIDAR, world, 2.05, 0.65, 0.0)
    # -pi/2, -pi/4, 0 (unused), +pi/4, +pi/2: walls 3.5 cells away, diagonals 3.5 * sqrt(2)
    diagonal = 0.35 * math.sqrt(2)
    np.testing.assert_allclose(ranges[[0, 1, 3, 4]], [0.35, diagonal, diagonal, 0.35])
    door = true_ranges(CORRIDOR_LIDAR, world, 4.85, 0.65, 0.0)
    assert door[4] == pytest.approx(0.85)  # through the door to the room's far wall
    measured = measure(CORRIDOR_LIDAR, world, 2.05, 0.65, 0.0, np.random.default_rng(3))
    assert math.isnan(measured[2]) and measured.dtype == np.float32
    assert CORRIDOR_LIDAR.range_max == pytest.approx(9 * world.resolution)


def test_office_has_thick_and_thin_walls_furniture_and_a_safe_tour():
    world, trajectory = office()
    assert world.resolution == 0.05 and world.shape == (200, 320)
    assert world.occupied[0:2, 100].all() and not world.occupied[2, 100]  # outer wall: 2 cells
    assert world.occupied[150, 80] and not world.occupied[150, [79, 81]].any()  # partition: 1 cell
    assert world.occupied[140:160, 100:140].mean() > 0.5  # the meeting table
    assert minimum_clearance(world, trajectory) >= 0.3
    assert 40.0 < trajectory.duration < 60.0


def test_ray_casting_is_exact_on_a_tiny_world():
    world, _ = corridor()
    hits = cast_rays(world, 2.05, 0.65, np.array([math.pi / 2, -math.pi / 2]), 5.0)
    up = hits.first_hit[0] - hits.cells.offsets[0]
    assert up == 4  # cells 6.5 -> 7, 8, 9 free, 10 the wall
    assert hits.cells.y[hits.first_hit[0]] == 10 and hits.cells.y[hits.first_hit[1]] == 2
    np.testing.assert_allclose(hits.distance, [0.35, 0.35])


def test_office_lidar_noise_spurious_returns_and_dropouts_have_their_rates():
    world, trajectory = office()
    rng = np.random.default_rng(0)
    t = np.linspace(2.0, 40.0, 60)
    x, y, yaw = trajectory.pose_at(t)
    truth = np.concatenate([true_ranges(OFFICE_LIDAR, world, *p) for p in zip(x, y, yaw, strict=True)])
    measured = np.concatenate([measure(OFFICE_LIDAR, world, *p, rng) for p in zip(x, y, yaw, strict=True)])
    finite = np.isfinite(truth)
    dropout = np.isinf(measured) & finite
    kept = finite & ~dropout
    error = measured[kept] - truth[kept]
    spurious = error < -0.1
    assert dropout.mean() == pytest.approx(OFFICE_LIDAR.dropout_rate, abs=0.005)
    assert spurious.mean() == pytest.approx(OFFICE_LIDAR.spurious_rate, abs=0.004)
    assert np.std(error[~spurious]) == pytest.approx(OFFICE_LIDAR.noise_std, rel=0.05)
    assert (measured[np.isfinite(measured)] <= OFFICE_LIDAR.range_max).all()


def bag_contents(path: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(path) as reader:
        return list(reader.raw_messages())


def test_sim_bag_topics_rates_stamps_and_qos(tmp_path):
    result = simulate("corridor", tmp_path / "c")
    with BagReader(tmp_path / "c") as reader:
        assert reader.topics == {
            "/ground_truth": "nav_msgs/msg/OccupancyGrid",
            "/pose": "geometry_msgs/msg/PoseStamped",
            "/scan": "sensor_msgs/msg/LaserScan",
        }
        messages = list(reader.messages())
    by_topic = {t: [m for m in messages if m.topic == t] for t in ("/ground_truth", "/pose", "/scan")}
    assert len(by_topic["/ground_truth"]) == 1 and messages[0].topic == "/ground_truth"
    scans, poses = by_topic["/scan"], by_topic["/pose"]
    assert len(scans) == result.scans == 96 and len(poses) == result.poses
    stamps = {t: [header_stamp(m.message) for m in ms] for t, ms in by_topic.items()}
    for topic_messages in by_topic.values():
        for m in topic_messages:  # log time = header stamp, nonzero
            s = m.message.header.stamp
            assert m.log_time_ns == s.sec * 10**9 + s.nanosec > 0
    scan_rate = (len(scans) - 1) / (stamps["/scan"][-1] - stamps["/scan"][0])
    pose_rate = (len(poses) - 1) / (stamps["/pose"][-1] - stamps["/pose"][0])
    assert scan_rate == pytest.approx(5.0, rel=0.01) and pose_rate == pytest.approx(20.0, rel=0.01)
    assert not set(stamps["/scan"]) & set(stamps["/pose"])  # not aligned
    assert stamps["/pose"][0] < stamps["/scan"][0] and stamps["/pose"][-1] > stamps["/scan"][-1]
    truth = by_topic["/ground_truth"][0].message
    world, _ = corridor()
    np.testing.assert_array_equal(grid_values(truth) == 100, world.occupied)
    metadata = yaml.safe_load((tmp_path / "c" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = [entry["topic_metadata"] for entry in metadata["topics_with_message_count"]]
    offered = {topic["name"]: topic["offered_qos_profiles"][0] for topic in topics}
    assert offered["/ground_truth"]["durability"] == "transient_local"
    assert metadata["custom_data"]["mrf_sim"] == "world=corridor seed=1 pose_type=pose"


def test_odom_pose_type_and_sqlite3_storage(tmp_path):
    simulate("corridor", tmp_path / "o", storage="sqlite3", pose_type="odom")
    assert (tmp_path / "o" / "o.db3").is_file()
    with BagReader(tmp_path / "o") as reader:
        assert reader.topics["/odom"] == "nav_msgs/msg/Odometry" and "/pose" not in reader.topics
        odom = next(reader.messages(["/odom"])).message
    assert odom.header.frame_id == "map" and odom.child_frame_id == "base_link"
    assert odom.twist.twist.linear.x == pytest.approx(0.5, abs=0.01)  # the corridor drive's speed


def test_same_seed_same_bag_other_seed_other_bag(tmp_path):
    simulate("corridor", tmp_path / "a", seed=7)
    simulate("corridor", tmp_path / "b", seed=7)
    simulate("corridor", tmp_path / "c", seed=8)
    assert bag_contents(tmp_path / "a") == bag_contents(tmp_path / "b")
    assert bag_contents(tmp_path / "a") != bag_contents(tmp_path / "c")


FLOAT_TOLERANCE = 1e-12
"""Relative and absolute tolerance of regenerated float64 values: numpy's sin / cos may
differ in the last bit between CPUs (SVML on AVX-512 machines, other code elsewhere)."""
RANGE_TOLERANCE = 1e-6
BOUNDARY_FLIPS = 1e-4
"""Share of regenerated ranges allowed to differ more: a ray 1 ulp on the other side of a
cell corner can end in another cell."""


def float_fields(message: object, prefix: str = "") -> dict[str, object]:
    """Every leaf field of a rosbags message by its dotted name (arrays whole)."""
    fields: dict[str, object] = {}
    for name in message.__dataclass_fields__:  # type: ignore[attr-defined]
        value = getattr(message, name)
        if hasattr(value, "__dataclass_fields__"):
            fields |= float_fields(value, f"{prefix}{name}.")
        else:
            fields[f"{prefix}{name}"] = value
    return fields


def assert_same_message(mine: object, theirs: object, flips: list[int]) -> None:
    """Equal field by field: integers, strings and shapes exactly, floats to within the
    tolerances; ``flips`` collects the count of ranges beyond RANGE_TOLERANCE."""
    a, b = float_fields(mine), float_fields(theirs)
    assert a.keys() == b.keys()
    for name, value in a.items():
        other = b[name]
        if isinstance(value, float):
            assert value == pytest.approx(other, rel=FLOAT_TOLERANCE, abs=FLOAT_TOLERANCE), name
        elif isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert value.shape == other.shape, name
            tolerance = RANGE_TOLERANCE if value.dtype == np.float32 else FLOAT_TOLERANCE
            close = np.isclose(value, other, rtol=tolerance, atol=tolerance, equal_nan=True)
            flips.append(int(np.count_nonzero(~close)))
        elif isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, other, err_msg=name)
        else:
            assert value == other, name


@pytest.mark.parametrize("world", BUNDLED)
def test_bundled_bags_are_what_mrf_sim_makes(tmp_path, world):
    """Regenerated on this machine, the bundled bag's messages come back: the same topics,
    log times, stamps and frames, floats to within a CPU's last bits."""
    bundled = BAGS / world
    size = sum(f.stat().st_size for f in bundled.iterdir())
    assert size < MAX_BUNDLED_BYTES
    metadata = yaml.safe_load((bundled / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["custom_data"]["mrf_sim"] == f"world={world} seed=1 pose_type=pose"
    simulate(world, tmp_path / world)
    regenerated, stored = list(read_messages(tmp_path / world)), list(read_messages(bundled))
    assert [(m.topic, m.log_time_ns) for m in regenerated] == [(m.topic, m.log_time_ns) for m in stored]
    flips: list[int] = []
    for mine, theirs in zip(regenerated, stored, strict=True):
        assert_same_message(mine.message, theirs.message, flips)
    beams = sum(m.message.ranges.size for m in stored if m.topic == "/scan")
    assert sum(flips) <= BOUNDARY_FLIPS * beams


def test_the_bundled_bag_check_fails_on_a_changed_value():
    (scan, other, *_) = (m.message for m in read_messages(BAGS / "corridor", ["/scan"]))
    flips: list[int] = []
    assert_same_message(scan, scan, flips)
    assert flips == [0, 0]
    with pytest.raises(AssertionError, match=r"header\.stamp\.nanosec"):
        assert_same_message(scan, other, flips)
    pose = next(read_messages(BAGS / "corridor", ["/pose"])).message
    nudged = copy.deepcopy(pose)
    nudged.pose.orientation.w = float(np.nextafter(pose.pose.orientation.w, 2.0))  # 1 ulp: same
    assert_same_message(pose, nudged, flips)
    nudged.pose.orientation.w += 1e-9
    with pytest.raises(AssertionError, match=r"pose\.orientation\.w"):
        assert_same_message(pose, nudged, flips)


def test_cli_writes_a_bag_and_refuses_to_overwrite(tmp_path, capsys):
    assert main(["corridor", str(tmp_path / "bag"), "--seed", "2"]) == 0
    assert "96 scans" in capsys.readouterr().out
    assert main(["corridor", str(tmp_path / "bag")]) == 2
    assert capsys.readouterr().err.strip() == f"mrf_sim: {tmp_path / 'bag'} exists already; not overwriting"
    run = subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.sim.cli", "nowhere", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2 and "invalid choice" in run.stderr


@pytest.fixture(scope="module")
def room_bag(tmp_path_factory) -> Path:
    """mrf_sim changing_room for 6 s, changing at 3 s."""
    out = tmp_path_factory.mktemp("sim") / "room"
    assert main(["changing_room", str(out), "--duration", "6", "--change-time", "3"]) == 0
    return out


def test_changing_room_truth_changes_at_the_change_time_and_the_scans_see_the_door_close(room_bag):
    messages = list(read_messages(room_bag, ["/ground_truth", "/scan"]))
    assert sum(m.topic == "/scan" for m in messages) == 60
    truths = [m.message for m in messages if m.topic == "/ground_truth"]
    times = [m.log_time_ns for m in messages if m.topic == "/ground_truth"]
    assert times == [START_NS - round(2 * LEAD_TIME * NS), START_NS + 3 * NS]
    assert [header_stamp(truth) for truth in truths] == [t * 1e-9 for t in times]
    lattices = [
        (m.header.frame_id, m.info.resolution, m.info.width, m.info.height, m.info.origin.position.x)
        for m in truths
    ]
    assert lattices == 2 * [("map", np.float32(0.05), 240, 160, 0.0)]
    world, trajectory = changing_room(3.0, 6.0)
    before, after = (grid_values(truth) == 100 for truth in truths)
    opened, closed = world.static_at(0.0), world.static_at(3.0)
    np.testing.assert_array_equal(before, opened.occupied)
    np.testing.assert_array_equal(after, closed.occupied)
    changed = np.logical_or.reduce([change.mask for change in world.changes])
    np.testing.assert_array_equal(before != after, changed)  # exactly the changed cells
    assert np.count_nonzero(changed) == 36 + 144 + 240 + 240  # door, box, cabinet from, cabinet to
    door = next(change.mask for change in world.changes if change.label == "door_closed")
    scans = [m for m in messages if m.topic == "/scan" and abs(m.log_time_ns - START_NS - 3 * NS) < NS]
    assert len(scans) == 20
    errors, longer = {False: [], True: []}, {False: [], True: []}  # by "after the change"
    for m in scans:
        t = (m.log_time_ns - START_NS) / NS
        x, y, yaw = (float(v) for v in trajectory.pose_at(np.array(t)))
        hits = cast_rays(closed, x, y, yaw + ROOM_LIDAR.angles, ROOM_LIDAR.range_max)
        first = hits.first_hit
        through = (first >= 0) & door[hits.cells.y[first], hits.cells.x[first]]  # the doorway's beams
        assert 40 <= through.sum() <= 130  # a 0.9 m doorway about 2 m to the side
        shut = true_ranges(ROOM_LIDAR, closed, x, y, yaw)[through]
        expected = true_ranges(ROOM_LIDAR, closed if t >= 3.0 else opened, x, y, yaw)[through]
        errors[t >= 3.0].append(m.message.ranges[through] - expected)
        longer[t >= 3.0].append(m.message.ranges[through] - shut)
    for after_change in (False, True):  # measured in the world of their time: noise, 1.5 % outliers
        assert np.mean(np.abs(np.concatenate(errors[after_change])) < 0.05) > 0.97
    assert np.mean(np.concatenate(longer[False]) > 1.5) > 0.9  # open: on to the far room's wall
    assert np.mean(np.abs(np.concatenate(longer[True])) < 0.05) > 0.97  # shut: the door


def test_mrf_replay_scores_against_the_truth_as_the_bag_ends(room_bag):
    plan = dataclasses.replace(plan_bag(room_bag), scan_topics=())  # the truth is all we look at
    truth = map_bags([plan], defaults()).truth
    world, _ = changing_room(3.0, 6.0)
    assert truth is not None and truth.origin == (0.0, 0.0) and truth.resolution == 0.05
    np.testing.assert_array_equal(truth.occupied, world.static_at(3.0).occupied)


def test_world_options_are_refused_where_they_make_no_sense(tmp_path, capsys):
    assert main(["office", str(tmp_path / "o"), "--duration", "5"]) == 2
    assert capsys.readouterr().err.strip() == "mrf_sim: office takes no --duration"
    assert main(["people_corridor", str(tmp_path / "p"), "--change-time", "5"]) == 2
    assert capsys.readouterr().err.strip() == "mrf_sim: people_corridor takes no --change-time"
    assert main(["changing_room", str(tmp_path / "r"), "--duration", "10", "--change-time", "10"]) == 2
    message = "mrf_sim: changing_room: the change time must lie within the trajectory (0 < S < 10 s)"
    assert capsys.readouterr().err.strip() == message
    assert not any(tmp_path.iterdir())
