"""Reading LaserScan and pose messages: plain objects, rclpy messages and rosbags messages."""

import array
import math
from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest

from mrf_occupancy_ros.core.scan import validate_scan
from mrf_occupancy_ros.errors import PoseRejected, Reason, Rejected
from mrf_occupancy_ros.ingest.messages import (
    check_frame,
    header_stamp,
    pose_from_msg,
    scan_from_msg,
    stamp_seconds,
    yaw_from_quaternion,
)
from support.messages import header, pose_stamped, quaternion_of, scan_msg, stamp_ns

STAMP = 12.5
THREE_BEAMS = {"angle_min": -0.5, "angle_max": 0.5, "angle_increment": 0.5, "range_max": 10.0}
three_beam_scan = partial(scan_msg, STAMP, **THREE_BEAMS, intensities=[])
"""A 3-beam LaserScan of the given ranges stamped 12.5 s (``fields`` override the geometry)."""


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, math.pi / 2, 3.0, -3.0])
def test_yaw_from_quaternion(yaw):
    assert yaw_from_quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) == pytest.approx(
        yaw, abs=1e-12
    )
    # Not normalised: the same rotation.
    assert yaw_from_quaternion(0.0, 0.0, 3 * math.sin(yaw / 2), 3 * math.cos(yaw / 2)) == pytest.approx(
        yaw, abs=1e-12
    )
    # With roll and pitch the heading is still the ZYX yaw.
    assert yaw_from_quaternion(*quaternion_of(0.1, -0.2, yaw)) == pytest.approx(yaw, abs=1e-12)


def test_yaw_of_a_half_turn():
    assert abs(yaw_from_quaternion(0.0, 0.0, 1.0, 0.0)) == pytest.approx(math.pi)
    assert yaw_from_quaternion(0.0, 0.0, -math.sqrt(0.5), math.sqrt(0.5)) == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize(
    "q",
    [(0.0, 0.0, 0.0, 0.0), (1e-12, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, math.inf, 1.0)],
    ids=["zero", "tiny", "nan", "inf"],
)
def test_bad_quaternions_are_rejected(q):
    with pytest.raises(PoseRejected) as rejected:
        yaw_from_quaternion(*q)
    assert rejected.value.reason == Reason.BAD_POSE


def test_stamps():
    assert stamp_seconds(SimpleNamespace(sec=3, nanosec=250_000_000)) == 3.25
    assert header_stamp(SimpleNamespace(header=header(stamp_ns(1), "map"))) == pytest.approx(1e-9)
    assert header_stamp(SimpleNamespace(header=header(stamp_ns(12_500_000_000), "map"))) == 12.5
    with pytest.raises(Rejected) as rejected:
        header_stamp(SimpleNamespace(header=header(stamp_ns(0), "map")))
    assert rejected.value.reason == Reason.ZERO_STAMP


def test_frames():
    check_frame(SimpleNamespace(header=header(STAMP, "map")), "map")
    check_frame(SimpleNamespace(header=header(STAMP, "/map")), "map")
    check_frame(SimpleNamespace(header=header(STAMP, "map")), "/map")
    for wrong in ("odom", "", "map2", "base_link"):
        with pytest.raises(Rejected) as rejected:
            check_frame(SimpleNamespace(header=header(STAMP, wrong)), "map")
        assert rejected.value.reason == Reason.WRONG_FRAME


def test_scan_from_msg_with_array_array_ranges():
    msg = three_beam_scan(array.array("f", [1.0, math.nan, math.inf]), angle_min=-0.25, range_max=8.0)
    scan = scan_from_msg(msg)
    assert scan.ranges.dtype == np.float32
    np.testing.assert_array_equal(scan.ranges, np.array([1.0, np.nan, np.inf], np.float32))
    assert (scan.angle_min, scan.angle_max, scan.angle_increment) == (-0.25, 0.5, 0.5)
    assert (scan.range_min, scan.range_max) == (0.1, 8.0)
    assert all(type(v) is float for v in (scan.angle_min, scan.angle_max, scan.range_min))


def test_scan_from_msg_with_numpy_ranges():
    for dtype in (np.float32, np.float64):
        scan = scan_from_msg(three_beam_scan(np.array([1.5, 2.5, 3.5], dtype=dtype)))
        assert scan.ranges.dtype == np.float32
        np.testing.assert_array_equal(scan.ranges, [1.5, 2.5, 3.5])
        validate_scan(scan)


def test_scan_from_msg_with_no_ranges():
    for ranges in (array.array("f"), np.zeros(0, np.float32)):
        scan = scan_from_msg(three_beam_scan(ranges))
        assert scan.ranges.dtype == np.float32 and scan.ranges.size == 0


