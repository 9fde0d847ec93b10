"""The installed ``mrf_mapper`` executable as a subprocess over real DDS: maps equal to the
core's, throttled warnings, SIGTERM / SIGINT exit 0 (saving with save_on_shutdown), and
unusable parameters exit 2 with one line on stderr.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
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
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.map_io import occupancy_to_pixels, read_map, read_pgm

pytestmark = pytest.mark.dds

INSTALL_DIRS = (Path(sys.prefix) / "bin", Path(sys.prefix) / "lib" / "mrf_occupancy_ros")
EXECUTABLE = Path(shutil.which("mrf_mapper", path=os.pathsep.join(map(str, INSTALL_DIRS))) or "mrf_mapper")
"""The installed console script: <prefix>/bin (pip) or <prefix>/lib/<package> (setup.cfg's
script_dir, as colcon installs it)."""
CONFIG = Path(__file__).resolve().parents[1] / "config" / "mrf_mapper.yaml"


def params_file(tmp_path: Path, **overrides: Any) -> Path:
    """The shipped params file with FAST and ``overrides`` applied."""
    document = yaml.safe_load(CONFIG.read_text())
    document["mrf_mapper"]["ros__parameters"].update(FAST, **overrides)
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


def test_executable_maps_like_the_core_and_saves_on_sigterm(tmp_path: Path) -> None:
    domain_id, save_dir = next_domain_id(), tmp_path / "maps"
    path = params_file(tmp_path, map_save_dir=str(save_dir), save_on_shutdown=True)
    run = drive(count=20)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    node = mapper_process(domain_id, tmp_path / "node.log", "--params-file", str(path))
    with ros_context(domain_id) as context, node as process:
        harness = Harness(context)
        try:
            diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")
            harness.spin_until(lambda: diagnostics.messages, "the node to start", timeout=30.0)
            pose_publisher = harness.publisher(type(pose_msgs[0]), "pose")
            for msg in pose_msgs:  # reliable, depth 100 on both sides: none is lost
                pose_publisher.publish(msg)
            harness.spin_until(
                lambda: diagnostics_value(diagnostics, "poses_received") == len(pose_msgs), "poses"
            )
            scan_publisher = harness.publisher(LaserScan, "scan")
            # Best effort drops what is sent before the node's reader matches: send unstamped
            # (rejected) scans until one arrives, then the real ones.
            deadline = time.monotonic() + WAIT
            scan_publisher.publish(LaserScan())
            while not harness.wait(lambda: diagnostics_value(diagnostics, "scans_received"), 0.5):
                assert time.monotonic() < deadline, f"the node received no scan within {WAIT} s"
                scan_publisher.publish(LaserScan())
            for msg in scan_msgs:  # best effort into the node: paced so its queue never overflows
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
            diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")
            harness.spin_until(lambda: diagnostics.messages, "the node to start", timeout=30.0)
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
]


def test_unusable_parameters_exit_2_with_one_line() -> None:
    environment = dds_environment(next_domain_id())
    for ros_args, message in UNUSABLE:
        command = [str(EXECUTABLE), "--ros-args", *ros_args]
        result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=WAIT)
        assert result.returncode == 2, (ros_args, result.stderr)
        errors = [line for line in result.stderr.splitlines() if line.startswith("mrf_mapper:")]
        assert len(errors) == 1 and message in errors[0], (ros_args, result.stderr)
        assert "Traceback" not in result.stderr
