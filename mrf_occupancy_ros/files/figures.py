"""Map figures drawn with matplotlib (Agg canvas, no display, no pyplot state).

A panel is an array of int8 OccupancyGrid values (row 0 = lowest y) placed by the map's
origin and resolution, so both axes read metres in the map's frame; its grey levels are
map_server's (map_io.occupancy_to_pixels: free white, occupied black, unknown grey).
Robot paths ((n, 2) arrays of x, y in the same frame) are drawn over every panel, and
every panel has a scale bar. matplotlib is imported when a figure is drawn, so importing
this module loads nothing of it (the node never does either).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .map_io import occupancy_to_pixels, row_chunks

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DPI = 100
"""Pixels per inch of every saved figure (the figures' sizes are fixed in inches)."""
PANEL_INCHES = 4.0
"""Width of one map panel (inches) in a figure of at most three columns, wider (up to the
limits below) for maps of more cells than it has pixels."""
MAX_WIDTH_INCHES = 16.0
"""Widest figure: more columns make narrower panels."""
MAX_PANEL_INCHES = 8.0
"""Highest panel: a tall map is drawn narrower."""
PATH_COLOUR = "#e8001c"
"""The robot's path: a red that no grey level of a map is."""
MARGIN_CELLS = 2
"""Cells shown around the known part of the maps."""

Limits = tuple[float, float, float, float]
"""x0, y0, x1, y1 (m, the map's frame): the part of a map drawn."""


def extent(shape: tuple[int, ...], resolution: float, origin: tuple[float, float]) -> Limits:
    """x0, y0, x1, y1 (m) covered by a map of ``shape`` (rows, cols) whose cell [0, 0] has its
    corner at ``origin``."""
    rows, cols = shape[:2]
    x0, y0 = float(origin[0]), float(origin[1])
    return x0, y0, x0 + cols * resolution, y0 + rows * resolution


def known_limits(
    maps: Sequence[np.ndarray], resolution: float, origin: tuple[float, float], margin: int = MARGIN_CELLS
) -> Limits:
    """The extent (m) of every known (>= 0) cell of the maps (one lattice), plus ``margin``
    cells, within the maps; the whole extent when nothing is known."""
    shape = maps[0].shape
    known_rows, known_cols = np.zeros(shape[0], dtype=bool), np.zeros(shape[1], dtype=bool)
    for part in row_chunks(shape):
        for values in maps:
            known = values[part] >= 0
            known_rows[part] |= known.any(axis=1)
            known_cols |= known.any(axis=0)
    if not known_rows.any():
        return extent(shape, resolution, origin)
    rows, cols = np.flatnonzero(known_rows), np.flatnonzero(known_cols)
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, shape[1])
    x0, y0 = float(origin[0]), float(origin[1])
    return x0 + c0 * resolution, y0 + r0 * resolution, x0 + c1 * resolution, y0 + r1 * resolution


def scale_bar_length(width: float) -> float:
    """A round length (m: 1, 2 or 5 times a power of ten) of at most a quarter of ``width`` m."""
    target = width / 4
    exponent = math.floor(math.log10(target))
    for step in (5.0, 2.0, 1.0):
        if step * 10.0**exponent <= target:
            return step * 10.0**exponent
    return 10.0**exponent


