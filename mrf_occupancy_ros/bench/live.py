"""mrf_bench's live item: the installed node fed Hokuyo-class scans at 40 Hz over DDS.

The node runs as its own process (``python -m mrf_occupancy_ros.ros.main``) on ROS_DOMAIN_ID
95 with discovery limited to loopback; this process publishes, per tick, a PoseStamped of
the laser (map frame, the laser at the base) and then the LaserScan with the same stamp,
so every scan finds its pose at once. Counts and per-scan integration times come from the
node's /diagnostics: latency = from the scan's receipt by the node to the end of its
integration, integration time = OnlineMapper.insert_scan alone (p50 / p99 over the node's
recent-scan window). CPU is the node's user + system time from
/proc over the publishing window, in percent of one core. ``live_and_viewed`` measures the
cost of the Foxglove live view: the same run again with ``foxglove_port`` set and a
WebSocket client (viewer.ViewerClient) subscribed to every channel, as ratios to the run
without.
"""

from __future__ import annotations

import array
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import IO, Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan as LaserScanMsg
from std_msgs.msg import Header

from ..core.scan import LaserScan, Pose2D
from ..errors import LiveError
from ..ros.qos import DIAGNOSTICS_DEPTH, RELIABLE_QOS
from ..ros.ros_messages import time_msg
from ..ros.session import RosSession
from .bars import Bars, no_bars
from .viewer import ViewerClient, free_port

DOMAIN_ID = 95
RATE = 40.0
"""Scans per second."""
START_TIMEOUT = 60.0
"""Seconds the node may take to start and match the publishers."""
DRAIN_TIMEOUT = 10.0
"""Seconds the node may take, after the last scan, to report every scan."""
RATIO_KEYS = (
    "latency_ms_p50",
    "latency_ms_p99",
    "integration_ms_p50",
    "integration_ms_p99",
    "integrated_per_s",
    "node_cpu_percent_of_one_core",
)
"""What live_and_viewed compares, with the viewer over without."""


def live_environment() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as handle:
        fields = handle.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _scan_message(scan: LaserScan) -> LaserScanMsg:
    return LaserScanMsg(
        header=Header(frame_id="laser"),
        angle_min=scan.angle_min,
        angle_max=scan.angle_max,
        angle_increment=scan.angle_increment,
        range_min=scan.range_min,
        range_max=scan.range_max,
        ranges=array.array("f", scan.ranges.astype("float32").tobytes()),
    )


def _pose_message(pose: Pose2D) -> PoseStamped:
    orientation = Quaternion(x=0.0, y=0.0, z=math.sin(pose.yaw / 2), w=math.cos(pose.yaw / 2))
    return PoseStamped(
        header=Header(frame_id="map"),
        pose=Pose(position=Point(x=pose.x, y=pose.y, z=0.0), orientation=orientation),
    )


def live_and_viewed(
    scans: Sequence[tuple[LaserScan, Pose2D]], seconds: float, bars: Bars = no_bars
) -> dict[str, Any]:
    """``live`` without a viewer, then with one (``viewer``: its results and ``ratios``,
    with over without, of RATIO_KEYS)."""
    plain = live(scans, seconds, bars=bars)
    viewed = live(scans, seconds, viewer=True, bars=bars)
    ratios = {key: round(float(viewed[key]) / float(plain[key]), 3) for key in RATIO_KEYS if plain[key]}
    return {**plain, "viewer": {**viewed, "ratios": ratios}}


def live(
    scans: Sequence[tuple[LaserScan, Pose2D]], seconds: float, viewer: bool = False, bars: Bars = no_bars
) -> dict[str, Any]:
    """Feed the node ``seconds`` of scans at RATE Hz (cycling through ``scans``); with
    ``viewer``, while a WebSocket client takes every channel of its Foxglove view; ``bars``
    shows the scans published."""
    os.environ.update(live_environment())  # before rclpy.init: this process talks on DOMAIN_ID too
    port = free_port() if viewer else 0
    with tempfile.TemporaryFile(mode="w+") as log:
        node_process = subprocess.Popen(
            [
                *(sys.executable, "-m", "mrf_occupancy_ros.ros.main", "--ros-args"),
                *("-p", "publish_period:=1.0", "-p", f"foxglove_port:={port}"),
            ],
            env=live_environment(),
            stdout=log,
            stderr=subprocess.STDOUT,
            text=True,
        )
        session = RosSession()
        try:
            return _publish(node_process, log, session, scans, seconds, port, bars)
        finally:
            session.close()
            node_process.send_signal(signal.SIGINT)
            try:
                node_process.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                node_process.kill()
                node_process.wait()


