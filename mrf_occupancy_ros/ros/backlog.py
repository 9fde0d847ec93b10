"""Whether the node is behind on reading its pose and /tf queues, from the middleware's
receipt times in rclpy's MessageInfo.

rclpy's single-threaded executor takes one message per subscription per wait: while scans
take long to integrate (a large map, the numpy engine while numba loads), poses pile up
in their queue, received but not read. A scan whose wait for a pose ends then is not
missing its pose: it sits in the queue. The node keeps such scans waiting while it is
behind (ScanSynchronizer.inputs_behind). Fast DDS (the default middleware) stamps a
message when it arrives; a middleware that stamps it when it is taken, or not at all,
makes every message look on time, and the node behaves as if this did not exist.
"""

from __future__ import annotations

from collections.abc import Mapping


class InputBacklog:
    """Fed each pose or transform message's MessageInfo as it is taken, and told each poll
    tick; ``behind`` while the last message taken had sat in its queue longer than
    ``behind_after`` seconds and messages keep being taken (a tick with none taken since
    the previous one means the queues are drained)."""

    def __init__(self, behind_after: float):
        self.behind_after = behind_after
        self.lag = 0.0
        """Seconds the last message taken sat in its queue (wall clock)."""
        self.behind = False
        self._taken_since_tick = False

    def taken(self, info: Mapping[str, object], now_ns: int) -> None:
        """A message was taken at ``now_ns`` (system clock, ns); ``info`` is its MessageInfo."""
        received = info.get("received_timestamp")
        queued_ns = now_ns - received if isinstance(received, int) and received > 0 else 0
        self.lag = max(0, queued_ns) * 1e-9
        self.behind = self.lag > self.behind_after
        self._taken_since_tick = True

    def tick(self) -> bool:
        """A poll tick: ``behind`` now (False if nothing was taken since the last tick)."""
        if not self._taken_since_tick:
            self.behind = False
        self._taken_since_tick = False
        return self.behind
