"""Why a map is missing scans, in one line: the top reasons scans were rejected, each with
its count and the likely fix, from the pipeline's counters and the pose inputs' spans.

Shared by mrf_replay (each bag, with the inputs the plan read from the whole bag) and the
node (with what its pose source holds now, ``source_inputs``). Stamps are seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import Reason
from .pipeline import PipelineStats
from .pose_sync import PoseSource, TfPoses, TopicPoses

INTEGRATED_SHARE = 0.9
"""Below this share of the scans received integrated, the diagnosis is given."""
TOP_REASONS = 3
"""Reasons named, most frequent first."""


@dataclass(frozen=True)
class InputSpan:
    """The messages of one pose input (a pose topic, or a moving TF edge named
    'parent -> child'): how many, and their first and last stamp (s; None when none)."""

    name: str
    count: int
    first: float | None
    last: float | None

    @property
    def rate(self) -> float:
        """Messages per second over the span (0 for fewer than two)."""
        if self.first is None or self.last is None or self.last <= self.first:
            return 0.0
        return (self.count - 1) / (self.last - self.first)

    def describe(self) -> str:
        """'/pose_goal: 2 over 35.0 s (0.029 Hz)'."""
        if self.first is None or self.last is None:
            return f"{self.name}: none"
        return f"{self.name}: {self.count} over {self.last - self.first:.1f} s ({self.rate:.3g} Hz)"


def scan_span(stats: PipelineStats) -> InputSpan:
    """The scans received, as an InputSpan."""
    return InputSpan("scans", stats.scans_received, stats.first_scan_stamp, stats.last_scan_stamp)


def source_inputs(source: PoseSource, pose_topic: str = "pose") -> list[InputSpan]:
    """What a live pose source holds now: the pose topic's buffer (named ``pose_topic``)
    and the moving edges of its frame tree."""
    spans = []
    if isinstance(source, TopicPoses):
        stamps = source.buffer.stamps
        spans.append(InputSpan(pose_topic, len(stamps), source.buffer.oldest, source.buffer.newest))
    tree = source.tree if isinstance(source, TopicPoses | TfPoses) else None
    if tree is not None:
        for child, (parent, count, oldest, newest) in sorted(tree.moving_spans().items()):
            spans.append(InputSpan(f"{parent} -> {child}", count, oldest, newest))
    return spans


def diagnose(
    stats: PipelineStats, inputs: Sequence[InputSpan], tolerance: float, alternative: str = ""
) -> str | None:
    """'4/1028 scans integrated: no_pose_within_tolerance 1021 (...), ...', or None when at
    least INTEGRATED_SHARE of the scans received were integrated (or none came).
    ``tolerance`` is pose_tolerance (s); ``alternative`` a pose source that would place
    more scans, said last ('--fixed-frame odom places 1028')."""
    received = stats.scans_received
    if received == 0 or stats.scans_integrated >= INTEGRATED_SHARE * received:
        return None
    scans = scan_span(stats)
    reasons = [(r, n) for r, n in stats.scans_rejected.most_common() if r != Reason.PAUSED][:TOP_REASONS]
    parts = [f"{reason} {count}{_hint(reason, scans, inputs, tolerance)}" for reason, count in reasons]
    text = f"{stats.scans_integrated}/{received} scans integrated: " + (
        ", ".join(parts) or "none rejected yet"
    )
    return text + (f"; {alternative}" if alternative else "")


def _hint(reason: str, scans: InputSpan, inputs: Sequence[InputSpan], tolerance: float) -> str:
    """' (why, and the fix)' for one reason, '' when there is nothing to add."""
    if not inputs:
        return ""
    if reason in (Reason.NO_POSE, Reason.NO_TRANSFORM):
        sparse = min(inputs, key=lambda span: span.rate)
        what = "poses" if reason == Reason.NO_POSE else f"samples of {sparse.name}"
        return (
            f" ({sparse.describe()} against {scans.describe()}: no {what} within pose_tolerance "
            f"{tolerance:g} s; a denser pose source, or a larger pose_tolerance)"
        )
    if reason in (Reason.TOO_OLD, Reason.TF_TOO_OLD, Reason.NOT_CONNECTED):
        known = [span for span in inputs if span.first is not None]
        if not known or scans.first is None:
            return ""
        late = max(known, key=lambda span: span.first or 0.0)
        delay = (late.first or 0.0) - scans.first
        if delay <= tolerance:
            return ""
        return f" ({late.name} starts {delay:.1f} s after the first scan)"
    return ""
