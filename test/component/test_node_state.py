"""The node's state file over real DDS: a map continued after SIGTERM (or SIGKILL) and a
restart is bit for bit the map of one uninterrupted run; unusable state files refuse to
start with one line or, with start_fresh, are kept aside; saves and paths stay in their
folders. The whole module uses one ROS_DOMAIN_ID (in each pytest process): its tests run one
after the other there.
"""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_srvs.srv import Trigger

from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.errors import StartupError
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.files.map_io import write_map
from mrf_occupancy_ros.files.state import load_state, save_state
from mrf_occupancy_ros.ros.node import MrfMapperNode
from support.dds import (
    FAST,
    WAIT,
    Harness,
    core_pipeline,
    dds_environment,
    grid_array,
    latched_maps,
    next_domain_id,
    ros_context,
    send,
    settings,
)
from support.drive import drive, layers_of
from support.node_process import (
    EXECUTABLE,
    diagnostics_value,
    mapper_process,
    params_file,
    publish_until_heard,
    wait_exit,
)
from support.paths import CORRIDOR

pytestmark = pytest.mark.dds

DOMAIN_ID = next_domain_id()
"""This module's own ROS_DOMAIN_ID (taken when it is imported; xdist runs a module's tests
in any order, on either worker, each worker with its own ids), so no other test's nodes are
ever seen."""
SCAN_GAP = 0.01
"""Seconds between best-effort scans into the node (its reader keeps 50: none overflows)."""

Start = Callable[..., tuple[MrfMapperNode, Harness]]


def corridor() -> tuple[list[PoseStamped], list[LaserScan]]:
    """The bundled corridor bag's poses and scans as rclpy messages."""
    with BagReader(CORRIDOR) as bag:
        recorded = list(bag.raw_messages(["/pose", "/scan"]))
    poses = [deserialize_message(data, PoseStamped) for topic, _, data in recorded if topic == "/pose"]
    scans = [deserialize_message(data, LaserScan) for topic, _, data in recorded if topic == "/scan"]
    return poses, scans


def counted(inbox: Any, key: str) -> int:
    return diagnostics_value(inbox, key) or 0


def feed(harness: Harness, poses: list[Any], scans: list[Any]) -> None:
    """Every pose, then the scans, paced, until the node has integrated them all (checked
    by its diagnostics). Its readers are best effort: frameless poses and unstamped scans
    (both rejected) go first, until the node hears one."""
    diagnostics = harness.node_diagnostics()
    integrated_before = counted(diagnostics, "scans_integrated")
    pose_publisher = harness.publisher(PoseStamped, "pose")
    publish_until_heard(harness, pose_publisher, PoseStamped(), diagnostics, "poses_received")
    for msg in poses:  # fewer than the 1000 the node's reader keeps
        pose_publisher.publish(msg)

    def frameless() -> int:  # probes still under way may arrive after the first was heard
        return counted(diagnostics, "poses_rejected.wrong_frame")

    harness.spin_until(lambda: counted(diagnostics, "poses_received") == frameless() + len(poses), "poses")
    scan_publisher = harness.publisher(LaserScan, "scan")
    publish_until_heard(harness, scan_publisher, LaserScan(), diagnostics, "scans_received")
    for msg in scans:
        scan_publisher.publish(msg)
        harness.spin_for(SCAN_GAP)
    expected = integrated_before + len(scans)
    harness.spin_until(lambda: counted(diagnostics, "scans_integrated") == expected, "every scan integrated")
    assert counted(diagnostics, "poses_rejected") == frameless() >= 1


