"""A bounded, time-ordered series of stamped values: the buffer behind the pose topic's
poses (pose_sync) and each moving edge of the frame tree (frame_tree).

Values are kept sorted by stamp (float seconds; out of order is fine, an equal stamp
replaces), at most ``capacity`` of them spanning ``span`` seconds. A value older than the
newest by more than ``span`` means the clock jumped back (a simulator or a looping bag
restarted): the series starts again from it, rather than refusing every value from then
on as too old.
"""

from __future__ import annotations

import bisect
from typing import Generic, TypeVar

Value = TypeVar("Value")


class TimeSeries(Generic[Value]):
    """Stamped values sorted by stamp (see the module docstring)."""

    def __init__(self, span: float = 30.0, capacity: int = 10000):
        self.span = span
        self.capacity = capacity
        self.stamps: list[float] = []
        self.values: list[Value] = []

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def oldest(self) -> float | None:
        return self.stamps[0] if self.stamps else None

    @property
    def newest(self) -> float | None:
        return self.stamps[-1] if self.stamps else None

    @property
    def duration(self) -> float:
        """Seconds between the oldest and the newest value (0 when fewer than two)."""
        return self.stamps[-1] - self.stamps[0] if self.stamps else 0.0

    def add(self, stamp: float, value: Value) -> None:
        """Insert a value, dropping what falls out of the span or the capacity."""
        if self.stamps and stamp < self.stamps[-1] - self.span:
            self.clear()
        index = bisect.bisect_left(self.stamps, stamp)
        if index < len(self.stamps) and self.stamps[index] == stamp:
            self.values[index] = value
        else:
            self.stamps.insert(index, stamp)
            self.values.insert(index, value)
        drop = bisect.bisect_left(self.stamps, self.stamps[-1] - self.span)
        drop = max(drop, len(self.stamps) - self.capacity)
        if drop > 0:
            del self.stamps[:drop]
            del self.values[:drop]

    def clear(self) -> None:
        self.stamps.clear()
        self.values.clear()

    def index(self, stamp: float) -> int:
        """Where ``stamp`` would be inserted (bisect left)."""
        return bisect.bisect_left(self.stamps, stamp)
