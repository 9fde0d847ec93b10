"""The filter modes measured: raw, the paper's filter, the exact kernel, the gated and the
edge mode, on the simulated worlds (the replay metrics against ground truth), on the real
CARMEN logs (end-point consistency) and on the logs and robot bags with every 10th scan
held out (held-out beams, heldout_maps), over a range of n_v and sigma^2. Writes the results part of
docs/filtering.md (between its RESULTS markers, filter_report), docs/filtering/filter_study.json
and docs/filtering/<world>_modes.png (truth, raw, paper, gated and edge maps of each world).

    python -m tools.filter_study [--docs DIR] [--datasets DIR] [--bags DIR] [--repeats N]
                                             [--seeds N]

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

from mrf_occupancy_ros.bags.mapping import MappingResult, map_bags
from mrf_occupancy_ros.bags.plan import PlanOptions, plan_bag
from mrf_occupancy_ros.bags.replay import bundled_bag
from mrf_occupancy_ros.bench.recordings import Source, scores, shared_sources, split_map
from mrf_occupancy_ros.core.conversions import occupancy_values, probability
from mrf_occupancy_ros.core.filter_modes import published_log_odds
from mrf_occupancy_ros.core.filtering import dilate_known, filter_map
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.datasets.carmen import parse_log, read_lines
from mrf_occupancy_ros.datasets.carmen_import import import_log
from mrf_occupancy_ros.errors import BagError, CarmenError, ParamsError, ReplayError
from mrf_occupancy_ros.evaluation.metrics import Visibility, align, map_metrics, visibility
from mrf_occupancy_ros.evaluation.truth import World
from mrf_occupancy_ros.files.params import Value, load_params_file
from mrf_occupancy_ros.sim.cli import simulate

from .filter_report import modes_figure, results_markdown, write_results
from .filter_variants import EDGE, GATED, HEADLINE, HELDOUT_SWEEP, PAPER, SEED_VARIANTS, SWEEP, Variant
from .heldout_maps import layer_scores
from .real_data import DEFAULT_BAGS, DEFAULT_DATASETS, DEFAULT_PARAMS, REPO, consistency, log_endpoints

WORLDS = ("corridor", "office")


def batch_layers(mapper: OnlineMapper, variant: Variant) -> tuple[np.ndarray, np.ndarray]:
    """(OccupancyGrid values, log-odds) of ``variant`` computed in batch from the mapper's
    raw map: F = v_n (*) L, then the filter mode's map, classified by the output thresholds."""
    config = variant.filter_config()
    kernel = config.kernel()
    filtered = filter_map(mapper.raw, kernel)
    known = dilate_known(mapper.observed, kernel.shape[0] // 2, pad=False)
    output = mapper.config.output
    shown = published_log_odds(
        variant.filter_mode, mapper.raw, filtered, mapper.observed, mapper.rule.gate, variant.line_test,
        kernel,
    )  # fmt: skip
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


def simulated_world(name: str, repeats: int, figure: Path | None = None) -> dict[str, Any]:
    """Metrics of the raw map, every sweep variant and the online headline maps of one world;
    with ``figure``, a PNG there of its truth, raw, paper, gated and edge maps and the
    laser's path (modes_figure)."""
    bag, params_path = bundled_bag(name)
    values = load_params_file(params_path)
    plan = plan_bag(bag)

    def run(variant: Variant) -> tuple[OnlineMapper, list[float]]:
        result = map_bags([plan], {**values, **variant.params()})
        return result.mapper, list(result.runs[0].stats.integration_seconds)

    base: MappingResult = map_bags([plan], values)
    assert base.truth is not None
    truth, seen, mapper = base.truth, visibility(base.truth, base.views), base.mapper
    headline = map_headline(run, repeats)
    if figure is not None:
        shown = {"paper": headline.maps[PAPER], "gated": headline.maps[GATED], "edge": headline.maps[EDGE]}
        title = f"{name} (bags/{name}_params.yaml): the ground truth, the raw map and three filter modes"
        modes_figure(figure, truth, mapper, shown, base.paths, title)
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
        result = map_bags([plan_bag(bag)], values)
        assert result.truth is not None
        truth, seen, mapper = result.truth, visibility(result.truth, result.views), result.mapper
        run = {"raw": world_metrics(truth, seen, mapper, mapper.raw_values, mapper.raw)}
        for variant in SEED_VARIANTS:
            run[variant.label] = world_metrics(truth, seen, mapper, *batch_layers(mapper, variant))
        runs.append(run)
    return runs


def real_log(path: Path, values: dict[str, Value], workdir: Path) -> dict[str, Any]:
    """End-point consistency of the raw map, every sweep variant and the online headline maps."""
    log = parse_log(read_lines(path))
    bag = workdir / path.name.split(".")[0]
    import_log(log, bag)
    plan = plan_bag(bag, PlanOptions(pose_topic="/pose"))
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


def held_out_source(source: Source, values: dict[str, Value]) -> dict[str, Any]:
    """Held-out beam agreement (heldout_maps) of one recording mapped with every 10th scan
    kept out: the online raw map and every mode's (``online``, the configured kernel), and
    the HELDOUT_SWEEP variants computed in batch from the same raw map (``sweep``)."""
    mapper, beams = split_map(source, values)
    sweep = {}
    for variant in HELDOUT_SWEEP:
        kernel = variant.filter_config().kernel()
        known = dilate_known(mapper.observed, kernel.shape[0] // 2, pad=False)
        sweep[variant.label] = layer_scores(batch_layers(mapper, variant)[1], known, mapper, beams)
    return {"online": scores(mapper, beams), "sweep": sweep}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="filter_study", description=__doc__.split("\n\n")[0])
    parser.add_argument("--docs", type=Path, default=REPO / "docs", help="folder of filtering.md")
    parser.add_argument("--datasets", type=Path, default=DEFAULT_DATASETS, help="CARMEN logs (*/*.log.gz)")
    parser.add_argument("--bags", type=Path, default=DEFAULT_BAGS, help="robot bags (*/*.bag)")
    parser.add_argument("--repeats", type=int, default=5, help="alternating timed runs per headline map")
    parser.add_argument("--seeds", type=int, default=10, help="simulated runs per world (0: none)")
    args = parser.parse_args(argv)
    try:
        figures = args.docs / "filtering"
        figures.mkdir(parents=True, exist_ok=True)
        worlds = {name: simulated_world(name, args.repeats, figures / f"{name}_modes.png") for name in WORLDS}
        values = load_params_file(DEFAULT_PARAMS)
        logs = {}
        with tempfile.TemporaryDirectory() as workdir:
            seeds = {name: seed_runs(name, args.seeds, Path(workdir)) for name in WORLDS if args.seeds > 0}
            for path in sorted(args.datasets.glob("*/*.log.gz")):
                logs[path.parent.name] = real_log(path, values, Path(workdir))
                print(f"filter_study: {path.parent.name} done", file=sys.stderr)
            heldout = {}
            for source in shared_sources(args.datasets, args.bags, values, Path(workdir)):
                heldout[source.name] = held_out_source(source, values)
                print(f"filter_study: {source.name} held out", file=sys.stderr)
        setting = (
            f"config/real_lidar.yaml: p_hit {values['p_hit']} / p_miss {values['p_miss']}, "
            f"{values['kernel_mode']} kernel n_v = {values['kernel_size']}, σ² = {values['sigma2']:g}"
        )
        results = results_markdown(worlds, logs, args.repeats, seeds, heldout, setting)
        write_results(args.docs / "filtering.md", results)
        out = figures / "filter_study.json"
        out.write_text(
            json.dumps(
                {"worlds": worlds, "logs": logs, "seeds": seeds, "heldout": heldout},
                indent=1,
                ensure_ascii=False,
            )
            + "\n"
        )
    except (ReplayError, BagError, CarmenError, ParamsError, ValueError, OSError) as error:
        print(f"filter_study: {error}", file=sys.stderr)
        return 2
    print(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
