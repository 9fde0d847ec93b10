"""Time synchronisation of scans with poses, without tf2 or message_filters.

A pose source places a scan's frame in the map frame at the scan's stamp: ``TopicPoses``
from a pose topic's base poses (a bounded, time-ordered buffer, interpolated linearly in
position and along the shortest arc in yaw) and the laser's mounting on the base;
``TfPoses`` from a frame tree (frame_tree). A scan whose inputs have not all arrived
(newer than every pose, or than a transform of its chain) waits, in a bounded queue, for
``max_scan_wait`` seconds of the caller's clock, longer while the caller is behind on
reading its inputs; when the wait ends the nearest pose is used if it lies within
``tolerance``, otherwise the scan is rejected. Stamps and clocks are float seconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from ..core.scan import Pose2D
from ..errors import Reason
from .frame_tree import FrameTree, planar
from .time_series import TimeSeries

Item = TypeVar("Item")

AT_BASE = Pose2D(0.0, 0.0, 0.0)
"""A laser mounted at the base's origin, facing forward."""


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


class PoseBuffer(TimeSeries[Pose2D]):
    """Poses sorted by stamp; holds at most ``capacity`` poses spanning ``span`` seconds."""

    def interpolate(self, stamp: float, tolerance: float) -> Pose2D | None:
        """The pose at ``stamp`` if poses bracket it and the nearer one is within
        ``tolerance`` seconds (an exact stamp needs no bracket); else None."""
        stamps, index = self.stamps, self.index(stamp)
        if index < len(stamps) and stamps[index] == stamp:
            return self.values[index]
        if index == 0 or index == len(stamps):
            return None
        t0, t1 = stamps[index - 1], stamps[index]
        if min(stamp - t0, t1 - stamp) > tolerance:
            return None
        return interpolate(self.values[index - 1], self.values[index], (stamp - t0) / (t1 - t0))

    def nearest(self, stamp: float, tolerance: float) -> Pose2D | None:
        """The pose whose stamp is nearest ``stamp``, if within ``tolerance``; else None."""
        if not self.stamps:
            return None
        index = self.index(stamp)
        candidates = [i for i in (index - 1, index) if 0 <= i < len(self.stamps)]
        best = min(candidates, key=lambda i: abs(self.stamps[i] - stamp))
        return self.values[best] if abs(self.stamps[best] - stamp) <= tolerance else None


@dataclass(frozen=True)
class Placement:
    """Where a scan was taken: the pose of its frame in the map frame, and whether its
    beams turn clockwise there (a laser mounted upside down)."""

    pose: Pose2D
    mirrored: bool = False


class PoseSource(Protocol):
    """Places scans: by stamp (s) and the scan's frame id."""

    tolerance: float
    mount: Pose2D

    def covers(self, stamp: float, frame: str) -> bool:
        """Whether every input needed at ``stamp`` has arrived (else a scan may wait)."""
        ...

    def lookup(self, stamp: float, frame: str) -> Placement | str:
        """The scan frame's placement at ``stamp``, or a reason code."""
        ...

    @property
    def buffered_seconds(self) -> float:
        """Seconds of poses (or transforms) held."""
        ...

    def __len__(self) -> int:
        """Poses (or transforms) held."""
        ...

    def clear(self) -> None: ...


class TopicPoses:
    """Scans placed by a pose topic: the base's pose at the scan's stamp followed by the
    laser's mounting on the base, ``mount``, or, when ``tree`` is given and links
    ``base_frame`` to the scan's frame, that chain of transforms."""

    def __init__(
        self,
        tolerance: float = 0.1,
        span: float = 30.0,
        capacity: int = 10000,
        mount: Pose2D = AT_BASE,
        tree: FrameTree | None = None,
        base_frame: str = "base_link",
    ):
        self.tolerance = tolerance
        self.buffer = PoseBuffer(span, capacity)
        self.mount = mount
        self.tree = tree
        self.base_frame = base_frame

    def add(self, stamp: float, pose: Pose2D) -> None:
        self.buffer.add(stamp, pose)

    def covers(self, stamp: float, frame: str) -> bool:
        newest = self.buffer.newest
        return newest is not None and stamp <= newest

    def lookup(self, stamp: float, frame: str) -> Placement | str:
        pose = self.buffer.interpolate(stamp, self.tolerance)
        if pose is None:
            pose = self.buffer.nearest(stamp, self.tolerance)
        if pose is None:
            oldest = self.buffer.oldest
            return Reason.TOO_OLD if oldest is not None and stamp < oldest else Reason.NO_POSE
        if self.tree is None:
            return Placement(pose.compose(self.mount))
        mounting = self.tree.lookup(self.base_frame, frame, stamp, self.tolerance)
        if mounting == Reason.NOT_CONNECTED:
            return Placement(pose.compose(self.mount))
        if isinstance(mounting, str):
            return mounting
        projected = planar(mounting)
        if isinstance(projected, str):
            return projected
        return Placement(pose.compose(projected[0]), projected[1])

    @property
    def buffered_seconds(self) -> float:
        return self.buffer.duration

    def __len__(self) -> int:
        return len(self.buffer)

    def clear(self) -> None:
        self.buffer.clear()
        if self.tree is not None:
            self.tree.clear()


