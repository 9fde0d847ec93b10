"""Known cells, told by the bits of L and F (core/known.py), through every writer of them."""

from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage

from mrf_occupancy_ros.core import engine
from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.grid import CellBox
from mrf_occupancy_ros.core.known import KnownCells, as_known, known, settled
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine
from mrf_occupancy_ros.core.sensor_model import beam_ends, rasterize
from mrf_occupancy_ros.files.state import load_state, save_state
from support.scans import hokuyo_like

SCANS = hokuyo_like(5, 40, True)
BASE = MapperConfig(resolution=0.1)


def seen_cells(config: MapperConfig, scans) -> set[tuple[int, int]]:
    """(x, y) global cells the scans observe, by the numpy rasterizer (not the mapper)."""
    seen: set[tuple[int, int]] = set()
    for scan, pose in scans:
        update = rasterize(beam_ends(scan, pose, config.sensor, config.resolution), config.sensor)
        rows, cols = np.nonzero(update.observed)
        seen.update(zip((cols + update.box.x0).tolist(), (rows + update.box.y0).tolist(), strict=True))
    return seen


def assert_known_as_seen(mapper: OnlineMapper, seen: set[tuple[int, int]]) -> None:
    """observed is exactly the seen cells, filtered known their dilation by the kernel
    radius, every unknown cell of L and F holds +0.0 bit for bit, and some known cell
    holds -0.0 (the case the rule is for: without it this test would test nothing)."""
    box = mapper.grid.box
    expected = np.zeros(mapper.shape, dtype=bool)
    xs, ys = np.array(sorted(seen)).T
    expected[ys - box.y0, xs - box.x0] = True
    np.testing.assert_array_equal(mapper.observed, expected)
    reach = np.ones((2 * mapper.radius + 1,) * 2, dtype=bool)
    np.testing.assert_array_equal(mapper.filtered_known, scipy.ndimage.binary_dilation(expected, reach))
    for layer in (mapper.raw, mapper.filtered):
        assert not layer.view(np.uint32)[~known(layer)].any()
    assert np.count_nonzero(mapper.observed & (mapper.raw == 0)) > 0, "no known zero: l_free != -l_occ?"


def mapped(config: MapperConfig, scans, queued: bool = False) -> OnlineMapper:
    mapper = OnlineMapper(config)
    for scan, pose in scans:
        (mapper.queue_scan if queued else mapper.insert_scan)(scan, pose)
    mapper.flush()
    return mapper


WRITERS = {
    "numpy": MapperConfig(resolution=0.1, engine=Engine.NUMPY),
    "compiled": BASE,
    "dense FFT (9 x 9)": MapperConfig(resolution=0.1, filter=FilterConfig(size=9)),
    "clamped, change detection": MapperConfig(resolution=0.1, clamp=True, change_scans=3),
    "edge mode": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge")),
}


@pytest.mark.parametrize("name", WRITERS)
def test_every_scan_writer_keeps_the_known_cells(name):
    config = WRITERS[name]
    assert_known_as_seen(mapped(config, SCANS), seen_cells(config, SCANS))


def test_the_batches_keep_the_known_cells_bit_for_bit():
    if engine.kernels() is None:
        pytest.skip("the batches need the compiled kernels")
    one_by_one, batched = mapped(BASE, SCANS), mapped(BASE, SCANS, queued=True)
    assert batched.compiled_scans == len(SCANS)
    assert_known_as_seen(batched, seen_cells(BASE, SCANS))
    for name in ("raw", "filtered"):
        assert getattr(batched, name).tobytes() == getattr(one_by_one, name).tobytes(), name


def test_a_new_kernel_a_sum_of_maps_and_a_state_file_keep_the_known_cells(tmp_path: Path):
    half = len(SCANS) // 2
    first, second = mapped(BASE, SCANS[:half]), mapped(BASE, SCANS[half:])
    first.add(second)  # the sum unites the known cells
    assert_known_as_seen(first, seen_cells(BASE, SCANS))
    first.set_filter(FilterConfig(size=5))  # F refiltered from L: known 2 cells out
    assert first.radius == 2
    assert_known_as_seen(first, seen_cells(BASE, SCANS))
    loaded = load_state(save_state(tmp_path / "map.mrfstate", first), first.config)
    for name in ("raw", "filtered", "raw_values", "filtered_values"):
        assert getattr(loaded, name).tobytes() == getattr(first, name).tobytes(), name


def test_the_helpers_tell_minus_zero_from_plus_zero():
    values = np.array([0.0, -0.0, 1.5, 0.0], dtype=np.float32)
    np.testing.assert_array_equal(known(values), [False, True, True, False])
    stored = as_known(values)
    assert stored.dtype == np.float32 and np.signbit(stored[[0, 1, 3]]).all() and stored[2] == 1.5
    noisy = np.array([1e-9, 0.0, 2.0], dtype=np.float32)  # an FFT's rounding at an unknown cell
    kept = settled(noisy, np.array([False, True, True]))
    assert kept.view(np.uint32)[0] == 0 and np.signbit(kept[1]) and kept[2] == 2.0
    np.testing.assert_array_equal(KnownCells(values)[np.array([3, 1, 1])], [False, True, True])


def test_a_restore_takes_the_flags_over_the_bits_and_leaves_the_callers_arrays_alone():
    """A state file's flags say which cells are known, whatever bits its L holds (a zero
    saved as +0.0 by an older writer); the caller's arrays are read, never written, and a
    layer restore does not take (a value layer) is ignored, whatever its shape."""
    box = CellBox(0, 0, 4, 3)
    raw = np.zeros((3, 4), dtype=np.float32)
    raw[1, 2] = 1.5
    observed = np.zeros((3, 4), dtype=bool)
    observed[1, 1:3] = True  # (1, 1): known, L = +0.0
    saved = {"raw": raw, "filtered": raw.copy(), "observed": observed, "filtered_known": observed.copy()}
    for layer in saved.values():
        layer.setflags(write=False)
    mapper = OnlineMapper(MapperConfig(resolution=0.1, engine=Engine.NUMPY, output=OutputConfig("scale")))
    mapper.restore(box, {**saved, "raw_values": np.zeros((1, 1), dtype=np.int8)})
    assert mapper.grid.box == box
    np.testing.assert_array_equal(mapper.observed, observed)
    np.testing.assert_array_equal(mapper.filtered_known, observed)
    assert np.signbit(mapper.raw[1, 1]) and mapper.raw[1, 2] == 1.5 and not np.signbit(raw[1, 1])
    assert mapper.raw_values[1, 1] == 50 and mapper.raw_values[1, 2] == 82  # p = 0.5: known
    assert (mapper.raw_values[~observed] == -1).all()
