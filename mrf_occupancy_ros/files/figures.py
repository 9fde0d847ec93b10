"""Map figures like the paper's Fig. 5: maps side by side, labelled, with a scale bar.

Pure numpy drawing into a grey image (first row = top), written with map_io.write_png.
``side_by_side``: each panel shows the known part of its map (the union of the maps' known
cells plus a margin), magnified by a whole number so that small maps stay legible.
``panel_grid`` lays out rows of panels already cropped, each row under a title. Labels use
a built-in 5 x 7 pixel font.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .map_io import occupancy_to_pixels, write_png

BACKGROUND, INK, FRAME = 255, 0, 150
MARGIN = 12
"""Pixels around and between panels."""
TARGET_PANEL_WIDTH = 400
"""Panels narrower than this (pixels) are magnified by a whole factor, at most MAX_ZOOM."""
MAX_ZOOM = 8
LABEL_H, TITLE_H, BAR_H = 7 * 2 + 6, 7 * 3 + 6, 6 + 4 + 7 * 2
"""Pixels of a label line (2 px per font dot), a title line (3 px per dot) and the scale bar
with its length."""

_FONT = {
    "0": ("01110", "10001", "10011", "10101", "11001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11110", "00001", "00001", "01110", "00001", "00001", "11110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
    ".": ("00000", "00000", "00000", "00000", "00000", "01100", "01100"),
    " ": ("00000",) * 7,
    ",": ("00000", "00000", "00000", "00000", "01100", "00100", "01000"),
    "+": ("00000", "00100", "00100", "11111", "00100", "00100", "00000"),
    "(": ("00010", "00100", "01000", "01000", "01000", "00100", "00010"),
    ")": ("01000", "00100", "00010", "00010", "00010", "00100", "01000"),
    "_": ("00000",) * 6 + ("11111",),
    "m": ("00000", "00000", "11010", "10101", "10101", "10101", "10101"),
    "A": ("01110", "10001", "10001", "11111", "10001", "10001", "10001"),
    "B": ("11110", "10001", "10001", "11110", "10001", "10001", "11110"),
    "C": ("01110", "10001", "10000", "10000", "10000", "10001", "01110"),
    "D": ("11110", "10001", "10001", "10001", "10001", "10001", "11110"),
    "E": ("11111", "10000", "10000", "11110", "10000", "10000", "11111"),
    "F": ("11111", "10000", "10000", "11110", "10000", "10000", "10000"),
    "G": ("01110", "10001", "10000", "10111", "10001", "10001", "01111"),
    "H": ("10001", "10001", "10001", "11111", "10001", "10001", "10001"),
    "I": ("01110", "00100", "00100", "00100", "00100", "00100", "01110"),
    "L": ("10000", "10000", "10000", "10000", "10000", "10000", "11111"),
    "M": ("10001", "11011", "10101", "10101", "10001", "10001", "10001"),
    "N": ("10001", "10001", "11001", "10101", "10011", "10001", "10001"),
    "O": ("01110", "10001", "10001", "10001", "10001", "10001", "01110"),
    "P": ("11110", "10001", "10001", "11110", "10000", "10000", "10000"),
    "R": ("11110", "10001", "10001", "11110", "10100", "10010", "10001"),
    "S": ("01111", "10000", "10000", "01110", "00001", "00001", "11110"),
    "T": ("11111", "00100", "00100", "00100", "00100", "00100", "00100"),
    "U": ("10001", "10001", "10001", "10001", "10001", "10001", "01110"),
    "W": ("10001", "10001", "10001", "10101", "10101", "10101", "01010"),
}
_GLYPHS = {c: np.array([[bit == "1" for bit in row] for row in rows]) for c, rows in _FONT.items()}


def text_bitmap(text: str, scale: int = 2) -> np.ndarray:
    """A bool bitmap of ``text``, ``scale`` px per dot; characters the built-in font lacks
    are drawn as spaces."""
    glyphs = [_GLYPHS.get(c, _GLYPHS[" "]) for c in text]
    spaced = [np.hstack([g, np.zeros((7, 1), dtype=bool)]) for g in glyphs]
    bitmap = np.hstack(spaced)[:, :-1] if spaced else np.zeros((7, 0), dtype=bool)
    return np.kron(bitmap, np.ones((scale, scale), dtype=bool))


def known_box(maps: Sequence[np.ndarray], margin: int = 2) -> tuple[slice, slice]:
    """Row and column slices covering every known (>= 0) cell of the maps, plus a margin."""
    known = np.zeros(maps[0].shape, dtype=bool)
    for values in maps:
        known |= values >= 0
    if not known.any():
        return slice(0, known.shape[0]), slice(0, known.shape[1])
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    return (
        slice(max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, known.shape[0])),
        slice(max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, known.shape[1])),
    )


def scale_bar_length(resolution: float, zoom: int, panel_width: int) -> float:
    """A round length (m) whose bar is at most about a quarter of the panel wide."""
    target = panel_width / 4 / zoom * resolution
    exponent = math.floor(math.log10(target))
    for step in (5.0, 2.0, 1.0):
        length = step * 10.0**exponent
        if length <= target:
            return length
    return 10.0**exponent


def _format_length(metres: float) -> str:
    return f"{metres:g} m"


def _paste(canvas: np.ndarray, bitmap: np.ndarray, top: int, left: int) -> None:
    region = canvas[top : top + bitmap.shape[0], left : left + bitmap.shape[1]]
    region[bitmap[: region.shape[0], : region.shape[1]]] = INK


def panel_grid(
    grid: Sequence[Sequence[np.ndarray]],
    labels: Sequence[Sequence[str]],
    resolution: float,
    zoom: int,
    mode: str = "trinary",
    titles: Sequence[str] = (),
) -> np.ndarray:
    """A grey image of OccupancyGrid value arrays (one shape and lattice, ``resolution`` m
    per cell) in rows of panels, ``zoom`` px per cell, each labelled above, each row under
    its title when ``titles`` are given, with a scale bar at the bottom."""
    height, width = grid[0][0].shape
    panel_h, panel_w = height * zoom + 2, width * zoom + 2  # with a one-pixel frame
    title_h = TITLE_H if titles else 0
    cell_h, cell_w = title_h + LABEL_H + panel_h + MARGIN, panel_w + MARGIN
    columns = max(len(row) for row in grid)
    canvas = np.full(
        (MARGIN + len(grid) * cell_h + BAR_H + MARGIN, MARGIN + columns * cell_w), BACKGROUND, dtype=np.uint8
    )
    for row_index, (row, row_labels) in enumerate(zip(grid, labels, strict=True)):
        top = MARGIN + row_index * cell_h
        if titles:
            _paste(canvas, text_bitmap(titles[row_index].upper(), scale=3), top, MARGIN + 1)
        top += title_h
        for index, (values, label) in enumerate(zip(row, row_labels, strict=True)):
            left = MARGIN + index * cell_w
            _paste(canvas, text_bitmap(label.upper()), top, left + 1)
            pixels = np.kron(occupancy_to_pixels(values, mode), np.ones((zoom, zoom), dtype=np.uint8))
            canvas[top + LABEL_H : top + LABEL_H + panel_h, left : left + panel_w] = FRAME
            canvas[top + LABEL_H + 1 : top + LABEL_H + panel_h - 1, left + 1 : left + panel_w - 1] = pixels
    length = scale_bar_length(resolution, zoom, panel_w)
    bar_px = max(1, round(length / resolution * zoom))
    bar_top = MARGIN + len(grid) * cell_h
    canvas[bar_top : bar_top + 6, MARGIN + 1 : MARGIN + 1 + bar_px] = INK
    _paste(canvas, text_bitmap(_format_length(length)), bar_top + 6 + 4, MARGIN + 1)
    return canvas


def side_by_side(
    maps: Sequence[np.ndarray], labels: Sequence[str], resolution: float, mode: str = "trinary"
) -> np.ndarray:
    """A grey image of OccupancyGrid value arrays (same shape and lattice) side by side,
    cropped to their known cells, labelled, with a scale bar at the bottom. Maps more than
    twice as wide as high are stacked top to bottom instead."""
    rows, cols = known_box(maps)
    height, width = rows.stop - rows.start, cols.stop - cols.start
    stacked = width > 2 * height
    target = 2 * TARGET_PANEL_WIDTH if stacked else TARGET_PANEL_WIDTH
    zoom = int(min(MAX_ZOOM, max(1, math.ceil(target / max(width, 1)))))
    cropped = [values[rows, cols] for values in maps]
    if stacked:
        return panel_grid(
            [[values] for values in cropped], [[label] for label in labels], resolution, zoom, mode
        )
    return panel_grid([cropped], [labels], resolution, zoom, mode)


def write_side_by_side(
    path: str | Path,
    maps: Sequence[np.ndarray],
    labels: Sequence[str],
    resolution: float,
    mode: str = "trinary",
) -> Path:
    """Write ``side_by_side`` as a PNG."""
    return write_png(path, side_by_side(maps, labels, resolution, mode))
