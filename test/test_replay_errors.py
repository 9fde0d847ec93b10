"""mrf_replay refuses to report success for a bag it could not map."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from mrf_occupancy_ros.bag_io import BagWriter

NS = 1_000_000_000


def test_odometry_in_the_odom_frame_maps_nothing_and_says_why(tmp_path: Path) -> None:
    bag = tmp_path / "odom_bag"
    with BagWriter(bag) as writer:
        for i in range(20):
            stamp = (100 + i) * NS // 10
            writer.write_odometry("/odom", stamp, "odom", "base_link", 0.01 * i, 0.0, 0.0)
            writer.write_scan(
                "/scan", stamp + NS // 100, "laser", np.full(90, 2.0, np.float32),
                angle_min=-1.5, angle_increment=3.0 / 89, range_min=0.1, range_max=10.0,
            )  # fmt: skip
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.replay", str(bag), "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert "no scan was integrated" in line and "wrong_frame 20" in line
    assert "Traceback" not in result.stderr
    assert not (out / "map_raw.pgm").exists()  # no 0 x 0 map that map_server cannot load
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scans_integrated"] == 0 and summary["poses_rejected"] == {"wrong_frame": 20}
