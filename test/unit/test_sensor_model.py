"""The inverse sensor model: which cells one scan makes free or occupied (REP 117 readings)."""

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core.config import MapperConfig
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.core.sensor_model import SensorModel, beam_ends, rasterize

L_OCC = math.log(0.9 / 0.1)  # natural log; the paper's 3.17 is the same p in base 2
L_FREE = math.log(0.1 / 0.9)


def scan_of(ranges, angle_min=0.0, increment=0.01, range_min=0.1, range_max=30.0) -> LaserScan:
    ranges = np.asarray(ranges, dtype=np.float32)
    return LaserScan(
        ranges, angle_min, angle_min + increment * (ranges.size - 1), increment, range_min, range_max
    )


def mapper_for(resolution=1.0, **sensor) -> OnlineMapper:
    return OnlineMapper(MapperConfig(resolution=resolution, sensor=SensorModel(**sensor)))


def raw_at(mapper: OnlineMapper, x: float, y: float) -> float:
    """Raw log-odds of the cell holding world point (x, y); 0 for a cell outside the map."""
    col = math.floor((x - mapper.origin[0]) / mapper.resolution)
    row = math.floor((y - mapper.origin[1]) / mapper.resolution)
    if not (0 <= row < mapper.shape[0] and 0 <= col < mapper.shape[1]):
        return 0.0
    return float(mapper.raw[row, col])


def row_profile(mapper: OnlineMapper, y: float, x_cells: range) -> list[float]:
    """Raw log-odds of cells x = i + 0.5 (i in x_cells) on the row through y (resolution 1)."""
    return [raw_at(mapper, i + 0.5, y) for i in x_cells]


F, H = float(np.float32(L_FREE)), float(np.float32(L_OCC))  # free, hit: as float32 stores them


def test_log_odds_of_the_model_are_logits_of_its_probabilities():
    model = SensorModel()
    assert model.l_occ == pytest.approx(L_OCC, rel=1e-15)
    assert model.l_free == pytest.approx(L_FREE, rel=1e-15)
    assert model.l_occ / math.log(2) == pytest.approx(3.17, abs=0.005)  # the paper's value
    other = SensorModel(p_hit=0.7, p_miss=0.4)
    assert other.l_occ == pytest.approx(math.log(0.7 / 0.3))
    assert other.l_free == pytest.approx(math.log(0.4 / 0.6))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"p_hit": 0.5},
        {"p_hit": 1.0},
        {"p_miss": 0.5},
        {"p_miss": 0.0},
        {"no_return_range": 0.0},
        {"max_range": -1.0},
        {"max_range": math.nan},
    ],
)
def test_bad_model_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        SensorModel(**kwargs)


def test_cells_before_the_endpoint_are_free_and_the_endpoint_is_occupied():
    mapper = mapper_for()
    result = mapper.insert_scan(scan_of([3.0]), Pose2D(0.5, 0.5, 0.0))
    assert row_profile(mapper, 0.5, range(-2, 7)) == [0, 0, F, F, F, H, 0, 0, 0]
    assert result.observed_cells == 4
    assert mapper.observed.sum() == 4


def test_beam_direction_follows_yaw_and_beam_angle():
    mapper = mapper_for()
    # Beam 2 of a scan from -pi/2 in pi/4 steps points along the laser's heading: yaw = pi/2
    # makes it point straight up (+y).
    ranges = np.array([math.nan, math.nan, 2.0, math.nan], np.float32)
    scan = LaserScan(ranges, -math.pi / 2, math.pi / 4, math.pi / 4, 0.1, 10.0)
    mapper.insert_scan(scan, Pose2D(-3.5, -0.5, math.pi / 2))
    assert [raw_at(mapper, -3.5, y + 0.5) for y in range(-2, 3)] == [0, F, F, H, 0]
    mapper = mapper_for()
    mapper.insert_scan(scan_of([2.0]), Pose2D(0.5, 0.5, math.pi))  # pointing -x
    assert row_profile(mapper, 0.5, range(-3, 2)) == [0, H, F, F, 0]


def test_fine_resolution_endpoint_cell():
    mapper = mapper_for(resolution=0.05)
    mapper.insert_scan(scan_of([1.0]), Pose2D(0.025, 0.025, 0.0))  # ends at x = 1.025: cell 20
    values = [raw_at(mapper, 0.05 * i + 0.025, 0.025) for i in range(-1, 23)]
    assert values == [0.0] + [F] * 20 + [H] + [0.0, 0.0]


def test_a_cell_another_beam_ends_in_gets_l_occ_exactly_once():
    mapper = mapper_for()
    # Beam 0 ends in cell (2, 0); beam 1, 0.01 rad higher, passes through it to x = 5.5.
    mapper.insert_scan(scan_of([2.0, 5.0]), Pose2D(0.5, 0.5, 0.0))
    assert row_profile(mapper, 0.5, range(0, 7)) == [F, F, H, F, F, H, 0]
    assert raw_at(mapper, 2.5, 0.5) == H


