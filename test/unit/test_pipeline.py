"""ScanPipeline: every scan ends integrated or rejected with a reason; rejected ones change no cell."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mrf_occupancy_ros.core.config import MapperConfig
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D, validate_pose, validate_scan
from mrf_occupancy_ros.errors import PoseRejected, Reason, ScanRejected
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from mrf_occupancy_ros.ingest.pose_sync import ScanSynchronizer, TopicPoses
from support.drive import snapshot
from support.messages import pose_msg, scan_msg

RESOLUTION = 0.1


NO_OFFSET = Pose2D(0.0, 0.0, 0.0)


def make_pipeline(offset: Pose2D = NO_OFFSET, max_cells: int = 100_000_000, **sync) -> ScanPipeline:
    mapper = OnlineMapper(MapperConfig(resolution=RESOLUTION, max_cells=max_cells))
    settings = {"pose_tolerance": 0.1, "max_scan_wait": 0.5, "max_waiting": 5, "buffer_span": 5.0}
    settings.update(sync)
    source = TopicPoses(settings["pose_tolerance"], settings["buffer_span"], mount=offset)
    return ScanPipeline(mapper, ScanSynchronizer(source, settings["max_scan_wait"], settings["max_waiting"]))


def accounted(pipeline: ScanPipeline) -> int:
    stats = pipeline.stats
    return stats.scans_integrated + sum(stats.scans_rejected.values()) + pipeline.scans_waiting


@pytest.fixture
def mapped() -> ScanPipeline:
    """A pipeline that has integrated a few scans along a straight drive (poses every 0.1 s)."""
    pipeline = make_pipeline()
    for k in range(20):
        pipeline.add_pose_msg(pose_msg(10.0 + 0.1 * k, 0.1 * k, 0.0, 0.05 * k), now=10.0 + 0.1 * k)
    for k in range(5):
        pipeline.add_scan_msg(scan_msg(10.05 + 0.3 * k), now=12.0)
    assert pipeline.stats.scans_integrated == 5
    return pipeline


def test_good_scans_are_integrated(mapped):
    stats = mapped.stats
    assert stats.scans_received == 5 and stats.poses_received == 20 and not stats.scans_rejected
    assert stats.newest_integrated_stamp_ns == 11_250_000_000
    assert len(stats.integration_seconds) == 5 and stats.integration_percentile(50) > 0.0
    assert mapped.mapper.observed.any() and mapped.mapper.revision == 5


def bad_scan(reason: str) -> SimpleNamespace:
    """A scan message that fails for ``reason``; stamped 10.5 (between poses) unless the stamp is bad."""
    return {
        "zero_stamp": scan_msg(0.0),
        Reason.EMPTY_SCAN: scan_msg(10.5, ranges=[]),
        Reason.BAD_INCREMENT: scan_msg(10.5, angle_increment=0.0),
        Reason.BAD_ANGLES: scan_msg(10.5, angle_min=math.nan),
        Reason.RANGE_COUNT_MISMATCH: scan_msg(10.5, angle_increment=math.pi / 30),
        Reason.BAD_RANGE_LIMITS: scan_msg(10.5, range_min=9.0),
    }[reason]


@pytest.mark.parametrize(
    "reason",
    [
        "zero_stamp",
        Reason.EMPTY_SCAN,
        Reason.BAD_INCREMENT,
        Reason.BAD_ANGLES,
        Reason.RANGE_COUNT_MISMATCH,
        Reason.BAD_RANGE_LIMITS,
    ],
)
def test_invalid_scans_are_rejected_and_change_no_cell(mapped, reason):
    before = snapshot(mapped.mapper)
    mapped.add_scan_msg(bad_scan(reason), now=12.0)
    assert mapped.stats.scans_rejected == {reason: 1}
    assert mapped.stats.scans_received == accounted(mapped) == 6
    assert snapshot(mapped.mapper) == before


def test_scan_without_a_pose_is_rejected(mapped):
    mapped.add_pose_msg(pose_msg(14.0, 5.0, 0.0, 0.0), now=14.0)  # a 2 s gap in the poses
    before = snapshot(mapped.mapper)
    mapped.add_scan_msg(scan_msg(13.0), now=14.0)
    assert mapped.stats.scans_rejected == {"no_pose_within_tolerance": 1}
    assert snapshot(mapped.mapper) == before


def test_scan_older_than_the_pose_buffer_is_rejected(mapped):
    before = snapshot(mapped.mapper)
    mapped.add_scan_msg(scan_msg(3.0), now=12.0)
    assert mapped.stats.scans_rejected == {"scan_older_than_pose_buffer": 1}
    assert snapshot(mapped.mapper) == before


def test_waiting_scans_that_expire_or_overflow_are_rejected(mapped):
    before = snapshot(mapped.mapper)
    for k in range(7):  # newer than every pose: they wait; the queue holds 5
        mapped.add_scan_msg(scan_msg(30.0 + k), now=12.0)
        assert mapped.stats.scans_received == accounted(mapped)
    assert mapped.scans_waiting == 5
    assert mapped.stats.scans_rejected == {"scan_queue_full": 2}
    mapped.poll(now=12.6)
    assert mapped.scans_waiting == 0
    assert mapped.stats.scans_rejected == {"scan_queue_full": 2, "no_pose_within_tolerance": 5}
    assert mapped.stats.scans_received == accounted(mapped)
    assert snapshot(mapped.mapper) == before


def test_paused_pipeline_rejects_and_changes_no_cell(mapped):
    before = snapshot(mapped.mapper)
    mapped.paused = True
    mapped.add_scan_msg(scan_msg(10.5), now=12.0)
    assert mapped.stats.scans_rejected == {"paused": 1}
    assert snapshot(mapped.mapper) == before
    mapped.paused = False
    mapped.add_scan_msg(scan_msg(10.5), now=12.0)
    assert mapped.stats.scans_integrated == 6


def test_a_pose_beyond_the_coordinate_limit_rejects_its_scan(mapped):
    mapped.add_pose_msg(pose_msg(13.0, 2e7, 0.0, 0.0), now=13.0)
    before = snapshot(mapped.mapper)
    mapped.add_scan_msg(scan_msg(13.0), now=13.0)
    assert mapped.stats.scans_rejected == {Reason.BAD_POSE: 1}
    assert snapshot(mapped.mapper) == before


def test_a_scan_that_would_make_the_map_too_large_is_rejected():
    pipeline = make_pipeline(max_cells=100 * 100)
    pipeline.add_pose_msg(pose_msg(1.0, 0.0, 0.0, 0.0), now=1.0)
    pipeline.add_pose_msg(pose_msg(1.1, 0.0, 0.0, 0.0), now=1.1)
    pipeline.add_scan_msg(scan_msg(1.05), now=1.1)
    assert pipeline.stats.scans_integrated == 1
    before = snapshot(pipeline.mapper)
    pipeline.add_scan_msg(scan_msg(1.06, ranges=[7.9] * 61), now=1.1)
    assert pipeline.stats.scans_rejected == {"map_too_large": 1}
    assert snapshot(pipeline.mapper) == before


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (pose_msg(13.0, 1.0, 0.0, 0.0, frame="odom"), "wrong_frame"),
        (pose_msg(0.0, 1.0, 0.0, 0.0), "zero_stamp"),
        (pose_msg(13.0, math.nan, 0.0, 0.0), Reason.BAD_POSE),
    ],
)
def test_rejected_poses_are_counted_and_not_used(mapped, msg, reason):
    before = snapshot(mapped.mapper)
    mapped.add_pose_msg(msg, now=13.0)
    assert mapped.stats.poses_rejected == {reason: 1} and mapped.stats.poses_received == 21
    assert mapped.source.buffer.newest == pytest.approx(11.9)
    assert snapshot(mapped.mapper) == before


def test_received_equals_integrated_plus_rejected_plus_waiting_throughout():
    pipeline = make_pipeline(max_waiting=3)
    rng = np.random.default_rng(4)
    reasons = [
        "zero_stamp",
        Reason.EMPTY_SCAN,
        Reason.BAD_INCREMENT,
        Reason.BAD_ANGLES,
        Reason.RANGE_COUNT_MISMATCH,
        Reason.BAD_RANGE_LIMITS,
    ]
    t = 100.0
    for step in range(300):
        t += 0.05
        choice = rng.random()
        if choice < 0.4:
            pipeline.add_pose_msg(
                pose_msg(t + rng.normal(0, 0.2), rng.normal(0, 2), rng.normal(0, 2), rng.normal()), now=t
            )
        elif choice < 0.8:
            pipeline.add_scan_msg(scan_msg(t + rng.normal(0, 0.5)), now=t)
        elif choice < 0.9:
            pipeline.add_scan_msg(bad_scan(reasons[step % len(reasons)]), now=t)
        else:
            pipeline.poll(now=t)
        assert pipeline.stats.scans_received == accounted(pipeline)
    pipeline.flush()
    assert pipeline.scans_waiting == 0
    stats = pipeline.stats
    assert stats.scans_received == stats.scans_integrated + sum(stats.scans_rejected.values())
    assert stats.scans_integrated > 20 and len(stats.scans_rejected) >= 6


def test_laser_offset_is_composed_with_the_base_pose():
    # Base at (2, 1) facing +y; the laser 0.55 m ahead, 0.15 m to the left, turned -90 deg:
    # it sits at (1.85, 1.55) facing +x. A 1 m beam straight ahead ends at (2.85, 1.55).
    pipeline = make_pipeline(offset=Pose2D(0.55, 0.15, -math.pi / 2))
    pipeline.add_pose_msg(pose_msg(1.0, 2.0, 1.0, math.pi / 2), now=1.0)
    pipeline.add_scan_msg(
        scan_msg(1.0, ranges=[1.0], angle_min=0.0, angle_max=0.0, angle_increment=0.1), now=1.0
    )
    assert pipeline.stats.scans_integrated == 1
    mapper = pipeline.mapper
    [(row, col)] = np.argwhere(mapper.raw > 0).tolist()
    ox, oy = mapper.origin
    assert (ox + (col + 0.5) * RESOLUTION, oy + (row + 0.5) * RESOLUTION) == pytest.approx((2.85, 1.55))
    free = np.argwhere(mapper.raw < 0)
    assert len(free) == 10  # x cells 18..27 on row 15
    assert set(free[:, 0].tolist()) == {row}


def test_pose_composition():
    composed = Pose2D(2.0, 1.0, math.pi / 2).compose(Pose2D(0.55, 0.15, -math.pi / 2))
    assert (composed.x, composed.y, composed.yaw) == pytest.approx((1.85, 1.55, 0.0))
    wrapped = Pose2D(0.0, 0.0, 3.0).compose(Pose2D(1.0, 0.0, 3.0))
    assert wrapped.yaw == pytest.approx(6.0 - 2 * math.pi)
    assert (wrapped.x, wrapped.y) == pytest.approx((math.cos(3.0), math.sin(3.0)))


def test_flush_and_reset(mapped):
    mapped.add_scan_msg(scan_msg(11.95), now=12.0)  # newer than every pose, 0.05 s after the newest
    mapped.add_scan_msg(scan_msg(50.0), now=12.0)
    assert mapped.scans_waiting == 2
    mapped.flush()
    assert mapped.scans_waiting == 0
    assert mapped.stats.scans_integrated == 6 and mapped.stats.scans_rejected == {
        "no_pose_within_tolerance": 1
    }
    mapped.reset()
    assert not mapped.mapper.observed.any() and mapped.stats.scans_integrated == 6


# -- scan and pose checks (scan.py) ------------------------------------------------------------


def laser_scan(count=11, angle_min=-0.5, angle_max=0.5, increment=0.1, range_min=0.1, range_max=5.0):
    return LaserScan(np.ones(count, np.float32), angle_min, angle_max, increment, range_min, range_max)


@pytest.mark.parametrize(
    ("scan", "reason"),
    [
        (laser_scan(count=0), Reason.EMPTY_SCAN),
        (laser_scan(increment=-0.1), Reason.BAD_INCREMENT),
        (laser_scan(increment=math.inf), Reason.BAD_INCREMENT),
        (laser_scan(angle_max=math.inf), Reason.BAD_ANGLES),
        (laser_scan(angle_min=0.6), Reason.BAD_ANGLES),
        (laser_scan(angle_min=-7.0, angle_max=7.0, increment=14.0 / 10), Reason.BAD_ANGLES),
        (laser_scan(count=13), Reason.RANGE_COUNT_MISMATCH),
        (laser_scan(count=9), Reason.RANGE_COUNT_MISMATCH),
        (laser_scan(range_min=-0.1), Reason.BAD_RANGE_LIMITS),
        (laser_scan(range_max=math.nan), Reason.BAD_RANGE_LIMITS),
        (laser_scan(range_min=6.0), Reason.BAD_RANGE_LIMITS),
    ],
)
def test_validate_scan_reasons(scan, reason):
    with pytest.raises(ScanRejected) as rejected:
        validate_scan(scan)
    assert rejected.value.reason == reason
    assert str(rejected.value).startswith(reason + ": ")


@pytest.mark.parametrize("count", [10, 11, 12])
def test_validate_scan_accepts_one_beam_either_way(count):
    validate_scan(laser_scan(count=count))  # drivers differ on whether angle_max is the last beam


def test_validate_pose():
    validate_pose(Pose2D(-1e7, 1e7, 10.0))
    for bad in (Pose2D(math.nan, 0, 0), Pose2D(0, 0, math.inf), Pose2D(1.0000001e7, 0, 0)):
        with pytest.raises(PoseRejected) as rejected:
            validate_pose(bad)
        assert rejected.value.reason == Reason.BAD_POSE


def test_on_integrated_reports_each_integrated_scan_and_a_failing_hook_stops_none():
    pipeline = make_pipeline(offset=Pose2D(0.5, 0.0, 0.0))
    reported, errors = [], []

    def hook(item, placement):
        reported.append((item.stamp_ns, item.frame, placement.pose))
        if len(reported) == 1:
            raise RuntimeError("a broken view")

    pipeline.on_integrated, pipeline.on_internal_error = hook, errors.append
    for k in range(5):
        pipeline.add_pose_msg(pose_msg(10.0 + 0.1 * k, 0.1 * k, 0.0, 0.0), now=10.0 + 0.1 * k)
    for stamp in (10.05, 10.15, 10.25):
        pipeline.add_scan_msg(scan_msg(stamp), now=10.5)
    pipeline.add_scan_msg(scan_msg(0.0), now=10.5)  # rejected: not reported
    assert pipeline.stats.scans_integrated == 3 and len(reported) == 3
    assert [stamp for stamp, _, _ in reported] == [10_050_000_000, 10_150_000_000, 10_250_000_000]
    assert {frame for _, frame, _ in reported} == {scan_msg(10.05).header.frame_id}
    assert reported[0][2].x == pytest.approx(0.05 + 0.5)  # the laser's pose: base (interpolated) + mount
    assert len(errors) == 1 and "a broken view" in errors[0]
