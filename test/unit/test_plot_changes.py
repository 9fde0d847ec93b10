"""mrf_bench item 8's plot (changes.svg) from a synthetic results["changes"]."""

from __future__ import annotations

from xml.etree import ElementTree

import pytest

from mrf_occupancy_ros.bench import main as bench_main
from mrf_occupancy_ros.bench.changes import CHANGE_KINDS
from mrf_occupancy_ros.bench.plot_changes import svg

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


def points(polyline: ElementTree.Element) -> list[tuple[float, float]]:
    return [tuple(map(float, pair.split(","))) for pair in polyline.get("points").split()]


def test_one_polyline_per_mode_and_map_in_each_kinds_axes_for_the_longest_history():
    root = ElementTree.fromstring(svg(results()))
    texts = [text.text for text in root.iter(f"{SVG}text")]
    assert "8. share of a change's cells right after 600 scans of history (first.yaml)" in texts
    assert set(CHANGE_KINDS) <= set(texts) and set(MODES) <= set(texts)
    axes = [rect for rect in root.iter(f"{SVG}rect") if rect.get("class") == "axes"]
    assert len(axes) == len(CHANGE_KINDS)
    lines = root.findall(f"{SVG}polyline")
    assert len(lines) == len(CHANGE_KINDS) * len(MODES) * 2
    titles = [line.find(f"{SVG}title").text for line in lines]
    assert titles[:2] == ["accumulate, raw", "accumulate, filtered"]
    assert [line.get("stroke-dasharray") is not None for line in lines[:2]] == [False, True]
    x, y, width, height = (float(axes[1].get(key)) for key in ("x", "y", "width", "height"))
    # The second kind's axes: 10 observing scans at the right edge, share 0 at the bottom.
    raw = points(lines[len(MODES) * 2])
    assert raw[0] == (x, y + height)
    assert raw[1] == pytest.approx((x + width / 2, y + height / 2), abs=0.05)  # 5 scans, 0.5 right
    assert raw[3] == pytest.approx((x + width, y), abs=0.05)  # 10 scans, all right (history 600)
    target = [line for line in root.iter(f"{SVG}line") if line.get("class") == "target"][1]
    assert float(target.get("y1")) == pytest.approx(y + 0.1 * height, abs=0.05)
    assert float(target.get("x1")) == x and float(target.get("x2")) == x + width


def test_mrf_bench_writes_changes_svg_only_when_item_8_ran(tmp_path, monkeypatch):
    measured = {"changes": results()}
    monkeypatch.setattr(bench_main, "run", lambda args, log: measured)
    monkeypatch.setattr(bench_main, "table", lambda results: "")
    monkeypatch.setattr(bench_main, "write_plot", lambda path, results: path.write_text("<svg/>"))
    bench_main.main(["--out", str(tmp_path / "with")])
    assert ElementTree.parse(tmp_path / "with" / "changes.svg").getroot().tag == f"{SVG}svg"
    measured = {}
    bench_main.main(["--out", str(tmp_path / "without")])
    assert (tmp_path / "without" / "bench.svg").exists() and not (
        tmp_path / "without" / "changes.svg"
    ).exists()
