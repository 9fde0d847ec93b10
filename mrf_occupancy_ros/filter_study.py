"""The filter modes measured: raw, the paper's filter, the exact kernel and the gated mode,
on the simulated worlds (the replay metrics against ground truth) and on the real CARMEN
logs (end-point consistency), over a range of n_v and sigma^2. Writes the results part of
docs/filtering.md (between its RESULTS markers) and docs/filtering/filter_study.json.

    python -m mrf_occupancy_ros.filter_study [--docs DIR] [--datasets DIR] [--repeats N] [--seeds N]

Headline variants are mapped online, scan by scan, exactly as the node maps (the filter
mode set as a parameter), and their per-scan cost is the median integration time of the
replay, taken in alternating runs of this one process. The sweep rows are computed in
batch from the same raw map (F = v_n (*) L, the gated map from L and F): they differ from
an online run only by the float rounding of F, and the table says how many cells of the
headline maps the two ways disagree on. With ``--seeds N`` (default 10) each world is also
simulated N times (mrf_sim seeds 1 to N; seed 1 is the bundled bag) and mapped in batch, so
the report says how often the gated mode's targets hold, not only on the bundled run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bag_io import BagError
from .bag_mapping import MappingResult, ReplayError, map_bags, plan_bag
from .carmen import CarmenError, parse_log, read_lines
from .carmen_import import import_log
from .conversions import occupancy_values, probability
from .filter_modes import published_log_odds
from .filtering import dilate_known, filter_map
from .mapper import FilterConfig, OnlineMapper
from .metrics import Visibility, align, map_metrics, visibility
from .params import ParamsError, Value, load_params_file
from .real_data import DEFAULT_DATASETS, DEFAULT_PARAMS, REPO, consistency, log_endpoints
from .replay import bundled_bag
from .sim_cli import simulate
from .worlds import World

WORLDS = ("corridor", "office")
BEGIN, END = "<!-- RESULTS BEGIN (python -m mrf_occupancy_ros.filter_study) -->", "<!-- RESULTS END -->"
SIM_COLUMNS = (
    ("speckle_rate", "speckle", ".2%"),
    ("false_occupied_rate", "free called occ.", ".2%"),
    ("free_recall", "free recall", ".1%"),
    ("wall_recall", "wall recall", ".1%"),
    ("wall_recall_1cell", "wall recall 1 cell", ".1%"),
    ("brier", "Brier", ".4f"),
)
REAL_COLUMNS = (
    ("endpoints_on_occupied", "end points on occupied", ".3f"),
    ("occupied_cells", "occupied cells", "d"),
    ("free_share", "free share of known", ".3f"),
)


@dataclass(frozen=True)
class Variant:
    """One filtered map: the kernel (paper n_v x n_v, or exact) and the filter mode."""

    kernel_mode: str
    size: int
    sigma2: float
    filter_mode: str
    line_test: bool = True  # gated only; without it (the earlier rule) in batch, not a mode of the node

    @property
    def label(self) -> str:
        kernel = f"paper n_v={self.size}" if self.kernel_mode == "paper" else "exact"
        rule = "" if self.line_test else " (no line test)"
        return f"{kernel} σ²={self.sigma2:g} {self.filter_mode}{rule}"

    def params(self) -> dict[str, Value]:
        return {
            "kernel_mode": self.kernel_mode,
            "kernel_size": self.size,
            "sigma2": self.sigma2,
            "filter_mode": self.filter_mode,
        }

    def filter_config(self) -> FilterConfig:
        return FilterConfig(self.kernel_mode, self.size, self.sigma2, filter_mode=self.filter_mode)


PAPER, EXACT = Variant("paper", 3, 0.25, "linear"), Variant("exact", 3, 0.25, "linear")
GATED, EXACT_GATED = Variant("paper", 3, 0.25, "gated"), Variant("exact", 3, 0.25, "gated")
NO_LINE_TEST = Variant("paper", 3, 0.25, "gated", line_test=False)
HEADLINE = (PAPER, EXACT, GATED, EXACT_GATED)
SEED_VARIANTS = (PAPER, GATED, NO_LINE_TEST)
SWEEP = (
    *(
        Variant(kernel, size, sigma2, mode)
        for kernel, sizes in (("paper", (3, 5, 7)), ("exact", (3,)))
        for size in sizes
        for sigma2 in (0.1, 0.25, 1.0)
        for mode in ("linear", "gated")
    ),
    NO_LINE_TEST,
)


def batch_layers(mapper: OnlineMapper, variant: Variant) -> tuple[np.ndarray, np.ndarray]:
    """(OccupancyGrid values, log-odds) of ``variant`` computed in batch from the mapper's
    raw map: F = v_n (*) L, then the filter mode's map, classified by the output thresholds."""
    config = variant.filter_config()
    kernel = config.kernel()
    filtered = filter_map(mapper.raw, kernel)
    known = dilate_known(mapper.observed, kernel.shape[0] // 2, pad=False)
    output = mapper.config.output
    shown = published_log_odds(
        variant.filter_mode, mapper.raw, filtered, mapper.observed, mapper.config.gate, variant.line_test
    )
    values = occupancy_values(shown, known, "trinary", output.occupied_thresh, output.free_thresh)
    return values, shown


@dataclass
class Headline:
    """The online maps of the headline variants and their per-scan cost (ms, median)."""

    maps: dict[Variant, OnlineMapper]
    scan_ms: dict[Variant, float]


def map_headline(run: Callable[[Variant], tuple[OnlineMapper, list[float]]], repeats: int) -> Headline:
    """Each headline variant mapped online ``repeats`` times, the variants alternating;
    the cost is the median over runs of each run's median per-scan integration time."""
    maps: dict[Variant, OnlineMapper] = {}
    medians: dict[Variant, list[float]] = {variant: [] for variant in HEADLINE}
    for _ in range(repeats):
        for variant in HEADLINE:
            maps[variant], seconds = run(variant)
            medians[variant].append(float(np.median(seconds)))
    return Headline(maps, {v: round(1e3 * float(np.median(m)), 4) for v, m in medians.items()})


def disagreements(online: OnlineMapper, variant: Variant) -> int:
    """Cells whose online filtered value differs from the batch one (float rounding of F)."""
    return int(np.count_nonzero(online.filtered_values != batch_layers(online, variant)[0]))


def world_metrics(
    truth: World, seen: Visibility, source: OnlineMapper, grid_values: np.ndarray, log_odds: np.ndarray
) -> dict[str, float]:
    """Metrics (against ``truth``) of layers of ``source``'s grid: values and their log-odds."""
    aligned = align(grid_values, source.origin, source.resolution, truth, -1)
    p = align(probability(log_odds), source.origin, source.resolution, truth, 0.5)
    return map_metrics(aligned, p, truth, seen).as_dict()


def simulated_world(name: str, repeats: int) -> dict[str, Any]:
    """Metrics of the raw map, every sweep variant and the online headline maps of one world."""
    bag, params_path = bundled_bag(name)
    values = load_params_file(params_path)
    plan = plan_bag(bag, "/scan", None, "/ground_truth")

    def run(variant: Variant) -> tuple[OnlineMapper, list[float]]:
        result = map_bags([plan], {**values, **variant.params()})
        return result.mapper, list(result.runs[0].stats.integration_seconds)

    base: MappingResult = map_bags([plan], values)
    assert base.truth is not None
    truth, seen, mapper = base.truth, visibility(base.truth, base.views), base.mapper
    headline = map_headline(run, repeats)
    return {
        "raw": world_metrics(truth, seen, mapper, mapper.raw_values, mapper.raw),
        "sweep": {
            variant.label: world_metrics(truth, seen, mapper, *batch_layers(mapper, variant))
            for variant in SWEEP
        },
        "online": {
            variant.label: world_metrics(
                truth, seen, online, online.filtered_values, online.published_log_odds()
            )
            | {"scan_ms": headline.scan_ms[variant], "batch_disagreements": disagreements(online, variant)}
            for variant, online in headline.maps.items()
        },
    }


def seed_runs(name: str, seeds: int, workdir: Path) -> list[dict[str, dict[str, float]]]:
    """Metrics of the raw map, the paper's filter and the gated mode with and without its line
    test (batch) of world ``name`` simulated with mrf_sim's seeds 1 to ``seeds`` (seed 1 is
    the bundled bag), each mapped with the bundled bag's parameters."""
    values = load_params_file(bundled_bag(name)[1])
    runs = []
    for seed in range(1, seeds + 1):
        bag = workdir / f"{name}-{seed}"
        simulate(name, bag, seed=seed)
        result = map_bags([plan_bag(bag, "/scan", None, "/ground_truth")], values)
        assert result.truth is not None
        truth, seen, mapper = result.truth, visibility(result.truth, result.views), result.mapper
        run = {"raw": world_metrics(truth, seen, mapper, mapper.raw_values, mapper.raw)}
        for variant in SEED_VARIANTS:
            run[variant.label] = world_metrics(truth, seen, mapper, *batch_layers(mapper, variant))
        runs.append(run)
    return runs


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

    maps = [("raw", False), *((variant.label, variant.filter_mode == "gated") for variant in SEED_VARIANTS)]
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


def real_log(path: Path, values: dict[str, Value], workdir: Path) -> dict[str, Any]:
    """End-point consistency of the raw map, every sweep variant and the online headline maps."""
    log = parse_log(read_lines(path))
    bag = workdir / path.name.split(".")[0]
    import_log(log, bag)
    plan = plan_bag(bag, "/scan", "/pose", "/ground_truth")
    endpoints = log_endpoints(log, float(values["max_range"]) or np.inf)
    mapper = map_bags([plan], values).mapper

    def scored(source: OnlineMapper, grid_values: np.ndarray) -> dict[str, float | int]:
        """Consistency of layers of ``source``'s grid."""
        return consistency(grid_values, source.origin, source.resolution, endpoints).as_dict()

    online = {variant: map_bags([plan], {**values, **variant.params()}).mapper for variant in HEADLINE}
    return {
        "raw": scored(mapper, mapper.raw_values),
        "sweep": {variant.label: scored(mapper, batch_layers(mapper, variant)[0]) for variant in SWEEP},
        "online": {
            variant.label: {
                **scored(maps, maps.filtered_values),
                "batch_disagreements": disagreements(maps, variant),
            }
            for variant, maps in online.items()
        },
    }


# -- the report --------------------------------------------------------------------------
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
    worlds: dict[str, Any], logs: dict[str, Any], repeats: int, seeds: dict[str, list[Any]] | None = None
) -> str:
    """The RESULTS part of docs/filtering.md (``seeds``: seed_runs by world)."""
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


