"""``mrf_bench``: how fast the mapper is on this machine, written to JSON, Markdown and SVG.

    mrf_bench [--out DIR] [--scans N] [--repeats N] [--live-seconds S] [--datasets DIR] [--numpy]
              [--scale-out BAGS] [--changes HISTORIES] [--rosbags DIR] [--only-changes]
              [--user-path REPEATS] [--campus SCANS] [--only-user-path] [--no-progress]

Measures (medians over repeated runs; see bench_core, bench_native and bench_live): U. with
``--user-path REPEATS`` (`make bench`: 3), mapping as a user runs it: ``mrf_replay BAG`` in
a fresh process beside the C reference on the same scans (the Intel lab log at 180 and
1075 beams, and ``--campus`` scans of a simulated 300 m campus with 80 m beams), as
ratios, with the whole run and peak memory per cell (bench.user_path); 0. the
per-scan update beside the C reference mapper of ../shared/cref and OctoMap 1.10, on the
same scans, as ratios (when the reference and octomap-python are there); 1. scans/s of the
core's per-scan update with and without the filter, Hokuyo-class scans in a simulated
building, no-return clearing off and on; 2. per-scan time in a 40 m and a 400 m map;
3. building both OccupancyGrid messages of a 4000 x 4000 map; 4. the node fed 40 Hz scans
over DDS, then again with a client on its Foxglove view (as ratios; ``--live-seconds 0``
skips both); 5. bytes per map cell; 6. replays of the CARMEN
logs in ``--datasets`` (when present); 7. with ``--scale-out BAGS`` (`make bench`: 8),
mrf_replay's mapping of BAGS office bags in-process and on Dask clusters of 1 and 2 worker
processes, and the speed-up (bench_cluster); 8. with ``--changes 600,6000`` (`make bench`), a
changing world after each history of scans, for accumulation, OctoMap's clamping and
change detection at several change_scans side by side, and their held-out quality on the
shared logs (``--datasets``) and robot bags (``--rosbags``) when there (bench.changes).
``--numpy`` uses the numpy reference path instead of the compiled kernels. Writes
DIR/bench.json, DIR/bench.md and DIR/bench.png + .svg, and with ``--changes`` item 8 on its
own too: DIR/changes.json, changes.md and changes.png + .svg (the share of each change's cells
right, by mode); ``--only-changes`` runs item 8 alone, ``--only-user-path`` item U alone
(DIR/user_path.json and user_path.md). bench.plot and bench.plot_changes redraw
the figures from the JSON files. On a terminal, items 1, 2, 4, 6, 7 and 8 show a bar of their
scans on stderr (``--no-progress``: none).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..core import compiled
from ..core.modes import Engine
from ..errors import LiveError
from . import changes, cluster, core, native, user_path
from .bars import Advance, Bars
from .live import RATIO_KEYS, live_and_viewed
from .plot import write_plot
from .plot_changes import write_changes_plot
from .scans import RESOLUTION, hokuyo_scans

DEFAULT_DATASETS = Path("../shared/datasets")
"""The shared CARMEN logs, beside the checkout the benchmark is run from (as `make bench` does)."""
DEFAULT_CREF = Path("../shared/cref")
DEFAULT_ROSBAGS = Path("../shared/rosbags")
DEFAULT_HISTORIES = (600, 6000)
"""Item 8's histories (scans before the change) with --only-changes and no --changes."""
"""The shared robot recordings (*/*.bag), for item 8's static quality."""
TARGETS = {
    "filtered_scans_per_s": 400.0,
    "filter_cost_ratio": 1.5,
    "large_to_small_ratio": 1.2,
    "build_both_ms": 30.0,
    "latency_ms_p99": 25.0,
    "bytes_per_cell": 12.0,
}
"""The issue's targets: at least the first, at most the others."""


def machine() -> dict[str, Any]:
    """CPU, cores, memory and the versions that matter."""
    model = platform.processor() or platform.machine()
    memory_kb = 0
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text()
        model = next(line.split(":", 1)[1].strip() for line in cpuinfo.splitlines() if "model name" in line)
        meminfo = Path("/proc/meminfo").read_text().split()
        memory_kb = int(meminfo[meminfo.index("MemTotal:") + 1])
    except (OSError, StopIteration, ValueError):
        pass
    versions = {}
    for package in ("numpy", "scipy", "numba", "llvmlite", "rclpy"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "memory_gb": round(memory_kb / 2**20, 1),
        "os": platform.platform(),
        "python": platform.python_version(),
        **versions,
    }


