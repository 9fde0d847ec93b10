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

from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.replay import main
from mrf_occupancy_ros.bags.typestore import grid_values
from mrf_occupancy_ros.sim.cli import Shape, simulate
from mrf_occupancy_ros.sim.cli import main as simulate_cli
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


def replay_offline(bag: Path, params: Path, out: Path) -> dict:
    assert main([str(bag), "--params", str(params), "--out", str(out), "--no-progress"]) == 0
    return json.loads((out / "summary.json").read_text())


def assert_live_as_offline(online: Path, offline: Path, pose_type: str) -> dict:
    """The live run's summary says every input reached the node, which SIGINT stopped
    cleanly, and its maps are the offline ones; its map files and maps.mcap's final pair
    are the offline run's, byte for byte; the node was started with the bag's pose source.
    Returns the live summary."""
    summary = json.loads((online / "summary.json").read_text())
    assert summary["mode"] == "live" and summary["timeline_messages"] == 2  # the final pair
    live = summary["live"]
    assert live["node_exit_code"] == 0  # stopped with SIGINT: a clean shutdown
    log = (online / live["node_log"]).read_text()
    assert not any(problem in log for problem in ("Traceback", "internal error", "Failed to publish")), log
    assert live["equal_to_offline"] == {"raw": True, "filtered": True}
    assert summary["scans_read"] == summary["scans_integrated"] == live["node_scans_received"] == 96
    assert live["node_poses_received"] == summary["poses_read"]
    assert live["node_transforms_received"] == summary["transforms_read"]
    assert summary["scans_rejected"] == summary["poses_rejected"] == summary["transforms_rejected"] == {}
    for name in ("map_raw.pgm", "map_filtered.pgm", "map_raw.yaml", "map_filtered.yaml"):
        assert (online / name).read_bytes() == (offline / name).read_bytes(), name
    recorded, expected = last_grids(online / "maps.mcap"), last_grids(offline / "maps.mcap")
    for topic in ("/map", "/map_raw"):
        np.testing.assert_array_equal(recorded[topic], expected[topic])
    node_params = (online / "mrf_mapper_params.yaml").read_text()
    if pose_type == "tf":
        assert "pose_source: tf" in node_params
    else:
        expected_type = "nav_msgs/msg/Odometry" if pose_type == "odom" else "geometry_msgs/msg/PoseStamped"
        assert f"pose_type: {expected_type}" in node_params
    offline_summary = json.loads((offline / "summary.json").read_text())
    assert summary["metrics"]["raw"]["speckle_rate"] == offline_summary["metrics"]["raw"]["speckle_rate"]
    return summary


def test_two_namespaced_robots_map_a_ros1_odometry_bag_and_a_tf_bag_as_offline(tmp_path):
    """Two nodes in /robot1 and /robot2 on one ROS_DOMAIN_ID, each fed its own bag at 8x
    at the same time: a ROS 1 bag with Odometry (its messages reach the node converted to
    ROS 2 CDR, Header.seq dropped), and a rosbag2 whose scans are placed by /tf and
    /tf_static (drifting odometry, a localiser and a laser mount). The params file's /**
    key sets sigma2 in both (their filtered maps equal the offline ones made with sigma2
    0.5, not the default 0.25)."""
    params = tmp_path / "params.yaml"
    params.write_text(CORRIDOR_PARAMS.read_text().replace("sigma2: 0.25", "sigma2: 0.5"))
    assert "sigma2: 0.5" in params.read_text() and "/**:" in params.read_text()
    mount = (0.15, 0.05, 0.2)
    bags = {"robot1": tmp_path / "odom.bag", "robot2": tmp_path / "tf"}
    simulate("corridor", bags["robot1"], seed=5, shape=Shape(pose_type="odom", ros1=True))
    simulate("corridor", bags["robot2"], seed=6, shape=Shape(pose_type="tf", laser_mount=mount))
    domain_id = next_domain_id()
    runs = {
        robot: subprocess.Popen(
            [
                str(REPLAY),
                str(bag),
                "--params",
                str(params),
                "--out",
                str(tmp_path / f"live_{robot}"),
                "--live",
                "--rate",
                "8",
                "--namespace",
                f"/{robot}",
                "--no-progress",
            ],
            env=dds_environment(domain_id),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for robot, bag in bags.items()
    }
    for robot, bag in bags.items():  # offline while the live runs go on
        replay_offline(bag, params, tmp_path / f"offline_{robot}")
    for run in runs.values():
        _, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
    summaries = {
        robot: assert_live_as_offline(tmp_path / f"live_{robot}", tmp_path / f"offline_{robot}", pose_type)
        for robot, pose_type in (("robot1", "odom"), ("robot2", "tf"))
    }
    for robot, summary in summaries.items():
        assert summary["live"]["namespace"] == f"/{robot}"
        assert summary["live"]["ros_domain_id"] == str(domain_id)
        assert summary["parameters"]["sigma2"] == 0.5
    tf_summary = summaries["robot2"]
    assert tf_summary["pose_source"] == "tf: map -> odom -> base_link -> laser"
    assert tf_summary["fixed_frame"] == "map" and tf_summary["transforms_read"] > 500


def test_a_node_whose_numba_cache_is_empty_maps_at_once_and_loses_no_scan(tmp_path):
    """A rosbag2 with PoseStamped poses, as after a fresh install: numba compiles for many
    seconds in the background while the numpy engine maps every scan (its maps are the
    compiled engine's, bit for bit).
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
    domain_id = next_domain_id()
    run = live(
        [
            str(tmp_path / "bag"),
            "--params",
            str(CORRIDOR_PARAMS),
            "--out",
            str(tmp_path / "live"),
            "--rate",
            "4",
        ],
        domain_id,
        AMENT_PREFIX_PATH=os.pathsep.join([str(tmp_path / "prefix"), sys.prefix]),
    )
    assert run.returncode == 0, run.stderr
    replay_offline(tmp_path / "bag", CORRIDOR_PARAMS, tmp_path / "offline")
    summary = assert_live_as_offline(tmp_path / "live", tmp_path / "offline", "pose")
    assert summary["live"]["node"] == str(node) and any(empty_cache.rglob("*.nbi"))  # it compiled there
    assert summary["live"]["ros_domain_id"] == str(domain_id) and summary["live"]["namespace"] == "/"
    assert summary["live"]["node_compiled_scans"] < 96  # the numpy engine mapped while numba compiled


def test_live_takes_one_bag(tmp_path):
    run = live([str(CORRIDOR), str(BAGS / "office"), "--out", str(tmp_path)], next_domain_id())
    assert run.returncode == 2 and run.stderr == "mrf_replay: --live replays one bag at a time\n"


def test_live_says_the_nodes_diagnosis_when_scans_are_lost(tmp_path):
    """A localiser started 3 s into the bag: the node integrates 83 of 96 scans in map and
    says why in /diagnostics; the live replay prints that line and keeps it in summary.json."""
    bag = tmp_path / "late"
    options = ["--seed", "3", "--pose-type", "tf", "--late-localiser", "3"]
    assert simulate_cli(["corridor", str(bag), *options]) == 0
    run = live([str(bag), "--params", str(CORRIDOR_PARAMS), "--out", str(tmp_path / "out")], next_domain_id())
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["scans_integrated"] < 96 and summary["scans_rejected"]["tf_not_connected"] > 0
    (diagnosis,) = summary["diagnosis"]
    assert diagnosis.startswith(f"late: {summary['scans_integrated']}/96 scans integrated: tf_not_connected")
    assert "map -> odom starts" in diagnosis and f"mrf_replay: {diagnosis}\n" in run.stderr
