"""The node's parameters: the shipped params files, loading a params file, descriptors, and
live changes through the parameter service (kernel, output, offsets; bad values refused).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import Log, ParameterType
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
from tf2_msgs.msg import TFMessage

from mrf_occupancy_ros.core.conversions import occupancy_values
from mrf_occupancy_ros.core.kernel import exact_kernel, mrf_kernel
from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.files import params
from mrf_occupancy_ros.files.params import PARAMETERS, load_params_file
from support.dds import FAST, MAP_QOS, Launcher, core_pipeline, grid_array, send, settings
from support.drive import drive, snapshot
from support.paths import CONFIG

SHIPPED = [CONFIG / "mrf_mapper.yaml", CONFIG / "paper.yaml"]
CUSTOM = {
    "map_frame": "world",
    "pose_source": "tf",
    "pose_type": "nav_msgs/msg/Odometry",
    "laser_x": 0.1,
    "laser_y": -0.2,
    "laser_yaw": 0.5,
    "pose_tolerance": 0.2,
    "max_scan_wait": 0.25,
    "max_waiting_scans": 7,
    "pose_buffer_span": 12.5,
    "resolution": 0.08,
    "max_cells": 123456,
    "p_hit": 0.8,
    "p_miss": 0.3,
    "clear_on_no_return": True,
    "no_return_range": 3.0,
    "max_range": 6.5,
    "clamp": True,
    "clamp_min": -3.0,
    "clamp_max": 4.0,
    "change_scans": 7,
    "kernel_mode": "exact",
    "kernel_size": 5,
    "sigma2": 0.5,
    "exact_eps": 0.01,
    "filter_mode": "gated",
    "output_mode": "scale",
    "occupied_thresh": 0.7,
    "free_thresh": 0.2,
    "publish_period": 0.5,
    "diagnostics_period": 0.5,
    "map_save_dir": "somewhere/else",
    "save_on_shutdown": True,
    "state_path": "somewhere/else/state.mrf",  # not there: the node starts an empty map, writes nothing
    "autosave_period": 3600.0,
    "on_bad_state": "start_fresh",
    "foxglove_port": 18765,  # served if free, else one error line: the node starts either way
}
"""A value other than the default for every parameter."""


@pytest.mark.parametrize("path", SHIPPED, ids=lambda path: path.name)
def test_shipped_params_files_hold_exactly_the_parameters(path: Path) -> None:
    document = yaml.safe_load(path.read_text())
    assert list(document) == ["/**"] and list(document["/**"]) == ["ros__parameters"]  # any namespace
    values = document["/**"]["ros__parameters"]
    assert list(values) == [spec.name for spec in PARAMETERS]
    for spec in PARAMETERS:
        assert type(values[spec.name]) is type(spec.default), spec.name  # 0.0, not 0, for a double
        assert spec.check(values[spec.name]) is None


def test_mrf_mapper_yaml_holds_the_defaults_and_paper_yaml_the_papers_settings() -> None:
    assert load_params_file(CONFIG / "mrf_mapper.yaml") == params.defaults()
    paper = load_params_file(CONFIG / "paper.yaml")
    assert (paper["p_hit"], paper["p_miss"]) == (0.9, 0.1)
    assert (paper["kernel_mode"], paper["kernel_size"], paper["sigma2"]) == ("paper", 3, 0.25)
    assert not paper["clamp"] and not paper["clear_on_no_return"]
    np.testing.assert_allclose(
        params.filter_config(paper).kernel(), np.full((3, 3), 0.1) + np.pad([[0.1]], 1)
    )


@pytest.mark.dds
def test_params_file_sets_every_parameter(launch: Launcher, tmp_path: Path) -> None:
    assert all(CUSTOM[spec.name] != spec.default for spec in PARAMETERS) and len(CUSTOM) == len(PARAMETERS)
    path = tmp_path / "custom.yaml"
    path.write_text(yaml.safe_dump({"mrf_mapper": {"ros__parameters": CUSTOM}}))
    node, _ = launch(cli_args=["--ros-args", "--params-file", str(path)], fast=False)
    loaded = load_params_file(path)
    assert {spec.name: node.get_parameter(spec.name).value for spec in PARAMETERS} == loaded == CUSTOM
    assert node.mapper.config == params.mapper_config(CUSTOM)
    assert node.pipeline.source.mount == Pose2D(0.1, -0.2, 0.5)
    assert node.pipeline.map_frame == "world"
    sync, source = node.pipeline.sync, node.pipeline.source
    assert (source.tolerance, sync.max_scan_wait, sync.max_waiting, source.tree.span) == (
        0.2,
        0.25,
        7,
        12.5,
    )
    subscriptions = {sub.topic_name: sub for sub in node.subscriptions}
    assert "/pose" not in subscriptions  # pose_source tf: /tf and /tf_static, as tf2_ros listens
    for topic, durability, depth in (
        ("/tf", QoSDurabilityPolicy.VOLATILE, 1000),  # 10 s of 100 Hz transforms while busy
        ("/tf_static", QoSDurabilityPolicy.TRANSIENT_LOCAL, 100),
    ):
        qos = subscriptions[topic].qos_profile
        assert subscriptions[topic].msg_type is TFMessage
        assert (qos.reliability, qos.durability, qos.depth) == (
            QoSReliabilityPolicy.RELIABLE,
            durability,
            depth,
        )
    node, _ = launch(pose_source="topic", pose_type="nav_msgs/msg/Odometry")
    (pose_subscription,) = [sub for sub in node.subscriptions if sub.topic_name == "/pose"]
    assert pose_subscription.msg_type is Odometry
    assert not [sub for sub in node.subscriptions if sub.topic_name.startswith("/tf")]
    qos = pose_subscription.qos_profile  # best effort: reliable and best-effort publishers match
    assert (qos.reliability, qos.durability, qos.depth) == (
        QoSReliabilityPolicy.BEST_EFFORT,
        QoSDurabilityPolicy.VOLATILE,
        1000,
    )


@pytest.mark.dds
def test_shipped_params_files_start_the_node(launch: Launcher) -> None:
    for path in SHIPPED:
        node, _ = launch(cli_args=["--ros-args", "--params-file", str(path)])
        loaded = {**load_params_file(path), **FAST}  # the test's overrides win over the file
        assert {spec.name: node.get_parameter(spec.name).value for spec in PARAMETERS} == loaded, path.name


@pytest.mark.dds
def test_parameters_are_declared_with_descriptors(launch: Launcher) -> None:
    node, _ = launch()
    descriptors = node.describe_parameters([spec.name for spec in PARAMETERS])
    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER}
    types |= {float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    for spec, descriptor in zip(PARAMETERS, descriptors, strict=True):
        assert descriptor.name == spec.name
        assert descriptor.type == types[type(spec.default)]
        read_only = " Read-only at run time: set it at start." if spec.read_only else ""
        assert descriptor.description == spec.description + read_only
        assert not descriptor.read_only  # so that setting the value it has succeeds (ros2 param load)
        ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
        if spec.low is None and spec.high is None:
            assert not ranges, spec.name
        else:
            (bounds,) = ranges
            assert spec.low is None or bounds.from_value == spec.low
            assert spec.high is None or bounds.to_value == spec.high
            assert bounds.step == (2 if spec.odd else 0), spec.name
        assert all(choice in descriptor.additional_constraints for choice in spec.choices)
        assert ("non-empty frame id" in descriptor.additional_constraints) == spec.frame_id, spec.name
    assert {spec.name for spec in PARAMETERS if spec.read_only} >= {"resolution", "pose_type", "map_frame"}


@pytest.mark.dds
@pytest.mark.parametrize("path", SHIPPED, ids=lambda path: path.name)
def test_loading_the_params_file_a_node_started_with_succeeds(launch: Launcher, path: Path) -> None:
    """What ``ros2 param load`` does: set every parameter of the file at once; the
    read-only ones keep the values they have, so none fails."""
    node, harness = launch(cli_args=["--ros-args", "--params-file", str(path)], fast=False)
    values = load_params_file(path)
    rosout = harness.inbox(Log, "/rosout", 100)
    revision = node.mapper.revision
    results = harness.set_parameters("mrf_mapper", **values)
    assert [(r.successful, r.reason) for r in results] == [(True, "")] * len(values)
    harness.spin_for(0.3)
    assert not [m.msg for m in rosout.messages if m.msg.startswith("now ")]  # nothing was changed
    assert node.mapper.revision == revision
    (result,) = harness.set_parameters("mrf_mapper", resolution=values["resolution"] * 2)
    assert (result.successful, result.reason) == (False, "resolution is read-only: set it at start")
    assert node.mapper.resolution == values["resolution"] and not node.internal_errors


def mapped_node(launch: Launcher, count: int = 12, **overrides: Any) -> tuple[Any, Any, Any, Any]:
    """A node that has mapped a drive, the drive's messages, and the map subscriber."""
    node, harness = launch(**overrides)
    run = drive(count=count)
    pose_msgs, scan_msgs = run.pose_msgs(), run.scan_msgs()
    send(node, harness, pose_msgs, "pose")
    send(node, harness, scan_msgs, "scan")
    maps = harness.inbox(OccupancyGrid, "map", MAP_QOS)
    harness.spin_until(
        lambda: maps.messages and maps.latest.header.stamp == scan_msgs[-1].header.stamp, "map"
    )
    return node, harness, (pose_msgs, scan_msgs), maps


