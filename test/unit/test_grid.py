"""GrowingGrid and CellBox: a window of the global cell lattice that grows without moving cells."""

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core import grid as grid_module
from mrf_occupancy_ros.core.config import MapperConfig
from mrf_occupancy_ros.core.grid import CellBox, GrowingGrid, Layer
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.errors import MapCapacityError, Reason, ScanRejected

RESOLUTION = 0.25  # exact in binary, so world <-> cell arithmetic below is exact
LAYERS = {"log_odds": Layer(np.float32, 0.0), "known": Layer(np.bool_, False), "values": Layer(np.int8, -1)}


def cell_of(grid: GrowingGrid, x: float, y: float) -> tuple[int, int]:
    """Array [row, col] of the cell holding world point (x, y), from origin and resolution only."""
    ox, oy = grid.origin
    return math.floor((y - oy) / grid.resolution), math.floor((x - ox) / grid.resolution)


def box_of_world(x0: float, y0: float, x1: float, y1: float) -> CellBox:
    """Cells covering the world rectangle [x0, x1] x [y0, y1] at RESOLUTION."""
    r = RESOLUTION
    return CellBox(math.floor(x0 / r), math.floor(y0 / r), math.floor(x1 / r) + 1, math.floor(y1 / r) + 1)


def snapshot(grid: GrowingGrid) -> dict[str, np.ndarray]:
    return {name: array.copy() for name, array in grid.layers.items()}


def test_cell_box_geometry():
    box = CellBox(-2, 3, 5, 7)
    assert box.cells == 7 * 4
    assert CellBox(3, 3, 1, 5).cells == 0
    assert box.dilated(2) == CellBox(-4, 1, 7, 9)
    assert box.union(CellBox(0, -1, 9, 4)) == CellBox(-2, -1, 9, 7)
    assert box.contains(CellBox(-2, 3, 5, 7))
    assert box.contains(CellBox(0, 4, 1, 5))
    assert not box.contains(CellBox(0, 4, 6, 5))
    assert not box.contains(CellBox(-3, 4, 0, 5))


def test_new_grid_is_empty_and_validates_its_arguments():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=10_000, chunk=16)
    assert grid.shape == (0, 0)
    assert all(array.size == 0 for array in grid.layers.values())
    with pytest.raises(ValueError, match="resolution"):
        GrowingGrid(0.0, LAYERS, 100)
    with pytest.raises(ValueError, match="resolution"):
        GrowingGrid(math.nan, LAYERS, 100)
    with pytest.raises(ValueError, match="positive"):
        GrowingGrid(1.0, LAYERS, 0)


def test_layers_keep_their_dtypes_and_fill_values():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=10_000, chunk=16)
    assert grid.ensure(CellBox(0, 0, 3, 3))
    assert grid["log_odds"].dtype == np.float32
    assert grid["known"].dtype == np.bool_
    assert grid["values"].dtype == np.int8
    assert (grid["log_odds"] == 0.0).all() and not grid["known"].any() and (grid["values"] == -1).all()
    # The mapper's log-odds layers are float32.
    mapper = OnlineMapper()
    assert mapper.raw.dtype == np.float32 and mapper.filtered.dtype == np.float32


def test_origin_is_the_lower_left_corner_of_cell_zero_and_row_zero_is_lowest_y():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=100_000, chunk=8)
    grid.ensure(box_of_world(-3.1, 1.2, 2.0, 4.9))
    ox, oy = grid.origin
    assert (ox, oy) == (grid.box.x0 * RESOLUTION, grid.box.y0 * RESOLUTION)
    # Chunk-aligned window that holds the request.
    assert grid.box.x0 % 8 == 0 and grid.box.y0 % 8 == 0 and grid.box.x1 % 8 == 0 and grid.box.y1 % 8 == 0
    assert grid.box.contains(box_of_world(-3.1, 1.2, 2.0, 4.9))
    # Cell [0, 0] spans [ox, ox + res) x [oy, oy + res).
    assert cell_of(grid, ox, oy) == (0, 0)
    assert cell_of(grid, ox + 0.999 * RESOLUTION, oy + 0.999 * RESOLUTION) == (0, 0)
    assert cell_of(grid, ox + RESOLUTION, oy) == (0, 1)  # +x is +column
    assert cell_of(grid, ox, oy + RESOLUTION) == (1, 0)  # +y is +row
    # Global cell (i, j) covers x in [i res, (i+1) res): slices agree with world coordinates.
    rows, cols = grid.slices(CellBox(-12, 5, -11, 6))  # the cell holding world (-2.9, 1.3)
    assert (rows.start, cols.start) == cell_of(grid, -2.9, 1.3)
    assert grid.shape == (grid.box.y1 - grid.box.y0, grid.box.x1 - grid.box.x0)


