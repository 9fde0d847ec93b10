"""view.server, the Foxglove live view, in this process: channels advertised as
foxglove_bridge does (ros2msg schema of rosbag2's concatenated format, cdr), the last
message of a latched channel sent to each late subscriber alone, the laser's transform,
a client leaving mid-stream, and one-line errors for a taken port or a missing SDK."""

from __future__ import annotations

import math
import sys

import pytest

from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.errors import ViewError
from mrf_occupancy_ros.view.server import (
    OCCUPANCY_GRID,
    TF_TOPIC,
    LiveView,
    laser_transform,
    ros2msg_definition,
)
from support.foxglove_client import FoxgloveClient, decode

RULE = "=" * 80


@pytest.fixture
def view():
    live = LiveView(0, "test", host="127.0.0.1")
    live.add_channel("/map", OCCUPANCY_GRID, latched=True)
    live.add_channel("/counter", "std_msgs/msg/String")
    yield live
    live.close()


def string_cdr(text: str) -> bytes:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    return bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=text), "std_msgs/msg/String"))


def test_the_schema_is_the_concatenated_definition_rosbag2_records():
    text = ros2msg_definition(OCCUPANCY_GRID)
    sections = text.split(f"{RULE}\n")
    assert sections[0] == "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n"
    names = [section.split("\n", 1)[0] for section in sections[1:]]
    assert names == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: nav_msgs/MapMetaData",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
    ]


def test_channels_are_advertised_as_foxglove_bridge_does(view):
    client = FoxgloveClient(view.port)
    try:
        client.wait(lambda: {"/map", "/counter", TF_TOPIC} <= client.channels.keys(), "the channels")
        assert client.server_info is not None and client.server_info["name"] == "test"
        grid = client.channels["/map"]
        assert (grid["schemaName"], grid["schemaEncoding"], grid["encoding"]) == (
            OCCUPANCY_GRID,
            "ros2msg",
            "cdr",
        )
        assert grid["schema"] == ros2msg_definition(OCCUPANCY_GRID)
        assert client.channels[TF_TOPIC]["schemaName"] == "tf2_msgs/msg/TFMessage"
    finally:
        client.close()


def test_a_late_subscriber_gets_the_last_latched_message_alone(view):
    early = FoxgloveClient(view.port)
    late = None
    try:
        early.subscribe(["/map", "/counter"])
        early.wait(lambda: view.wanted("/counter"), "the subscription")
        view.log("/map", string_cdr("first"), 1)
        view.log("/map", string_cdr("second"), 2)
        view.log("/counter", string_cdr("not latched"), 3)
        early.wait(lambda: len(early.received("/map")) == 2 and early.received("/counter"), "the messages")
        late = FoxgloveClient(view.port)
        late.subscribe(["/map", "/counter"])
        late.wait(lambda: late.received("/map"), "the latched map")
        assert late.received("/map") == [(2, string_cdr("second"))]
        view.log("/map", string_cdr("third"), 4)
        late.wait(lambda: len(late.received("/map")) == 2, "the next map")
        early.wait(lambda: len(early.received("/map")) == 3, "the next map")
        assert [payload for _, payload in early.received("/map")] == [
            string_cdr(text) for text in ("first", "second", "third")
        ]  # the late one's latched copy went to it alone
        assert late.received("/counter") == []  # not latched: nothing old
    finally:
        early.close()
        if late is not None:
            late.close()


def test_a_client_leaving_mid_stream_changes_nothing_for_the_others(view, capfd):
    staying, leaving = FoxgloveClient(view.port), FoxgloveClient(view.port)
    try:
        for client in (staying, leaving):
            client.subscribe(["/counter", "/map"])
        staying.wait(lambda: view.wanted("/counter"), "the subscriptions")
        for k in range(200):
            view.log("/counter", string_cdr(str(k)), k)
            if k == 50:
                leaving.close()
        view.log("/map", string_cdr("map"), 200)
        staying.wait(lambda: len(staying.received("/counter")) == 200, "every message")
        assert [p for _, p in staying.received("/counter")] == [string_cdr(str(k)) for k in range(200)]
        staying.wait(lambda: staying.received("/map"), "the map")
    finally:
        staying.close()
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")


def test_the_laser_transform_places_the_scan_frame_in_the_map_frame():
    message = decode(
        {"schemaName": "tf2_msgs/msg/TFMessage"},
        laser_transform(1_500_000_000, "map", "laser", Pose2D(1.0, 2.0, 0.5), False),
    )
    (transform,) = message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("map", "laser")
    assert (transform.header.stamp.sec, transform.header.stamp.nanosec) == (1, 500_000_000)
    assert (transform.transform.translation.x, transform.transform.translation.y) == (1.0, 2.0)
    rotation = transform.transform.rotation
    assert (rotation.z, rotation.w) == pytest.approx((math.sin(0.25), math.cos(0.25)))
    mirrored = decode(
        {"schemaName": "tf2_msgs/msg/TFMessage"},
        laser_transform(0, "map", "laser", Pose2D(0.0, 0.0, 0.5), True),
    )
    rotation = mirrored.transforms[
        0
    ].transform.rotation  # yaw 0.5, then roll pi: a beam at +a points at 0.5 - a
    assert (rotation.x, rotation.y, rotation.z, rotation.w) == pytest.approx(
        (math.cos(0.25), math.sin(0.25), 0, 0)
    )


def test_a_taken_port_or_a_missing_sdk_is_one_line(view, monkeypatch):
    with pytest.raises(
        ViewError, match=r"^cannot serve the Foxglove view on 0\.0\.0\.0:\d+: .*in use"
    ) as taken:
        LiveView(view.port, "second")
    assert "\n" not in str(taken.value)
    monkeypatch.setitem(sys.modules, "foxglove", None)
    with pytest.raises(ViewError, match=r"^the Foxglove SDK is not installed \(pip install"):
        LiveView(0, "third")
