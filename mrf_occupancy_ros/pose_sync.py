"""Time synchronisation of scans with poses, without tf2 or message_filters.

Poses arrive in a bounded, time-ordered buffer. The pose at a scan's stamp is interpolated
between the poses around it (linear in position, shortest arc in yaw). A scan newer than
every pose waits, in a bounded queue, for up to ``max_scan_wait`` seconds of the caller's
clock; when the wait ends the nearest pose is used if it lies within ``pose_tolerance``,
otherwise the scan is rejected. Stamps and clocks are float seconds.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

from .scan import Pose2D

Item = TypeVar("Item")

NO_POSE = "no_pose_within_tolerance"
TOO_OLD = "scan_older_than_pose_buffer"
QUEUE_FULL = "scan_queue_full"


def wrap_angle(angle: float) -> float:
    """The angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def interpolate(p0: Pose2D, p1: Pose2D, fraction: float) -> Pose2D:
    """Pose a ``fraction`` of the way from p0 to p1 (shortest arc in yaw)."""
    return Pose2D(
        p0.x + fraction * (p1.x - p0.x),
        p0.y + fraction * (p1.y - p0.y),
        wrap_angle(p0.yaw + fraction * wrap_angle(p1.yaw - p0.yaw)),
    )


class PoseBuffer:
    """Poses sorted by stamp; holds at most ``capacity`` poses spanning ``span`` seconds."""

    def __init__(self, span: float = 30.0, capacity: int = 10000):
        self.span = span
        self.capacity = capacity
        self._stamps: list[float] = []
        self._poses: list[Pose2D] = []

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def oldest(self) -> float | None:
        return self._stamps[0] if self._stamps else None

    @property
    def newest(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    @property
    def duration(self) -> float:
        """Seconds between the oldest and the newest pose (0 when fewer than two)."""
        return self._stamps[-1] - self._stamps[0] if self._stamps else 0.0

    def add(self, stamp: float, pose: Pose2D) -> None:
        """Insert a pose (out of order is fine; an equal stamp replaces).

        A pose older than the newest one by more than ``span`` means the clock jumped back
        (a simulator or a looping bag restarted): the buffer starts again from it, rather
        than dropping every pose from now on as too old.
        """
        if self._stamps and stamp < self._stamps[-1] - self.span:
            self.clear()
        index = bisect.bisect_left(self._stamps, stamp)
        if index < len(self._stamps) and self._stamps[index] == stamp:
            self._poses[index] = pose
        else:
            self._stamps.insert(index, stamp)
            self._poses.insert(index, pose)
        newest = self._stamps[-1]
        drop = bisect.bisect_left(self._stamps, newest - self.span)
        drop = max(drop, len(self._stamps) - self.capacity)
        if drop > 0:
            del self._stamps[:drop]
            del self._poses[:drop]

    def clear(self) -> None:
        self._stamps.clear()
        self._poses.clear()

    def interpolate(self, stamp: float, tolerance: float) -> Pose2D | None:
        """The pose at ``stamp`` if poses bracket it and the nearer one is within
        ``tolerance`` seconds (an exact stamp needs no bracket); else None."""
        index = bisect.bisect_left(self._stamps, stamp)
        if index < len(self._stamps) and self._stamps[index] == stamp:
            return self._poses[index]
        if index == 0 or index == len(self._stamps):
            return None
        t0, t1 = self._stamps[index - 1], self._stamps[index]
        if min(stamp - t0, t1 - stamp) > tolerance:
            return None
        return interpolate(self._poses[index - 1], self._poses[index], (stamp - t0) / (t1 - t0))

    def nearest(self, stamp: float, tolerance: float) -> Pose2D | None:
        """The pose whose stamp is nearest ``stamp``, if within ``tolerance``; else None."""
        if not self._stamps:
            return None
        index = bisect.bisect_left(self._stamps, stamp)
        candidates = [i for i in (index - 1, index) if 0 <= i < len(self._stamps)]
        best = min(candidates, key=lambda i: abs(self._stamps[i] - stamp))
        return self._poses[best] if abs(self._stamps[best] - stamp) <= tolerance else None


@dataclass(frozen=True)
class Matched(Generic[Item]):
    """A scan (any caller object) with the pose at its stamp."""

    stamp: float
    item: Item
    pose: Pose2D


@dataclass(frozen=True)
class Unmatched(Generic[Item]):
    """A scan that got no pose, with the reason code."""

    stamp: float
    item: Item
    reason: str


@dataclass
class _Waiting(Generic[Item]):
    stamp: float
    item: Item
    deadline: float


class ScanSynchronizer(Generic[Item]):
    """Pairs scans with interpolated poses; scans may wait for poses not yet received."""

    def __init__(
        self,
        pose_tolerance: float = 0.1,
        max_scan_wait: float = 0.5,
        max_waiting: int = 100,
        buffer_span: float = 30.0,
        buffer_capacity: int = 10000,
    ):
        self.pose_tolerance = pose_tolerance
        self.max_scan_wait = max_scan_wait
        self.max_waiting = max_waiting
        self.poses = PoseBuffer(buffer_span, buffer_capacity)
        self._waiting: deque[_Waiting[Item]] = deque()

    @property
    def waiting(self) -> int:
        """Scans queued for a pose."""
        return len(self._waiting)

    def add_pose(self, stamp: float, pose: Pose2D, now: float) -> list[Matched[Item] | Unmatched[Item]]:
        """Store a pose; returns waiting scans that it resolves."""
        self.poses.add(stamp, pose)
        return self.poll(now)

    def add_scan(self, stamp: float, item: Item, now: float) -> list[Matched[Item] | Unmatched[Item]]:
        """Match a scan now, queue it, or reject it; returns every scan resolved."""
        results: list[Matched[Item] | Unmatched[Item]] = []
        newest = self.poses.newest
        if newest is None or stamp > newest:
            if len(self._waiting) >= self.max_waiting:
                oldest = self._waiting.popleft()
                results.append(self._resolve_expired(oldest, QUEUE_FULL))
            self._waiting.append(_Waiting(stamp, item, now + self.max_scan_wait))
            return results + self.poll(now)
        results.append(self._match(stamp, item))
        return results

    def poll(self, now: float) -> list[Matched[Item] | Unmatched[Item]]:
        """Resolve waiting scans that a pose now brackets or whose wait has ended."""
        results: list[Matched[Item] | Unmatched[Item]] = []
        still: deque[_Waiting[Item]] = deque()
        newest = self.poses.newest
        for waiting in self._waiting:
            if newest is not None and waiting.stamp <= newest:
                results.append(self._match(waiting.stamp, waiting.item))
            elif now >= waiting.deadline:
                results.append(self._resolve_expired(waiting, NO_POSE))
            else:
                still.append(waiting)
        self._waiting = still
        return results

    def flush(self) -> list[Matched[Item] | Unmatched[Item]]:
        """Resolve every waiting scan now (end of a bag, shutdown)."""
        results = [self._resolve_expired(w, NO_POSE) for w in self._waiting]
        self._waiting.clear()
        return results

    def clear(self) -> None:
        self.poses.clear()
        self._waiting.clear()

    def _match(self, stamp: float, item: Item) -> Matched[Item] | Unmatched[Item]:
        pose = self.poses.interpolate(stamp, self.pose_tolerance)
        if pose is None:
            pose = self.poses.nearest(stamp, self.pose_tolerance)
        if pose is not None:
            return Matched(stamp, item, pose)
        oldest = self.poses.oldest
        reason = TOO_OLD if oldest is not None and stamp < oldest else NO_POSE
        return Unmatched(stamp, item, reason)

    def _resolve_expired(self, waiting: _Waiting[Item], reason: str) -> Matched[Item] | Unmatched[Item]:
        pose = self.poses.nearest(waiting.stamp, self.pose_tolerance)
        if pose is not None:
            return Matched(waiting.stamp, waiting.item, pose)
        return Unmatched(waiting.stamp, waiting.item, reason)
