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
from mrf_occupancy_ros.ros.main import STARTUP_ERRORS, start, startup_message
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
            publish_until_heard(harness, pose_publisher, PoseStamped(), diagnostics, "poses_received")
            for msg in pose_msgs:
                pose_publisher.publish(msg)
                harness.spin_for(0.01)

            def frameless() -> int:  # probes still under way may arrive after the first was heard
                return diagnostics_value(diagnostics, "poses_rejected.wrong_frame") or 0

            harness.spin_until(
                lambda: diagnostics_value(diagnostics, "poses_received") == len(pose_msgs) + frameless(),
                "poses",
            )
            assert frameless() >= 1 and diagnostics_value(diagnostics, "poses_rejected") == frameless()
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


def refused_in_process(ros_args: list[str], capfd: pytest.CaptureFixture[str]) -> str:
    """The line the executable prints (startup_message) for ``ros_args``, made in this
    process by ros.main.start; nothing else reaches stdout or stderr (rcl included)."""
    capfd.readouterr()
    with pytest.raises(STARTUP_ERRORS) as error:
        start(["mrf_mapper", "--ros-args", *ros_args])
    line = f"mrf_mapper: {startup_message(error.value)}"
    assert "\n" not in line and " at /" not in line, line  # one line, rcl's source locations left out
    assert capfd.readouterr() == ("", ""), ros_args
    return line


def params_file_args(tmp_path: Path, name: str, text: str | None) -> list[str]:
    path = tmp_path / f"{name}.yaml"
    if text is not None:
        path.write_text(text)
    return ["--params-file", str(path)]


@pytest.mark.parametrize(("ros_args", "message"), UNUSABLE, ids=[" ".join(case[0]) for case in UNUSABLE])
def test_unusable_parameters_are_refused_in_one_line(
    ros_args: list[str], message: str, domain_id: int, monkeypatch: pytest.MonkeyPatch, capfd
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    assert message in refused_in_process(ros_args, capfd)


@pytest.mark.parametrize(
    ("name", "text", "expected"), UNUSABLE_FILES, ids=[case[0] for case in UNUSABLE_FILES]
)
def test_unusable_params_files_are_refused_in_one_line(
    tmp_path: Path,
    domain_id: int,
    monkeypatch: pytest.MonkeyPatch,
    capfd,
    name: str,
    text: str | None,
    expected: list[str],
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    line = refused_in_process(params_file_args(tmp_path, name, text), capfd)
    assert all(part in line for part in expected), line


@pytest.mark.parametrize(
    "case",
    [UNUSABLE[4], UNUSABLE[6], UNUSABLE_FILES[0]],  # a parameter's range, rcl_init, a missing file
    ids=["kernel_size", "log-level", "missing params file"],
)
def test_the_executable_exits_2_with_that_line_only(
    tmp_path: Path, domain_id: int, monkeypatch: pytest.MonkeyPatch, capfd, case: tuple
) -> None:
    """The executable (a process of its own: exit code 2, no traceback) prints exactly the
    line made in-process above."""
    ros_args = case[0] if len(case) == 2 else params_file_args(tmp_path, case[0], case[1])
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    expected = refused_in_process(ros_args, capfd)
    command = [str(EXECUTABLE), "--ros-args", *ros_args]
    result = subprocess.run(
        command, env=dds_environment(domain_id), capture_output=True, text=True, timeout=WAIT
    )
    assert result.returncode == 2, (ros_args, result.stderr)
    assert result.stderr == expected + "\n" and not result.stdout, result.stderr