def _publish(
    node_process: subprocess.Popen[str],
    log: IO[str],
    session: RosSession,
    scans: Sequence[tuple[LaserScan, Pose2D]],
    seconds: float,
    viewer_port: int,
    bars: Bars,
) -> dict[str, Any]:
    """Publish once the node is up (and, with ``viewer_port``, a client takes its view)."""
    node = session.create_node("mrf_bench_live")
    newest: dict[str, str] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(": mapping"):
                newest.clear()
                newest.update({value.key: value.value for value in status.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_DEPTH)
    scan_pub = node.create_publisher(LaserScanMsg, "scan", qos_profile_sensor_data)
    pose_pub = node.create_publisher(PoseStamped, "pose", RELIABLE_QOS)
    deadline = time.monotonic() + START_TIMEOUT
    while not (newest and scan_pub.get_subscription_count() and pose_pub.get_subscription_count()):
        if node_process.poll() is not None or time.monotonic() > deadline:
            log.seek(0)
            raise LiveError(f"the node did not start: {log.read().strip()[-300:] or 'timed out'}")
        session.spin_once(0.1)
    client = ViewerClient(viewer_port, START_TIMEOUT) if viewer_port else None
    while client is not None and not client.messages["/diagnostics"]:  # subscribed, and served
        if node_process.poll() is not None or time.monotonic() > deadline:
            raise LiveError("the node's Foxglove view sent nothing")
        session.spin_once(0.1)
    messages = [(_scan_message(scan), _pose_message(pose)) for scan, pose in scans]
    count = round(seconds * RATE)
    cpu_start, started = cpu_seconds(node_process.pid), time.monotonic()
    with bars(count, f"4. live {RATE:g} Hz") as advance:
        for k in range(count):
            while (wait := started + k / RATE - time.monotonic()) > 0:
                session.spin_once(wait)
            scan_msg, pose_msg = messages[k % len(messages)]
            stamp = time_msg(time.time_ns())
            pose_msg.header.stamp = scan_msg.header.stamp = stamp
            pose_pub.publish(pose_msg)
            scan_pub.publish(scan_msg)
            advance(1)
    elapsed = time.monotonic() - started
    cpu = cpu_seconds(node_process.pid) - cpu_start
    deadline = time.monotonic() + DRAIN_TIMEOUT
    before = dict(newest)
    while time.monotonic() < deadline and (newest == before or _count(newest, "scans_integrated") < count):
        session.spin_once(0.1)
    received, integrated = _count(newest, "scans_received"), _count(newest, "scans_integrated")
    viewed = {"viewer_received": client.close()} if client is not None else {}
    return {
        "scans_published": count,
        "publishing_s": round(elapsed, 3),
        "scans_received": received,
        "scans_integrated": integrated,
        "scans_dropped": count - integrated,
        "scans_rejected": _count(newest, "scans_rejected"),
        "latency_ms_p50": float(newest.get("latency_p50_ms", "nan")),
        "latency_ms_p99": float(newest.get("latency_p99_ms", "nan")),
        "integration_ms_p50": float(newest.get("integration_time_p50_ms", "nan")),
        "integration_ms_p99": float(newest.get("integration_time_p99_ms", "nan")),
        "integrated_per_s": round(integrated / elapsed, 2),
        "node_cpu_percent_of_one_core": round(100.0 * cpu / elapsed, 1),
        "map_cells": _count(newest, "map_cells"),
        **viewed,
    }


def _count(values: dict[str, str], key: str) -> int:
    return int(values.get(key, "0"))
