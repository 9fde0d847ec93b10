"""The filter study's report: the targets of the gated mode, the RESULTS part of
docs/filtering.md (markdown tables from the study's numbers) and a figure of each
simulated world's maps under each filter mode."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mrf_occupancy_ros.core.grid import CellBox
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import FilterMode
from mrf_occupancy_ros.evaluation.metrics import truth_values
from mrf_occupancy_ros.evaluation.truth import World
from mrf_occupancy_ros.files.figures import save, side_by_side

from .filter_variants import GATED, HEADLINE, HELDOUT_SWEEP, PAPER, SEED_VARIANTS, SWEEP
from .heldout_maps import table as heldout_table
from .heldout_maps import wins

if TYPE_CHECKING:
    from matplotlib.figure import Figure

BEGIN, END = "<!-- RESULTS BEGIN (python -m tools.filter_study) -->", "<!-- RESULTS END -->"
SIM_COLUMNS = (
    ("speckle_rate", "speckle", ".2%"),
    ("false_occupied_rate", "free called occ.", ".2%"),
    ("free_recall", "free recall", ".1%"),
    ("wall_recall", "wall recall", ".1%"),
    ("wall_recall_1cell", "wall recall 1 cell", ".1%"),
    ("brier", "Brier", ".4f"),
)
"""(metric key, column label, format) of the simulated worlds' tables."""


def modes_figure(
    path: Path,
    truth: World,
    raw: OnlineMapper,
    maps: dict[str, OnlineMapper],
    paths: Sequence[np.ndarray] = (),
    title: str = "the ground truth, the raw map and each filter mode's map",
) -> Figure:
    """A PNG at ``path`` of the ground truth, ``raw``'s raw map and the published map of each
    of ``maps`` (label: online mapper of the same scans at the raw map's resolution, so on
    the same lattice; a mode with a wider margin grows another grid, shown over the raw
    map's box), in metres of the maps' frame, the laser's ``paths`` over them, under
    ``title``; returns the figure drawn."""
    values = [truth_values(truth, raw.raw_values.shape, raw.resolution, raw.origin), raw.raw_values]
    for label, mapper in maps.items():
        if mapper.resolution != raw.resolution:
            raise ValueError(f"the {label} map is not on the raw map's lattice")
        values.append(_on_box(mapper, raw.grid.box))
    path.parent.mkdir(parents=True, exist_ok=True)
    labels = ["truth", "raw", *maps]
    figure = side_by_side(values, labels, raw.resolution, raw.origin, title=title, paths=paths)
    save(figure, path)
    return figure


def _on_box(mapper: OnlineMapper, box: CellBox) -> np.ndarray:
    """``mapper``'s published values over ``box`` (global cells), -1 beyond its grid."""
    grid = mapper.grid.box
    common = CellBox(max(box.x0, grid.x0), max(box.y0, grid.y0), min(box.x1, grid.x1), min(box.y1, grid.y1))
    out = np.full((box.y1 - box.y0, box.x1 - box.x0), -1, dtype=np.int8)
    if common.x0 < common.x1 and common.y0 < common.y1:
        rows, cols = mapper.grid.slices(common)
        target = (
            slice(common.y0 - box.y0, common.y1 - box.y0),
            slice(common.x0 - box.x0, common.x1 - box.x0),
        )
        out[target] = mapper.filtered_values[rows, cols]
    return out


