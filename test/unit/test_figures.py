"""Map figures (files.figures, bags.outputs' maps.png) checked on their pixels: where the
axes' transforms say a point of the map's frame is drawn, the saved PNG shows it."""

from __future__ import annotations

import numpy as np
import pytest

from mrf_occupancy_ros.bags.outputs import FinalMaps, maps_figure, write_map_files
from mrf_occupancy_ros.files import figures, map_io
from mrf_occupancy_ros.files.figures import (
    DPI,
    known_limits,
    map_figure,
    save,
    scale_bar_length,
    side_by_side,
)
from mrf_occupancy_ros.files.params import defaults
from support.images import pixel_at, read_png

RESOLUTION, ORIGIN = 0.1, (-1.0, 2.0)
"""The test map's lattice: 40 x 30 cells from (-1, 2) to (3, 5) m."""
BLOCK = (1.0, 3.0, 2.0, 3.5)
"""x0, y0, x1, y1 (m) of the occupied block."""
PATH = np.array([[-0.5, 2.5], [0.5, 2.5], [0.5, 4.5]])
"""The laser's path (m, the map's frame): east along y = 2.5, then north along x = 0.5."""


def known_map() -> np.ndarray:
    """All free but BLOCK (rows 10-14, columns 20-29: row 0 = lowest y)."""
    values = np.zeros((30, 40), dtype=np.int8)
    values[10:15, 20:30] = 100
    return values


def is_red(rgb: np.ndarray) -> bool:
    return bool(rgb[0] > 180 and rgb[1] < 90 and rgb[2] < 90)


def red_at(ax, x: float, y: float, pixels: np.ndarray) -> bool:
    """The path's red is drawn at the pixel of (x, y) m or one of its 8 neighbours (a line
    of 1.4 px between two pixel centres is red in neither of them)."""
    column, row_from_bottom = ax.transData.transform((x, y))
    row, column = int(pixels.shape[0] - row_from_bottom), int(column)
    block = pixels[row - 1 : row + 2, column - 1 : column + 2].reshape(-1, 3)
    return any(is_red(rgb) for rgb in block)


def drawn(figure, tmp_path, name="figure.png") -> np.ndarray:
    pixels = read_png(save(figure, tmp_path / name))
    assert pixels.shape[:2] == tuple(reversed(figure.canvas.get_width_height()))
    return pixels


def test_a_map_is_drawn_in_metres_of_its_frame_with_its_path_over_it(tmp_path):
    values = known_map()
    figure = side_by_side([values, values], ["raw", "filtered"], RESOLUTION, ORIGIN, paths=[PATH])
    pixels = drawn(figure, tmp_path)
    assert [ax.get_title(loc="left") for ax in figure.axes] == ["raw", "filtered"]
    for ax in figure.axes:
        assert ax.get_xlim() == pytest.approx((-1.0, 3.0)) and ax.get_ylim() == pytest.approx((2.0, 5.0))
        assert pixel_at(ax, 1.5, 3.25, pixels).max() < 40  # the block's centre: occupied, black
        assert pixel_at(ax, 1.05, 3.05, pixels).max() < 40 and pixel_at(ax, 1.95, 3.45, pixels).max() < 40
        assert pixel_at(ax, 2.5, 3.25, pixels).min() > 240  # beside it, free: white
        assert pixel_at(ax, 1.5, 3.75, pixels).min() > 240
        assert red_at(ax, 0.0, 2.5, pixels) and red_at(ax, 0.5, 4.0, pixels)
        assert not red_at(ax, 0.0, 3.5, pixels) and not red_at(ax, 0.0, 2.7, pixels)
    assert figure.axes[1].get_xlabel() == "x (m)" and figure.axes[0].get_ylabel() == "y (m)"
    ticks = figure.axes[0].get_xticks()
    assert ticks.min() >= -1.0 and ticks.max() <= 3.0 and 1.0 in ticks  # metres, not cells


def test_unknown_cells_are_grey_and_the_view_is_cropped_to_the_known_ones(tmp_path):
    values = np.full((30, 40), -1, dtype=np.int8)
    values[10:20, 5:15] = 0  # x -0.5 .. 0.5, y 3.0 .. 4.0
    assert known_limits([values], RESOLUTION, ORIGIN) == pytest.approx((-0.7, 2.8, 0.7, 4.2))
    figure = map_figure([[values]], [["raw"]], RESOLUTION, ORIGIN)
    pixels = drawn(figure, tmp_path)
    (ax,) = figure.axes
    assert ax.get_xlim() == pytest.approx((-0.7, 0.7)) and ax.get_ylim() == pytest.approx((2.8, 4.2))
    assert pixel_at(ax, 0.0, 3.5, pixels).min() > 240
    np.testing.assert_allclose(pixel_at(ax, -0.6, 3.5, pixels), 205, atol=3)  # map_server's unknown


