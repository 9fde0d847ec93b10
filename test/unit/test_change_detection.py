"""Change detection (change_scans): a cell whose last N observations all contradicted the map
forgets its past, whatever its history; both engines bit for bit, F follows every change of L."""

import math
from dataclasses import replace

import numpy as np
import pytest

from mrf_occupancy_ros.core import compiled
from mrf_occupancy_ros.core.cell_update import UpdateRule, changed_sum, in_front_of_structure, near_hits
from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.grid import CellBox
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.core.sensor_model import ScanCells, SensorModel
from mrf_occupancy_ros.files.state import load_state, save_state
from support.scans import hokuyo_like

L_OCC, L_FREE = np.float32(math.log(9.0)), np.float32(-math.log(9.0))


def rule(change_scans: int, clamp: bool = False) -> UpdateRule:
    config = MapperConfig(change_scans=change_scans, clamp=clamp, clamp_min=-2.0, clamp_max=3.5)
    return UpdateRule.of(config, config.filter.kernel())


def one_cell(delta: np.float32) -> ScanCells:
    """A scan observing the single cell of a 1 x 1 box."""
    return ScanCells(CellBox(0, 0, 1, 1), np.array([0]), np.array([delta], dtype=np.float32))


def observe(raw: float, count: int, deltas: list, change_scans: int) -> tuple[float, int, int]:
    """(L, count, cells forgotten) after the updates ``deltas`` of one cell."""
    old, counts, forgotten = np.array([raw], dtype=np.float32), np.array([count], dtype=np.uint8), 0
    for delta in deltas:
        new, applied, changed = changed_sum(old, one_cell(delta), counts, rule(change_scans))
        # What is filtered is what L received (to float32 rounding of the old value).
        assert abs(new[0] - (old[0] + applied[0])) <= 1e-6 * max(1.0, abs(float(old[0])))
        old, forgotten = new, forgotten + changed
    return float(old[0]), int(counts[0]), forgotten


def test_n_contradictions_in_a_row_forget_any_history():
    for history in (5.0, 500.0, 50_000.0):
        raw, count, forgotten = observe(history, 0, [L_FREE] * 3, change_scans=3)
        assert (raw, count, forgotten) == (float(np.float32(3) * L_FREE), 0, 1)
        raw, count, forgotten = observe(-history, 0, [L_OCC] * 3, change_scans=3)
        assert (raw, count, forgotten) == (float(np.float32(3) * L_OCC), 0, 1)


def test_an_agreeing_update_resets_the_count():
    raw, count, forgotten = observe(100.0, 0, [L_FREE, L_FREE, L_OCC, L_FREE, L_FREE], change_scans=3)
    assert forgotten == 0 and count == 2
    assert raw == pytest.approx(100.0 + 4 * float(L_FREE) + float(L_OCC), abs=1e-3)


def test_off_is_plain_accumulation_and_leaves_counts_alone():
    old = np.array([7.0, -3.0, 0.0], dtype=np.float32)
    cells = ScanCells(CellBox(0, 0, 3, 1), np.arange(3), np.array([L_FREE, L_OCC, L_OCC], dtype=np.float32))
    counts = np.array([4, 9, 1], dtype=np.uint8)
    new, applied, forgotten = changed_sum(old, cells, counts, rule(0))
    assert np.array_equal(new, old + cells.delta) and applied is cells.delta and forgotten == 0
    assert counts.tolist() == [4, 9, 1]


def test_clamping_applies_after_forgetting():
    _, _, forgotten = observe(-2.0, 0, [L_OCC, L_OCC], change_scans=2)
    assert forgotten == 0  # -2 + 2.2 is already positive: the second hit agrees
    old, counts = np.array([3.5], dtype=np.float32), np.array([1], dtype=np.uint8)
    new, applied, forgotten = changed_sum(old, one_cell(L_FREE), counts, rule(2, clamp=True))
    assert forgotten == 1 and new[0] == np.float32(-2.0) and applied[0] == np.float32(-5.5)


