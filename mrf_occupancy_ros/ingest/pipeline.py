"""Scan, pose and transform messages in, integrated map out: the path shared by the node
and replay.

Messages are read by attribute (rclpy and rosbags objects alike). A scan goes through the
same steps wherever it comes from: stamp check, geometry check, synchronisation with its
pose source (pose_sync: a pose topic and the laser mounting, or a frame tree fed by
TFMessages), and OnlineMapper.insert_scan. Every scan ends integrated or rejected with a
reason code; a rejected one changes no cell. ``now`` is the caller's clock in seconds
(node time live, bag time offline).
"""

from __future__ import annotations

import time
import traceback
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.mapper import OnlineMapper
from ..core.scan import LaserScan, Pose2D, mirrored, validate_scan
from ..errors import PoseRejected, Reason, Rejected
from .messages import (
    TransformSample,
    check_frame,
    frame_id,
    header_stamp,
    header_stamp_ns,
    pose_from_msg,
    scan_from_msg,
    transform_from_msg,
)
from .pose_sync import Matched, Placement, PoseSource, ScanSynchronizer, TopicPoses, Unmatched

TIMING_WINDOW = 1000
"""Integration times kept for the percentiles (most recent scans)."""


@dataclass
class PipelineStats:
    """Counters since start (or reset): received = integrated + rejected + waiting."""

    scans_received: int = 0
    scans_integrated: int = 0
    scans_rejected: Counter[str] = field(default_factory=Counter)
    poses_received: int = 0
    poses_rejected: Counter[str] = field(default_factory=Counter)
    transforms_received: int = 0
    transforms_rejected: Counter[str] = field(default_factory=Counter)
    newest_integrated_stamp_ns: int | None = None
    first_scan_stamp: float | None = None
    last_scan_stamp: float | None = None
    """Oldest and newest header stamp (s) of the scans received with a nonzero stamp."""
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
    frame: str = ""  # the scan's frame id


class ScanPipeline:
    """Validates, synchronises and integrates scans into an OnlineMapper."""

    def __init__(
        self,
        mapper: OnlineMapper,
        synchronizer: ScanSynchronizer[StampedScan],
        map_frame: str = "map",
    ):
        self.mapper = mapper
        self.sync = synchronizer
        self.map_frame = map_frame
        self.stats = PipelineStats()
        self.paused = False
        self.on_internal_error: Callable[[str], None] | None = None
        """Called with the traceback text of an unexpected exception while integrating."""
        self.on_integrated: Callable[[StampedScan, Placement], None] | None = None
        """Called with each scan integrated and where it was taken (the live view)."""
        self.insert: Callable[[LaserScan, Pose2D], object] | None = None
        """What integrates a placed scan (raising Rejected) if not the mapper's insert_scan:
        offline, its queue_scan (integrated later, many scans per compiled call)."""

    @property
    def source(self) -> PoseSource:
        return self.sync.source

    @property
    def scans_waiting(self) -> int:
        return self.sync.waiting

    def add_pose_msg(self, msg: Any, now: float) -> None:
        """A PoseStamped, PoseWithCovarianceStamped or Odometry of the base in map_frame."""
        self.stats.poses_received += 1
        poses = self.source
        try:
            if not isinstance(poses, TopicPoses):
                raise PoseRejected(Reason.NOT_TOPIC_POSES, "scans are placed by TF")
            check_frame(msg, self.map_frame)
            stamp = header_stamp(msg)
            pose = pose_from_msg(msg)
            if stamp > now + poses.buffer.span:
                raise PoseRejected(
                    Reason.FUTURE_POSE, f"stamp {stamp:.3f} s is far after the clock's {now:.3f} s"
                )
        except Rejected as rejected:
            self.stats.poses_rejected[rejected.reason] += 1
            return
        poses.add(stamp, pose)
        self._integrate(self.sync.poll(now))

    def add_transforms_msg(self, msg: Any, now: float, static: bool) -> None:
        """A tf2_msgs/TFMessage (of /tf, or of /tf_static when ``static``) for the frame
        tree of the pose source; ignored if the source has none."""
        if getattr(self.source, "tree", None) is None:
            return
        samples = []
        for transform in msg.transforms:
            self.stats.transforms_received += 1
            try:
                samples.append(transform_from_msg(transform, static))
            except Rejected as rejected:
                self.stats.transforms_rejected[rejected.reason] += 1
        self._add_transforms(samples, now, static)

    def add_transform_samples(self, samples: list[TransformSample], now: float, static: bool) -> None:
        """Transforms already read (e.g. the timeless ones of a bag) for the frame tree."""
        if getattr(self.source, "tree", None) is None:
            return
        self.stats.transforms_received += len(samples)
        self._add_transforms(samples, now, static)

    def _add_transforms(self, samples: list[TransformSample], now: float, static: bool) -> None:
        tree = self.source.tree  # type: ignore[attr-defined]
        for sample in samples:
            if not static and sample.stamp > now + tree.span:
                reason = Reason.FUTURE_TRANSFORM
            elif not tree.set_transform(sample.parent, sample.child, sample.stamp, sample.value, static):
                reason = Reason.TF_LOOP
            else:
                continue
            self.stats.transforms_rejected[reason] += 1
        self._integrate(self.sync.poll(now))

    def add_scan_msg(self, msg: Any, now: float) -> None:
        """A sensor_msgs/LaserScan."""
        received = time.perf_counter()
        self.stats.scans_received += 1
        try:
            stamp, stamp_ns = header_stamp(msg), header_stamp_ns(msg)
            stats = self.stats
            stats.first_scan_stamp = min(stamp, stats.first_scan_stamp or stamp)
            stats.last_scan_stamp = max(stamp, stats.last_scan_stamp or stamp)
            scan = scan_from_msg(msg)
            validate_scan(scan)
        except Rejected as rejected:
            self.stats.scans_rejected[rejected.reason] += 1
            return
        frame = frame_id(msg)
        item = StampedScan(scan, stamp_ns, received, frame)
        self._integrate(self.sync.add_scan(stamp, item, now, frame))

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
                self.stats.scans_rejected[Reason.PAUSED] += 1
                continue
            started = time.perf_counter()
            placement = result.placement
            scan = mirrored(result.item.scan) if placement.mirrored else result.item.scan
            try:
                (self.insert or self.mapper.insert_scan)(scan, placement.pose)
            except Rejected as rejected:
                self.stats.scans_rejected[rejected.reason] += 1
                continue
            except Exception:  # a bug or MemoryError: count it, keep the other scans going
                self.stats.scans_rejected[Reason.INTERNAL_ERROR] += 1
                if self.on_internal_error is not None:
                    self.on_internal_error(traceback.format_exc())
                continue
            finished = time.perf_counter()
            self.stats.integration_seconds.append(finished - started)
            self.stats.latency_seconds.append(finished - result.item.received)
            self.stats.scans_integrated += 1
            newest, stamp = self.stats.newest_integrated_stamp_ns, result.item.stamp_ns
            self.stats.newest_integrated_stamp_ns = stamp if newest is None else max(newest, stamp)
            if self.on_integrated is not None:
                self._report(self.on_integrated, result.item, placement)

    def _report(
        self, callback: Callable[[StampedScan, Placement], None], item: StampedScan, placement: Placement
    ) -> None:
        """on_integrated; its exception is an internal error that stops no other scan."""
        try:
            callback(item, placement)
        except Exception:
            if self.on_internal_error is not None:
                self.on_internal_error(traceback.format_exc())
