"""Scans placed now and integrated later, many per compiled call, beside the caller.

Offline the poses are known before the map is read, so nothing forces one Python round
trip through the kernels per scan. OnlineMapper.queue_scan places a scan (its beam ends
and box, and any growth of the grid) at once and leaves it here; every BATCH_SCANS scans
(fewer for long beams: BATCH_VISITS), and when the map is read, the queued scans go to two
worker threads of the engine (engine.stage): "walk" finds every scan's cells
(compiled.walk_scans) while "apply" adds the batch before it to the layers
(compiled.apply_scans), both with the GIL released, while the caller goes on decoding the
next messages. Each stage runs its batches in the order they were submitted and a batch is
applied only after the one before it, so the maps are bit for bit those of inserting the
scans one at a time. At most IN_FLIGHT batches are submitted and not yet applied. Where F
reads nothing of L (``split``) and the walks are short against the applying (SPLIT_BELOW:
long beams over a big map), the walker also adds a batch's D to L, beside the applier
filtering the batch before it, so that both threads are about equally busy.

Only rules apply_scans implements wholly are queued (``batchable``): trinary values, a
filter mode of the compiled kernels whose values are written within the kernel radius or
are the edge mode's, a direct kernel. The grid must not be reallocated while a batch runs:
the mapper queues a growth of the grid instead (``grow``): the applier runs it after the
batches before it, and the batches after it read the layers when they run.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import Future
from types import ModuleType

import numpy as np

from . import engine
from .cell_update import UpdateRule, flat_layers
from .grid import CellBox, GrowingGrid
from .modes import FilterMode, OutputMode
from .sensor_model import BeamEnds, SensorModel

BATCH_SCANS = 32
"""Scans per compiled call at most: enough to pay the call's cost once per many scans, few
enough that the stages start soon after the caller queues them."""
BATCH_VISITS = 1 << 22
"""Ray cell visits per batch at most (9 bytes each while walked: long beams of a big map
make smaller batches)."""
SPLIT_BELOW = 0.6
"""A batch's L is added by the walker, beside the applier filtering the batch before it
(``split`` rules), while the last batch walked in less than this share of its applying
time: adding L is a third to two fifths of applying, so both threads are then about as
busy; with longer walks the walker would hold the applier up."""
NO_SCANS = np.zeros((0, 2), dtype=np.int64)
"""What a growth of the grid integrated: (observed cells, forgotten cells) of no scan."""
Walked = tuple[np.ndarray, np.ndarray, np.ndarray]
"""compiled.walk_scans' cells of a batch: (index, occupied, starts)."""
IN_FLIGHT = 3
"""Batches submitted and not yet applied at most; the caller waits for the oldest beyond."""


def split(rule: UpdateRule) -> bool:
    """Whether a batch's L and F may be updated on two threads at once: F += v_n (*) D reads
    nothing of L (no clamping, no change detection) and the values of F read F only."""
    return (
        rule.filter_enabled
        and rule.filter_mode == FilterMode.LINEAR
        and rule.clamp is None
        and not rule.change_scans
    )


def batchable(rule: UpdateRule, sparse: bool) -> bool:
    """Whether compiled.apply_scans implements ``rule`` wholly (else: insert_scan)."""
    if not sparse or rule.output_mode != OutputMode.TRINARY or not rule.compiled:
        return False
    return not rule.filter_enabled or rule.value_radius == rule.radius or rule.filter_mode == FilterMode.EDGE


