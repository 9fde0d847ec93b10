"""Mapping real CARMEN logs end to end, and how consistent the maps are with the scans.

A log is imported into a rosbag2 (carmen_import), the bag is replayed through the node's
own path (bag_mapping), and the final raw and filtered maps are scored against the scan
end points. The poses are SLAM-corrected, so in a consistent map most end points fall on
cells the map calls occupied; crisper walls mean fewer occupied cells.

The real robot bags (ROS 1, poses in TF) are mapped as ``mrf_replay BAG --params FILE``
maps them, with what it detects; their table says what was detected and integrated.

Every log and bag is also mapped with every 10th scan held out, and the raw map and each
filter mode's map asked about the held-out beams (heldout_maps): what a planner needs, the
map predicting what the laser sees next, rather than the scans that built it.

    python -m tools.real_data [DATASETS] [--bags DIR] [--params FILE] [--out DIR]

writes ``real_data.json``, ``real_data.md`` (the table), ``real_bags.md``, ``heldout.md``
and ``heldout.json`` (held-out beams) and one raw-beside-filtered PNG per dataset and bag
into DIR (default docs/real_data).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrf_occupancy_ros.bags.mapping import TrackedMapper, map_bags
from mrf_occupancy_ros.bags.outputs import figure_title
from mrf_occupancy_ros.bags.plan import PlanOptions, plan_bag
from mrf_occupancy_ros.bench.recordings import bag_source, log_source, scores, split_map
from mrf_occupancy_ros.core.modes import FilterMode
from mrf_occupancy_ros.datasets.carmen import CarmenLog, parse_log, read_lines
from mrf_occupancy_ros.datasets.carmen_import import import_log
from mrf_occupancy_ros.errors import BagError, CarmenError, ParamsError, ReplayError
from mrf_occupancy_ros.files.figures import save, side_by_side
from mrf_occupancy_ros.files.params import Value, load_params_file

from .heldout_maps import table as heldout_table

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATASETS = REPO.parent / "shared" / "datasets"
DEFAULT_BAGS = REPO.parent / "shared" / "rosbags"
DEFAULT_PARAMS = REPO / "config" / "real_lidar.yaml"


@dataclass(frozen=True)
class Consistency:
    """How one map agrees with the scan end points."""

    endpoints_on_occupied: float  # share of end points whose cell is occupied (100)
    occupied_cells: int
    free_share: float  # share of known cells that are free (0)

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


@dataclass(frozen=True)
class DatasetResult:
    name: str
    scans: int
    seconds: float
    scans_per_second: float
    raw: Consistency
    filtered: Consistency


def log_endpoints(log: CarmenLog, max_range: float) -> np.ndarray:
    """World (x, y) of every returned beam of every scan whose range is at most max_range."""
    points = []
    for scan in log.scans:
        angles = scan.laser_pose.yaw + scan.angle_min + scan.angle_increment * np.arange(scan.ranges.size)
        hit = np.isfinite(scan.ranges) & (scan.ranges <= min(max_range, scan.range_max))
        r = scan.ranges[hit].astype(np.float64)
        pose = scan.laser_pose
        points.append(np.stack([pose.x + r * np.cos(angles[hit]), pose.y + r * np.sin(angles[hit])], axis=1))
    return np.concatenate(points) if points else np.zeros((0, 2))


def consistency(
    values: np.ndarray, origin: tuple[float, float], resolution: float, endpoints: np.ndarray
) -> Consistency:
    """Score OccupancyGrid ``values`` (row 0 = lowest y) against end points (world, m)."""
    cols = np.floor((endpoints[:, 0] - origin[0]) / resolution).astype(np.int64)
    rows = np.floor((endpoints[:, 1] - origin[1]) / resolution).astype(np.int64)
    inside = (rows >= 0) & (rows < values.shape[0]) & (cols >= 0) & (cols < values.shape[1])
    on_occupied = np.zeros(endpoints.shape[0], dtype=bool)
    on_occupied[inside] = values[rows[inside], cols[inside]] == 100
    known = values >= 0
    return Consistency(
        endpoints_on_occupied=float(on_occupied.mean()) if on_occupied.size else 0.0,
        occupied_cells=int(np.count_nonzero(values == 100)),
        free_share=float(np.count_nonzero(values == 0) / max(1, np.count_nonzero(known))),
    )


def map_log(path: Path, values: dict[str, Value], workdir: Path) -> tuple[TrackedMapper, CarmenLog, float]:
    """Import and replay one log; returns the final mapper, the parsed log and the replay
    wall time in seconds."""
    log = parse_log(read_lines(path))
    bag = workdir / path.name.split(".")[0]
    import_log(log, bag)
    plan = plan_bag(bag, PlanOptions(pose_topic="/pose"))
    started = time.perf_counter()
    mapper = map_bags([plan], values).runs[0].mapper
    return mapper, log, time.perf_counter() - started


def evaluate(path: Path, values: dict[str, Value], workdir: Path) -> tuple[DatasetResult, TrackedMapper]:
    mapper, log, seconds = map_log(path, values, workdir)
    max_range = float(values["max_range"]) or np.inf
    endpoints = log_endpoints(log, max_range)
    result = DatasetResult(
        name=path.parent.name,
        scans=len(log.scans),
        seconds=round(seconds, 3),
        scans_per_second=round(len(log.scans) / seconds, 1),
        raw=consistency(mapper.raw_values, mapper.origin, mapper.resolution, endpoints),
        filtered=consistency(mapper.filtered_values, mapper.origin, mapper.resolution, endpoints),
    )
    return result, mapper


@dataclass(frozen=True)
class BagResult:
    name: str
    scans: int
    integrated: int
    seconds: float
    scan_topics: tuple[str, ...]
    pose_source: str
    fixed_frame: str
    notes: tuple[str, ...]


def map_bag_file(path: Path, values: dict[str, Value]) -> tuple[BagResult, TrackedMapper]:
    """Plan (detect) and map one bag as mrf_replay does with no options but --params."""
    started = time.perf_counter()
    plan = plan_bag(path, PlanOptions(preferred_fixed_frame=str(values["map_frame"])))
    result = map_bags([plan], values)
    seconds = time.perf_counter() - started
    stats = result.runs[0].stats
    row = BagResult(
        path.parent.name, plan.scan_count, stats.scans_integrated, round(seconds, 2), plan.scan_topics,
        plan.pose_source, plan.fixed_frame, plan.notes,
    )  # fmt: skip
    return row, result.runs[0].mapper


def write_figure(path: Path, name: str, mapper: TrackedMapper, values: dict[str, Value]) -> Path:
    """A PNG of the raw beside the filtered map, in metres of the map's frame, with the
    laser's path over them."""
    title = figure_title([name], len(mapper.path), values)
    laser = np.array(mapper.path, dtype=np.float64).reshape(-1, 2)
    raw, filtered = mapper.raw_values, mapper.filtered_values
    figure = side_by_side(
        [raw, filtered], ["raw", "filtered"], mapper.resolution, mapper.origin, title=title, paths=[laser]
    )
    return save(figure, path)


