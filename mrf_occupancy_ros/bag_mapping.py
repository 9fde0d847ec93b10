"""Mapping recorded bags offline through the node's own path (pipeline.ScanPipeline).

Each bag is read in log-time order; its scans and poses go through ScanPipeline with the
bag's log time as the clock, exactly as the node handles live messages with its clock.
Every bag gets its own synchroniser, so poses of one recording never pair with scans of
another. Without clamping, every bag is mapped into a mapper of its own and the maps are
summed (L = sum L_k and F = sum F_k, since both the log-odds update and the filter are
additive), in bag order, so mapping bags in parallel processes gives bit-for-bit the same
result as mapping them one after another. With clamping the sum is not additive and the
bags are mapped in order into one mapper.

``MapTimeline`` records the maps as the node would publish them: on a clock of
``publish_period`` seconds of bag time, only when the map changed, stamped with the
newest integrated scan.
"""

from __future__ import annotations

import copy
import multiprocessing
import signal
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bag_io import (
    LASER_SCAN,
    LATCHED_QOS,
    OCCUPANCY_GRID,
    BagReader,
    BagWriter,
    grid_values,
    mcap_file,
    occupancy_grid,
)
from .mapper import InsertResult, MapperConfig, OnlineMapper
from .messages import POSE_TYPES
from .metrics import ScanView, truth_from_grid
from .params import Value, mapper_config
from .pipeline import PipelineStats, ScanPipeline, pipeline_from_params
from .scan import LaserScan, Pose2D
from .worlds import World

DEFAULT_POSE_TOPICS = ("/pose", "/odom")
"""Pose topics tried in this order when none is given."""


class ReplayError(Exception):
    """A bag or option replay cannot use (message: one line)."""


@dataclass(frozen=True)
class BagPlan:
    """A bag checked for replay: the topics to read and their types."""

    path: Path
    scan_topic: str
    pose_topic: str
    pose_type: str
    truth_topic: str | None
    scan_count: int


def plan_bag(path: Path, scan_topic: str, pose_topic: str | None, truth_topic: str) -> BagPlan:
    """Open the bag and check its topics; raises ReplayError or bag_io.BagError."""
    with BagReader(path) as reader:
        topics = reader.topics
        listing = ", ".join(sorted(topics)) or "none"
        if scan_topic not in topics:
            raise ReplayError(f"{path}: no topic {scan_topic} (topics: {listing})")
        if topics[scan_topic] != LASER_SCAN:
            raise ReplayError(f"{path}: {scan_topic} is {topics[scan_topic]}, not {LASER_SCAN}")
        if pose_topic is None:
            pose_topic = next((t for t in DEFAULT_POSE_TOPICS if t in topics), DEFAULT_POSE_TOPICS[0])
        if pose_topic not in topics:
            raise ReplayError(f"{path}: no topic {pose_topic} (topics: {listing})")
        if topics[pose_topic] not in POSE_TYPES:
            raise ReplayError(
                f"{path}: {pose_topic} is {topics[pose_topic]}, not one of {', '.join(POSE_TYPES)}"
            )
        truth = truth_topic if truth_topic in topics else None
        if truth is not None and topics[truth] != OCCUPANCY_GRID:
            raise ReplayError(f"{path}: {truth} is {topics[truth]}, not {OCCUPANCY_GRID}")
        return BagPlan(
            path, scan_topic, pose_topic, topics[pose_topic], truth, reader.message_count([scan_topic])
        )


class TrackedMapper(OnlineMapper):
    """An OnlineMapper that also remembers where each integrated scan was taken and which
    beams it had (``views``), so the observable cells can be worked out for metrics."""

    def __init__(self, config: MapperConfig, track: bool):
        super().__init__(config)
        self.track = track
        self.views: list[ScanView] = []

    def insert_scan(self, scan: LaserScan, laser_pose: Pose2D) -> InsertResult:
        result = super().insert_scan(scan, laser_pose)
        if self.track:
            angles = scan.angle_min + scan.angle_increment * np.arange(scan.ranges.size)
            reach = min(scan.range_max, self.config.sensor.max_range)
            self.views.append(ScanView(laser_pose, angles[~np.isnan(scan.ranges)], reach))
        return result


def add_maps(target: OnlineMapper, source: OnlineMapper) -> None:
    """target += source: raw and filtered log-odds summed, known cells united.

    Exact for mappers of the same resolution and kernel without clamping (additivity).
    """
    if source.grid.box.cells == 0:
        return
    target.grid.ensure(source.grid.box)
    rows, cols = target.grid.slices(source.grid.box)
    target.raw[rows, cols] += source.raw
    target.filtered[rows, cols] += source.filtered
    target.observed[rows, cols] |= source.observed
    target.filtered_known[rows, cols] |= source.filtered_known
    target.set_output(target.config.output)  # recompute the OccupancyGrid values