POINTS = [(-1.0, -1.0), (0.1, 0.0), (1.9, 1.3), (0.6, -0.8), (-0.7, 1.9), (0.0, 0.0)]


@pytest.mark.parametrize(
    "far",
    [(40.0, 0.5), (-40.0, 0.5), (0.5, 40.0), (0.5, -40.0), (-33.0, -27.0), (29.0, 31.0)],
    ids=["+x", "-x", "+y", "-y", "-x-y", "+x+y"],
)
def test_growth_keeps_every_cell_value_at_its_world_position(far):
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=1_000_000, chunk=16)
    grid.ensure(box_of_world(-1.0, -1.0, 2.0, 2.0))
    rng = np.random.default_rng(7)
    grid["log_odds"][...] = rng.normal(size=grid.shape).astype(np.float32)
    grid["known"][...] = rng.random(grid.shape) > 0.5
    grid["values"][...] = rng.integers(-1, 101, grid.shape).astype(np.int8)
    before = {p: {n: grid[n][cell_of(grid, *p)] for n in LAYERS} for p in POINTS}
    old_box, old_arrays = grid.box, snapshot(grid)

    assert grid.ensure(box_of_world(min(far[0], 0), min(far[1], 0), max(far[0], 0), max(far[1], 0)))
    assert grid.box.contains(old_box) and grid.box != old_box
    assert grid.box.contains(box_of_world(far[0], far[1], far[0], far[1]))
    for point, values in before.items():
        for name, value in values.items():
            assert grid[name][cell_of(grid, *point)] == value, (point, name)
    # The whole old window is copied bit for bit; every new cell holds the fill value.
    rows, cols = grid.slices(old_box)
    for name, spec in LAYERS.items():
        np.testing.assert_array_equal(grid[name][rows, cols], old_arrays[name])
        outside = np.ones(grid.shape, dtype=bool)
        outside[rows, cols] = False
        assert (grid[name][outside] == spec.fill).all()


def test_growth_for_a_window_the_grid_is_due_to_grow_to_pads_that_window():
    """growth_for from a window the grid will have once queued growth is done (scan_queue),
    not from the grid's own."""
    due, grown = (GrowingGrid(RESOLUTION, LAYERS, max_cells=1_000_000, chunk=16) for _ in range(2))
    for grid in (due, grown):
        grid.ensure(CellBox(0, 0, 40, 30))
    target = grown.growth_for(CellBox(-50, 10, 20, 90))
    assert target is not None and target.contains(CellBox(-50, 0, 40, 90))
    grown.grow_to(target)
    assert grown.box == target
    assert due.growth_for(CellBox(-40, 20, 0, 80)) is not None
    assert due.growth_for(CellBox(-40, 20, 0, 80), target) is None
    assert due.growth_for(CellBox(-50, 10, 20, 300), target) == grown.growth_for(CellBox(-50, 10, 20, 300))


def test_growth_copies_a_zero_layer_from_its_first_to_its_last_written_row():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=1_000_000, chunk=16)
    grid.ensure(CellBox(0, 0, 40, 30))
    grid["log_odds"][11:14, 5:9] = 1.5  # rows 11-13 written, the rest zero
    grid["values"][...] = 7
    old_box, old = grid.box, snapshot(grid)
    assert grid.ensure(CellBox(-20, -20, 40, 30))
    rows, cols = grid.slices(old_box)
    for name in LAYERS:
        np.testing.assert_array_equal(grid[name][rows, cols], old[name], err_msg=name)
    assert not grid["known"].any() and grid["log_odds"].sum() == 1.5 * 12
    assert (grid["values"] == 7).sum() == old_box.cells and (
        grid["values"] == -1
    ).sum() == grid.box.cells - old_box.cells


def test_ensure_is_a_no_op_for_a_box_already_inside():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=100_000, chunk=16)
    assert grid.ensure(CellBox(0, 0, 10, 10))
    arrays = {name: array for name, array in grid.layers.items()}
    assert not grid.ensure(CellBox(2, 3, 9, 9))
    assert grid.growth_for(CellBox(2, 3, 9, 9)) is None
    assert all(grid.layers[name] is arrays[name] for name in arrays)


def test_driving_away_reallocates_only_logarithmically_often():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=10_000_000, chunk=16)
    growths = sum(grid.ensure(CellBox(x, 0, x + 10, 10)) for x in range(0, 20_000, 5))
    assert grid.box.contains(CellBox(0, 0, 20_005, 10))
    assert growths < 40


