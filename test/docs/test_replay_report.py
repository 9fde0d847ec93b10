"""python -m tools.replay_report: docs/replay.md and its figures, from one command."""

from __future__ import annotations

import json

import numpy as np

from support.images import read_png
from support.paths import DOCS
from tools.replay_report import main


def metric_rows(markdown: str) -> list[str]:
    return [line for line in markdown.splitlines() if line.startswith(("| corridor |", "| office |"))][:4]


def test_report_regenerates_the_committed_metrics_table_and_figures(tmp_path):
    docs = tmp_path / "docs"
    assert main([str(docs)]) == 0
    report = (docs / "replay.md").read_text()
    rows = metric_rows(report)
    assert [row.split(" | ")[3] for row in rows] == ["raw", "filtered", "raw", "filtered"]
    summary = json.loads((tmp_path / "mrf_output" / "report" / "corridor" / "summary.json").read_text())
    raw = summary["metrics"]["raw"]
    assert rows[0].startswith(
        f"| corridor | 96 | {raw['observable_cells']} | raw | {raw['speckle_rate']:.2%} |"
    )
    assert rows[1].endswith(f"| {summary['metrics']['filtered']['brier']:.4f} |")
    for name in ("corridor", "office"):
        assert f"figures/{name}_maps.png" in report
        drawn = read_png(docs / "figures" / f"{name}_maps.png").astype(int)
        committed = read_png(DOCS / "figures" / f"{name}_maps.png").astype(int)
        assert drawn.shape == committed.shape  # the committed figure is current
        assert np.abs(drawn - committed).mean() < 1.0
    assert metric_rows((DOCS / "replay.md").read_text()) == rows  # the committed table is current
    assert "lowers the Brier score (0.1304 -> 0.0926)" in report
