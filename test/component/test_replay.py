"""mrf_replay offline: outputs, the paper's numbers, multi-bag sums, --jobs, errors."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.replay import bundled_bag, main, package_share
from mrf_occupancy_ros.bags.typestore import grid_values
from mrf_occupancy_ros.files.map_io import read_pgm
from mrf_occupancy_ros.files.params import load_params_file
from mrf_occupancy_ros.sim.cli import simulate
from support.images import read_png
from support.installed import installed_script
from support.paths import CORRIDOR, CORRIDOR_PARAMS
from support.terminal import bars_drawn, on_screen, run_module

REPLAY = installed_script("mrf_replay")


@pytest.fixture(scope="module")
def corridor_run(tmp_path_factory):
    """``mrf_replay`` with no bag (the bundled corridor), as `make run` does."""
    out = tmp_path_factory.mktemp("replay") / "out"
    assert main(["--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def final_grids(timeline: Path) -> dict[str, np.ndarray]:
    last = {}
    with BagReader(timeline) as reader:
        for message in reader.messages():
            last[message.topic] = grid_values(message.message)
    return last


def test_no_argument_replays_the_bundled_corridor_with_its_parameters(corridor_run):
    out, summary = corridor_run
    assert summary["bags"][0]["path"] == str(CORRIDOR)
    assert summary["parameters_from"] == str(CORRIDOR_PARAMS)
    assert summary["parameters"]["resolution"] == 0.1
    assert (summary["scans_read"], summary["scans_integrated"], summary["scans_rejected"]) == (96, 96, {})
    assert summary["poses_read"] == 392 and summary["combine"] == "one bag"
    assert summary["scans_per_second"] > 0 and summary["wall_seconds"] > 0
    assert sorted(p.name for p in out.iterdir()) == [
        "map_filtered.pgm", "map_filtered.yaml", "map_raw.pgm", "map_raw.yaml", "maps.mcap", "maps.png",
        "summary.json",
    ]  # fmt: skip


def test_map_files_hold_the_final_maps_of_the_timeline(corridor_run):
    out, summary = corridor_run
    grids = final_grids(out / "maps.mcap")
    for name, topic in (("map_raw", "/map_raw"), ("map_filtered", "/map")):
        metadata = yaml.safe_load((out / f"{name}.yaml").read_text())
        assert metadata["image"] == f"{name}.pgm" and metadata["resolution"] == 0.1
        assert metadata["origin"][:2] == summary["map"]["origin"]
        pixels = read_pgm(out / f"{name}.pgm")[::-1]
        values = grids[topic]
        assert pixels.shape == values.shape == (summary["map"]["rows"], summary["map"]["cols"])
        np.testing.assert_array_equal(pixels == 0, values == 100)
        np.testing.assert_array_equal(pixels == 254, values == 0)
    assert np.count_nonzero(grids["/map_raw"] >= 0) == summary["map"]["known_cells_raw"]
    pixels = read_png(out / "maps.png").astype(int)
    red = (pixels[:, :, 0] > 180) & (pixels[:, :, 1] < 90) & (pixels[:, :, 2] < 90)
    assert red.sum() > 2 * 500  # the laser's path, about 9.5 m long, over both maps


def test_maps_mcap_holds_the_final_pair_zstd_compressed_by_default(corridor_run):
    out, summary = corridor_run
    with (out / "maps.mcap").open("rb") as stream:
        reader = make_reader(stream)
        records = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
        chunks = list(reader.get_summary().chunk_indexes)
    assert [topic for topic, _, _ in records] == ["/map", "/map_raw"] and summary["timeline_messages"] == 2
    assert {chunk.compression for chunk in chunks} == {"zstd"}
    assert (
        sum(chunk.compressed_size for chunk in chunks) < sum(chunk.uncompressed_size for chunk in chunks) / 5
    )
    assert records[0][1] == records[1][1]  # one publication
    assert summary["mapping_seconds"] > 0 and summary["writing_seconds"] > 0
    assert summary["output_bytes"] == sum(p.stat().st_size for p in out.iterdir() if p.name != "summary.json")
    assert summary["fixed_frame"] == "map" and summary["scan_topic"] == "/scan"
    assert summary["pose_source"] == "topic: /pose (geometry_msgs/msg/PoseStamped) + laser_x/y/yaw"


@pytest.fixture(scope="module")
def timeline_run(tmp_path_factory):
    """The bundled corridor with the timeline at the publish period."""
    out = tmp_path_factory.mktemp("timeline") / "out"
    assert main(["--out", str(out), "--no-progress", "--timeline"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_timeline_publishes_every_period_of_bag_time_only_when_changed(timeline_run, corridor_run):
    out, summary = timeline_run
    np.testing.assert_array_equal(
        final_grids(out / "maps.mcap")["/map"], final_grids(corridor_run[0] / "maps.mcap")["/map"]
    )
    with (out / "maps.mcap").open("rb") as stream:
        records = [(c.topic, m.log_time) for _, c, m in make_reader(stream).iter_messages()]
    assert len(records) == summary["timeline_messages"]
    times = sorted({t for _, t in records})
    assert {topic for topic, _ in records} == {"/map", "/map_raw"}
    assert all(sum(1 for _, t2 in records if t2 == t) == 2 for t in times)  # map and map_raw together
    gaps = np.diff(times) / 1e9
    np.testing.assert_allclose(gaps, np.round(gaps))  # on the 1 s publish clock
    assert 19 <= len(times) <= 21  # the 19 s drive: once a second while the map changes
    with BagReader(out / "maps.mcap") as reader:
        stamps = [m.message.header.stamp for m in reader.messages(["/map"])]
    scan_stamps = {
        (m.message.header.stamp.sec, m.message.header.stamp.nanosec)
        for m in BagReader(CORRIDOR).messages(["/scan"])
    }
    assert all((stamp.sec, stamp.nanosec) in scan_stamps for stamp in stamps)  # exact, to the ns
    assert (stamps[-1].sec, stamps[-1].nanosec) == max(scan_stamps)


def test_the_corridor_reproduces_the_papers_result(corridor_run):
    """Fig. 5: the raw map is noisy; the filter removes the noise from free space and lowers
    the Brier score, and (not in the paper) erodes the walls. Numbers as in docs/replay.md."""
    _, summary = corridor_run
    raw, filtered = summary["metrics"]["raw"], summary["metrics"]["filtered"]
    assert raw["observable_cells"] == filtered["observable_cells"] == 913
    assert raw["speckle_rate"] == pytest.approx(2 / 510) and filtered["speckle_rate"] == 0.0
    assert raw["false_occupied_rate"] == pytest.approx(44 / 715) and filtered["false_occupied_rate"] == 0.0
    assert raw["brier"] == pytest.approx(0.1304, abs=5e-4) and filtered["brier"] == pytest.approx(
        0.0926, abs=5e-4
    )
    assert raw["free_recall"] == pytest.approx(0.8713, abs=5e-4)
    assert filtered["free_recall"] == pytest.approx(0.9385, abs=5e-4)
    assert raw["wall_recall"] == pytest.approx(1 / 3, abs=5e-4)
    assert filtered["wall_recall"] == pytest.approx(0.0909, abs=5e-4)


def test_single_storage_files_map_like_the_directory(tmp_path):
    simulate("corridor", tmp_path / "s", storage="sqlite3")
    values = load_params_file(CORRIDOR_PARAMS)
    maps = []
    for path in (CORRIDOR, CORRIDOR / "corridor.mcap", tmp_path / "s" / "s.db3"):
        maps.append(map_bags([plan_bag(path)], values).mapper.raw_values)
    np.testing.assert_array_equal(maps[0], maps[1])
    np.testing.assert_array_equal(maps[0], maps[2])


def test_a_resolution_other_than_the_truths_skips_metrics_with_a_note(tmp_path, capsys):
    assert main([str(CORRIDOR), "--out", str(tmp_path), "--no-progress"]) == 0  # default 0.05 m
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"] is None and "resolution" in summary["metrics_skipped"]
    assert "no metrics" in capsys.readouterr().err


def one_line_error(args, capsys) -> str:
    assert main([*args, "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mrf_replay: ") and "Traceback" not in captured.err
    return lines[0]


def test_errors_are_one_line_and_exit_code_2(tmp_path, capsys):
    out = ["--out", str(tmp_path / "out")]
    assert "no such bag" in one_line_error([str(tmp_path / "missing"), *out], capsys)
    (tmp_path / "junk.mcap").write_bytes(b"not a bag at all")
    assert "cannot open bag" in one_line_error([str(tmp_path / "junk.mcap"), *out], capsys)
    assert "no topic /laser" in one_line_error([str(CORRIDOR), "--scan-topic", "/laser", *out], capsys)
    assert "not sensor_msgs/msg/LaserScan" in one_line_error(
        [str(CORRIDOR), "--scan-topic", "/pose", *out], capsys
    )
    assert "not one of" in one_line_error([str(CORRIDOR), "--pose-topic", "/ground_truth", *out], capsys)
    (tmp_path / "bad.yaml").write_text("mrf_mapper: {ros__parameters: {resolution: -1.0}}")
    assert "resolution" in one_line_error(
        [str(CORRIDOR), "--params", str(tmp_path / "bad.yaml"), *out], capsys
    )
    data = (CORRIDOR / "corridor.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 3])
    assert "cut.mcap" in one_line_error([str(tmp_path / "cut.mcap"), *out], capsys)


def test_the_installed_executable_fails_without_a_traceback(tmp_path):
    run = subprocess.run(
        [str(REPLAY), str(tmp_path / "missing"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2
    assert run.stderr == f"mrf_replay: no such bag: {tmp_path / 'missing'}\n"


def test_the_bundled_bag_is_found_in_an_install_prefix(tmp_path, monkeypatch):
    prefix = tmp_path / "install"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "mrf_occupancy_ros").touch()
    bags = prefix / "share" / "mrf_occupancy_ros" / "bags"
    (bags / "corridor").mkdir(parents=True)
    (bags / "corridor_params.yaml").touch()
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'other'}:{prefix}")
    assert bundled_bag(source_root=tmp_path / "not_a_checkout") == (
        bags / "corridor",
        bags / "corridor_params.yaml",
    )
    assert bundled_bag() == (CORRIDOR, CORRIDOR_PARAMS)  # a source checkout comes first
    assert package_share("bags", "nothing", source_root=tmp_path) is None


def test_a_bar_of_the_scans_read_shows_on_a_terminal_only(tmp_path):
    """On a terminal, stderr gets a tqdm bar of the scans read (of the plans' 96, rate, time
    left); with --no-progress or a pipe, none; stdout is the same either way."""
    module, out = "mrf_occupancy_ros.bags.replay", str(tmp_path)
    shown = run_module(module, "--out", out, terminal=True)
    quiet = run_module(module, "--out", out, "--no-progress", terminal=True)
    piped = run_module(module, "--out", out, terminal=False)
    assert shown.returncode == quiet.returncode == piped.returncode == 0
    bars = bars_drawn(shown.stderr)
    assert bars[-1][:2] == (96, 96) and bars[-1][2] > 0 and {total for _, total, _ in bars} == {96}
    assert [line for line in on_screen(shown.stderr) if "scan/s" not in line] == quiet.stderr.split("\n")
    for run in (quiet, piped):
        assert "\r" not in run.stderr and "scan/s" not in run.stderr
    assert quiet.stderr == piped.stderr
    rate = re.compile(r"\([\d,]+ scans/s\)")  # the one number that differs from run to run
    assert "96/96 scans integrated" in shown.stdout and "\r" not in shown.stdout
    assert rate.sub("", shown.stdout) == rate.sub("", quiet.stdout) == rate.sub("", piped.stdout)