class ScanQueue:
    """Placed scans waiting for integration, and the batches (and growths) running on the
    engine's worker threads."""

    def __init__(self) -> None:
        self._beams: list[BeamEnds] = []
        self._visits = 0
        self._running: deque[Future[np.ndarray]] = deque()
        self._applied = (0, 0)  # (scans, forgotten cells) of batches collected since wait()
        self._failure: BaseException | None = None
        self._stage_seconds = (0.0, 0.0)  # CPU seconds of the last batch applied: walking, applying
        self._last_writer: Future[np.ndarray] | None = None  # the applier's last change of L or the grid
        self._window: CellBox | None = None  # the grid's window once the growth queued is done

    def __len__(self) -> int:
        """Scans placed and not yet submitted."""
        return len(self._beams)

    @property
    def idle(self) -> bool:
        """Nothing queued or running."""
        return not self._beams and not self._running

    def add(self, beams: BeamEnds) -> bool:
        """Queue one placed scan; True when a batch is full (``submit`` it)."""
        self._beams.append(beams)
        self._visits += int(np.abs(beams.ends - beams.origin).sum()) + 2 * beams.count
        return len(self._beams) >= BATCH_SCANS or self._visits >= BATCH_VISITS

    @property
    def window(self) -> CellBox | None:
        """The window the grid has once every growth queued is done (None: none queued)."""
        return self._window

    def grow(self, grid: GrowingGrid, target: CellBox) -> None:
        """Grow ``grid`` to ``target`` (growth_for's) once the batches submitted are applied,
        on the applier, in turn with them: the caller goes on placing scans meanwhile, and
        the batches submitted after it find the layers grown."""
        applier = engine.stage("apply") if engine.stage("walk") is not None else None
        if applier is None:  # one core: every batch submitted has been applied already
            grid.grow_to(target)
            return
        self._window = target
        self._running.append(applier.submit(lambda: (grid.grow_to(target), NO_SCANS)[1]))
        self._last_writer = self._running[-1]

    def submit(self, grid: GrowingGrid, rule: UpdateRule, model: SensorModel, kernels: ModuleType) -> None:
        """Start integrating the queued scans into ``grid``'s layers (on the stage threads,
        or here on a one-core machine), once at most IN_FLIGHT - 1 batches are in flight."""
        if not self._beams:
            return
        beams, self._beams, self._visits = self._beams, [], 0
        self._collect(IN_FLIGHT - 1)
        counts = np.array([b.count for b in beams], dtype=np.int64)
        offsets = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        origins = np.array([b.origin for b in beams], dtype=np.float64)
        ends = np.concatenate([b.ends for b in beams])
        hit = np.concatenate([b.hit for b in beams])
        boxes = np.array([(b.box.x0, b.box.y0, b.box.x1, b.box.y1) for b in beams], dtype=np.int64)
        switches, bounds = rule.switches_and_bounds()
        edge = rule.filter_enabled and rule.filter_mode == FilterMode.EDGE
        walk_arguments = (origins, ends, hit, offsets, boxes)
        placed_in = self._window or grid.box  # the window its scans were placed against

        def apply(walked: Walked, switched: tuple[bool | int, ...] = switches) -> np.ndarray:
            box = grid.box  # as the growths queued before this batch left it
            if box != placed_in:  # a growth before it failed: its cells would fall outside
                raise RuntimeError(f"batch not applied: grid {box}, its scans placed in {placed_in}")
            layers = flat_layers(grid.layers)
            return kernels.apply_scans(
                *walked, boxes, origins, (box.x0, box.y0, box.x1 - box.x0), layers, rule.kernel, switched,
                bounds, (np.float32(model.l_occ), np.float32(model.l_free)), rule.value_radius if edge else 0,
                tuple(rule.gate),
            )  # fmt: skip

        walker, applier = engine.stage("walk"), engine.stage("apply")
        if walker is None or applier is None:
            done: Future[np.ndarray] = Future()
            done.set_result(apply(kernels.walk_scans(*walk_arguments)))
            self._running.append(done)
            return
        walk_seconds, apply_seconds = self._stage_seconds
        splitting = split(rule) and walk_seconds < SPLIT_BELOW * apply_seconds
        before = self._last_writer if splitting else None  # it changes L before this batch may
        seconds = [0.0, 0.0]  # this batch's CPU seconds walking and applying, on the workers

        def walk() -> Walked:  # and, split, add D to L: the applier then filters D alone
            started = time.thread_time()
            cells = kernels.walk_scans(*walk_arguments)
            seconds[0] = time.thread_time() - started
            if splitting:
                if before is not None:
                    before.result()
                apply(cells, (False, *switches[1:]))  # filter_enabled off
                seconds[1] = time.thread_time() - started - seconds[0]
            return cells

        def walked_and_applied() -> np.ndarray:
            cells = walked.result()
            started = time.thread_time()
            done = apply(cells, (*switches[:-1], False) if splitting else switches)  # raw_enabled off
            self._stage_seconds = (seconds[0], seconds[1] + time.thread_time() - started)
            return done

        walked = walker.submit(walk)
        self._running.append(applier.submit(walked_and_applied))
        if not splitting:
            self._last_writer = self._running[-1]

    def wait(self) -> tuple[int, int]:
        """Wait for every submitted batch; (scans they integrated, cells that forgot their
        past) since the last wait. A batch's exception is raised here, once all have ended."""
        self._collect(0)
        self._last_writer, self._window = None, None  # all done (and a queue that copies)
        (scans, forgotten), self._applied = self._applied, (0, 0)
        failure, self._failure = self._failure, None
        if failure is not None:
            raise failure
        return scans, forgotten

    def _collect(self, keep: int) -> None:
        """Wait for the oldest batches until at most ``keep`` are in flight."""
        while len(self._running) > keep:
            future = self._running.popleft()
            try:
                done = future.result()
            except BaseException as error:  # keep waiting: no batch may outlive the grid
                self._failure = self._failure or error
                continue
            scans, forgotten = self._applied
            self._applied = (scans + done.shape[0], forgotten + int(done[:, 1].sum()))