class TfPoses:
    """Scans placed by a frame tree: the chain from ``fixed_frame`` to the scan's frame
    or, with ``base_frame`` set (the scan frames are not in the tree), the chain to the
    base followed by ``mount``."""

    def __init__(
        self,
        tree: FrameTree,
        fixed_frame: str,
        tolerance: float = 0.1,
        base_frame: str | None = None,
        mount: Pose2D = AT_BASE,
    ):
        self.tree = tree
        self.fixed_frame = fixed_frame
        self.tolerance = tolerance
        self.base_frame = base_frame
        self.mount = mount

    def covers(self, stamp: float, frame: str) -> bool:
        return self.tree.covers(self.fixed_frame, self.base_frame or frame, stamp)

    def lookup(self, stamp: float, frame: str) -> Placement | str:
        transform = self.tree.lookup(self.fixed_frame, self.base_frame or frame, stamp, self.tolerance)
        if isinstance(transform, str):
            return transform
        projected = planar(transform)
        if isinstance(projected, str):
            return projected
        pose, mirrored = projected
        return Placement(pose.compose(self.mount) if self.base_frame else pose, mirrored)

    @property
    def buffered_seconds(self) -> float:
        return self.tree.duration

    def __len__(self) -> int:
        return len(self.tree)

    def clear(self) -> None:
        self.tree.clear()


@dataclass(frozen=True)
class Matched(Generic[Item]):
    """A scan (any caller object) with the placement of its frame at its stamp."""

    stamp: float
    item: Item
    placement: Placement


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
    frame: str
    deadline: float


class ScanSynchronizer(Generic[Item]):
    """Pairs scans with placements from ``source``; scans may wait for inputs not yet received."""

    def __init__(
        self,
        source: PoseSource,
        max_scan_wait: float = 0.5,
        max_waiting: int = 100,
        stall_after: float | None = None,
    ):
        self.source = source
        self.max_scan_wait = max_scan_wait
        self.max_waiting = max_waiting
        self.stall_after = stall_after
        """With a value (s): a gap longer than this between two calls means the caller was
        starved (its inputs may be queued unread), so the gap does not count against the
        waiting scans' waits. None (offline): every second of the clock counts."""
        self.inputs_behind = False
        """Whether the caller has inputs received but not yet read (the node's
        backlog.InputBacklog; never offline). While so, a scan whose wait has ended keeps
        waiting, as the poses it waits for may be among them; it still leaves when
        ``max_waiting`` newer scans push it out of the queue."""
        self._waiting: deque[_Waiting[Item]] = deque()
        self._last_call: float | None = None

    @property
    def waiting(self) -> int:
        """Scans queued for a pose."""
        return len(self._waiting)

    def add_scan(
        self, stamp: float, item: Item, now: float, frame: str = ""
    ) -> list[Matched[Item] | Unmatched[Item]]:
        """Match a scan now, queue it, or reject it; returns every scan resolved."""
        self._forgive_stall(now)
        if self.source.covers(stamp, frame):
            return [self._match(stamp, item, frame)]
        results: list[Matched[Item] | Unmatched[Item]] = []
        if len(self._waiting) >= self.max_waiting:
            results.append(self._resolve_expired(self._waiting.popleft(), queue_full=True))
        self._waiting.append(_Waiting(stamp, item, frame, now + self.max_scan_wait))
        return results + self.poll(now)

    def poll(self, now: float) -> list[Matched[Item] | Unmatched[Item]]:
        """Resolve waiting scans that the inputs now cover or whose wait has ended."""
        self._forgive_stall(now)
        results: list[Matched[Item] | Unmatched[Item]] = []
        still: deque[_Waiting[Item]] = deque()
        for waiting in self._waiting:
            if self.source.covers(waiting.stamp, waiting.frame):
                results.append(self._match(waiting.stamp, waiting.item, waiting.frame))
            elif now >= waiting.deadline and not self.inputs_behind:
                results.append(self._resolve_expired(waiting))
            else:
                still.append(waiting)
        self._waiting = still
        return results

    def _forgive_stall(self, now: float) -> None:
        """Move the waiting scans' deadlines on by a stall of the caller (see stall_after)."""
        if self.stall_after is not None and self._last_call is not None:
            gap = now - self._last_call
            if gap > self.stall_after:
                for waiting in self._waiting:
                    waiting.deadline += gap
        self._last_call = now

    def flush(self) -> list[Matched[Item] | Unmatched[Item]]:
        """Resolve every waiting scan now (end of a bag, shutdown)."""
        results = [self._resolve_expired(w) for w in self._waiting]
        self._waiting.clear()
        return results

    def clear(self) -> None:
        self.source.clear()
        self._waiting.clear()

    def _match(self, stamp: float, item: Item, frame: str) -> Matched[Item] | Unmatched[Item]:
        placement = self.source.lookup(stamp, frame)
        if isinstance(placement, str):
            return Unmatched(stamp, item, placement)
        return Matched(stamp, item, placement)

    def _resolve_expired(
        self, waiting: _Waiting[Item], queue_full: bool = False
    ) -> Matched[Item] | Unmatched[Item]:
        """A scan whose wait ended: placed if the inputs it has suffice, else rejected
        (QUEUE_FULL if it was pushed out of the queue)."""
        placement = self.source.lookup(waiting.stamp, waiting.frame)
        if isinstance(placement, str):
            return Unmatched(waiting.stamp, waiting.item, Reason.QUEUE_FULL if queue_full else placement)
        return Matched(waiting.stamp, waiting.item, placement)
