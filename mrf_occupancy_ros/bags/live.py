"""``mrf_replay --live``: map one bag through the installed ``mrf_mapper`` node over DDS.

The node runs as a subprocess (the installed ``mrf_mapper``, found as ``ros2 run`` finds
it: see find_mapper) with the replay's parameters in a
params file written to the output folder. The bag's scans and poses are published on
``/scan`` and ``/pose``, serialised as ROS 2 CDR (the bytes stored in a rosbag2, converted
from a ROS 1 bag), in recorded order and keeping their timing (divided by ``--rate``).
When TF places the scans, the node runs with ``pose_source: tf`` and gets the transforms
as the offline replay reads them (bag_plan): the timeless ones once on ``/tf_static``, the
moving edges' on ``/tf`` at their record times, retimed onto the scans' clock if planned. The
node's last ``/map`` and ``/map_raw`` go into maps.mcap, and with ``--timeline`` all it
published (log time = receive time). When the node's /diagnostics report every scan
resolved and one more publish period has passed, the node is stopped with SIGINT; its last
maps are the result. The bag is also mapped offline, and the summary says whether both
agree cell for cell.

DDS stays on the caller's ROS_DOMAIN_ID, on this machine unless
ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
"""

from __future__ import annotations

import argparse
import heapq
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ReplayError
from ..evaluation.metrics import ScanView
from ..evaluation.truth import World
from ..files.params import NODE_NAME, Value
from ..ingest.messages import TransformSample
from .mapping import map_bags
from .outputs import FinalMaps
from .plan import BagPlan
from .reader import BagReader
from .typestore import (
    OCCUPANCY_GRID,
    TF_MESSAGE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TYPESTORE,
    tf_message,
    transform_stamped,
)
from .writer import OFFERED_LATCHED, mcap_file

PACKAGE = "mrf_occupancy_ros"
DISCOVERY_TIMEOUT = 30.0
"""Seconds the node may take to start and match our publishers and subscriptions."""
SETTLE_TIMEOUT = 15.0
"""Seconds after the last message for the node to report every scan resolved."""
STOP_TIMEOUT = 10.0


