"""mrf_bench's plot: one horizontal bar panel per measured item, with its target, drawn with
matplotlib into bench.png and bench.svg.

    python -m mrf_occupancy_ros.bench.plot BENCH_JSON OUTDIR

redraws them from a saved bench.json without running the benchmark.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..files.figures import new_figure, save

if TYPE_CHECKING:
    from matplotlib.figure import Figure

COLOURS = ("#3b6ea8", "#9db7d5")
TARGET_COLOUR = "#c0392b"
BAR_INCHES, TITLE_INCHES = 0.5, 0.55
"""Height of a panel: BAR_INCHES per bar, plus TITLE_INCHES for its title and axis."""

Bar = tuple[str, float]


def panels(results: dict[str, Any]) -> list[tuple[str, list[Bar], float | None]]:
    """(title, bars, target) of every item measured."""
    out: list[tuple[str, list[Bar], float | None]] = []
    rates: list[Bar] = []
    for name, item in results["throughput"].items():
        clearing = "clearing on" if name == "clear_on_no_return" else "clearing off"
        rates += [
            (f"filtered, {clearing}", item["filtered_scans_per_s"]),
            (f"raw only, {clearing}", item["raw_scans_per_s"]),
        ]
    out.append(
        ("1. scans per second (OctoMap: about 190)", rates, results["targets"]["filtered_scans_per_s"])
    )
    size = results["map_size"]
    out.append(
        (
            "2. ms per scan by map size",
            [
                ("40 m x 40 m map", size["small_map_ms_per_scan"]),
                ("400 m x 400 m map", size["large_map_ms_per_scan"]),
            ],
            None,
        )
    )
    publishing = results["publishing"]
    out.append(
        (
            "3. ms for both OccupancyGrid messages, 4000 x 4000",
            [("build", publishing["build_both_ms"]), ("serialise", publishing["serialize_both_ms"])],
            results["targets"]["build_both_ms"],
        )
    )
    live = results.get("live")
    if live and "error" not in live:
        out.append(
            (
                "4. live at 40 Hz: ms from receipt to integration",
                [("p50", live["latency_ms_p50"]), ("p99", live["latency_ms_p99"])],
                results["targets"]["latency_ms_p99"],
            )
        )
    out.append(
        (
            "5. bytes per map cell",
            [("whole mapper state", size["bytes_per_cell"])],
            results["targets"]["bytes_per_cell"],
        )
    )
    if results["real_data"]:
        logs = [(name, log["scans_per_s"]) for name, log in results["real_data"].items()]
        out.append(("6. real logs replayed, scans per second", logs, None))
    return out


def figure(results: dict[str, Any]) -> Figure:
    """The whole figure: a title naming the machine, then one bar panel per item, its
    target a dashed red line."""
    items = panels(results)
    heights = [len(bars) * BAR_INCHES + TITLE_INCHES for _, bars, _ in items]
    drawing = new_figure((8.0, sum(heights) + 0.5))
    machine = results["machine"]
    drawing.suptitle(
        f"mrf_bench on {machine['cpu']}, {machine['cores']} cores ({results['engine']})", fontweight="bold"
    )
    axes = drawing.subplots(len(items), 1, squeeze=False, height_ratios=heights)[:, 0]
    for ax, (title, bars, target) in zip(axes, items, strict=True):
        labels, values = [label for label, _ in bars], [value for _, value in bars]
        rows = range(len(bars))
        drawn = ax.barh(rows, values, color=[COLOURS[k % 2] for k in rows], height=0.7)
        ax.bar_label(drawn, labels=[f"{value:g}" for value in values], padding=3, fontsize=8)
        ax.set_yticks(rows, labels, fontsize=9)
        ax.invert_yaxis()
        ax.set_title(title, loc="left", fontsize=10, fontweight="bold")
        top = max([*values, target or 0.0]) or 1.0
        ax.set_xlim(0, top * 1.18)
        ax.tick_params(axis="x", labelsize=8)
        if target is not None:
            ax.axvline(target, color=TARGET_COLOUR, linestyle="--", linewidth=1.5)
            ax.annotate(
                f"target {target:g}", (target, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -2),
                textcoords="offset points", va="top", fontsize=8, color=TARGET_COLOUR,
            )  # fmt: skip
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    return drawing


def write_plot(out: Path, results: dict[str, Any]) -> list[Path]:
    """bench.png and bench.svg in ``out``."""
    drawing = figure(results)
    return [save(drawing, out / "bench.png"), save(drawing, out / "bench.svg")]


def redraw(
    program: str,
    argv: list[str] | None,
    write: Callable[[Path, dict[str, Any]], list[Path]],
    part: tuple[str, str] | None = None,
) -> int:
    """``python -m mrf_occupancy_ros.bench.PROGRAM RESULTS_JSON OUTDIR``: ``write`` the
    figures of a saved results file (of its ``part``: key and what it is, if given) into
    OUTDIR; errors in one line on stderr, exit 2."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(f"usage: python -m mrf_occupancy_ros.bench.{program} RESULTS_JSON OUTDIR", file=sys.stderr)
        return 2
    try:
        results = json.loads(Path(argv[0]).read_text())
        if part is not None:
            key, what = part
            if key not in results:
                raise KeyError(f"no {what} ({key!r}) in it")
            results = results[key]
        Path(argv[1]).mkdir(parents=True, exist_ok=True)
        written = write(Path(argv[1]), results)
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as error:
        print(f"bench.{program}: cannot draw {argv[0]}: {type(error).__name__}: {error}", file=sys.stderr)
        return 2
    print(f"bench.{program}: wrote {', '.join(str(path) for path in written)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Redraw bench.png and bench.svg from a saved bench.json."""
    return redraw("plot", argv, write_plot)


if __name__ == "__main__":
    sys.exit(main())
