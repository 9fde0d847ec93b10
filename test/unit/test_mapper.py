"""The online mapper: L += D and F += v_n (*) D per scan equals filtering L in one pass."""

import math

import numpy as np
import pytest
import scipy.ndimage

from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.conversions import occupancy_values
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.grid import CellBox
from mrf_occupancy_ros.core.kernel import exact_kernel, mrf_kernel
from mrf_occupancy_ros.core.mapper import LAYERS, OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.core.sensor_model import SensorModel, beam_ends, rasterize

RESOLUTION = 0.1
SENSOR = SensorModel(clear_on_no_return=True, no_return_range=4.5)


def random_scans(count: int, seed: int, beams: int = 90) -> list[tuple[LaserScan, Pose2D]]:
    """Scans from a random walk (so the map grows in every direction), with some NaN,
    +inf (no return) and out-of-range readings."""
    rng = np.random.default_rng(seed)
    position = np.zeros(2)
    increment = 2 * math.pi / beams
    scans = []
    for _ in range(count):
        position += rng.normal(0.0, 0.8, 2)
        ranges = rng.uniform(0.2, 4.0, beams)
        ranges[rng.random(beams) < 0.05] = np.nan
        ranges[rng.random(beams) < 0.05] = np.inf
        ranges[rng.random(beams) < 0.03] = 7.0  # beyond range_max: no return
        scan = LaserScan(
            ranges.astype(np.float32), -math.pi, -math.pi + increment * (beams - 1), increment, 0.1, 5.0
        )
        scans.append(
            (scan, Pose2D(float(position[0]), float(position[1]), float(rng.uniform(-math.pi, math.pi))))
        )
    return scans


def run(config: MapperConfig, scans) -> tuple[OnlineMapper, int]:
    """A mapper fed ``scans`` in order, and how many times its window changed."""
    mapper = OnlineMapper(config)
    windows = set()
    for scan, pose in scans:
        mapper.insert_scan(scan, pose)
        windows.add(mapper.grid.box)
    return mapper, len(windows)


