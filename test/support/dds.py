"""The node's DDS tests' harness: domain ids, contexts, bounded spinning, and the mapper
node under test with the core reference it is compared with.

Every process that talks DDS gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a
ROS_DOMAIN_ID of its own from next_domain_id() (each xdist worker has its share of
DOMAIN_POOL, and every id taken is locked machine-wide), set before rclpy.init or before
the subprocess starts. Every wait is bounded,
so a failing test fails instead of hanging.
"""

from __future__ import annotations

import fcntl
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import MapMetaData, OccupancyGrid
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.ingest.messages import stamp_seconds
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from mrf_occupancy_ros.ingest.pose_sync import ScanSynchronizer, TopicPoses
from mrf_occupancy_ros.ros.node import MrfMapperNode
from mrf_occupancy_ros.ros.ros_messages import POSE_MESSAGES

DOMAIN_POOL = (*range(1, 40), *range(77, 97), *range(98, 102), *range(40, 77), 97)
"""Every ROS_DOMAIN_ID the tests use (Fast DDS takes 0-101 with the default ports; 0, the
default domain, is left to whatever else runs here). The ids the test suite used to fix
(40-76, 97) come last, so a concurrent run of an older checkout is least likely to be met."""
WAIT = 15.0
"""Seconds any single wait may take before the test fails."""
RESEND_AFTER = 1.0
"""A scan published before the node's best-effort reader has matched the probe's writer is
dropped (the writer may match first); one not received after this many seconds is resent."""
MAP_QOS = QoSProfile(
    depth=1, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
)
INPUT_QOS = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)


def domain_ids(worker: str | None = None, workers: int | None = None) -> list[int]:
    """The ROS_DOMAIN_IDs this pytest process tries first: every ``workers``-th of
    DOMAIN_POOL, from the worker's index on (gw0 the first, gw1 the second, ...; a run
    without xdist has them all); the locks below keep ids apart whatever the slices."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0") if worker is None else worker
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) if workers is None else workers
    index = int(worker.removeprefix("gw")) % workers  # gw2 replaces a crashed gw0 or gw1
    return list(DOMAIN_POOL[index::workers])


DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "mrf_occupancy_ros-test-domains"
"""One lock file a ROS_DOMAIN_ID: a pytest process holds the lock of each id it took until
it exits, so a second test run on the machine at the same time (another checkout, CI)
takes other ids."""
_claimed: list[int] = []
_lock_files: list[Any] = []


def _claim(domain_id: int) -> bool:
    """Lock ``domain_id`` for this process (until it exits); False if another process has."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    handle = (DOMAIN_LOCKS / f"{domain_id}.lock").open("a")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _lock_files.append(handle)
    return True


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID that no other DDS test of this pytest run, nor any other pytest
    process on the machine running this suite, has used or will use: this xdist worker's
    share of DOMAIN_POOL first, then the rest of it, each id locked (DOMAIN_LOCKS)."""
    mine = domain_ids()
    for domain_id in [*mine, *(d for d in DOMAIN_POOL if d not in mine)]:
        if domain_id not in _claimed and _claim(domain_id):
            _claimed.append(domain_id)
            return domain_id
    raise RuntimeError("the DDS tests ran out of ROS_DOMAIN_IDs: DOMAIN_POOL is too small")


def dds_environment(domain_id: int) -> dict[str, str]:
    """The environment of a process that may talk DDS on ``domain_id`` only, on loopback."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        AMENT_PREFIX_PATH=sys.prefix,
        PYTHONUNBUFFERED="1",
    )
    return env


