"""Held-out beam agreement on maps with known answers, and the held-out split of a replay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import plan_bag
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.evaluation.heldout import HeldOutScan, beam_agreement, held_out_beams
from mrf_occupancy_ros.files.params import load_params_file
from support.paths import BAGS

RESOLUTION = 0.1
WALL_COLUMN = 20  # the wall's cells: x in [2.0, 2.1) m


def wall_scans() -> list[HeldOutScan]:
    """A laser at (0.05, 1.05) seeing the wall x = 2.0 m ahead, 21 beams over +-0.4 rad."""
    angles = np.linspace(-0.4, 0.4, 21)
    ranges = (2.0 + 0.05 - 0.05) / np.cos(angles) + 0.02  # 2 cm into the wall's first cell
    scan = LaserScan(ranges.astype(np.float32), -0.4, 0.4, 0.04, 0.1, 10.0)
    return [HeldOutScan(scan, Pose2D(0.05 - 0.05, 1.05, 0.0))]


def wall_map(first: int = WALL_COLUMN, last: int = WALL_COLUMN, wall: int = 100) -> np.ndarray:
    """30 x 30 cells from the world origin: free, with columns first..last set to ``wall``."""
    values = np.zeros((30, 30), dtype=np.int8)
    values[:, first : last + 1] = wall
    return values


def agreement(values: np.ndarray):
    beams = held_out_beams(wall_scans(), RESOLUTION)
    return beam_agreement(values, (0.0, 0.0), RESOLUTION, beams)


def test_a_map_that_is_the_world_agrees_with_every_beam():
    exact = agreement(wall_map())
    assert exact.beams == 21 and exact.crossed_cells > 21 * 15
    assert (exact.hit_rate, exact.hit_rate_slack, exact.blocked_rate, exact.unknown_rate) == (
        1.0,
        1.0,
        0.0,
        0.0,
    )
    assert exact.brier == 0.0 and exact.log_loss == pytest.approx(-math.log(1 - 0.005))


def test_a_wall_drawn_thick_raises_the_blocked_rate():
    # the two cells before each end cell are not asked (END_TOLERANCE), so a wall one cell
    # thicker toward the robot is not blocking; two cells thicker is, a little (oblique
    # beams cross the extra columns earlier); four cells thicker is, clearly
    assert agreement(wall_map(WALL_COLUMN - 1)).blocked_rate == 0.0
    two_cells_thicker = agreement(wall_map(WALL_COLUMN - 2))
    thick = agreement(wall_map(WALL_COLUMN - 4))
    assert 0.0 < two_cells_thicker.blocked_rate < 0.03 < 0.1 < thick.blocked_rate
    assert thick.hit_rate == 1.0
    assert thick.brier > 0.0 and thick.log_loss > agreement(wall_map()).log_loss


def test_an_eroded_wall_lowers_the_hit_rate():
    eroded = agreement(wall_map(wall=0))
    assert eroded.hit_rate == 0.0 and eroded.hit_rate_slack == 0.0 and eroded.blocked_rate == 0.0
    shifted = agreement(wall_map(WALL_COLUMN + 1, WALL_COLUMN + 1))  # one cell too deep: slack forgives it
    assert shifted.hit_rate < 0.5 and shifted.hit_rate_slack == 1.0
    unknown = agreement(wall_map(wall=-1))
    assert unknown.hit_rate == 0.0 and unknown.brier == pytest.approx(
        0.25 * 21 / (21 + unknown.crossed_cells)
    )


def test_unknown_crossed_cells_are_counted_and_outside_the_map_is_unknown():
    values = wall_map()
    values[:, :10] = -1
    half = agreement(values)
    assert 0.4 < half.unknown_rate < 0.6 and half.blocked_rate == 0.0
    assert agreement(wall_map()[:, :15]).hit_rate == 0.0  # the wall lies outside this map


def test_returns_at_range_max_and_beyond_max_range_are_not_asked():
    (item,) = wall_scans()
    ranges = item.scan.ranges.copy()
    ranges[:5] = np.inf
    ranges[5:10] = item.scan.range_max
    scan = LaserScan(ranges, item.scan.angle_min, item.scan.angle_max, item.scan.angle_increment, 0.1, 10.0)
    assert held_out_beams([HeldOutScan(scan, item.pose)], RESOLUTION).end_cells.shape == (11, 2)
    assert held_out_beams([HeldOutScan(scan, item.pose)], RESOLUTION, max_range=1.0).end_cells.shape == (0, 2)


def test_a_replay_keeps_every_tenth_scan_out_of_the_map():
    values = load_params_file(BAGS / "office_params.yaml")
    plan = plan_bag(BAGS / "office")
    whole = map_bags([plan], values)
    split = map_bags([plan], values, holdout_every=10)
    assert len(split.held_out) == 52 and not whole.held_out
    assert np.count_nonzero(split.mapper.raw != 0) < np.count_nonzero(whole.mapper.raw != 0)
    beams = held_out_beams(split.held_out, split.mapper.resolution)
    mapper = split.mapper
    raw = beam_agreement(mapper.raw_values, mapper.origin, mapper.resolution, beams)
    assert raw.beams > 10_000 and raw.hit_rate > 0.5 and raw.blocked_rate < 0.02
    # the map that saw the held-out scans too agrees better with them (it is not held out)
    seen = beam_agreement(whole.mapper.raw_values, whole.mapper.origin, whole.mapper.resolution, beams)
    assert seen.hit_rate >= raw.hit_rate


def test_the_sensor_study_ranks_settings_by_the_edge_maps_held_out_log_loss():
    from tools.heldout_maps import table
    from tools.sensor_study import GRID, markdown

    def maps(raw: float, edge: float) -> dict[str, dict[str, float]]:
        row = {
            "hit_rate": 0.5,
            "hit_rate_slack": 0.9,
            "blocked_rate": 0.01,
            "unknown_rate": 0.0,
            "brier": 0.1,
        }
        return {"raw": row | {"log_loss": raw}, "edge": row | {"log_loss": edge, "hit_rate": 0.6}}

    results = {"a": {"log": maps(0.05, 0.07)}, "b": {"log": maps(0.09, 0.04)}}
    rows = [line for line in markdown(results, ("edge",)).splitlines() if line.startswith("| ")]
    assert [row.split(" | ")[0] for row in rows[1:]] == ["| b", "| a"]  # by edge, not raw
    lines = table({"log": maps(0.05, 0.04)}, ("raw", "edge"))
    assert lines[2].endswith("|  |") and lines[3].endswith("| yes |")  # edge: hit up, log-loss down
    assert len(GRID) == 26 and len({setting.label for setting in GRID}) == 26
