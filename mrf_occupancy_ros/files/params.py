"""The mapper's parameters: one table shared by the node (declared with descriptors) and
the replay tool (read from the same ROS 2 params file), and their translation into core
configuration objects. Units: metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import yaml

from ..core.config import MAX_CHANGE_SCANS, FilterConfig, MapperConfig, OutputConfig
from ..core.mapper import OnlineMapper
from ..core.modes import FilterMode, Mode, OutputMode
from ..core.scan import Pose2D
from ..core.sensor_model import SensorModel
from ..errors import ParamsError
from ..ingest.messages import POSE_TYPES
from ..ingest.pipeline import ScanPipeline, StampedScan
from ..ingest.pose_sync import PoseSource, ScanSynchronizer, TopicPoses

NODE_NAME = "mrf_mapper"


class PoseSourceMode(Mode):
    """pose_source: the pose topic (of pose_type) with laser_x/y/yaw, or the /tf and /tf_static tree."""

    TOPIC = "topic"
    TF = "tf"


class OnBadState(Mode):
    """on_bad_state: exit 2 at start, or keep the unusable state file aside and start an empty map."""

    REFUSE = "refuse"
    START_FRESH = "start_fresh"


Value = bool | int | float | str


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default (which fixes its type), description and allowed values."""

    name: str
    default: Value
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    odd: bool = False
    frame_id: bool = False  # a frame id: '' refused, also once blanks and a leading '/' are removed
    path: bool = False  # a path: no '..' components; set at run time (``live``), relative only

    def check(self, value: Any, live: bool = False) -> str | None:
        """An error message if ``value`` is not allowed (``live``: set through the
        parameter service), else None."""
        kind = type(self.default)
        if kind is float and type(value) is int:  # rclpy refuses an INTEGER for a DOUBLE too
            return f"{self.name} must be a float (write {value}.0), got {value!r}"
        if type(value) is not kind:
            return f"{self.name} must be a {kind.__name__}, got {value!r}"
        if kind in (int, float):
            if not math.isfinite(value):
                return f"{self.name} must be finite, got {value}"
            if self.low is not None and value < self.low:
                return f"{self.name} must be >= {self.low}, got {value}"
            if self.high is not None and value > self.high:
                return f"{self.name} must be <= {self.high}, got {value}"
        if self.odd and value % 2 == 0:
            return f"{self.name} must be odd, got {value}"
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}"
        if self.frame_id and not value.strip().lstrip("/"):  # messages.check_frame ignores a leading '/'
            return f"{self.name} must be a non-empty frame id, got {value!r}"
        if self.path and ".." in PurePath(value).parts:
            return f"{self.name} must not contain '..' components, got {value!r}"
        if self.path and live and PurePath(value).is_absolute():
            return f"{self.name} set at run time must be a relative path, got {value!r}"
        return None


