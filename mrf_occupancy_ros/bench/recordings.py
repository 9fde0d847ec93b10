"""The shared real recordings asked about held-out beams: the CARMEN logs (imported to bags)
and the robot bags mapped with every k-th scan kept out (heldout.HOLDOUT_EVERY), then the raw
map and the map of each filter mode asked about the held-out beams (heldout.beam_agreement).

Hit, slack, blocked and unknown rates are those of the trinary map (what map_server and
Nav2 read); log-loss and Brier score those of the same map published with
``output_mode: scale`` (the probabilities). Each filter mode's map is the mapper's own
after a live switch of ``filter_mode`` (same kernel: F is kept, the values recomputed from
the layers, which the tests check equals the map mapped online in that mode). Used by
mrf_bench item 8 and the studies of tools/.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..bags.mapping import map_bags
from ..bags.plan import BagPlan, PlanOptions, plan_bag
from ..core.config import OutputConfig
from ..core.mapper import OnlineMapper
from ..core.modes import FilterMode, OutputMode
from ..datasets.carmen import parse_log, read_lines
from ..datasets.carmen_import import import_log
from ..evaluation.heldout import HOLDOUT_EVERY, Beams, beam_agreement, held_out_beams
from ..files.params import Value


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


def held_out_table(
    variants: dict[str, dict[str, Value]], datasets: Path, bags: Path, log: Callable[[str], None]
) -> dict[str, dict[str, dict[str, Any]]]:
    """Per shared recording (shared_sources) and variant (a complete parameter set, by
    name): held-out scores of the raw map and of the variant's filter mode's map, and the
    cells change detection made forget."""
    results: dict[str, dict[str, dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as work:
        first = next(iter(variants.values()))
        for source in shared_sources(datasets, bags, first, Path(work)):
            log(f"   held-out beams of {source.name} ...")
            results[source.name] = {}
            for name, values in variants.items():
                mapper, beams = split_map(source, values)
                scored = scores(mapper, beams, modes=(str(values["filter_mode"]),))
                results[source.name][name] = scored | {"changed_cells": mapper.changed_cells}
    return results
