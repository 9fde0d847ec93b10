"""Reporting what went wrong: a throttled log line per rejection reason, and the level and
message of the node's diagnostics status (what went wrong since the previous report).

OK while nothing new went wrong; ERROR for new internal errors (a bug, counted wherever it
happened) or a state file that could not be saved; WARN for newly rejected input. Scans
dropped while paused are not rejections, and internal errors are not counted twice.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.impl.rcutils_logger import RcutilsLogger

from ..errors import Reason
from ..ingest.pipeline import PipelineStats

WARN_THROTTLE = 2.0
"""Seconds between repeated log lines of one rejection reason (or one internal error's place)."""
SILENT_REASONS = frozenset({Reason.PAUSED, Reason.INTERNAL_ERROR})
"""Rejections that get no warning of their own (pausing was asked for; internal errors
are logged with their traceback)."""


class RejectionLog:
    """Child loggers per (kind, reason), e.g. ``mrf_mapper.scan.wrong_frame``, so that each
    reason is throttled on its own."""

    def __init__(self, logger: RcutilsLogger):
        self.logger = logger
        self._children: dict[tuple[str, str], RcutilsLogger] = {}

    @staticmethod
    def snapshot(stats: PipelineStats) -> list[tuple[str, Counter[str]]]:
        """The rejection counters by kind, as they are now."""
        counters = (
            ("scan", stats.scans_rejected),
            ("pose", stats.poses_rejected),
            ("transform", stats.transforms_rejected),
        )
        return [(kind, counter.copy()) for kind, counter in counters]

    def warn_new_rejections(self, stats: PipelineStats, before: list[tuple[str, Counter[str]]]) -> None:
        """A warning for each reason whose count grew since ``before`` (snapshot)."""
        for (kind, now), (_, then) in zip(self.snapshot(stats), before, strict=True):
            for reason in now - then:
                if reason not in SILENT_REASONS:
                    self._child(kind, reason).warning(
                        f"{kind} rejected: {reason} ({now[reason]} so far)",
                        throttle_duration_sec=WARN_THROTTLE,
                    )

    def internal_error(self, where: str, formatted_traceback: str) -> None:
        """An unexpected exception in ``where`` (a callback, or ``integration`` of a scan)."""
        what = "integrating a scan" if where == "integration" else f"in {where}"
        self._child("internal", where).error(
            f"internal error {what}:\n{formatted_traceback}", throttle_duration_sec=WARN_THROTTLE
        )

    def _child(self, kind: str, reason: str) -> RcutilsLogger:
        key = (kind, reason)
        if key not in self._children:
            self._children[key] = self.logger.get_child(kind).get_child(reason)
        return self._children[key]


class Health:
    """Turns the counters since start into the status of one report."""

    def __init__(self) -> None:
        self._reported = (0, 0, 0)  # rejections, internal errors, failed saves at the last report

    def status(
        self, stats: PipelineStats, internal_errors: Mapping[str, int], failed_saves: int, paused: bool
    ) -> tuple[bytes, str]:
        """(DiagnosticStatus level, message) of this report."""
        counters = (stats.scans_rejected, stats.poses_rejected, stats.transforms_rejected)
        internal = sum(internal_errors.values()) + sum(counter[Reason.INTERNAL_ERROR] for counter in counters)
        rejected = sum(sum(counter.values()) for counter in counters)
        rejections = rejected - stats.scans_rejected[Reason.PAUSED] - internal
        new_rejections, new_internal, new_failures = (
            now - before
            for now, before in zip((rejections, internal, failed_saves), self._reported, strict=True)
        )
        self._reported = (rejections, internal, failed_saves)
        message = "paused" if paused else "mapping"
        if new_internal:
            return DiagnosticStatus.ERROR, f"{message}; {new_internal} internal errors"
        if new_failures:
            return DiagnosticStatus.ERROR, f"{message}; the state file could not be saved"
        if new_rejections:
            return DiagnosticStatus.WARN, f"{message}; {new_rejections} inputs rejected"
        return DiagnosticStatus.OK, message
