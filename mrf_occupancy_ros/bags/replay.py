"""``mrf_replay``: map recorded bags with the node's own code, and write the maps.

    mrf_replay [BAG ...] [--params FILE] [--out DIR] [--scan-topic T ...] [--pose-topic T]
               [--fixed-frame F] [--base-frame F] [--timeline [PERIOD]]
               [--jobs N | --scheduler ADDRESS] [--live [--rate R] [--namespace NS]]
               [--foxglove [PORT]]

BAG is a rosbag2 directory, an .mcap or .db3 file, a ROS 1 .bag file or a folder of them.
What to map is detected (bag_plan) unless given, and said in one line per bag. With no
BAG, the bundled corridor bag (the paper's experiment) is replayed with its parameters.
Offline (the default), scans and poses go through pipeline.ScanPipeline with bag time as
the clock; with ``--live`` the installed ``mrf_mapper`` node maps them over DDS instead
(bags.live). ``--foxglove [PORT]`` serves a Foxglove live view while the bag plays, at
``--rate`` times its speed (foxglove_view; with ``--live`` the node serves it).
``--jobs N`` maps the bags on a local Dask cluster of N worker processes,
``--scheduler ADDRESS`` on a running Dask cluster (cluster.py); the merged map is the
serial one bit for bit. Outputs go to DIR (default ./mrf_output): see replay_outputs.
Errors are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..core import engine
from ..errors import BagError, MapCapacityError, ParamsError, ReplayError
from ..files.params import Value, defaults, load_params_file, mapper_config
from ..ingest.diagnosis import diagnose
from ..view import DEFAULT_PORT
from .mapping import BagRun, MappingResult, map_bags
from .outputs import FinalMaps, Outputs, counts
from .plan import BagPlan, PlanOptions, plan_bag
from .recordings import separate_recordings
from .timeline import MapPair, MapTimeline
from .writer import mcap_file

PACKAGE = "mrf_occupancy_ros"
DEFAULT_BAG = "corridor"
SOURCE_ROOT = Path(__file__).resolve().parents[2]
"""The source checkout this module runs from (if it is one: it has package.xml)."""


def package_share(*parts: str, source_root: Path = SOURCE_ROOT) -> Path | None:
    """A file of the package's share folder: in the source checkout this module runs from,
    else under ``<prefix>/share/mrf_occupancy_ros`` of the first AMENT_PREFIX_PATH prefix
    that has the package (as ament_index finds it)."""
    source = source_root.joinpath(*parts)
    if (source_root / "package.xml").is_file() and source.exists():
        return source
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", PACKAGE)
        candidate = Path(prefix, "share", PACKAGE, *parts)
        if marker.is_file():
            return candidate if candidate.exists() else None
    return None


def bundled_bag(name: str = DEFAULT_BAG, source_root: Path = SOURCE_ROOT) -> tuple[Path, Path]:
    """The bundled bag ``name`` and its params file; raises ReplayError if not installed."""
    bag = package_share("bags", name, source_root=source_root)
    params = package_share("bags", f"{name}_params.yaml", source_root=source_root)
    if bag is None or params is None:
        raise ReplayError(f"the bundled bag '{name}' is in neither the source tree nor AMENT_PREFIX_PATH")
    return bag, params


def scan_bar(total: int, no_progress: bool) -> tqdm:
    """A bar of the scans read (count, rate, time left) on stderr, only if it is a terminal."""
    return tqdm(total=total, unit="scan", file=sys.stderr, disable=no_progress or not sys.stderr.isatty())


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="mrf_replay",
        description="Map recorded bags (rosbag2, ROS 1) with the mapper node's own code and write the maps.",
        epilog="Writes map_raw.pgm/.yaml, map_filtered.pgm/.yaml, maps.png, maps.mcap and summary.json "
        "into --out. With no BAG: the bundled corridor bag with its parameters.",
    )
    parser.add_argument(
        "bags",
        nargs="*",
        type=Path,
        metavar="BAG",
        help="rosbag2 directory, .mcap, .db3, ROS 1 .bag or a folder of them",
    )
    parser.add_argument(
        "--params", type=Path, help="ROS 2 params file (mrf_mapper: or /**: ros__parameters:)"
    )
    parser.add_argument("--out", type=Path, default=Path("mrf_output"), help="output folder (./mrf_output)")
    parser.add_argument(
        "--scan-topic", action="append", default=[], metavar="T",
        help="LaserScan topic; repeat for several lasers (default: the only one, or /scan)",
    )  # fmt: skip
    parser.add_argument(
        "--pose-topic", metavar="T", help="pose topic (default: TF, else a pose topic in the fixed frame)"
    )
    parser.add_argument(
        "--fixed-frame",
        metavar="F",
        help="frame of the map (default: map if TF or poses reach it, else odom)",
    )
    parser.add_argument("--base-frame", default="base_link", metavar="F", help="robot base frame (base_link)")
    parser.add_argument("--truth-topic", default="/ground_truth", help="ground-truth OccupancyGrid topic")
    parser.add_argument(
        "--timeline", nargs="?", type=float, const=0.0, metavar="PERIOD",
        help="also write the maps published every PERIOD s of bag time into maps.mcap (publish_period)",
    )  # fmt: skip
    parser.add_argument(
        "--jobs", type=int, default=1,
        help="map bags in parallel on N local Dask worker processes (no clamping, change_scans 0)",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="map bags on the running Dask cluster at ADDRESS (tcp://host:8786); its workers need "
        "this package and must open the bags at the paths given",
    )  # fmt: skip
    parser.add_argument("--live", action="store_true", help="map through the installed mrf_mapper node")
    parser.add_argument(
        "--foxglove", nargs="?", type=int, const=DEFAULT_PORT, metavar="PORT",
        help=f"serve a Foxglove live view on ws://<host>:PORT ({DEFAULT_PORT}) while replaying, "
        "at --rate times the bag's speed",
    )  # fmt: skip
    parser.add_argument(
        "--rate", type=float, default=1.0, help="--live / --foxglove playback speed factor (1.0)"
    )
    parser.add_argument(
        "--namespace", default="", metavar="NS", help="--live: the node's namespace (a robot's)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    if args.scheduler is not None and args.jobs != 1:
        parser.error("--jobs goes without --scheduler (the cluster's workers map the bags)")
    if args.scheduler is not None and args.live:
        parser.error("--scheduler goes without --live")
    if not args.rate > 0.0:
        parser.error("--rate must be > 0")
    if args.namespace and not args.live:
        parser.error("--namespace goes with --live")
    if args.namespace and not args.namespace.startswith("/"):
        args.namespace = "/" + args.namespace
    if args.foxglove is not None and not 0 < args.foxglove < 65536:
        parser.error("--foxglove PORT must be 1..65535")
    if args.timeline is not None and args.timeline < 0.0:
        parser.error("--timeline PERIOD must be > 0")
    return args


def load_values(args: argparse.Namespace) -> tuple[list[Path], dict[str, Value], str]:
    """The bags, the parameter values and where the values came from."""
    bags, params = list(args.bags), args.params
    if not bags:
        bag, bundled_params = bundled_bag()
        bags = [bag]
        params = params or bundled_params
    if params is None:
        return bags, defaults(), "defaults"
    return bags, load_params_file(params), str(params)


def plan_options(args: argparse.Namespace, values: dict[str, Value]) -> PlanOptions:
    return PlanOptions(
        scan_topics=tuple(args.scan_topic),
        pose_topic=args.pose_topic,
        fixed_frame=args.fixed_frame,
        preferred_fixed_frame=str(values["map_frame"]).lstrip("/"),
        base_frame=args.base_frame.lstrip("/"),
        truth_topic=args.truth_topic,
        pose_tolerance=float(values["pose_tolerance"]),
        pose_buffer_span=float(values["pose_buffer_span"]),
        laser_mount=(float(values["laser_x"]), float(values["laser_y"]), float(values["laser_yaw"])),
    )


def timeline_period(args: argparse.Namespace, values: dict[str, Value]) -> float | None:
    """Seconds of bag time between the timeline's maps, None for the final maps only."""
    if args.timeline is None:
        return None
    return args.timeline or float(values["publish_period"])


