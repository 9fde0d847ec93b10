"""Pose buffer and scan/pose time synchronisation."""

import math

import pytest

from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.errors import Reason
from mrf_occupancy_ros.ingest.pose_sync import (
    Matched,
    PoseBuffer,
    ScanSynchronizer,
    TopicPoses,
    Unmatched,
    interpolate,
    wrap_angle,
)


def approx_pose(pose: Pose2D, x: float, y: float, yaw: float, abs_tol: float = 1e-12) -> bool:
    return (
        pose.x == pytest.approx(x, abs=abs_tol)
        and pose.y == pytest.approx(y, abs=abs_tol)
        and wrap_angle(pose.yaw - yaw) == pytest.approx(0.0, abs=abs_tol)
    )


def synchronizer(
    pose_tolerance: float = 0.1, max_scan_wait: float = 0.5, max_waiting: int = 100, buffer_span: float = 30.0
) -> ScanSynchronizer:
    return ScanSynchronizer(TopicPoses(pose_tolerance, buffer_span), max_scan_wait, max_waiting)


def add_pose(sync: ScanSynchronizer, stamp: float, pose: Pose2D, now: float) -> list:
    """A pose into the synchroniser's pose topic source; the scans it resolves."""
    sync.source.add(stamp, pose)
    return sync.poll(now)


def test_wrap_angle():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_angle(7.0) == pytest.approx(7.0 - 2 * math.pi)
    assert wrap_angle(math.pi) == math.pi
    assert abs(wrap_angle(-math.pi)) == pytest.approx(math.pi)  # -pi and pi are the same heading


def test_interpolation_is_linear_in_position():
    pose = interpolate(Pose2D(1.0, -2.0, 0.2), Pose2D(3.0, 2.0, 0.6), 0.25)
    assert approx_pose(pose, 1.5, -1.0, 0.3)
    assert approx_pose(interpolate(Pose2D(1, 2, 0.1), Pose2D(5, 6, 0.3), 0.0), 1, 2, 0.1)
    assert approx_pose(interpolate(Pose2D(1, 2, 0.1), Pose2D(5, 6, 0.3), 1.0), 5, 6, 0.3)


@pytest.mark.parametrize(
    ("yaw0", "yaw1", "fraction", "expected"),
    [
        (math.pi - 0.1, -math.pi + 0.1, 0.5, math.pi),  # across +pi: the short way, not through 0
        (-math.pi + 0.1, math.pi - 0.1, 0.25, -math.pi + 0.05),
        (math.pi - 0.2, -math.pi + 0.2, 0.75, -math.pi + 0.1),
        (0.1, -0.1, 0.5, 0.0),
        (3.0, -3.0, 0.5, math.pi),
    ],
)
def test_yaw_takes_the_shortest_arc_across_pi(yaw0, yaw1, fraction, expected):
    pose = interpolate(Pose2D(0, 0, yaw0), Pose2D(0, 0, yaw1), fraction)
    assert approx_pose(pose, 0, 0, expected)
    assert -math.pi < pose.yaw <= math.pi


def test_buffer_interpolates_between_bracketing_poses_and_returns_exact_stamps():
    buffer = PoseBuffer()
    buffer.add(10.0, Pose2D(0.0, 0.0, 0.0))
    buffer.add(10.2, Pose2D(2.0, 0.0, 0.2))
    assert approx_pose(buffer.interpolate(10.05, tolerance=0.1), 0.5, 0.0, 0.05)
    assert buffer.interpolate(10.2, tolerance=0.0) == Pose2D(2.0, 0.0, 0.2)
    assert buffer.interpolate(10.3, tolerance=1.0) is None  # not bracketed
    assert buffer.interpolate(9.9, tolerance=1.0) is None
    buffer.add(20.0, Pose2D(3.0, 0.0, 0.0))
    assert buffer.interpolate(15.0, tolerance=1.0) is None  # both neighbours too far
    assert buffer.nearest(19.5, tolerance=0.6) == Pose2D(3.0, 0.0, 0.0)
    assert buffer.nearest(15.0, tolerance=1.0) is None


