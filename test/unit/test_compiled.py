"""The compiled (numba) hot path does bit for bit what the numpy reference does: the same
cells as raycast.traverse / rasterize, and the same maps from the same scans."""

import hashlib
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mrf_occupancy_ros.core import compiled
from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.filter_edge import edge_at
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine
from mrf_occupancy_ros.core.raycast import traverse
from mrf_occupancy_ros.core.sensor_model import SensorModel, beam_ends, rasterize, scan_cells
from support.examples import examples
from support.paths import REPO, TEST
from support.scans import hokuyo_like

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")

# Multiples of 1/4 put rays exactly through lattice corners and along grid lines.
dyadic = st.integers(-60, 60).map(lambda k: k / 4)
real = st.floats(-15.0, 15.0, allow_nan=False, allow_infinity=False)
coordinate = st.one_of(dyadic, real)
point = st.tuples(coordinate, coordinate)


def compiled_cells(start: np.ndarray, ends: np.ndarray, hit: np.ndarray) -> tuple[set, set]:
    """(visited, hit end cells) of the compiled kernel, as sets of global (x, y)."""
    cells = np.floor(np.vstack([ends, start[None, :]])).astype(np.int64)
    x0, y0 = cells.min(axis=0)
    width, height = cells.max(axis=0) - cells.min(axis=0) + 1
    index, occupied = compiled.scan_cells(start, ends, hit, int(x0), int(y0), int(width), int(height))
    assert np.all(np.diff(index) > 0), "ascending, each cell once"
    xy = list(zip((index % width + x0).tolist(), (index // width + y0).tolist(), strict=True))
    return set(xy), {c for c, o in zip(xy, occupied.tolist(), strict=True) if o}


@settings(max_examples=examples(quick=100, full=400), deadline=None)
@given(point, st.lists(point, min_size=1, max_size=30), st.integers(0, 2**30))
@example((0.5, 0.5), [(3.5, 3.5), (-2.5, 1.5), (0.5, -3.5)], 1)  # through corners, along a line
@example((0.0, 0.0), [(-1e-307, 50.0), (-5e-324, 1.0)], 3)  # nearly vertical from a boundary
def test_scan_cells_visit_exactly_the_cells_traverse_visits(start, ends, seed):
    start, ends = np.array(start), np.array(ends, dtype=np.float64)
    hit = np.random.default_rng(seed).random(len(ends)) < 0.7
    rays = traverse(start, ends)
    visited, hits = compiled_cells(start, ends, hit)
    assert visited == set(zip(rays.x.tolist(), rays.y.tolist(), strict=True))
    assert hits == {(rays.x[last], rays.y[last]) for last in rays.last[hit].tolist()}


@pytest.mark.parametrize("clear", [False, True])
def test_scan_cells_equal_rasterize(clear):
    model = SensorModel(clear_on_no_return=clear)
    for scan, pose in hokuyo_like(5, 20, clear):
        beams = beam_ends(scan, pose, model, 0.05)
        fast = scan_cells(beams, model, compiled)
        reference = rasterize(beams, model)
        assert fast.box == reference.box
        np.testing.assert_array_equal(fast.index, np.flatnonzero(reference.observed))
        assert fast.delta.dtype == np.float32
        assert fast.delta.tobytes() == reference.delta.reshape(-1)[fast.index].tobytes()


CONFIGS = {
    "paper3": MapperConfig(resolution=0.1),
    "clear_clamp": MapperConfig(resolution=0.1, sensor=SensorModel(clear_on_no_return=True), clamp=True),
    "paper5_scale": MapperConfig(
        resolution=0.1, filter=FilterConfig(size=5), output=OutputConfig(output_mode="scale")
    ),
    "paper7": MapperConfig(resolution=0.1, filter=FilterConfig(size=7, sigma2=1.0)),
    "raw_only": MapperConfig(resolution=0.1, filter_enabled=False),
    "gated3": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="gated")),
    "gated5": MapperConfig(resolution=0.1, filter=FilterConfig(size=5, filter_mode="gated")),
    # A 1 x 1 kernel (r = 0): one ring slot, no neighbours in the filter; the gate looks 1 out.
    "gated_point_kernel": MapperConfig(
        resolution=0.1, filter=FilterConfig("exact", sigma2=1e-4, exact_eps=0.5, filter_mode="gated")
    ),
    "gated5_scale_clamp": MapperConfig(
        resolution=0.1,
        filter=FilterConfig(size=5, filter_mode="gated"),
        output=OutputConfig(output_mode="scale"),
        clamp=True,
    ),
    "edge3": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge")),
    "edge5_scale_clamp": MapperConfig(
        resolution=0.1,
        filter=FilterConfig(size=5, filter_mode="edge"),
        output=OutputConfig(output_mode="scale"),
        clamp=True,
    ),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_compiled_and_numpy_maps_are_bit_identical(name):
    config = CONFIGS[name]
    fast, reference = OnlineMapper(config), OnlineMapper(config)
    assert fast._kernels() is compiled  # loaded by the first mapper
    reference.set_engine(Engine.NUMPY)
    for scan, pose in hokuyo_like(11, 60, config.sensor.clear_on_no_return):
        assert fast.insert_scan(scan, pose) == reference.insert_scan(scan, pose)
    assert fast.grid.box == reference.grid.box
    for layer, array in fast.grid.layers.items():
        assert array.tobytes() == reference.grid[layer].tobytes(), layer
    assert fast.observed.sum() > 10_000 and np.abs(fast.raw).max() >= 3.5  # cells seen many times
    if not config.filter_enabled:
        assert not fast.filtered.any()
    elif fast.radius:  # F is known a kernel radius beyond the observed cells
        assert fast.filtered_known.sum() > fast.observed.sum()
    else:
        assert np.array_equal(fast.filtered_known, fast.observed)


@pytest.mark.parametrize("size", [3, 5])
def test_the_compiled_edge_values_are_the_numpy_ones_bit_for_bit(size):
    """compiled.edge_values against filter_edge.edge_at at every cell of a mapped grid,
    whose layers hold walls, noise hits, free space and unobserved cells."""
    config = MapperConfig(resolution=0.1, filter=FilterConfig(size=size, filter_mode="edge"), clamp=True)
    mapper = OnlineMapper(config)
    mapper.set_engine(Engine.NUMPY)
    for scan, pose in hokuyo_like(11, 60, config.sensor.clear_on_no_return):
        mapper.insert_scan(scan, pose)
    raw, filtered = (mapper.grid[name].reshape(-1) for name in ("raw", "filtered"))
    observed = mapper.observed.reshape(-1)
    width, gate = mapper.grid["raw"].shape[1], mapper.rule.gate
    cells = np.arange(raw.size)
    fast = compiled.edge_values(cells, raw, filtered, raw.view(np.uint32), width, mapper.kernel, tuple(gate))
    reference = edge_at(cells, raw, filtered, observed, width, gate, mapper.kernel)
    assert fast.dtype == reference.dtype == np.float32
    assert fast.tobytes() == reference.tobytes()
    published = fast[observed]  # every branch of the rule is taken
    assert (published > gate.occupied_above).sum() > 100 and (published < 0).sum() > 1000


def test_without_the_filter_only_the_raw_map_is_kept():
    scans = hokuyo_like(2, 30, False)
    with_filter = OnlineMapper(MapperConfig(resolution=0.1))
    raw_only = OnlineMapper(MapperConfig(resolution=0.1, filter_enabled=False))
    for scan, pose in scans:
        with_filter.insert_scan(scan, pose)
        raw_only.insert_scan(scan, pose)
    assert raw_only.grid.box == with_filter.grid.box
    for layer in ("raw", "observed", "raw_values"):
        np.testing.assert_array_equal(getattr(raw_only, layer), getattr(with_filter, layer), err_msg=layer)
    assert not raw_only.filtered.any() and not raw_only.filtered_known.any()
    assert (raw_only.filtered_values == -1).all()
    raw_only.set_filter(FilterConfig(size=5))  # the kernel is stored, F stays empty
    assert raw_only.radius == 2 and not raw_only.filtered.any()


@settings(max_examples=examples(quick=50, full=200), deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(0, 240), st.integers(0, 70)), max_size=12))
@example([(0, 0, 63), (1, 127, 0), (2, 200, 40)])  # a whole word, a run ending at a word's last bit
@example([(2, 240, 70), (0, 64, 63), (1, 128, 63)])  # up to bit 310; runs joined across words
def test_row_bitmaps_mark_and_find_the_runs_of_columns(ranges):
    """The target-column bitmaps of the filter: ranges set in three ring slots across word
    boundaries; the runs _target_runs finds are exactly the union of the ranges, ascending,
    and the oldest slot is cleared."""
    spans = np.zeros((3, 5), dtype=np.uint64)  # 320 columns, the last bits always clear
    expected = np.zeros(320, dtype=bool)
    for slot, low, length in ranges:
        compiled._mark_range(spans[slot], low, low + length)
        expected[low : low + length + 1] = True
    kept = spans[[0, 2]].copy()
    runs = np.empty((162, 2), dtype=np.int64)
    count = compiled._target_runs(spans, 1, runs)
    found, previous_stop = np.zeros(320, dtype=bool), -1
    for start, stop in runs[:count].tolist():
        assert previous_stop < start < stop, "ascending, apart (maximal), not empty"
        found[start:stop], previous_stop = True, stop
    np.testing.assert_array_equal(found, expected)
    assert not spans[1].any() and np.array_equal(spans[[0, 2]], kept)