def test_the_scale_bar_is_a_round_length_in_metres_drawn_to_scale():
    assert [scale_bar_length(w) for w in (4.0, 10.4, 0.3, 100.0)] == [1.0, 2.0, 0.05, 20.0]
    figure = map_figure([[known_map()]], [["raw"]], RESOLUTION, ORIGIN)
    (bar,) = figure.axes[0].artists
    assert bar.txt_label.get_text() == "1 m"
    (rectangle,) = bar.size_bar.get_children()
    assert rectangle.get_width() == pytest.approx(1.0)  # data units: metres


def test_maps_wider_than_twice_their_height_are_stacked():
    wide = np.zeros((10, 50), dtype=np.int8)
    figure = side_by_side([wide, wide], ["raw", "filtered"], RESOLUTION, ORIGIN)
    (upper, lower) = figure.axes
    assert upper.get_position().y0 > lower.get_position().y1


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    first = save(side_by_side([known_map()], ["raw"], RESOLUTION, ORIGIN, paths=[PATH]), tmp_path / "a.png")
    second = save(side_by_side([known_map()], ["raw"], RESOLUTION, ORIGIN, paths=[PATH]), tmp_path / "b.png")
    assert first.read_bytes() == second.read_bytes() and b"matplotlib" not in first.read_bytes()


def test_maps_png_shows_raw_and_filtered_and_the_path_titled_by_bag_scans_and_parameters(tmp_path):
    values = defaults() | {"resolution": RESOLUTION, "clamp": True, "change_scans": 5, "filter_mode": "gated"}
    raw, filtered = known_map(), known_map()
    filtered[10:15, 20:30] = 0  # the filter removed the block
    maps = FinalMaps(raw, filtered, RESOLUTION, ORIGIN, paths=(PATH,))
    written = write_map_files(tmp_path, maps, values, ["corridor"], 96)
    assert written[-1] == tmp_path / "maps.png"
    figure = maps_figure(maps, values, ["corridor"], 96)
    pixels = drawn(figure, tmp_path, "again.png")
    np.testing.assert_array_equal(read_png(tmp_path / "maps.png"), pixels)
    assert figure.get_dpi() == DPI
    title = figure.get_suptitle()
    assert title.startswith("corridor: 96 scans integrated\n0.1 m cells; paper kernel n_v 3, sigma2 0.25")
    assert "gated filter" in title and "p_hit 0.9, p_miss 0.1" in title
    assert "clamp [-2, 3.5]" in title and title.endswith("change_scans 5")
    raw_ax, filtered_ax = figure.axes
    assert pixel_at(raw_ax, 1.5, 3.25, pixels).max() < 40
    assert pixel_at(filtered_ax, 1.5, 3.25, pixels).min() > 240
    assert red_at(filtered_ax, 0.0, 2.5, pixels)
    plain = maps_figure(maps, defaults(), ["a.mcap", "b.mcap", "c.mcap", "d.mcap"], 7).get_suptitle()
    assert plain.startswith("a.mcap, b.mcap, c.mcap and 1 more: 7 scans") and plain.endswith("no clamp")


def test_the_known_part_and_the_overview_are_the_same_read_in_chunks_of_rows(monkeypatch):
    """A big map is read a few rows at a time (no full-size temporary): the limits and the
    blocks (occupied over free over unknown) equal those of the map read whole."""
    rng = np.random.default_rng(7)
    values = np.full((203, 157), -1, dtype=np.int8)
    values[40:180, 11:150] = rng.choice(
        np.array([-1, 0, 100], dtype=np.int8), size=(140, 139), p=[0.5, 0.45, 0.05]
    )
    whole = figures.known_limits([values], RESOLUTION, ORIGIN)
    reduced, cell, corner = figures.overview(values, RESOLUTION, ORIGIN, whole, 4)
    monkeypatch.setattr(map_io, "CHUNK_CELLS", 500)  # 3 rows, and one band of 4 rows, at a time
    assert figures.known_limits([values], RESOLUTION, ORIGIN) == whole
    assert whole == pytest.approx((-1.0 + 0.9, 2.0 + 3.8, -1.0 + 15.2, 2.0 + 18.2))
    chunked, chunked_cell, chunked_corner = figures.overview(values, RESOLUTION, ORIGIN, whole, 4)
    assert np.array_equal(chunked, reduced) and (chunked_cell, chunked_corner) == (cell, corner)
    window = values[38:182, 9:152]  # the limits: 2 cells around the known part
    padded = np.full((144, 144), -1, dtype=np.int8)
    padded[:, :143] = window
    assert np.array_equal(reduced, padded.reshape(36, 4, 36, 4).max(axis=(1, 3)))