def test_pose_from_each_message_type():
    q = quaternion_of(0.0, 0.0, 0.7)
    stamped = pose_stamped(STAMP, 1.0, -2.0, orientation=q)
    with_covariance = SimpleNamespace(
        header=header(STAMP, "map"), pose=SimpleNamespace(pose=stamped.pose, covariance=[0.0] * 36)
    )
    odometry = SimpleNamespace(
        header=header(STAMP, "map"), child_frame_id="base_link", pose=with_covariance.pose, twist=None
    )
    for msg in (stamped, with_covariance, odometry):
        pose = pose_from_msg(msg)
        assert (pose.x, pose.y) == (1.0, -2.0) and pose.yaw == pytest.approx(0.7)


@pytest.mark.parametrize(
    ("x", "y", "z", "q"),
    [
        (math.nan, 0.0, 0.0, (0, 0, 0, 1)),
        (0.0, math.inf, 0.0, (0, 0, 0, 1)),
        (0.0, 0.0, math.nan, (0, 0, 0, 1)),
        (0.0, 0.0, 0.0, (0, 0, 0, 0)),
    ],
)
def test_bad_poses_are_rejected(x, y, z, q):
    with pytest.raises(PoseRejected) as rejected:
        pose_from_msg(pose_stamped(STAMP, x, y, z, q))
    assert rejected.value.reason == Reason.BAD_POSE


def test_real_rclpy_messages():
    # Message classes only: no rclpy.init, no DDS.
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    geometry_msgs = pytest.importorskip("geometry_msgs.msg")
    nav_msgs = pytest.importorskip("nav_msgs.msg")
    msg = sensor_msgs.LaserScan()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 250_000_000
    msg.angle_min, msg.angle_max, msg.angle_increment = -1.0, 1.0, 1.0
    msg.range_min, msg.range_max = 0.1, 5.0
    msg.ranges = [1.0, 2.0, float("inf")]
    assert isinstance(msg.ranges, array.array)
    scan = scan_from_msg(msg)
    np.testing.assert_array_equal(scan.ranges, np.array([1.0, 2.0, np.inf], np.float32))
    assert header_stamp(msg) == 7.25
    q = quaternion_of(0.0, 0.0, -2.0)
    for kind in (geometry_msgs.PoseStamped, geometry_msgs.PoseWithCovarianceStamped, nav_msgs.Odometry):
        pose_msg = kind()
        inner = pose_msg.pose.pose if hasattr(pose_msg.pose, "pose") else pose_msg.pose
        inner.position.x, inner.position.y = 3.0, 4.0
        inner.orientation.x, inner.orientation.y, inner.orientation.z, inner.orientation.w = q
        pose = pose_from_msg(pose_msg)
        assert (pose.x, pose.y) == (3.0, 4.0) and pose.yaw == pytest.approx(-2.0)
    with pytest.raises(Rejected):
        header_stamp(geometry_msgs.PoseStamped())  # zero stamp by default


def test_rosbags_messages():
    typesys = pytest.importorskip("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    time_t = store.types["builtin_interfaces/msg/Time"]
    header_t = store.types["std_msgs/msg/Header"]
    scan_t = store.types["sensor_msgs/msg/LaserScan"]
    msg = scan_t(
        header=header_t(stamp=time_t(sec=3, nanosec=5), frame_id="laser"),
        angle_min=0.0,
        angle_max=0.2,
        angle_increment=0.1,
        time_increment=0.0,
        scan_time=0.0,
        range_min=0.05,
        range_max=4.0,
        ranges=np.array([0.5, np.nan, 3.0], dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )
    scan = scan_from_msg(msg)
    np.testing.assert_array_equal(scan.ranges, np.array([0.5, np.nan, 3.0], np.float32))
    assert header_stamp(msg) == pytest.approx(3.000000005)
    validate_scan(scan)
    point_t, quat_t = store.types["geometry_msgs/msg/Point"], store.types["geometry_msgs/msg/Quaternion"]
    pose_t, stamped_t = store.types["geometry_msgs/msg/Pose"], store.types["geometry_msgs/msg/PoseStamped"]
    q = quaternion_of(0.0, 0.0, 1.25)
    pose_msg = stamped_t(
        header=header_t(stamp=time_t(sec=3, nanosec=0), frame_id="map"),
        pose=pose_t(
            position=point_t(x=-1.0, y=0.5, z=0.0), orientation=quat_t(x=q[0], y=q[1], z=q[2], w=q[3])
        ),
    )
    pose = pose_from_msg(pose_msg)
    assert (pose.x, pose.y) == (-1.0, 0.5) and pose.yaw == pytest.approx(1.25)
    check_frame(pose_msg, "map")
