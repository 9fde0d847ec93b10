"""mrf_replay --live: the bag through the installed mrf_mapper node over DDS (loopback).

Each test runs the installed mrf_replay as a subprocess on a ROS_DOMAIN_ID of its own
(support.dds.next_domain_id) with discovery limited to localhost.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.bags.typestore import grid_values
from mrf_occupancy_ros.files.map_io import read_map
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.sim.cli import Shape, simulate
from support.dds import dds_environment, next_domain_id
from support.installed import installed_script
from support.paths import BAGS, CORRIDOR, CORRIDOR_PARAMS

pytestmark = pytest.mark.dds

REPLAY = installed_script("mrf_replay")
MAPPER = installed_script("mrf_mapper")


def live(args: list[str], domain_id: int, **environment: str) -> subprocess.CompletedProcess[str]:
    env = {**dds_environment(domain_id), **environment}
    return subprocess.run(
        [str(REPLAY), *args, "--live", "--no-progress"], env=env, capture_output=True, text=True, timeout=180
    )


def last_grids(timeline: Path) -> dict[str, np.ndarray]:
    with BagReader(timeline) as reader:
        return {m.topic: grid_values(m.message) for m in reader.messages(["/map", "/map_raw"])}


@pytest.mark.parametrize(
    ("pose_type", "ros1", "rate"),
    [("pose", False, 2.0), ("odom", False, 4.0), ("odom", True, 4.0)],  # a loaded 2-core CI drops more
    ids=["PoseStamped", "Odometry", "ROS 1 bag"],
)
def test_the_nodes_final_maps_equal_the_offline_ones(tmp_path, pose_type, ros1, rate):
    """The ROS 1 bag's messages reach the node converted to ROS 2 CDR (Header.seq dropped)."""
    domain_id = next_domain_id()
    bag = tmp_path / ("bag.bag" if ros1 else "bag")
    simulate("corridor", bag, seed=5, shape=Shape(pose_type=pose_type, ros1=ros1))
    offline, online = tmp_path / "offline", tmp_path / "live"
    assert main([str(bag), "--params", str(CORRIDOR_PARAMS), "--out", str(offline), "--no-progress"]) == 0
    run = live(
        [str(bag), "--params", str(CORRIDOR_PARAMS), "--out", str(online), "--rate", str(rate)], domain_id
    )
    assert run.returncode == 0, run.stderr + (online / "mrf_mapper.log").read_text()
    summary = json.loads((online / "summary.json").read_text())
    assert summary["mode"] == "live" and summary["timeline_messages"] == 2  # the final pair
    assert summary["live"]["node_exit_code"] == 0 and summary["live"]["ros_domain_id"] == str(domain_id)
    assert summary["live"]["equal_to_offline"] == {"raw": True, "filtered": True}
    assert (
        summary["scans_read"] == summary["scans_integrated"] == summary["live"]["node_scans_received"] == 96
    )
    assert summary["scans_rejected"] == {} and summary["poses_rejected"] == {}
    for name in ("map_raw.pgm", "map_filtered.pgm", "map_raw.yaml", "map_filtered.yaml"):
        assert (online / name).read_bytes() == (offline / name).read_bytes(), name
    recorded, expected = last_grids(online / "maps.mcap"), last_grids(offline / "maps.mcap")
    for topic in ("/map", "/map_raw"):
        np.testing.assert_array_equal(recorded[topic], expected[topic])
    node_params = (online / "mrf_mapper_params.yaml").read_text()
    expected_type = "nav_msgs/msg/Odometry" if pose_type == "odom" else "geometry_msgs/msg/PoseStamped"
    assert f"pose_type: {expected_type}" in node_params
    offline_summary = json.loads((offline / "summary.json").read_text())
    assert summary["metrics"]["raw"]["speckle_rate"] == offline_summary["metrics"]["raw"]["speckle_rate"]