def wait_for_new_map(harness: Any, inbox: Any) -> np.ndarray:
    seen = len(inbox.messages)
    harness.spin_until(lambda: len(inbox.messages) > seen, "a new map")
    return grid_array(inbox.latest)


def batch_filtered(raw: np.ndarray, observed: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """OccupancyGrid values of the whole raw map correlated with ``kernel`` in one batch."""
    import scipy.ndimage  # here, not at collection: scipy.signal takes a second to import
    import scipy.signal

    if kernel.size <= 49:
        filtered = scipy.ndimage.correlate(raw, kernel, mode="constant")
    else:
        filtered = scipy.signal.fftconvolve(raw.astype(np.float64), kernel, mode="same").astype(np.float32)
    known = scipy.ndimage.maximum_filter(observed, size=kernel.shape[0], mode="constant", cval=False)
    return occupancy_values(filtered, known, "trinary", 0.65, 0.25)


@pytest.mark.dds
def test_live_kernel_change_refilters_the_raw_map(launch: Launcher) -> None:
    node, harness, (pose_msgs, scan_msgs), maps = mapped_node(launch)
    reference = core_pipeline(settings(), pose_msgs, scan_msgs).mapper
    before = grid_array(maps.latest).copy()
    np.testing.assert_array_equal(before, reference.filtered_values)

    rosout = harness.inbox(Log, "/rosout", 100)
    changed_at = time.time()
    results = harness.set_parameters("mrf_mapper", sigma2=0.5, kernel_size=5)
    assert all(result.successful for result in results), [result.reason for result in results]
    published = wait_for_new_map(harness, maps)
    # the republished map carries the time of the change, not the old scan's stamp
    stamp = maps.latest.header.stamp
    assert stamp != scan_msgs[-1].header.stamp and abs(stamp.sec + 1e-9 * stamp.nanosec - changed_at) < 5.0
    harness.spin_until(lambda: any("kernel_size 5" in m.msg for m in rosout.messages), "the log line")
    line = [m.msg for m in rosout.messages if m.msg.startswith("now ")][-1]  # one per parameter set
    assert line == (
        "now kernel_mode paper, kernel_size 5, sigma2 0.5, exact_eps 0.001, filter_mode linear, "
        "output_mode trinary, occupied_thresh 0.65, free_thresh 0.25"
    )
    expected = batch_filtered(reference.raw, reference.observed, mrf_kernel(5, 0.5))
    np.testing.assert_array_equal(published, expected)
    assert not np.array_equal(published, before)
    assert node.mapper.kernel.shape == (5, 5)

    results = harness.set_parameters("mrf_mapper", kernel_mode="exact")
    assert results[0].successful, results[0].reason
    published = wait_for_new_map(harness, maps)
    np.testing.assert_array_equal(
        published, batch_filtered(reference.raw, reference.observed, exact_kernel(0.5))
    )

    # Scans after the change are filtered online with the new kernel: F stays v_n (*) L.
    later = drive(count=6, start=1010.0)
    send(node, harness, later.pose_msgs(), "pose")
    send(node, harness, later.scan_msgs(), "scan")
    import scipy.signal

    batch = scipy.signal.fftconvolve(node.mapper.raw.astype(np.float64), node.mapper.kernel, mode="same")
    np.testing.assert_allclose(node.mapper.filtered, batch, rtol=0, atol=1e-4)
    assert not node.internal_errors


@pytest.mark.dds
def test_output_and_sync_parameters_change_live(launch: Launcher) -> None:
    node, harness, (pose_msgs, scan_msgs), _ = mapped_node(launch)
    reference = core_pipeline(settings(), pose_msgs, scan_msgs).mapper
    raw = harness.inbox(OccupancyGrid, "map_raw", MAP_QOS)
    harness.spin_until(lambda: raw.messages, "the raw map")

    assert harness.set_parameters("mrf_mapper", output_mode="scale")[0].successful
    scaled = wait_for_new_map(harness, raw)
    np.testing.assert_array_equal(scaled, occupancy_values(reference.raw, reference.observed, "scale"))
    assert ((scaled > 0) & (scaled < 100)).any()

    changes = {"laser_x": 0.3, "laser_yaw": -0.5, "pose_tolerance": 0.05, "max_scan_wait": 1.5}
    results = harness.set_parameters("mrf_mapper", **changes, publish_period=0.2)
    assert all(result.successful for result in results)
    assert node.pipeline.source.mount == Pose2D(0.3, 0.0, -0.5)
    assert (node.pipeline.source.tolerance, node.pipeline.sync.max_scan_wait) == (0.05, 1.5)
    assert 200_000_000 in [timer.timer_period_ns for timer in node.timers]
    before = snapshot(node.mapper)
    assert harness.set_parameters("mrf_mapper", change_scans=6)[0].successful  # the maps stay
    assert node.mapper.config.change_scans == node.mapper.rule.change_scans == 6
    assert snapshot(node.mapper) == before
    assert not node.internal_errors


BAD_VALUES = [
    ("kernel_size", 4, "not a valid step"),  # in range but even: the descriptor's step is 2
    ("kernel_size", 33, "range"),  # refused by the descriptor
    ("sigma2", -1.0, "range"),
    ("kernel_mode", "bogus", "kernel_mode must be one of"),
    ("free_thresh", 0.9, "free_thresh"),  # above occupied_thresh: refused by OutputConfig
    ("output_mode", "raw", "output_mode must be one of"),
    ("resolution", 0.2, "resolution is read-only: set it at start"),
    ("map_frame", "", "map_frame is read-only: set it at start"),
    ("foxglove_port", 8765, "foxglove_port is read-only: set it at start"),
    ("sigma2", 1, "type"),  # an integer for a double
    ("change_scans", 101, "range"),
]


@pytest.mark.dds
def test_bad_values_are_refused_and_change_nothing(launch: Launcher) -> None:
    node, harness, _, _ = mapped_node(launch, count=6)
    for name, value, reason in BAD_VALUES:
        before, old = snapshot(node.mapper), node.get_parameter(name).value
        (result,) = harness.set_parameters("mrf_mapper", **{name: value})
        assert not result.successful and reason in result.reason, (name, value, result.reason)
        assert node.get_parameter(name).value == old, name
        assert snapshot(node.mapper) == before, name
    assert node.mapper.config == params.mapper_config(settings())
    # A set with one bad value among good ones changes none of them.
    result = harness.call(
        SetParametersAtomically,
        "/mrf_mapper/set_parameters_atomically",
        SetParametersAtomically.Request(
            parameters=[
                Parameter("sigma2", value=2.0).to_parameter_msg(),
                Parameter("free_thresh", value=0.9).to_parameter_msg(),  # above occupied_thresh
            ]
        ),
    ).result
    assert not result.successful and "free_thresh" in result.reason
    assert node.get_parameter("sigma2").value == 0.25 and node.mapper.config.filter.sigma2 == 0.25
    assert snapshot(node.mapper) == before
    # map_frame is read-only at run time: its own value is accepted (ros2 param load), any
    # other refused, an empty one too (at start an empty one exits 2: test_node_process)
    assert node._validate_parameters([Parameter("map_frame", value="map")]).successful
    for other in ("", "/", "world"):
        result = node._validate_parameters([Parameter("map_frame", value=other)])
        assert not result.successful and result.reason == "map_frame is read-only: set it at start", other
    assert node.pipeline.map_frame == node.get_parameter("map_frame").value == "map"
    assert not node.internal_errors
