"""Bad input over DDS: every malformed scan or pose is rejected with the right counter and
leaves both maps bit-for-bit unchanged; the node keeps mapping the good messages after it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from mrf_occupancy_ros.core.scan import Pose2D
from support.dds import (
    Launcher,
    assert_maps_equal,
    core_pipeline,
    latched_maps,
    send,
    settings,
    stamp_of,
)
from support.drive import drive, snapshot
from support.ros_messages import pose_msg, time_msg

pytestmark = pytest.mark.dds

Mutation = Callable[[Any], None]


def assign(**fields: Any) -> Mutation:
    def mutate(msg: Any) -> None:
        for name, value in fields.items():
            setattr(msg, name, value)

    return mutate


def orientation(**fields: float) -> Mutation:
    return lambda msg: [setattr(msg.pose.orientation, name, value) for name, value in fields.items()]


def position(**fields: float) -> Mutation:
    return lambda msg: [setattr(msg.pose.position, name, value) for name, value in fields.items()]


def zero_stamp(msg: Any) -> None:
    msg.header.stamp = Time(sec=0, nanosec=0)


def wrong_frame(msg: Any) -> None:
    msg.header.frame_id = "odom"


BAD_SCANS: list[tuple[str, str, Mutation]] = [
    ("too_few_ranges", "range_count_mismatch", lambda msg: setattr(msg, "ranges", msg.ranges[:60])),
    ("too_many_ranges", "range_count_mismatch", lambda msg: setattr(msg, "ranges", msg.ranges + msg.ranges)),
    ("no_ranges", "empty_scan", lambda msg: setattr(msg, "ranges", msg.ranges[:0])),
    ("zero_increment", "bad_angle_increment", assign(angle_increment=0.0)),
    (
        "negative_increment",
        "bad_angle_increment",
        lambda msg: setattr(msg, "angle_increment", -msg.angle_increment),
    ),
    ("nan_increment", "bad_angle_increment", assign(angle_increment=math.nan)),
    ("inf_increment", "bad_angle_increment", assign(angle_increment=math.inf)),
    ("range_min_above_range_max", "bad_range_limits", assign(range_min=9.0, range_max=8.0)),
    ("nan_range_max", "bad_range_limits", assign(range_max=math.nan)),
    ("zero_stamp", "zero_stamp", zero_stamp),
]
BAD_POSES: list[tuple[str, str, Mutation]] = [
    ("nan_quaternion", "bad_pose", orientation(x=math.nan)),
    ("inf_quaternion", "bad_pose", orientation(w=math.inf)),
    ("zero_quaternion", "bad_pose", orientation(x=0.0, y=0.0, z=0.0, w=0.0)),
    ("nan_position", "bad_pose", position(x=math.nan)),
    ("inf_position", "bad_pose", position(y=-math.inf)),
    ("wrong_frame", "wrong_frame", wrong_frame),
    ("zero_stamp", "zero_stamp", zero_stamp),
]


def reject_each(
    node: Any, harness: Any, topic: str, good: Any, cases: list[tuple[str, str, Mutation]]
) -> None:
    """Send ``good`` spoilt by each case: the case's counter (only) goes up by one and no
    cell of either map changes."""
    counters = node.pipeline.stats.scans_rejected if topic == "scan" else node.pipeline.stats.poses_rejected
    for name, reason, mutate in cases:
        bad = copy.deepcopy(good)
        mutate(bad)
        before, counted = snapshot(node.mapper), dict(counters)
        send(node, harness, [bad], topic)
        assert dict(counters) == {**counted, reason: counted.get(reason, 0) + 1}, name
        assert snapshot(node.mapper) == before, name


def test_bad_scans_are_rejected_and_change_no_cell(launch: Launcher) -> None:
    node, harness = launch()
    run = drive(count=12)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs[:6], "scan")
    reject_each(node, harness, "scan", scan_msgs[6], BAD_SCANS)
    send(node, harness, scan_msgs[6:], "scan")

    reference = core_pipeline(settings(), pose_msgs, scan_msgs)
    assert_maps_equal(latched_maps(harness, stamp_of(run)), reference.mapper, stamp_of(run))
    stats = node.pipeline.stats
    assert stats.scans_received == len(scan_msgs) + len(BAD_SCANS)
    assert stats.scans_integrated == len(scan_msgs) and sum(stats.scans_rejected.values()) == len(BAD_SCANS)


def test_bad_poses_are_rejected_and_kept_out_of_the_pose_buffer(
    launch: Launcher, capfd: pytest.CaptureFixture[str]
) -> None:
    node, harness = launch()
    run = drive(count=12)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs[:6], "pose")
    send(node, harness, scan_msgs[:4], "scan")
    capfd.readouterr()
    # Spoilt copies of the next pose: had any entered the buffer, scans near it would move.
    reject_each(node, harness, "pose", pose_msgs[6], BAD_POSES)
    assert len(node.pipeline.source) == 6
    # One warning per reason within the throttle window (five bad_pose rejections, one line).
    log = capfd.readouterr().err
    for reason in ("bad_pose", "wrong_frame", "zero_stamp"):
        assert log.count(f"[mrf_mapper.pose.{reason}]: pose rejected: {reason} (1 so far)") == 1, log
    assert log.count("pose rejected") == 3, log
    send(node, harness, pose_msgs[6:], "pose")
    send(node, harness, scan_msgs[4:], "scan")

    reference = core_pipeline(settings(), pose_msgs, scan_msgs)
    assert_maps_equal(latched_maps(harness, stamp_of(run)), reference.mapper, stamp_of(run))


def test_scans_outside_the_pose_buffer_are_rejected(launch: Launcher) -> None:
    node, harness = launch(max_scan_wait=0.2)
    run = drive(count=8)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs[:3], "scan")
    stats = node.pipeline.stats
    before = snapshot(node.mapper)

    too_old = copy.deepcopy(scan_msgs[3])
    too_old.header.stamp.sec -= 60
    send(node, harness, [too_old], "scan")
    assert stats.scans_rejected == {"scan_older_than_pose_buffer": 1}

    future = copy.deepcopy(scan_msgs[3])
    future.header.stamp.sec += 3600
    send(node, harness, [future], "scan")
    assert node.pipeline.scans_waiting == 1  # it may wait max_scan_wait for a pose ...
    harness.spin_until(lambda: stats.scans_rejected["no_pose_within_tolerance"] == 1, "the wait to end")
    assert node.pipeline.scans_waiting == 0  # ... and then none is near enough
    assert snapshot(node.mapper) == before

    send(node, harness, scan_msgs[3:], "scan")
    reference = core_pipeline(settings(), pose_msgs, scan_msgs)
    assert_maps_equal(latched_maps(harness, stamp_of(run)), reference.mapper, stamp_of(run))


def test_a_scan_that_would_grow_the_map_past_max_cells_is_rejected(launch: Launcher) -> None:
    node, harness = launch(max_cells=20_000)
    run = drive(count=8, between_poses=False)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs[:4], "scan")
    before = snapshot(node.mapper)

    far_stamp = run.pose_stamps[-1] + 1.0
    send(
        node, harness, [pose_msg("geometry_msgs/msg/PoseStamped", far_stamp, Pose2D(250.0, 0.0, 0.0))], "pose"
    )
    far_scan = copy.deepcopy(scan_msgs[0])
    far_scan.header.stamp = time_msg(far_stamp)
    send(node, harness, [far_scan], "scan")
    assert node.pipeline.stats.scans_rejected == {"map_too_large": 1}
    assert snapshot(node.mapper) == before
    assert node.mapper.shape[0] * node.mapper.shape[1] <= 20_000

    send(node, harness, scan_msgs[4:], "scan")
    assert node.pipeline.stats.scans_integrated == len(scan_msgs)


def test_an_unexpected_exception_is_counted_not_raised(
    launch: Launcher, monkeypatch: pytest.MonkeyPatch
) -> None:
    node, harness = launch()
    run = drive(count=6)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")

    def broken(*args: Any) -> None:
        raise RuntimeError("simulated bug")

    stats = node.pipeline.stats
    monkeypatch.setattr(node.pipeline, "add_scan_msg", broken)
    harness.publisher(type(scan_msgs[0]), "scan").publish(scan_msgs[0])
    harness.spin_until(lambda: stats.scans_rejected["internal_error"] == 1, "the scan callback to fail")
    monkeypatch.setattr(node, "publish_maps", broken)
    harness.spin_until(lambda: node.internal_errors["publish"] > 0, "the publish timer to fail")
    monkeypatch.undo()

    send(node, harness, scan_msgs, "scan")  # the node is still mapping
    assert stats.scans_integrated == len(scan_msgs)

    def reported(msg: DiagnosticArray) -> bool:
        values = {pair.key: pair.value for pair in msg.status[0].values}
        return values.get("scans_rejected.internal_error") == "1" and "internal_errors.publish" in values

    harness.spin_until(lambda: any(map(reported, diagnostics.messages)), "diagnostics of the errors")
    assert any(msg.status[0].level == DiagnosticStatus.ERROR for msg in diagnostics.messages)
