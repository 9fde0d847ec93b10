"""The ``mrf_mapper`` ROS 2 node: LaserScan + poses in, raw and MRF-filtered OccupancyGrid out.

A thin edge over the core: every message goes through pipeline.ScanPipeline (stamp and
geometry checks, time sync with the pose source, OnlineMapper.insert_scan), which counts
each rejected input by reason; the node adds topics, timers, services, parameters and a
throttled warning per rejection reason. With ``pose_source: topic`` poses are the robot
base in ``map_frame`` and the laser's mounting on the base is laser_x / laser_y /
laser_yaw; with ``pose_source: tf`` each scan is placed by the chain of transforms from
``map_frame`` to its frame, from ``/tf`` and ``/tf_static`` (our frame tree, no tf2).

Subscribes ``scan`` (sensor-data QoS: best effort, so any publisher matches; depth 50) and
``pose`` (type per ``pose_type``; best effort too, depth 100), or ``/tf`` and ``/tf_static``
(tf2_ros's listener QoS: reliable, depth 100; /tf_static transient_local). Publishes
``map`` (filtered), ``map_raw`` and ``map_metadata`` (reliable, transient_local, depth 1)
every ``publish_period`` seconds when the map changed, and ``/diagnostics``. Services
``~/save_map``, ``~/reset``, ``~/pause``. With ``state_path`` set, the map continues from
the state file at start and is saved to it on ``~/save_map``, every ``autosave_period``
seconds and at shutdown (node_state).
"""

from __future__ import annotations

import re
import signal
import sys
import threading
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import MapMetaData, OccupancyGrid, Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.logging import LoggingSeverity, get_logger_level, set_logger_level
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from tf2_msgs.msg import TFMessage

from ..core import engine
from ..core.grid import MapCapacityError
from ..core.mapper import OnlineMapper
from ..files import params
from ..files.map_io import write_map_pair
from ..files.params import FILTER_PARAMETERS, NODE_NAME, OUTPUT_PARAMETERS, PARAMETERS, SPECS, Value
from ..files.state import StateError
from ..ingest.frame_tree import FrameTree
from ..ingest.pipeline import PAUSED, pipeline_from_params
from ..ingest.pose_sync import PoseSource, TfPoses
from .node_state import StateFile, path_error
from .ros_messages import (
    diagnostic_array,
    map_metadata,
    occupancy_grid,
    parameter_descriptor,
    pipeline_values,
    time_msg,
)

POSE_MESSAGES = {
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
    "nav_msgs/msg/Odometry": Odometry,
}
MAP_QOS = QoSProfile(
    depth=1, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
)
SCAN_QOS = QoSProfile(
    depth=50, reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.VOLATILE
)
"""Sensor-data QoS (best effort: any publisher matches) with a deeper queue than its 5, so
a slow integration (the map growing) drops no scans of a 40 Hz laser."""
POSE_QOS = QoSProfile(
    depth=100, reliability=QoSReliabilityPolicy.BEST_EFFORT, durability=QoSDurabilityPolicy.VOLATILE
)
"""Best effort, like the scans, so reliable and best-effort pose publishers both match."""
TF_QOS = QoSProfile(
    depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE
)
TF_STATIC_QOS = QoSProfile(
    depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
)
"""tf2_ros's DynamicListenerQoS and StaticListenerQoS: a late joiner gets every mount."""
TF_TOPICS = ("/tf", "/tf_static")
"""Absolute, as tf2_ros subscribes them (a namespaced robot remaps them)."""
POLL_PERIOD = 0.05
"""Seconds between checks for scans whose wait for a pose has ended."""
STOP_CHECK_PERIOD = 0.1
"""Seconds between checks for a stop request (SIGINT / SIGTERM) while spinning."""
WARN_THROTTLE = 2.0
"""Seconds between repeated warnings of one rejection reason."""
INTERNAL_ERROR = "internal_error"
RAW_MAP_STEM, FILTERED_MAP_STEM = "map_raw", "map"
"""~/save_map writes <stem>.pgm + <stem>.yaml of both maps into map_save_dir."""
RCL_LOGGER = "rcl"
RCL_SOURCE_LOCATION = re.compile(r",? at \S+:\d+")
"""The ``, at /path/file.c:123`` parts of an rcl error message."""
Result = TypeVar("Result")
ServiceResponse = TypeVar("ServiceResponse", Trigger.Response, SetBool.Response)


class StartupError(Exception):
    """Parameters the node cannot start with."""


