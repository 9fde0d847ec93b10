"""mrf_bench at tiny sizes: the structure of its results and the numbers that are not times
(speed is measured by the benchmark, never asserted here). The live item needs DDS and is
left to the benchmark itself (--live-seconds 0)."""

import gzip
import importlib.util
import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from contextlib import contextmanager

import numpy as np
import pytest

from mrf_occupancy_ros.bench import core as bench_core
from mrf_occupancy_ros.bench import main as bench
from mrf_occupancy_ros.bench import native as bench_native
from mrf_occupancy_ros.bench import user_path
from mrf_occupancy_ros.bench.campus import BEAMS, RANGE_MAX, SIZE, campus_scans
from mrf_occupancy_ros.bench.live import cpu_seconds
from mrf_occupancy_ros.bench.scans import BUILDING_SIZE, HOKUYO, building, hokuyo_scans
from mrf_occupancy_ros.core.modes import Engine
from support.paths import CREF, needs
from support.terminal import bar_totals, on_screen, run_module


@pytest.fixture(scope="module")
def workload():
    return hokuyo_scans(4)


def test_the_building_and_its_scans_are_what_the_issue_asks_for(workload):
    world = building()
    assert world.shape == (800, 800) and world.resolution == 0.05  # 40 m x 40 m
    assert 0.02 < world.occupied.mean() < 0.1
    assert HOKUYO.count == 1081 and HOKUYO.range_max == 30.0
    assert HOKUYO.angle_increment * (HOKUYO.count - 1) == pytest.approx(np.radians(270.0))
    summary = workload.as_dict()
    assert summary["scans"] == 4 and summary["beams_per_scan"] == 1081
    assert 2.0 < summary["median_return_m"] < 10.0
    assert summary["share_returns_2_to_10_m"] > 0.6
    assert 0.01 < summary["share_no_return"] < 0.06
    for scan, pose in workload.scans:
        assert scan.ranges.size == 1081 and 0.0 < pose.x < BUILDING_SIZE and 0.0 < pose.y < BUILDING_SIZE


def test_map_size_and_memory(workload):
    result = bench_core.map_size(workload, repeats=1, engine=Engine.NUMBA)
    assert result["large_map_cells"] == [8000, 8000]  # 400 m at 0.05 m
    assert result["small_map_cells"] == [832, 832]  # 40 m plus the kernel radius, in 16-cell chunks
    assert result["bytes_per_cell"] == pytest.approx(11.0, abs=0.01)  # known cells: no layer (core/known.py)
    assert sum(result["layer_bytes_per_cell"].values()) == 11


def test_publishing_builds_4000_by_4000_maps(workload):
    result = bench_core.publishing(workload, repeats=1, engine=Engine.NUMBA)
    assert result["map_cells"] == [4000, 4000]
    assert 0 < result["changed_cells_per_scan"] < 4000 * 4000 / 10
    assert result["build_both_ms"] > 0.0 and result["serialize_both_ms"] > 0.0


def write_tiny_log(datasets):
    """datasets/tiny/tiny.log.gz: 5 scans of 181 beams."""
    folder = datasets / "tiny"
    folder.mkdir(parents=True)
    beams = " ".join(["2.0"] * 181)
    odometry = [f"{0.1 * k} 0.0 0.0 {0.1 * k} 0.0 0.0" for k in range(5)]  # stamps from 1 s: 0 is malformed
    lines = [f"FLASER 181 {beams} {odom} {k + 1}.0 host {k + 1}.0" for k, odom in enumerate(odometry)]
    (folder / "tiny.log.gz").write_bytes(gzip.compress("\n".join(lines).encode()))


def test_real_logs_are_replayed(tmp_path):
    write_tiny_log(tmp_path)
    result = bench_core.real_logs(tmp_path, engine=Engine.NUMBA, log=print)
    assert set(result) == {"tiny"}
    assert result["tiny"]["scans"] == 5 and result["tiny"]["beams"] == 181 and result["tiny"]["rejected"] == 0
    assert bench_core.real_logs(tmp_path / "absent", engine=Engine.NUMBA, log=print) == {}


BURN_CPU = """
import sys, time
while time.process_time() < float(sys.argv[1]):
    pass
print(time.process_time(), flush=True)
sys.stdin.read()
"""
"""Burns CPU until its process time reaches argv[1] s, prints it, then idles until stdin closes."""