def find_mapper() -> Path:
    """The installed mrf_mapper: ``<prefix>/lib/mrf_occupancy_ros/`` (colcon, ``ros2 run``)
    or ``<prefix>/bin/`` (pip) of an AMENT_PREFIX_PATH prefix or this Python's prefix, else
    PATH; raises ReplayError if there is none."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        for candidate in (Path(prefix, "lib", PACKAGE, NODE_NAME), Path(prefix, "bin", NODE_NAME)):
            if candidate.is_file() and os.access(candidate, os.X_OK):
                return candidate
    found = shutil.which(NODE_NAME)
    if found is None:
        raise ReplayError(f"--live: no {NODE_NAME} executable under AMENT_PREFIX_PATH or on PATH")
    return Path(found)


def _status_values(message: Any, node: str) -> dict[str, str] | None:
    """The key/values of the DiagnosticStatus of the mapper whose fully qualified name is
    ``node`` in a DiagnosticArray, if there (other robots' mappers share /diagnostics)."""
    for status in message.status:
        if status.name.startswith(NODE_NAME) and status.hardware_id == node:
            return {item.key: item.value for item in status.values}
    return None


class _Recorder:
    """What the node publishes: serialised maps with receive time and header stamp, and
    its diagnostics. ``decode`` deserialises an OccupancyGrid (rclpy)."""

    def __init__(self, decode: Callable[[bytes], Any], node: str) -> None:
        self.decode = decode
        self.node = node
        self.maps: list[tuple[str, int, bytes]] = []
        self.stamps: dict[str, tuple[int, int]] = {}
        self.last_map_time = 0.0
        self.diagnostics: dict[str, str] = {}
        self.diagnostics_time = 0.0

    def on_map(self, topic: str) -> Callable[[bytes], None]:
        def receive(data: bytes) -> None:
            stamp = self.decode(data).header.stamp
            self.maps.append((topic, time.time_ns(), bytes(data)))
            self.stamps[topic] = (stamp.sec, stamp.nanosec)
            self.last_map_time = time.monotonic()

        return receive

    def on_diagnostics(self, message: Any) -> None:
        values = _status_values(message, self.node)
        if values is not None:
            self.diagnostics, self.diagnostics_time = values, time.monotonic()

    def count(self, key: str) -> int:
        return int(self.diagnostics.get(key, "0"))

    def latest(self, topic: str) -> bytes | None:
        return next((data for name, _, data in reversed(self.maps) if name == topic), None)

    def final_pair(self) -> list[tuple[str, int, bytes]]:
        """The last /map and /map_raw received (as recorded)."""
        last = {name: record for record in self.maps for name in [record[0]]}
        return sorted(last.values(), key=lambda record: record[1])

    def pair_complete(self) -> bool:
        """The newest /map and /map_raw are of the same publication (one header stamp)."""
        return "/map" in self.stamps and self.stamps.get("/map") == self.stamps.get("/map_raw")


def live_replay(
    plans: list[BagPlan], values: dict[str, Value], args: argparse.Namespace, out: Path
) -> tuple[dict[str, Any], FinalMaps, World | None, list[ScanView]]:
    """Map ``plans[0]`` through the node; (summary, its final maps, truth, scan views)."""
    (plan,) = plans
    if plan.base_frame is not None or len(plan.scan_topics) > 1:
        raise ReplayError(
            "--live maps one scan topic placed by a pose topic with laser_x/y/yaw or by the TF chain "
            f"to the scan's frame; this bag's: {plan.pose_source}"
        )
    if plan.pose_topic is not None and plan.clock_shifts_ns:
        raise ReplayError(f"--live: {plan.pose_topic} is on another clock than the scans")
    executable = find_mapper()
    offline = map_bags(plans, values)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    params_path = out / "mrf_mapper_params.yaml"
    node_values = {**values, "map_frame": plan.fixed_frame}
    if plan.pose_topic is None:
        node_values["pose_source"] = "tf"
    else:
        node_values |= {"pose_source": "topic", "pose_type": plan.pose_type}
    document = {"/**": {"ros__parameters": node_values}}  # applies in any namespace
    params_path.write_text(yaml.safe_dump(document, sort_keys=False))
    log_path = out / "mrf_mapper.log"
    namespace = args.namespace.rstrip("/")
    recorder = _Recorder(_decode_grid, f"{namespace}/{NODE_NAME}")
    with log_path.open("w") as log:
        command = [str(executable), "--ros-args", "--params-file", str(params_path)]
        if namespace:  # tf topics too, as Nav2's launch files remap them for a namespaced robot
            command += [
                "-r",
                f"__ns:={namespace}",
                "-r",
                f"{TF_TOPIC}:=tf",
                "-r",
                f"{TF_STATIC_TOPIC}:=tf_static",
            ]
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
        try:
            sent, seconds = _play(plan, values, args.rate, namespace, process, recorder, log_path)
        finally:
            exit_code = _stop(process)
    writing = time.perf_counter()
    with mcap_file(out / "maps.mcap") as writer:
        kept = recorder.maps if args.timeline is not None else recorder.final_pair()
        for topic, receive_ns, data in kept:
            writer.write_serialized(topic, OCCUPANCY_GRID, receive_ns, data, OFFERED_LATCHED)
    writing = time.perf_counter() - writing
    maps = replace(_final_maps(recorder, float(values["resolution"])), paths=tuple(offline.paths))
    received = recorder.count("scans_received")
    if received < sent["scans"]:
        print(f"mrf_replay: note: the node received {received} of {sent['scans']} scans", file=sys.stderr)
    offline_mapper = offline.mapper
    same_lattice = maps.origin == offline_mapper.origin and maps.raw_values.shape == offline_mapper.shape
    equal = {
        "raw": bool(same_lattice and np.array_equal(maps.raw_values, offline_mapper.raw_values)),
        "filtered": bool(
            same_lattice and np.array_equal(maps.filtered_values, offline_mapper.filtered_values)
        ),
    }
    if not all(equal.values()):
        print("mrf_replay: note: the node's final maps differ from the offline ones", file=sys.stderr)
    summary = {
        "mode": "live",
        "fixed_frame": plan.fixed_frame,
        "scan_topic": plan.scan_topic,
        "pose_source": plan.pose_source,
        "bags": [{"path": str(plan.path), "scan_topic": plan.scan_topic, "pose_topic": plan.pose_topic}],
        "scans_read": sent["scans"],
        "scans_integrated": recorder.count("scans_integrated"),
        "scans_rejected": _reasons(recorder.diagnostics, "scans_rejected."),
        "poses_read": sent["poses"],
        "poses_rejected": _reasons(recorder.diagnostics, "poses_rejected."),
        "transforms_read": sent["transforms"],
        "transforms_rejected": _reasons(recorder.diagnostics, "transforms_rejected."),
        "mapping_seconds": round(seconds, 4),
        "writing_seconds": round(writing, 4),
        "scans_per_second": round(sent["scans"] / seconds, 1) if seconds > 0 else None,
        "timeline_messages": len(kept),
        "live": {
            "node": str(executable),
            "node_exit_code": exit_code,
            "node_log": log_path.name,
            "rate": args.rate,
            "namespace": namespace or "/",
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
            "node_scans_received": received,
            "node_poses_received": recorder.count("poses_received"),
            "node_transforms_received": recorder.count("transforms_received"),
            "node_compiled_scans": recorder.count("compiled_scans"),
            "map_messages": len(recorder.maps),
            "equal_to_offline": equal,
        },
    }
    diagnosis = recorder.diagnostics.get("diagnosis")  # the node's, under 90 % integrated
    summary["diagnosis"] = [f"{plan.path.name}: {diagnosis}"] if diagnosis else []
    if diagnosis:
        print(f"mrf_replay: {plan.path.name}: {diagnosis}", file=sys.stderr)
    return summary, maps, offline.truth, offline.views


def _play(
    plan: BagPlan,
    values: dict[str, Value],
    rate: float,
    namespace: str,
    process: subprocess.Popen[bytes],
    recorder: _Recorder,
    log_path: Path,
) -> tuple[dict[str, int], float]:
    """Publish the bag into the running node (in ``namespace``) and wait for its final maps."""
    try:  # rclpy is needed here only: an offline replay runs without it
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid
        from sensor_msgs.msg import LaserScan
        from tf2_msgs.msg import TFMessage

        from ..ros.qos import DIAGNOSTICS_DEPTH, LATCHED_QOS, RELIABLE_QOS
        from ..ros.ros_messages import POSE_MESSAGES
        from ..ros.session import RosSession
    except ImportError as error:
        raise ReplayError(f"--live needs rclpy and the ROS 2 messages: {error}") from None
    session = RosSession()
    node = session.create_node("mrf_replay_live")
    session.spin_in_background()
    try:
        publishers = {plan.scan_topic: node.create_publisher(LaserScan, f"{namespace}/scan", RELIABLE_QOS)}
        if plan.pose_topic is None:
            for topic in (TF_TOPIC, TF_STATIC_TOPIC):
                qos = LATCHED_QOS if topic == TF_STATIC_TOPIC else RELIABLE_QOS
                publishers[topic] = node.create_publisher(TFMessage, f"{namespace}{topic}", qos)
        else:
            publishers[plan.pose_topic] = node.create_publisher(
                POSE_MESSAGES[plan.pose_type], f"{namespace}/pose", RELIABLE_QOS
            )
        subscriptions = [
            node.create_subscription(
                OccupancyGrid, f"{namespace}{topic}", recorder.on_map(topic), LATCHED_QOS, raw=True
            )
            for topic in ("/map", "/map_raw")
        ]
        node.create_subscription(DiagnosticArray, "/diagnostics", recorder.on_diagnostics, DIAGNOSTICS_DEPTH)

        def connected() -> bool:
            return all(p.get_subscription_count() > 0 for p in publishers.values()) and all(
                s.get_publisher_count() > 0 for s in subscriptions
            )

        _wait(connected, DISCOVERY_TIMEOUT, process, log_path, "to connect to the node")
        # Our side seeing the node's subscriptions does not mean the node's side has matched
        # us yet, and a best-effort scan sent before that is lost: start once the node has
        # published diagnostics since we connected (it is spinning, discovery has settled).
        connected_at = time.monotonic()
        _wait(
            lambda: recorder.diagnostics_time > connected_at, DISCOVERY_TIMEOUT, process, log_path, "to spin"
        )
        sent = {"scans": 0, "poses": 0, "transforms": 0}
        if plan.pose_topic is None:
            publishers[TF_STATIC_TOPIC].publish(_tf_cdr(plan.timeless))
            sent["transforms"] += len(plan.timeless)
        started = time.monotonic()
        with BagReader(plan.path) as reader:
            first_ns: int | None = None
            bag = reader.cdr_messages([t for t in (plan.scan_topic, plan.pose_topic) if t])
            stream = heapq.merge(
                ((log_ns, topic, data) for topic, _, log_ns, data in bag),
                ((log_ns, TF_TOPIC, _tf_cdr([sample])) for log_ns, sample in plan.transforms),
                key=lambda record: record[0],
            )
            for log_ns, topic, data in stream:
                first_ns = log_ns if first_ns is None else first_ns
                delay = started + (log_ns - first_ns) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                publishers[topic].publish(data)
                kind = "scans" if topic == plan.scan_topic else "transforms" if topic == TF_TOPIC else "poses"
                sent[kind] += 1
        period = float(values["publish_period"])

        def settled() -> bool:
            done = recorder.count("scans_received") >= sent["scans"] and recorder.count("scans_waiting") == 0
            return done and bool(recorder.diagnostics)

        _wait(settled, SETTLE_TIMEOUT + 2 * period, process, log_path, "to integrate every scan", fail=False)
        settled_at = time.monotonic()

        def final_maps_received() -> bool:
            """The publish tick after the last change has come and gone (no map for a period
            since), and both maps of the last publication are in (topics are not ordered)."""
            quiet = time.monotonic() - max(settled_at, recorder.last_map_time) >= period + 0.5
            return quiet and recorder.pair_complete()

        _wait(final_maps_received, SETTLE_TIMEOUT + 3 * period, process, log_path, "to publish its maps")
        return sent, time.monotonic() - started
    finally:
        session.close()


def _wait(
    condition: Any, timeout: float, process: subprocess.Popen[bytes], log: Path, what: str, fail: bool = True
) -> None:
    """Poll ``condition`` until true; ReplayError if the node dies, or on timeout if ``fail``."""
    deadline = time.monotonic() + timeout
    while not condition():
        if process.poll() is not None:
            last = (log.read_text().strip().splitlines() or [""])[-1]
            raise ReplayError(f"--live: {NODE_NAME} exited with code {process.returncode}: {last}")
        if time.monotonic() > deadline:
            if not fail:
                return
            raise ReplayError(f"--live: timed out after {timeout:.0f} s waiting for {NODE_NAME} {what}")
        time.sleep(0.05)


def _stop(process: subprocess.Popen[bytes]) -> int:
    """SIGINT the node (it exits 0 after a clean shutdown); kill it if it hangs."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return int(process.returncode)


def _tf_cdr(samples: Iterable[TransformSample]) -> bytes:
    """A tf2_msgs/TFMessage of ``samples``, serialised as CDR."""
    transforms = [
        transform_stamped(s.stamp_ns, s.parent, s.child, s.value.translation, s.value.rotation)
        for s in samples
    ]
    return bytes(TYPESTORE.serialize_cdr(tf_message(transforms), TF_MESSAGE))


def _decode_grid(data: bytes) -> Any:
    from nav_msgs.msg import OccupancyGrid
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, OccupancyGrid)


def _final_maps(recorder: _Recorder, resolution: float) -> FinalMaps:
    """The node's last maps (the message's float32 resolution replaced by the parameter)."""
    grids = {}
    for topic in ("/map_raw", "/map"):
        data = recorder.latest(topic)
        if data is None:
            raise ReplayError(f"--live: the node published no {topic}")
        grids[topic] = _decode_grid(data)
    raw, filtered = grids["/map_raw"], grids["/map"]
    info = raw.info

    def values_of(grid: Any) -> np.ndarray:
        return np.frombuffer(grid.data, dtype=np.int8).reshape(grid.info.height, grid.info.width).copy()

    origin = (float(info.origin.position.x), float(info.origin.position.y))
    return FinalMaps(values_of(raw), values_of(filtered), resolution, origin)


def _reasons(diagnostics: dict[str, str], prefix: str) -> dict[str, int]:
    return {
        key[len(prefix) :]: int(value) for key, value in sorted(diagnostics.items()) if key.startswith(prefix)
    }
