"""mrf_bench's plots (bench.plot: bench.png/.svg, bench.plot_changes: changes.png/.svg), drawn
from results dicts and saved JSON, checked on their lines and pixels."""

from __future__ import annotations

import json
from xml.etree import ElementTree

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from mrf_occupancy_ros.bench import main as bench_main
from mrf_occupancy_ros.bench import plot, plot_changes
from mrf_occupancy_ros.bench.changes import CHANGE_KINDS, RIGHT_SHARE
from mrf_occupancy_ros.files.figures import save
from support.images import pixel_at, read_png
from support.paths import DOCS

SVG = "{http://www.w3.org/2000/svg}"
MODES = ("accumulate", "clamp", "detect 10")


PEOPLE = {"crossed_cells": 100, "raw_occupied_share": 0.0, "filtered_occupied_share": 0.0}


def adaptation(scale: float) -> dict:
    """Four scans after the change, of which the second observes nothing: 0, 5, 5, 10 observing."""
    kind = {"cells": 18, "observing": [0, 5, 5, 10], "raw": None, "filtered": None}
    kind |= {"raw_shares": [0.0, 0.5 * scale, 0.5 * scale, scale], "filtered_shares": [0.0, 0.25, 0.25, 0.5]}
    return dict.fromkeys(CHANGE_KINDS, kind) | {"changed_cells": 0}


def results() -> dict:
    per_mode = {
        mode: {
            "adaptation": {"60": adaptation(0.5), "600": adaptation(1.0)},
            "people": PEOPLE,
            "cost_ratio": 1.0,
        }
        for mode in MODES
    }
    return {"histories": [60, 600], "scans_after": 4, "first.yaml": per_mode, "second.yaml": per_mode}


def close_to(rgb: np.ndarray, colour: str, tolerance: int = 40) -> bool:
    return bool(np.abs(rgb.astype(int) - np.array(to_rgb(colour)) * 255).max() <= tolerance)


def test_one_line_per_mode_and_map_in_each_kinds_axes_for_the_longest_history(tmp_path):
    figure = plot_changes.figure(results())
    assert (
        figure.get_suptitle() == "8. share of a change's cells right after 600 scans of history (first.yaml)"
    )
    assert [ax.get_title() for ax in figure.axes] == list(CHANGE_KINDS)
    (legend,) = figure.legends
    assert [text.get_text() for text in legend.get_texts()] == list(MODES)
    second = figure.axes[1]
    lines = second.get_lines()
    assert len(lines) == len(MODES) * 2 + 1  # raw and filtered per mode, and the target
    assert [line.get_linestyle() for line in lines[:2]] == ["-", "--"]
    raw = lines[2 * (len(MODES) - 1)]  # the last mode's raw line (history 600): 10 scans, all right
    assert list(raw.get_xdata()) == [0, 5, 5, 10] and list(raw.get_ydata()) == [0.0, 0.5, 0.5, 1.0]
    assert list(lines[-1].get_ydata()) == [RIGHT_SHARE, RIGHT_SHARE]
    pixels = read_png(save(figure, tmp_path / "changes.png"))
    assert close_to(pixel_at(second, 5.0, 0.5, pixels), plot_changes.COLOURS[len(MODES) - 1])
    assert close_to(pixel_at(second, 7.5, 0.75, pixels), plot_changes.COLOURS[len(MODES) - 1])
    assert close_to(pixel_at(second, 2.0, RIGHT_SHARE, pixels), plot_changes.TARGET_COLOUR, 90)
    assert pixel_at(second, 2.0, 0.6, pixels).min() > 240  # nothing drawn there


def test_changes_png_and_svg_are_redrawn_from_a_saved_changes_json(tmp_path, capsys):
    saved = tmp_path / "changes.json"
    saved.write_text(json.dumps({"machine": {}, "changes": results()}))
    assert plot_changes.main([str(saved), str(tmp_path / "out")]) == 0
    assert read_png(tmp_path / "out" / "changes.png").shape[2] == 3
    assert ElementTree.parse(tmp_path / "out" / "changes.svg").getroot().tag == f"{SVG}svg"
    saved.write_text(json.dumps({"machine": {}}))
    assert plot_changes.main([str(saved), str(tmp_path / "none")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "no item 8" in error


def test_bench_png_has_a_panel_per_item_with_bars_to_scale_and_the_target(tmp_path, capsys):
    measured = json.loads((DOCS / "performance" / "bench.json").read_text())
    figure = plot.figure(measured)
    panels = plot.panels(measured)
    assert [ax.get_title(loc="left") for ax in figure.axes] == [title for title, _, _ in panels]
    ax = figure.axes[0]
    _, bars, target = panels[0]
    widths = [patch.get_width() for patch in ax.patches]
    assert widths == pytest.approx([value for _, value in bars])
    assert [label.get_text() for label in ax.get_yticklabels()] == [label for label, _ in bars]
    pixels = read_png(save(figure, tmp_path / "bench.png"))
    assert close_to(pixel_at(ax, bars[0][1] / 2, 0, pixels), plot.COLOURS[0])  # the first bar
    assert pixel_at(ax, bars[0][1] * 1.1, 0, pixels).min() > 240  # past its end
    dashes = [pixel_at(ax, target, y, pixels) for y in np.linspace(0.3, 0.7, 9)]  # between the bars
    assert any(close_to(rgb, plot.TARGET_COLOUR) for rgb in dashes)
    assert not any(close_to(pixel_at(ax, target * 0.9, y, pixels), plot.TARGET_COLOUR) for y in (0.4, 0.5))
    assert plot.main([str(DOCS / "performance" / "bench.json"), str(tmp_path / "out")]) == 0
    assert {path.name for path in (tmp_path / "out").iterdir()} == {"bench.png", "bench.svg"}
    assert plot.main([str(tmp_path / "missing.json"), str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_mrf_bench_writes_the_changes_plot_only_when_item_8_ran(tmp_path, monkeypatch):
    measured = {"changes": results()}
    monkeypatch.setattr(bench_main, "run", lambda args, log: measured)
    monkeypatch.setattr(bench_main, "table", lambda results: "")
    monkeypatch.setattr(bench_main, "write_plot", lambda out, results: [(out / "bench.svg").write_text("")])
    bench_main.main(["--out", str(tmp_path / "with")])
    assert ElementTree.parse(tmp_path / "with" / "changes.svg").getroot().tag == f"{SVG}svg"
    assert (tmp_path / "with" / "changes.png").exists()
    measured = {}
    bench_main.main(["--out", str(tmp_path / "without")])
    assert (tmp_path / "without" / "bench.svg").exists() and not (
        tmp_path / "without" / "changes.svg"
    ).exists()