def test_cpu_seconds_are_the_user_and_system_time_the_kernel_counts():
    """cpu_seconds(pid) (what the live item reads of the node) is the process's user +
    system time: that of this process as os.times() reports it, and that of another process
    as the CPU it burnt (process_time in it), to a clock tick."""
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    sum(k * k for k in range(300_000))
    low = os.times()
    ours = cpu_seconds(os.getpid())
    high = os.times()
    assert low.user + low.system - tick <= ours <= high.user + high.system + tick
    burner = subprocess.Popen(
        [sys.executable, "-c", BURN_CPU, "0.3"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        burnt = float(burner.stdout.readline())  # it has burnt that much and waits for its stdin
        theirs = cpu_seconds(burner.pid)
        assert burnt >= 0.3
        assert burnt - 2 * tick <= theirs <= burnt + 2 * tick, (theirs, burnt)
    finally:
        burner.communicate("", timeout=60)


def test_the_command_writes_json_markdown_and_figures(tmp_path, capsys):
    out = tmp_path / "bench"
    bench.main(
        [
            "--out",
            str(out),
            "--scans",
            "3",
            "--repeats",
            "1",
            "--live-seconds",
            "0",
            "--datasets",
            str(tmp_path),
        ]
    )
    results = json.loads((out / "bench.json").read_text())
    assert set(results) >= {
        "machine",
        "engine",
        "workload",
        "targets",
        "throughput",
        "map_size",
        "publishing",
    }
    assert results["machine"]["cores"] >= 1 and results["engine"] in ("numba", "numpy")
    for name in ("no_clearing", "clear_on_no_return"):
        item = results["throughput"][name]
        assert item["filtered_scans_per_s"] > 0 and item["raw_scans_per_s"] > 0
        assert item["filter_cost_ratio"] == pytest.approx(
            item["raw_scans_per_s"] / item["filtered_scans_per_s"], rel=0.01
        )
    # No-return beams clear 30 m: the scans observe many more cells with clearing on.
    assert (
        results["throughput"]["clear_on_no_return"]["cells_per_scan"]
        > results["throughput"]["no_clearing"]["cells_per_scan"]
    )
    table = (out / "bench.md").read_text()
    assert (
        table.startswith("| item | measured | target |") and "5. bytes per map cell | 11.00 | <= 12" in table
    )
    svg = ElementTree.parse(out / "bench.svg").getroot()
    assert svg.tag.endswith("svg") and (out / "bench.png").read_bytes().startswith(b"\x89PNG")
    captured = capsys.readouterr()  # stderr not a terminal: no bar
    assert "wrote" in captured.out and "\r" not in captured.out + captured.err


class CountingBars:
    """Bars that keep each one's total and the scans it was advanced by, by description."""

    def __init__(self):
        self.counts = {}

    @contextmanager
    def __call__(self, total, what):
        self.counts[what] = [0, total]

        def advance(scans):
            self.counts[what][0] += scans

        yield advance


def test_each_items_bar_ends_at_its_total(workload, tmp_path):
    bars = CountingBars()
    write_tiny_log(tmp_path)
    bench_core.throughput(workload, repeats=2, engine=Engine.NUMBA, bars=bars)
    bench_core.map_size(workload, repeats=1, engine=Engine.NUMBA, bars=bars)
    bench_core.real_logs(tmp_path, engine=Engine.NUMBA, log=print, bars=bars)
    assert bars.counts == {"1. per-scan update": [56, 56], "2. map size": [16, 16], "6. tiny": [5, 5]}


def test_long_items_show_a_bar_of_their_scans_on_a_terminal_only(tmp_path):
    """On a terminal, items 1, 2 and 6 draw a tqdm bar of their scans (with one repeat of 3
    scans: 2 clearings x (2 mappers x 2 runs x 3 + 3 counted cells) = 30, 2 maps x 2 runs x 3
    = 12, and the log's 5), each cleared when its item ends: the screen keeps the log lines
    of --no-progress, and stdout is the same but for the times."""
    logs = tmp_path / "logs"
    write_tiny_log(logs)
    args = ["--out", str(tmp_path / "out"), "--scans", "3", "--repeats", "1", "--live-seconds", "0"]
    args += ["--datasets", str(logs), "--cref", str(tmp_path / "no_cref")]
    shown = run_module("mrf_occupancy_ros.bench.main", *args, terminal=True)
    quiet = run_module("mrf_occupancy_ros.bench.main", *args, "--no-progress", terminal=True)
    assert shown.returncode == quiet.returncode == 0
    assert bar_totals(shown.stderr) == {"1. per-scan update": {30}, "2. map size": {12}, "6. tiny": {5}}
    assert on_screen(shown.stderr) == quiet.stderr.split("\n")
    assert "\r" not in quiet.stderr and "scan/s" not in quiet.stderr and "\r" not in shown.stdout
    number = re.compile(r"\d+(\.\d+)?")
    assert "| 6. tiny: 5 scans |" in shown.stdout
    assert number.sub("#", shown.stdout) == number.sub("#", quiet.stdout)


@pytest.mark.parametrize("argv", [["--scans", "0"], ["--repeats", "0"], ["--live-seconds", "-1"]])
def test_bad_arguments_exit_2_with_one_line(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        bench.main(["--out", str(tmp_path), *argv])
    assert exit_info.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_scan_files_round_trip_and_drop_no_returns_without_clearing(workload, tmp_path):
    path = tmp_path / "scans.bin"
    bench_native.write_scan_file(path, workload.scans, clearing=True)
    back = bench_native.read_scan_file(path)
    assert len(back) == 4
    for (scan, pose), (again, pose_again) in zip(workload.scans, back, strict=True):
        np.testing.assert_array_equal(again.ranges, scan.ranges)
        assert (again.angle_min, again.angle_increment, again.range_max) == pytest.approx(
            (scan.angle_min, scan.angle_increment, scan.range_max)
        )
        assert (pose_again.x, pose_again.y, pose_again.yaw) == (pose.x, pose.y, pose.yaw)
    bench_native.write_scan_file(path, workload.scans, clearing=False)
    skipped = bench_native.read_scan_file(path)[0][0].ranges
    assert np.isnan(skipped[np.isinf(workload.scans[0][0].ranges)]).all()


@needs(CREF / "ref_mapper.c")
def test_the_c_reference_maps_the_same_scans_into_the_same_raw_classes(workload):
    result = bench_native.compare(workload.scans, "building", CREF / "ref_mapper.c", 0.05, 1)
    assert (result["scans"], result["beams"]) == (4, 1081)
    for clearing in ("no_clearing", "clear_on_no_return"):
        item = result[clearing]
        assert item["raw_class_agreement"] >= 0.995, clearing
        assert item["ours_scans_per_s"] > 0 and item["reference_scans_per_s"] > 0
        assert ("ratio_to_octomap" in item) == (importlib.util.find_spec("octomap") is not None)


def test_the_campus_is_big_and_its_beams_long():
    scans = campus_scans(6)
    assert len(scans) == 6
    every = np.concatenate([scan.ranges for scan, _ in scans])
    returns = every[np.isfinite(every)]
    assert every.size == 6 * BEAMS and scans[0][0].range_max == RANGE_MAX
    assert 0.2 < np.mean(np.isinf(every)) < 0.8 and np.median(returns) > 10.0  # long, open views
    for _, pose in scans:
        assert 0.0 < pose.x < SIZE and 0.0 < pose.y < SIZE


@needs(CREF / "ref_mapper.c")
def test_the_user_path_item_replays_a_bag_beside_the_c_reference(tmp_path):
    """mrf_replay in a fresh process maps every scan compiled, into the C reference's raw
    classes; the item keeps its times, memory and ratios (not asserted: speed)."""
    binary = bench_native.build_reference(CREF / "ref_mapper.c", tmp_path)
    item = user_path.measure("campus", campus_scans(5), binary, 1, tmp_path)
    assert (item["scans"], item["beams"], item["compiled_scans"]) == (5, BEAMS, 5)
    # Seen by five scans, most cells are seen once: a ray that leaves a lattice corner the
    # other way in the C mapper's traversal makes a free / unknown difference (99.95 % agree
    # over the item's 2008 scans).
    assert item["raw_class_agreement"] >= 0.99 and item["map_cells"] > 10_000_000  # 80 m beams
    assert item["ratio_to_reference"] > 0 and item["whole_run_to_mapping"] > 1.0
    assert item["peak_bytes_per_cell"] > 10.0  # the layers written at least (L, F, both values)
    rows = user_path.table_rows({"campus": item})
    assert [row[0].split(" (")[0] for row in rows] == [
        "U. mrf_replay mapping_seconds / C reference",
        "U. whole run to exit / mapping_seconds",
        "U. peak memory, bytes per map cell",
    ]