@contextmanager
def ros_context(domain_id: int) -> Iterator[Context]:
    """An initialised rclpy context of its own on ``domain_id`` (no signal handlers)."""
    names = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")
    saved = {name: os.environ.get(name) for name in names}
    environment = dds_environment(domain_id)
    os.environ.update({name: environment[name] for name in names})
    context = Context()
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        context.try_shutdown()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class Inbox:
    """Every message received on one topic, in order."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile | int = 10):
        self.messages: list[Any] = []
        self.subscription = node.create_subscription(msg_type, topic, self.messages.append, qos)

    @property
    def latest(self) -> Any:
        return self.messages[-1]


class Harness:
    """One executor spinning the nodes under test and a probe node, from the test's thread."""

    def __init__(self, context: Context, *nodes: Node):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.probe = Node("probe", context=context)
        self.nodes = [*nodes, self.probe]
        self._publishers: dict[str, Any] = {}
        for node in self.nodes:
            self.executor.add_node(node)

    def spin_until(self, condition: Callable[[], bool], what: str, timeout: float = WAIT) -> None:
        """Spin until ``condition()``; fail the test after ``timeout`` seconds."""
        if not self.wait(condition, timeout):
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition()`` (True) or for ``timeout`` seconds (False)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = INPUT_QOS) -> Any:
        """The probe's publisher on ``topic`` (made with ``qos`` on first use, reliable by
        default), once it has matched a subscriber."""
        if topic not in self._publishers:
            publisher = self.probe.create_publisher(msg_type, topic, qos)
            self.spin_until(lambda: publisher.get_subscription_count() > 0, f"a subscriber on {topic}")
            self._publishers[topic] = publisher
        return self._publishers[topic]

    def inbox(self, msg_type: type, topic: str, qos: QoSProfile | int = 10) -> Inbox:
        return Inbox(self.probe, msg_type, topic, qos)

    def node_diagnostics(self) -> Inbox:
        """/diagnostics, once the node has reported there (it has started)."""
        diagnostics = self.inbox(DiagnosticArray, "/diagnostics")
        self.spin_until(lambda: diagnostics.messages, "the node to start", timeout=30.0)
        return diagnostics

    def call(self, srv_type: type, name: str, request: Any) -> Any:
        """Call a service and return its response."""
        client = self.probe.create_client(srv_type, name)
        self.spin_until(client.service_is_ready, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, f"the response of {name}")
        self.probe.destroy_client(client)
        return future.result()

    def set_parameters(self, node_name: str, **values: Any) -> list[SetParametersResult]:
        """Set parameters through ``<node>/set_parameters``, as ``ros2 param set`` does."""
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]
        )
        return list(self.call(SetParameters, f"/{node_name}/set_parameters", request).results)

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)


def grid_array(msg: Any) -> np.ndarray:
    """An OccupancyGrid's values as int8 (rows = height, row 0 = lowest y)."""
    return np.frombuffer(msg.data, dtype=np.int8).reshape(msg.info.height, msg.info.width)


# -- the mapper node under test ------------------------------------------------------
FAST = {"resolution": 0.1, "publish_period": 0.05, "diagnostics_period": 0.1}
"""Small maps, quick publications: the overrides every node of these tests starts with."""
BYTES_PER_CELL = 4 + 4 + 1 + 1 + 1  # raw, filtered (float32), two value layers, contradictions

Launcher = Callable[..., tuple[MrfMapperNode, Harness]]


@contextmanager
def node_launcher() -> Iterator[Launcher]:
    """``start(cli_args=None, fast=True, **overrides)`` makes mapper nodes (with the FAST
    overrides unless ``fast`` is False) in a context of its own; all torn down on exit."""
    harnesses: list[Harness] = []
    with ros_context(next_domain_id()) as context:

        def start(
            cli_args: list[str] | None = None, fast: bool = True, **overrides: Any
        ) -> tuple[MrfMapperNode, Harness]:
            values = {**(FAST if fast else {}), **overrides}
            node = MrfMapperNode(
                context=context,
                cli_args=cli_args,
                parameter_overrides=[Parameter(name, value=value) for name, value in values.items()],
            )
            harnesses.append(Harness(context, node))
            return node, harnesses[-1]

        try:
            yield start
        finally:
            for harness in harnesses:
                harness.close()