def map_figure(
    grid: Sequence[Sequence[np.ndarray]],
    labels: Sequence[Sequence[str]],
    resolution: float,
    origin: tuple[float, float] = (0.0, 0.0),
    *,
    limits: Limits | None = None,
    title: str = "",
    row_titles: Sequence[str] = (),
    paths: Sequence[np.ndarray] = (),
    mode: str = "trinary",
) -> Figure:
    """A figure of OccupancyGrid value arrays (one lattice: ``resolution`` m per cell, cell
    [0, 0] at ``origin``) in rows of labelled panels showing ``limits`` (default: the
    known cells, known_limits), ``paths`` drawn over each, a scale bar in each, the row's
    title left of its first panel and ``title`` above all."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    x0, y0, x1, y1 = limits or known_limits([v for row in grid for v in row], resolution, origin)
    columns = max(len(row) for row in grid)
    aspect = max((y1 - y0) / (x1 - x0), 0.1)
    cells_across = (x1 - x0) / resolution
    wanted = max(PANEL_INCHES * (2 if columns == 1 else 1), cells_across / DPI)  # >= 1 px per cell
    panel_w = min(wanted, MAX_WIDTH_INCHES / columns, MAX_PANEL_INCHES / aspect)
    text_lines = (title.count("\n") + 1 if title else 0) + (1 if paths else 0)
    figure = new_figure(
        (panel_w * columns + 0.8, ((panel_w - 0.3) * aspect + 0.5) * len(grid) + 0.25 * text_lines + 0.5)
    )
    axes = figure.subplots(len(grid), columns, sharex=True, sharey=True, squeeze=False)
    block = max(1, math.ceil(cells_across / (panel_w * DPI)))  # map cells per drawn pixel
    bar = scale_bar_length(x1 - x0)
    for row_index, (row, row_labels) in enumerate(zip(grid, labels, strict=True)):
        for column, ax in enumerate(axes[row_index]):
            if column >= len(row):
                ax.set_visible(False)
                continue
            values, cell, corner = overview(row[column], resolution, origin, (x0, y0, x1, y1), block)
            left, bottom, right, top = extent(values.shape, cell, corner)
            ax.imshow(
                occupancy_to_pixels(values, mode),
                cmap="gray",
                vmin=0,
                vmax=255,
                extent=(left, right, bottom, top),
                interpolation="nearest",
            )
            drawn = [ax.plot(path[:, 0], path[:, 1], color=PATH_COLOUR, linewidth=1.0)[0] for path in paths]
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_title(row_labels[column], fontsize=10, loc="left")
            scale = AnchoredSizeBar(ax.transData, bar, f"{bar:g} m", "lower right", pad=0.1, borderpad=0.1,
                                    sep=2, frameon=False, size_vertical=(y1 - y0) / 60, label_top=True,
                                    bbox_to_anchor=(1.0, 1.0), bbox_transform=ax.transAxes,
                                    fontproperties={"size": 8})  # fmt: skip
            ax.add_artist(scale)
            ax.tick_params(labelsize=8)
        axes[row_index][0].set_ylabel(f"{row_titles[row_index]}\ny (m)" if row_titles else "y (m)")
    for ax in axes[-1]:
        ax.set_xlabel("x (m)")
    if paths:
        figure.legend(drawn[:1], ["the laser's path"], loc="outside lower center", frameon=False, fontsize=9)
    if title:
        figure.suptitle(title, fontsize=10, wrap=True)
    return figure


def overview(
    values: np.ndarray, resolution: float, origin: tuple[float, float], limits: Limits, block: int
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """(values, cell size in m, origin) of a map drawn at one pixel per ``block`` x
    ``block`` cells: the part within ``limits``, each block the most occupied value in it
    (occupied over free over unknown, so a one-cell wall stays drawn). ``block`` 1 gives
    the map itself."""
    if block == 1:
        return values, resolution, origin
    x0, y0, x1, y1 = limits
    rows, cols = values.shape
    c0 = max(math.floor((x0 - origin[0]) / resolution), 0)
    r0 = max(math.floor((y0 - origin[1]) / resolution), 0)
    c1 = min(math.ceil((x1 - origin[0]) / resolution), cols)
    r1 = min(math.ceil((y1 - origin[1]) / resolution), rows)
    height, width = -(-(r1 - r0) // block), -(-(c1 - c0) // block)
    reduced = np.empty((height, width), dtype=values.dtype)
    for bands in row_chunks((height, width * block * block)):  # bands of block rows
        rows = slice(r0 + bands.start * block, min(r0 + bands.stop * block, r1))
        padded = np.full(((bands.stop - bands.start) * block, width * block), -1, dtype=values.dtype)
        padded[: rows.stop - rows.start, : c1 - c0] = values[rows, c0:c1]
        reduced[bands] = padded.reshape(bands.stop - bands.start, block, width, block).max(axis=(1, 3))
    corner = (origin[0] + c0 * resolution, origin[1] + r0 * resolution)
    return reduced, block * resolution, corner


def side_by_side(
    maps: Sequence[np.ndarray],
    labels: Sequence[str],
    resolution: float,
    origin: tuple[float, float] = (0.0, 0.0),
    *,
    title: str = "",
    paths: Sequence[np.ndarray] = (),
    mode: str = "trinary",
) -> Figure:
    """map_figure of maps on one lattice in one row, or stacked top to bottom when their
    known part is more than twice as wide as high."""
    limits = known_limits(maps, resolution, origin)
    x0, y0, x1, y1 = limits
    grid, names = [list(maps)], [list(labels)]
    if x1 - x0 > 2 * (y1 - y0):
        grid, names = [[values] for values in maps], [[label] for label in labels]
    return map_figure(grid, names, resolution, origin, limits=limits, title=title, paths=paths, mode=mode)


def new_figure(inches: tuple[float, float]) -> Figure:
    """An empty figure of ``inches`` (width, height) at DPI on an Agg canvas, laid out by
    matplotlib's constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=inches, dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save(figure: Figure, path: str | Path) -> Path:
    """Write ``figure`` at DPI as PNG or SVG (by the suffix; an SVG keeps its text as text),
    without the date or version of the software in the file, so that one machine writes
    the same bytes every time."""
    from matplotlib import rc_context

    path = Path(path)
    metadata = {"Software": None} if path.suffix == ".png" else {"Creator": None, "Date": None}
    with rc_context({"svg.fonttype": "none", "svg.hashsalt": "mrf_occupancy_ros"}):
        figure.savefig(path, dpi=DPI, metadata=metadata)
    return path
