"""The installed ``mrf_mapper`` executable as a subprocess over real DDS: maps equal to the
core's, throttled warnings, SIGTERM / SIGINT exit 0 (saving with save_on_shutdown), and
unusable parameters or params files exit 2 with one line on stderr.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from dds_helpers import (
    FAST,
    WAIT,
    Harness,
    assert_maps_equal,
    core_pipeline,
    dds_environment,
    drive,
    latched_maps,
    next_domain_id,
    ros_context,
    settings,
    stamp_of,
)
from geometry_msgs.msg import PoseStamped
from installed import INSTALL_DIRS, installed_script
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.files.map_io import occupancy_to_pixels, read_map, read_pgm

pytestmark = pytest.mark.dds

EXECUTABLE = installed_script("mrf_mapper")
CONFIG = Path(__file__).resolve().parents[1] / "config" / "mrf_mapper.yaml"


def params_file(tmp_path: Path, **overrides: Any) -> Path:
    """The shipped params file with FAST and ``overrides`` applied."""
    document = yaml.safe_load(CONFIG.read_text())
    document["/**"]["ros__parameters"].update(FAST, **overrides)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


@contextmanager
def mapper_process(domain_id: int, log: Path, *ros_args: str) -> Iterator[subprocess.Popen[bytes]]:
    """The executable running on ``domain_id`` (output in ``log``); killed if still running."""
    assert EXECUTABLE.is_file(), f"mrf_mapper is not installed in {INSTALL_DIRS}: run `make setup`"
    with log.open("wb") as output:
        process = subprocess.Popen(
            [str(EXECUTABLE), "--ros-args", *ros_args],
            env=dds_environment(domain_id),
            stdout=output,
            stderr=subprocess.STDOUT,
        )
        try:
            yield process
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=WAIT)


def wait_exit(process: subprocess.Popen[bytes]) -> int:
    try:
        return process.wait(timeout=WAIT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"the node did not exit within {WAIT} s") from None


def diagnostics_value(inbox: Any, key: str) -> int | None:
    """``key`` of the newest diagnostics, as an int (None before any)."""
    if not inbox.messages:
        return None
    values = {pair.key: pair.value for pair in inbox.latest.status[0].values}
    return int(values.get(key, 0))


def publish_until_heard(harness: Harness, publisher: Any, rejected: Any, diagnostics: Any, key: str) -> int:
    """Publish ``rejected`` (a message the node refuses) until the node's ``key`` counter
    (scans_received / poses_received) is above 0; returns it. The node's readers are best
    effort: what is sent before a reader has matched the probe's writer is dropped."""
    deadline = time.monotonic() + WAIT
    publisher.publish(rejected)
    while not harness.wait(lambda: diagnostics_value(diagnostics, key), 0.5):
        assert time.monotonic() < deadline, f"no {key} within {WAIT} s"
        publisher.publish(rejected)
    return diagnostics_value(diagnostics, key) or 0


def test_executable_maps_like_the_core_and_saves_on_sigterm(tmp_path: Path) -> None:
    domain_id, save_dir = next_domain_id(), tmp_path / "maps"
    path = params_file(tmp_path, map_save_dir=str(save_dir), save_on_shutdown=True)
    run = drive(count=20)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    node = mapper_process(domain_id, tmp_path / "node.log", "--params-file", str(path))
    with ros_context(domain_id) as context, node as process:
        harness = Harness(context)
        try:
            diagnostics = harness.node_diagnostics()
            # Frameless poses and unstamped scans (both rejected) until the node hears one,
            # then the real ones, paced: best effort into the node, so none may overflow its queue.
            pose_publisher = harness.publisher(PoseStamped, "pose")
            frameless = publish_until_heard(
                harness, pose_publisher, PoseStamped(), diagnostics, "poses_received"
            )
            for msg in pose_msgs:
                pose_publisher.publish(msg)
                harness.spin_for(0.01)
            harness.spin_until(
                lambda: diagnostics_value(diagnostics, "poses_received") == len(pose_msgs) + frameless,
                "poses",
            )
            assert diagnostics_value(diagnostics, "poses_rejected.wrong_frame") == frameless
            scan_publisher = harness.publisher(LaserScan, "scan")
            publish_until_heard(harness, scan_publisher, LaserScan(), diagnostics, "scans_received")
            for msg in scan_msgs:
                scan_publisher.publish(msg)
                harness.spin_for(0.03)
            harness.spin_until(
                lambda: diagnostics_value(diagnostics, "scans_integrated") == len(scan_msgs),
                "every scan integrated",
            )
            unstamped = diagnostics_value(diagnostics, "scans_rejected.zero_stamp")
            assert diagnostics_value(diagnostics, "scans_received") == len(scan_msgs) + unstamped
            assert diagnostics_value(diagnostics, "scans_rejected") == unstamped >= 1

            maps = latched_maps(harness, stamp_of(run))
            reference = core_pipeline(settings(), pose_msgs, scan_msgs).mapper
            assert_maps_equal(maps, reference, stamp_of(run))
        finally:
            harness.close()
        process.send_signal(signal.SIGTERM)
        assert wait_exit(process) == 0

    log = (tmp_path / "node.log").read_text()
    assert "saved " in log  # logged before the context shuts down: no rosout errors
    assert not any(problem in log for problem in ("Traceback", "internal error", "Failed to publish")), log
    assert "[mrf_mapper.scan.zero_stamp]: scan rejected: zero_stamp" in log
    for name, values in (("map", reference.filtered_values), ("map_raw", reference.raw_values)):
        np.testing.assert_array_equal(
            read_pgm(save_dir / f"{name}.pgm"), occupancy_to_pixels(values), err_msg=name
        )
        assert read_map(save_dir / f"{name}.yaml").origin[:2] == reference.origin


