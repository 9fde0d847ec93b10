"""``maps.mcap``: the maps ``mrf_replay`` publishes, as a zstd-compressed MCAP file.

By default it holds one ``/map`` + ``/map_raw`` pair, the final maps. With a timeline
period P it also holds the maps as the node would publish them on a publish clock of P
seconds of bag time, by the node's rule (publication.PublishRule: only when the map
changed, stamped with the newest integrated scan); the final pair is always the last.
Each further bag continues the clock one period after the last message of the one before.
``seconds`` is the time spent building and writing messages, so that mapping and writing
can be reported apart.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..ingest.publication import PublishRule

MAP_TOPICS = ("/map", "/map_raw")


class GridWriter(Protocol):
    """Where the maps go: a writer.BagWriter, or the live view (foxglove_view)."""

    def write_grid(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        values: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        *,
        log_time_ns: int,
    ) -> None: ...


class MapValues(Protocol):
    """Both maps as OccupancyGrid values (an OnlineMapper, or a MapPair)."""

    @property
    def filtered_values(self) -> np.ndarray: ...

    @property
    def raw_values(self) -> np.ndarray: ...

    @property
    def resolution(self) -> float: ...

    @property
    def origin(self) -> tuple[float, float]: ...


class MapSource(Protocol):
    """What is being published: the maps so far, their revision and newest scan stamp."""

    @property
    def revision(self) -> object: ...

    @property
    def stamp_ns(self) -> int | None: ...

    def maps(self) -> MapValues: ...


@dataclass(frozen=True)
class MapPair:
    """A MapSource of maps that no longer change: their values (row 0 = lowest y; views of
    the mapper's layers, which they keep alone once the mapper is dropped), revision and
    newest scan stamp (ns, None before the first)."""

    filtered_values: np.ndarray
    raw_values: np.ndarray
    resolution: float
    origin: tuple[float, float]
    revision: object
    stamp_ns: int | None

    @classmethod
    def of(cls, maps: MapValues, revision: object, stamp_ns: int | None) -> MapPair:
        return cls(maps.filtered_values, maps.raw_values, maps.resolution, maps.origin, revision, stamp_ns)

    def maps(self) -> MapPair:
        return self


class MapTimeline:
    """``/map`` and ``/map_raw`` OccupancyGrids into ``writer``, on a publish clock of
    ``period`` seconds of bag time (None: the final pair only)."""

    def __init__(self, writer: GridWriter, period: float | None, frame: str):
        self.writer = writer
        self.period_ns = None if period is None else max(1, round(period * 1e9))
        self.frame = frame
        self._next_tick: int | None = None
        self._shift = 0  # replay clock minus bag time, ns
        self._end = 0
        self.rule = PublishRule()
        self.count = 0
        self.seconds = 0.0

    def start_bag(self, first_ns: int) -> None:
        """Continue the clock with a bag whose first message is at ``first_ns``."""
        step = self.period_ns or 1
        if self._next_tick is None:
            self._next_tick = first_ns + step
        else:
            self._shift = self._end + step - first_ns

    def advance(self, log_ns: int, source: MapSource) -> None:
        """Fire the tick due at or before bag time ``log_ns``, if any."""
        clock = log_ns + self._shift
        self._end = max(self._end, clock)
        if self.period_ns is not None and self._next_tick is not None and clock >= self._next_tick:
            self._publish(self._next_tick, source)
            self._next_tick += ((clock - self._next_tick) // self.period_ns + 1) * self.period_ns

    def finish(self, source: MapSource) -> None:
        """Publish the final maps, after the last message, if they were not yet."""
        self._publish(max(self._next_tick or 0, self._end), source)

    def _publish(self, tick_ns: int, source: MapSource) -> None:
        stamp = self.rule.stamp_ns(source.revision, True, source.stamp_ns)
        if stamp is None:
            return
        started = time.perf_counter()
        self.rule.published(source.revision)
        maps = source.maps()
        for topic, values in zip(MAP_TOPICS, (maps.filtered_values, maps.raw_values), strict=True):
            self.writer.write_grid(
                topic, stamp, self.frame, values, maps.resolution, maps.origin, log_time_ns=tick_ns
            )
            self.count += 1
        self.seconds += time.perf_counter() - started
