"""The ``mrf_mapper`` ROS 2 node: LaserScan + poses in, raw and MRF-filtered OccupancyGrid out.

A thin edge over the core: every message goes through pipeline.ScanPipeline (stamp and
geometry checks, time sync with the pose source, OnlineMapper.insert_scan), which counts
each rejected input by reason; the node adds topics, timers, services, parameters and a
throttled warning per rejection reason. With ``pose_source: topic`` poses are the robot
base in ``map_frame`` and the laser's mounting on the base is laser_x / laser_y /
laser_yaw; with ``pose_source: tf`` each scan is placed by the chain of transforms from
``map_frame`` to its frame, from ``/tf`` and ``/tf_static`` (our frame tree, no tf2).

Subscribes ``scan`` (sensor-data QoS: best effort, so any publisher matches; depth 50) and
``pose`` (type per ``pose_type``; best effort too, depth 1000), or ``/tf`` and ``/tf_static``
(tf2_ros's listener QoS: reliable; /tf depth 1000, /tf_static transient_local). Publishes
``map`` (filtered), ``map_raw`` and ``map_metadata`` (reliable, transient_local, depth 1)
every ``publish_period`` seconds when the map changed, and ``/diagnostics``. Services
``~/save_map``, ``~/reset``, ``~/pause``. With ``state_path`` set, the map continues from
the state file at start and is saved to it on ``~/save_map``, every ``autosave_period``
seconds and at shutdown (node_state). With ``foxglove_port`` set, a Foxglove live view
serves the maps, scans, laser pose and diagnostics too (foxglove_view).
"""

from __future__ import annotations

import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import MapMetaData, OccupancyGrid, Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from tf2_msgs.msg import TFMessage

from ..core import engine
from ..core.mapper import OnlineMapper
from ..errors import MapCapacityError, Reason, StartupError, StateError
from ..files import params
from ..files.map_io import write_map_pair
from ..files.params import (
    FILTER_PARAMETERS,
    NODE_NAME,
    OUTPUT_PARAMETERS,
    PARAMETERS,
    SPECS,
    PoseSourceMode,
    Value,
    pipeline_from_params,
)
from ..ingest.diagnosis import diagnose, source_inputs
from ..ingest.frame_tree import FrameTree
from ..ingest.pose_sync import PoseSource, TfPoses
from ..ingest.publication import PublishRule
from .backlog import InputBacklog
from .health import WARN_THROTTLE, Health, RejectionLog
from .node_state import StateFile
from .qos import DIAGNOSTICS_DEPTH, MAP_QOS, POSE_QOS, SCAN_QOS, TF_QOS, TF_STATIC_QOS
from .ros_messages import (
    POSE_MESSAGES,
    diagnostic_array,
    map_metadata,
    occupancy_grid,
    parameter_descriptor,
    pipeline_values,
    time_msg,
)

TF_TOPICS = ("/tf", "/tf_static")
"""Absolute, as tf2_ros subscribes them (a namespaced robot remaps them)."""
POLL_PERIOD = 0.05
"""Seconds between checks for scans whose wait for a pose has ended."""
STALL_AFTER = 4 * POLL_PERIOD
"""Seconds without a call into the pipeline after which the executor was starved (a loaded
CPU, numba loading its kernels): that time does not count against waiting scans."""
BEHIND_AFTER = POLL_PERIOD
"""A pose or transform taken after this long in its queue (s) means the node is behind on
its inputs (backlog.InputBacklog): waiting scans keep waiting until it has caught up."""
RAW_MAP_STEM, FILTERED_MAP_STEM = "map_raw", "map"
"""~/save_map writes <stem>.pgm + <stem>.yaml of both maps into map_save_dir."""
if TYPE_CHECKING:
    from .foxglove_view import NodeView