def scan_bars(no_progress: bool) -> Bars:
    """Bars of an item's scans (count, rate, time left) on stderr, only if it is a terminal;
    each is cleared when its item ends."""
    disable = no_progress or not sys.stderr.isatty()

    @contextmanager
    def open_bar(total: int, what: str) -> Iterator[Advance]:
        with tqdm(total=total, desc=what, unit="scan", file=sys.stderr, disable=disable, leave=False) as bar:
            yield bar.update

    return open_bar


def run(args: argparse.Namespace, log: Any) -> dict[str, Any]:
    """Every item; returns the results (also what bench.json holds)."""
    bars = scan_bars(args.no_progress)
    engine = Engine.NUMBA if compiled.AVAILABLE and not args.numpy else Engine.NUMPY
    started = time.perf_counter()
    log(f"simulating {args.scans} Hokuyo-class scans ...")
    workload = hokuyo_scans(args.scans)
    results: dict[str, Any] = {
        "machine": machine(),
        "engine": engine,
        "repeats": args.repeats,
        "workload": workload.as_dict(),
        "targets": TARGETS,
    }
    if args.user_path:
        log("U. mrf_replay of bags beside the C reference mapper, on the same scans ...")
        results["user_path"] = user_path.run(args.datasets, args.cref, args.user_path, args.campus, log)
    log("0. beside the C reference mapper and OctoMap, on the same scans ...")
    results["native"] = native_item(args, workload, log)
    log("1. per-scan update, filter on and off ...")
    results["throughput"] = core.throughput(workload, args.repeats, engine, bars)
    log("2. and 5. map size and memory ...")
    results["map_size"] = core.map_size(workload, args.repeats, engine, bars)
    log("3. building OccupancyGrid messages ...")
    results["publishing"] = core.publishing(workload, max(args.repeats, 5), engine)
    log("6. real logs ...")
    results["real_data"] = core.real_logs(args.datasets, engine, log, bars)
    if args.live_seconds > 0:
        log(f"4. the node fed 40 Hz scans for {args.live_seconds:g} s, then with a Foxglove viewer ...")
        try:
            results["live"] = live_and_viewed(workload.scans, args.live_seconds, bars)
        except LiveError as error:
            results["live"] = {"error": str(error)}
    if args.scale_out:
        log(f"7. scale-out: {args.scale_out} office bags in-process and on 1 and 2 Dask workers ...")
        results["scale_out"] = cluster.scale_out(args.scale_out, log=log, bars=bars)
    if args.changes:
        results["changes"] = changes_item(args, workload, log, bars)
    results["benchmark_s"] = round(time.perf_counter() - started, 1)
    return results


def changes_item(args: argparse.Namespace, workload: Any, log: Any, bars: Bars) -> dict[str, Any]:
    """Item 8 (bench.changes) after args.changes' histories, the shipped params files found
    as mrf_replay finds them, the static quality on the shared recordings when there."""
    from ..bags.replay import package_share

    log(f"8. a changing world after {', '.join(map(str, args.changes))} scans of history ...")
    shared = (args.datasets, args.rosbags) if args.datasets.is_dir() or args.rosbags.is_dir() else None
    files = changes.params_files(package_share)
    return changes.run(files, args.changes, log, workload.scans, shared, bars)


def native_item(args: argparse.Namespace, workload: Any, log: Any) -> dict[str, Any]:
    """Item 0 on the building's scans and, with the datasets, the Intel lab log at 1075 beams."""
    source = args.cref / "ref_mapper.c"
    results = {"building": native.compare(workload.scans, "building", source, RESOLUTION, args.repeats)}
    with tempfile.TemporaryDirectory() as work:
        intel = native.intel_x6(
            args.datasets / "intel-lab" / "intel-corrected.log.gz", args.cref / "export_scans.py", Path(work)
        )
    if intel is not None:
        log("   the Intel lab log at 1075 beams ...")
        results["intel_x6"] = native.compare(intel, "intel_x6", source, RESOLUTION, args.repeats)
    return results