def test_out_of_order_poses_are_sorted_and_equal_stamps_replace():
    buffer = PoseBuffer()
    for stamp in (3.0, 1.0, 2.0, 5.0, 4.0):
        buffer.add(stamp, Pose2D(stamp, 0.0, 0.0))
    assert len(buffer) == 5 and buffer.oldest == 1.0 and buffer.newest == 5.0 and buffer.duration == 4.0
    assert approx_pose(buffer.interpolate(2.5, 1.0), 2.5, 0.0, 0.0)
    assert approx_pose(buffer.interpolate(4.25, 1.0), 4.25, 0.0, 0.0)
    buffer.add(2.0, Pose2D(-1.0, 0.0, 0.0))
    assert len(buffer) == 5 and buffer.interpolate(2.0, 0.0) == Pose2D(-1.0, 0.0, 0.0)


def test_buffer_span_bound():
    buffer = PoseBuffer(span=1.0, capacity=1000)
    for k in range(50):
        buffer.add(0.1 * k, Pose2D(k, 0, 0))
    assert buffer.newest == pytest.approx(4.9)
    assert buffer.oldest >= buffer.newest - 1.0 - 1e-9
    assert buffer.duration <= 1.0 + 1e-9
    # A pose older than the span is dropped right away.
    buffer.add(1.0, Pose2D(0, 0, 0))
    assert buffer.oldest >= buffer.newest - 1.0 - 1e-9


def test_buffer_capacity_bound():
    buffer = PoseBuffer(span=1000.0, capacity=10)
    for k in range(25):
        buffer.add(float(k), Pose2D(k, 0, 0))
    assert len(buffer) == 10 and buffer.oldest == 15.0 and buffer.newest == 24.0


def test_clear_empties_the_buffer():
    buffer = PoseBuffer()
    buffer.add(1.0, Pose2D(0, 0, 0))
    buffer.clear()
    assert len(buffer) == 0 and buffer.oldest is None and buffer.newest is None and buffer.duration == 0.0
    assert buffer.nearest(1.0, 10.0) is None


# -- the synchroniser -------------------------------------------------------------------------


def test_a_scan_between_poses_is_matched_at_once():
    sync = synchronizer(pose_tolerance=0.1)
    assert add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0) == []
    assert add_pose(sync, 1.1, Pose2D(1, 0, 0), now=1.1) == []
    [result] = sync.add_scan(1.04, "scan", now=1.1)
    assert isinstance(result, Matched) and result.item == "scan" and result.stamp == 1.04
    assert approx_pose(result.placement.pose, 0.4, 0.0, 0.0, abs_tol=1e-9)
    assert sync.waiting == 0


def test_a_scan_newer_than_every_pose_waits_for_a_later_pose():
    sync = synchronizer(pose_tolerance=0.1, max_scan_wait=0.5)
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    assert sync.add_scan(1.05, "a", now=1.05) == []
    assert sync.add_scan(1.08, "b", now=1.08) == []
    assert sync.waiting == 2
    assert sync.poll(now=1.2) == []  # wait not over, no pose yet
    results = add_pose(sync, 1.1, Pose2D(1, 0, math.pi / 2), now=1.2)
    assert [r.item for r in results] == ["a", "b"] and all(isinstance(r, Matched) for r in results)
    assert approx_pose(results[0].placement.pose, 0.5, 0.0, math.pi / 4, abs_tol=1e-9)
    assert approx_pose(results[1].placement.pose, 0.8, 0.0, 0.4 * math.pi, abs_tol=1e-9)
    assert sync.waiting == 0


