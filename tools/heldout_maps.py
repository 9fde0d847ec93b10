"""Held-out beam agreement of the maps of real recordings: the CARMEN logs and the robot
bags mapped with every k-th scan kept out (heldout.HOLDOUT_EVERY), then the raw map and the
map of each filter mode asked about the held-out beams (heldout.beam_agreement).

Hit, slack, blocked and unknown rates are those of the trinary map (what map_server and
Nav2 read); log-loss and Brier score those of the same map published with
``output_mode: scale`` (the probabilities). Each filter mode's map is the mapper's own
after a live switch of ``filter_mode`` (same kernel: F is kept, the values recomputed from
the layers, which the tests check equals the map mapped online in that mode).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mrf_occupancy_ros.bags.mapping import map_bags
from mrf_occupancy_ros.bags.plan import BagPlan, PlanOptions, plan_bag
from mrf_occupancy_ros.core.config import OutputConfig
from mrf_occupancy_ros.core.conversions import occupancy_values
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import FilterMode, OutputMode
from mrf_occupancy_ros.datasets.carmen import parse_log, read_lines
from mrf_occupancy_ros.datasets.carmen_import import import_log
from mrf_occupancy_ros.evaluation.heldout import HOLDOUT_EVERY, Beams, beam_agreement, held_out_beams
from mrf_occupancy_ros.files.params import Value

COLUMNS = (
    ("hit_rate", "hit", ".3f"),
    ("hit_rate_slack", "hit (1 cell)", ".3f"),
    ("blocked_rate", "blocked", ".4f"),
    ("unknown_rate", "unknown", ".4f"),
    ("log_loss", "log-loss", ".4f"),
    ("brier", "Brier", ".4f"),
)
"""(key, column label, format) of a held-out table."""


@dataclass(frozen=True)
class Source:
    """A recording to map: a shared CARMEN log (imported to a bag) or a robot bag."""

    name: str
    kind: str  # "log" or "bag"
    plan: BagPlan


def log_source(path: Path, workdir: Path) -> Source:
    """A CARMEN log imported into a bag under ``workdir`` (poses on /pose)."""
    bag = workdir / path.name.split(".")[0]
    if not bag.exists():
        import_log(parse_log(read_lines(path)), bag)
    return Source(path.parent.name, "log", plan_bag(bag, PlanOptions(pose_topic="/pose")))


def bag_source(path: Path, values: dict[str, Value]) -> Source:
    """A robot bag planned as ``mrf_replay BAG --params FILE`` plans it."""
    options = PlanOptions(preferred_fixed_frame=str(values["map_frame"]).lstrip("/"))
    return Source(path.parent.name, "bag", plan_bag(path, options))


def shared_sources(datasets: Path, bags: Path, values: dict[str, Value], workdir: Path) -> list[Source]:
    """The logs (*/*.log.gz) under ``datasets`` and bags (*/*.bag) under ``bags``, sorted."""
    logs = [log_source(path, workdir) for path in sorted(datasets.glob("*/*.log.gz"))]
    return logs + [bag_source(path, values) for path in sorted(bags.glob("*/*.bag"))]


def split_map(
    source: Source, values: dict[str, Value], every: int = HOLDOUT_EVERY
) -> tuple[OnlineMapper, Beams]:
    """The map of all scans but every ``every``-th, and the held-out scans' beams."""
    result = map_bags([source.plan], values, holdout_every=every)
    max_range = float(values["max_range"]) or np.inf
    return result.mapper, held_out_beams(result.held_out, result.mapper.resolution, max_range)


def scores(
    mapper: OnlineMapper, beams: Beams, modes: tuple[str, ...] = FilterMode.values()
) -> dict[str, dict[str, float | int]]:
    """Held-out agreement of the raw map and of each filter mode's map, by label ("raw" and
    the mode names): trinary rates, scale log-loss and Brier. Leaves ``mapper`` in the last
    mode, in scale output."""
    output = mapper.config.output
    trinary = replace(output, output_mode=OutputMode.TRINARY)
    scale = replace(output, output_mode=OutputMode.SCALE)
    thresholds = {"occupied_thresh": output.occupied_thresh, "free_thresh": output.free_thresh}

    def agreement(layer: str, config: OutputConfig) -> dict[str, float | int]:
        mapper.set_output(config)
        values = mapper.grid[layer]
        return beam_agreement(values, mapper.origin, mapper.resolution, beams, **thresholds).as_dict()

    def scored(layer: str) -> dict[str, float | int]:
        rates = agreement(layer, trinary)
        probabilities = agreement(layer, scale)
        return rates | {key: probabilities[key] for key in ("log_loss", "brier")}

    results = {"raw": scored("raw_values")}
    for mode in modes:
        mapper.set_filter(replace(mapper.config.filter, filter_mode=mode))
        results[mode] = scored("filtered_values")
    return results


def layer_scores(
    log_odds: np.ndarray, known: np.ndarray, mapper: OnlineMapper, beams: Beams
) -> dict[str, float | int]:
    """Held-out agreement of log-odds ``log_odds`` (and ``known``) on ``mapper``'s lattice, as
    ``scores`` measures a map: trinary rates, scale log-loss and Brier (batch maps)."""
    output = mapper.config.output
    thresholds = {"occupied_thresh": output.occupied_thresh, "free_thresh": output.free_thresh}

    def agreement(mode: str) -> dict[str, float | int]:
        values = occupancy_values(log_odds, known, mode, **thresholds)
        return beam_agreement(values, mapper.origin, mapper.resolution, beams, **thresholds).as_dict()

    probabilities = agreement("scale")
    return agreement("trinary") | {key: probabilities[key] for key in ("log_loss", "brier")}


def wins(score: dict[str, float], raw: dict[str, float]) -> bool:
    """Whether a map beats the raw one on held-out beams: hit rate >= raw and blocked rate
    <= raw, one of them strictly, and a lower log-loss."""
    hit, blocked = score["hit_rate"], score["blocked_rate"]
    no_worse = hit >= raw["hit_rate"] and blocked <= raw["blocked_rate"]
    strictly = hit > raw["hit_rate"] or blocked < raw["blocked_rate"]
    return no_worse and strictly and score["log_loss"] < raw["log_loss"]


def table(results: dict[str, dict[str, dict[str, float]]], labels: tuple[str, ...]) -> list[str]:
    """A Markdown table, one row per source and map (``results``: source -> label -> score);
    the last column says whether a filtered map beats the raw one (wins)."""
    header = ["source", "map", *(label for _, label, _ in COLUMNS), "beats raw"]
    lines = [f"| {' | '.join(header)} |", f"|{'---|' * len(header)}"]
    for name, maps in results.items():
        for label in labels:
            if label not in maps:
                continue
            score = maps[label]
            verdict = "" if label == "raw" else ("yes" if wins(score, maps["raw"]) else "no")
            cells = [f"{score[key]:{spec}}" for key, _, spec in COLUMNS]
            lines.append(f"| {name} | {label} | {' | '.join(cells)} | {verdict} |")
    return lines