@dataclass
class BagRun:
    """The outcome of mapping one bag."""

    plan: BagPlan
    stats: PipelineStats
    mapper: TrackedMapper
    truth: World | None = None
    seconds: float = 0.0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class MapSource:
    """What the node would be publishing while bag ``index`` plays: the sum of the maps
    of the bags before it (``base``, None for the first) and the current mapper."""

    index: int
    current: OnlineMapper
    stats: PipelineStats
    base: OnlineMapper | None = None
    base_stamp_ns: int | None = None

    @property
    def revision(self) -> tuple[int, int]:
        return (self.index, self.current.revision)

    @property
    def stamp_ns(self) -> int | None:
        """Newest integrated scan stamp (ns), None before the first."""
        stamps = [s for s in (self.base_stamp_ns, self.stats.newest_integrated_stamp_ns) if s is not None]
        return max(stamps) if stamps else None

    def maps(self) -> OnlineMapper:
        if self.base is None:
            return self.current
        combined = copy.deepcopy(self.base)
        add_maps(combined, self.current)
        return combined


class MapTimeline:
    """``/map`` and ``/map_raw`` OccupancyGrids on the node's publish clock, into a bag.

    The replay clock is bag time; each further bag continues one period after the last.
    """

    def __init__(self, writer: BagWriter, period: float, frame: str):
        self.writer = writer
        self.period_ns = max(1, round(period * 1e9))
        self.frame = frame
        self._next_tick: int | None = None
        self._shift = 0  # replay clock minus bag time, ns
        self._end = 0
        self._published: object = None
        self.count = 0

    def start_bag(self, first_ns: int) -> None:
        """Continue the clock with a bag whose first message is at ``first_ns``."""
        if self._next_tick is None:
            self._next_tick = first_ns + self.period_ns
        else:
            self._shift = self._end + self.period_ns - first_ns

    def advance(self, log_ns: int, source: MapSource) -> None:
        """Fire the tick due at or before bag time ``log_ns``, if any."""
        clock = log_ns + self._shift
        self._end = max(self._end, clock)
        if self._next_tick is not None and clock >= self._next_tick:
            self._publish(self._next_tick, source)
            self._next_tick += ((clock - self._next_tick) // self.period_ns + 1) * self.period_ns

    def finish(self, source: MapSource) -> None:
        """Fire the tick after the last message."""
        if self._next_tick is not None:
            self._publish(max(self._next_tick, self._end), source)

    def _publish(self, tick_ns: int, source: MapSource) -> None:
        stamp = source.stamp_ns
        if source.revision == self._published or stamp is None:
            return
        self._published = source.revision
        maps = source.maps()
        for topic, values in (("/map", maps.filtered_values), ("/map_raw", maps.raw_values)):
            grid = occupancy_grid(stamp, self.frame, values, maps.resolution, maps.origin)
            self.writer.write(topic, grid, log_time_ns=tick_ns, qos=LATCHED_QOS)
            self.count += 1


def map_bag(
    plan: BagPlan,
    pipeline: ScanPipeline,
    timeline: MapTimeline | None = None,
    source: MapSource | None = None,
    progress: Callable[[PipelineStats], None] | None = None,
) -> BagRun:
    """Feed one bag's scans and poses, in log-time order, through ``pipeline`` (whose mapper
    is a TrackedMapper) with log time as the clock; ``source`` is what ``timeline`` records."""
    mapper = pipeline.mapper
    assert isinstance(mapper, TrackedMapper)
    run = BagRun(plan, pipeline.stats, mapper)
    topics = [plan.scan_topic, plan.pose_topic, *([plan.truth_topic] if plan.truth_topic else [])]
    started = time.perf_counter()
    with BagReader(plan.path) as reader:
        for message in reader.messages(topics):
            log_ns = message.log_time_ns
            if run.first_ns is None:
                run.first_ns = log_ns
                if timeline is not None:
                    timeline.start_bag(log_ns)
            run.last_ns = log_ns
            if timeline is not None and source is not None:
                timeline.advance(log_ns, source)
            now = log_ns * 1e-9
            if message.topic == plan.scan_topic:
                pipeline.add_scan_msg(message.message, now)
                if progress is not None:
                    progress(pipeline.stats)
            elif message.topic == plan.pose_topic:
                pipeline.add_pose_msg(message.message, now)
            elif run.truth is None:
                info = message.message.info
                origin = (info.origin.position.x, info.origin.position.y)
                run.truth = truth_from_grid(grid_values(message.message), info.resolution, origin)
    pipeline.flush()
    run.seconds = time.perf_counter() - started
    return run


def _map_bag_alone(plan: BagPlan, values: dict[str, Value], track: bool) -> BagRun:
    """map_bag into a fresh mapper (the work of one parallel job)."""
    return map_bag(plan, pipeline_from_params(TrackedMapper(mapper_config(values), track), values))


@dataclass
class MappingResult:
    """The maps of all bags and how they were made."""

    mapper: OnlineMapper
    runs: list[BagRun]
    truth: World | None
    views: list[ScanView]
    combine: str
    seconds: float
    timeline_messages: int = 0
    notes: list[str] = field(default_factory=list)


def map_bags(
    plans: list[BagPlan],
    values: dict[str, Value],
    jobs: int = 1,
    timeline_path: Path | None = None,
    progress: Callable[[int], None] | None = None,
) -> MappingResult:
    """Map every bag into one map (see the module docstring for how bags combine);
    ``progress`` is called with the number of scans read so far."""
    config = mapper_config(values)
    with ExitStack() as stack:
        timeline = None
        if timeline_path is not None:
            writer = stack.enter_context(mcap_file(timeline_path))
            timeline = MapTimeline(writer, float(values["publish_period"]), str(values["map_frame"]))
        return _map_bags(plans, values, config, jobs, timeline, progress)


def _map_bags(
    plans: list[BagPlan],
    values: dict[str, Value],
    config: MapperConfig,
    jobs: int,
    timeline: MapTimeline | None,
    progress: Callable[[int], None] | None,
) -> MappingResult:
    track = any(plan.truth_topic for plan in plans)
    started = time.perf_counter()
    notes: list[str] = []
    if config.clamp and jobs > 1 and len(plans) > 1:
        notes.append("clamping is on, so the maps of the bags do not add up: mapped in order in one process")
    parallel = jobs > 1 and len(plans) > 1 and not config.clamp
    runs: list[BagRun] = []
    if parallel:
        with ProcessPoolExecutor(
            max_workers=min(jobs, len(plans)),
            mp_context=_spawn(),
            initializer=signal.signal,  # Ctrl-C stops the parent; workers just end with it
            initargs=(signal.SIGINT, signal.SIG_IGN),
        ) as pool:
            futures = [pool.submit(_map_bag_alone, plan, values, track) for plan in plans]
            for future in futures:
                runs.append(future.result())
                if progress is not None:
                    progress(sum(run.stats.scans_received for run in runs))
        combined = runs[0].mapper
        for run in runs[1:]:
            add_maps(combined, run.mapper)
        combine = f"sum of {len(plans)} per-bag maps, mapped by {min(jobs, len(plans))} parallel processes"
        if timeline is not None:
            notes.append("--jobs: maps.mcap holds the final maps only")
            timeline.start_bag(max(run.last_ns or 0 for run in runs))
            timeline.finish(MapSource(0, combined, runs[-1].stats, base_stamp_ns=_newest(runs)))
    else:
        shared = TrackedMapper(config, track) if config.clamp else None
        combined = None
        for index, plan in enumerate(plans):
            mapper = shared or TrackedMapper(config, track)
            pipeline = pipeline_from_params(mapper, values)
            source = MapSource(index, mapper, pipeline.stats, None if shared else combined, _newest(runs))
            done = sum(run.stats.scans_received for run in runs)
            on_scan = (
                None if progress is None else (lambda stats, done=done: progress(done + stats.scans_received))
            )
            runs.append(map_bag(plan, pipeline, timeline, source, on_scan))
            if timeline is not None and index == len(plans) - 1:
                timeline.finish(source)
            if combined is None:
                combined = mapper
            elif shared is None:
                add_maps(combined, mapper)
        if len(plans) == 1:
            combine = "one bag"
        elif shared is not None:
            combine = "bags mapped in order into one mapper (clamping is on)"
        else:
            combine = f"sum of {len(plans)} per-bag maps"
    timeline_messages = timeline.count if timeline is not None else 0
    assert combined is not None
    mappers = {id(run.mapper): run.mapper for run in runs}.values()
    views = [view for mapper in mappers for view in mapper.views]
    truth = next((run.truth for run in runs if run.truth is not None), None)
    seconds = time.perf_counter() - started
    return MappingResult(combined, runs, truth, views, combine, seconds, timeline_messages, notes)


def _newest(runs: list[BagRun]) -> int | None:
    stamps = [run.stats.newest_integrated_stamp_ns for run in runs]
    stamps = [stamp for stamp in stamps if stamp is not None]
    return max(stamps) if stamps else None


def _spawn() -> Any:
    """Worker processes start fresh (no forked state of the caller, e.g. DDS threads)."""
    return multiprocessing.get_context("spawn")