@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_shut_the_node_down_cleanly(tmp_path: Path, signal_number: int) -> None:
    domain_id = next_domain_id()
    path = params_file(tmp_path)
    node = mapper_process(domain_id, tmp_path / "node.log", "--params-file", str(path))
    with ros_context(domain_id) as context, node as process:
        harness = Harness(context)
        try:
            harness.node_diagnostics()  # the node has started
        finally:
            harness.close()
        process.send_signal(signal_number)
        assert wait_exit(process) == 0
    log = (tmp_path / "node.log").read_text()
    assert not any(problem in log for problem in ("Traceback", "internal error", "Failed to publish")), log


UNUSABLE = [
    (["-p", "free_thresh:=0.9"], "free_thresh"),  # above occupied_thresh
    (["-p", "laser_x:=1"], "laser_x"),  # an integer for a double
    (["-p", "kernel_mode:=bogus"], "kernel_mode must be one of"),
    (["-p", "resolution:=-1.0"], "resolution"),
    (["-p", "map_frame:=''"], "map_frame must be a non-empty frame id"),
    (["--log-level", "loud"], "Couldn't parse log level"),  # refused by rcl_init
    (["--no-such-flag"], "unknown ROS arguments"),
]
UNUSABLE_FILES = [
    ("missing", None, ["params file", "missing.yaml", "Error opening YAML file"]),
    (
        "malformed",
        "mrf_mapper:\n  ros__parameters:\n    resolution: [0.1\n",
        ["params file", "malformed.yaml"],
    ),
    (
        "empty_map_frame",
        "mrf_mapper:\n  ros__parameters:\n    map_frame: ''\n",
        ["map_frame must be a non-empty frame id"],
    ),
]


@pytest.fixture(scope="module")
def refusal_environment() -> dict[str, str]:
    """One domain for every run that exits at start (a node lives there for a moment at most)."""
    return dds_environment(next_domain_id())


def refusal(ros_args: list[str], environment: dict[str, str]) -> str:
    """The executable's one stderr line when it refuses to start: exit 2, no traceback."""
    command = [str(EXECUTABLE), "--ros-args", *ros_args]
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=WAIT)
    assert result.returncode == 2, (ros_args, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("mrf_mapper: "), (ros_args, result.stderr)
    assert " at /" not in lines[0], lines[0]  # rcl's source locations are left out
    assert "Traceback" not in result.stderr and not result.stdout, result.stdout
    return lines[0]


def test_unusable_parameters_exit_2_with_one_line(refusal_environment: dict[str, str]) -> None:
    for ros_args, message in UNUSABLE:
        assert message in refusal(ros_args, refusal_environment), ros_args


@pytest.mark.parametrize(
    ("name", "text", "expected"), UNUSABLE_FILES, ids=[case[0] for case in UNUSABLE_FILES]
)
def test_unusable_params_files_exit_2_with_one_line(
    tmp_path: Path, refusal_environment: dict[str, str], name: str, text: str | None, expected: list[str]
) -> None:
    path = tmp_path / f"{name}.yaml"
    if text is not None:
        path.write_text(text)
    line = refusal(["--params-file", str(path)], refusal_environment)
    assert all(part in line for part in expected), line