def seed_markdown(name: str, runs: list[dict[str, dict[str, float]]]) -> list[str]:
    """The means over seeds, and for each gated rule on how many seeds it meets each quality
    target (wall recall, speckle, Brier)."""

    def held(label: str) -> str:
        maps = [(run[label], run[PAPER.label], run["raw"]) for run in runs]
        counts = (
            sum(g["wall_recall"] >= r["wall_recall"] for g, _, r in maps),
            sum(g["speckle_rate"] <= 1.5 * p["speckle_rate"] for g, p, _ in maps),
            sum(g["brier"] <= p["brier"] for g, p, _ in maps),
        )
        return " / ".join(map(str, counts))

    present = [variant for variant in SEED_VARIANTS if variant.label in runs[0]]
    maps = [("raw", False), *((variant.label, variant.filter_mode == "gated") for variant in present)]
    rows = [
        [
            label,
            *(f"{np.mean([run[label][key] for run in runs]):{spec}}" for key, _, spec in SIM_COLUMNS),
            held(label) if gated else "",
        ]
        for label, gated in maps
    ]
    return [
        "",
        f"**{name}**, {len(runs)} runs of mrf_sim (seeds 1-{len(runs)}; seed 1 is the bundled bag), batch "
        f"maps, means over the runs. The last column counts the runs in which a gated map meets "
        f"its targets: wall recall ≥ raw / speckle ≤ 1.5 × paper / Brier ≤ paper.",
        "",
        *_table(["map", *(label for _, label, _ in SIM_COLUMNS), "runs meeting targets"], rows),
    ]


def targets(worlds: dict[str, Any], logs: dict[str, Any]) -> list[tuple[str, str, float, str, float, bool]]:
    """The issue's targets for the gated mode: (where, what, gated, bound name, bound, met)."""
    rows = []
    for name, world in worlds.items():
        raw, paper, gated = world["raw"], world["online"][PAPER.label], world["online"][GATED.label]
        rows += [
            (name, "wall recall ≥ raw", gated["wall_recall"], "raw", raw["wall_recall"], True),
            (
                name,
                "speckle ≤ 1.5 × paper",
                gated["speckle_rate"],
                "1.5 × paper",
                1.5 * paper["speckle_rate"],
                False,
            ),
            (name, "Brier ≤ paper", gated["brier"], "paper", paper["brier"], False),
            (name, "per-scan cost ≤ 2 × paper", gated["scan_ms"], "2 × paper", 2.0 * paper["scan_ms"], False),
        ]
    for name, log in logs.items():
        raw, gated = log["raw"]["endpoints_on_occupied"], log["online"][GATED.label]["endpoints_on_occupied"]
        rows.append((name, "end points on occupied ≥ raw", gated, "raw", raw, True))
    return [(where, what, value, bound_name, bound, value >= bound if at_least else value <= bound)
            for where, what, value, bound_name, bound, at_least in rows]  # fmt: skip


def _cell(value: float | int, spec: str) -> str:
    return f"{value:{spec}}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        f"| {' | '.join(header)} |",
        f"|{'---|' * len(header)}",
        *(f"| {' | '.join(row)} |" for row in rows),
    ]