def test_a_miss_beside_a_hit_of_the_same_scan_is_no_removal():
    # Row of five cells: 0 and 2 missed, 3 hit. Cell 2 is beside the hit, cell 0 is not.
    delta = np.array([L_FREE, L_FREE, L_FREE, L_OCC, L_FREE], dtype=np.float32)
    cells = ScanCells(CellBox(0, 0, 5, 1), np.arange(5), delta)
    assert near_hits(cells, np.array([0, 2, 4])).tolist() == [False, True, True]
    old = np.full(5, 50.0, dtype=np.float32)
    counts = np.array([0, 0, 2, 0, 0], dtype=np.uint8)
    changed_sum(old, cells, counts, rule(3))
    assert counts.tolist() == [1, 1, 0, 0, 0]  # beside the hit: no removal, the run ends
    old = np.full(5, -50.0, dtype=np.float32)  # free: a far miss agrees, a near one keeps a count
    counts = np.array([2, 0, 2, 1, 0], dtype=np.uint8)
    changed_sum(old, cells, counts, rule(3))
    assert counts.tolist() == [0, 0, 2, 2, 0]


def test_a_count_kept_from_a_larger_change_scans_forgets_at_the_next_contradiction_only():
    """Counts of 5 under change_scans 3 (lowered at run time, or a state file of N = 10): a
    miss on an occupied cell forgets with L = 3 D, not 6 D; a miss beside a hit in settled
    free space keeps its count and forgets nothing."""
    assert observe(2.0, 5, [L_FREE], change_scans=3) == (float(np.float32(3) * L_FREE), 0, 1)
    delta = np.array([L_FREE, L_FREE, L_FREE, L_OCC, L_FREE], dtype=np.float32)
    cells = ScanCells(CellBox(0, 0, 5, 1), np.arange(5), delta)
    old, counts = np.full(5, -50.0, dtype=np.float32), np.array([0, 0, 5, 0, 0], dtype=np.uint8)
    new, _, forgotten = changed_sum(old, cells, counts, rule(3))
    assert forgotten == 0 and counts.tolist() == [0, 0, 5, 1, 0] and np.array_equal(new, old + delta)


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
def test_engines_agree_when_change_scans_is_lowered_in_a_run():
    maps = []
    for engine in (Engine.NUMPY, Engine.NUMBA):
        mapper = OnlineMapper(MapperConfig(change_scans=10, engine=engine))
        scans = moved_obstacle_scans(40, 20)
        for scan, pose in scans[:26]:  # six scans into the moved wall: counts of 6
            mapper.insert_scan(scan, pose)
        sixes = mapper.grid["contradictions"] == 6
        assert np.count_nonzero(sixes) > 100 and mapper.changed_cells == 0
        mapper.set_change_scans(3)
        box = mapper.grid.box
        mapper.insert_scan(*scans[26])  # the old wall's cells forget: L = 3 D, not 7 D
        assert mapper.grid.box == box
        assert np.count_nonzero(mapper.raw[sixes] == np.float32(3) * L_FREE) > 0.9 * np.count_nonzero(sixes)
        for scan, pose in scans[27:]:
            mapper.insert_scan(scan, pose)
        maps.append(mapper)
    numpy_map, numba_map = maps
    assert numpy_map.changed_cells == numba_map.changed_cells > 100
    for name in numpy_map.grid.layers:
        assert np.array_equal(numpy_map.grid[name], numba_map.grid[name]), name


def moved_obstacle_scans(count: int, moved_after: int) -> list[tuple[LaserScan, Pose2D]]:
    """A laser at the origin looking at a wall 2.5 m away across 90 degrees that is moved
    back to 4 m after ``moved_after`` scans (beams pass where it stood), with range noise."""
    rng = np.random.default_rng(3)
    angles = np.linspace(-math.pi / 4, math.pi / 4, 181)
    scans = []
    for i in range(count):
        distance = 2.5 if i < moved_after else 4.0
        ranges = (distance / np.cos(angles) + rng.normal(0.0, 0.01, angles.size)).astype(np.float32)
        scan = LaserScan(ranges, angles[0], angles[-1], angles[1] - angles[0], 0.1, 10.0)
        scans.append((scan, Pose2D(0.0, 0.0, 0.0)))
    return scans


