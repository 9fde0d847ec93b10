"""What mrf_bench measures in-process: the core's per-scan update, map-size independence,
building the OccupancyGrid messages, memory per cell, and replays of real CARMEN logs.

Times are wall-clock seconds of time.perf_counter around the call measured; every figure
is the median over ``repeats`` runs (in each run every scan of the workload once, in the
same order), on a mapper that has already seen the scans once (so the map holds them and
no run pays for growing it). Runs with and without the filter alternate, so drifts of the
machine hit both alike.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import Header

from ..bags.replay import package_share
from ..core.config import MapperConfig
from ..core.grid import CellBox
from ..core.mapper import OnlineMapper
from ..core.modes import Engine
from ..core.scan import LaserScan, Pose2D
from ..core.sensor_model import SensorModel
from ..datasets.carmen import parse_log, read_lines
from ..errors import CarmenError, Rejected
from ..files.params import load_params_file, mapper_config
from ..ros.ros_messages import map_metadata, occupancy_grid, time_msg
from .bars import Advance, Bars, no_bars
from .scans import BUILDING_SIZE, RESOLUTION, Workload

Scans = Sequence[tuple[LaserScan, Pose2D]]
PUBLISH_MAP_CELLS = 4000
"""Side of the map (cells) whose OccupancyGrid messages are built."""
LARGE_MAP_SIZE = 400.0
"""Side (m) of the large map of the map-size comparison; the small one is the building."""
EXACT_CHUNK = 16
"""Grid chunk of the pre-sized maps: their sides (cells) are multiples of it."""
CELL_COUNT_SCANS = 20
"""Item 1's cells per scan: the mean over the workload's first scans."""


def new_mapper(config: MapperConfig, engine: Engine) -> OnlineMapper:
    return OnlineMapper(replace(config, engine=engine))


def run_seconds(mapper: OnlineMapper, scans: Scans) -> np.ndarray:
    """Seconds of each insert_scan call, in order."""
    seconds = np.empty(len(scans))
    for k, (scan, pose) in enumerate(scans):
        started = time.perf_counter()
        mapper.insert_scan(scan, pose)
        seconds[k] = time.perf_counter() - started
    return seconds


def _timed_runs(
    mappers: dict[str, OnlineMapper], scans: Scans, repeats: int, advance: Advance
) -> dict[str, np.ndarray]:
    """Per mapper ``name``: the total seconds of each run, and (``name_scans``) the seconds
    of every scan of every run; the mappers' runs alternate. ``advance`` gets each run's
    scans: (1 + repeats) * len(mappers) * len(scans) in all."""
    for mapper in mappers.values():
        run_seconds(mapper, scans)  # the map now holds every scan: no growth while timed
        advance(len(scans))
    totals: dict[str, list[float]] = {name: [] for name in mappers}
    per_scan: dict[str, list[np.ndarray]] = {name: [] for name in mappers}
    for _ in range(repeats):
        for name, mapper in mappers.items():
            seconds = run_seconds(mapper, scans)
            advance(len(scans))
            totals[name].append(float(seconds.sum()))
            per_scan[name].append(seconds)
    return {name: np.array(totals[name]) for name in mappers} | {
        f"{name}_scans": np.concatenate(per_scan[name]) for name in mappers
    }


def _rate(total_seconds: np.ndarray, scans: int) -> float:
    return scans / float(np.median(total_seconds))


def throughput(
    workload: Workload, repeats: int, engine: Engine, bars: Bars = no_bars
) -> dict[str, dict[str, float]]:
    """Item 1: scans/s of insert_scan with and without the filter, no-return clearing off and on."""
    results = {}
    n = len(workload.scans)
    counted = workload.scans[:CELL_COUNT_SCANS]
    with bars(2 * (2 * (1 + repeats) * n + len(counted)), "1. per-scan update") as advance:
        for clear in (False, True):
            config = MapperConfig(resolution=RESOLUTION, sensor=SensorModel(clear_on_no_return=clear))
            mappers = {
                "filtered": new_mapper(config, engine),
                "raw": new_mapper(replace(config, filter_enabled=False), engine),
            }
            runs = _timed_runs(mappers, workload.scans, repeats, advance)
            filtered, raw = _rate(runs["filtered"], n), _rate(runs["raw"], n)
            results["clear_on_no_return" if clear else "no_clearing"] = {
                "filtered_scans_per_s": round(filtered, 1),
                "raw_scans_per_s": round(raw, 1),
                "filter_cost_ratio": round(raw / filtered, 3),
                "filtered_ms_p50": round(1e3 * float(np.median(runs["filtered_scans"])), 3),
                "filtered_ms_p99": round(1e3 * float(np.percentile(runs["filtered_scans"], 99)), 3),
                "raw_ms_p50": round(1e3 * float(np.median(runs["raw_scans"])), 3),
                "cells_per_scan": round(_cells_per_scan(mappers["filtered"], counted), 1),
            }
            advance(len(counted))
    return results


def _cells_per_scan(mapper: OnlineMapper, scans: Scans) -> float:
    return float(np.mean([mapper.insert_scan(scan, pose).observed_cells for scan, pose in scans]))


def _square_box(side_m: float) -> CellBox:
    """Cells of a square of ``side_m`` metres centred on the building."""
    centre, half = round(BUILDING_SIZE / 2 / RESOLUTION), math.ceil(side_m / 2 / RESOLUTION)
    return CellBox(centre - half, centre - half, centre + half, centre + half)


def map_size(
    workload: Workload, repeats: int, engine: Engine, bars: Bars = no_bars
) -> dict[str, float | list[int]]:
    """Item 2: per-scan time in a 40 m x 40 m map and in a 400 m x 400 m one (same scans),
    and item 5: bytes per cell of the whole mapper state of the large map."""
    config = MapperConfig(resolution=RESOLUTION, max_cells=200_000_000, grow_chunk=EXACT_CHUNK)
    small, large = new_mapper(config, engine), new_mapper(config, engine)
    small.grid.ensure(_square_box(BUILDING_SIZE).dilated(small.radius))
    large.grid.ensure(_square_box(LARGE_MAP_SIZE))
    n = len(workload.scans)
    with bars(2 * (1 + repeats) * n, "2. map size") as advance:
        runs = _timed_runs({"small": small, "large": large}, workload.scans, repeats, advance)
    small_ms, large_ms = 1e3 * float(np.median(runs["small"])) / n, 1e3 * float(np.median(runs["large"])) / n
    rows, cols = large.shape
    state = large.grid.nbytes + large.kernel.nbytes
    results = {
        "small_map_cells": list(small.shape),
        "large_map_cells": list(large.shape),
        "small_map_ms_per_scan": round(small_ms, 3),
        "large_map_ms_per_scan": round(large_ms, 3),
        "large_to_small_ratio": round(large_ms / small_ms, 3),
        "bytes_per_cell": round(state / (rows * cols), 3),
        "layer_bytes_per_cell": {name: layer.itemsize for name, layer in large.grid.layers.items()},
    }
    del small, large
    return results


def publishing(workload: Workload, repeats: int, engine: Engine) -> dict[str, float | list[int]]:
    """Item 3: building both OccupancyGrid messages (and serialising them, as publish does)
    of a 4000 x 4000 map right after a scan changed a small part of it."""
    mapper = new_mapper(MapperConfig(resolution=RESOLUTION, grow_chunk=EXACT_CHUNK), engine)
    mapper.grid.ensure(_square_box(PUBLISH_MAP_CELLS * RESOLUTION))
    for scan, pose in workload.scans:
        mapper.insert_scan(scan, pose)
    build, serialise = [], []
    for k in range(repeats):
        scan, pose = workload.scans[k % len(workload.scans)]
        changed = mapper.insert_scan(scan, pose).changed
        started = time.perf_counter()
        stamp = time_msg(float(k))
        header = Header(stamp=stamp, frame_id="map")
        info = map_metadata(mapper.resolution, mapper.origin, mapper.shape, stamp)
        messages = (
            occupancy_grid(header, info, mapper.filtered_values),
            occupancy_grid(header, info, mapper.raw_values),
        )
        built = time.perf_counter()
        for message in messages:
            serialize_message(message)
        build.append(built - started)
        serialise.append(time.perf_counter() - built)
    return {
        "map_cells": list(mapper.shape),
        "changed_cells_per_scan": changed.cells if changed else 0,
        "build_both_ms": round(1e3 * float(np.median(build)), 3),
        "serialize_both_ms": round(1e3 * float(np.median(serialise)), 3),
    }


def real_logs(
    datasets: Path, engine: Engine, log: Callable[[str], None], bars: Bars = no_bars
) -> dict[str, dict[str, float]]:
    """Item 6: each CARMEN log of ``datasets`` (``*/*.log.gz``) replayed through insert_scan
    with config/real_lidar.yaml; parsing is timed apart from mapping."""
    params = package_share("config", "real_lidar.yaml")
    if params is None:
        log("mrf_bench: config/real_lidar.yaml is not installed: the real logs use the default parameters")
        config = MapperConfig()
    else:
        config = mapper_config(load_params_file(params))
    results = {}
    for path in sorted(datasets.glob("*/*.log.gz")) if datasets.is_dir() else []:
        started = time.perf_counter()
        try:
            scans = parse_log(read_lines(path)).scans
        except CarmenError as error:
            log(f"mrf_bench: skipping {path}: {error}")
            continue
        parsed = time.perf_counter()
        mapper, rejected = new_mapper(config, engine), 0
        with bars(len(scans), f"6. {path.parent.name}") as advance:
            for carmen_scan in scans:
                scan = LaserScan(
                    carmen_scan.ranges,
                    carmen_scan.angle_min,
                    carmen_scan.angle_max,
                    carmen_scan.angle_increment,
                    0.0,  # as carmen_import writes them
                    carmen_scan.range_max,
                )
                try:
                    mapper.insert_scan(scan, carmen_scan.laser_pose)
                except Rejected:
                    rejected += 1
                advance(1)
        mapped = time.perf_counter() - parsed
        results[path.parent.name] = {
            "scans": len(scans),
            "beams": int(scans[0].ranges.size) if scans else 0,
            "rejected": rejected,
            "parse_s": round(parsed - started, 3),
            "replay_s": round(mapped, 3),
            "scans_per_s": round(len(scans) / mapped, 1) if mapped > 0 else 0.0,
            "map_cells": list(mapper.shape),
        }
    return results
