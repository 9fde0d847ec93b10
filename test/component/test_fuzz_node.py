"""Fuzzing the mrf_mapper node over real DDS: hypothesis streams of valid and malformed
scans and poses (support.fuzzing), sent one at a time to the node in-process; a core
pipeline fed only the valid messages is the reference.

Invariants: no callback fails (no internal error), a message that integrates no scan
changes no cell, the map stays within max_cells, the node keeps mapping the valid
messages bit for bit like the reference, and its diagnostics say received = integrated +
rejected + waiting. Examples are derandomised; shrinking is off (the node's state carries
over from one example to the next, so a shrunk example would not replay the failure).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Quaternion
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan

from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.files.params import pipeline_from_params
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from mrf_occupancy_ros.ros.node import MrfMapperNode
from support import fuzzing
from support.dds import FAST, Harness, next_domain_id, ros_context, send
from support.examples import DERANDOMIZE, examples
from support.fuzzing import (
    BUFFER_SPAN,
    MAX_CELLS,
    Event,
    Scan,
    StreamRunner,
    check_invariants,
    events,
    fingerprint,
)
from support.ros_messages import header, laser_scan, pose_stamped, time_from_ns

pytestmark = pytest.mark.dds

STREAMS = examples(quick=5, full=14)
MIN_MESSAGES = round(500 * STREAMS / 14)
"""Messages the streams must send the node, 500 every 14 streams: make fuzz (280 streams)
10,000, make test (5) 179."""
OVERRIDES = {"max_cells": MAX_CELLS, "pose_buffer_span": BUFFER_SPAN, "max_scan_wait": 0.1}
EXPIRY = 0.15
"""Seconds an Advance event spins the node: longer than max_scan_wait, so waiting scans expire."""


def scan_msg(scan: Scan, stamp_ns: int) -> LaserScan:
    return laser_scan(header(time_from_ns(stamp_ns), "laser"), scan)


def pose_msg(pose: fuzzing.Pose, stamp_ns: int) -> PoseStamped:
    orientation = Quaternion(x=pose.qx, y=pose.qy, z=pose.qz, w=pose.qw)
    return pose_stamped(header(time_from_ns(stamp_ns), pose.frame), pose.x, pose.y, pose.z, orientation)


def test_the_node_maps_the_valid_messages_of_fuzzed_streams() -> None:
    values = {**params.defaults(), "resolution": 0.1, **OVERRIDES}
    reference = pipeline_from_params(OnlineMapper(params.mapper_config(values)), values)
    with ros_context(next_domain_id()) as context:
        overrides = [Parameter(name, value=value) for name, value in {**FAST, **OVERRIDES}.items()]
        node = MrfMapperNode(context=context, parameter_overrides=overrides)
        harness = Harness(context, node)
        try:
            fuzz(node, harness, reference)
        finally:
            harness.close()


def fuzz(node: MrfMapperNode, harness: Harness, reference: ScanPipeline) -> None:
    """The fuzzed streams, the 100,000-beam scans and the checks."""
    diagnostics = harness.inbox(DiagnosticArray, "/diagnostics")

    def deliver(topic: str, msg: Any, now: float) -> None:
        send(node, harness, [msg], topic)  # the node reads its own clock (wall time, like ``now``)

    runner = StreamRunner(
        deliver,
        node.pipeline,
        reference,
        time.time_ns,
        lambda _: harness.spin_for(EXPIRY),
        scan_msg,
        pose_msg,
    )

    @settings(
        max_examples=STREAMS,
        deadline=None,
        derandomize=DERANDOMIZE,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(st.lists(events(), min_size=20, max_size=60))
    def check(stream: list[Event]) -> None:
        runner.run(stream)
        harness.spin_until(lambda: node.pipeline.scans_waiting == 0, "waiting scans to expire")
        assert fingerprint(node.mapper) == fingerprint(reference.mapper)
        assert node.pipeline.stats.scans_integrated == reference.stats.scans_integrated

    check()
    print(f"fuzzed the node with {runner.outcome}")
    assert runner.outcome.messages >= MIN_MESSAGES

    # A full turn of 100,000 beams and one with two ranges too many.
    increment = float(np.float32(2.0 * math.pi / 100_000))
    ranges = np.random.default_rng(2).uniform(0.5, 3.0, 100_002).astype(np.float32)
    turn = Scan(
        ranges[:100_000], -math.pi, float(np.float32(-math.pi + increment * 99_999)), increment, 0.05, 8.0
    )
    for scan in (turn, dataclasses.replace(turn, ranges=ranges)):
        stamp_ns = runner.grid_stamp()
        runner.message("pose", pose_msg(fuzzing.Pose(0.0, 0.0), stamp_ns), valid=True)
        runner.message("scan", scan_msg(scan, stamp_ns), valid=scan is turn)
    assert fingerprint(node.mapper) == fingerprint(reference.mapper)
    assert node.pipeline.stats.scans_rejected["range_count_mismatch"] >= 1

    stats = node.pipeline.stats
    assert not node.internal_errors and "internal_error" not in stats.scans_rejected
    assert "internal_error" not in stats.poses_rejected
    check_invariants(node.pipeline)

    def reported() -> dict[str, str]:
        return (
            {pair.key: pair.value for pair in diagnostics.latest.status[0].values}
            if diagnostics.messages
            else {}
        )

    harness.spin_until(lambda: reported().get("scans_received") == str(stats.scans_received), "diagnostics")
    counts = {
        key: int(reported()[key])
        for key in ("scans_received", "scans_integrated", "scans_rejected", "scans_waiting")
    }
    assert (
        counts["scans_received"]
        == counts["scans_integrated"] + counts["scans_rejected"] + counts["scans_waiting"]
    )
    assert counts["scans_integrated"] == reference.stats.scans_integrated > 0
