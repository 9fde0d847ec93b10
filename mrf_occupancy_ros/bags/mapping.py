"""Mapping recorded bags offline through the node's own path (pipeline.ScanPipeline).

Each bag is read in log-time order as bag_plan chose: its scans, and its pose topic or
its transforms, go through ScanPipeline with the bag's clock (log time plus the scans'
clock offset) as the clock, exactly as the node handles live messages with its own.
Transforms valid at any time are fed first; transforms and poses recorded on another
clock get their stamps shifted as planned. Every bag gets its own synchroniser, so poses
of one recording never pair with scans of another. With an additive configuration (no
clamping, no change detection: MapperConfig.additive), every bag is mapped
into a mapper of its own and the maps are summed (L = sum L_k and F = sum F_k, since both
the log-odds update and the filter are additive), in bag order, so mapping bags in
parallel on Dask workers (cluster.py: ``jobs`` > 1 on a local cluster, or a running
``scheduler``) gives bit-for-bit the same result as mapping them one after another.
Otherwise the sum is not the map of all the scans, and the bags are mapped in order into
one mapper.
maps.mcap is written by timeline.MapTimeline: the maps on its publish clock while mapping,
and the final pair, MappingResult.final, when the caller says (after its other outputs, once
the log-odds are no longer held: serialising a big map takes three copies of its values).
With a live view (foxglove_view) the scans, laser poses and maps are also served as they are
mapped, and nothing else changes.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import engine
from ..core.config import MapperConfig
from ..core.mapper import OnlineMapper
from ..core.modes import Engine
from ..core.scan import LaserScan, Pose2D, validate_pose, validate_scan
from ..evaluation.heldout import HeldOutScan
from ..evaluation.metrics import ScanView
from ..evaluation.truth import World, truth_from_grid
from ..files.params import Value, laser_offset, mapper_config, pipeline_from_params, topic_poses
from ..ingest.frame_tree import FrameTree
from ..ingest.messages import frame_id
from ..ingest.pipeline import PipelineStats, ScanPipeline
from ..ingest.pose_sync import PoseSource, TfPoses
from .plan import BagPlan
from .reader import BagReader
from .timeline import MapPair, MapTimeline
from .typestore import NS, grid_values

if TYPE_CHECKING:
    from .foxglove_view import ReplayView


class TrackedMapper(OnlineMapper):
    """An OnlineMapper fed by queue_scan (poses are known offline: scans are integrated
    many per compiled call) that also remembers where each scan it took was taken (``path``:
    the laser's x, y in m, in the map's frame) and, with ``track``, which beams it had
    (``views``), so the observable cells can be worked out for metrics; with
    ``holdout_every`` k > 0 it keeps every k-th scan it is given out of the map, in
    ``held_out`` (heldout.py), and integrates the others."""

    def __init__(self, config: MapperConfig, track: bool, holdout_every: int = 0):
        super().__init__(config)
        self.track = track
        self.path: list[tuple[float, float]] = []
        self.views: list[ScanView] = []
        self.holdout_every = holdout_every
        self.held_out: list[HeldOutScan] = []
        self._given = 0

    def queue_scan(self, scan: LaserScan, laser_pose: Pose2D) -> None:
        self._given += 1
        if self.holdout_every and self._given % self.holdout_every == 0:
            validate_scan(scan)
            validate_pose(laser_pose)
            self.held_out.append(HeldOutScan(scan, laser_pose))
            return
        super().queue_scan(scan, laser_pose)
        self.path.append((laser_pose.x, laser_pose.y))
        if self.track:
            angles = scan.angle_min + scan.angle_increment * np.arange(scan.ranges.size)
            reach = min(scan.range_max, self.config.sensor.max_range)
            self.views.append(ScanView(laser_pose, angles[~np.isnan(scan.ranges)], reach))


def pose_source(plan: BagPlan, values: dict[str, Value]) -> PoseSource:
    """What places the plan's scans: its pose topic, or the bag's transforms."""
    span, tolerance = float(values["pose_buffer_span"]), float(values["pose_tolerance"])
    if plan.pose_topic is not None:
        tree = FrameTree(span) if plan.base_frame else None
        return topic_poses(values, tree=tree, base_frame=plan.base_frame or "base_link")
    return TfPoses(FrameTree(span), plan.fixed_frame, tolerance, plan.base_frame, laser_offset(values))


def bag_pipeline(plan: BagPlan, mapper: OnlineMapper, values: dict[str, Value]) -> ScanPipeline:
    """The pipeline that maps ``plan``'s bag into ``mapper``, in the plan's fixed frame, by
    its queue_scan."""
    pipeline = pipeline_from_params(mapper, values, pose_source(plan, values), plan.fixed_frame)
    pipeline.insert = mapper.queue_scan
    return pipeline


def _retime(header: Any, shift_ns: int) -> None:
    """Move a message header's stamp by ``shift_ns`` (onto the scans' clock)."""
    stamp = header.stamp
    total = int(stamp.sec) * NS + int(stamp.nanosec) + shift_ns
    header.stamp = type(stamp)(sec=total // NS, nanosec=total % NS)


@dataclass
class BagRun:
    """The outcome of mapping one bag; ``seconds`` excludes writing the timeline, ``path``
    is where its integrated scans were taken ((n, 2): the laser's x, y in m, map frame)."""

    plan: BagPlan
    stats: PipelineStats
    mapper: TrackedMapper
    truth: World | None = None
    truth_frame: str | None = None
    seconds: float = 0.0
    first_ns: int | None = None
    last_ns: int | None = None
    diagnosis: str | None = None
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass
class BagMaps:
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
        combined.add(self.current)
        return combined


def map_bag(
    plan: BagPlan,
    pipeline: ScanPipeline,
    timeline: MapTimeline | None = None,
    source: BagMaps | None = None,
    progress: Callable[[PipelineStats], None] | None = None,
    view: ReplayView | None = None,
) -> BagRun:
    """Feed one bag's messages, in log-time order, through ``pipeline`` (whose mapper is a
    TrackedMapper) with the bag's clock; ``source`` is what ``timeline`` and ``view`` show."""
    mapper = pipeline.mapper
    assert isinstance(mapper, TrackedMapper)
    run = BagRun(plan, pipeline.stats, mapper)
    scans = set(plan.scan_topics)
    topics = [*plan.scan_topics, *(t for t in (plan.pose_topic, plan.truth_topic) if t)]
    pose_shift = plan.clock_shifts_ns.get(plan.pose_topic or "", 0)
    transforms, pending = plan.transforms, 0
    path_start = len(mapper.path)
    last_truth: Any = None

    def clock(log_ns: int) -> float:
        return (log_ns + plan.clock_offset_ns) * 1e-9

    def transforms_until(log_ns: int) -> None:
        """Feed the planned transforms logged at or before ``log_ns``."""
        nonlocal pending
        while pending < len(transforms) and transforms[pending][0] <= log_ns:
            logged, sample = transforms[pending]
            pipeline.add_transform_samples([sample], clock(logged), static=False)
            pending += 1

    started = time.perf_counter()
    written = _outside_mapping(timeline, view)
    with BagReader(plan.path) as reader:
        for message in reader.messages(topics):
            log_ns = message.log_time_ns
            now = clock(log_ns)
            if run.first_ns is None:
                run.first_ns = log_ns
                if timeline is not None:
                    timeline.start_bag(log_ns)
                if view is not None:
                    view.start_bag(log_ns)
                if plan.timeless:
                    pipeline.add_transform_samples(list(plan.timeless), now, static=True)
            run.last_ns = log_ns
            transforms_until(log_ns)
            if timeline is not None and source is not None:
                timeline.advance(log_ns, source)
            if view is not None and source is not None:
                view.advance(log_ns, source)
            if message.topic in scans:
                if view is not None:
                    view.scan(message.topic, message.message)
                pipeline.add_scan_msg(message.message, now)
                if progress is not None:
                    progress(pipeline.stats)
            elif message.topic == plan.pose_topic:
                if pose_shift:
                    _retime(message.message.header, pose_shift)
                pipeline.add_pose_msg(message.message, now)
            else:  # the truth topic: its last message is the world as the bag ends
                last_truth = message.message
    transforms_until(transforms[-1][0] if transforms else 0)
    pipeline.flush()
    mapper.flush()
    if last_truth is not None:
        info = last_truth.info
        origin = (info.origin.position.x, info.origin.position.y)
        run.truth = truth_from_grid(grid_values(last_truth), info.resolution, origin)
        run.truth_frame = frame_id(last_truth)
    run.path = np.array(mapper.path[path_start:], dtype=np.float64).reshape(-1, 2)
    written = _outside_mapping(timeline, view) - written
    run.seconds = time.perf_counter() - started - written
    return run


def _map_bag_alone(plan: BagPlan, values: dict[str, Value], track: bool, holdout_every: int) -> BagRun:
    """map_bag into a fresh mapper (the work of one Dask task, cluster.map_bag_layers)."""
    mapper = TrackedMapper(mapper_config(values), track, holdout_every)
    return map_bag(plan, bag_pipeline(plan, mapper, values))


@dataclass
class MappingResult:
    """The maps of all bags and how they were made; ``seconds`` is the mapping time,
    ``final`` the last pair for the timeline (MapTimeline.finish)."""

    mapper: OnlineMapper
    runs: list[BagRun]
    truth: World | None
    views: list[ScanView]
    combine: str
    seconds: float
    final: MapPair
    notes: list[str] = field(default_factory=list)
    kernel_wait_seconds: float = 0.0
    """Time spent before mapping waiting for the compiled kernels to load."""

    @property
    def paths(self) -> list[np.ndarray]:
        """Each bag's path ((n, 2) laser x, y in m, map frame), bags without scans left out."""
        return [run.path for run in self.runs if len(run.path)]

    @property
    def held_out(self) -> list[HeldOutScan]:
        """The scans kept out of the map (map_bags' ``holdout_every``), bag by bag."""
        mappers = {id(run.mapper): run.mapper for run in self.runs}.values()
        return [scan for mapper in mappers for scan in mapper.held_out]


def map_bags(
    plans: list[BagPlan],
    values: dict[str, Value],
    jobs: int = 1,
    timeline: MapTimeline | None = None,
    progress: Callable[[int], None] | None = None,
    holdout_every: int = 0,
    scheduler: str | None = None,
    view: ReplayView | None = None,
) -> MappingResult:
    """Map every bag into one map (see the module docstring for how bags combine), with
    ``timeline`` getting the maps on its publish clock (the final pair is the caller's:
    ``timeline.finish(result.final)``); ``progress`` is called with the number of scans
    read so far; ``holdout_every`` k > 0 keeps every k-th scan of each bag out of the map
    (MappingResult.held_out). ``jobs`` > 1 maps the bags on a local Dask cluster of that
    many worker processes, ``scheduler`` (an address such as tcp://10.0.0.5:8786) on a
    running Dask cluster; raises cluster.ClusterError when the cluster cannot be reached or
    a worker fails. ``view`` serves the mapping live (the final maps only when mapped in
    parallel)."""
    config = mapper_config(values)
    track = any(plan.truth_topic for plan in plans)
    waiting = time.perf_counter()
    if config.engine == Engine.NUMBA:
        engine.loaded_kernels()  # the rest of a background load: shorter than numpy's mapping
    started = time.perf_counter()
    notes: list[str] = []
    frames = sorted({plan.fixed_frame for plan in plans})
    if len(frames) > 1:
        notes.append(f"the bags are mapped in different fixed frames ({', '.join(frames)}), summed as one")
    wanted = scheduler is not None or (jobs > 1 and len(plans) > 1)
    order = "clamping is on" if config.clamp else "change detection is on (change_scans)"
    if not config.additive and wanted and len(plans) > 1:
        notes.append(f"{order}, so the maps of the bags do not add up: mapped in order in one process")
    parallel = wanted and (config.additive or len(plans) == 1)
    runs: list[BagRun] = []
    if parallel:
        from .cluster import map_on_cluster  # imports dask: only here, never for --jobs 1

        workers = min(jobs, len(plans))
        runs, where = map_on_cluster(
            plans, values, config, track, holdout_every, workers, scheduler, progress
        )  # fmt: skip
        combined = runs[0].mapper
        for run in runs[1:]:
            combined.add(run.mapper)
        combine = f"sum of {len(plans)} per-bag maps, mapped in parallel by {where}"
        last = BagMaps(0, combined, runs[-1].stats, base_stamp_ns=_newest(runs))
        if timeline is not None:
            if timeline.period_ns is not None:
                notes.append("mapped in parallel: maps.mcap holds the final maps only")
            timeline.start_bag(max(run.last_ns or 0 for run in runs))
        if view is not None:
            view.start_bag(max(run.last_ns or 0 for run in runs))
            view.finish(last)
    else:
        shared = None if config.additive else TrackedMapper(config, track, holdout_every)
        combined = None
        for index, plan in enumerate(plans):
            mapper = shared or TrackedMapper(config, track, holdout_every)
            pipeline = bag_pipeline(plan, mapper, values)
            pipeline.on_integrated = view.laser_pose if view is not None else None
            source = BagMaps(index, mapper, pipeline.stats, None if shared else combined, _newest(runs))
            done = sum(run.stats.scans_received for run in runs)
            on_scan = (
                None if progress is None else (lambda stats, done=done: progress(done + stats.scans_received))
            )
            runs.append(map_bag(plan, pipeline, timeline, source, on_scan, view))
            if view is not None and index == len(plans) - 1:
                view.finish(source)
            if combined is None:
                combined = mapper
            elif shared is None:
                combined.add(mapper)
        if len(plans) == 1:
            combine = "one bag"
        elif shared is not None:
            combine = f"bags mapped in order into one mapper ({order})"
        else:
            combine = f"sum of {len(plans)} per-bag maps"
        last = source  # its revision: what the timeline published last, if the map is unchanged
    assert combined is not None
    mappers = {id(run.mapper): run.mapper for run in runs}.values()
    views = [view for mapper in mappers for view in mapper.views]
    truth_run = next((run for run in runs if run.truth is not None), None)
    truth = None if truth_run is None else truth_run.truth
    if truth_run is not None and truth_run.truth_frame != truth_run.plan.fixed_frame:
        frames = f"the ground truth is in {truth_run.truth_frame}, the maps in {truth_run.plan.fixed_frame}"
        notes.append(f"no metrics: {frames}")
        truth = None
    seconds = time.perf_counter() - started - _outside_mapping(timeline, view)
    final = MapPair.of(combined, last.revision, last.stamp_ns)  # the sum: no copy of the maps
    return MappingResult(
        combined, runs, truth, views, combine, seconds, final, notes=notes,
        kernel_wait_seconds=started - waiting,
    )  # fmt: skip


def _outside_mapping(timeline: MapTimeline | None, view: ReplayView | None) -> float:
    """Seconds spent so far writing the timeline and serving (and pacing) the view."""
    return (timeline.seconds if timeline is not None else 0.0) + (view.seconds if view is not None else 0.0)


def _newest(runs: list[BagRun]) -> int | None:
    stamps = [run.stats.newest_integrated_stamp_ns for run in runs]
    stamps = [stamp for stamp in stamps if stamp is not None]
    return max(stamps) if stamps else None
