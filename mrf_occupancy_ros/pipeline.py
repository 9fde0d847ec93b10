"""Scan and pose messages in, integrated map out: the path shared by the node and replay.

Messages are read by attribute (rclpy and rosbags objects alike). A scan goes through the
same steps wherever it comes from: stamp check, geometry check, synchronisation with the
poses (pose_sync), the laser mounting offset, and OnlineMapper.insert_scan. Every scan
ends integrated or rejected with a reason code; a rejected one changes no cell.
``now`` is the caller's clock in seconds (node time live, bag time offline).
"""

from __future__ import annotations

import time
import traceback
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .mapper import OnlineMapper
from .messages import check_frame, header_stamp, header_stamp_ns, pose_from_msg, scan_from_msg
from .params import Value, laser_offset
from .pose_sync import Matched, ScanSynchronizer, Unmatched
from .scan import LaserScan, Pose2D, ScanRejected, validate_scan

TIMING_WINDOW = 1000
"""Integration times kept for the percentiles (most recent scans)."""
PAUSED = "paused"
"""Reason code of scans dropped while the pipeline is paused."""
INTERNAL_ERROR = "internal_error"
"""Reason code of scans whose integration raised an unexpected exception."""
FUTURE_POSE = "pose_from_the_future"
"""Reason code of a pose stamped more than the pose buffer's span after ``now``: taking it
would push every real pose out of the buffer and stop mapping until the clock caught up."""


@dataclass
class PipelineStats:
    """Counters since start (or reset): received = integrated + rejected + waiting."""

    scans_received: int = 0
    scans_integrated: int = 0
    scans_rejected: Counter[str] = field(default_factory=Counter)
    poses_received: int = 0
    poses_rejected: Counter[str] = field(default_factory=Counter)
    newest_integrated_stamp_ns: int | None = None
    integration_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=TIMING_WINDOW))
    latency_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=TIMING_WINDOW))
    """Receipt of a scan message to the end of its integration (includes waiting for a pose)."""

    def integration_percentile(self, q: float) -> float:
        """q-th percentile (0..100) of recent per-scan integration times, seconds."""
        return float(np.percentile(self.integration_seconds, q)) if self.integration_seconds else 0.0

    def latency_percentile(self, q: float) -> float:
        """q-th percentile (0..100) of recent receipt-to-integration latencies, seconds."""
        return float(np.percentile(self.latency_seconds, q)) if self.latency_seconds else 0.0


@dataclass(frozen=True)
class StampedScan:
    """A scan waiting for its pose, with its exact header stamp (integer nanoseconds)."""

    scan: LaserScan
    stamp_ns: int
    received: float  # time.perf_counter() when the message arrived, seconds


class ScanPipeline:
    """Validates, synchronises and integrates scans into an OnlineMapper."""

    def __init__(
        self,
        mapper: OnlineMapper,
        synchronizer: ScanSynchronizer[StampedScan],
        laser_offset: Pose2D,
        map_frame: str = "map",
    ):
        self.mapper = mapper
        self.sync = synchronizer
        self.laser_offset = laser_offset
        self.map_frame = map_frame
        self.stats = PipelineStats()
        self.paused = False
        self.on_internal_error: Callable[[str], None] | None = None
        """Called with the traceback text of an unexpected exception while integrating."""

    @property
    def scans_waiting(self) -> int:
        return self.sync.waiting

    def add_pose_msg(self, msg: Any, now: float) -> None:
        """A PoseStamped, PoseWithCovarianceStamped or Odometry of the base in map_frame."""
        self.stats.poses_received += 1
        try:
            check_frame(msg, self.map_frame)
            stamp = header_stamp(msg)
            pose = pose_from_msg(msg)
            if stamp > now + self.sync.poses.span:
                raise ScanRejected(FUTURE_POSE, f"stamp {stamp:.3f} s is far after the clock's {now:.3f} s")
        except ScanRejected as rejected:
            self.stats.poses_rejected[rejected.reason] += 1
            return
        self._integrate(self.sync.add_pose(stamp, pose, now))

    def add_scan_msg(self, msg: Any, now: float) -> None:
        """A sensor_msgs/LaserScan."""
        received = time.perf_counter()
        self.stats.scans_received += 1
        try:
            stamp, stamp_ns = header_stamp(msg), header_stamp_ns(msg)
            scan = scan_from_msg(msg)
            validate_scan(scan)
        except ScanRejected as rejected:
            self.stats.scans_rejected[rejected.reason] += 1
            return
        self._integrate(self.sync.add_scan(stamp, StampedScan(scan, stamp_ns, received), now))

    def poll(self, now: float) -> None:
        """Resolve scans whose wait for a pose has ended."""
        self._integrate(self.sync.poll(now))

    def flush(self) -> None:
        """Resolve every waiting scan (end of input)."""
        self._integrate(self.sync.flush())

    def reset(self) -> None:
        """Clear the map; poses and counters are kept."""
        self.mapper.reset()

    def _integrate(self, results: list[Matched[StampedScan] | Unmatched[StampedScan]]) -> None:
        for result in results:
            if isinstance(result, Unmatched):
                self.stats.scans_rejected[result.reason] += 1
                continue
            if self.paused:
                self.stats.scans_rejected[PAUSED] += 1
                continue
            started = time.perf_counter()
            try:
                self.mapper.insert_scan(result.item.scan, result.pose.compose(self.laser_offset))
            except ScanRejected as rejected:
                self.stats.scans_rejected[rejected.reason] += 1
                continue
            except Exception:  # a bug or MemoryError: count it, keep the other scans going
                self.stats.scans_rejected[INTERNAL_ERROR] += 1
                if self.on_internal_error is not None:
                    self.on_internal_error(traceback.format_exc())
                continue
            finished = time.perf_counter()
            self.stats.integration_seconds.append(finished - started)
            self.stats.latency_seconds.append(finished - result.item.received)
            self.stats.scans_integrated += 1
            newest, stamp = self.stats.newest_integrated_stamp_ns, result.item.stamp_ns
            self.stats.newest_integrated_stamp_ns = stamp if newest is None else max(newest, stamp)


def pipeline_from_params(mapper: OnlineMapper, values: dict[str, Value]) -> ScanPipeline:
    """A ScanPipeline with the synchroniser, laser offset and frame the parameters give."""
    synchronizer: ScanSynchronizer[StampedScan] = ScanSynchronizer(
        pose_tolerance=float(values["pose_tolerance"]),
        max_scan_wait=float(values["max_scan_wait"]),
        max_waiting=int(values["max_waiting_scans"]),
        buffer_span=float(values["pose_buffer_span"]),
    )
    return ScanPipeline(mapper, synchronizer, laser_offset(values), str(values["map_frame"]))
