"""The Foxglove live view of a running node (``foxglove_port``) and of a running replay
(``mrf_replay --foxglove PORT``), read by WebSocket clients as the Foxglove app reads
them: the channels advertised (ros2msg schemas, cdr), the maps' bytes equal to what the
node publishes on /map (and to the replay's maps.mcap), a late client given the current
map, a client leaving mid-stream changing nothing, and no view without the SDK."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.bags.replay import main as replay_main
from mrf_occupancy_ros.view.server import LiveView, ros2msg_definition
from support.dds import (
    Harness,
    assert_maps_equal,
    core_pipeline,
    latched_maps,
    next_domain_id,
    ros_context,
    settings,
    stamp_of,
)
from support.drive import drive
from support.foxglove_client import WAIT, FoxgloveClient, free_port
from support.node_process import (
    diagnostics_value,
    mapper_process,
    params_file,
    publish_until_heard,
    wait_exit,
)

GRID = ("nav_msgs/msg/OccupancyGrid", "ros2msg", "cdr")
MAP_FILES = ("map_raw.pgm", "map_raw.yaml", "map_filtered.pgm", "map_filtered.yaml", "maps.mcap")
REPLAY_RATE = 5.0
"""The corridor bag's 20 s in 4 s: long enough for clients to come and go while it plays."""


def assert_advertised(client: FoxgloveClient, topics: dict[str, str]) -> None:
    """Every topic advertised with its type's ros2msg schema and cdr (as foxglove_bridge does)."""
    client.wait(lambda: topics.keys() <= client.channels.keys(), f"the channels {sorted(topics)}")
    for topic, type_name in topics.items():
        channel = client.channels[topic]
        assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == (
            type_name,
            "ros2msg",
            "cdr",
        ), topic
        assert channel["schema"] == ros2msg_definition(type_name), topic