def offline_summary(result: MappingResult, jobs: int, scheduler: str | None = None) -> dict[str, Any]:
    runs = result.runs
    scans = sum(r.stats.scans_received for r in runs)
    first = runs[0].plan
    return {
        "mode": "offline",
        "fixed_frame": first.fixed_frame,
        "scan_topic": first.scan_topic,
        "pose_source": first.pose_source,
        "bags": [_bag_entry(run) for run in runs],
        "scans_read": scans,
        "scans_integrated": sum(r.stats.scans_integrated for r in runs),
        "scans_rejected": counts([r.stats.scans_rejected for r in runs]),
        "poses_read": sum(r.stats.poses_received for r in runs),
        "poses_rejected": counts([r.stats.poses_rejected for r in runs]),
        "transforms_read": sum(r.stats.transforms_received for r in runs),
        "transforms_rejected": counts([r.stats.transforms_rejected for r in runs]),
        "mapping_seconds": round(result.seconds, 4),
        "scans_per_second": round(scans / result.seconds, 1) if result.seconds > 0 else None,
        "jobs": jobs,
        "scheduler": scheduler,
        "combine": result.combine,
        "notes": [note for run in runs for note in run.plan.notes] + result.notes,
        "diagnosis": [f"{run.plan.path.name}: {run.diagnosis}" for run in runs if run.diagnosis],
    }