def write_results(document: Path, results: str) -> None:
    """Replace the text between the RESULTS markers of ``document`` by ``results``."""
    text = document.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{document} has no {BEGIN} ... {END} section")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    document.write_text(f"{head}{BEGIN}\n{results}{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="filter_study", description=__doc__.split("\n\n")[0])
    parser.add_argument("--docs", type=Path, default=REPO / "docs", help="folder of filtering.md")
    parser.add_argument("--datasets", type=Path, default=DEFAULT_DATASETS, help="CARMEN logs (*/*.log.gz)")
    parser.add_argument("--repeats", type=int, default=5, help="alternating timed runs per headline map")
    parser.add_argument("--seeds", type=int, default=10, help="simulated runs per world (0: none)")
    args = parser.parse_args(argv)
    try:
        worlds = {name: simulated_world(name, args.repeats) for name in WORLDS}
        values = load_params_file(DEFAULT_PARAMS)
        logs = {}
        with tempfile.TemporaryDirectory() as workdir:
            seeds = {name: seed_runs(name, args.seeds, Path(workdir)) for name in WORLDS if args.seeds > 0}
            for path in sorted(args.datasets.glob("*/*.log.gz")):
                logs[path.parent.name] = real_log(path, values, Path(workdir))
                print(f"filter_study: {path.parent.name} done", file=sys.stderr)
        results = results_markdown(worlds, logs, args.repeats, seeds)
        write_results(args.docs / "filtering.md", results)
        out = args.docs / "filtering" / "filter_study.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(
            json.dumps({"worlds": worlds, "logs": logs, "seeds": seeds}, indent=1, ensure_ascii=False) + "\n"
        )
    except (ReplayError, BagError, CarmenError, ParamsError, ValueError, OSError) as error:
        print(f"filter_study: {error}", file=sys.stderr)
        return 2
    print(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
