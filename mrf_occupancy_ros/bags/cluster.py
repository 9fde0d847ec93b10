"""Mapping bags on Dask distributed: ``mrf_replay --jobs N`` (an embedded LocalCluster of N
worker processes on this machine) and ``mrf_replay --scheduler ADDRESS`` (a running cluster).

Each task maps one bag into a mapper of its own, exactly as the serial path does
(bag_mapping.map_bag), and sends back that mapper's layers (raw and filtered over its
grid's box, their bits telling the known cells: core/known.py), the scan views and
held-out scans, and the run's stats and path. The client rebuilds every bag's mapper from
its layers (OnlineMapper.restore) and bag_mapping sums them in bag order with
OnlineMapper.add, so the merged map equals the serial one bit for bit.

The embedded cluster's scheduler, nannies and workers listen on 127.0.0.1 only (ports
chosen by the system), its dashboard is off, and its workers are fresh spawned processes
(no DDS state or threads of the caller) with one thread each. On a running cluster, every
worker needs this package installed and must open the bags at the paths the client
names (a shared filesystem): see docs/performance.md.

Only bag_mapping's parallel branch (and the benchmark, bench_cluster) imports this module,
and nothing else of the package imports dask, so ``--jobs 1`` (in-process) never loads it.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager, suppress
from dataclasses import dataclass

import dask
import numpy as np
from distributed import Client, LocalCluster, SpecCluster, rpc

from ..core.config import MapperConfig
from ..core.grid import CellBox
from ..errors import BagError, ClusterError, ReplayError
from ..evaluation.heldout import HeldOutScan
from ..evaluation.metrics import ScanView
from ..evaluation.truth import World
from ..files.params import Value
from ..ingest.pipeline import PipelineStats
from .mapping import BagRun, TrackedMapper, _map_bag_alone
from .plan import BagPlan

LAYERS = ("raw", "filtered")
"""The mapper layers a task sends back (the known cells and the OccupancyGrid values are
recomputed from them)."""
CONNECT_TIMEOUT = 5.0
"""Seconds to reach a running scheduler (--scheduler) before giving up."""
WORKER_TIMEOUT = 30.0
"""Seconds to wait for a running scheduler to have at least one worker."""
LOCALHOST = "127.0.0.1"
IGNORE_SIGINT = "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
"""A worker preload (script text): Ctrl-C at a terminal reaches the whole process group;
the client stops the embedded cluster's workers itself, without their tracebacks."""
WORKERS_NEED = "the cluster's workers need mrf_occupancy_ros installed and must open the bags at these paths"


@dataclass
class BagLayers:
    """What a worker sends back for one bag: its mapper's layers over ``box`` (global cell
    indices) and everything of its BagRun but the plan, which the client has."""

    box: CellBox
    layers: dict[str, np.ndarray]
    views: list[ScanView]
    held_out: list[HeldOutScan]
    stats: PipelineStats
    truth: World | None
    truth_frame: str | None
    seconds: float
    first_ns: int | None
    last_ns: int | None
    path: np.ndarray


def map_bag_layers(plan: BagPlan, values: dict[str, Value], track: bool, holdout_every: int) -> BagLayers:
    """The task: map one bag into a fresh mapper and return its layers."""
    run = _map_bag_alone(plan, values, track, holdout_every)
    mapper = run.mapper
    layers = {name: mapper.grid[name] for name in LAYERS}
    return BagLayers(
        mapper.grid.box, layers, mapper.views, mapper.held_out, run.stats, run.truth, run.truth_frame,
        run.seconds, run.first_ns, run.last_ns, run.path,
    )  # fmt: skip


def bag_run(plan: BagPlan, config: MapperConfig, track: bool, holdout_every: int, bag: BagLayers) -> BagRun:
    """The BagRun of ``plan`` with a mapper rebuilt from a worker's layers."""
    mapper = TrackedMapper(config, track, holdout_every)
    if bag.box.cells:
        mapper.restore(bag.box, bag.layers)
    mapper.views, mapper.held_out = bag.views, bag.held_out
    return BagRun(
        plan, bag.stats, mapper, bag.truth, bag.truth_frame, bag.seconds, bag.first_ns, bag.last_ns,
        path=bag.path,
    )  # fmt: skip


@contextmanager
def local_cluster(workers: int) -> Iterator[LocalCluster]:
    """A LocalCluster of ``workers`` spawned worker processes, one thread each, listening on
    127.0.0.1 only, without dashboards, ignoring Ctrl-C; raises ClusterError if it cannot
    start."""
    settings = {"distributed.worker.multiprocessing-method": "spawn"}
    before = set(SpecCluster._instances)
    try:
        with dask.config.set(settings):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host=LOCALHOST,
                scheduler_port=0,
                dashboard_address=None,  # no dashboard; the scheduler's HTTP routes (health,
                scheduler_kwargs={"dashboard_address": f"{LOCALHOST}:0"},  # metrics) on a free port
                worker_dashboard_address=None,
                silence_logs=logging.CRITICAL,
                preload=[IGNORE_SIGINT],
            )
    except BaseException as error:  # whatever stopped it (Ctrl-C too), in one line
        for started in set(SpecCluster._instances) - before:
            _abandon(started)
        if not isinstance(error, Exception):
            raise
        message = f"cannot start a local Dask cluster of {workers} workers: {_line(error)}"
        raise ClusterError(message) from None
    try:
        yield cluster
    except BaseException:
        _abandon(cluster)
        raise
    cluster.close()


