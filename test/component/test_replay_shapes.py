"""mrf_replay on bags shaped like real robots' (mrf_sim's --pose-type tf and friends): poses
in TF, ROS 1 bags and folders of them, odd topic names, several lasers, clock skew."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import PlanOptions, plan_bag
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.bags.writer import BagWriter
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.errors import ReplayError
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.sim.cli import Shape, simulate
from support.paths import CORRIDOR_PARAMS

VALUES = load_params_file(CORRIDOR_PARAMS)
MOUNT = (0.15, 0.05, 0.2)
CONVERT = Path(sys.prefix) / "bin" / "rosbags-convert"
LAYERS = ("raw", "filtered", "observed", "filtered_known", "raw_values", "filtered_values")


def sim(path: Path, **shape: object) -> Path:
    simulate("corridor", path, seed=3, shape=Shape(**shape))  # type: ignore[arg-type]
    return path


def mapped(path: Path, **options: object) -> OnlineMapper:
    return map_bags([plan_bag(path, PlanOptions(**options))], VALUES).mapper  # type: ignore[arg-type]


def assert_same_maps(a: OnlineMapper, b: OnlineMapper) -> None:
    assert a.origin == b.origin
    for layer in LAYERS:
        np.testing.assert_array_equal(getattr(a, layer), getattr(b, layer), err_msg=layer)


def agreement(a: OnlineMapper, b: OnlineMapper) -> float:
    """Share of the cells known in either map that both call the same (occupied, free,
    unknown), on their common lattice."""
    resolution = a.resolution
    x0 = round(min(a.origin[0], b.origin[0]) / resolution)
    y0 = round(min(a.origin[1], b.origin[1]) / resolution)
    x1 = max(round(m.origin[0] / resolution) + m.shape[1] for m in (a, b))
    y1 = max(round(m.origin[1] / resolution) + m.shape[0] for m in (a, b))
    canvases = []
    for m in (a, b):
        canvas = np.full((y1 - y0, x1 - x0), -1, dtype=np.int8)
        col, row = round(m.origin[0] / resolution) - x0, round(m.origin[1] / resolution) - y0
        canvas[row : row + m.shape[0], col : col + m.shape[1]] = m.raw_values
        canvases.append(canvas)
    known = (canvases[0] >= 0) | (canvases[1] >= 0)
    return float(np.mean(canvases[0][known] == canvases[1][known]))


def convert(source: Path, target: Path) -> Path:
    """The rosbags-convert command a user runs."""
    subprocess.run(
        [str(CONVERT), "--src", str(source), "--dst", str(target)], check=True, capture_output=True
    )
    return target


def test_poses_from_tf_map_like_the_pose_topic_of_the_same_run(tmp_path):
    tf = plan_bag(sim(tmp_path / "tf", pose_type="tf", laser_mount=MOUNT))
    assert (tf.fixed_frame, tf.pose_topic, tf.scan_topics) == ("map", None, ("/scan",))
    assert tf.pose_source == "tf: map -> odom -> base_link -> laser"
    assert [sample.child for sample in tf.timeless] == ["laser"]  # /tf_static: the mount
    values = {**VALUES, "laser_x": MOUNT[0], "laser_y": MOUNT[1], "laser_yaw": MOUNT[2]}
    topic = plan_bag(sim(tmp_path / "pose", pose_type="pose", laser_mount=MOUNT))
    from_tf, from_topic = (map_bags([plan], values if plan is topic else VALUES) for plan in (tf, topic))
    assert from_tf.runs[0].stats.scans_integrated == from_topic.runs[0].stats.scans_integrated == 96
    assert agreement(from_tf.mapper, from_topic.mapper) > 0.99
    assert agreement(from_tf.mapper, map_bags([topic], VALUES).mapper) < 0.9  # without the mount
    assert from_tf.truth is not None  # the ground truth is in map, as the maps


def test_without_a_localiser_the_map_is_made_in_odom(tmp_path):
    plan = plan_bag(sim(tmp_path / "odom", pose_type="tf", localiser=False))
    assert (plan.fixed_frame, plan.pose_source) == ("odom", "tf: odom -> base_link -> laser")
    result = map_bags([plan], VALUES)
    assert result.runs[0].stats.scans_integrated == 96
    assert result.truth is None and result.notes == [
        "no metrics: the ground truth is in map, the maps in odom"
    ]


def test_a_pose_topic_takes_its_laser_mount_from_tf(tmp_path):
    bag = sim(tmp_path / "tf", pose_type="tf", laser_mount=MOUNT)
    plan = plan_bag(bag, PlanOptions(pose_topic="/odom"))
    assert (plan.fixed_frame, plan.base_frame) == ("odom", "base_link")
    assert plan.pose_source == "topic: /odom (nav_msgs/msg/Odometry) + tf: base_link -> laser"
    from_odometry = map_bags([plan], VALUES).mapper
    assert agreement(from_odometry, mapped(bag, fixed_frame="odom")) > 0.99


@pytest.fixture(scope="module")
def on_time(tmp_path_factory: pytest.TempPathFactory) -> OnlineMapper:
    """The map of the run the skewed bags below record with their clock off (read only)."""
    return mapped(sim(tmp_path_factory.mktemp("on_time") / "on_time", pose_type="tf"))


@pytest.mark.parametrize("offset", [22.3, 86_400.0], ids=["seconds", "a day"])
def test_clock_skew_is_measured_said_and_mapped_around(tmp_path, capsys, offset, on_time):
    bag = sim(tmp_path / "skew", pose_type="tf", clock_offset=offset)
    plan = plan_bag(bag)
    assert plan.fixed_frame == "odom" and plan.clock_offset_ns == round(offset * 1e9)
    (note,) = plan.notes
    assert note == (
        f"map -> odom is stamped {offset:.2f} s behind the scans (another clock): "
        "not mapping in map (--fixed-frame map shifts it onto the scans' clock)"
    )
    in_odom = mapped(bag)
    assert in_odom.shape != (0, 0)
    shifted = plan_bag(bag, PlanOptions(fixed_frame="map"))
    assert shifted.clock_shifts_ns == {"odom": round(offset * 1e9)}
    behind = f"map -> odom is stamped {offset:.2f} s behind the scans (another clock)"
    assert shifted.notes == (f"{behind}: shifted onto the scans' clock",)
    assert agreement(map_bags([shifted], VALUES).mapper, on_time) > 0.999
    assert agreement(in_odom, on_time) < 0.9  # odom drifts
    assert (
        main(
            [
                str(bag),
                "--fixed-frame",
                "map",
                "--params",
                str(CORRIDOR_PARAMS),
                "--out",
                str(tmp_path / "out"),
                "--no-progress",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err.splitlines()
    assert (
        err[0]
        == "mrf_replay: skew: 96 scans on /scan; poses tf: map -> odom -> base_link -> laser; fixed frame map"
    )
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["bags"][0]["clock_shifts_s"] == {"odom": offset} and summary["scans_integrated"] == 96


def test_a_ros1_bag_maps_bit_for_bit_like_the_rosbag2_it_came_from(tmp_path):
    rosbag2 = sim(tmp_path / "tf", pose_type="tf", laser_mount=MOUNT, scan_topic="/base_scan")
    ros1 = convert(rosbag2, tmp_path / "tf.bag")
    assert ros1.read_bytes().startswith(b"#ROSBAG V2.0\n")
    assert plan_bag(ros1).pose_source == plan_bag(rosbag2).pose_source
    reference = mapped(rosbag2)
    assert_same_maps(mapped(ros1), reference)
    also = sim(tmp_path / "sim.bag", pose_type="tf", laser_mount=MOUNT, scan_topic="/base_scan", ros1=True)
    assert_same_maps(mapped(also), reference)  # mrf_sim --ros1 is that conversion


def test_a_folder_of_ros1_bags_is_one_recording(tmp_path):
    """A recording split into files (rosbag record --split): rosbags-convert cannot cut by
    time, so the halves are written as two rosbag2 bags and each is converted."""
    whole = sim(tmp_path / "whole", pose_type="odom")
    (tmp_path / "split").mkdir()
    for part, half in enumerate(_halves(whole, tmp_path)):
        convert(half, tmp_path / "split" / f"run_{part}.bag")
    assert_same_maps(mapped(tmp_path / "split"), mapped(whole))


def _halves(bag: Path, tmp_path: Path) -> list[Path]:
    from mrf_occupancy_ros.bags.reader import BagReader

    with BagReader(bag) as reader:
        records = list(reader.raw_messages())
        types = reader.topics
    middle = records[len(records) // 2][1]
    halves = []
    for part, keep in enumerate((lambda t: t < middle, lambda t: t >= middle)):
        path = tmp_path / f"half_{part}"
        with BagWriter(path) as writer:
            for topic, log_ns, data in records:
                if keep(log_ns):
                    writer.write_serialized(topic, types[topic], log_ns, data)
        halves.append(path)
    return halves


def test_scan_topics_are_found_or_asked_for(tmp_path):
    bag = tmp_path / "two"
    geometry = {"angle_min": -1.0, "angle_increment": 0.5, "range_min": 0.1, "range_max": 5.0}
    with BagWriter(bag) as writer:
        for k in range(3):
            stamp = 10**9 * (10 + k)
            writer.write_pose("/pose", stamp, "map", 0.0, 0.0, 0.0)
            for topic in ("/front/scan", "/rear/scan"):
                writer.write_scan(topic, stamp, "laser", np.full(5, 2.0), **geometry)
    with pytest.raises(
        ReplayError, match=r"2 LaserScan topics \(/front/scan, /rear/scan\): choose with --scan-topic"
    ):
        plan_bag(bag)
    both = plan_bag(bag, PlanOptions(scan_topics=("/front/scan", "/rear/scan")))
    assert both.scan_topics == ("/front/scan", "/rear/scan") and both.scan_count == 6
    assert map_bags([both], VALUES).runs[0].stats.scans_integrated == 6
    odd = plan_bag(sim(tmp_path / "odd", pose_type="pose", scan_topic="/base_scan"))
    assert odd.scan_topics == ("/base_scan",)


def test_a_bag_nothing_places_says_what_it_has(tmp_path):
    bag = tmp_path / "lonely"
    with BagWriter(bag) as writer:
        writer.write_odometry("/wheel", 10**10, "wheels", "base_link", 0.0, 0.0, 0.0)
        writer.write_scan(
            "/scan",
            10**10,
            "laser",
            np.full(5, 2.0),
            angle_min=-1.0,
            angle_increment=0.5,
            range_min=0.1,
            range_max=5.0,
        )
    with pytest.raises(ReplayError) as error:
        plan_bag(bag)
    assert str(error.value) == (
        f"{bag}: nothing places the scans in map or odom: TF does not link it to the laser frame laser, and "
        "no pose topic is in it (pose topics: /wheel in wheels); choose with --pose-topic or --fixed-frame"
    )
    assert plan_bag(bag, PlanOptions(pose_topic="/wheel")).fixed_frame == "wheels"
