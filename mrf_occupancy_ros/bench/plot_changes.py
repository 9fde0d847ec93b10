"""mrf_bench item 8's plot (changes.png and changes.svg, matplotlib): per kind of change,
the share of its cells that read right against the observing scans after the change, one
line per mode and map.

    python -m mrf_occupancy_ros.bench.plot_changes RESULTS_JSON OUTDIR

redraws them from a saved changes.json (or a bench.json holding item 8) without rerunning.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..files.figures import new_figure, save
from .changes import CHANGE_KINDS, LAYERS, RIGHT_SHARE
from .plot import redraw

if TYPE_CHECKING:
    from matplotlib.figure import Figure

COLOURS = ("#7f7f7f", "#c0392b", "#9ecae1", "#6baed6", "#3182bd", "#08519c", "#041f4a")
"""Accumulation grey, clamping red, change detection blue, darker the larger change_scans."""
TARGET_COLOUR = "#2e8b57"
STYLES = {"raw": "-", "filtered": "--"}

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


def figure(results: dict[str, Any]) -> Figure:
    """The whole figure, from bench.json's "changes": one axes per kind of change (x:
    observing scans after the change, y: share of its cells right), a line per mode and
    map (solid raw, dashed filtered), the RIGHT_SHARE target dotted green."""
    file_name, history, lines = series(results)
    drawing = new_figure((3.2 * len(lines) + 0.6, 3.9))
    drawing.suptitle(
        f"8. share of a change's cells right after {history} scans of history ({file_name})",
        fontweight="bold",
        fontsize=11,
    )
    axes = drawing.subplots(1, len(lines), sharey=True, squeeze=False)[0]
    for ax, (kind, per_mode) in zip(axes, lines.items(), strict=True):
        for index, (mode, maps) in enumerate(per_mode.items()):
            for name, points in maps.items():
                x, y = zip(*points, strict=True) if points else ((), ())
                label = mode if name == "raw" else None
                ax.plot(x, y, STYLES[name], color=COLOURS[index % len(COLOURS)], linewidth=1.5, label=label)
        ax.axhline(RIGHT_SHARE, color=TARGET_COLOUR, linestyle=":", linewidth=1)
        ax.set_title(kind, fontweight="bold", fontsize=10)
        ax.set_xlabel("observing scans after the change", fontsize=9)
        ax.set_xlim(left=0)
        ax.set_ylim(-0.02, 1.02)
        ax.tick_params(labelsize=8)
    axes[0].set_ylabel("share of the cells right")
    handles, labels = axes[0].get_legend_handles_labels()  # one line per mode
    legend = drawing.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 7))
    note = f"solid: raw map, dashed: filtered map; dotted green: {RIGHT_SHARE:g} of the cells right"
    legend.set_title(note, prop={"size": 8})
    return drawing


def write_changes_plot(out: Path, results: dict[str, Any]) -> list[Path]:
    """changes.png and changes.svg in ``out``, from results["changes"]."""
    drawing = figure(results)
    return [save(drawing, out / "changes.png"), save(drawing, out / "changes.svg")]


def main(argv: list[str] | None = None) -> int:
    """Redraw changes.png and .svg from changes.json or bench.json."""
    return redraw("plot_changes", argv, write_changes_plot, part=("changes", "item 8"))


if __name__ == "__main__":
    sys.exit(main())