def test_the_kernels_also_run_as_plain_python():
    """NUMBA_DISABLE_JIT=1 (numba's debugging mode) runs the same kernels as Python: the
    intrinsics have plain-Python twins, and the maps are the compiled ones."""
    script = (
        "import hashlib, sys; sys.path[:0] = sys.argv[1:]; from support.scans import hokuyo_like\n"
        "from mrf_occupancy_ros.core.mapper import OnlineMapper\n"
        "from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig\n"
        "mapper = OnlineMapper(MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode='gated')))\n"
        "for scan, pose in hokuyo_like(3, 3, True): mapper.insert_scan(scan, pose)\n"
        "print(hashlib.sha256(b''.join(a.tobytes() for a in mapper.grid.layers.values())).hexdigest())\n"
    )
    environment = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    plain = subprocess.run(
        [sys.executable, "-c", script, str(TEST), str(REPO)],
        env=environment,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert plain.returncode == 0, plain.stderr
    compiled_mapper = OnlineMapper(MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="gated")))
    for scan, pose in hokuyo_like(3, 3, True):
        compiled_mapper.insert_scan(scan, pose)
    layers = b"".join(array.tobytes() for array in compiled_mapper.grid.layers.values())
    assert plain.stdout.strip() == hashlib.sha256(layers).hexdigest()


def test_a_mapper_may_move_from_the_numpy_engine_to_the_kernels_between_scans():
    """What a node or replay does while numba loads in the background (engine.py)."""
    config = CONFIGS["gated5_scale_clamp"]
    moving, reference = OnlineMapper(config), OnlineMapper(replace(config, engine=Engine.NUMPY))
    for k, (scan, pose) in enumerate(hokuyo_like(12, 30, config.sensor.clear_on_no_return)):
        moving.set_engine(
            Engine.NUMBA if k >= 15 else Engine.NUMPY
        )  # the kernels are ready from the 16th scan on
        assert moving.insert_scan(scan, pose) == reference.insert_scan(scan, pose)
    assert (moving.compiled_scans, reference.compiled_scans) == (15, 0)
    for layer, array in moving.grid.layers.items():
        assert array.tobytes() == reference.grid[layer].tobytes(), layer
