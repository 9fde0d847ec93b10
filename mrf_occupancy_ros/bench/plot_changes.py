"""mrf_bench item 8's plot (changes.svg): per kind of change, the share of its cells that
read right against the observing scans after the change, one line per mode and map."""

from __future__ import annotations

from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

from .changes import CHANGE_KINDS, LAYERS, RIGHT_SHARE
from .plot import document, svg_text

PANEL_W, PANEL_H = 190, 150
"""Pixels of one kind's axes."""
LEFT, TOP, GAP = 46, 56, 50
"""Pixels left of the first axes (y ticks), above the axes (titles), between axes."""
COLOURS = ("#7f7f7f", "#c0392b", "#9ecae1", "#6baed6", "#3182bd", "#08519c", "#041f4a")
"""Accumulation grey, clamping red, change detection blue, darker the larger change_scans."""
LEGEND_COLUMNS = 3
DASHES = {"raw": "", "filtered": ' stroke-dasharray="6 4"'}

Points = list[tuple[float, float]]


def series(results: dict[str, Any]) -> tuple[str, int, dict[str, dict[str, dict[str, Points]]]]:
    """The first params file, the longest history and, per kind of change, mode and map,
    the (observing scans, share right) after each scan since the change."""
    file_name = next(
        name for name, item in results.items() if isinstance(item, dict) and "accumulate" in item
    )
    history = max(results["histories"])
    lines: dict[str, dict[str, dict[str, Points]]] = {kind: {} for kind in CHANGE_KINDS}
    for mode, item in results[file_name].items():
        adaptation = item["adaptation"][str(history)]
        for kind in CHANGE_KINDS:
            observing = adaptation[kind]["observing"]
            lines[kind][mode] = {
                name: list(zip(observing, adaptation[kind][f"{name}_shares"], strict=True)) for name in LAYERS
            }
    return file_name, history, lines


def _position(x0: float, x_max: float, x: float, y: float) -> tuple[float, float]:
    """SVG pixels of (``x`` observing scans, share ``y``) in the axes whose left edge is ``x0``."""
    return x0 + PANEL_W * x / x_max, TOP + PANEL_H * (1.0 - y)


def _ticks(x_max: int) -> list[int]:
    step = 5 if x_max <= 20 else 10
    return list(range(0, x_max + 1, step))


def svg(results: dict[str, Any]) -> str:
    """The whole figure, from bench.json's "changes"."""
    file_name, history, lines = series(results)
    ends = [
        points[-1][0] for per_mode in lines.values() for maps in per_mode.values() for points in maps.values()
    ]
    x_max = max(ends, default=0) or 1
    modes = list(next(iter(lines.values())))
    title = f"8. share of a change's cells right after {history} scans of history ({file_name})"
    parts = [svg_text(10, 20, title, weight="bold")]
    for index, (kind, per_mode) in enumerate(lines.items()):
        x0 = LEFT + index * (PANEL_W + GAP)
        parts.append(svg_text(x0 + PANEL_W / 2, TOP - 10, kind, anchor="middle", weight="bold"))
        parts.append(
            f'<rect class="axes" x="{x0}" y="{TOP}" width="{PANEL_W}" height="{PANEL_H}" '
            f'fill="none" stroke="#444"/>'
        )
        for share in (0.0, 0.5, 1.0):
            parts.append(svg_text(x0 - 4, _position(x0, x_max, 0, share)[1] + 4, f"{share:g}", anchor="end"))
        for tick in _ticks(x_max):
            parts.append(
                svg_text(_position(x0, x_max, tick, 0)[0], TOP + PANEL_H + 15, str(tick), anchor="middle")
            )
        _, target = _position(x0, x_max, 0, RIGHT_SHARE)
        parts.append(
            f'<line class="target" x1="{x0}" y1="{target:.1f}" x2="{x0 + PANEL_W}" y2="{target:.1f}" '
            f'stroke="#2e8b57" stroke-width="1" stroke-dasharray="2 2"/>'
        )
        for index, mode in enumerate(modes):
            colour = COLOURS[index % len(COLOURS)]
            for name, points in per_mode[mode].items():
                coordinates = " ".join("{:.1f},{:.1f}".format(*_position(x0, x_max, x, y)) for x, y in points)
                parts.append(
                    f'<polyline points="{coordinates}" fill="none" stroke="{colour}" stroke-width="1.5"'
                    f"{DASHES[name]}><title>{escape(mode)}, {name}</title></polyline>"
                )
    bottom = TOP + PANEL_H + 34
    parts.append(
        svg_text(
            LEFT, bottom, f"x: observing scans after the change; green: {RIGHT_SHARE:g} of the cells right"
        )
    )
    for index, mode in enumerate(modes):
        row, column = divmod(index, LEGEND_COLUMNS)
        x, y = LEFT + column * 220, bottom + 22 + 20 * row
        colour = COLOURS[index % len(COLOURS)]
        parts.append(
            f'<line x1="{x}" y1="{y - 4}" x2="{x + 24}" y2="{y - 4}" stroke="{colour}" stroke-width="3"/>'
        )
        parts.append(svg_text(x + 30, y, mode))
    below = bottom + 24 + 20 * ((len(modes) - 1) // LEGEND_COLUMNS + 1)
    parts.append(svg_text(LEFT, below, "solid: raw map, dashed: filtered map"))
    return document(LEFT + len(lines) * (PANEL_W + GAP), below + 12, parts)


def write_changes_plot(path: Path, results: dict[str, Any]) -> Path:
    path.write_text(svg(results))
    return path
