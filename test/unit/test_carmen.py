"""CARMEN log parsing: FLASER and ROBOTLASER1 lines, sentinels, malformed lines."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from mrf_occupancy_ros.datasets.carmen import parse_log, read_lines
from mrf_occupancy_ros.errors import CarmenError
from support.paths import DATASETS, needs


def flaser(ranges: list[float], x: float, y: float, theta: float, stamp: float) -> str:
    values = " ".join(f"{r:.2f}" for r in ranges)
    pose = f"{x} {y} {theta}"
    return f"FLASER {len(ranges)} {values} {pose} {pose} {stamp} host {stamp + 0.01}"


def robotlaser(ranges: list[float], start: float, resolution: float, stamp: float) -> str:
    values = " ".join(f"{r:.2f}" for r in ranges)
    fov = resolution * (len(ranges) - 1)
    return (
        f"ROBOTLASER1 0 {start} {fov} {resolution} 30.0 0.01 0 {len(ranges)} {values} 0 "
        f"1.0 2.0 0.5 1.1 2.1 0.5 0 0 0 0 0 {stamp} host {stamp}"
    )


def test_flaser_geometry_pose_and_stamp() -> None:
    log = parse_log([flaser([1.0, 2.0, 3.0, 81.9], 1.5, -2.0, 0.25, 10.5)], no_return_above=80.0)
    (scan,) = log.scans
    assert scan.stamp == 10.5
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.pi / 3)
    assert scan.angle_max == pytest.approx(math.pi / 2)
    assert (scan.laser_pose.x, scan.laser_pose.y, scan.laser_pose.yaw) == (1.5, -2.0, 0.25)
    np.testing.assert_array_equal(scan.ranges[:3], [1.0, 2.0, 3.0])
    assert scan.ranges[3] == np.inf
    assert scan.range_max == 80.0
    assert log.no_return_readings == 1


def test_sentinel_is_the_largest_reading_of_the_log() -> None:
    lines = [flaser([1.0, 50.0, 2.0], 0, 0, 0, 1.0), flaser([49.99, 3.0, 50.0], 0, 0, 0, 2.0)]
    log = parse_log(lines)
    assert log.no_return_above == pytest.approx(49.95)
    assert log.no_return_readings == 3
    assert [int(np.isinf(s.ranges).sum()) for s in log.scans] == [1, 2]


def test_robotlaser1_uses_its_own_angles() -> None:
    log = parse_log([robotlaser([1.0, 2.0, 3.0], -0.5, 0.25, 7.0)], no_return_above=29.0)
    (scan,) = log.scans
    assert scan.angle_min == -0.5
    assert scan.angle_increment == 0.25
    assert (scan.laser_pose.x, scan.laser_pose.y) == (1.0, 2.0)
    assert scan.stamp == 7.0


def test_malformed_lines_are_counted_not_fatal() -> None:
    good = flaser([1.0, 2.0, 3.0], 0, 0, 0, 1.0)
    lines = [
        "# comment",
        "PARAM robot_frontlaser_offset 0.0",
        good,
        "FLASER 3 1.0 2.0",  # truncated
        good.replace("2.00", "abc"),  # not a number
        "FLASER x",
        "ODOM 0 0 0 0 0 0 1.0 host 1.0",
    ]
    log = parse_log(lines)
    assert len(log.scans) == 1
    assert log.malformed == 3
    assert log.message_counts["ODOM"] == 1


def test_a_file_that_is_not_a_carmen_log_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(CarmenError):
        parse_log(["hello world", "this is not a log"])
    path = tmp_path / "bad.gz"
    path.write_bytes(b"\x1f\x8b\x08\x00garbage")
    with pytest.raises(CarmenError):
        read_lines(path)


def test_gzip_and_plain_files_read_alike(tmp_path: Path) -> None:
    text = flaser([1.0, 2.0, 3.0], 0, 0, 0, 1.0) + "\n"
    (tmp_path / "a.log").write_text(text)
    with gzip.open(tmp_path / "a.log.gz", "wt") as handle:
        handle.write(text)
    assert read_lines(tmp_path / "a.log") == read_lines(tmp_path / "a.log.gz")


@needs(DATASETS)
@pytest.mark.parametrize(
    ("folder", "scans", "beams", "sentinel"),
    [
        ("intel-lab", 910, 180, 81.83),
        ("fr079", 4791, 360, 81.91),
        ("aces-austin", 440, 180, 50.0),
        ("mit-csail", 406, 361, 81.91),
    ],
)
def test_shared_datasets_parse(folder: str, scans: int, beams: int, sentinel: float) -> None:
    (path,) = (DATASETS / folder).glob("*.log.gz")
    log = parse_log(read_lines(path))
    assert len(log.scans) == scans
    assert log.malformed == 0
    assert {s.ranges.size for s in log.scans} == {beams}
    assert log.no_return_above == pytest.approx(sentinel - 0.05, abs=1e-3)
    assert all(s.stamp > 0 for s in log.scans)