Result = TypeVar("Result")
ServiceResponse = TypeVar("ServiceResponse", Trigger.Response, SetBool.Response)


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
        errors = [error for name, value in self._settings.items() if (error := SPECS[name].check(value))]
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
        self.pipeline.sync.stall_after = STALL_AFTER
        self.backlog = InputBacklog(BEHIND_AFTER)
        self._log = RejectionLog(self.get_logger())
        self.pipeline.on_internal_error = lambda trace: self._log.internal_error("integration", trace)
        self.internal_errors: Counter[str] = Counter()  # by callback, outside scan/pose handling
        self._publish_rule = PublishRule()
        self._engine_reported = False
        self._filter_before = mapper.config.filter  # the kernel is swapped on-set: see _apply
        self._health = Health()

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._map_pub = self.create_publisher(OccupancyGrid, "map", MAP_QOS)
        self._map_raw_pub = self.create_publisher(OccupancyGrid, "map_raw", MAP_QOS)
        self._metadata_pub = self.create_publisher(MapMetaData, "map_metadata", MAP_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_DEPTH)
        self._view: NodeView | None = None  # the Foxglove live view, with foxglove_port only
        if settings["foxglove_port"]:
            from .foxglove_view import start_view  # loads the Foxglove SDK: only when asked for

            self._view = start_view(self, int(settings["foxglove_port"]), str(settings["map_frame"]))
            self.pipeline.on_integrated = self._view.laser_pose if self._view else None
        self.create_subscription(LaserScan, "scan", self._on_scan, SCAN_QOS)
        if settings["pose_source"] == PoseSourceMode.TF:
            self.create_subscription(
                TFMessage, TF_TOPICS[0], lambda msg, info: self._on_tf(msg, info, False), TF_QOS
            )
            self.create_subscription(
                TFMessage, TF_TOPICS[1], lambda msg, info: self._on_tf(msg, info, True), TF_STATIC_QOS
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
            "scans placed by TF"
            if settings["pose_source"] == PoseSourceMode.TF
            else f"'{settings['pose_type']}' poses"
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
        if settings["pose_source"] != PoseSourceMode.TF:
            return None
        tree = FrameTree(span=float(settings["pose_buffer_span"]))
        frame, tolerance = str(settings["map_frame"]).lstrip("/"), float(settings["pose_tolerance"])
        return TfPoses(tree, frame, tolerance, mount=params.laser_offset(settings))

    # -- input ----------------------------------------------------------------------
    def _on_scan(self, msg: LaserScan) -> None:
        self._consume(
            self.pipeline.stats.scans_rejected, lambda: self.pipeline.add_scan_msg(msg, self._now())
        )
        if self._view:  # after the mapping: the view adds nothing to the scan's latency
            self._view.scan(msg)

    def _on_pose(
        self, msg: PoseStamped | PoseWithCovarianceStamped | Odometry, info: Mapping[str, object]
    ) -> None:
        def add() -> None:
            self._taken(info)
            self.pipeline.add_pose_msg(msg, self._now())

        self._consume(self.pipeline.stats.poses_rejected, add)

    def _on_tf(self, msg: TFMessage, info: Mapping[str, object], static: bool) -> None:
        def add() -> None:
            self._taken(info)
            self.pipeline.add_transforms_msg(msg, self._now(), static)

        self._consume(self.pipeline.stats.transforms_rejected, add)

    def _taken(self, info: Mapping[str, object]) -> None:
        """A pose or transform message was taken (``info``: its MessageInfo)."""
        self.backlog.taken(info, time.time_ns())
        self.pipeline.sync.inputs_behind = self.backlog.behind

    def _on_poll_timer(self) -> None:
        def poll() -> None:
            self.pipeline.sync.inputs_behind = self.backlog.tick()
            self.pipeline.poll(self._now())

        self._consume(self.pipeline.stats.scans_rejected, poll)

    def _consume(self, rejected: Counter[str], action: Callable[[], None]) -> None:
        """Run a pipeline call; warn about what it rejected; an unexpected exception counts
        as an ``internal_error`` rejection in ``rejected`` and is logged, never raised."""
        stats = self.pipeline.stats
        before = self._log.snapshot(stats)
        try:
            action()
        except Exception:
            rejected[Reason.INTERNAL_ERROR] += 1
            self._log.internal_error("input", traceback.format_exc())
        self._log.warn_new_rejections(stats, before)

    # -- output ---------------------------------------------------------------------
    def _on_publish_timer(self) -> None:
        self._guarded("publish", self.publish_maps)

    def publish_maps(self) -> None:
        """Publish map, map_raw and map_metadata if any cell changed since the last time
        (publication.PublishRule)."""
        mapper, stats = self.mapper, self.pipeline.stats
        rows, cols = mapper.shape
        stamp_ns = self._publish_rule.stamp_ns(
            mapper.revision,
            rows * cols > 0,
            stats.newest_integrated_stamp_ns,
            stats.scans_integrated,
            self.get_clock().now().nanoseconds,
        )
        if stamp_ns is None:
            return
        stamp = time_msg(stamp_ns)
        header = Header(stamp=stamp, frame_id=str(self._settings["map_frame"]))
        info = map_metadata(mapper.resolution, mapper.origin, mapper.shape, stamp)
        filtered = occupancy_grid(header, info, mapper.filtered_values)
        raw = occupancy_grid(header, info, mapper.raw_values)
        self._map_pub.publish(filtered)
        self._map_raw_pub.publish(raw)
        self._metadata_pub.publish(info)
        self._publish_rule.published(mapper.revision)
        if self._view:
            self._view.maps(filtered, raw)

    def _mark_change(self) -> None:
        """Remember that the maps changed without a scan (a parameter change, a reset)."""
        now_ns = self.get_clock().now().nanoseconds
        self._publish_rule.mark_change(now_ns, self.pipeline.stats.scans_integrated)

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
        failed_saves = self.state.failures if self.state else 0
        level, message = self._health.status(
            self.pipeline.stats, self.internal_errors, failed_saves, self.pipeline.paused
        )
        values = pipeline_values(self.pipeline, self.internal_errors)
        values["input_lag_ms"] = f"{1e3 * self.backlog.lag:.1f}"  # the last pose/transform's time queued
        values |= self.state.values() if self.state else {}
        inputs = source_inputs(self.pipeline.source, self.resolve_topic_name("pose"))
        diagnosis = diagnose(self.pipeline.stats, inputs, float(self._settings["pose_tolerance"]))
        if diagnosis is not None:  # under 90 % of the scans integrated: why, and the likely fix
            values["diagnosis"] = diagnosis
            self.get_logger().warning(diagnosis, throttle_duration_sec=WARN_THROTTLE)
        status_name, node_name = f"{self.get_name()}: mapping", self.get_fully_qualified_name()
        stamp = self.get_clock().now().to_msg()
        diagnostics = diagnostic_array(stamp, status_name, node_name, level, message, values)
        self._diagnostics_pub.publish(diagnostics)
        if self._view:
            self._view.diagnostics(diagnostics)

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
        refusal = params.refused_change(self._settings, changes)
        if refusal:
            return SetParametersResult(successful=False, reason=refusal)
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
        change_scans = int(settings["change_scans"])
        if change_scans != self.mapper.config.change_scans:
            self.mapper.set_change_scans(change_scans)
            self.get_logger().info(f"now change_scans {change_scans}")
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
        if self._view:
            self._view.close()

    def _now(self) -> float:
        """The node clock in seconds (sim time with use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _guarded(self, where: str, action: Callable[[], Result]) -> Result | None:
        """``action()``; an unexpected exception is counted and logged, never raised."""
        try:
            return action()
        except Exception:
            self.internal_errors[where] += 1
            self._log.internal_error(where, traceback.format_exc())
            return None
