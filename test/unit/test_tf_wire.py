"""TFMessage transforms read from the bytes (bags.tf_wire) are those rosbags decodes, in
ROS 1 and in CDR of either byte order, and bytes that are not such a message fall back
to rosbags; on the shared robot bags, every /tf message reads the same both ways."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from mrf_occupancy_ros.bags import tf_wire
from mrf_occupancy_ros.bags.reader import BagReader
from mrf_occupancy_ros.bags.typestore import TF_MESSAGE, TYPESTORE
from mrf_occupancy_ros.ingest.messages import TransformFields, transform_fields

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
SHARED = Path(__file__).resolve().parents[3] / "shared" / "rosbags"

frames = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
values = st.floats(allow_nan=True, allow_infinity=True, width=64)
transforms = st.lists(
    st.tuples(frames, frames, st.integers(0, 2**31 - 1), st.integers(0, 10**9 - 1), st.tuples(*[values] * 7)),
    max_size=4,
)


def message(store, found: list[tuple]) -> object:
    types = store.types
    made = []
    for parent, child, sec, nanosec, (x, y, z, qx, qy, qz, qw) in found:
        stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        header = (
            types["std_msgs/msg/Header"](seq=7, stamp=stamp, frame_id=parent)
            if store is ROS1
            else types["std_msgs/msg/Header"](stamp=stamp, frame_id=parent)
        )
        transform = types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )
        made.append(
            types["geometry_msgs/msg/TransformStamped"](
                header=header, child_frame_id=child, transform=transform
            )
        )
    return types[TF_MESSAGE](transforms=made)


def same(a: list[TransformFields], b: list[TransformFields]) -> bool:
    """Equal, floats bit for bit (NaN included)."""
    bits = struct.Struct("<7d").pack
    return len(a) == len(b) and all(
        x[:4] == y[:4] and bits(*x.values) == bits(*y.values) for x, y in zip(a, b, strict=True)
    )


@settings(max_examples=150, deadline=None)
@given(transforms, st.booleans())
def test_cdr_bytes_read_as_rosbags_decodes_them(found, little_endian):
    raw = bytes(TYPESTORE.serialize_cdr(message(TYPESTORE, found), TF_MESSAGE, little_endian=little_endian))
    decoded = TYPESTORE.deserialize_cdr(raw, TF_MESSAGE)
    assert same(tf_wire.transforms(raw, rosbag2=True), [transform_fields(t) for t in decoded.transforms])


@settings(max_examples=150, deadline=None)
@given(transforms)
def test_ros1_bytes_read_as_rosbags_decodes_them(found):
    raw = bytes(ROS1.serialize_ros1(message(ROS1, found), TF_MESSAGE))
    decoded = ROS1.deserialize_ros1(raw, TF_MESSAGE)
    assert same(tf_wire.transforms(raw, rosbag2=False), [transform_fields(t) for t in decoded.transforms])


def test_bytes_that_are_not_a_tf_message_are_left_to_rosbags():
    raw = bytes(TYPESTORE.serialize_cdr(message(TYPESTORE, [("odom", "base", 5, 6, (1.0,) * 7)]), TF_MESSAGE))
    assert tf_wire.transforms(raw, rosbag2=True)[0].parent == "odom"
    for broken in (raw[:-9], raw + bytes(8), b"\x00\x07" + raw[2:], raw[:20], b""):
        assert tf_wire.transforms(broken, rosbag2=True) is None
    ros1 = bytes(ROS1.serialize_ros1(message(ROS1, [("odom", "base", 5, 6, (1.0,) * 7)]), TF_MESSAGE))
    for broken in (ros1[:-1], ros1 + b"\x00", b"\xff\xff\xff\xff" + ros1[4:]):
        assert tf_wire.transforms(broken, rosbag2=False) is None


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} is not here (third-party data)")
@pytest.mark.parametrize("name", ["inesc-guardian-3", "okazaki-urg-2018-may9-before1"])
def test_every_tf_message_of_the_shared_robot_bags_reads_as_rosbags_decodes_it(name):
    with BagReader(SHARED / name) as reader:
        count = 0
        for topic, _, raw in reader.raw_messages(["/tf", "/tf_static"]):
            msgtype = reader.topics[topic]
            fast = tf_wire.transforms(raw, reader.is_rosbag2)
            assert fast is not None and same(
                fast, [transform_fields(t) for t in reader.decode(raw, msgtype).transforms]
            )
            count += len(fast)
    assert count > 1000