# -- the node ----------------------------------------------------------------------
def same_grid(decoded: Any, published: OccupancyGrid) -> bool:
    """A map the view sent (rosbags) equals one the node published on DDS (rclpy), field by
    field. (Not byte by byte: rclpy's CDR leaves the 4 alignment bytes before the origin's
    float64s uninitialised, so two serialisations of one message may differ there.)"""
    info, stamp = published.info, published.header.stamp
    origin = info.origin.position
    return (
        (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
        and decoded.header.frame_id == published.header.frame_id
        and (decoded.info.width, decoded.info.height, decoded.info.resolution)
        == (info.width, info.height, info.resolution)
        and (decoded.info.origin.position.x, decoded.info.origin.position.y) == (origin.x, origin.y)
        and decoded.info.origin.orientation.w == info.origin.orientation.w
        and decoded.data.tobytes() == bytes(published.data)
    )


NODE_TOPICS = {
    "/map": GRID[0],
    "/map_raw": GRID[0],
    "/scan": "sensor_msgs/msg/LaserScan",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/tf": "tf2_msgs/msg/TFMessage",
}


@pytest.mark.dds
def test_the_node_serves_what_it_publishes_to_early_late_and_leaving_clients(tmp_path: Path) -> None:
    domain_id, port = next_domain_id(), free_port()
    run = drive(count=20)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    node = mapper_process(
        domain_id, tmp_path / "node.log", "--params-file", str(params_file(tmp_path, foxglove_port=port))
    )
    with ros_context(domain_id) as context, node as process:
        harness = Harness(context)
        clients: list[FoxgloveClient] = []
        try:
            early = FoxgloveClient(port, alive=lambda: process.poll() is None)
            leaving = FoxgloveClient(port)
            clients += [early, leaving]
            assert_advertised(early, NODE_TOPICS)
            early.subscribe(NODE_TOPICS)
            leaving.subscribe(NODE_TOPICS)
            diagnostics = harness.node_diagnostics()
            pose_publisher = harness.publisher(PoseStamped, "pose")
            publish_until_heard(harness, pose_publisher, PoseStamped(), diagnostics, "poses_received")
            for msg in pose_msgs:
                pose_publisher.publish(msg)
                harness.spin_for(0.01)
            scan_publisher = harness.publisher(LaserScan, "scan")
            publish_until_heard(harness, scan_publisher, LaserScan(), diagnostics, "scans_received")
            for k, msg in enumerate(scan_msgs):
                scan_publisher.publish(msg)
                harness.spin_for(0.03)
                if k == len(scan_msgs) // 2:
                    leaving.close()  # mid-stream
            harness.spin_until(
                lambda: diagnostics_value(diagnostics, "scans_integrated") == len(scan_msgs), "every scan"
            )
            maps = latched_maps(harness, stamp_of(run))
            assert_maps_equal(maps, core_pipeline(settings(), pose_msgs, scan_msgs).mapper, stamp_of(run))
            for topic in ("map", "map_raw"):  # what the node published, decoded by rosbags
                early.wait(lambda topic=topic: same_grid(early.latest(f"/{topic}"), maps[topic]), f"/{topic}")
            late = FoxgloveClient(port)
            clients.append(late)
            late.subscribe(["/map", "/map_raw"])
            late.wait(lambda: late.received("/map") and late.received("/map_raw"), "the latched maps")
            for topic in ("map", "map_raw"):  # the map as it is now, though none was published since
                assert len(late.received(f"/{topic}")) == 1
                assert same_grid(late.latest(f"/{topic}"), maps[topic]), topic
            assert len(early.received("/scan")) >= len(scan_msgs)  # as received, probes too
            transforms = [early.decode("/tf", message).transforms[0] for message in early.received("/tf")]
            assert len(transforms) == len(scan_msgs)
            frames = {(t.header.frame_id, t.child_frame_id) for t in transforms}
            assert frames == {("map", scan_msgs[0].header.frame_id)}
            status = early.latest("/diagnostics").status[0]
            assert status.name == "mrf_mapper: mapping"
        finally:
            for client in clients:
                client.close()
            harness.close()
        process.send_signal(signal.SIGTERM)
        assert wait_exit(process) == 0
    log = (tmp_path / "node.log").read_text()
    assert f"Foxglove view on ws://<this host>:{port}" in log
    assert not any(
        problem in log for problem in ("Traceback", "Foxglove view:", "Callback failed", "internal error")
    ), log


@pytest.mark.dds
def test_without_the_sdk_the_node_maps_on_after_one_error_line(launch, monkeypatch, capfd) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    capfd.readouterr()
    node, _ = launch(foxglove_port=free_port())
    assert node._view is None and node.pipeline.on_integrated is None
    lines = [line for line in capfd.readouterr().err.splitlines() if "Foxglove" in line]
    assert len(lines) == 1 and lines[0].endswith(
        "no Foxglove view, mapping without it: the Foxglove SDK is not installed "
        "(pip install 'mrf_occupancy_ros[foxglove]')"
    ), lines


# -- the replay --------------------------------------------------------------------
REPLAY_TOPICS = {
    "/map": GRID[0],
    "/map_raw": GRID[0],
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf": "tf2_msgs/msg/TFMessage",
}


def final_maps(mcap_path: Path) -> dict[str, bytes]:
    """The last message of each map topic in maps.mcap, as recorded (CDR)."""
    last: dict[str, bytes] = {}
    with mcap_path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            last[channel.topic] = message.data
    return last


@pytest.fixture(scope="module")
def plain_replay(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The corridor replayed without a view."""
    out = tmp_path_factory.mktemp("plain")
    assert replay_main(["--out", str(out), "--no-progress"]) == 0
    return out


def test_the_replay_serves_its_maps_and_writes_the_same_files(tmp_path: Path, plain_replay: Path) -> None:
    port, out = free_port(), tmp_path / "viewed"
    command = [sys.executable, "-m", "mrf_occupancy_ros.bags.replay", "--out", str(out), "--no-progress"]
    process = subprocess.Popen(
        [*command, "--foxglove", str(port), "--rate", str(REPLAY_RATE)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    clients: list[FoxgloveClient] = []
    try:
        early = FoxgloveClient(port, alive=lambda: process.poll() is None)
        leaving = FoxgloveClient(port)
        clients += [early, leaving]
        assert_advertised(early, REPLAY_TOPICS)
        early.subscribe(REPLAY_TOPICS)
        leaving.subscribe(REPLAY_TOPICS)
        leaving.wait(lambda: len(leaving.received("/scan")) >= 5, "scans")
        leaving.close()  # mid-stream
        early.wait(lambda: len(early.received("/map")) >= 2, "two maps")
        late = FoxgloveClient(port, alive=lambda: process.poll() is None)
        clients.append(late)
        late.subscribe(["/map"])
        late.wait(lambda: late.received("/map"), "the current map")
        assert late.received("/map")[0][1] in [payload for _, payload in early.received("/map")]
        _, stderr = process.communicate(timeout=WAIT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        for client in clients:
            client.close()
    assert process.returncode == 0, stderr
    assert stderr.count("\n") == 2 and f"mrf_replay: Foxglove view on ws://<this host>:{port}\n" in stderr, (
        stderr
    )
    for name in MAP_FILES:  # the viewer changed nothing
        assert (out / name).read_bytes() == (plain_replay / name).read_bytes(), name
    recorded = final_maps(out / "maps.mcap")
    for topic in ("/map", "/map_raw"):
        assert early.received(topic)[-1][1] == recorded[topic], topic
    assert late.received("/map")[-1][1] == recorded["/map"]
    grids = [early.decode("/map", m) for m in early.received("/map")]
    known = [int((grid.data != -1).sum()) for grid in grids]
    assert len(grids) >= 3 and known[0] < known[-1]  # the map grew as the bag played
    scans = [early.decode("/scan", m) for m in early.received("/scan")]
    assert 10 <= len(scans) <= 96 and all(scan.header.frame_id == "laser" for scan in scans)
    tf = early.decode("/tf", early.received("/tf")[-1]).transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("map", "laser")


def test_the_replay_without_the_sdk_or_with_a_taken_port_exits_2_in_one_line(
    tmp_path, monkeypatch, capsys
) -> None:
    taken = LiveView(0, "holder", host="0.0.0.0")
    port = taken.port
    try:
        assert replay_main(["--out", str(tmp_path / "a"), "--no-progress", "--foxglove", str(port)]) == 2
    finally:
        taken.close()
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith(
        f"mrf_replay: --foxglove: cannot serve the Foxglove view on 0.0.0.0:{port}: "
    ), err
    monkeypatch.setitem(sys.modules, "foxglove", None)
    assert replay_main(["--out", str(tmp_path / "b"), "--no-progress", "--foxglove"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert (
        err[-1] == "mrf_replay: --foxglove: the Foxglove SDK is not installed "
        "(pip install 'mrf_occupancy_ros[foxglove]')"
    )