def _abandon(cluster: SpecCluster) -> None:
    """Close a cluster whose start or use was cut short (an error, Ctrl-C) as far as it goes,
    quietly: distributed's exit handler would retry it with a traceback; the workers are
    daemonic child processes, which end with this one anyway."""
    cluster.shutdown_on_close = False
    with suppress(Exception):
        cluster.close(timeout=CONNECT_TIMEOUT)


@contextmanager
def _quiet_logs() -> Iterator[None]:
    """distributed's own log lines off in this process (its errors come back as exceptions,
    which mrf_replay words in one line)."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


async def _identity(address: str) -> dict:
    """What the server at ``address`` says it is (connecting gives up after CONNECT_TIMEOUT;
    a server that connects but does not answer, after twice that)."""
    async with rpc(address, timeout=CONNECT_TIMEOUT) as server:
        call = asyncio.ensure_future(server.identity())
        done, _ = await asyncio.wait({call}, timeout=2 * CONNECT_TIMEOUT)
        if not done:
            call.cancel()
            raise TimeoutError(f"no answer in {2 * CONNECT_TIMEOUT:g} s")
        return call.result()


def connect(scheduler: str) -> Client:
    """A client of the running scheduler at ``scheduler`` that has at least one worker;
    raises ClusterError.

    The scheduler is asked who it is first, without a Client: a Client that fails to
    connect lingers until exit, and then prints a traceback while closing."""
    reach = f"cannot reach the Dask scheduler at {scheduler}"
    try:
        identity = asyncio.run(_identity(scheduler))
    except Exception as error:  # OSError, TimeoutError, a bad address, not Dask's protocol...
        raise ClusterError(f"{reach}: {_line(error)}") from None
    if not isinstance(identity, dict) or identity.get("type") != "Scheduler":
        kind = identity.get("type") if isinstance(identity, dict) else None
        raise ClusterError(f"{reach}: it is not a Dask scheduler ({kind or 'unknown'})")
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as error:  # it went away meanwhile
        raise ClusterError(f"{reach}: {_line(error)}") from None
    try:
        client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
    except Exception:  # a timeout, or the scheduler went away
        client.close()
        raise ClusterError(
            f"the Dask scheduler at {scheduler} has no worker (waited {WORKER_TIMEOUT:g} s): "
            f"start some with `dask worker {scheduler}`"
        ) from None
    return client


def map_on_cluster(
    plans: list[BagPlan],
    values: dict[str, Value],
    config: MapperConfig,
    track: bool,
    holdout_every: int,
    workers: int,
    scheduler: str | None,
    progress: Callable[[int], None] | None,
) -> tuple[list[BagRun], str]:
    """Map every bag on its own mapper as a Dask task: on a local cluster of ``workers``
    processes, or on the running cluster at ``scheduler``. Returns the runs in bag order
    (mappers rebuilt from the workers' layers) and where they were mapped, in words;
    ``progress`` is called with the scans read so far as each bag, in order, comes back."""
    with ExitStack() as stack:
        stack.enter_context(_quiet_logs())
        if scheduler is None:
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(Client(cluster, set_as_default=False))
            where = f"{workers} Dask worker processes (local cluster)"
        else:
            client = stack.enter_context(connect(scheduler))
            count = len(client.scheduler_info(n_workers=-1)["workers"])
            where = f"the Dask cluster at {scheduler} ({count} worker{'' if count == 1 else 's'})"
        futures = [
            client.submit(map_bag_layers, plan, values, track, holdout_every, pure=False) for plan in plans
        ]
        runs: list[BagRun] = []
        for plan, future in zip(plans, futures, strict=True):
            try:
                bag = future.result()
            except Exception as error:  # a worker's error, or a lost worker
                raise ClusterError(_worker_failure(plan, error, scheduler)) from None
            runs.append(bag_run(plan, config, track, holdout_every, bag))
            if progress is not None:
                progress(sum(run.stats.scans_received for run in runs))
    return runs, where


def _worker_failure(plan: BagPlan, error: Exception, scheduler: str | None) -> str:
    message = f"{plan.path}: a Dask worker failed: {_line(error)}"
    if scheduler is not None and isinstance(error, (BagError, OSError, ImportError)):
        message += f" ({WORKERS_NEED})"
    return message


def _line(error: BaseException) -> str:
    """The error in one line, with its type unless it is ours or says enough by itself."""
    text = " ".join(str(error).split())
    if text and type(error) in (BagError, ReplayError, OSError, TimeoutError, ValueError):
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
