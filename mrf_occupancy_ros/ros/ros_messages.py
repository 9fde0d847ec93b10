"""ROS messages built from core values: maps, map metadata, diagnostics, parameter descriptors.

Map arrays are the core's int8 OccupancyGrid layers (row 0 = lowest y, row-major); they go
into messages as ``array.array('b')`` filled from their buffer in one copy, never element by element.
Stamps are float seconds; positions are metres in the map frame.
"""

from __future__ import annotations

import array
import importlib
import sys
from collections.abc import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, Quaternion
from nav_msgs.msg import MapMetaData, OccupancyGrid
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from std_msgs.msg import Header

from ..files.params import ParamSpec
from ..ingest.messages import POSE_TYPES
from ..ingest.pipeline import ScanPipeline

PARAMETER_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
INT64_MAX = 2**63 - 1


def message_class(type_name: str) -> type:
    """The rclpy class of a message type name (``package/msg/Name``)."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


POSE_MESSAGES = {type_name: message_class(type_name) for type_name in POSE_TYPES}
"""The rclpy class of each pose_type (ingest.messages.POSE_TYPES)."""


def time_msg(stamp_ns: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def map_metadata(
    resolution: float, origin: tuple[float, float], shape: tuple[int, int], stamp: Time
) -> MapMetaData:
    """MapMetaData of a (rows, cols) map whose cell [0, 0] has its lower-left corner at
    ``origin`` (x, y metres); identity orientation."""
    return MapMetaData(
        map_load_time=stamp,
        resolution=float(resolution),
        width=int(shape[1]),
        height=int(shape[0]),
        origin=Pose(
            position=Point(x=float(origin[0]), y=float(origin[1]), z=0.0),
            orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def occupancy_grid(header: Header, info: MapMetaData, values: np.ndarray) -> OccupancyGrid:
    """OccupancyGrid of int8 values shaped (info.height, info.width)."""
    if values.dtype != np.int8 or values.shape != (info.height, info.width):
        raise ValueError(
            f"need int8 values of shape {(info.height, info.width)}, got {values.dtype} {values.shape}"
        )
    data = array.array("b")
    data.frombytes(memoryview(np.ascontiguousarray(values)))  # one copy
    grid = OccupancyGrid(header=header, info=info)
    grid.data = data  # an array.array('b') is kept as it is, not copied again
    return grid


def pipeline_values(pipeline: ScanPipeline, internal_errors: Mapping[str, int]) -> dict[str, object]:
    """Diagnostics key/values: counters since start (rejections by reason), the pose buffer,
    per-scan integration time and receipt-to-integration latency (p50 / p99 of recent scans,
    ms), the map's size in cells and the bytes of all its layers."""
    stats, poses, mapper = pipeline.stats, pipeline.source, pipeline.mapper
    rows, cols = mapper.shape
    return {
        "scans_received": stats.scans_received,
        "scans_integrated": stats.scans_integrated,
        "scans_waiting": pipeline.scans_waiting,
        "scans_rejected": sum(stats.scans_rejected.values()),
        **{f"scans_rejected.{reason}": n for reason, n in sorted(stats.scans_rejected.items())},
        "poses_received": stats.poses_received,
        "poses_rejected": sum(stats.poses_rejected.values()),
        **{f"poses_rejected.{reason}": n for reason, n in sorted(stats.poses_rejected.items())},
        "transforms_received": stats.transforms_received,
        "transforms_rejected": sum(stats.transforms_rejected.values()),
        **{f"transforms_rejected.{reason}": n for reason, n in sorted(stats.transforms_rejected.items())},
        "pose_buffer_poses": len(poses),
        "pose_buffer_span_s": f"{poses.buffered_seconds:.3f}",
        "integration_time_p50_ms": f"{1e3 * stats.integration_percentile(50):.3f}",
        "integration_time_p99_ms": f"{1e3 * stats.integration_percentile(99):.3f}",
        "latency_p50_ms": f"{1e3 * stats.latency_percentile(50):.3f}",
        "latency_p99_ms": f"{1e3 * stats.latency_percentile(99):.3f}",
        "map_width": cols,
        "map_height": rows,
        "map_cells": rows * cols,
        "map_bytes": mapper.grid.nbytes,
        "map_revision": mapper.revision,
        "compiled_scans": mapper.compiled_scans,
        "changed_cells": mapper.changed_cells,
        "paused": str(pipeline.paused).lower(),
        **{f"internal_errors.{where}": n for where, n in sorted(internal_errors.items())},
    }


def diagnostic_array(
    stamp: Time,
    name: str,
    hardware_id: str,
    level: bytes,
    message: str,
    values: Mapping[str, object],
) -> DiagnosticArray:
    """A DiagnosticArray holding one status whose key/values are ``values`` (str()-ed)."""
    status = DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
    )
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])


READ_ONLY_NOTE = "Read-only at run time: set it at start."
"""Said in a [start] parameter's description. Its descriptor is not ``read_only``, so that
setting the value it has (``ros2 param load`` of the params file it started with)
succeeds; the node refuses any other value (node._validate)."""


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The descriptor of one parameter: type, description, range, and choices or "a
    non-empty frame id" as additional constraints."""
    kind = type(spec.default)
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=PARAMETER_TYPES[kind],
        description=f"{spec.description} {READ_ONLY_NOTE}" if spec.read_only else spec.description,
    )
    if spec.choices:
        descriptor.additional_constraints = f"one of: {', '.join(spec.choices)}"
    elif spec.frame_id:
        descriptor.additional_constraints = "a non-empty frame id"
    if kind is float and (spec.low is not None or spec.high is not None):
        low = -sys.float_info.max if spec.low is None else float(spec.low)
        high = sys.float_info.max if spec.high is None else float(spec.high)
        descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    elif kind is int and (spec.low is not None or spec.high is not None):
        low = -INT64_MAX - 1 if spec.low is None else int(spec.low)
        high = INT64_MAX if spec.high is None else int(spec.high)
        step = 2 if spec.odd and low % 2 else 0  # odd values only: every other one from an odd low
        descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=step)]
    return descriptor
