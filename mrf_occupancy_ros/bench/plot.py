"""mrf_bench's plot: one horizontal bar panel per measured item, with its target, as SVG."""

from __future__ import annotations

from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

WIDTH, LABEL_WIDTH, BAR_HEIGHT, GAP = 760, 300, 18, 6
PLOT_WIDTH = WIDTH - LABEL_WIDTH - 80
COLOURS = ("#3b6ea8", "#9db7d5")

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


def svg_text(x: float, y: float, text: str, anchor: str = "start", weight: str = "normal") -> str:
    """An SVG text element at (``x``, ``y``) px, 12 px sans-serif."""
    return (
        f'<text x="{x:.1f}" y="{y:.1f}" text-anchor="{anchor}" font-weight="{weight}" '
        f'font-family="sans-serif" font-size="12">{escape(text)}</text>'
    )


def svg(results: dict[str, Any]) -> str:
    """The whole figure."""
    parts, y = [], 24.0
    machine = results["machine"]
    parts.append(
        svg_text(
            10,
            y,
            f"mrf_bench on {machine['cpu']}, {machine['cores']} cores ({results['engine']})",
            weight="bold",
        )
    )
    y += 16
    for title, bars, target in panels(results):
        y += 14
        parts.append(svg_text(10, y, title, weight="bold"))
        y += 8
        scale = max([value for _, value in bars] + [target or 0.0]) or 1.0
        top = y
        for k, (label, value) in enumerate(bars):
            length = PLOT_WIDTH * value / scale
            parts.append(svg_text(LABEL_WIDTH - 8, y + BAR_HEIGHT - 5, label, anchor="end"))
            parts.append(
                f'<rect x="{LABEL_WIDTH}" y="{y:.1f}" width="{length:.1f}" height="{BAR_HEIGHT}" '
                f'fill="{COLOURS[k % 2]}"/>'
            )
            parts.append(svg_text(LABEL_WIDTH + length + 4, y + BAR_HEIGHT - 5, f"{value:g}"))
            y += BAR_HEIGHT + GAP
        if target is not None:
            x = LABEL_WIDTH + PLOT_WIDTH * target / scale
            parts.append(
                f'<line x1="{x:.1f}" y1="{top - 3:.1f}" x2="{x:.1f}" y2="{y - GAP + 3:.1f}" '
                f'stroke="#c0392b" stroke-width="2" stroke-dasharray="4 3"/>'
            )
            parts.append(svg_text(x, top - 5, f"target {target:g}", anchor="middle"))
        y += 6
    return document(WIDTH, y + 10, parts)


def document(width: float, height: float, parts: list[str]) -> str:
    """An SVG document of ``width`` x ``height`` px holding ``parts`` on white."""
    body = "\n".join(parts)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
        f'viewBox="0 0 {width:.0f} {height:.0f}">\n'
        f'<rect width="100%" height="100%" fill="white"/>\n{body}\n</svg>\n'
    )


def write_plot(path: Path, results: dict[str, Any]) -> Path:
    path.write_text(svg(results))
    return path
