"""The mrf_mapper node in-process over real DDS (loopback, one ROS_DOMAIN_ID per test): maps
equal to the core's on the same input, pose types, best-effort publishers, laser offset,
services, diagnostics (and the throttled log of a scan whose integration fails).

The test spins the node and a probe node in one executor from its own thread, and sends
each message only after the node has handled the previous one, so the node integrates
exactly the scans the core reference integrates, in the same order.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_srvs.srv import SetBool, Trigger

from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.files.map_io import occupancy_to_pixels, read_map, read_pgm
from mrf_occupancy_ros.ingest.messages import POSE_TYPES
from mrf_occupancy_ros.ros.health import WARN_THROTTLE
from support.dds import (
    BYTES_PER_CELL,
    MAP_QOS,
    Inbox,
    Launcher,
    assert_maps_equal,
    core_pipeline,
    grid_array,
    latched_maps,
    send,
    settings,
    stamp_of,
)
from support.drive import assert_nontrivial, drive, snapshot

pytestmark = pytest.mark.dds


def test_published_maps_equal_the_core_result(launch: Launcher) -> None:
    node, harness = launch()
    run = drive(count=25)  # scans half way between poses: the pose is interpolated
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs, "scan")

    maps = latched_maps(harness, scan_msgs[-1].header.stamp)
    reference = core_pipeline(settings(), pose_msgs, scan_msgs)
    assert reference.stats.scans_integrated == node.pipeline.stats.scans_integrated == len(scan_msgs)
    assert_maps_equal(maps, reference.mapper, scan_msgs[-1].header.stamp)
    assert_nontrivial(grid_array(maps["map_raw"]))
    assert not np.array_equal(grid_array(maps["map"]), grid_array(maps["map_raw"]))

    # Nothing changes, so nothing is published again.
    inbox = harness.inbox(OccupancyGrid, "map", MAP_QOS)
    harness.spin_until(lambda: inbox.messages, "the latched map")
    harness.spin_for(0.4)  # eight publish periods
    assert len(inbox.messages) == 1
    assert not node.internal_errors


@pytest.mark.parametrize("pose_type", POSE_TYPES)
def test_each_pose_type(launch: Launcher, pose_type: str) -> None:
    node, harness = launch(pose_type=pose_type)
    run = drive(count=12, between_poses=False)
    send(node, harness, run.pose_msgs(pose_type), "pose")
    send(node, harness, run.scan_msgs(), "scan")

    expected = OnlineMapper(params.mapper_config(settings()))
    for scan, base in zip(run.scans, run.poses, strict=True):
        expected.insert_scan(scan, base)
    assert_maps_equal(latched_maps(harness, stamp_of(run)), expected, stamp_of(run))


def test_laser_offset_moves_the_laser_on_the_base(launch: Launcher) -> None:
    offset = Pose2D(0.15, -0.05, 0.4)
    node, harness = launch(laser_x=offset.x, laser_y=offset.y, laser_yaw=offset.yaw)
    # Best-effort publishers (the other tests': reliable) match the node's best-effort readers.
    harness.publisher(LaserScan, "scan", qos_profile_sensor_data)
    harness.publisher(PoseStamped, "pose", qos_profile_sensor_data)
    run = drive(count=12, between_poses=False, laser_offset=offset)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs(), "scan")

    expected = OnlineMapper(params.mapper_config(settings()))
    ignoring_offset = OnlineMapper(params.mapper_config(settings()))
    for scan, base in zip(run.scans, run.poses, strict=True):
        c, s = math.cos(base.yaw), math.sin(base.yaw)
        laser = Pose2D(
            base.x + c * offset.x - s * offset.y, base.y + s * offset.x + c * offset.y, base.yaw + offset.yaw
        )
        expected.insert_scan(scan, laser)
        ignoring_offset.insert_scan(scan, base)
    maps = latched_maps(harness, stamp_of(run))
    assert_maps_equal(maps, expected, stamp_of(run))
    assert expected.shape != ignoring_offset.shape or not np.array_equal(
        expected.raw_values, ignoring_offset.raw_values
    ), "the offset must make a difference, or this test could not fail"


def diagnostics_values(msg: DiagnosticArray) -> dict[str, str]:
    (status,) = msg.status
    return {pair.key: pair.value for pair in status.values}


def test_diagnostics_count_everything(launch: Launcher, monkeypatch: pytest.MonkeyPatch) -> None:
    node, harness = launch()
    run = drive(count=10)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs, "scan")
    inbox = harness.inbox(DiagnosticArray, "/diagnostics")
    harness.spin_until(lambda: inbox.messages, "diagnostics")
    mismatched = run.scan_msgs()[0]
    mismatched.ranges = mismatched.ranges[:50]
    wrong_frame = run.pose_msgs()[0]
    wrong_frame.header.frame_id = "odom"
    send(node, harness, [mismatched], "scan")
    send(node, harness, [wrong_frame], "pose")
    done = len(inbox.messages)
    harness.spin_until(lambda: len(inbox.messages) > done + 1, "two more diagnostics")

    values = diagnostics_values(inbox.latest)
    assert {key: values[key] for key in values if key.startswith(("scans", "poses"))} == {
        "scans_received": str(len(scan_msgs) + 1),
        "scans_integrated": str(len(scan_msgs)),
        "scans_waiting": "0",
        "scans_rejected": "1",
        "scans_rejected.range_count_mismatch": "1",
        "poses_received": str(len(pose_msgs) + 1),
        "poses_rejected": "1",
        "poses_rejected.wrong_frame": "1",
    }
    assert values["pose_buffer_poses"] == str(len(pose_msgs))
    assert float(values["pose_buffer_span_s"]) == pytest.approx(
        run.pose_stamps[-1] - run.pose_stamps[0], abs=1e-3
    )
    assert 0.0 < float(values["integration_time_p50_ms"]) <= float(values["integration_time_p99_ms"])
    # Receipt to the end of integration: at least the integration itself, scan by scan.
    assert 0.0 < float(values["latency_p50_ms"]) <= float(values["latency_p99_ms"])
    assert float(values["latency_p50_ms"]) >= float(values["integration_time_p50_ms"])
    assert float(values["latency_p99_ms"]) >= float(values["integration_time_p99_ms"])
    rows, cols = node.mapper.shape
    assert (values["map_height"], values["map_width"]) == (str(rows), str(cols))
    assert values["map_cells"] == str(rows * cols) and rows * cols > 0
    assert values["map_bytes"] == str(BYTES_PER_CELL * rows * cols)
    assert values["paused"] == "false"

    statuses = [msg.status[0] for msg in inbox.messages]
    assert all(
        status.name == "mrf_mapper: mapping" and status.hardware_id == "/mrf_mapper" for status in statuses
    )
    assert [status.level for status in statuses][-1] == DiagnosticStatus.OK  # nothing new rejected
    assert any(status.level == DiagnosticStatus.WARN and "rejected" in status.message for status in statuses)
    assert not node.internal_errors

    # Scans whose integration raises: counted, an ERROR status, one log line per throttle period.
    rosout = harness.inbox(Log, "/rosout", 100)

    def insert_scan(*_: object) -> None:
        raise RuntimeError("injected integration failure")

    monkeypatch.setattr(node.mapper, "insert_scan", insert_scan)
    started = time.monotonic()
    send(node, harness, run.scan_msgs()[:3], "scan")
    periods = 1 + int((time.monotonic() - started) / WARN_THROTTLE)  # 1 unless the machine is very slow
    assert node.pipeline.stats.scans_rejected["internal_error"] == 3
    done = len(inbox.messages)
    harness.spin_until(lambda: len(inbox.messages) > done, "diagnostics after the failures")
    status = inbox.latest.status[0]
    assert (status.level, status.message) == (DiagnosticStatus.ERROR, "mapping; 3 internal errors")
    values = diagnostics_values(inbox.latest)
    assert (values["scans_rejected.internal_error"], values["scans_integrated"]) == ("3", str(len(scan_msgs)))

    def integration_errors() -> list[Log]:
        return [log for log in rosout.messages if log.name == "mrf_mapper.internal.integration"]

    harness.spin_until(integration_errors, "the integration error on /rosout")
    harness.spin_for(0.3)
    logs = integration_errors()
    assert 1 <= len(logs) <= periods < 3, "three failures, at most one line per throttle period"
    assert logs[0].level == Log.ERROR
    assert logs[0].msg.startswith("internal error integrating a scan:\nTraceback")
    assert "RuntimeError: injected integration failure" in logs[0].msg
    assert not node.internal_errors  # counted by the pipeline, as rejected scans


def test_save_map_writes_both_maps_inside_map_save_dir(launch: Launcher, tmp_path: Path) -> None:
    save_dir = tmp_path / "maps" / "nested"
    node, harness = launch(map_save_dir=str(save_dir))
    empty = harness.call(Trigger, "/mrf_mapper/save_map", Trigger.Request())
    assert not empty.success and "empty" in empty.message
    assert not save_dir.exists()

    run = drive(count=12)
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, run.scan_msgs(), "scan")
    maps = latched_maps(harness, stamp_of(run))
    save_dir.mkdir(parents=True)
    outside = tmp_path / "precious.txt"
    outside.write_text("keep me")
    (save_dir / "map.pgm").symlink_to(outside)  # replaced, never written through

    saved = harness.call(Trigger, "/mrf_mapper/save_map", Trigger.Request())
    assert saved.success, saved.message
    assert outside.read_text() == "keep me"
    assert sorted(path.name for path in save_dir.iterdir()) == [
        "map.pgm",
        "map.yaml",
        "map_raw.pgm",
        "map_raw.yaml",
    ]
    assert not (save_dir / "map.pgm").is_symlink()
    for name in ("map", "map_raw"):
        published = grid_array(maps[name])
        pixels = read_pgm(save_dir / f"{name}.pgm")
        np.testing.assert_array_equal(pixels, occupancy_to_pixels(published), err_msg=name)
        metadata = yaml.safe_load((save_dir / f"{name}.yaml").read_text())
        assert metadata["image"] == f"{name}.pgm" and metadata["mode"] == "trinary"
        assert metadata["origin"] == [*node.mapper.origin, 0.0] and metadata["resolution"] == 0.1
        # What map_server loads from the files is the published map (unknown stays unknown).
        np.testing.assert_array_equal(read_map(save_dir / f"{name}.yaml").values, published, err_msg=name)


def test_pause_drops_scans_and_reset_clears_both_maps(launch: Launcher) -> None:
    node, harness = launch()
    run = drive(count=16)
    scan_msgs = run.scan_msgs()
    send(node, harness, run.pose_msgs(), "pose")
    send(node, harness, scan_msgs[:8], "scan")

    paused = harness.call(SetBool, "/mrf_mapper/pause", SetBool.Request(data=True))
    assert paused.success and "paused" in paused.message
    before = snapshot(node.mapper)
    send(node, harness, scan_msgs[8:11], "scan")
    assert snapshot(node.mapper) == before
    assert node.pipeline.stats.scans_rejected["paused"] == 3
    assert harness.call(SetBool, "/mrf_mapper/pause", SetBool.Request(data=False)).success
    send(node, harness, scan_msgs[11:], "scan")
    assert node.pipeline.stats.scans_integrated == 8 + len(scan_msgs[11:])
    latched_maps(harness, scan_msgs[-1].header.stamp)

    shape = node.mapper.shape
    reset = harness.call(Trigger, "/mrf_mapper/reset", Trigger.Request())
    assert reset.success and "cleared" in reset.message
    raw, filtered = (
        harness.inbox(OccupancyGrid, "map_raw", MAP_QOS),
        harness.inbox(OccupancyGrid, "map", MAP_QOS),
    )

    def cleared(inbox: Inbox) -> bool:
        return bool(inbox.messages) and bool((grid_array(inbox.latest) == -1).all())

    harness.spin_until(lambda: cleared(raw) and cleared(filtered), "both maps cleared")
    assert grid_array(raw.latest).shape == grid_array(filtered.latest).shape == shape  # the extent is kept
    assert not node.mapper.raw.any() and not node.mapper.filtered.any() and not node.mapper.observed.any()

    # Mapping goes on after a reset, with the poses already received.
    send(node, harness, [run.scan_msgs()[0]], "scan")
    assert node.mapper.observed.any()
    assert not node.internal_errors


@pytest.mark.parametrize("late", [True, False], ids=["taken 2 s after receipt", "on time"])
def test_a_node_behind_on_its_pose_queue_keeps_a_scan_waiting_for_the_queued_pose(
    launch: Launcher, late: bool
) -> None:
    """rclpy's MessageInfo says when DDS received a pose: one taken 2 s after that means
    more are queued unread, so a scan whose wait has ended keeps waiting, and the pose
    taken next places it. On time, the same wait ends: the scan is rejected. The callbacks
    are called as the executor calls them (the node is not spun meanwhile)."""
    node, _ = launch(pose_tolerance=0.01, max_scan_wait=0.05)
    run = drive(count=2, between_poses=False)  # a scan at each pose's stamp
    (first, second), scan = run.pose_msgs(), run.scan_msgs()[1]
    lag_ns = 2_000_000_000 if late else 0
    node._on_pose(first, {"received_timestamp": time.time_ns() - lag_ns})
    node._on_scan(scan)  # newer than every pose: it waits
    time.sleep(0.1)  # longer than max_scan_wait
    node._on_poll_timer()
    stats = node.pipeline.stats
    if not late:
        assert stats.scans_rejected == {"no_pose_within_tolerance": 1} and node.pipeline.scans_waiting == 0
        return
    assert node.pipeline.scans_waiting == 1 and not stats.scans_rejected
    node._on_pose(second, {"received_timestamp": time.time_ns() - lag_ns // 2})
    assert stats.scans_integrated == 1 and not stats.scans_rejected
    assert node.backlog.lag == pytest.approx(1.0, abs=0.1)
