"""When the maps are published, and with which stamp: the node's rule, which mrf_replay's
timeline follows, so that a replay's maps.mcap holds what the node would have published.

The maps are published when a cell may have changed since the last time (the mapper's
revision moved) and there is a map to publish. They are stamped with the newest integrated
scan's stamp; after a change made without a scan (a parameter change, a reset) and before
the next scan, with the time of that change; with no scan ever, with ``now``.
"""

from __future__ import annotations


class PublishRule:
    """Remembers what was published last and the last change made without a scan."""

    def __init__(self) -> None:
        self._published: object = None
        self._changed: tuple[int, int] | None = None  # (time ns, scans integrated then)

    def mark_change(self, now_ns: int, scans_integrated: int) -> None:
        """The maps changed without a scan at ``now_ns``."""
        self._changed = (now_ns, scans_integrated)

    def stamp_ns(
        self,
        revision: object,
        has_cells: bool,
        newest_scan_ns: int | None,
        scans_integrated: int = 0,
        now_ns: int | None = None,
    ) -> int | None:
        """The stamp (ns) to publish maps of ``revision`` with, or None if they are not due:
        unchanged since the last publication, empty, or with nothing to stamp them by."""
        if revision == self._published or not has_cells:
            return None
        changed = self._changed
        if changed is not None and (newest_scan_ns is None or scans_integrated == changed[1]):
            return changed[0]
        return newest_scan_ns if newest_scan_ns is not None else now_ns

    def published(self, revision: object) -> None:
        """Maps of ``revision`` were published."""
        self._published = revision