def test_a_waiting_scan_expires_after_max_scan_wait():
    sync = synchronizer(pose_tolerance=0.1, max_scan_wait=0.5)
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    sync.add_scan(1.05, "near", now=2.0)  # within tolerance of the newest pose
    sync.add_scan(1.5, "far", now=2.0)
    assert sync.poll(now=2.49) == [] and sync.waiting == 2
    results = sync.poll(now=2.5)
    assert sync.waiting == 0
    near, far = results
    assert isinstance(near, Matched) and near.placement.pose == Pose2D(0, 0, 0)  # nearest pose, held
    assert isinstance(far, Unmatched) and far.reason == Reason.NO_POSE


def test_a_stalled_caller_does_not_use_up_the_wait():
    """With stall_after (the node's), a gap between calls longer than it (the executor was
    starved while poses queued) is not counted: the scan is matched by the queued pose. The
    same gap without stall_after (offline) ends the wait."""
    for stall_after in (0.2, None):
        sync = ScanSynchronizer(TopicPoses(0.1, 30.0), 0.5, 100, stall_after=stall_after)
        add_pose(sync, 1.45, Pose2D(0, 0, 0), now=1.45)
        assert sync.add_scan(1.5, "late", now=1.5) == []
        assert sync.poll(now=1.6) == [] and sync.poll(now=1.7) == []  # a responsive caller
        stalled = sync.poll(now=4.0)  # 2.3 s without a call, past the 2.0 s deadline
        if stall_after is None:  # the wait ended: the nearest pose, held, not the queued one
            assert len(stalled) == 1 and stalled[0].placement.pose == Pose2D(0, 0, 0) and sync.waiting == 0
            continue
        assert stalled == [] and sync.waiting == 1
        (result,) = add_pose(sync, 1.55, Pose2D(1, 0, 0), now=4.01)  # the queued pose, read now
        assert isinstance(result, Matched) and approx_pose(result.placement.pose, 0.5, 0.0, 0.0, 1e-9)
        # A caller that keeps calling while no pose comes still ends the wait.
        sync.add_scan(1.9, "no pose", now=4.05)
        ended = [r for now in (4.1, 4.2, 4.3, 4.4, 4.5, 4.6) for r in sync.poll(now)]
        assert [r.item for r in ended] == ["no pose"] and ended[0].reason == Reason.NO_POSE


def test_flush_resolves_every_waiting_scan():
    sync = synchronizer(pose_tolerance=0.1, max_scan_wait=100.0)
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    for k in range(3):
        sync.add_scan(1.05 + k, k, now=1.0)
    results = sync.flush()
    assert [type(r) for r in results] == [Matched, Unmatched, Unmatched]
    assert sync.waiting == 0 and sync.flush() == []


def test_a_scan_without_a_close_pose_is_rejected():
    sync = synchronizer(pose_tolerance=0.1)
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    add_pose(sync, 3.0, Pose2D(1, 0, 0), now=3.0)
    [result] = sync.add_scan(2.0, "gap", now=3.0)
    assert isinstance(result, Unmatched) and result.reason == Reason.NO_POSE
    [result] = sync.add_scan(1.09, "close", now=3.0)  # bracketed, 0.09 s from a pose
    assert isinstance(result, Matched)
    assert approx_pose(result.placement.pose, 0.045, 0.0, 0.0, abs_tol=1e-9)


def test_a_scan_older_than_the_buffer_is_rejected_as_too_old():
    sync = synchronizer(pose_tolerance=0.1, buffer_span=1.0)
    for k in range(30):
        add_pose(sync, 10.0 + 0.1 * k, Pose2D(k, 0, 0), now=10.0 + 0.1 * k)
    [result] = sync.add_scan(5.0, "old", now=13.0)
    assert isinstance(result, Unmatched) and result.reason == Reason.TOO_OLD
    [result] = sync.add_scan(
        sync.source.buffer.oldest - 0.05, "just", now=13.0
    )  # within tolerance of the oldest
    assert isinstance(result, Matched)


