"""Large layers in anonymous maps, and growth that hands the old pages back as it copies
(core.layer_memory, GrowingGrid.grow_to)."""

from __future__ import annotations

import errno
import mmap
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from mrf_occupancy_ros.core import layer_memory
from mrf_occupancy_ros.core.grid import CellBox, GrowingGrid, Layer

pytestmark = pytest.mark.skipif(not layer_memory.RELEASABLE, reason="no madvise on this platform")


def test_a_large_layer_is_zero_writable_and_contiguous_and_a_small_one_plain():
    large = layer_memory.zeroed((1200, 1000), np.float32)
    assert large.flags.c_contiguous and large.flags.writeable and not large.any()
    assert layer_memory._mapping(large) is not None
    large[3, 4] = 2.5
    assert large.sum() == 2.5
    small = layer_memory.zeroed((10, 10), np.float32)
    assert layer_memory._mapping(small) is None and small.base is None


def test_moved_rows_equal_a_plain_copy_and_the_old_pages_read_zero_after(monkeypatch):
    monkeypatch.setattr(layer_memory, "BLOCK_BYTES", 1 << 16)  # many blocks
    rng = np.random.default_rng(3)
    old = layer_memory.zeroed((1500, 1100), np.float32)
    old[100:1400] = rng.normal(size=(1300, 1100)).astype(np.float32)
    expected = np.zeros((1700, 1300), dtype=np.float32)
    expected[160:1660, 100:1200] = old
    new = layer_memory.zeroed((1700, 1300), np.float32)
    layer_memory.move_rows(old, new, 100, 1400, 160, slice(100, 1200))
    assert np.array_equal(new, expected)
    assert not old[:1390].any()  # handed back: rows before the last block's last page read 0
    plain = rng.normal(size=(50, 40)).astype(np.float32)
    kept = plain.copy()
    target = np.zeros((60, 40), dtype=np.float32)
    layer_memory.move_rows(plain, target, 0, 50, 5, slice(0, 40))
    assert np.array_equal(plain, kept) and np.array_equal(target[5:55], kept)  # not released


class RefusingMap(mmap.mmap):
    """An anonymous map whose every madvise fails as on a kernel without transparent huge
    pages, or on memory locked by mlockall (EINVAL)."""

    def madvise(self, *arguments: int) -> None:
        raise OSError(errno.EINVAL, "Invalid argument")


def test_refused_advice_leaves_plain_copies(monkeypatch):
    monkeypatch.setattr(mmap, "mmap", RefusingMap)
    monkeypatch.setattr(layer_memory, "BLOCK_BYTES", 1 << 16)
    old = layer_memory.zeroed((1500, 1100), np.float32)  # no huge pages: still made
    assert isinstance(layer_memory._mapping(old), RefusingMap)
    old[:] = 2.0
    new = layer_memory.zeroed((1600, 1100), np.float32)
    layer_memory.move_rows(old, new, 0, 1500, 50, slice(0, 1100))
    assert (new[50:1550] == 2.0).all() and not new[:50].any() and (old == 2.0).all()


def test_growing_a_grid_keeps_its_cells_in_place(monkeypatch):
    monkeypatch.setattr(layer_memory, "BLOCK_BYTES", 1 << 16)  # many blocks, each filled as copied
    grid = GrowingGrid(0.05, {"raw": Layer(np.float32, 0.0), "values": Layer(np.int8, -1)}, 10**9)
    grid.ensure(CellBox(0, 0, 1500, 1200))
    grid["raw"][10:1100, 7:1400] = 1.5
    grid["values"][600, 700] = 100
    before = {name: layer.copy() for name, layer in grid.layers.items()}
    old_box = grid.box
    grid.grow_to(CellBox(old_box.x0 - 128, old_box.y0 - 64, old_box.x1 + 256, old_box.y1 + 128))
    rows, cols = grid.slices(old_box)
    for name, layer in grid.layers.items():
        assert np.array_equal(layer[rows, cols], before[name])
    assert not grid["raw"].any(axis=1)[:64].any()
    outside = np.ones(grid.shape, dtype=bool)
    outside[rows, cols] = False
    assert (grid["values"][outside] == -1).all()  # every new cell of the filled layer


@pytest.mark.parametrize(
    ("dtype", "fill", "side", "written"),
    [("float32", 0.0, 10000, 10000 * 11000 * 4), ("int8", -1, 20000, 22000 * 22000)],
    ids=["zero layer", "filled layer"],
)
def test_a_growth_holds_the_new_layer_and_one_block_not_both_layers(dtype, fill, side, written):
    """Peak resident memory of a growth of a 400 MB layer, measured in a fresh process:
    without handing pages back it would hold the old layer beside the new one (400 + 440
    MB); it holds the new layer's written rows and a few blocks. A zero layer's new margins
    are zero pages, untouched; a filled one (the value layers, -1) is filled a block at a
    time as its rows are copied, not whole beside the old layer."""
    script = textwrap.dedent(
        f"""
        import numpy as np
        from mrf_occupancy_ros.core.grid import CellBox, GrowingGrid, Layer

        def resident():
            fields = dict(line.split(":", 1) for line in open("/proc/self/status"))
            return {{key: int(fields[key].split()[0]) * 1024 for key in ("VmRSS", "VmHWM")}}

        grid = GrowingGrid(0.05, {{"layer": Layer(np.{dtype}, {fill})}}, 10**9, chunk=1)
        grid.ensure(CellBox(0, 0, {side}, {side}))
        grid["layer"][:] = 1
        before = resident()["VmRSS"]
        grid.grow_to(CellBox(-{side // 20}, -{side // 20}, {side + side // 20}, {side + side // 20}))
        after = resident()
        print(before, after["VmRSS"], after["VmHWM"])
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    before, after, peak = (int(word) for word in result.stdout.split())
    old_layer = side * side * np.dtype(dtype).itemsize
    assert after - before == pytest.approx(written - old_layer, abs=20e6)
    assert peak - before < (written - old_layer) + 100e6  # not + old_layer (400 MB)