def _bag_entry(run: BagRun) -> dict[str, Any]:
    plan, stats = run.plan, run.stats
    return {
        "path": str(plan.path),
        "scan_topic": plan.scan_topic,
        "scan_topics": list(plan.scan_topics),
        "scan_frames": list(plan.scan_frames),
        "fixed_frame": plan.fixed_frame,
        "pose_source": plan.pose_source,
        "pose_topic": plan.pose_topic,
        "pose_type": plan.pose_type,
        "clock_offset_s": round(plan.clock_offset_ns * 1e-9, 6),
        "clock_shifts_s": {key: round(ns * 1e-9, 6) for key, ns in sorted(plan.clock_shifts_ns.items())},
        "truth_topic": plan.truth_topic,
        "scans_read": stats.scans_received,
        "scans_integrated": stats.scans_integrated,
        "scans_rejected": dict(sorted(stats.scans_rejected.items())),
        "poses_read": stats.poses_received,
        "poses_rejected": dict(sorted(stats.poses_rejected.items())),
        "transforms_read": stats.transforms_received,
        "transforms_rejected": dict(sorted(stats.transforms_rejected.items())),
        "seconds": round(run.seconds, 4),
        "notes": list(plan.notes),
        "pose_candidates": dict(plan.candidates),
        "scans_placed_by_stamps": plan.placed,
        "diagnosis": run.diagnosis,
    }