def native_rows(results: dict[str, Any]) -> list[tuple[str, str, str]]:
    rows = []
    for workload, items in results.items():
        label = f"{workload}, {items['scans']} scans x {items['beams']} beams"
        for clearing in ("no_clearing", "clear_on_no_return"):
            item = items[clearing]
            mode = "clearing on" if clearing == "clear_on_no_return" else "clearing off"
            if "ratio_to_reference" in item:
                rows.append((
                    f"0. scans/s ours / C reference ({label}, {mode})",
                    f"{item['ours_scans_per_s']:.0f} / {item['reference_scans_per_s']:.0f} "
                    f"(ratio {item['ratio_to_reference']:.2f}; raw classes agree on "
                    f"{100 * item['raw_class_agreement']:.2f} %)",
                    "ratio >= 1, agree >= 99.5 %",
                ))  # fmt: skip
            if "ratio_to_octomap" in item:
                rows.append(
                    (
                        f"0. ratio to OctoMap 1.10 ({label}, {mode})",
                        f"{item['ratio_to_octomap']:.1f}",
                        ">= 10",
                    )
                )
    return rows


def table(results: dict[str, Any]) -> str:
    """The Markdown table of results against the targets."""
    rows = [("item", "measured", "target"), *user_path.table_rows(results.get("user_path", {}))]
    rows += native_rows(results.get("native", {}))
    for name, item in results["throughput"].items():
        label = "no-return clearing on" if name == "clear_on_no_return" else "no-return clearing off"
        rows += [
            (f"1. scans/s with the filter ({label})", f"{item['filtered_scans_per_s']:.0f}", ">= 400"),
            (f"1. scans/s raw only ({label})", f"{item['raw_scans_per_s']:.0f}", ""),
            (f"1. filter cost, time ratio ({label})", f"{item['filter_cost_ratio']:.2f}", "<= 1.5"),
        ]
    size = results["map_size"]
    rows += [
        (
            "2. ms per scan, 40 m vs 400 m map",
            f"{size['small_map_ms_per_scan']:.2f} vs {size['large_map_ms_per_scan']:.2f} "
            f"(ratio {size['large_to_small_ratio']:.2f})",
            "ratio <= 1.2",
        ),
        (
            "3. ms to build both OccupancyGrid messages, 4000 x 4000",
            f"{results['publishing']['build_both_ms']:.1f}",
            "<= 30",
        ),
        (
            "3. ms to serialise both (what publish adds)",
            f"{results['publishing']['serialize_both_ms']:.1f}",
            "",
        ),
    ]
    live_result = results.get("live")
    if live_result and "error" not in live_result:
        rows += [
            (
                "4. live 40 Hz: scans dropped",
                f"{live_result['scans_dropped']} of {live_result['scans_published']}",
                "0",
            ),
            (
                "4. live: receipt-to-integration latency ms p50 / p99",
                f"{live_result['latency_ms_p50']:.2f} / {live_result['latency_ms_p99']:.2f}",
                "p99 <= 25",
            ),
            (
                "4. live: integration (insert_scan) ms p50 / p99",
                f"{live_result['integration_ms_p50']:.2f} / {live_result['integration_ms_p99']:.2f}",
                "",
            ),
            ("4. live: node CPU, % of one core", f"{live_result['node_cpu_percent_of_one_core']:.0f}", ""),
        ]
        ratios = live_result["viewer"]["ratios"]
        rows.append(
            (
                "4. live, a Foxglove client on every channel / none: latency p50, p99; integration "
                "p50; scans/s; CPU",
                ", ".join(f"{ratios.get(key, float('nan')):.2f}" for key in RATIO_KEYS),
                "",
            )
        )
    elif live_result:
        rows.append(("4. live", live_result["error"], ""))
    rows.append(("5. bytes per map cell", f"{size['bytes_per_cell']:.2f}", "<= 12"))
    for name, log in results["real_data"].items():
        rows.append(
            (
                f"6. {name}: {log['scans']} scans",
                f"{log['replay_s']:.2f} s, {log['scans_per_s']:.0f} scans/s",
                "",
            )
        )
    if "scale_out" in results:
        rows += cluster.table_rows(results["scale_out"])
    if "changes" in results:
        rows += changes.table_rows(results["changes"])
    return markdown(rows)


def markdown(rows: list[tuple[str, str, str]]) -> str:
    """A Markdown table of (item, measured, target) rows, the first one its header."""
    lines = [f"| {' | '.join(row)} |" for row in rows]
    lines.insert(1, "|---|---|---|")
    return "\n".join(lines) + "\n"


