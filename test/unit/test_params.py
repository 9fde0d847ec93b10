"""The parameter table, ROS 2 params files, and the core configuration built from them."""

import math

import pytest

from mrf_occupancy_ros.core.config import FilterConfig, OutputConfig
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.errors import ParamsError
from mrf_occupancy_ros.files.params import (
    FILTER_PARAMETERS,
    NODE_NAME,
    OUTPUT_PARAMETERS,
    PARAMETERS,
    SPECS,
    defaults,
    filter_config,
    laser_offset,
    load_params_file,
    mapper_config,
    output_config,
)
from mrf_occupancy_ros.ingest.messages import POSE_TYPES


def test_every_default_passes_its_own_check_and_is_described():
    assert len(SPECS) == len(PARAMETERS), "parameter names are unique"
    for spec in PARAMETERS:
        assert spec.check(spec.default) is None, spec.name
        assert spec.description.strip(), spec.name
        assert type(spec.default) in (bool, int, float, str)
    assert set(FILTER_PARAMETERS) <= set(SPECS) and set(OUTPUT_PARAMETERS) <= set(SPECS)


def test_defaults_build_a_working_mapper():
    values = defaults()
    config = mapper_config(values)
    assert config.resolution == 0.05 and config.filter == FilterConfig() and config.output == OutputConfig()
    assert config.sensor.p_hit == 0.9 and config.sensor.p_miss == 0.1 and not config.sensor.clear_on_no_return
    assert config.max_cells == 100_000_000 and config.clamp is False
    OnlineMapper(config)
    assert laser_offset(values) == Pose2D(0.0, 0.0, 0.0)
    assert values["pose_type"] in POSE_TYPES


def test_zero_no_return_range_and_max_range_mean_unbounded():
    sensor = mapper_config(defaults()).sensor
    assert sensor.no_return_range == math.inf and sensor.max_range == math.inf
    values = {**defaults(), "no_return_range": 4.0, "max_range": 12.5, "clear_on_no_return": True}
    sensor = mapper_config(values).sensor
    assert (sensor.no_return_range, sensor.max_range, sensor.clear_on_no_return) == (4.0, 12.5, True)


def test_check_messages():
    assert "write 1.0" in SPECS["sigma2"].check(1)  # as rclpy: an INTEGER is not a DOUBLE
    assert SPECS["sigma2"].check("0.25").endswith("must be a float, got '0.25'")
    assert "must be a int" in SPECS["kernel_size"].check(3.0)
    assert "must be a int" in SPECS["kernel_size"].check(True)  # bool is not an int here
    assert "must be a bool" in SPECS["clamp"].check(1)
    assert "must be finite" in SPECS["sigma2"].check(math.nan)
    assert "must be >= 0.0001" in SPECS["sigma2"].check(0.0)
    assert "must be <= 31" in SPECS["kernel_size"].check(33)
    assert "must be one of paper, exact" in SPECS["kernel_mode"].check("gauss")
    assert SPECS["map_frame"].check("") == "map_frame must be a non-empty frame id, got ''"


def test_frame_id_parameters_refuse_empty_frames():
    # '' would take poses without a frame_id (and '/', as check_frame drops a leading '/').
    assert [spec.name for spec in PARAMETERS if spec.frame_id] == ["map_frame"]
    for empty in ("", " \t", "/", " / "):
        assert "must be a non-empty frame id" in SPECS["map_frame"].check(empty), repr(empty)
    assert SPECS["map_frame"].check("world") is None and SPECS["map_frame"].check("/map") is None
    assert SPECS["state_path"].check("") is None  # not a frame: '' = off


def write(tmp_path, text: str):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


def test_load_params_file_with_a_node_section(tmp_path):
    path = write(
        tmp_path,
        f"""
{NODE_NAME}:
  ros__parameters:
    resolution: 0.1
    kernel_size: 5
    sigma2: 1.0
    output_mode: scale
    clear_on_no_return: true
    use_sim_time: true # not ours: ignored
other_node:
  ros__parameters:
    resolution: 0.5
""",
    )
    values = load_params_file(path)
    assert values["resolution"] == 0.1 and values["kernel_size"] == 5 and values["output_mode"] == "scale"
    assert values["sigma2"] == 1.0 and type(values["sigma2"]) is float
    assert values["clear_on_no_return"] is True
    assert "use_sim_time" not in values
    changed = {"resolution", "kernel_size", "sigma2", "output_mode", "clear_on_no_return"}
    assert {k: v for k, v in values.items() if k not in changed} == {
        k: v for k, v in defaults().items() if k not in changed
    }
    assert filter_config(values) == FilterConfig(size=5, sigma2=1.0)
    assert output_config(values) == OutputConfig(output_mode="scale")