def results_markdown(
    worlds: dict[str, Any],
    logs: dict[str, Any],
    repeats: int,
    seeds: dict[str, list[Any]] | None = None,
    heldout: dict[str, Any] | None = None,
    heldout_setting: str = "config/real_lidar.yaml",
) -> str:
    """The RESULTS part of docs/filtering.md (``seeds``: seed_runs by world; ``heldout``:
    filter_study.held_out_source by recording)."""
    met = targets(worlds, logs)
    lines = [
        f"Targets of the gated mode (paper kernel n_v = 3, σ² = 0.25), {sum(row[-1] for row in met)} of "
        f"{len(met)} met:",
        "",
        *_table(
            ["where", "target", "gated", "bound", "met"],
            [
                [w, what, f"{v:.4g}", f"{bn} = {b:.4g}", "yes" if ok else "**no**"]
                for w, what, v, bn, b, ok in met
            ],
        ),
    ]
    metric_header = [label for _, label, _ in SIM_COLUMNS]
    for name, world in worlds.items():
        lines += ["", f"**{name}**, online maps (per-scan cost: median of {repeats} alternating runs):", ""]
        rows = [["raw", *(_cell(world["raw"][key], spec) for key, _, spec in SIM_COLUMNS), "", ""]]
        rows += [
            [label, *(_cell(m[key], spec) for key, _, spec in SIM_COLUMNS), f"{m['scan_ms']:.3f}",
             str(m["batch_disagreements"])]
            for label, m in world["online"].items()
        ]  # fmt: skip
        lines += _table(["map", *metric_header, "ms per scan", "cells ≠ batch"], rows)
    if logs:
        lines += [
            "",
            "**Real logs**, online maps: share of scan end points on occupied cells (occupied cells):",
            "",
        ]
        labels = ["raw", *(variant.label for variant in HEADLINE)]
        rows = []
        for name, log in logs.items():
            results = [log["raw"], *(log["online"][variant.label] for variant in HEADLINE)]
            rows.append(
                [name, *(f"{r['endpoints_on_occupied']:.3f} ({r['occupied_cells']})" for r in results)]
            )
        lines += _table(["log", *labels], rows)
    if heldout:
        lines += heldout_markdown(heldout, heldout_setting)
    for name, runs in (seeds or {}).items():
        lines += seed_markdown(name, runs)
    lines += ["", "Sweep (batch from the same raw maps):", ""]
    header = ["filter"] + [
        f"{name} {label}" for name in worlds for label in ("speckle", "wall recall", "Brier")
    ]
    header += [f"{name} end points" for name in logs]
    rows = []
    for variant in SWEEP:
        row = [variant.label]
        for world in worlds.values():
            m = world["sweep"][variant.label]
            row += [f"{m['speckle_rate']:.2%}", f"{m['wall_recall']:.1%}", f"{m['brier']:.4f}"]
        row += [f"{log['sweep'][variant.label]['endpoints_on_occupied']:.3f}" for log in logs.values()]
        rows.append(row)
    lines += _table(header, rows)
    if not logs:
        lines += ["", "(The real logs were not found, so their rows are missing.)"]
    return "\n".join(lines) + "\n"


def heldout_markdown(heldout: dict[str, Any], setting: str = "config/real_lidar.yaml") -> list[str]:
    """The held-out part of the results: the online maps of every mode on each recording,
    each mode's verdict against the raw map, and the batch sweep's means."""
    online = {name: source["online"] for name, source in heldout.items()}
    verdicts = {
        mode: sum(wins(maps[mode], maps["raw"]) for maps in online.values()) for mode in FilterMode.values()
    }
    lines = [
        "",
        "**Held-out beams** (heldout_maps; every 10th scan of each recording kept out of the map, "
        f"{setting}, online maps): hit, blocked and "
        "unknown of the trinary map, log-loss and Brier of the scale map. A mode beats the raw map "
        "when its hit rate is ≥ raw and its blocked rate ≤ raw, one of them strictly, and its "
        "log-loss is lower. Recordings where each mode beats raw: "
        + ", ".join(f"{mode} {count} of {len(online)}" for mode, count in verdicts.items())
        + ".",
        "",
        *heldout_table(online, ("raw", *FilterMode.values())),
        "",
        "Held-out sweep (batch from the same raw maps; means over the recordings):",
        "",
    ]
    rows = []
    for variant in HELDOUT_SWEEP:
        scored = [(source["sweep"][variant.label], source["online"]["raw"]) for source in heldout.values()]
        means = [
            float(np.mean([s[key] for s, _ in scored])) for key in ("hit_rate", "blocked_rate", "log_loss")
        ]
        beaten = sum(wins(s, raw) for s, raw in scored)
        rows.append(
            [
                variant.label,
                f"{means[0]:.3f}",
                f"{means[1]:.4f}",
                f"{means[2]:.4f}",
                f"{beaten} of {len(scored)}",
            ]
        )
    return lines + _table(["filter", "hit", "blocked", "log-loss", "beats raw"], rows)


def write_results(document: Path, results: str) -> None:
    """Replace the text between the RESULTS markers of ``document`` by ``results``."""
    text = document.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{document} has no {BEGIN} ... {END} section")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    document.write_text(f"{head}{BEGIN}\n{results}{END}{tail}")