def raw_values_at(mapper: OnlineMapper, cells: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The raw map's values at global cells (x, y)."""
    box = mapper.grid.box
    return mapper.raw_values[cells[1] - box.y0, cells[0] - box.x0]


@pytest.mark.parametrize("history", [20, 400])
def test_a_moved_wall_shows_after_change_scans_whatever_the_history(history):
    scans = moved_obstacle_scans(history + 8, history)
    mapper = OnlineMapper(MapperConfig(change_scans=4, engine=Engine.NUMPY))
    accumulated = OnlineMapper(MapperConfig(engine=Engine.NUMPY))
    for i, (scan, pose) in enumerate(scans):
        mapper.insert_scan(scan, pose)
        accumulated.insert_scan(scan, pose)
        if i == history - 1:
            rows, cols = np.nonzero(mapper.raw_values == 100)
            old_wall = (cols + mapper.grid.box.x0, rows + mapper.grid.box.y0)
            assert rows.size > 100
        if i == history + 2:  # the 3rd scan of the moved wall: the old one still stands
            assert np.count_nonzero(raw_values_at(mapper, old_wall) == 100) > 0.9 * rows.size
        if i == history + 3:  # the 4th: gone
            assert np.count_nonzero(raw_values_at(mapper, old_wall) == 0) > 0.9 * rows.size
    assert mapper.changed_cells > 0.9 * rows.size
    if history == 400:  # without detection the old wall stands 8 scans on
        assert np.count_nonzero(raw_values_at(accumulated, old_wall) == 100) > 0.9 * rows.size


@pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("filter_mode", ["linear", "gated", "edge"])
@pytest.mark.parametrize("clamp", [False, True])
def test_engines_agree_bit_for_bit(filter_mode, clamp):
    scans = hokuyo_like(11, 40) + [(scan, Pose2D(0.0, 0.0, 0.0)) for scan, _ in hokuyo_like(12, 30)]
    maps = []
    for engine in (Engine.NUMPY, Engine.NUMBA):
        config = MapperConfig(
            sensor=SensorModel(0.8, 0.3), filter=FilterConfig(filter_mode=filter_mode), clamp=clamp,
            change_scans=2, engine=engine,
        )  # fmt: skip
        mapper = OnlineMapper(config)
        for scan, pose in scans:
            mapper.insert_scan(scan, pose)
        maps.append(mapper)
    numpy_map, numba_map = maps
    assert numba_map.compiled_scans == len(scans) and numpy_map.changed_cells > 100
    assert numpy_map.changed_cells == numba_map.changed_cells
    for name in numpy_map.grid.layers:
        assert np.array_equal(numpy_map.grid[name], numba_map.grid[name]), name


@pytest.mark.parametrize("kernel", [FilterConfig(), FilterConfig(kernel_mode="exact", sigma2=2.0)])
def test_the_filtered_map_stays_the_filter_of_the_raw_one(kernel):
    """Sparse (3 x 3) and dense (FFT, the exact kernel) paths: F == v_n (*) L."""
    mapper = OnlineMapper(MapperConfig(filter=kernel, change_scans=2, engine=Engine.NUMPY))
    scans = [(scan, Pose2D(0.0, 0.0, 0.0)) for scan, _ in hokuyo_like(5, 30)]
    for scan, pose in scans:
        mapper.insert_scan(scan, pose)
    assert mapper.changed_cells > 100
    batch = filter_map(mapper.raw, mapper.kernel)
    assert np.allclose(mapper.filtered, batch, atol=1e-3 * max(1.0, float(np.abs(mapper.raw).max())))


def test_set_change_scans_takes_effect_and_restarts_counts():
    mapper = OnlineMapper(MapperConfig(change_scans=5, engine=Engine.NUMPY))
    for scan, pose in moved_obstacle_scans(30, 20)[:23]:
        mapper.insert_scan(scan, pose)
    assert mapper.grid["contradictions"].max() == 3
    raw = mapper.raw.copy()
    mapper.set_change_scans(7)
    assert mapper.grid["contradictions"].max() == 3 and np.array_equal(mapper.raw, raw)
    mapper.set_change_scans(0)
    assert mapper.grid["contradictions"].max() == 0 and mapper.rule.change_scans == 0
    with pytest.raises(ValueError, match="change_scans"):
        mapper.set_change_scans(101)
    assert mapper.config.change_scans == 0


def test_a_restarted_mapper_continues_bit_for_bit(tmp_path):
    config = MapperConfig(change_scans=4, engine=Engine.NUMPY)
    scans = moved_obstacle_scans(40, 20)
    straight = OnlineMapper(config)
    for scan, pose in scans:
        straight.insert_scan(scan, pose)
    first = OnlineMapper(config)
    for scan, pose in scans[:22]:  # in the middle of a run of contradictions
        first.insert_scan(scan, pose)
    assert first.grid["contradictions"].max() > 0
    save_state(tmp_path / "state.mrf", first)
    restarted = load_state(tmp_path / "state.mrf", config)
    for scan, pose in scans[22:]:
        restarted.insert_scan(scan, pose)
    box = straight.grid.box
    assert restarted.grid.box == box and straight.changed_cells > 0
    for name in straight.grid.layers:
        assert np.array_equal(restarted.grid[name], straight.grid[name]), name


def test_detection_makes_maps_order_dependent():
    assert MapperConfig().additive
    assert not MapperConfig(change_scans=3).additive and not MapperConfig(clamp=True).additive
    with pytest.raises(ValueError, match="change_scans"):
        replace(MapperConfig(), change_scans=-1)


def test_a_hit_in_front_of_standing_structure_is_no_new_obstacle():
    """Laser at the origin, a row of cells along +x: a hit at x = 5 in settled free space
    with an occupied cell behind it (x = 6) is a wall seen a cell nearer; with free space
    behind it, or in a cell forgotten lately (not settled), it counts."""
    box = CellBox(0, 0, 8, 1)
    cells = ScanCells(box, np.array([5]), np.array([L_OCC], dtype=np.float32), np.array([0.5, 0.5]))
    config = MapperConfig(change_scans=3)
    settled = UpdateRule.of(config, config.filter.kernel()).settled_free
    assert settled == np.float32(2 * 3 * L_FREE)
    raw = np.zeros((1, 8), dtype=np.float32)
    raw[0, 5], raw[0, 6] = -40.0, 30.0
    assert in_front_of_structure(cells, raw, box, settled).tolist() == [True]
    raw[0, 6] = -10.0  # free behind: a new obstacle
    assert in_front_of_structure(cells, raw, box, settled).tolist() == [False]
    raw[0, 5], raw[0, 6] = float(3 * L_FREE), 30.0  # forgotten lately: not settled
    assert in_front_of_structure(cells, raw, box, settled).tolist() == [False]
    no_origin = ScanCells(box, cells.index, cells.delta)
    assert in_front_of_structure(no_origin, raw, box, settled).tolist() == [False]
    old, counts = np.array([-40.0], dtype=np.float32), np.array([2], dtype=np.uint8)
    changed_sum(old, cells, counts, rule(3), np.array([True]))
    assert counts[0] == 0  # no contradiction: the run ends
    new, _, forgotten = changed_sum(old, cells, np.array([2], dtype=np.uint8), rule(3), np.array([False]))
    assert forgotten == 1 and new[0] == np.float32(3) * L_OCC  # the third hit in a row