def correlate(raw: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The batch filter F = v_n (*) L in float64, zero beyond the map (independent of filtering.py)."""
    return scipy.ndimage.correlate(raw.astype(np.float64), kernel, mode="constant", cval=0.0)


def tolerance(raw: np.ndarray) -> float:
    # F is float32 and accumulated over hundreds of scans; cells seen by many scans reach
    # |L| ~ 100, where one float32 ulp is ~1e-5 and rounding adds up over updates. So the
    # bound is 1e-4 absolute for |L| <= 1 and 1e-4 relative to max |L| beyond.
    return 1e-4 * max(1.0, float(np.abs(raw).max()))


def aligned(mapper: OnlineMapper, layer: str, box: CellBox) -> np.ndarray:
    """A layer over a global cell box (never-touched value outside the mapper's window), float64."""
    out = np.full((box.y1 - box.y0, box.x1 - box.x0), float(LAYERS[layer].fill))
    own = mapper.grid.box
    inter = CellBox(max(box.x0, own.x0), max(box.y0, own.y0), min(box.x1, own.x1), min(box.y1, own.y1))
    if inter.cells:
        src_rows, src_cols = mapper.grid.slices(inter)
        dst = (slice(inter.y0 - box.y0, inter.y1 - box.y0), slice(inter.x0 - box.x0, inter.x1 - box.x0))
        out[dst] = mapper.grid[layer][src_rows, src_cols]
    return out


SCANS = random_scans(300, seed=1)


@pytest.mark.parametrize(
    "filter_config",
    [FilterConfig(), FilterConfig(size=5), FilterConfig(kernel_mode="exact", exact_eps=1e-2)],
    ids=["paper3", "paper5", "exact"],
)
def test_online_filter_equals_batch_correlation_after_many_scans(filter_config):
    config = MapperConfig(resolution=RESOLUTION, sensor=SENSOR, filter=filter_config)
    mapper, windows = run(config, SCANS)
    assert windows >= 4, "the map should have grown several times"
    raw = mapper.raw.astype(np.float64)
    assert np.abs(raw).max() > 10.0
    expected = correlate(raw, filter_config.kernel())
    np.testing.assert_allclose(mapper.filtered, expected, rtol=0, atol=tolerance(raw))
    np.testing.assert_allclose(
        mapper.filtered, filter_map(mapper.raw, mapper.kernel), rtol=0, atol=tolerance(raw)
    )
    # The kernel sums to 1 and the grid holds its whole support: sum(F) == sum(L).
    assert mapper.filtered.astype(np.float64).sum() == pytest.approx(raw.sum(), abs=1e-6 * np.abs(raw).sum())


def test_update_touches_only_the_scan_box_dilated_by_the_kernel_radius():
    mapper = OnlineMapper(MapperConfig(resolution=RESOLUTION, sensor=SENSOR, filter=FilterConfig(size=5)))
    scan, pose = SCANS[0]
    mapper.insert_scan(scan, pose)
    before = {name: array.copy() for name, array in mapper.grid.layers.items()}
    beams = beam_ends(scan, Pose2D(pose.x + 0.3, pose.y, pose.yaw), SENSOR, RESOLUTION)
    result = mapper.insert_scan(scan, Pose2D(pose.x + 0.3, pose.y, pose.yaw))
    assert result.changed == beams.box.dilated(2)
    outside = np.ones(mapper.shape, dtype=bool)
    outside[mapper.grid.slices(result.changed)] = False
    for name, array in before.items():
        np.testing.assert_array_equal(mapper.grid[name][outside], array[outside], err_msg=name)


def test_scan_order_does_not_change_the_maps_without_clamping():
    config = MapperConfig(resolution=RESOLUTION, sensor=SENSOR)
    scans = SCANS[:150]
    forward, _ = run(config, scans)
    shuffled = [scans[i] for i in np.random.default_rng(3).permutation(len(scans))]
    mixed, _ = run(config, shuffled)
    box = forward.grid.box.union(mixed.grid.box)
    for layer in ("raw", "filtered"):
        a, b = aligned(forward, layer, box), aligned(mixed, layer, box)
        np.testing.assert_allclose(a, b, rtol=0, atol=tolerance(a), err_msg=layer)
    for layer in ("raw", "filtered"):  # the same cells known (their log-odds' bits: core/known.py)
        a, b = aligned(forward, layer, box), aligned(mixed, layer, box)
        np.testing.assert_array_equal((a != 0) | np.signbit(a), (b != 0) | np.signbit(b), err_msg=layer)
    for layer in ("raw_values", "filtered_values"):
        # A cell whose log-odds lies within float rounding of a threshold may flip.
        a, b = aligned(forward, layer, box), aligned(mixed, layer, box)
        assert np.mean(a == b) > 0.9999, layer


def test_clamped_raw_map_stays_in_bounds_and_is_still_filtered_exactly():
    config = MapperConfig(resolution=RESOLUTION, sensor=SENSOR, clamp=True, clamp_min=-2.0, clamp_max=3.5)
    mapper, windows = run(config, SCANS)
    assert windows >= 4
    raw = mapper.raw.astype(np.float64)
    assert raw.min() >= -2.0 and raw.max() <= 3.5
    assert np.count_nonzero(raw == -2.0) > 100 and np.count_nonzero(raw == 3.5) > 0  # clamping engaged
    np.testing.assert_allclose(mapper.filtered, correlate(raw, mapper.kernel), rtol=0, atol=1e-4)
    assert mapper.filtered.astype(np.float64).sum() == pytest.approx(raw.sum(), abs=1e-6 * np.abs(raw).sum())


def test_clamp_requires_a_negative_minimum_and_positive_maximum():
    with pytest.raises(ValueError, match="clamp_min < 0 < clamp_max"):
        MapperConfig(clamp=True, clamp_min=0.5, clamp_max=3.5)
    MapperConfig(clamp=False, clamp_min=0.5)  # unused bounds are not checked


def test_set_filter_to_exact_and_back_recomputes_the_filtered_map():
    mapper, _ = run(MapperConfig(resolution=RESOLUTION, sensor=SENSOR), SCANS[:120])
    revision = mapper.revision
    exact = FilterConfig(kernel_mode="exact", exact_eps=1e-3)
    mapper.set_filter(exact)
    assert mapper.revision == revision + 1
    np.testing.assert_array_equal(mapper.kernel, exact_kernel(0.25, 1e-3))
    assert mapper.radius == 13 and mapper.config.filter == exact
    raw = mapper.raw.astype(np.float64)
    np.testing.assert_allclose(mapper.filtered, correlate(raw, mapper.kernel), rtol=0, atol=tolerance(raw))
    expected_known = scipy.ndimage.binary_dilation(mapper.observed, np.ones((27, 27), bool))
    np.testing.assert_array_equal(mapper.filtered_known, expected_known)
    # The online update keeps going with the new kernel.
    for scan, pose in SCANS[120:170]:
        mapper.insert_scan(scan, pose)
    raw = mapper.raw.astype(np.float64)
    np.testing.assert_allclose(mapper.filtered, correlate(raw, mapper.kernel), rtol=0, atol=tolerance(raw))
    # And back to the paper's 3 x 3.
    mapper.set_filter(FilterConfig())
    np.testing.assert_array_equal(mapper.kernel, mrf_kernel(3, 0.25))
    np.testing.assert_allclose(mapper.filtered, correlate(raw, mapper.kernel), rtol=0, atol=tolerance(raw))
    expected_known = scipy.ndimage.binary_dilation(mapper.observed, np.ones((3, 3), bool))
    np.testing.assert_array_equal(mapper.filtered_known, expected_known)
    assert_values_layers_are_fresh(mapper)


def test_bad_filter_config_changes_nothing():
    mapper, _ = run(MapperConfig(resolution=RESOLUTION, sensor=SENSOR), SCANS[:20])
    before = {name: array.copy() for name, array in mapper.grid.layers.items()}
    kernel, revision = mapper.kernel.copy(), mapper.revision
    for bad in (FilterConfig(size=4), FilterConfig(sigma2=-1.0)):
        with pytest.raises(ValueError):
            mapper.set_filter(bad)
    with pytest.raises(ValueError, match="kernel mode must be one of"):
        FilterConfig(kernel_mode="median")  # refused when built, before any mapper sees it
    np.testing.assert_array_equal(mapper.kernel, kernel)
    assert mapper.revision == revision and mapper.config.filter == FilterConfig()
    for name, array in before.items():
        np.testing.assert_array_equal(mapper.grid[name], array, err_msg=name)


# -- known cells ---------------------------------------------------------------------------


def test_raw_known_is_observed_by_some_scan():
    mapper = OnlineMapper(MapperConfig(resolution=RESOLUTION, sensor=SENSOR))
    seen: set[tuple[int, int]] = set()
    for scan, pose in SCANS[:40]:
        mapper.insert_scan(scan, pose)
        update = rasterize(beam_ends(scan, pose, SENSOR, RESOLUTION), SENSOR)
        rows, cols = np.nonzero(update.observed)
        seen.update(zip((cols + update.box.x0).tolist(), (rows + update.box.y0).tolist(), strict=True))
    rows, cols = np.nonzero(mapper.observed)
    box = mapper.grid.box
    assert set(zip((cols + box.x0).tolist(), (rows + box.y0).tolist(), strict=True)) == seen
    assert ((mapper.raw_values == -1) >= ~mapper.observed).all()


def test_an_observed_cell_with_zero_log_odds_is_known():
    # l_free == -l_occ for p_hit = 0.9, p_miss = 0.1: a cell hit once and passed once has L = 0.
    config = MapperConfig(resolution=1.0, output=OutputConfig(output_mode="scale"))
    mapper = OnlineMapper(config)
    mapper.insert_scan(
        LaserScan(np.array([2.0], np.float32), 0.0, 0.0, 0.1, 0.0, 10.0), Pose2D(0.5, 0.5, 0.0)
    )
    mapper.insert_scan(
        LaserScan(np.array([5.0], np.float32), 0.0, 0.0, 0.1, 0.0, 10.0), Pose2D(0.5, 0.5, 0.0)
    )
    row, col = 0 - mapper.grid.box.y0, 2 - mapper.grid.box.x0
    assert mapper.raw[row, col] == 0.0 and mapper.observed[row, col]
    assert mapper.raw_values[row, col] == 50  # p = 0.5, known
    assert mapper.raw_values[row + 1, col] == -1  # never observed


@pytest.mark.parametrize("size", [3, 5, 7])
def test_filtered_known_is_an_observed_cell_within_the_kernel_support(size):
    radius = size // 2
    config = MapperConfig(
        resolution=1.0, filter=FilterConfig(size=size), output=OutputConfig(output_mode="scale")
    )
    mapper = OnlineMapper(config)
    # One beam along +y from (10.5, 10.5): observes cells x = 10, y = 10..14.
    mapper.insert_scan(
        LaserScan(np.array([4.0], np.float32), 0.0, 0.0, 0.1, 0.0, 10.0), Pose2D(10.5, 10.5, math.pi / 2)
    )
    box = mapper.grid.box

    def at(layer: str, x: int, y: int):
        return getattr(mapper, layer)[y - box.y0, x - box.x0]

    assert at("observed", 10, 14) and not at("observed", 11, 14)
    for x, y, known in [
        (10 + radius, 12, True),  # r cells right of the beam: inside the support
        (10 + radius + 1, 12, False),  # one more: outside
        (10 - radius, 10 - radius, True),  # diagonal corner of the support (Chebyshev)
        (10 - radius - 1, 10, False),
        (10, 14 + radius, True),
        (10, 14 + radius + 1, False),
        (10 + radius, 14 + radius, True),
        (10 + radius + 1, 14 + radius + 1, False),
    ]:
        assert at("filtered_known", x, y) == known, (x, y)
        assert (at("filtered_values", x, y) != -1) == known, (x, y)
        if not known:
            assert at("filtered", x, y) == 0.0


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_unknown_is_minus_one_in_every_output(mode):
    config = MapperConfig(resolution=RESOLUTION, sensor=SENSOR, output=OutputConfig(output_mode=mode))
    mapper, _ = run(config, SCANS[:60])
    assert (mapper.raw_values[~mapper.observed] == -1).all()
    assert (mapper.filtered_values[~mapper.filtered_known] == -1).all()
    assert (~mapper.observed).any() and (~mapper.filtered_known).any()
    if mode == "scale":  # every known cell has a value in 0..100
        assert (mapper.raw_values[mapper.observed] >= 0).all()
        assert (mapper.filtered_values[mapper.filtered_known] >= 0).all()


# -- OccupancyGrid value layers -------------------------------------------------------------


def assert_values_layers_are_fresh(mapper: OnlineMapper) -> None:
    """raw_values / filtered_values == occupancy_values recomputed over the whole map."""
    out = mapper.config.output
    args = (out.output_mode, out.occupied_thresh, out.free_thresh)
    np.testing.assert_array_equal(mapper.raw_values, occupancy_values(mapper.raw, mapper.observed, *args))
    np.testing.assert_array_equal(
        mapper.filtered_values, occupancy_values(mapper.filtered, mapper.filtered_known, *args)
    )


def test_value_layers_equal_a_full_recompute_after_every_kind_of_change():
    config = MapperConfig(resolution=RESOLUTION, sensor=SENSOR, clamp=True)
    mapper = OnlineMapper(config)
    for k, (scan, pose) in enumerate(SCANS[:200]):
        mapper.insert_scan(scan, pose)
        if k % 25 == 0:
            assert_values_layers_are_fresh(mapper)
    assert_values_layers_are_fresh(mapper)
    assert set(np.unique(mapper.raw_values).tolist()) == {-1, 0, 100}
    assert {-1, 0} <= set(np.unique(mapper.filtered_values).tolist())
    mapper.set_output(OutputConfig(output_mode="scale", occupied_thresh=0.7, free_thresh=0.3))
    assert_values_layers_are_fresh(mapper)
    assert len(np.unique(mapper.filtered_values)) > 30  # many grey levels now
    for scan, pose in SCANS[200:230]:
        mapper.insert_scan(scan, pose)
    assert_values_layers_are_fresh(mapper)
    mapper.set_filter(FilterConfig(size=7, sigma2=1.0))
    assert_values_layers_are_fresh(mapper)
    mapper.set_output(OutputConfig(output_mode="trinary", occupied_thresh=0.9, free_thresh=0.1))
    for scan, pose in SCANS[230:260]:
        mapper.insert_scan(scan, pose)
    assert_values_layers_are_fresh(mapper)


def test_value_layers_are_int8_occupancy_grid_data():
    mapper, _ = run(MapperConfig(resolution=RESOLUTION, sensor=SENSOR), SCANS[:10])
    for values in (mapper.raw_values, mapper.filtered_values):
        assert values.dtype == np.int8 and values.shape == mapper.shape
        assert set(np.unique(values).tolist()) <= {-1, 0, 100}


def test_reset_forgets_everything_and_keeps_the_extent():
    mapper, _ = run(MapperConfig(resolution=RESOLUTION, sensor=SENSOR), SCANS[:30])
    shape, origin, revision = mapper.shape, mapper.origin, mapper.revision
    mapper.reset()
    assert (mapper.shape, mapper.origin) == (shape, origin)
    assert mapper.revision == revision + 1
    assert not mapper.raw.any() and not mapper.filtered.any()
    assert not mapper.observed.any() and not mapper.filtered_known.any()
    assert (mapper.raw_values == -1).all() and (mapper.filtered_values == -1).all()


def test_revision_counts_changes():
    mapper = OnlineMapper(MapperConfig(resolution=RESOLUTION, sensor=SENSOR))
    assert mapper.revision == 0
    for k, (scan, pose) in enumerate(SCANS[:5], start=1):
        mapper.insert_scan(scan, pose)
        assert mapper.revision == k
    empty = LaserScan(np.array([np.nan], np.float32), 0.0, 0.0, 0.1, 0.1, 5.0)
    assert mapper.insert_scan(empty, SCANS[0][1]).changed is None
    assert mapper.revision == 5
    mapper.set_output(OutputConfig(output_mode="scale"))
    assert mapper.revision == 6