def run_node(
    log: Path, params_path: Path, poses: list[Any], scans: list[Any], stop: int = signal.SIGTERM
) -> dict[str, Any]:
    """The executable maps ``poses`` and ``scans`` and is stopped by ``stop``; returns the
    maps it published last (latched)."""
    node = mapper_process(DOMAIN_ID, log, "--params-file", str(params_path))
    with ros_context(DOMAIN_ID) as context, node as process:
        harness = Harness(context)
        try:
            feed(harness, poses, scans)
            maps = latched_maps(harness, scans[-1].header.stamp)
        finally:
            harness.close()
        process.send_signal(stop)
        code = wait_exit(process)
    assert code == (0 if stop == signal.SIGTERM else -signal.SIGKILL), log.read_text()
    return maps


def test_sigterm_and_restart_continue_the_map_bit_for_bit(tmp_path: Path) -> None:
    poses, scans = corridor()
    half = len(scans) // 2
    state_path = tmp_path / "state" / "corridor.mrfstate"
    params_path = params_file(tmp_path, state_path=str(state_path))
    values = settings(state_path=str(state_path))
    config = params.mapper_config(values)

    run_node(tmp_path / "first.log", params_path, poses, scans[:half])
    first_half = core_pipeline(values, poses, scans[:half]).mapper
    assert layers_of(load_state(state_path, config)) == layers_of(first_half)

    # Every pose again (scans of the second half interpolate between poses of both halves).
    maps = run_node(tmp_path / "second.log", params_path, poses, scans[half:])
    uninterrupted = core_pipeline(values, poses, scans).mapper
    assert uninterrupted.grid.box != first_half.grid.box, "the second half must grow the map"
    resumed = load_state(state_path, config)
    assert layers_of(resumed) == layers_of(uninterrupted)
    np.testing.assert_array_equal(grid_array(maps["map"]), uninterrupted.filtered_values)
    np.testing.assert_array_equal(grid_array(maps["map_raw"]), uninterrupted.raw_values)
    assert (maps["map"].info.origin.position.x, maps["map"].info.origin.position.y) == uninterrupted.origin

    first_log, second_log = (tmp_path / "first.log").read_text(), (tmp_path / "second.log").read_text()
    assert f"no state file {state_path} yet: starting an empty map" in first_log
    assert f"continuing the map of {state_path}" in second_log
    for log in (first_log, second_log):
        assert f"state saved to {state_path}" in log
        assert not any(problem in log for problem in ("Traceback", "internal error", "ERROR")), log
    assert sorted(path.name for path in state_path.parent.iterdir()) == [state_path.name]