def test_the_waiting_queue_is_bounded():
    sync = synchronizer(pose_tolerance=0.1, max_scan_wait=100.0, max_waiting=3)
    results = []
    for k in range(5):
        results += sync.add_scan(float(k), k, now=0.0)
    assert sync.waiting == 3
    assert [(r.item, r.reason) for r in results] == [(0, Reason.QUEUE_FULL), (1, Reason.QUEUE_FULL)]
    later = add_pose(sync, 4.0, Pose2D(0, 0, 0), now=0.0)
    assert [r.item for r in later] == [2, 3, 4]
    assert [type(r) for r in later] == [Unmatched, Unmatched, Matched]  # 2, 3 not within 0.1 s


def test_poses_arriving_out_of_order_still_resolve_scans():
    sync = synchronizer(pose_tolerance=0.1)
    add_pose(sync, 2.0, Pose2D(2, 0, 0), now=2.0)
    add_pose(sync, 1.9, Pose2D(1.9, 0, 0), now=2.0)  # late
    [result] = sync.add_scan(1.95, "s", now=2.0)
    assert isinstance(result, Matched) and approx_pose(result.placement.pose, 1.95, 0.0, 0.0, abs_tol=1e-9)


def test_clear_forgets_poses_and_waiting_scans():
    sync = synchronizer()
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    sync.add_scan(2.0, "w", now=1.0)
    sync.clear()
    assert sync.waiting == 0 and len(sync.source) == 0


def test_a_clock_jump_back_restarts_the_buffer_instead_of_starving_it():
    buffer = PoseBuffer(span=30.0)
    for t in range(1000, 1011):
        buffer.add(float(t), Pose2D(float(t), 0.0, 0.0))
    for t in range(1, 12):  # the simulator restarted: time runs from 1 s again
        buffer.add(float(t), Pose2D(float(t), 0.0, 0.0))
    assert (buffer.oldest, buffer.newest, len(buffer)) == (1.0, 11.0, 11)
    assert buffer.interpolate(5.5, tolerance=1.0) == Pose2D(5.5, 0.0, 0.0)
    buffer.add(0.5, Pose2D(0.0, 0.0, 0.0))  # late, but within the span of the newest: kept
    assert len(buffer) == 12


def test_a_caller_behind_on_its_inputs_keeps_ended_waits_open():
    """inputs_behind (the node's: poses received but not yet read) keeps a scan whose wait
    has ended waiting, for the poses queued behind it; once the caller has caught up, a
    scan that gets no pose ends at its deadline; a full queue still pushes the oldest out."""
    sync = synchronizer(pose_tolerance=0.1, max_scan_wait=0.5, max_waiting=3)
    add_pose(sync, 1.0, Pose2D(0, 0, 0), now=1.0)
    assert sync.add_scan(1.5, "queued behind", now=1.5) == []  # its wait ends at 2.0
    sync.inputs_behind = True
    assert add_pose(sync, 1.1, Pose2D(0.1, 0, 0), now=2.2) == [] and sync.poll(now=5.0) == []
    (result,) = add_pose(sync, 1.55, Pose2D(1, 0, 0), now=5.0)
    assert isinstance(result, Matched) and result.item == "queued behind"
    for k in range(4):  # still behind: the fourth scan pushes the first out
        results = sync.add_scan(2.0 + k, f"scan {k}", now=5.0 + k)
    (pushed,) = results
    assert pushed.item == "scan 0" and pushed.reason == Reason.QUEUE_FULL and sync.waiting == 3
    sync.inputs_behind = False  # caught up: the ended waits end
    ended = sync.poll(now=8.0)  # scan k waited until 5.5 + k
    assert [r.item for r in ended] == ["scan 1", "scan 2"] and {r.reason for r in ended} == {Reason.NO_POSE}
    assert sync.poll(now=8.49) == [] and [r.item for r in sync.poll(now=8.5)] == ["scan 3"]