def bag_table(results: list[BagResult]) -> str:
    lines = [
        "| bag | scans integrated | scan topic | poses | fixed frame | seconds |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r.name} | {r.integrated} / {r.scans} | {', '.join(r.scan_topics)} | {r.pose_source} "
            f"| {r.fixed_frame} | {r.seconds:.1f} |"
        )
    notes = [f"- {r.name}: {note}" for r in results for note in r.notes]
    return "\n".join([*lines, *([""] if notes else []), *notes]) + "\n"


def table(results: list[DatasetResult]) -> str:
    """The Markdown table of results."""
    lines = [
        "| dataset | scans | scans/s | end points on occupied (raw / filtered) "
        "| occupied cells (raw / filtered) | free share of known (raw / filtered) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r.name} | {r.scans} | {r.scans_per_second:.0f} "
            f"| {r.raw.endpoints_on_occupied:.3f} / {r.filtered.endpoints_on_occupied:.3f} "
            f"| {r.raw.occupied_cells} / {r.filtered.occupied_cells} "
            f"| {r.raw.free_share:.3f} / {r.filtered.free_share:.3f} |"
        )
    return "\n".join(lines) + "\n"


def held_out(logs: list[Path], bags: list[Path], values: dict[str, Value], workdir: Path) -> dict[str, Any]:
    """Held-out beam agreement (heldout_maps.scores) of every log and bag, by name."""
    sources = [log_source(path, workdir) for path in logs] + [bag_source(path, values) for path in bags]
    return {source.name: scores(*split_map(source, values)) for source in sources}


def heldout_markdown(results: dict[str, Any], values: dict[str, Value]) -> str:
    setting = ", ".join(f"{key} {values[key]}" for key in ("resolution", "p_hit", "p_miss", "clamp"))
    return (
        f"Held-out beams (every 10th scan kept out of the map; {setting}; hit, blocked and "
        "unknown of the trinary map, log-loss and Brier of the scale map):\n\n"
        + "\n".join(heldout_table(results, ("raw", *FilterMode.values())))
        + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="real_data", description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="?", type=Path, default=DEFAULT_DATASETS)
    parser.add_argument("--bags", type=Path, default=DEFAULT_BAGS, help="folder of <name>/<bag> robot bags")
    parser.add_argument("--params", type=Path, default=DEFAULT_PARAMS)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "real_data")
    args = parser.parse_args(argv)
    try:
        values = load_params_file(args.params)
        logs = sorted(args.datasets.glob("*/*.log.gz"))
        if not logs:
            raise CarmenError(f"no */*.log.gz under {args.datasets}")
        args.out.mkdir(parents=True, exist_ok=True)
        results = []
        with tempfile.TemporaryDirectory() as workdir:
            for path in logs:
                result, mapper = evaluate(path, values, Path(workdir))
                results.append(result)
                write_figure(args.out / f"{result.name}.png", result.name, mapper, values)
                print(
                    f"{result.name}: {result.scans} scans, {result.scans_per_second} scans/s", file=sys.stderr
                )
            heldout = held_out(logs, sorted(args.bags.glob("*/*.bag")), values, Path(workdir))
        bag_results = []
        for path in sorted(args.bags.glob("*/*.bag")):
            row, mapper = map_bag_file(path, values)
            bag_results.append(row)
            write_figure(args.out / f"{row.name}.png", row.name, mapper, values)
            print(f"{row.name}: {row.integrated}/{row.scans} scans, {row.pose_source}", file=sys.stderr)
    except (CarmenError, BagError, ReplayError, ParamsError, OSError) as error:
        print(f"real_data: {error}", file=sys.stderr)
        return 2
    (args.out / "real_data.json").write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    (args.out / "real_data.md").write_text(table(results))
    print(table(results))
    if bag_results:
        (args.out / "real_bags.md").write_text(bag_table(bag_results))
        print(bag_table(bag_results))
    (args.out / "heldout.json").write_text(json.dumps(heldout, indent=1) + "\n")
    (args.out / "heldout.md").write_text(heldout_markdown(heldout, values))
    print(heldout_markdown(heldout, values))
    return 0


if __name__ == "__main__":
    sys.exit(main())