def test_a_bag_whose_poses_are_in_tf_maps_live_as_offline(tmp_path):
    """The replay publishes /tf and /tf_static (tf2_msgs/TFMessage) to the node started
    with pose_source tf: a robot with drifting odometry, a localiser and a laser mount."""
    shape = Shape(pose_type="tf", laser_mount=(0.15, 0.05, 0.2))
    simulate("corridor", tmp_path / "tf", seed=5, shape=shape)
    simulate(
        "corridor", tmp_path / "pose", seed=5, shape=Shape(pose_type="pose", laser_mount=shape.laser_mount)
    )
    offline, online = tmp_path / "offline", tmp_path / "live"
    assert (
        main([str(tmp_path / "tf"), "--params", str(CORRIDOR_PARAMS), "--out", str(offline), "--no-progress"])
        == 0
    )
    run = live(
        [str(tmp_path / "tf"), "--params", str(CORRIDOR_PARAMS), "--out", str(online), "--rate", "4"],
        next_domain_id(),
    )
    assert run.returncode == 0, run.stderr + (online / "mrf_mapper.log").read_text()
    summary = json.loads((online / "summary.json").read_text())
    assert (
        summary["pose_source"] == "tf: map -> odom -> base_link -> laser" and summary["fixed_frame"] == "map"
    )
    assert summary["live"]["equal_to_offline"] == {"raw": True, "filtered": True}
    assert summary["scans_integrated"] == 96 and summary["transforms_rejected"] == {}
    assert "pose_source: tf" in (online / "mrf_mapper_params.yaml").read_text()
    values = {**load_params_file(CORRIDOR_PARAMS), "laser_x": 0.15, "laser_y": 0.05, "laser_yaw": 0.2}
    by_pose = map_bags([plan_bag(tmp_path / "pose")], values).mapper  # the same run, poses on a topic
    node_raw = read_map(online / "map_raw.yaml")
    assert node_raw.values.shape == by_pose.shape and node_raw.origin[:2] == pytest.approx(by_pose.origin)
    known = (node_raw.values >= 0) | (by_pose.raw_values >= 0)
    assert np.mean(node_raw.values[known] == by_pose.raw_values[known]) > 0.99


def test_two_namespaced_robots_map_two_bags_on_one_domain(tmp_path):
    """Two nodes in /robot1 and /robot2 on one ROS_DOMAIN_ID, each fed its own bag at the
    same time; the params file's /** key sets sigma2 in both (their filtered maps equal the
    offline ones made with sigma2 0.5, not the default 0.25)."""
    params = tmp_path / "params.yaml"
    params.write_text(CORRIDOR_PARAMS.read_text().replace("sigma2: 0.25", "sigma2: 0.5"))
    assert "sigma2: 0.5" in params.read_text() and "/**:" in params.read_text()
    simulate("corridor", tmp_path / "one", seed=8, shape=Shape(pose_type="pose"))
    simulate("corridor", tmp_path / "two", seed=9, shape=Shape(pose_type="tf"))
    env = dds_environment(next_domain_id())
    runs = [
        subprocess.Popen(
            [
                str(REPLAY),
                str(tmp_path / name),
                "--params",
                str(params),
                "--out",
                str(tmp_path / f"out_{name}"),
                "--live",
                "--rate",
                "2",
                "--namespace",
                f"/robot{k}",
                "--no-progress",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k, name in ((1, "one"), (2, "two"))
    ]
    for run in runs:
        _, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
    for k, name in ((1, "one"), (2, "two")):
        summary = json.loads((tmp_path / f"out_{name}" / "summary.json").read_text())
        assert summary["live"]["namespace"] == f"/robot{k}"
        assert summary["live"]["equal_to_offline"] == {"raw": True, "filtered": True}
        assert summary["scans_integrated"] == summary["live"]["node_scans_received"] == 96
        assert summary["parameters"]["sigma2"] == 0.5


def test_a_node_whose_numba_cache_is_empty_maps_at_once_and_loses_no_scan(tmp_path):
    """As after a fresh install: numba compiles for many seconds in the background while
    the numpy engine maps every scan (its maps are the compiled engine's, bit for bit).
    Only the node's cache is empty: mrf_replay starts the mrf_mapper it finds first under
    AMENT_PREFIX_PATH, here one that sets NUMBA_CACHE_DIR and runs the installed one."""
    simulate("corridor", tmp_path / "bag", seed=6)
    node = tmp_path / "prefix" / "lib" / "mrf_occupancy_ros" / "mrf_mapper"
    node.parent.mkdir(parents=True)
    empty_cache = tmp_path / "empty_cache"
    node.write_text(
        f'#!/bin/sh\nNUMBA_CACHE_DIR={shlex.quote(str(empty_cache))} exec {shlex.quote(str(MAPPER))} "$@"\n'
    )
    node.chmod(0o755)
    run = live(
        [
            str(tmp_path / "bag"),
            "--params",
            str(CORRIDOR_PARAMS),
            "--out",
            str(tmp_path / "out"),
            "--rate",
            "2",
        ],
        next_domain_id(),
        AMENT_PREFIX_PATH=os.pathsep.join([str(tmp_path / "prefix"), sys.prefix]),
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["live"]["node"] == str(node) and any(empty_cache.rglob("*.nbi"))  # it compiled there
    assert (
        summary["scans_read"] == summary["live"]["node_scans_received"] == summary["scans_integrated"] == 96
    )
    assert summary["live"]["equal_to_offline"] == {"raw": True, "filtered": True}
    assert summary["live"]["node_compiled_scans"] < 96  # the numpy engine mapped while numba compiled


def test_live_takes_one_bag(tmp_path):
    run = live([str(CORRIDOR), str(BAGS / "office"), "--out", str(tmp_path)], next_domain_id())
    assert run.returncode == 2 and run.stderr == "mrf_replay: --live replays one bag at a time\n"