def write_item(out: Path, stem: str, results: dict[str, Any], rows: list[tuple[str, str, str]]) -> None:
    """One item on its own: STEM.json (with the machine) and STEM.md, its table."""
    (out / f"{stem}.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / f"{stem}.md").write_text(markdown([("item", "measured", "target"), *rows]))


def _histories(text: str) -> tuple[int, ...]:
    """--changes: positive scan counts, comma-separated."""
    try:
        histories = tuple(int(part) for part in text.split(","))
    except ValueError:
        histories = ()
    if not histories or min(histories) < 1:
        raise argparse.ArgumentTypeError(f"need positive scan counts like 600,6000, got {text!r}")
    return histories


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="mrf_bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("bench_output"), help="output folder")
    parser.add_argument("--scans", type=int, default=200, help="scans in the workload")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per measurement")
    parser.add_argument("--live-seconds", type=float, default=60.0, help="0 skips the live item")
    parser.add_argument(
        "--user-path", type=int, default=0, metavar="REPEATS",
        help="U. mrf_replay runs per workload beside the C reference (0: skip; make bench: 3)",
    )  # fmt: skip
    parser.add_argument("--campus", type=int, default=2008, help="U. simulated campus scans (0: none)")
    parser.add_argument(
        "--datasets", type=Path, default=DEFAULT_DATASETS,
        help="CARMEN logs, */*.log.gz (default ../shared/datasets)",
    )  # fmt: skip
    parser.add_argument(
        "--rosbags", type=Path, default=DEFAULT_ROSBAGS,
        help="robot bags, */*.bag, for item 8's static quality (default ../shared/rosbags)",
    )  # fmt: skip
    parser.add_argument("--numpy", action="store_true", help="the numpy reference path, not numba")
    parser.add_argument(
        "--cref", type=Path, default=DEFAULT_CREF,
        help="the C reference mapper's folder (default ../shared/cref)",
    )  # fmt: skip
    parser.add_argument(
        "--scale-out", type=int, default=0, metavar="BAGS",
        help="7. map BAGS office bags in-process and on 1 and 2 Dask workers (0: skip; make bench: 8)",
    )  # fmt: skip
    parser.add_argument(
        "--changes", type=_histories, default=(), metavar="HISTORIES",
        help="8. a changing world after each history (scans, comma-separated; make bench: 600,6000)",
    )  # fmt: skip
    parser.add_argument(
        "--only-changes", action="store_true",
        help="run item 8 alone (histories of --changes, default 600,6000): changes.json, .md, .png, .svg",
    )  # fmt: skip
    parser.add_argument(
        "--only-user-path", action="store_true",
        help="run item U alone (--user-path repeats, default 3): user_path.json and user_path.md",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    args = parser.parse_args(argv)
    bad_scale_out = args.scale_out < 0 or args.scale_out == 1
    if args.scans < 1 or args.repeats < 1 or args.live_seconds < 0 or bad_scale_out:
        print(
            "mrf_bench: --scans and --repeats must be >= 1, --live-seconds >= 0, --scale-out 0 or >= 2",
            file=sys.stderr,
        )
        sys.exit(2)
    # SIGTERM exits through the finally blocks, so the live item's node is stopped too.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"mrf_bench: cannot create {args.out}: {error}", file=sys.stderr)
        sys.exit(2)
    log = lambda message: tqdm.write(message, file=sys.stderr)  # noqa: E731 (above a bar, if one is shown)
    if args.only_user_path:
        repeats = args.user_path or 3
        measured = user_path.run(args.datasets, args.cref, repeats, args.campus, log)
        results = {"machine": machine(), "user_path": measured}
        write_user_path(args.out, results)
        return
    if args.only_changes:
        args.changes = args.changes or DEFAULT_HISTORIES
        bars = scan_bars(args.no_progress)
        results = {"machine": machine(), "changes": changes_item(args, hokuyo_scans(args.scans), log, bars)}
        write_changes(args.out, results)
        return
    results = run(args, log)
    (args.out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "bench.md").write_text(table(results))
    write_plot(args.out, results)
    print(table(results))
    print(f"wrote {args.out / 'bench.json'}, bench.md, bench.png and bench.svg")
    if "changes" in results:
        write_changes(args.out, results)


def write_user_path(out: Path, results: dict[str, Any]) -> None:
    """Item U on its own: user_path.json (with the machine) and user_path.md."""
    write_item(out, "user_path", results, user_path.table_rows(results["user_path"]))
    print((out / "user_path.md").read_text(), end="")
    print(f"wrote {out / 'user_path.json'} and user_path.md")


def write_changes(out: Path, results: dict[str, Any]) -> None:
    """Item 8 on its own: changes.json (with the machine), changes.md, changes.png and .svg."""
    write_item(out, "changes", results, changes.table_rows(results["changes"]))
    write_changes_plot(out, results["changes"])
    print(f"wrote {out / 'changes.json'}, changes.md, changes.png and changes.svg")


if __name__ == "__main__":
    main()