def test_a_box_beyond_max_cells_is_refused_and_nothing_changes():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=4096, chunk=16)
    grid.ensure(CellBox(0, 0, 32, 32))
    grid["log_odds"][3, 4] = 1.5
    box, arrays = grid.box, snapshot(grid)
    with pytest.raises(MapCapacityError, match="max_cells is 4096"):
        grid.ensure(CellBox(100, 100, 101, 101))
    assert grid.box == box
    for name, array in arrays.items():
        np.testing.assert_array_equal(grid[name], array)
    # A request that fits only without the generous padding gets exactly what it needs.
    assert grid.ensure(CellBox(0, 0, 64, 64))
    assert grid.shape == (64, 64)
    assert grid["log_odds"][3, 4] == np.float32(1.5)


def test_first_box_beyond_max_cells_allocates_nothing():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=99)
    with pytest.raises(MapCapacityError):
        grid.ensure(CellBox(0, 0, 10, 10))
    assert grid.shape == (0, 0) and grid.nbytes == 0


def test_clear_resets_values_and_keeps_the_window():
    grid = GrowingGrid(RESOLUTION, LAYERS, max_cells=10_000, chunk=16)
    grid.ensure(CellBox(0, 0, 5, 5))
    grid["log_odds"][...] = 2.0
    grid["known"][...] = True
    grid["values"][...] = 100
    box = grid.box
    grid.clear()
    assert grid.box == box
    assert (grid["log_odds"] == 0).all() and not grid["known"].any() and (grid["values"] == -1).all()


def one_beam(range_m: float) -> LaserScan:
    return LaserScan(np.array([range_m]), 0.0, 0.0, 0.01, 0.0, 1000.0)


def all_layers(mapper: OnlineMapper) -> dict[str, np.ndarray]:
    return {name: array.copy() for name, array in mapper.grid.layers.items()}


def test_scan_that_would_exceed_max_cells_is_rejected_and_the_map_is_unchanged():
    config = MapperConfig(resolution=0.1, max_cells=64 * 64, grow_chunk=16)
    mapper = OnlineMapper(config)
    mapper.insert_scan(one_beam(2.0), Pose2D(1.0, 1.0, 0.0))
    before, shape, origin, revision = all_layers(mapper), mapper.shape, mapper.origin, mapper.revision
    assert shape[0] * shape[1] <= config.max_cells
    for far in (Pose2D(50.0, 1.0, 0.0), Pose2D(1.0, -50.0, 0.0)):
        with pytest.raises(ScanRejected) as rejected:
            mapper.insert_scan(one_beam(2.0), far)
        assert rejected.value.reason == Reason.MAP_TOO_LARGE
    with pytest.raises(ScanRejected) as rejected:
        mapper.insert_scan(one_beam(30.0), Pose2D(1.0, 1.0, math.pi / 4))
    assert rejected.value.reason == Reason.MAP_TOO_LARGE
    assert (mapper.shape, mapper.origin, mapper.revision) == (shape, origin, revision)
    for name, array in before.items():
        np.testing.assert_array_equal(mapper.grid[name], array, err_msg=name)


def test_first_scan_beyond_max_cells_allocates_nothing():
    mapper = OnlineMapper(MapperConfig(resolution=0.01, max_cells=1000))
    with pytest.raises(ScanRejected) as rejected:
        mapper.insert_scan(one_beam(5.0), Pose2D(0.0, 0.0, 0.7))
    assert rejected.value.reason == Reason.MAP_TOO_LARGE
    assert mapper.shape == (0, 0) and mapper.grid.nbytes == 0 and mapper.revision == 0


def test_the_written_rows_are_found_from_both_ends_as_a_full_scan_finds_them(monkeypatch):
    """First and last row holding a non-zero byte (a -0.0 counts: growth copies bits),
    read a block at a time from each end, equal a scan of every row, whatever the block."""
    rng = np.random.default_rng(11)
    for _ in range(500):
        rows, cols = int(rng.integers(1, 50)), int(rng.integers(1, 30))
        layer = np.zeros((rows, cols), dtype=rng.choice([np.float32, np.bool_, np.uint8]))
        for _ in range(int(rng.integers(0, 4))):
            layer[rng.integers(0, rows), rng.integers(0, cols)] = 1
        if layer.dtype == np.float32 and rng.random() < 0.2:
            layer[rng.integers(0, rows), 0] = -0.0
        used = np.flatnonzero(layer.view(np.uint8).reshape(rows, -1).any(axis=1))
        expected = (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
        monkeypatch.setattr(grid_module, "WRITTEN_ROWS_BLOCK", int(rng.integers(1, 150)))
        assert grid_module._written_rows(layer, 0) == expected
    assert grid_module._written_rows(np.full((4, 3), -1, dtype=np.int8), -1) == (0, 4)
