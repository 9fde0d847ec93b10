"""Map figures like the paper's Fig. 5: maps side by side, labelled, with a scale bar.

Pure numpy drawing into a grey image (first row = top), written with map_io.write_png.
Each panel shows the known part of its map (the union of the maps' known cells plus a
margin), magnified by a whole number so that small maps stay legible. Labels use a
built-in 5 x 7 pixel font.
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
    "m": ("00000", "00000", "11010", "10101", "10101", "10101", "10101"),
    "A": ("01110", "10001", "10001", "11111", "10001", "10001", "10001"),
    "D": ("11110", "10001", "10001", "10001", "10001", "10001", "11110"),
    "E": ("11111", "10000", "10000", "11110", "10000", "10000", "11111"),
    "F": ("11111", "10000", "10000", "11110", "10000", "10000", "10000"),
    "G": ("01110", "10001", "10000", "10111", "10001", "10001", "01111"),
    "H": ("10001", "10001", "10001", "11111", "10001", "10001", "10001"),
    "I": ("01110", "00100", "00100", "00100", "00100", "00100", "01110"),
    "L": ("10000", "10000", "10000", "10000", "10000", "10000", "11111"),
    "P": ("11110", "10001", "10001", "11110", "10000", "10000", "10000"),
    "R": ("11110", "10001", "10001", "11110", "10100", "10010", "10001"),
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
    panel_h, panel_w = height * zoom + 2, width * zoom + 2  # with a one-pixel frame
    label_h, bar_h = 7 * 2 + 6, 6 + 4 + 7 * 2
    cell_h, cell_w = label_h + panel_h + MARGIN, panel_w + MARGIN
    grid_rows, grid_cols = (len(maps), 1) if stacked else (1, len(maps))
    canvas_shape = (MARGIN + grid_rows * cell_h + bar_h + MARGIN, MARGIN + grid_cols * cell_w)
    canvas = np.full(canvas_shape, BACKGROUND, dtype=np.uint8)
    for index, (values, label) in enumerate(zip(maps, labels, strict=True)):
        top = MARGIN + (index if stacked else 0) * cell_h
        left = MARGIN + (0 if stacked else index) * cell_w
        _paste(canvas, text_bitmap(label.upper()), top, left + 1)
        top += label_h
        pixels = np.kron(occupancy_to_pixels(values[rows, cols], mode), np.ones((zoom, zoom), dtype=np.uint8))
        canvas[top : top + panel_h, left : left + panel_w] = FRAME
        canvas[top + 1 : top + panel_h - 1, left + 1 : left + panel_w - 1] = pixels
    length = scale_bar_length(resolution, zoom, panel_w)
    bar_px = max(1, round(length / resolution * zoom))
    bar_top = MARGIN + grid_rows * cell_h
    canvas[bar_top : bar_top + 6, MARGIN + 1 : MARGIN + 1 + bar_px] = INK
    _paste(canvas, text_bitmap(_format_length(length)), bar_top + 6 + 4, MARGIN + 1)
    return canvas


def write_side_by_side(
    path: str | Path,
    maps: Sequence[np.ndarray],
    labels: Sequence[str],
    resolution: float,
    mode: str = "trinary",
) -> Path:
    """Write ``side_by_side`` as a PNG."""
    return write_png(path, side_by_side(maps, labels, resolution, mode))
