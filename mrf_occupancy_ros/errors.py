"""Every named exception of the package, and the reason codes of refused input.

Reason codes are stable: they name the diagnostics counters (``scans_rejected.<reason>``,
``poses_rejected.<reason>``, ``transforms_rejected.<reason>``) and the throttled loggers
(``mrf_mapper.scan.<reason>``). Refused input never changes the map.

Exceptions whose message is one line (for a CLI's stderr) say so. This module imports
nothing of the package, so every layer can use it.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "BagError",
    "CarmenError",
    "ClusterError",
    "LiveError",
    "MapCapacityError",
    "MapFileError",
    "ParamsError",
    "PoseRejected",
    "Reason",
    "Rejected",
    "ReplayError",
    "ScanRejected",
    "StartupError",
    "StateError",
]


class Reason(StrEnum):
    """Why a scan, pose or transform was not used (its value names the counter)."""

    # A scan's geometry or a pose the core refuses (core.scan, core.mapper).
    EMPTY_SCAN = "empty_scan"
    BAD_INCREMENT = "bad_angle_increment"
    BAD_ANGLES = "bad_angles"
    RANGE_COUNT_MISMATCH = "range_count_mismatch"
    BAD_RANGE_LIMITS = "bad_range_limits"
    BAD_POSE = "bad_pose"
    MAP_TOO_LARGE = "map_too_large"
    # A message that cannot be read as what it claims to be (ingest.messages).
    ZERO_STAMP = "zero_stamp"
    WRONG_FRAME = "wrong_frame"
    BAD_TRANSFORM = "bad_transform"
    # Pairing scans with poses (ingest.pose_sync).
    NO_POSE = "no_pose_within_tolerance"
    TOO_OLD = "scan_older_than_pose_buffer"
    QUEUE_FULL = "scan_queue_full"
    # Placing scans by TF (ingest.frame_tree).
    NOT_CONNECTED = "tf_not_connected"
    """No chain of transforms links the fixed frame to the scan's frame."""
    NO_TRANSFORM = "no_transform_at_stamp"
    """An edge of the chain has no sample near the scan's stamp."""
    TF_TOO_OLD = "scan_older_than_tf_buffer"
    """The scan's stamp is before an edge's oldest sample kept."""
    NOT_LEVEL = "laser_not_level"
    """The laser's scan plane is tilted more than frame_tree.MAX_TILT from the map plane."""
    # The scan pipeline (ingest.pipeline).
    PAUSED = "paused"
    """Scans dropped while the pipeline is paused."""
    INTERNAL_ERROR = "internal_error"
    """Integration raised an unexpected exception (a bug; the other scans go on)."""
    FUTURE_POSE = "pose_from_the_future"
    """A pose stamped more than the pose buffer's span after ``now``: taking it would push
    every real pose out of the buffer and stop mapping until the clock caught up."""
    FUTURE_TRANSFORM = "transform_from_the_future"
    """The same for a transform of /tf (its edge's samples would all be dropped)."""
    TF_LOOP = "tf_loop"
    """A transform that would make a frame its own ancestor."""
    NOT_TOPIC_POSES = "not_the_pose_source"
    """A pose message given to a pipeline whose scans are placed by TF."""


class Rejected(ValueError):
    """An input message or value the mapper will not use; ``reason`` names the counter."""

    def __init__(self, reason: Reason, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ScanRejected(Rejected):
    """A scan the core will not integrate (bad geometry, or a map grown too large)."""


class PoseRejected(Rejected):
    """A pose or transform that cannot place a scan."""


class MapCapacityError(Exception):
    """Holding the requested cells would make the map larger than ``max_cells``."""


class ParamsError(ValueError):
    """A params file or value that cannot be used (message: one line)."""


class StateError(Exception):
    """A state file that cannot be read, used or written (message: one line)."""


class MapFileError(ValueError):
    """A map YAML or image that cannot be read (message: one line)."""


class BagError(Exception):
    """A bag that cannot be opened, read or written (message: one line)."""


class ReplayError(Exception):
    """A bag or option replay cannot use (message: one line)."""


class ClusterError(ReplayError):
    """The Dask cluster cannot be reached or started, or a worker failed (message: one line)."""


class CarmenError(ValueError):
    """The input is not a CARMEN log (message: one line)."""


class StartupError(Exception):
    """Parameters the node cannot start with (message: one line)."""


class LiveError(RuntimeError):
    """The benchmark's live measurement could not run (the node did not start or match)."""


class ViewError(Exception):
    """The Foxglove live view cannot be served: the SDK is missing or the port is taken
    (message: one line)."""
