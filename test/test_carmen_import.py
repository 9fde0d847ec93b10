"""mrf_import_carmen: a CARMEN log becomes a rosbag2 that replay maps."""

from __future__ import annotations

import gzip
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from mrf_occupancy_ros.bag_io import read_messages
from mrf_occupancy_ros.carmen_import import main
from mrf_occupancy_ros.messages import header_stamp, pose_from_msg

ROOM = 4.0  # the synthetic laser stands at the centre of a square room this wide (m)


def room_scan(x: float, y: float, theta: float, stamp: float, beams: int = 181) -> str:
    """A FLASER line of a laser at (x, y, theta) in the square room [-2, 2]^2."""
    angles = theta - math.pi / 2 + np.arange(beams) * math.pi / (beams - 1)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (ROOM / 2 - x) / c, np.where(c < 0, (-ROOM / 2 - x) / c, np.inf))
        ty = np.where(s > 0, (ROOM / 2 - y) / s, np.where(s < 0, (-ROOM / 2 - y) / s, np.inf))
    ranges = np.minimum(tx, ty)
    ranges[::10] = 81.91  # no-return sentinel
    text = " ".join(f"{r:.3f}" for r in ranges)
    pose = f"{x:.4f} {y:.4f} {theta:.5f}"
    return f"FLASER {beams} {text} {pose} {pose} {stamp:.6f} host {stamp:.6f}"


def write_log(path: Path) -> None:
    lines = ["# CARMEN log", "PARAM robot_frontlaser_offset 0.0"]
    for i in range(12):
        lines.append(room_scan(-0.5 + 0.1 * i, 0.2 * math.sin(i), 0.3 * i, 100.0 + 0.5 * i))
        lines.append(f"ODOM 0 0 0 0 0 0 {100.0 + 0.5 * i + 0.1} host 0")
    lines.append("FLASER 3 1.0 2.0")  # malformed
    path.write_text("\n".join(lines) + "\n")


def test_import_writes_scans_and_laser_poses(tmp_path: Path, capsys) -> None:
    log = tmp_path / "room.log"
    write_log(log)
    assert main([str(log), str(tmp_path / "bag")]) == 0
    out = capsys.readouterr().out
    assert "12 scans written" in out and "1 malformed" in out
    messages = list(read_messages(tmp_path / "bag"))
    scans = [m for m in messages if m.topic == "/scan"]
    poses = [m for m in messages if m.topic == "/pose"]
    assert len(scans) == len(poses) == 12
    assert [m.topic for m in messages[:2]] == ["/pose", "/scan"]  # a pose before its scan
    first = scans[0].message
    assert first.header.frame_id == "laser"
    assert first.angle_min == np.float32(-math.pi / 2)
    assert first.angle_increment * 180 == np.float32(math.pi)
    assert np.isinf(first.ranges[::10]).all() and np.isfinite(first.ranges[1:10]).all()
    assert first.range_max < 81.91
    pose = pose_from_msg(poses[3].message)
    assert poses[3].message.header.frame_id == "map"
    assert (pose.x, pose.y) == (-0.2, round(0.2 * math.sin(3), 4))
    assert header_stamp(poses[3].message) == header_stamp(scans[3].message) == 101.5


def test_imported_bag_replays_into_the_room(tmp_path: Path) -> None:
    log = tmp_path / "room.log"
    write_log(log)
    bag = tmp_path / "bag"
    assert main([str(log), str(bag), "--storage", "sqlite3"]) == 0
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.replay", str(bag), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    from mrf_occupancy_ros.map_io import read_map

    raw = read_map(out / "map_raw.yaml")
    occupied = np.argwhere(raw.values == 100)
    # Every occupied cell lies on the room's walls (within a cell of |x| or |y| = 2 m).
    world = (occupied[:, ::-1] + 0.5) * raw.resolution + np.array(raw.origin[:2])
    on_wall = np.abs(np.abs(world) - ROOM / 2).min(axis=1) <= 1.5 * raw.resolution
    assert occupied.shape[0] > 100
    assert on_wall.all()


def test_not_a_log_exits_2_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("just some text\nand more\n")
    result = subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.carmen_import", str(bad), str(tmp_path / "bag")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "bag").exists()


def test_existing_output_is_refused(tmp_path: Path, capsys) -> None:
    log = tmp_path / "room.log"
    write_log(log)
    (tmp_path / "bag").mkdir()
    assert main([str(log), str(tmp_path / "bag")]) == 2
    assert "already exists" in capsys.readouterr().err


def test_unusable_stamps_and_corrupt_gzip_are_handled(tmp_path: Path, capsys) -> None:
    log = tmp_path / "room.log"
    write_log(log)
    lines = log.read_text().splitlines()
    lines.append(room_scan(0.0, 0.0, 0.0, 1e300))  # beyond int64 nanoseconds
    lines.append(room_scan(0.0, 0.0, 0.0, -5.0))
    log.write_text("\n".join(lines) + "\n")
    assert main([str(log), str(tmp_path / "bag")]) == 0
    assert "3 malformed" in capsys.readouterr().out
    corrupt = tmp_path / "corrupt.log.gz"
    corrupt.write_bytes(gzip.compress(log.read_bytes())[:40] + b"\xff" * 200)
    assert main([str(corrupt), str(tmp_path / "bag2")]) == 2
    assert not (tmp_path / "bag2").exists()
    assert not list(tmp_path.glob(".*partial"))
