"""mrf_bench item 7: scale-out of mrf_replay over bags on Dask (cluster.py).

    python -m mrf_occupancy_ros.bench.cluster [--bags N] [--repeats N]   (or mrf_bench --scale-out N)

Maps N copies of the bundled office bag (520 scans of a 360-beam lidar each, its
parameters) three ways: in-process (``--jobs 1``), and on local Dask clusters of one and
of two worker processes (``map_bags(..., scheduler=ADDRESS)``, as ``--scheduler`` does).
Both clusters are started and their workers warmed up (the package imported, the compiled
kernels loaded) before anything is timed, and the three ways take turns in every round, so
drifts of a shared machine hit them alike; each figure is the median wall time of
``map_bags`` over the rounds (client connection, transfers, rebuilding and summing the maps
included); the best round of each is kept too, since on a shared machine a round can lose
a core to someone else's job. The end-to-end time of ``--jobs 2`` (starting and stopping the embedded cluster
included) is measured once. The merged maps are checked equal to the in-process one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..bags.mapping import map_bags
from ..bags.plan import plan_bag
from ..bags.replay import bundled_bag
from ..files.params import load_params_file
from .bars import Bars, no_bars

BAG = "office"
WORKERS = (1, 2)


def _warm_up() -> None:
    """On a worker: import the mapping code and load the compiled kernels."""
    from ..bags.mapping import TrackedMapper
    from ..core.config import MapperConfig

    TrackedMapper(MapperConfig(), track=False)


def _load() -> list[float]:
    return [round(load, 2) for load in os.getloadavg()]


def scale_out(
    bags: int = 8, repeats: int = 3, log: Callable[[str], None] = print, bars: Bars = no_bars
) -> dict[str, Any]:
    """Seconds to map ``bags`` office bags in-process and on 1 and 2 Dask workers, and the
    speed-ups; see the module docstring. ``bars`` shows the scans of the rounds."""
    from distributed import Client

    from ..bags.cluster import local_cluster

    bag, params = bundled_bag(BAG)
    values = load_params_file(params)
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix="mrf_scale_out_") as folder:
        paths = [Path(folder) / f"{BAG}_{k}" for k in range(bags)]
        for path in paths:
            shutil.copytree(bag, path)
        plans = [plan_bag(path) for path in paths]
        scans = sum(plan.scan_count for plan in plans)
        reference = map_bags(plans[:1], values).mapper  # loads the kernels in this process
        times: dict[str, list[float]] = {"in_process": [], **{f"workers_{n}": [] for n in WORKERS}}
        with ExitStack() as stack:
            log(f"7. starting local Dask clusters of {' and '.join(map(str, WORKERS))} workers ...")
            addresses = {}
            for workers in WORKERS:
                cluster = stack.enter_context(local_cluster(workers))
                with Client(cluster, set_as_default=False) as client:
                    client.run(_warm_up)
                addresses[f"workers_{workers}"] = cluster.scheduler_address
            advance = stack.enter_context(bars(repeats * len(times) * scans, "7. scale-out rounds"))
            for round_ in range(repeats):
                log(f"7. mapping {bags} bags, round {round_ + 1} of {repeats} ...")
                started = time.perf_counter()
                reference = map_bags(plans, values, jobs=1).mapper
                times["in_process"].append(time.perf_counter() - started)
                advance(scans)
                for name, address in addresses.items():
                    started = time.perf_counter()
                    mapper = map_bags(plans, values, scheduler=address).mapper
                    times[name].append(time.perf_counter() - started)
                    advance(scans)
                    for layer in ("raw", "filtered", "observed", "filtered_known"):
                        np.testing.assert_array_equal(getattr(mapper, layer), getattr(reference, layer))
        log("7. --jobs 2 end to end (the embedded cluster started and stopped) ...")
        started = time.perf_counter()
        map_bags(plans, values, jobs=2)
        embedded = time.perf_counter() - started
    seconds = {name: statistics.median(runs) for name, runs in times.items()}
    best = {name: min(runs) for name, runs in times.items()}
    return {
        "bags": bags,
        "bag": BAG,
        "scans": scans,
        "repeats": repeats,
        "seconds": {name: round(value, 3) for name, value in seconds.items()},
        "all_seconds": {name: [round(value, 3) for value in runs] for name, runs in times.items()},
        "scans_per_s": {name: round(scans / value, 1) for name, value in seconds.items()},
        "speed_up_2_over_1_worker": round(seconds["workers_1"] / seconds["workers_2"], 3),
        "best_seconds": {name: round(value, 3) for name, value in best.items()},
        "speed_up_2_over_1_worker_best": round(best["workers_1"] / best["workers_2"], 3),
        "speed_up_2_workers_over_in_process": round(seconds["in_process"] / seconds["workers_2"], 3),
        "jobs_2_end_to_end_s": round(embedded, 3),
        "load_average_before": load_before,
        "load_average_after": _load(),
        "cores": os.cpu_count(),
        "dask": metadata.version("dask"),
        "distributed": metadata.version("distributed"),
    }


def table_rows(result: dict[str, Any]) -> list[tuple[str, str, str]]:
    """mrf_bench's table rows of item 7."""
    seconds = result["seconds"]
    label = f"7. {result['bags']} {result['bag']} bags ({result['scans']} scans)"
    return [
        (
            f"{label}: s in-process / 1 Dask worker / 2 workers",
            f"{seconds['in_process']:.2f} / {seconds['workers_1']:.2f} / {seconds['workers_2']:.2f}",
            "",
        ),
        (
            "7. speed-up, 2 Dask workers over 1: medians (best rounds)",
            f"{result['speed_up_2_over_1_worker']:.2f} ({result['speed_up_2_over_1_worker_best']:.2f}), "
            f"load {result['load_average_before'][0]:.1f}",
            ">= 1.7",
        ),
        ("7. --jobs 2 end to end (cluster start included), s", f"{result['jobs_2_end_to_end_s']:.2f}", ""),
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="bench_cluster", description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", type=int, default=8, help="copies of the office bag (8)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (3)")
    args = parser.parse_args(argv)
    if args.bags < 2 or args.repeats < 1:
        parser.error("--bags must be >= 2 and --repeats >= 1")
    result = scale_out(args.bags, args.repeats, log=lambda message: print(message, file=sys.stderr))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