def settings(**overrides: Any) -> dict[str, Any]:
    return {**params.defaults(), **FAST, **overrides}


def core_pipeline(values: dict[str, Any], pose_msgs: list[Any], scan_msgs: list[Any]) -> ScanPipeline:
    """The core's result on the same messages: every pose first, then the scans in order
    (the clock reads each pose's stamp when it arrives)."""
    mapper = OnlineMapper(params.mapper_config(values))
    source = TopicPoses(values["pose_tolerance"], mount=params.laser_offset(values))
    sync = ScanSynchronizer(source, values["max_scan_wait"], values["max_waiting_scans"])
    pipeline = ScanPipeline(mapper, sync, values["map_frame"])
    for msg in pose_msgs:
        pipeline.add_pose_msg(msg, stamp_seconds(msg.header.stamp))
    for msg in scan_msgs:
        pipeline.add_scan_msg(msg, 0.0)
    return pipeline


def send(node: MrfMapperNode, harness: Harness, msgs: list[Any], topic: str) -> None:
    """Publish ``msgs`` on ``topic`` (scan or pose), each after the node handled the last."""
    stats = node.pipeline.stats
    received = (lambda: stats.scans_received) if topic == "scan" else (lambda: stats.poses_received)
    msg_type = LaserScan if topic == "scan" else POSE_MESSAGES[node.get_parameter("pose_type").value]
    publisher = harness.publisher(msg_type, topic)
    for msg in msgs:
        before, deadline = received(), time.monotonic() + WAIT
        publisher.publish(msg)
        while not harness.wait(lambda before=before: received() > before, RESEND_AFTER):
            assert time.monotonic() < deadline, f"the node received no {topic} within {WAIT} s"
            publisher.publish(msg)  # lost: sent before the node's best-effort reader matched


def latched_maps(harness: Harness, stamp: Any) -> dict[str, Any]:
    """map, map_raw and map_metadata as a subscriber joining now gets them, once the node
    has published the map stamped ``stamp``."""
    watcher = harness.inbox(OccupancyGrid, "map", MAP_QOS)
    harness.spin_until(lambda: watcher.messages and watcher.latest.header.stamp == stamp, "the final map")
    harness.probe.destroy_subscription(watcher.subscription)
    late = {
        "map": harness.inbox(OccupancyGrid, "map", MAP_QOS),
        "map_raw": harness.inbox(OccupancyGrid, "map_raw", MAP_QOS),
        "map_metadata": harness.inbox(MapMetaData, "map_metadata", MAP_QOS),
    }
    harness.spin_until(lambda: all(inbox.messages for inbox in late.values()), "the latched maps")
    return {topic: inbox.latest for topic, inbox in late.items()}


def assert_maps_equal(maps: dict[str, Any], mapper: OnlineMapper, stamp: Any, frame: str = "map") -> None:
    """Published grids and metadata equal ``mapper``'s, cell for cell."""
    rows, cols = mapper.shape
    for topic, values in (("map", mapper.filtered_values), ("map_raw", mapper.raw_values)):
        grid = maps[topic]
        assert (grid.header.frame_id, grid.header.stamp) == (frame, stamp)
        assert grid.info == maps["map_metadata"]
        np.testing.assert_array_equal(grid_array(grid), values, err_msg=topic)
    info = maps["map_metadata"]
    assert (info.height, info.width) == (rows, cols)
    assert (info.origin.position.x, info.origin.position.y) == mapper.origin
    assert info.origin.orientation.w == 1.0
    assert info.resolution == pytest.approx(mapper.resolution, rel=1e-7)
    assert info.map_load_time == stamp


def stamp_of(run: Any) -> Any:
    """The stamp of the run's last scan (= of the final map)."""
    return run.scan_msgs()[-1].header.stamp
