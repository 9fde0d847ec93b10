"""The installed ``mrf_mapper`` executable as a subprocess over real DDS: maps equal to the
core's, throttled warnings, SIGTERM exits 0 (saving with save_on_shutdown), and unusable
parameters or params files exit 2 with one line on stderr. (SIGINT: test_replay_live's
nodes are stopped with it, and their logs checked.)
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.files.map_io import occupancy_to_pixels, read_map, read_pgm
from support.dds import (
    WAIT,
    Harness,
    assert_maps_equal,
    core_pipeline,
    dds_environment,
    latched_maps,
    next_domain_id,
    ros_context,
    settings,
    stamp_of,
)
from support.drive import drive
from support.node_process import (
    EXECUTABLE,
    diagnostics_value,
    mapper_process,
    params_file,
    publish_until_heard,
    wait_exit,
)

pytestmark = pytest.mark.dds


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


UNUSABLE = [
    (["-p", "free_thresh:=0.9"], "free_thresh"),  # above occupied_thresh
    (["-p", "laser_x:=1"], "laser_x"),  # an integer for a double
    (["-p", "kernel_mode:=bogus"], "kernel_mode must be one of"),
    (["-p", "resolution:=-1.0"], "resolution := -1.0: Parameter resolution out of range Min: 0.001"),
    (["-p", "kernel_size:=4"], "kernel_size := 4: The parameter value for kernel_size is not a valid step"),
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
