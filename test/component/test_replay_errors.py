"""mrf_replay maps odometry in its own frame, and refuses to report success for a bag it
could not map."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.writer import BagWriter

NS = 1_000_000_000


def odometry_bag(path: Path) -> Path:
    """20 scans and Odometry in the odom frame (the robot's own odometry, no map)."""
    with BagWriter(path) as writer:
        for i in range(20):
            stamp = (100 + i) * NS // 10
            writer.write_odometry("/odom", stamp, "odom", "base_link", 0.01 * i, 0.0, 0.0)
            writer.write_scan(
                "/scan", stamp + NS // 100, "laser", np.full(90, 2.0, np.float32),
                angle_min=-1.5, angle_increment=3.0 / 89, range_min=0.1, range_max=10.0,
            )  # fmt: skip
    return path


def replay(bag: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.bags.replay", str(bag), "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_odometry_in_the_odom_frame_maps_in_odom(tmp_path: Path) -> None:
    result = replay(odometry_bag(tmp_path / "odom_bag"), tmp_path / "out")
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines()[0] == (
        "mrf_replay: odom_bag: 20 scans on /scan; "
        "poses topic: /odom (nav_msgs/msg/Odometry) + laser_x/y/yaw; fixed frame odom"
    )
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["fixed_frame"], summary["scans_integrated"], summary["poses_rejected"]) == (
        "odom",
        20,
        {},
    )
    assert "frame_id: odom" not in (tmp_path / "out" / "map_raw.yaml").read_text()  # map_server YAML


def test_a_bag_whose_every_pose_is_broken_maps_nothing_and_says_why(tmp_path: Path) -> None:
    bag = tmp_path / "broken"
    with BagWriter(bag) as writer:
        for i in range(20):
            stamp = (100 + i) * NS // 10
            writer.write_pose("/pose", stamp, "map", float("nan"), 0.0, 0.0)
            writer.write_scan(
                "/scan", stamp + NS // 100, "laser", np.full(90, 2.0, np.float32),
                angle_min=-1.5, angle_increment=3.0 / 89, range_min=0.1, range_max=10.0,
            )  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    (out / "maps.mcap").write_bytes(b"the maps of an earlier run")
    result = replay(bag, out)
    assert result.returncode == 2
    *_, line = result.stderr.strip().splitlines()
    assert "no scan was integrated" in line and "bad_pose 20" in line
    assert "Traceback" not in result.stderr
    assert not (out / "map_raw.pgm").exists()  # no 0 x 0 map that map_server cannot load
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scans_integrated"] == 0 and summary["poses_rejected"] == {"bad_pose": 20}
    assert summary["timeline_messages"] == 0  # and maps.mcap says so: no earlier run's maps
    with BagReader(out / "maps.mcap") as reader:
        assert list(reader.messages()) == []