PARAMETERS: tuple[ParamSpec, ...] = (
    # Frames and inputs.
    ParamSpec(
        "map_frame", "map", "Frame of the maps and of the incoming poses.", read_only=True, frame_id=True
    ),
    ParamSpec(
        "pose_source",
        "topic",
        "Scans placed by: topic (pose, laser_x/y/yaw) or tf.",
        True,
        choices=PoseSourceMode.values(),
    ),
    ParamSpec("pose_type", POSE_TYPES[0], "Message type on the pose topic.", True, choices=POSE_TYPES),
    ParamSpec("laser_x", 0.0, "Laser position on the robot base, forward (m)."),
    ParamSpec("laser_y", 0.0, "Laser position on the robot base, left (m)."),
    ParamSpec("laser_yaw", 0.0, "Laser heading on the robot base (rad).", low=-2 * math.pi, high=2 * math.pi),
    # Time synchronisation.
    ParamSpec("pose_tolerance", 0.1, "Largest scan-to-pose stamp gap accepted (s).", low=0.0, high=10.0),
    ParamSpec(
        "max_scan_wait",
        0.5,
        "How long a scan waits for a newer pose (s; longer while poses sit unread).",
        low=0.0,
        high=10.0,
    ),
    ParamSpec("max_waiting_scans", 100, "Scans that may wait for poses at once.", True, 1, 100000),
    ParamSpec("pose_buffer_span", 30.0, "Seconds of poses kept for matching.", True, 0.1, 3600.0),
    # Map and sensor model.
    ParamSpec("resolution", 0.05, "Cell size (m).", True, 0.001, 100.0),
    ParamSpec("max_cells", 100_000_000, "Hard cap on cells of the map.", True, 1, 2_000_000_000),
    ParamSpec("p_hit", 0.9, "Occupancy probability of a beam's end cell.", True, 0.501, 0.999),
    ParamSpec("p_miss", 0.1, "Occupancy probability of a cell a beam passes.", True, 0.001, 0.499),
    ParamSpec("clear_on_no_return", False, "Beams with no return clear free space.", True),
    ParamSpec("no_return_range", 0.0, "Clearing distance of no-return beams (m), 0 = range_max.", True, 0.0),
    ParamSpec("max_range", 0.0, "Beams are cut (no end point) beyond this (m), 0 = no cut.", True, 0.0),
    ParamSpec("clamp", False, "Clamp raw log-odds to [clamp_min, clamp_max].", True),
    ParamSpec("clamp_min", -2.0, "Lower log-odds clamp (OctoMap: -2).", True, -100.0, -1e-6),
    ParamSpec("clamp_max", 3.5, "Upper log-odds clamp (OctoMap: 3.5).", True, 1e-6, 100.0),
    ParamSpec(
        "change_scans",
        0,
        "A cell whose last N observations all contradicted the map forgets its past (0 = never).",
        low=0,
        high=MAX_CHANGE_SCANS,
    ),
    # MRF filter (live changes recompute the filtered map from the raw one).
    ParamSpec("kernel_mode", "paper", "MRF kernel: paper (n_v window) or exact.", choices=("paper", "exact")),
    ParamSpec("kernel_size", 3, "n_v of the paper kernel (odd).", low=3, high=31, odd=True),
    ParamSpec("sigma2", 0.25, "sigma^2 of the MRF likelihood (larger = smoother).", low=1e-4, high=100.0),
    ParamSpec("exact_eps", 1e-3, "Mass the exact kernel may drop at its window edge.", low=1e-8, high=0.5),
    ParamSpec(
        "filter_mode",
        "linear",
        "map: linear (paper), gated (keeps walls) or edge.",
        choices=FilterMode.values(),
    ),
    # Output.
    ParamSpec(
        "output_mode", "trinary", "OccupancyGrid values: trinary or scale.", choices=OutputMode.values()
    ),
    ParamSpec("occupied_thresh", 0.65, "Probability above which a cell is occupied.", low=0.001, high=0.999),
    ParamSpec("free_thresh", 0.25, "Probability below which a cell is free.", low=0.001, high=0.999),
    ParamSpec("publish_period", 1.0, "Seconds between map publications.", low=0.01, high=3600.0),
    ParamSpec("diagnostics_period", 1.0, "Seconds between diagnostics.", True, 0.1, 3600.0),
    # Files.
    ParamSpec(
        "map_save_dir",
        "mrf_maps",
        "Folder ~/save_map writes into (nothing is written outside it).",
        path=True,
    ),
    ParamSpec("save_on_shutdown", False, "Save both maps on SIGINT / SIGTERM."),
    ParamSpec(
        "state_path",
        "",
        "Mapper state file, loaded at start and saved atomically; '' = off.",
        True,
        path=True,
    ),
    ParamSpec(
        "autosave_period", 0.0, "Seconds between saves of a changed state (0 = off).", True, 0.0, 86400.0
    ),
    ParamSpec(
        "on_bad_state",
        "refuse",
        "Unusable state file: refuse, or start_fresh.",
        True,
        choices=OnBadState.values(),
    ),
    # Live view.
    ParamSpec(
        "foxglove_port", 0, "WebSocket port of the Foxglove live view (README), 0 = off.", True, 0, 65535
    ),
)

SPECS = {spec.name: spec for spec in PARAMETERS}
FILTER_PARAMETERS = frozenset({"kernel_mode", "kernel_size", "sigma2", "exact_eps", "filter_mode"})
OUTPUT_PARAMETERS = frozenset({"output_mode", "occupied_thresh", "free_thresh"})


