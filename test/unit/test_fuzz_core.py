"""Fuzzing the scan path without DDS: ScanPipeline + OnlineMapper under hypothesis streams
of valid messages mixed with messages malformed in every field (support.fuzzing).

Invariants, after every message: nothing raises; a message that integrates no scan changes
no cell; received = integrated + rejected + waiting; the map stays within max_cells and
12 bytes a cell. At the end of a stream the map is bit for bit the map of a pipeline fed
only the stream's valid messages, and the published values (refreshed scan by scan) are the
filter mode's map of the final layers. Each stream draws its filter mode, output mode and
kernel radius (MAP_SETTINGS). ``make test`` runs 15 streams, derandomised (the same every
run); ``make fuzz`` (MRF_FUZZ_SCALE=20) 20 x 180 fresh random ones, at least 10,000 messages.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrf_occupancy_ros.core.conversions import occupancy_values
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import FilterMode
from mrf_occupancy_ros.errors import Reason
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.files.params import pipeline_from_params
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from support.examples import DERANDOMIZE, examples
from support.fuzzing import (
    BUFFER_SPAN,
    COUNT_MALFORMATIONS,
    MAX_CELLS,
    POSE_MALFORMATIONS,
    SCAN_MALFORMATIONS,
    Event,
    Pose,
    Scan,
    StreamRunner,
    check_invariants,
    events,
    fingerprint,
    namespace_pose,
    namespace_scan,
    quaternion,
)

STREAMS = examples(quick=15, full=180)  # 180 streams are about 11,000 messages
MIN_MESSAGES = min(10_000, round(10_000 * STREAMS / 180))
"""Messages the stream test must have sent: at least 10,000 (the issue's count) under
make fuzz; make test's 15 streams as many a stream (833)."""
T0_NS = 1_000_000_000_000
MESSAGE_NS = 10_000_000
"""The core's clock moves 10 ms per message."""
FUZZ = settings(
    max_examples=STREAMS,
    deadline=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


MAP_SETTINGS = [
    {"filter_mode": mode, "output_mode": output, **kernel}
    for mode in FilterMode
    for output in ("trinary", "scale")
    for kernel in (
        {},  # the paper's 3 x 3 kernel
        {"kernel_size": 5},
        {"kernel_mode": "exact", "sigma2": 1e-4, "exact_eps": 0.5},  # 1 x 1: the gate's margin exceeds r
    )
]
"""Parameters of the map a stream is fuzzed with (filter mode, output, kernel radius 1 / 2 / 0)."""


def pipeline(settings: dict[str, Any] | None = None) -> ScanPipeline:
    values = {**params.defaults(), "resolution": 0.1, "max_cells": MAX_CELLS, "pose_buffer_span": BUFFER_SPAN}
    values |= settings or {}
    return pipeline_from_params(OnlineMapper(params.mapper_config(values)), values)


def check_published_map(mapper: OnlineMapper) -> None:
    """The map's values, refreshed scan by scan, are the filter mode's map of the final layers."""
    output = mapper.config.output
    expected = occupancy_values(
        mapper.published_log_odds(), mapper.filtered_known, output.output_mode, output.occupied_thresh,
        output.free_thresh,
    )  # fmt: skip
    assert np.array_equal(mapper.filtered_values, expected)


def run_stream(stream: list[Event], settings: dict[str, Any] | None = None) -> StreamRunner:
    """The stream through a pipeline and (its valid pairs) a reference; both must end equal."""
    under_test, reference, clock = pipeline(settings), pipeline(settings), [T0_NS]

    def send(topic: str, msg: Any, now: float) -> None:
        (under_test.add_scan_msg if topic == "scan" else under_test.add_pose_msg)(msg, now)
        clock[0] += MESSAGE_NS

    def advance(seconds: float) -> None:
        clock[0] += round(seconds * 1e9)
        for each in (under_test, reference):
            each.poll(clock[0] * 1e-9)
        check_invariants(under_test)

    runner = StreamRunner(send, under_test, reference, lambda: clock[0], advance)
    runner.run(stream)
    for each in (under_test, reference):
        each.flush()
    check_invariants(under_test)
    assert under_test.scans_waiting == 0
    assert fingerprint(under_test.mapper) == fingerprint(reference.mapper)
    assert under_test.stats.scans_integrated == reference.stats.scans_integrated
    check_published_map(under_test.mapper)
    return runner


def test_streams_of_valid_and_malformed_messages() -> None:
    totals = {"messages": 0, "pairs": 0, "integrated": 0}

    @FUZZ
    @given(st.lists(events(), min_size=30, max_size=80), st.sampled_from(MAP_SETTINGS))
    def check(stream: list[Event], settings: dict[str, Any]) -> None:
        runner = run_stream(stream, settings)
        totals["messages"] += runner.outcome.messages
        totals["pairs"] += runner.outcome.pairs
        totals["integrated"] += runner.reference.stats.scans_integrated

    check()
    print(f"fuzzed {totals}")
    assert totals["messages"] >= MIN_MESSAGES, totals
    assert totals["integrated"] >= 0.8 * totals["pairs"] > 0, "most valid scans must be integrated"


# -- each malformation on its own, with its reason code --------------------------------
GOOD_SCAN = Scan(
    np.full(181, 2.0, np.float32), -math.pi / 2, math.pi / 2, math.pi / 180, 0.05, 8.0
)  # angle_max is the 181st beam's
GOOD_POSE = Pose(0.5, -0.25, **quaternion(0.3))
SCAN_REASONS = {
    **{name: "range_count_mismatch" for name in COUNT_MALFORMATIONS},
    "empty": "empty_scan",
    **{name: "bad_angle_increment" for name in SCAN_MALFORMATIONS if name.endswith("_increment")},
    **{name: "bad_angles" for name in ("nan_angle_min", "inf_angle_max", "reversed_angles")},
    "angles_wider_than_two_turns": "bad_angles",
    **{name: "bad_range_limits" for name in SCAN_MALFORMATIONS if "range_m" in name},
}
SCAN_REASONS |= {"huge_increment": "range_count_mismatch", "tiny_increment": "range_count_mismatch"}
POSE_REASONS = {name: "bad_pose" for name in POSE_MALFORMATIONS} | {
    "wrong_frame": "wrong_frame",
    "zero_stamp": "zero_stamp",
}


def mapped_pipeline() -> tuple[ScanPipeline, float]:
    """A pipeline that has integrated one scan, and the stamp of its only pose (s)."""
    mapped = pipeline()
    mapped.add_pose_msg(namespace_pose(GOOD_POSE, T0_NS), 1000.0)
    mapped.add_scan_msg(namespace_scan(GOOD_SCAN, T0_NS), 1000.0)
    assert mapped.stats.scans_integrated == 1
    return mapped, T0_NS


@pytest.mark.parametrize("name", sorted(SCAN_MALFORMATIONS))
@pytest.mark.parametrize("value", [0.0, 1.0])
def test_each_scan_malformation_is_rejected_with_its_reason(name: str, value: float) -> None:
    assert set(SCAN_REASONS) == set(SCAN_MALFORMATIONS)
    mapped, stamp = mapped_pipeline()
    before = fingerprint(mapped.mapper)
    mapped.add_scan_msg(namespace_scan(SCAN_MALFORMATIONS[name](GOOD_SCAN, value), stamp), 1000.0)
    assert dict(mapped.stats.scans_rejected) == {SCAN_REASONS[name]: 1}
    assert fingerprint(mapped.mapper) == before
    check_invariants(mapped)


@pytest.mark.parametrize("name", sorted(POSE_MALFORMATIONS))
def test_each_pose_malformation_is_rejected_with_its_reason(name: str) -> None:
    mapped, stamp = mapped_pipeline()
    bad = POSE_MALFORMATIONS[name](GOOD_POSE, 0.0)
    mapped.add_pose_msg(namespace_pose(bad, 0 if name == "zero_stamp" else stamp + 10**8), 1000.0)
    assert dict(mapped.stats.poses_rejected) == {POSE_REASONS[name]: 1}
    assert len(mapped.source) == 1


# -- targeted cases -------------------------------------------------------------------
def test_a_pose_far_in_the_future_does_not_stop_mapping() -> None:
    """Found by the stream fuzzer: one pose stamped a day ahead used to push every real pose
    out of the buffer, and every later scan was rejected as older than the buffer."""
    mapped, stamp = mapped_pipeline()
    mapped.add_pose_msg(namespace_pose(GOOD_POSE, stamp + 86_400 * 10**9), 1000.1)
    assert dict(mapped.stats.poses_rejected) == {Reason.FUTURE_POSE: 1}
    for k in range(1, 6):
        mapped.add_pose_msg(namespace_pose(GOOD_POSE, stamp + k * 10**8), 1000.0 + 0.1 * k)
        mapped.add_scan_msg(namespace_scan(GOOD_SCAN, stamp + k * 10**8), 1000.0 + 0.1 * k)
    assert mapped.stats.scans_integrated == 6 and not mapped.stats.scans_rejected
    # Within the span, a pose ahead of the clock (clock skew) is taken.
    mapped.add_pose_msg(namespace_pose(GOOD_POSE, stamp + 20 * 10**9), 1000.6)
    assert mapped.source.buffer.newest == pytest.approx(stamp * 1e-9 + 20.0)


def huge_scan(ranges: np.ndarray, beams: int = 100_000, extra: int = 0) -> Scan:
    increment = float(np.float32(2.0 * math.pi / beams))
    return Scan(ranges.astype(np.float32), -math.pi, float(np.float32(-math.pi + increment * (beams - 1))),
                increment, 0.05, 8.0)  # fmt: skip


def test_100000_beam_scans() -> None:
    """A handful of 100,000-beam scans: valid (with and without readings), inconsistent."""
    rng = np.random.default_rng(5)
    mapped, stamp = mapped_pipeline()
    special = rng.choice([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e30, 2.0], 100_000)
    short_angles = Scan(np.ones(100_000, np.float32), 0.0, 0.999, 0.001, 0.0, 8.0)
    cases = [
        ("valid", huge_scan(rng.uniform(0.5, 3.0, 100_000)), None),
        ("special readings", huge_scan(special), None),
        ("all NaN", huge_scan(np.full(100_000, np.nan)), None),
        ("one beam too many", huge_scan(np.ones(100_002)), "range_count_mismatch"),
        ("angle_max of 1,000 beams", short_angles, "range_count_mismatch"),
    ]
    for number, (name, scan, reason) in enumerate(cases, start=1):
        scan_stamp = stamp + number * 10**8
        mapped.add_pose_msg(namespace_pose(GOOD_POSE, scan_stamp), 1000.0)
        before, integrated = fingerprint(mapped.mapper), mapped.stats.scans_integrated
        observed = int(mapped.mapper.observed.sum())
        mapped.add_scan_msg(namespace_scan(scan, scan_stamp), 1000.0)
        check_invariants(mapped)
        if reason is None:
            assert mapped.stats.scans_integrated == integrated + 1, name
        else:
            assert mapped.stats.scans_rejected[reason] >= 1 and fingerprint(mapped.mapper) == before, name
        if name == "valid":
            assert mapped.mapper.observed.sum() > observed + 1000, "a full turn of readings observes the room"
    assert mapped.stats.scans_integrated == 4