def our_values(parameters: list[Parameter]) -> dict[str, Value]:
    """Name -> value of the mapper's parameters among ``parameters`` (not rclpy's own)."""
    return {parameter.name: parameter.value for parameter in parameters if parameter.name in SPECS}


class MrfMapperNode(Node):
    """Online raw and MRF-filtered occupancy grids from laser scans and known poses."""

    def __init__(self, **node_options: Any):
        """``node_options`` go to rclpy.node.Node (context, cli_args, parameter_overrides...).

        Raises StartupError or rclpy ParameterException for unusable parameters.
        """
        super().__init__(NODE_NAME, **node_options)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, parameter_descriptor(spec))
        self._settings: dict[str, Value] = {
            spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS
        }
        errors = [
            error
            for name, value in self._settings.items()
            if (error := SPECS[name].check(value) or path_error(name, value))
        ]
        if errors:
            raise StartupError("; ".join(errors))
        settings = self._settings
        state_path, on_bad_state = str(settings["state_path"]), str(settings["on_bad_state"])
        self.state = StateFile(state_path, on_bad_state, self.get_logger()) if state_path else None
        try:
            config = params.mapper_config(settings)
            mapper = self.state.load(config) if self.state else OnlineMapper(config)
        except (ValueError, StateError) as error:
            raise StartupError(str(error)) from None
        self.pipeline = pipeline_from_params(mapper, settings, self._pose_source(settings))
        self.pipeline.on_internal_error = self._log_integration_error
        self.internal_errors: Counter[str] = Counter()  # by callback, outside scan/pose handling
        self._loggers: dict[tuple[str, str], RcutilsLogger] = {}
        self._published_revision: int | None = None
        self._changed: tuple[int, int] | None = None  # node time (ns), scans integrated then
        self._engine_reported = False
        self._filter_before = mapper.config.filter  # the kernel is swapped on-set: see _apply
        self._reported = (0, 0, 0)  # rejections, internal errors, state save failures: last diagnostics

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._map_pub = self.create_publisher(OccupancyGrid, "map", MAP_QOS)
        self._map_raw_pub = self.create_publisher(OccupancyGrid, "map_raw", MAP_QOS)
        self._metadata_pub = self.create_publisher(MapMetaData, "map_metadata", MAP_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(LaserScan, "scan", self._on_scan, SCAN_QOS)
        if settings["pose_source"] == "tf":
            self.create_subscription(TFMessage, TF_TOPICS[0], lambda msg: self._on_tf(msg, False), TF_QOS)
            self.create_subscription(
                TFMessage, TF_TOPICS[1], lambda msg: self._on_tf(msg, True), TF_STATIC_QOS
            )
        else:
            self.create_subscription(
                POSE_MESSAGES[str(settings["pose_type"])], "pose", self._on_pose, POSE_QOS
            )
        self.create_service(Trigger, "~/save_map", self._on_save_map)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self._publish_timer = self.create_timer(float(settings["publish_period"]), self._on_publish_timer)
        self.create_timer(float(settings["diagnostics_period"]), self._on_diagnostics_timer)
        self.create_timer(POLL_PERIOD, self._on_poll_timer)
        if self.state and float(settings["autosave_period"]) > 0.0:
            self.create_timer(float(settings["autosave_period"]), self._on_autosave_timer)
        poses = (
            "scans placed by TF" if settings["pose_source"] == "tf" else f"'{settings['pose_type']}' poses"
        )
        self.get_logger().info(
            f"mapping {poses} in '{settings['map_frame']}' at {mapper.resolution} m per cell, "
            f"kernel_mode {settings['kernel_mode']}, kernel_size {settings['kernel_size']}"
        )

    @property
    def mapper(self) -> OnlineMapper:
        return self.pipeline.mapper

    @staticmethod
    def _pose_source(settings: dict[str, Value]) -> PoseSource | None:
        """A frame tree for ``pose_source: tf``; None: the pose topic's (the default)."""
        if settings["pose_source"] != "tf":
            return None
        tree = FrameTree(span=float(settings["pose_buffer_span"]))
        frame, tolerance = str(settings["map_frame"]).lstrip("/"), float(settings["pose_tolerance"])
        return TfPoses(tree, frame, tolerance, mount=params.laser_offset(settings))

    # -- input ----------------------------------------------------------------------
    def _on_scan(self, msg: LaserScan) -> None:
        self._consume(
            self.pipeline.stats.scans_rejected, lambda: self.pipeline.add_scan_msg(msg, self._now())
        )

    def _on_pose(self, msg: PoseStamped | PoseWithCovarianceStamped | Odometry) -> None:
        self._consume(
            self.pipeline.stats.poses_rejected, lambda: self.pipeline.add_pose_msg(msg, self._now())
        )

    def _on_tf(self, msg: TFMessage, static: bool) -> None:
        self._consume(
            self.pipeline.stats.transforms_rejected,
            lambda: self.pipeline.add_transforms_msg(msg, self._now(), static),
        )

    def _on_poll_timer(self) -> None:
        self._consume(self.pipeline.stats.scans_rejected, lambda: self.pipeline.poll(self._now()))

    def _consume(self, rejected: Counter[str], action: Callable[[], None]) -> None:
        """Run a pipeline call; warn about what it rejected; an unexpected exception counts
        as an ``internal_error`` rejection in ``rejected`` and is logged, never raised."""
        stats = self.pipeline.stats
        counters = (
            ("scan", stats.scans_rejected),
            ("pose", stats.poses_rejected),
            ("transform", stats.transforms_rejected),
        )
        befores = [counter.copy() for _, counter in counters]
        try:
            action()
        except Exception:
            rejected[INTERNAL_ERROR] += 1
            self._log_internal_error("input")
        for (kind, after), before in zip(counters, befores, strict=True):
            for reason in after - before:
                if reason not in (PAUSED, INTERNAL_ERROR):
                    self._reason_logger(kind, reason).warning(
                        f"{kind} rejected: {reason} ({after[reason]} so far)",
                        throttle_duration_sec=WARN_THROTTLE,
                    )

    # -- output ---------------------------------------------------------------------
    def _on_publish_timer(self) -> None:
        self._guarded("publish", self.publish_maps)

    def publish_maps(self) -> None:
        """Publish map, map_raw and map_metadata if any cell changed since the last time."""
        mapper = self.mapper
        rows, cols = mapper.shape
        if mapper.revision == self._published_revision or rows * cols == 0:
            return
        stamp = time_msg(self._map_stamp_ns())
        header = Header(stamp=stamp, frame_id=str(self._settings["map_frame"]))
        info = map_metadata(mapper.resolution, mapper.origin, mapper.shape, stamp)
        self._map_pub.publish(occupancy_grid(header, info, mapper.filtered_values))
        self._map_raw_pub.publish(occupancy_grid(header, info, mapper.raw_values))
        self._metadata_pub.publish(info)
        self._published_revision = mapper.revision

    def _mark_change(self) -> None:
        """Remember that the maps changed without a scan (a parameter change, a reset)."""
        self._changed = (self.get_clock().now().nanoseconds, self.pipeline.stats.scans_integrated)

    def _map_stamp_ns(self) -> int:
        """The stamp of the maps: the newest integrated scan's, or the time of the last
        change made without a scan if no scan was integrated since."""
        stats = self.pipeline.stats
        newest = stats.newest_integrated_stamp_ns
        if self._changed is not None and (newest is None or stats.scans_integrated == self._changed[1]):
            return self._changed[0]
        return newest if newest is not None else self.get_clock().now().nanoseconds

    def _on_diagnostics_timer(self) -> None:
        self._guarded("diagnostics", self.publish_diagnostics)

    def _report_engine(self) -> None:
        """Say once that the numba kernels took over from the numpy engine (or could not)."""
        if self._engine_reported or not engine.ready():
            return
        self._engine_reported = True
        if engine.load_error:
            self.get_logger().warning(f"numba kernels unusable, mapping with numpy: {engine.load_error}")
        elif engine.kernels() is not None:
            self.get_logger().info(
                f"numba kernels loaded in {engine.load_seconds:.1f} s: they map from now on"
            )

    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus: counters since start, pose buffer, timing, map size."""
        self._report_engine()
        stats = self.pipeline.stats
        scans_rejected = sum(stats.scans_rejected.values())
        poses_rejected = sum(stats.poses_rejected.values()) + sum(stats.transforms_rejected.values())
        internal = sum(self.internal_errors.values())
        internal += sum(
            counter[INTERNAL_ERROR]
            for counter in (stats.scans_rejected, stats.poses_rejected, stats.transforms_rejected)
        )
        rejections = scans_rejected + poses_rejected - stats.scans_rejected[PAUSED] - internal
        failures = self.state.failures if self.state else 0
        new_rejections, new_internal = rejections - self._reported[0], internal - self._reported[1]
        new_failures = failures - self._reported[2]
        self._reported = (rejections, internal, failures)
        level, message = DiagnosticStatus.OK, "paused" if self.pipeline.paused else "mapping"
        if new_internal:
            level, message = DiagnosticStatus.ERROR, f"{message}; {new_internal} internal errors"
        elif new_failures:
            level, message = DiagnosticStatus.ERROR, f"{message}; the state file could not be saved"
        elif new_rejections:
            level, message = DiagnosticStatus.WARN, f"{message}; {new_rejections} inputs rejected"
        values = pipeline_values(self.pipeline, self.internal_errors)
        values |= self.state.values() if self.state else {}
        status_name, node_name = f"{self.get_name()}: mapping", self.get_fully_qualified_name()
        stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(diagnostic_array(stamp, status_name, node_name, level, message, values))

    # -- services -------------------------------------------------------------------
    def _on_save_map(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._answer("save_map", self.save_maps, response)

    def save_maps(self) -> tuple[bool, str]:
        """Write both maps into map_save_dir and, with state_path, the state; (success, message)."""
        results = [self.write_map_files(), *([self.state.save(self.mapper)] if self.state else [])]
        return all(saved for saved, _ in results), "; ".join(message for _, message in results)

    def write_map_files(self) -> tuple[bool, str]:
        """Write both maps into map_save_dir; (success, message)."""
        rows, cols = self.mapper.shape
        if rows * cols == 0:
            self.get_logger().warning("nothing to save: the map is empty")
            return False, "nothing to save: the map is empty"
        directory, mapper = Path(str(self._settings["map_save_dir"])), self.mapper
        output = mapper.config.output
        try:
            written = write_map_pair(
                directory,
                mapper.raw_values,
                mapper.filtered_values,
                mapper.resolution,
                mapper.origin,
                output.occupied_thresh,
                output.free_thresh,
                raw_stem=RAW_MAP_STEM,
                filtered_stem=FILTERED_MAP_STEM,
            )
        except OSError as error:
            self.get_logger().error(f"cannot save maps in '{directory}': {error}")
            return False, f"cannot save maps in '{directory}': {error}"
        message = "saved " + " and ".join(str(path) for path in written if path.suffix == ".yaml")
        self.get_logger().info(message)
        return True, message

    def _on_autosave_timer(self) -> None:
        if self.state:
            self._guarded("autosave", lambda: self.state.save_if_changed(self.mapper, quiet=True))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._answer("reset", self.reset_maps, response)

    def reset_maps(self) -> tuple[bool, str]:
        """Clear both maps (the pose buffer and the counters are kept)."""
        self.pipeline.reset()
        self._mark_change()
        self.get_logger().info("both maps cleared")
        return True, "both maps cleared"

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        return self._answer("pause", lambda: self.set_paused(request.data), response)

    def set_paused(self, paused: bool) -> tuple[bool, str]:
        """While paused, matched scans are dropped (counted as rejected: paused)."""
        self.pipeline.paused = bool(paused)
        message = "paused: scans are dropped" if paused else "mapping"
        self.get_logger().info(message)
        return True, message

    def _answer(
        self, where: str, action: Callable[[], tuple[bool, str]], response: ServiceResponse
    ) -> ServiceResponse:
        result = self._guarded(where, action)
        response.success, response.message = result or (False, f"internal error in {where}, see the log")
        return response

    # -- parameters -----------------------------------------------------------------
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = self._guarded("parameters", lambda: self._validate(parameters))
        return SetParametersResult(successful=False, reason="internal error") if result is None else result

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        """On-set: check every value (ParamSpec.check, core constructors) before any state
        changes; then, as the last check and the only change made here, swap the kernel
        (OnlineMapper.set_filter changes nothing if it raises). The rest is applied post-set."""
        changes = our_values(parameters)
        for name, value in changes.items():
            if SPECS[name].read_only and value != self._settings[name]:
                return SetParametersResult(successful=False, reason=f"{name} is read-only: set it at start")
            error = SPECS[name].check(value) or path_error(name, value, live=True)
            if error:
                return SetParametersResult(successful=False, reason=error)
        candidate = {**self._settings, **changes}
        try:
            if changes.keys() & OUTPUT_PARAMETERS:
                params.output_config(candidate)
            new_filter = params.filter_config(candidate)
            if new_filter != self.mapper.config.filter:
                self.mapper.set_filter(new_filter)
        except (ValueError, MapCapacityError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        self._guarded("parameters", lambda: self._apply(parameters))

    def _apply(self, parameters: list[Parameter]) -> None:
        """Post-set: use validated values (the kernel was already swapped on-set)."""
        changed = our_values(parameters)
        self._settings.update(changed)
        settings, source = self._settings, self.pipeline.source
        output = params.output_config(settings)
        remade = output != self.mapper.config.output or self._filter_before != self.mapper.config.filter
        self._filter_before = self.mapper.config.filter
        if output != self.mapper.config.output:
            self.mapper.set_output(output)
        source.mount = params.laser_offset(settings)
        source.tolerance = float(settings["pose_tolerance"])
        self.pipeline.sync.max_scan_wait = float(settings["max_scan_wait"])
        if "publish_period" in changed:
            self._publish_timer.timer_period_ns = round(float(settings["publish_period"]) * 1e9)
        if remade:  # not for a value set to what it was (ros2 param load)
            names = sorted(FILTER_PARAMETERS | OUTPUT_PARAMETERS, key=list(SPECS).index)
            self.get_logger().info("now " + ", ".join(f"{name} {settings[name]}" for name in names))
            self._mark_change()

    # -- helpers --------------------------------------------------------------------
    def finish(self) -> None:
        """At shutdown: resolve waiting scans, save the state (if changed) and, with
        save_on_shutdown, both maps."""
        self._guarded("shutdown", self.pipeline.flush)
        if self.state:
            self._guarded("shutdown", lambda: self.state.save_if_changed(self.mapper))
        if self._settings["save_on_shutdown"]:
            self._guarded("shutdown", self.write_map_files)

    def _now(self) -> float:
        """The node clock in seconds (sim time with use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _guarded(self, where: str, action: Callable[[], Result]) -> Result | None:
        """``action()``; an unexpected exception is counted and logged, never raised."""
        try:
            return action()
        except Exception:
            self.internal_errors[where] += 1
            self._log_internal_error(where)
            return None

    def _log_internal_error(self, where: str) -> None:
        self._reason_logger("internal", where).error(
            f"internal error in {where}:\n{traceback.format_exc()}", throttle_duration_sec=WARN_THROTTLE
        )

    def _log_integration_error(self, formatted_traceback: str) -> None:
        """pipeline.on_internal_error: a scan whose integration raised (it is counted as
        rejected: internal_error, and the other scans go on)."""
        self._reason_logger("internal", "integration").error(
            f"internal error integrating a scan:\n{formatted_traceback}", throttle_duration_sec=WARN_THROTTLE
        )

    def _reason_logger(self, kind: str, reason: str) -> RcutilsLogger:
        """A child logger per (kind, reason), e.g. ``mrf_mapper.scan.wrong_frame``, so each
        reason is throttled on its own."""
        key = (kind, reason)
        if key not in self._loggers:
            self._loggers[key] = self.get_logger().get_child(kind).get_child(reason)
        return self._loggers[key]


def init_ros(args: list[str] | None) -> None:
    """``rclpy.init`` without rcl's own log line about unusable arguments ("Failed to parse
    global arguments"): the exception raised names the problem. A ``--log-level rcl:=...``
    argument still sets rcl's level."""
    level = get_logger_level(RCL_LOGGER)
    set_logger_level(RCL_LOGGER, LoggingSeverity.FATAL)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    finally:
        if get_logger_level(RCL_LOGGER) == LoggingSeverity.FATAL:  # not set by --log-level
            set_logger_level(RCL_LOGGER, level)


def startup_message(error: Exception) -> str:
    """One line naming why the node cannot start (rcl's source locations left out)."""
    if isinstance(error, _rclpy.UnknownROSArgsError):
        return f"unknown ROS arguments: {error}"
    return " ".join(RCL_SOURCE_LOCATION.sub("", str(error)).split()) or type(error).__name__


def main(args: list[str] | None = None) -> None:
    """``ros2 run mrf_occupancy_ros mrf_mapper``: exits 0 on SIGINT / SIGTERM, 2 on unusable
    arguments or parameters (a missing or malformed params file too), with one line on stderr.

    Our own signal handlers only ask the spin loop to stop, so the context is still valid
    while ``finish`` saves (its log lines reach /rosout); a second signal does not cut it short.
    """
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    engine.load_in_background()  # the numpy engine maps until the numba kernels are loaded
    try:
        init_ros(args)
        node = MrfMapperNode()
    except (StartupError, ParameterException, _rclpy.RCLError, _rclpy.UnknownROSArgsError) as error:
        print(f"mrf_mapper: {startup_message(error)}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_CHECK_PERIOD)
    except ExternalShutdownException:
        pass
    finally:
        node.finish()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