def refused_change(current: dict[str, Value], changes: dict[str, Value]) -> str | None:
    """Why the node refuses to set ``changes`` at run time (a read-only parameter set to
    another value, or a value not allowed), or None."""
    for name, value in changes.items():
        if SPECS[name].read_only and value != current[name]:
            return f"{name} is read-only: set it at start"
        error = SPECS[name].check(value, live=True)
        if error:
            return error
    return None


def defaults() -> dict[str, Value]:
    return {spec.name: spec.default for spec in PARAMETERS}


def load_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Value]:
    """Defaults overridden by a ROS 2 params file (``<node>:`` or ``/**:`` sections)."""
    try:
        document = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ParamsError(f"cannot read params file {path}: {error}") from None
    if not isinstance(document, dict):
        raise ParamsError(f"{path} is not a ROS 2 params file")
    values = defaults()
    for key in ("/**", node_name, f"/{node_name}"):
        section = document.get(key)
        if isinstance(section, dict):
            parameters = section.get("ros__parameters") or {}
            if not isinstance(parameters, dict):
                raise ParamsError(f"{path}: {key}: ros__parameters must be a mapping of names to values")
            values.update(_checked(parameters, path))
    return values


def _checked(section: dict[str, Any], path: str | Path) -> dict[str, Value]:
    checked: dict[str, Value] = {}
    for name, value in section.items():
        spec = SPECS.get(name)
        if spec is None:
            continue  # parameters of other tools (e.g. use_sim_time) are not ours
        error = spec.check(value)
        if error:
            raise ParamsError(f"{path}: {error}")
        checked[name] = value
    return checked


def filter_config(values: dict[str, Value]) -> FilterConfig:
    return FilterConfig(
        kernel_mode=str(values["kernel_mode"]),
        size=int(values["kernel_size"]),
        sigma2=float(values["sigma2"]),
        exact_eps=float(values["exact_eps"]),
        filter_mode=str(values["filter_mode"]),
    )


def output_config(values: dict[str, Value]) -> OutputConfig:
    return OutputConfig(
        output_mode=str(values["output_mode"]),
        occupied_thresh=float(values["occupied_thresh"]),
        free_thresh=float(values["free_thresh"]),
    )


def mapper_config(values: dict[str, Value]) -> MapperConfig:
    """The core configuration for a complete parameter set; raises ValueError if unusable."""
    no_return = float(values["no_return_range"])
    max_range = float(values["max_range"])
    sensor = SensorModel(
        p_hit=float(values["p_hit"]),
        p_miss=float(values["p_miss"]),
        clear_on_no_return=bool(values["clear_on_no_return"]),
        no_return_range=no_return if no_return > 0.0 else math.inf,
        max_range=max_range if max_range > 0.0 else math.inf,
    )
    return MapperConfig(
        resolution=float(values["resolution"]),
        sensor=sensor,
        filter=filter_config(values),
        output=output_config(values),
        clamp=bool(values["clamp"]),
        clamp_min=float(values["clamp_min"]),
        clamp_max=float(values["clamp_max"]),
        change_scans=int(values["change_scans"]),
        max_cells=int(values["max_cells"]),
    )


def laser_offset(values: dict[str, Value]) -> Pose2D:
    """The laser's pose on the robot base."""
    return Pose2D(float(values["laser_x"]), float(values["laser_y"]), float(values["laser_yaw"]))


def topic_poses(values: dict[str, Value], **options: Any) -> TopicPoses:
    """The pose-topic source the parameters give (``options`` go to TopicPoses)."""
    return TopicPoses(
        tolerance=float(values["pose_tolerance"]),
        span=float(values["pose_buffer_span"]),
        mount=laser_offset(values),
        **options,
    )


def pipeline_from_params(
    mapper: OnlineMapper,
    values: dict[str, Value],
    source: PoseSource | None = None,
    map_frame: str | None = None,
) -> ScanPipeline:
    """A ScanPipeline with the synchroniser and frame the parameters give; ``source``
    (default: the pose topic's) and ``map_frame`` (default: the parameter) override them."""
    synchronizer: ScanSynchronizer[StampedScan] = ScanSynchronizer(
        source if source is not None else topic_poses(values),
        max_scan_wait=float(values["max_scan_wait"]),
        max_waiting=int(values["max_waiting_scans"]),
    )
    frame = map_frame if map_frame is not None else str(values["map_frame"])
    return ScanPipeline(mapper, synchronizer, frame)