def engine_summary(result: MappingResult) -> dict[str, Any]:
    """Which engine mapped the scans: numba's kernels load in the background while the
    bags are planned, and mapping waits for the rest of their load (``kernel_wait_seconds``,
    not mapping time): the numpy engine is some forty times slower per scan."""
    mappers = {id(run.mapper): run.mapper for run in result.runs}.values()
    return {
        "compiled_scans": sum(mapper.compiled_scans for mapper in mappers),
        "numba_load_seconds": None if engine.load_seconds is None else round(engine.load_seconds, 4),
        "kernel_wait_seconds": round(result.kernel_wait_seconds, 4),
        "numba_load_error": engine.load_error,
    }


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    engine.load_in_background()  # while the bags are planned; mapping waits for the rest
    bags, values, params_source = load_values(args)
    mapper_config(values)  # fail early on a parameter set the core cannot use
    if args.live and len(bags) != 1:
        raise ReplayError("--live replays one bag at a time")
    options = plan_options(args, values)
    plans = [plan_bag(path, options) for path in bags]
    for plan in plans:
        print(f"mrf_replay: {plan.summary()}", file=sys.stderr)
        for note in plan.notes:
            print(f"mrf_replay: note: {plan.path.name}: {note}", file=sys.stderr)
    recordings = separate_recordings(plans)
    if recordings:
        print(f"mrf_replay: note: {recordings}", file=sys.stderr)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReplayError(f"cannot create {out}: {error.strerror}") from None
    notes = [recordings] if recordings else []
    outputs = Outputs(out, values, params_source, [plan.path.name for plan in plans], notes)
    outputs.summary["planning_seconds"] = round(time.perf_counter() - started, 4)
    if args.live:
        from .live import live_replay  # it imports rclpy, needed only here

        if args.foxglove is not None:  # the node serves the view
            values["foxglove_port"] = args.foxglove
        summary, maps, truth, views = live_replay(plans, values, args, out)
        outputs.write(summary, maps, truth, views, summary["writing_seconds"])
    else:
        with mcap_file(out / "maps.mcap") as writer:
            timeline = MapTimeline(writer, timeline_period(args, values), plans[0].fixed_frame)
            final = replay_offline(args, plans, values, timeline, outputs)
            closing = time.perf_counter()
            timeline.finish(final)  # last, once the log-odds are released: see bags.mapping
        outputs.summary["timeline_messages"] = timeline.count
        outputs.written_seconds += time.perf_counter() - closing
    summary = outputs.close(started)
    rate = summary.get("scans_per_second")
    print(
        f"mrf_replay: {summary['scans_integrated']}/{summary['scans_read']} scans integrated"
        + (f" ({rate:,.0f} scans/s)" if rate else "")
        + f"; wrote {', '.join(p.name for p in outputs.written)} to {out}"
    )
    return 0


def replay_offline(
    args: argparse.Namespace, plans: list[BagPlan], values: dict[str, Value], timeline: MapTimeline,
    outputs: Outputs,
) -> MapPair:  # fmt: skip
    """Map the bags here (``timeline`` gets the maps on its publish clock) and write every
    output but the timeline's final pair, which is returned: when this returns, nothing
    holds the mapper's log-odds any longer."""
    view = None
    if args.foxglove is not None:
        from .foxglove_view import open_view  # loads the Foxglove SDK: only here

        view = open_view(args.foxglove, plans, float(values["publish_period"]), args.rate)
        print(f"mrf_replay: Foxglove view on ws://<this host>:{args.foxglove}", file=sys.stderr)
    try:
        with scan_bar(sum(plan.scan_count for plan in plans), args.no_progress) as bar:
            read = lambda done: bar.update(done - bar.n)  # noqa: E731 (map_bags counts the scans read)
            result = map_bags(plans, values, args.jobs, timeline, read, scheduler=args.scheduler, view=view)
    finally:
        if view is not None:
            view.close()
    for note in result.notes:
        print(f"mrf_replay: note: {note}", file=sys.stderr)
    tolerance = float(values["pose_tolerance"])
    for bag in result.runs:
        bag.diagnosis = diagnose(bag.stats, bag.plan.inputs, tolerance, bag.plan.alternative)
        if bag.diagnosis:
            print(f"mrf_replay: {bag.plan.path.name}: {bag.diagnosis}", file=sys.stderr)
    mapper = result.mapper
    maps = FinalMaps(
        mapper.raw_values, mapper.filtered_values, mapper.resolution, mapper.origin,
        mapper.raw, mapper.filtered, tuple(result.paths),
    )  # fmt: skip
    summary = offline_summary(result, args.jobs, args.scheduler)
    summary["engine"] = engine_summary(result)
    outputs.write(summary, maps, result.truth, result.views, timeline.seconds)
    return result.final


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        return run(args)
    except (ReplayError, BagError, ParamsError, MapCapacityError, ValueError, OSError) as error:
        message = " ".join(str(error).split()) or type(error).__name__
        print(f"mrf_replay: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mrf_replay: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
