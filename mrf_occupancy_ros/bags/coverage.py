"""How many of a bag's scans a pose source can place, from timestamps only (before
mapping): the replay's lookups mirrored on arrays of stamps (integer nanoseconds).

A pose topic places a scan that has a pose within ``tolerance`` (pose_sync.TopicPoses: the
pose interpolated between the two around it, else the nearest). A moving TF edge places it
when a sample has its stamp, two samples at most ``span`` apart bracket it, or the nearest
sample is within ``tolerance`` (frame_tree's edge lookup). A source places a scan when each
of its inputs does. A zero stamp places nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ingest.diagnosis import InputSpan
from .typestore import NS


@dataclass(frozen=True)
class ScanTimes:
    """The stamps (ns) of the scans to place, and the replay's ``pose_tolerance`` and
    ``pose_buffer_span`` (ns)."""

    stamps_ns: np.ndarray
    tolerance_ns: int
    span_ns: int

    @classmethod
    def of(cls, stamps_ns: np.ndarray, tolerance: float, span: float) -> ScanTimes:
        return cls(np.sort(stamps_ns[stamps_ns > 0]), round(tolerance * NS), round(span * NS))

    def everywhere(self) -> np.ndarray:
        """Every scan placed (a source with no moving input)."""
        return np.ones(self.stamps_ns.size, dtype=bool)

    def _around(self, stamps_ns: np.ndarray) -> tuple[np.ndarray, ...]:
        """For each scan: whether an input stamp equals its own, whether there is one
        before (after) it, and that stamp (ns)."""
        stamps = np.unique(stamps_ns[stamps_ns > 0])
        scans = self.stamps_ns
        if stamps.size == 0:
            none = np.zeros(scans.size, dtype=bool)
            return none, none, scans, none, scans
        index = np.searchsorted(stamps, scans)
        has_after, has_before = index < stamps.size, index > 0
        after = stamps[np.minimum(index, stamps.size - 1)]
        before = stamps[np.maximum(index - 1, 0)]
        return has_after & (after == scans), has_before, before, has_after, after

    def by_poses(self, stamps_ns: np.ndarray) -> np.ndarray:
        """Which scans a pose topic with these stamps places."""
        _, has_before, before, has_after, after = self._around(stamps_ns)
        return self._near(has_before, before, has_after, after)

    def _near(
        self, has_before: np.ndarray, before: np.ndarray, has_after: np.ndarray, after: np.ndarray
    ) -> np.ndarray:
        """Which scans have an input stamp within the tolerance."""
        scans, tolerance = self.stamps_ns, self.tolerance_ns
        return (has_before & (scans - before <= tolerance)) | (has_after & (after - scans <= tolerance))

    def by_edge(self, stamps_ns: np.ndarray) -> np.ndarray:
        """Which scans a moving TF edge with these sample stamps places."""
        exact, has_before, before, has_after, after = self._around(stamps_ns)
        bracketed = has_before & has_after & (after - before <= self.span_ns)
        return exact | bracketed | self._near(has_before, before, has_after, after)


def input_span(name: str, stamps_ns: np.ndarray) -> InputSpan:
    """The count and the first and last nonzero stamp (s) of an input's messages."""
    stamps = stamps_ns[stamps_ns > 0]
    if stamps.size == 0:
        return InputSpan(name, 0, None, None)
    return InputSpan(name, int(stamps.size), float(stamps.min()) / NS, float(stamps.max()) / NS)
