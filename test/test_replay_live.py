"""mrf_replay --live: the bag through the installed mrf_mapper node over DDS (loopback).

Each test runs the installed mrf_replay as a subprocess on its own ROS_DOMAIN_ID (70-89,
the replay tests' range) with discovery limited to localhost.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from installed import installed_script

from mrf_occupancy_ros.bag_io import BagReader
from mrf_occupancy_ros.bag_messages import grid_values
from mrf_occupancy_ros.replay import main
from mrf_occupancy_ros.sim_cli import Shape, simulate

pytestmark = pytest.mark.dds

ROOT = Path(__file__).resolve().parent.parent
CORRIDOR_PARAMS = ROOT / "bags" / "corridor_params.yaml"
REPLAY = installed_script("mrf_replay")


def live(args: list[str], domain_id: int) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        AMENT_PREFIX_PATH=sys.prefix,
        PYTHONUNBUFFERED="1",
    )
    return subprocess.run(
        [str(REPLAY), *args, "--live", "--no-progress"], env=env, capture_output=True, text=True, timeout=120
    )


def last_grids(timeline: Path) -> dict[str, np.ndarray]:
    with BagReader(timeline) as reader:
        return {m.topic: grid_values(m.message) for m in reader.messages(["/map", "/map_raw"])}


@pytest.mark.parametrize(
    ("pose_type", "ros1", "rate", "domain_id"),
    [("pose", False, 4.0, 70), ("odom", False, 8.0, 71), ("odom", True, 8.0, 73)],
    ids=["PoseStamped", "Odometry", "ROS 1 bag"],
)
def test_the_nodes_final_maps_equal_the_offline_ones(tmp_path, pose_type, ros1, rate, domain_id):
    """The ROS 1 bag's messages reach the node converted to ROS 2 CDR (Header.seq dropped)."""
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


def test_live_takes_one_bag(tmp_path):
    run = live([str(ROOT / "bags" / "corridor"), str(ROOT / "bags" / "office"), "--out", str(tmp_path)], 72)
    assert run.returncode == 2 and run.stderr == "mrf_replay: --live replays one bag at a time\n"
