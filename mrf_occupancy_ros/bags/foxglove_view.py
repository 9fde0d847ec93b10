"""``mrf_replay --foxglove [PORT]``: the replay's Foxglove live view (view.server) while
the bags play. It serves each scan topic's scans as read (the bag's CDR, re-serialised by
rosbags), on ``/tf`` the laser's pose in the fixed frame at each integrated scan's stamp,
and ``/map`` and ``/map_raw`` (latched) as the node would publish them: every
``publish_period`` seconds of bag time when they changed, by the node's rule (a
timeline.MapTimeline of its own), the final pair last. The playback is paced to the bags'
timing divided by ``rate``, so that the map can be watched as it grows; what is mapped and
written is the same as without the view. Log times are bag time (ns); ``seconds`` is the
time spent serving and waiting, which the replay does not count as mapping time.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from ..errors import ReplayError, ViewError
from ..ingest.pipeline import StampedScan
from ..ingest.pose_sync import Placement
from ..view.server import LASER_SCAN, LiveView, closed_on_error
from .plan import BagPlan
from .timeline import MAP_TOPICS, MapSource, MapTimeline
from .typestore import OCCUPANCY_GRID, TYPESTORE, occupancy_grid


class ReplayView:
    """The view of ``plans`` mapped in ``frame``, maps every ``period`` s of bag time,
    played ``rate`` times as fast as recorded."""

    def __init__(self, view: LiveView, plans: list[BagPlan], frame: str, period: float, rate: float):
        self.view = view
        with closed_on_error(view):
            for topic in dict.fromkeys(topic for plan in plans for topic in plan.scan_topics):
                view.add_channel(topic, LASER_SCAN)
            for topic in MAP_TOPICS:
                view.add_channel(topic, OCCUPANCY_GRID, latched=True)
        self.frame = frame
        self.rate = rate
        self._maps = MapTimeline(self, period, frame)
        self._anchor = (time.monotonic(), 0)  # (monotonic s, bag ns) the pace is counted from
        self._log_ns = 0  # bag time of the message being mapped
        self.seconds = 0.0

    def start_bag(self, first_ns: int) -> None:
        """A bag whose first message is at ``first_ns`` starts playing now."""
        self._anchor = (time.monotonic(), first_ns)
        self._maps.start_bag(first_ns)

    def advance(self, log_ns: int, source: MapSource) -> None:
        """Wait until the message logged at ``log_ns`` is due, then publish the maps if a
        publish period has passed."""
        with self._counted():
            started, first_ns = self._anchor
            delay = started + (log_ns - first_ns) * 1e-9 / self.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._log_ns = log_ns
            self._maps.advance(log_ns, source)

    def scan(self, topic: str, message: Any) -> None:
        """A scan message (rosbags) as read, if a client listens."""
        if self.view.wanted(topic):
            with self._counted():
                self.view.log(topic, bytes(TYPESTORE.serialize_cdr(message, LASER_SCAN)), self._log_ns)

    def laser_pose(self, item: StampedScan, placement: Placement) -> None:
        """Where an integrated scan was taken (ScanPipeline.on_integrated)."""
        pose, mirrored = placement.pose, placement.mirrored
        with self._counted():
            self.view.log_laser_pose(item.stamp_ns, self.frame, item.frame, pose, mirrored, self._log_ns)

    def finish(self, source: MapSource) -> None:
        """The final maps, after the last message."""
        with self._counted():
            self._maps.finish(source)

    def write_grid(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        values: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        log_time_ns: int,
    ) -> None:
        """Send one map (the timeline's writer)."""
        message = occupancy_grid(stamp_ns, frame_id, values, resolution, origin)
        self.view.log(topic, bytes(TYPESTORE.serialize_cdr(message, OCCUPANCY_GRID)), log_time_ns)

    def close(self) -> None:
        self.view.close()

    @contextmanager
    def _counted(self) -> Iterator[None]:
        """Time spent in the block goes to ``seconds``."""
        entered = time.perf_counter()
        try:
            yield
        finally:
            self.seconds += time.perf_counter() - entered


def open_view(port: int, plans: list[BagPlan], period: float, rate: float) -> ReplayView:
    """The view on ``port``; raises ReplayError (one line) if it cannot be served."""
    try:
        return ReplayView(LiveView(port, "mrf_replay"), plans, plans[0].fixed_frame, period, rate)
    except ViewError as error:
        raise ReplayError(f"--foxglove: {error}") from None