def test_sigkill_while_autosaving_leaves_a_state_the_node_continues(tmp_path: Path) -> None:
    poses, scans = corridor()
    state_path = tmp_path / "corridor.mrfstate"
    params_path = params_file(tmp_path, state_path=str(state_path), autosave_period=0.05)
    values = settings()
    run_node(tmp_path / "killed.log", params_path, poses, scans[: len(scans) // 2], stop=signal.SIGKILL)

    prefixes = core_pipeline(values, poses, [])
    saved_maps = [prefixes.mapper.raw_values.tobytes()]
    for msg in scans:
        prefixes.add_scan_msg(msg, 0.0)
        saved_maps.append(prefixes.mapper.raw_values.tobytes())
    loaded = load_state(state_path, params.mapper_config(values))  # refuse would exit 2 if it were bad
    assert loaded.raw_values.tobytes() in saved_maps[1:], "the file holds the map after some scan"
    run_node(tmp_path / "restarted.log", params_path, poses, scans[len(scans) // 2 :])
    assert "continuing the map" in (tmp_path / "restarted.log").read_text()


# -- unusable state files -------------------------------------------------------------
@pytest.fixture(scope="module")
def good_state(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = drive(count=10)
    path = tmp_path_factory.mktemp("good") / "map.mrfstate"
    save_state(path, core_pipeline(settings(), run.pose_msgs(), run.scan_msgs()).mapper)
    return path


def write_bad_state(kind: str, path: Path, good: Path) -> None:
    data = good.read_bytes()
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "corrupted":
        damaged = bytearray(data)
        damaged[len(data) // 2] ^= 0x10
        path.write_bytes(bytes(damaged))
    elif kind == "foreign":
        write_map(path.with_suffix(".yaml"), np.zeros((4, 4), np.int8), 0.1, (0.0, 0.0))
        path.with_suffix(".pgm").rename(path)
    else:  # incompatible: the node maps at 0.1 m
        save_state(path, OnlineMapper(params.mapper_config(settings(resolution=0.05))))


BAD_STATES = {
    "truncated": "is truncated or damaged",
    "corrupted": "is damaged: its checksum does not match",
    "foreign": "is not a mapper state file",
    "incompatible": "was made with other parameters: resolution is 0.05 there but 0.1 here",
}


def refusal(**overrides: Any) -> str:
    """The StartupError message of a node started with ``overrides`` (in a context of its
    own, so the half-made node goes with it)."""
    with ros_context(DOMAIN_ID) as context, pytest.raises(StartupError) as error:
        MrfMapperNode(
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in {**FAST, **overrides}.items()],
        )
    message = str(error.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("kind", BAD_STATES)
def test_an_unusable_state_file_refuses_to_start(tmp_path: Path, good_state: Path, kind: str) -> None:
    path = tmp_path / "map.mrfstate"
    write_bad_state(kind, path, good_state)
    before = path.read_bytes()
    message = refusal(state_path=str(path))
    assert message.startswith(str(path)) and BAD_STATES[kind] in message, message
    assert "on_bad_state is refuse: not starting" in message
    assert path.read_bytes() == before and len(list(tmp_path.iterdir())) == 1 + (kind == "foreign")


def test_the_executable_exits_2_with_one_line_on_an_unusable_state(tmp_path: Path, good_state: Path) -> None:
    path = tmp_path / "map.mrfstate"
    write_bad_state("truncated", path, good_state)
    command = [str(EXECUTABLE), "--ros-args", "-p", f"state_path:={path}"]
    result = subprocess.run(
        command, env=dds_environment(DOMAIN_ID), capture_output=True, text=True, timeout=WAIT
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"mrf_mapper: {message}" for message in [refusal(state_path=str(path))]
    ]


@pytest.fixture(scope="module")
def context() -> Iterator[Context]:
    with ros_context(DOMAIN_ID) as context:
        yield context


@pytest.fixture
def start(context: Context) -> Iterator[Start]:
    """``start(**overrides)``: a mapper node and a harness, both torn down after the test."""
    harnesses: list[Harness] = []

    def start(**overrides: Any) -> tuple[MrfMapperNode, Harness]:
        values = {**FAST, **overrides}
        node = MrfMapperNode(
            context=context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
        harnesses.append(Harness(context, node))
        return node, harnesses[-1]

    yield start
    for harness in harnesses:
        harness.close()


@pytest.mark.parametrize("kind", BAD_STATES)
def test_start_fresh_keeps_the_unusable_file_aside_and_maps_anew(
    start: Start, tmp_path: Path, good_state: Path, kind: str, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "states" / "map.mrfstate"
    write_bad_state(kind, path, good_state)
    before = path.read_bytes()
    node, harness = start(
        state_path=str(path), on_bad_state="start_fresh", map_save_dir=str(tmp_path / "maps")
    )
    (kept,) = [entry for entry in path.parent.iterdir() if entry.name.startswith("map.mrfstate.bad-")]
    assert kept.read_bytes() == before and not path.exists()
    assert node.mapper.shape == (0, 0)
    log = capfd.readouterr().err
    assert f"{BAD_STATES[kind]}" in log and f"kept it as {kept.name} and started an empty map" in log, log

    run = drive(count=6)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs(), "scan")
    saved = harness.call(Trigger, "/mrf_mapper/save_map", Trigger.Request())
    assert saved.success and f"state saved to {path}" in saved.message, saved.message
    assert layers_of(load_state(path, node.mapper.config)) == layers_of(node.mapper)
    assert kept.read_bytes() == before


def test_save_map_and_autosave_write_the_state(start: Start, tmp_path: Path) -> None:
    path = tmp_path / "map.mrfstate"
    node, harness = start(state_path=str(path), autosave_period=0.2, map_save_dir=str(tmp_path / "maps"))
    diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")
    run = drive(count=12)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs()[:6], "scan")
    harness.spin_until(lambda: node.state.saves >= 1 and not node.state.unsaved(node.mapper), "an autosave")
    assert layers_of(load_state(path, node.mapper.config)) == layers_of(node.mapper)
    saves, modified = node.state.saves, path.stat().st_mtime_ns
    harness.spin_for(0.6)  # three autosave periods without a change: nothing is written
    assert (node.state.saves, path.stat().st_mtime_ns) == (saves, modified)

    send(node, harness, run.scan_msgs()[6:], "scan")
    saved = harness.call(Trigger, "/mrf_mapper/save_map", Trigger.Request())
    assert saved.success, saved.message
    assert f"state saved to {path}" in saved.message and "map_raw.yaml" in saved.message
    assert layers_of(load_state(path, node.mapper.config)) == layers_of(node.mapper)
    expected = {"state_path": str(path), "state_saves": str(node.state.saves), "state_save_failures": "0"}
    harness.spin_until(
        lambda: (
            diagnostics.messages
            and {pair.key: pair.value for pair in diagnostics.latest.status[0].values}.items()
            >= expected.items()
        ),
        "the state's diagnostics",
    )
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["map.mrfstate", "maps"]


def test_a_failing_save_is_reported_and_mapping_goes_on(start: Start, tmp_path: Path) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    node, harness = start(state_path=str(blocker / "map.mrfstate"), map_save_dir=str(tmp_path / "maps"))
    diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")
    run = drive(count=8)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs()[:4], "scan")
    saved = harness.call(Trigger, "/mrf_mapper/save_map", Trigger.Request())
    assert not saved.success and "cannot write state" in saved.message
    assert (tmp_path / "maps" / "map.yaml").is_file(), "the maps are saved all the same"
    harness.spin_until(
        lambda: any("state file could not be saved" in m.status[0].message for m in diagnostics.messages),
        "an error in the diagnostics",
    )
    send(node, harness, run.scan_msgs()[4:], "scan")
    assert node.pipeline.stats.scans_integrated == len(run.scan_msgs()) and not node.internal_errors


# -- paths ----------------------------------------------------------------------------
def test_paths_with_dotdot_never_start(tmp_path: Path) -> None:
    assert "state_path must not contain '..'" in refusal(state_path=str(tmp_path / "a" / ".." / "state"))
    assert "map_save_dir must not contain '..'" in refusal(map_save_dir="../maps")
    assert not (tmp_path / "state").exists()


def test_map_save_dir_set_live_stays_relative_and_below(start: Start, tmp_path: Path) -> None:
    node, harness = start(map_save_dir=str(tmp_path / "maps"))
    for value, reason in (("/etc", "must be a relative path"), ("maps/../../x", "must not contain '..'")):
        (result,) = harness.set_parameters("mrf_mapper", map_save_dir=value)
        assert not result.successful and reason in result.reason, (value, result.reason)
    assert node.get_parameter("map_save_dir").value == str(tmp_path / "maps")
    (result,) = harness.set_parameters("mrf_mapper", map_save_dir="elsewhere/maps")
    assert result.successful and node.get_parameter("map_save_dir").value == "elsewhere/maps"


def test_a_relative_state_path_is_fixed_at_start(
    start: Start, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    node, harness = start(state_path="states/map.mrfstate")
    assert node.state is not None and node.state.path == tmp_path / "states" / "map.mrfstate"
    monkeypatch.chdir(tmp_path.parent)
    run = drive(count=4)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs(), "scan")
    assert node.state.save(node.mapper)[0]
    assert (tmp_path / "states" / "map.mrfstate").is_file() and not (tmp_path.parent / "states").exists()
