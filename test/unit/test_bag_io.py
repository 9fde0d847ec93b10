"""bag_io: rosbag2 writing and reading of LaserScan, PoseStamped, Odometry, OccupancyGrid."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.interfaces import QosDurability, QosReliability

from mrf_occupancy_ros.bags.reader import BagReader, read_messages
from mrf_occupancy_ros.bags.typestore import TYPESTORE, grid_values
from mrf_occupancy_ros.bags.writer import BagWriter, mcap_file
from mrf_occupancy_ros.errors import BagError
from mrf_occupancy_ros.ingest.messages import header_stamp, pose_from_msg, scan_from_msg
from support.paths import BAGS

T0 = 1_700_000_000_123_456_789
GRID = np.array([[0, 100, -1], [100, 0, 0]], dtype=np.int8)


def write_sample(path, storage="mcap"):
    ranges = np.array([1.0, np.inf, np.nan, 0.5], dtype=np.float32)
    with BagWriter(path, storage, custom_data={"origin": "test"}) as bag:
        bag.write_grid("/ground_truth", T0 - 10, "map", GRID, 0.1, (-1.5, 2.0))
        bag.write_pose("/pose", T0, "map", 1.0, -2.0, 0.75)
        bag.write_scan(
            "/scan", T0 + 5_000_000, "laser", ranges,
            angle_min=-0.3, angle_increment=0.2, range_min=0.1, range_max=10.0, scan_time=0.1,
        )  # fmt: skip
        bag.write_odometry("/odom", T0 + 7, "map", "base_link", 3.0, 4.0, -2.5, speed=0.4, yaw_rate=0.1)
    return ranges


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_of_every_message_kind(tmp_path, storage):
    ranges = write_sample(tmp_path / "bag", storage)
    messages = list(read_messages(tmp_path / "bag"))
    assert [m.topic for m in messages] == ["/ground_truth", "/pose", "/odom", "/scan"]  # log-time order
    truth, pose, odom, scan = (m.message for m in messages)
    assert [m.log_time_ns for m in messages] == [T0 - 10, T0, T0 + 7, T0 + 5_000_000]  # = stamps
    assert header_stamp(pose) == pytest.approx(T0 * 1e-9, abs=1e-6)
    assert pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec == T0
    got = pose_from_msg(pose)
    assert (got.x, got.y, got.yaw) == pytest.approx((1.0, -2.0, 0.75))
    core = scan_from_msg(scan)
    np.testing.assert_array_equal(core.ranges, ranges)
    assert core.angle_max == pytest.approx(-0.3 + 3 * 0.2, abs=1e-6)  # the last beam's angle
    assert (scan.header.frame_id, scan.scan_time) == ("laser", pytest.approx(0.1))
    odom_pose = pose_from_msg(odom)
    assert (odom_pose.x, odom_pose.y, odom_pose.yaw) == pytest.approx((3.0, 4.0, -2.5))
    assert (odom.child_frame_id, odom.twist.twist.linear.x) == ("base_link", pytest.approx(0.4))
    np.testing.assert_array_equal(grid_values(truth), GRID)
    assert (truth.info.resolution, truth.info.origin.position.x) == (pytest.approx(0.1), -1.5)


def test_ground_truth_is_offered_transient_local_and_scans_best_effort(tmp_path):
    write_sample(tmp_path / "bag")
    metadata = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = [entry["topic_metadata"] for entry in metadata["topics_with_message_count"]]
    qos = {topic["name"]: topic["offered_qos_profiles"] for topic in topics}
    assert qos["/ground_truth"][0]["durability"] == "transient_local"
    assert qos["/ground_truth"][0]["reliability"] == "reliable"
    assert qos["/ground_truth"][0]["depth"] == 1
    assert qos["/scan"][0]["reliability"] == "best_effort"
    assert qos["/pose"][0]["durability"] == "volatile"
    assert metadata["custom_data"] == {"origin": "test"}
    with BagReader(tmp_path / "bag") as reader:  # and rosbags reads it back
        (profile,) = reader.offered_qos("/ground_truth")
        assert reader.offered_qos("/nothing") == []
        assert profile.durability == QosDurability.TRANSIENT_LOCAL
        assert profile.reliability == QosReliability.RELIABLE


def test_the_mcap_library_reads_what_rosbags_wrote(tmp_path):
    write_sample(tmp_path / "bag")
    with (tmp_path / "bag" / "bag.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        records = list(reader.iter_messages())
    schemas = {channel.topic: schema.name for schema, channel, _ in records}
    assert schemas == {
        "/ground_truth": "nav_msgs/msg/OccupancyGrid",
        "/pose": "geometry_msgs/msg/PoseStamped",
        "/scan": "sensor_msgs/msg/LaserScan",
        "/odom": "nav_msgs/msg/Odometry",
    }
    scan_record = next(m for _, c, m in records if c.topic == "/scan")
    assert scan_record.log_time == T0 + 5_000_000
    scan = TYPESTORE.deserialize_cdr(scan_record.data, "sensor_msgs/msg/LaserScan")
    assert scan.ranges.tolist()[:2] == [1.0, math.inf]


def test_reader_opens_directories_and_single_storage_files(tmp_path):
    write_sample(tmp_path / "m")
    write_sample(tmp_path / "s", "sqlite3")
    for path in (tmp_path / "m", tmp_path / "m" / "m.mcap", tmp_path / "s" / "s.db3"):
        with BagReader(path) as reader:
            assert reader.topics["/scan"] == "sensor_msgs/msg/LaserScan"
            assert reader.message_count() == 4
            assert reader.message_count(["/pose", "/scan"]) == 2
            assert [m.topic for m in reader.messages(["/scan"])] == ["/scan"]
            assert [t for t, _, _ in reader.raw_messages(["/nothing"])] == []


def test_mcap_file_writes_one_file_and_no_staging(tmp_path):
    with mcap_file(tmp_path / "maps.mcap") as bag:
        bag.write_grid("/map", T0, "map", GRID, 0.05, (0.0, 0.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.mcap"]
    (message,) = read_messages(tmp_path / "maps.mcap")
    np.testing.assert_array_equal(grid_values(message.message), GRID)
    with pytest.raises(RuntimeError), mcap_file(tmp_path / "failed.mcap") as bag:
        bag.write_grid("/map", T0, "map", GRID, 0.05, (0.0, 0.0))
        raise RuntimeError("writing failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.mcap"]


def test_errors_are_bag_errors(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="not a rosbag2"):
        BagReader(tmp_path / "notes.txt")
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    with pytest.raises(BagError, match="cannot open bag"):
        BagReader(tmp_path / "junk.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="neither a rosbag2 directory"):
        BagReader(tmp_path / "empty")
    write_sample(tmp_path / "bag")
    with pytest.raises(BagError, match="exists"):
        BagWriter(tmp_path / "bag")
    with pytest.raises(BagError, match="storage"):
        BagWriter(tmp_path / "other", "rosbag1")
    with pytest.raises(BagError, match="has type"), BagWriter(tmp_path / "typed") as bag:
        bag.write_pose("/x", T0, "map", 0.0, 0.0, 0.0)
        bag.write_grid("/x", T0, "map", GRID, 0.1, (0.0, 0.0))


def test_truncated_bag_fails_with_bag_error(tmp_path):
    write_sample(tmp_path / "bag")
    data = (tmp_path / "bag" / "bag.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError):
        list(read_messages(tmp_path / "cut.mcap"))


def test_corrupt_bytes_anywhere_give_bag_errors_or_messages_never_other_exceptions(tmp_path):
    """Bytes flipped in the bundled office bag: rosbags' parsers raise struct.error,
    OverflowError, UnicodeDecodeError, ... on such data; the reader turns them all into
    BagError (or the damage is inside a value and the messages still read)."""
    data = np.frombuffer((BAGS / "office" / "office.mcap").read_bytes(), dtype=np.uint8)
    rng = np.random.default_rng(4)
    outcomes = set()
    for trial in range(12):
        damaged = data.copy()
        damaged[rng.integers(1000, data.size - 1000, 20)] = rng.integers(0, 256, 20, dtype=np.uint8)
        path = tmp_path / f"damaged{trial}.mcap"
        path.write_bytes(damaged.tobytes())
        try:
            count = sum(1 for _ in read_messages(path))
            outcomes.add("read" if count else "empty")
        except BagError as error:
            assert "\n" not in str(error)
            outcomes.add("error")
    assert "error" in outcomes