def test_each_cell_is_updated_at_most_once_per_scan():
    mapper = mapper_for(resolution=0.1)
    ranges = np.random.default_rng(5).uniform(0.5, 4.0, 720)
    angles = (-math.pi, 2 * math.pi / 720)
    scan = LaserScan(ranges.astype(np.float32), angles[0], angles[0] + angles[1] * 719, angles[1], 0.1, 10.0)
    mapper.insert_scan(scan, Pose2D(0.03, -0.07, 0.2))
    # The laser's own cell is crossed by all 720 beams but holds a single l_free.
    assert raw_at(mapper, 0.03, -0.07) == F
    assert set(np.unique(mapper.raw).tolist()) == {0.0, F, H}
    assert ((mapper.raw != 0) == mapper.observed).all()
    # A second identical scan adds exactly one more update per cell.
    before = mapper.raw.copy()
    mapper.insert_scan(scan, Pose2D(0.03, -0.07, 0.2))
    np.testing.assert_array_equal(mapper.raw, before * 2)


def test_rasterize_directly():
    model = SensorModel()
    beams = beam_ends(scan_of([2.0, 3.0], increment=math.pi / 2), Pose2D(0.5, 0.5, 0.0), model, 1.0)
    assert beams.count == 2 and beams.hit.tolist() == [True, True]
    update = rasterize(beams, model)
    assert (update.box.x0, update.box.y0, update.box.x1, update.box.y1) == (0, 0, 3, 4)
    assert update.delta.dtype == np.float32
    # rows = y, cols = x: beam 0 along +x, beam 1 along +y.
    expected = np.array([[F, F, H], [F, 0, 0], [F, 0, 0], [H, 0, 0]], dtype=np.float32)
    np.testing.assert_array_equal(update.delta, expected)
    np.testing.assert_array_equal(update.observed, expected != 0)


# -- REP 117 readings ----------------------------------------------------------------------

POSE = Pose2D(0.5, 0.5, 0.0)


@pytest.mark.parametrize("reading", [math.nan, -math.inf, 0.05, 0.0, -1.0])
def test_invalid_readings_are_skipped(reading):
    # NaN and -inf are errors; r < range_min (0.1) is too close to trust.
    for clear in (False, True):
        mapper = mapper_for(clear_on_no_return=clear)
        result = mapper.insert_scan(scan_of([reading]), POSE)
        assert result.observed_cells == 0 and result.changed is None
        assert mapper.shape == (0, 0) and mapper.revision == 0


def test_a_reading_at_range_min_is_a_hit():
    mapper = mapper_for()
    mapper.insert_scan(scan_of([1.0], range_min=1.0), POSE)
    assert row_profile(mapper, 0.5, range(0, 3)) == [F, H, 0]


@pytest.mark.parametrize("reading", [math.inf, 31.0, 1e9])
def test_no_return_changes_nothing_by_default(reading):
    mapper = mapper_for()
    assert SensorModel().clear_on_no_return is False
    result = mapper.insert_scan(scan_of([reading], range_max=30.0), POSE)
    assert result.observed_cells == 0 and mapper.observed.sum() == 0


@pytest.mark.parametrize("reading", [math.inf, 31.0])
def test_no_return_clears_to_no_return_range_when_enabled(reading):
    mapper = mapper_for(clear_on_no_return=True, no_return_range=4.0)
    mapper.insert_scan(scan_of([reading], range_max=30.0), POSE)  # clears to x = 4.5
    assert row_profile(mapper, 0.5, range(-1, 8)) == [0, F, F, F, F, F, 0, 0, 0]
    assert (mapper.raw <= 0).all()


def test_no_return_clearing_is_capped_by_range_max_and_max_range():
    mapper = mapper_for(clear_on_no_return=True)  # no_return_range = inf: up to range_max
    mapper.insert_scan(scan_of([math.inf], range_max=6.0), POSE)  # to x = 6.5
    assert row_profile(mapper, 0.5, range(0, 9)) == [F] * 7 + [0, 0]
    mapper = mapper_for(clear_on_no_return=True, no_return_range=20.0, max_range=2.0)
    mapper.insert_scan(scan_of([math.inf], range_max=6.0), POSE)  # to x = 2.5
    assert row_profile(mapper, 0.5, range(0, 5)) == [F, F, F, 0, 0]


def test_max_range_cuts_long_beams_without_an_endpoint():
    mapper = mapper_for(max_range=5.0)
    mapper.insert_scan(scan_of([8.0, 3.0], increment=math.pi / 2), POSE)
    # Beam 0 (+x) cleared to x = 5.5, no occupied cell; beam 1 (+y) is a normal hit at 3.
    assert row_profile(mapper, 0.5, range(0, 10)) == [F] * 6 + [0] * 4
    assert [raw_at(mapper, 0.5, y + 0.5) for y in range(0, 5)] == [F, F, F, H, 0]
    assert mapper.observed.sum() == 6 + 3


def test_mixed_scan_uses_only_the_valid_beams():
    mapper = mapper_for(clear_on_no_return=True, no_return_range=3.0)
    readings = [math.nan, 2.0, -math.inf, 0.01, math.inf, 40.0]
    inc = math.pi / 3  # beams at 0, 60, 120, 180, 240, 300 degrees
    mapper.insert_scan(scan_of(readings, increment=inc, range_max=30.0), POSE)
    occupied = np.argwhere(mapper.raw > 0)
    assert occupied.shape[0] == 1  # only beam 1 has an endpoint
    ox, oy = mapper.origin
    end = (ox + occupied[0, 1] + 0.5, oy + occupied[0, 0] + 0.5)
    assert end == (1.5, 2.5)  # 0.5 + 2 cos 60, 0.5 + 2 sin 60 = (1.5, 2.23)
