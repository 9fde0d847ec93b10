"""mrf_import_carmen: a CARMEN log becomes a rosbag2 that replay maps."""

from __future__ import annotations

import gzip
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.bags.reader import read_messages
from mrf_occupancy_ros.datasets.carmen_import import main
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.ingest.messages import header_stamp, pose_from_msg
from support.paths import CONFIG
from support.terminal import bars_drawn, run_module

IMPORTER = "mrf_occupancy_ros.datasets.carmen_import"
ROOM = 4.0  # the synthetic laser stands at the centre of a square room this wide (m)


def room_scan(
    x: float, y: float, theta: float, stamp: float, beams: int = 181, logger: float | None = None
) -> str:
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
    logger = stamp if logger is None else logger
    return f"FLASER {beams} {text} {pose} {pose} {stamp:.6f} host {logger:.6f}"


def write_log(path: Path, ipc: list[float] | None = None, logger: list[float] | None = None) -> None:
    """12 scans of the room; ``ipc`` and ``logger`` replace the stamp columns."""
    ipc = ipc or [100.0 + 0.5 * i for i in range(12)]
    lines = ["# CARMEN log", "PARAM robot_frontlaser_offset 0.0"]
    for i in range(12):
        lines.append(room_scan(-0.5 + 0.1 * i, 0.2 * math.sin(i), 0.3 * i, ipc[i], logger=(logger or ipc)[i]))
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
        [sys.executable, "-m", "mrf_occupancy_ros.bags.replay", str(bag), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    from mrf_occupancy_ros.files.map_io import read_map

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
        [sys.executable, "-m", "mrf_occupancy_ros.datasets.carmen_import", str(bad), str(tmp_path / "bag")],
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


GOOD = [100.0 + 0.5 * i for i in range(12)]
BROKEN = {
    "all zero": [0.0] * 12,
    "negative": [-50.0 + 0.5 * i for i in range(12)],
    "wrapped at 2^32": [2.0**32 - 3.0 + 0.5 * i - (2.0**32 if i > 5 else 0.0) for i in range(12)],
    "beyond int32 seconds": [3.0e9 + 0.5 * i for i in range(12)],
    "out of order": [100.0 + 0.5 * ((i * 5) % 12) for i in range(12)],
}


def stamps_of(bag: Path) -> list[float]:
    return [header_stamp(m.message) for m in read_messages(bag, ["/scan"])]


def test_unusable_stamps_fall_back_to_the_logger_column_then_to_file_order(tmp_path: Path, capsys) -> None:
    for name, broken in BROKEN.items():
        case = tmp_path / name.replace(" ", "_").replace("^", "")
        case.mkdir()
        write_log(case / "ipc.log", ipc=broken, logger=GOOD)
        assert main([str(case / "ipc.log"), str(case / "ipc")]) == 0, name
        note = capsys.readouterr().err.strip()
        assert note.startswith(
            "mrf_import_carmen: note: ipc.log: ipc_timestamp unusable ("
        ) and note.endswith("): using logger_timestamp"), note
        assert stamps_of(case / "ipc") == GOOD
        write_log(case / "both.log", ipc=broken, logger=broken)
        assert main([str(case / "both.log"), str(case / "both")]) == 0, name
        assert "stamps synthesised in file order, 0.2 s apart" in capsys.readouterr().err
        np.testing.assert_allclose(stamps_of(case / "both"), [1.0 + 0.2 * i for i in range(12)], atol=1e-9)


def test_synthesised_stamps_map_exactly_what_the_log_stamps_map(tmp_path: Path) -> None:
    """Each scan keeps its own pose, so the map does not depend on the stamps."""
    write_log(tmp_path / "good.log")
    write_log(tmp_path / "zero.log", ipc=BROKEN["all zero"])
    assert main([str(tmp_path / "good.log"), str(tmp_path / "good")]) == 0
    assert main([str(tmp_path / "zero.log"), str(tmp_path / "zero")]) == 0
    values = load_params_file(CONFIG / "real_lidar.yaml")
    good, zero = (map_bags([plan_bag(tmp_path / name)], values).mapper for name in ("good", "zero"))
    np.testing.assert_array_equal(good.raw, zero.raw)
    np.testing.assert_array_equal(good.filtered_values, zero.filtered_values)
    assert np.count_nonzero(good.raw_values == 100) > 100


def test_a_bag_named_dot_bag_is_written_and_replayed_as_rosbag2(tmp_path: Path) -> None:
    write_log(tmp_path / "intel.log")
    assert main([str(tmp_path / "intel.log"), str(tmp_path / "intel.bag")]) == 0
    assert (tmp_path / "intel.bag" / "metadata.yaml").is_file()
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrf_occupancy_ros.bags.replay",
            str(tmp_path / "intel.bag"),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "12/12 scans integrated" in result.stdout


def test_corrupt_gzip_exits_2_and_leaves_nothing(tmp_path: Path, capsys) -> None:
    log = tmp_path / "room.log"
    write_log(log)
    corrupt = tmp_path / "corrupt.log.gz"
    corrupt.write_bytes(gzip.compress(log.read_bytes())[:40] + b"\xff" * 200)
    assert main([str(corrupt), str(tmp_path / "bag2")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "bag2").exists()
    assert not list(tmp_path.glob(".*partial"))


def test_no_line_of_garbage_makes_the_importer_print_a_traceback(tmp_path: Path) -> None:
    """Random laser lines: wrong counts, huge and odd numbers, stray words; in one process
    each way the CLI is run (exit 0 or 2, never a traceback)."""
    rng = np.random.default_rng(5)
    tokens = [
        "0",
        "-1",
        "1e308",
        "-1e308",
        "nan",
        "inf",
        "3",
        "2",
        "181",
        "abc",
        "4294967296",
        "1e-320",
        "-0",
    ]
    lines = []
    for _ in range(400):
        kind = rng.choice(["FLASER", "ROBOTLASER1", "ODOM", "flaser", "FLASER"])
        count = int(rng.integers(0, 30))
        lines.append(" ".join([str(kind), *rng.choice(tokens, count).tolist()]))
        lines.append(room_scan(0.0, 0.0, 0.0, float(rng.choice([1.0, -1.0, 1e300, 0.0, 2.0**33]))))
    log = tmp_path / "garbage.log"
    log.write_text("\n".join(lines) + "\n")
    result = subprocess.run(
        [sys.executable, "-m", "mrf_occupancy_ros.datasets.carmen_import", str(log), str(tmp_path / "bag")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode in (0, 2) and "Traceback" not in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) <= 1


def test_a_bar_of_the_scans_written_shows_on_a_terminal_only(tmp_path: Path) -> None:
    """On a terminal, stderr gets a tqdm bar of the scans written (all 12, rate, time left);
    with --no-progress or a pipe, stderr stays empty; stdout is the same either way."""
    log, bag = tmp_path / "room.log", tmp_path / "bag"
    write_log(log)
    runs = []
    for options, terminal in (((), True), (("--no-progress",), True), ((), False)):
        shutil.rmtree(bag, ignore_errors=True)
        runs.append(run_module(IMPORTER, str(log), str(bag), *options, terminal=terminal))
    shown, quiet, piped = runs
    assert shown.returncode == quiet.returncode == piped.returncode == 0
    bars = bars_drawn(shown.stderr)
    assert bars[-1][:2] == (12, 12) and bars[-1][2] > 0 and {total for _, total, _ in bars} == {12}
    assert quiet.stderr == piped.stderr == ""
    assert "12 scans written" in shown.stdout and shown.stdout == quiet.stdout == piped.stdout
