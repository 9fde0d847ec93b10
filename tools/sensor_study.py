"""Choosing the real-lidar sensor model by held-out beams: every (p_hit, p_miss, clamping)
of a small grid, on the shared CARMEN logs and robot bags, mapped with every 10th scan kept
out, and the raw map and each filter mode's map asked about the held-out beams
(heldout_maps). Writes docs/real_data/sensor_study.md and sensor_study.json.

    python -m tools.sensor_study [--datasets DIR] [--bags DIR] [--out DIR]

The settings are ranked by the held-out log-loss of the ``edge`` map (the one the README
recommends for planners), averaged over the recordings (each weighs the same); the raw
map's and the other modes' log-loss, hit and blocked rates are reported beside it.
Everything else is config/real_lidar.yaml's.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrf_occupancy_ros.bench.recordings import Source, scores, shared_sources, split_map
from mrf_occupancy_ros.errors import BagError, CarmenError, ParamsError, ReplayError
from mrf_occupancy_ros.files.params import Value, load_params_file

from .real_data import DEFAULT_BAGS, DEFAULT_DATASETS, DEFAULT_PARAMS, REPO

P_HIT = (0.6, 0.7, 0.8, 0.9)
P_MISS = (0.1, 0.2, 0.3, 0.4, 0.45)
CLAMPED = ((0.7, 0.4), (0.8, 0.3), (0.7, 0.45))
"""(p_hit, p_miss) also mapped clamped: OctoMap's model, the best unclamped one, the old one."""
CLAMPS = ((-2.0, 3.5), (-100.0, 3.5))
"""OctoMap's clamping bounds, and its upper bound alone (-100: the parameter's floor)."""
RANK_BY = "edge"


@dataclass(frozen=True)
class Setting:
    p_hit: float
    p_miss: float
    clamp: tuple[float, float] | None

    @property
    def label(self) -> str:
        clamp = f", clamped [{self.clamp[0]:g}, {self.clamp[1]:g}]" if self.clamp else ""
        return f"{self.p_hit:g} / {self.p_miss:g}{clamp}"

    def params(self) -> dict[str, Value]:
        clamp: dict[str, Value] = {"clamp": self.clamp is not None}
        if self.clamp:
            clamp |= {"clamp_min": self.clamp[0], "clamp_max": self.clamp[1]}
        return {"p_hit": self.p_hit, "p_miss": self.p_miss, **clamp}


GRID = (
    *(Setting(h, m, None) for h in P_HIT for m in P_MISS),
    *(Setting(h, m, c) for c in CLAMPS for h, m in CLAMPED),
)


def sweep(sources: list[Source], values: dict[str, Value], grid=GRID) -> dict[str, dict[str, Any]]:
    """setting label -> source name -> map label -> held-out score."""
    results: dict[str, dict[str, Any]] = {}
    for setting in grid:
        settings = {**values, **setting.params()}
        results[setting.label] = {}
        for source in sources:
            mapper, beams = split_map(source, settings)
            results[setting.label][source.name] = scores(mapper, beams)
        print(f"sensor_study: {setting.label} done", file=sys.stderr)
    return results


def mean(results: dict[str, Any], label: str, key: str) -> float:
    """The mean over sources of one map's score ``key``."""
    return float(np.mean([maps[label][key] for maps in results.values()]))


def markdown(results: dict[str, dict[str, Any]], modes: tuple[str, ...]) -> str:
    """Settings ranked by the RANK_BY map's mean held-out log-loss; per setting the means
    over the recordings of the raw map and of each mode, and its log-loss per recording."""
    ranked = sorted(results, key=lambda setting: mean(results[setting], RANK_BY, "log_loss"))
    names = list(next(iter(results.values())))
    header = ["p_hit / p_miss", "raw log-loss", "raw hit", "raw blocked"]
    for mode in modes:
        header += [f"{mode} log-loss", f"{mode} hit", f"{mode} blocked"]
    header += [f"{name} {RANK_BY} log-loss" for name in names]
    lines = [
        f"Sensor models ranked by the {RANK_BY} map's held-out log-loss (mean over the "
        f"{len(names)} recordings; every 10th scan held out; hit and blocked of the trinary "
        "map, log-loss of the scale map):",
        "",
        f"| {' | '.join(header)} |",
        f"|{'---|' * len(header)}",
    ]
    for setting in ranked:
        row = results[setting]
        cells = [setting]
        for label in ("raw", *modes):
            cells += [
                f"{mean(row, label, 'log_loss'):.4f}",
                f"{mean(row, label, 'hit_rate'):.3f}",
                f"{mean(row, label, 'blocked_rate'):.4f}",
            ]
        cells += [f"{row[name][RANK_BY]['log_loss']:.4f}" for name in names]
        lines.append(f"| {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sensor_study", description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", type=Path, default=DEFAULT_DATASETS)
    parser.add_argument("--bags", type=Path, default=DEFAULT_BAGS)
    parser.add_argument("--params", type=Path, default=DEFAULT_PARAMS)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "real_data")
    args = parser.parse_args(argv)
    try:
        values = load_params_file(args.params)
        with tempfile.TemporaryDirectory() as workdir:
            sources = shared_sources(args.datasets, args.bags, values, Path(workdir))
            if not sources:
                raise CarmenError(f"no recordings under {args.datasets} or {args.bags}")
            results = sweep(sources, values)
    except (CarmenError, BagError, ReplayError, ParamsError, OSError) as error:
        print(f"sensor_study: {error}", file=sys.stderr)
        return 2
    modes = tuple(label for label in next(iter(next(iter(results.values())).values())) if label != "raw")
    text = markdown(results, modes)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sensor_study.md").write_text(text)
    (args.out / "sensor_study.json").write_text(json.dumps(results, indent=1) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