def test_load_params_file_with_a_wildcard_section_and_node_override(tmp_path):
    path = write(
        tmp_path,
        f"""
/**:
  ros__parameters:
    resolution: 0.2
    p_hit: 0.8
/{NODE_NAME}:
  ros__parameters:
    p_hit: 0.7
""",
    )
    values = load_params_file(path)
    assert values["resolution"] == 0.2 and values["p_hit"] == 0.7
    only_wildcard = write(tmp_path, "/**:\n  ros__parameters:\n    laser_x: 0.3\n    laser_yaw: -1.5\n")
    assert laser_offset(load_params_file(only_wildcard)) == Pose2D(0.3, 0.0, -1.5)


def test_empty_or_unrelated_params_files_give_the_defaults(tmp_path):
    assert load_params_file(write(tmp_path, "")) == defaults()
    assert load_params_file(write(tmp_path, "someone_else:\n  ros__parameters:\n    x: 1\n")) == defaults()
    assert load_params_file(write(tmp_path, f"{NODE_NAME}:\n  ros__parameters:\n")) == defaults()


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("resolution: fine", "resolution must be a float"),
        ("resolution: 0.0", "resolution must be >= 0.001"),
        ("kernel_size: 3.0", "kernel_size must be a int"),
        ("kernel_size: 41", "kernel_size must be <= 31"),
        ("max_cells: 0", "max_cells must be >= 1"),
        ("p_hit: 0.4", "p_hit must be >= 0.501"),
        ("sigma2: .nan", "sigma2 must be finite"),
        ("exact_eps: .inf", "exact_eps must be finite"),
        ("clamp: 1", "clamp must be a bool"),
        ("kernel_mode: median", "kernel_mode must be one of"),
        ("pose_type: geometry_msgs/msg/Pose", "pose_type must be one of"),
        ("clamp_max: -1.0", "clamp_max must be >= 1e-06"),
        ("laser_yaw: 7.0", "laser_yaw must be <= 6.28318"),
        ("map_frame: ''", "map_frame must be a non-empty frame id"),
        ("map_frame: /", "map_frame must be a non-empty frame id"),
    ],
)
def test_bad_values_raise_params_error(tmp_path, line, message):
    path = write(tmp_path, f"{NODE_NAME}:\n  ros__parameters:\n    {line}\n")
    with pytest.raises(ParamsError, match=message):
        load_params_file(path)


def test_an_even_kernel_size_is_refused_by_the_table(tmp_path):
    # The table describes kernel_size as "n_v of the paper kernel (odd)" and mrf_kernel refuses
    # an even n_v; the table's check (used for files and live parameter changes alike) should
    # refuse it too, instead of letting mapper_config return an unusable configuration.
    assert SPECS["kernel_size"].check(4) is not None
    path = write(tmp_path, f"{NODE_NAME}:\n  ros__parameters:\n    kernel_size: 4\n")
    with pytest.raises(ParamsError, match="kernel_size"):
        load_params_file(path)


def test_unreadable_params_files_raise_params_error(tmp_path):
    with pytest.raises(ParamsError, match="cannot read params file"):
        load_params_file(tmp_path / "missing.yaml")
    with pytest.raises(ParamsError, match="cannot read params file"):
        load_params_file(write(tmp_path, "a: [1, 2\n"))
    with pytest.raises(ParamsError, match="not a ROS 2 params file"):
        load_params_file(write(tmp_path, "- just\n- a list\n"))
    assert issubclass(ParamsError, ValueError)


def test_inconsistent_values_are_rejected_by_mapper_config():
    with pytest.raises(ValueError, match="free_thresh"):
        mapper_config({**defaults(), "free_thresh": 0.8, "occupied_thresh": 0.6})
    with pytest.raises(ValueError, match="clamp_min < 0 < clamp_max"):
        mapper_config({**defaults(), "clamp": True, "clamp_min": 0.5})
