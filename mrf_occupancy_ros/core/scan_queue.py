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
scans one at a time. At most IN_FLIGHT batches are submitted and not yet applied.

Only rules apply_scans implements wholly are queued (``batchable``): trinary values, a
filter mode of the compiled kernels whose values are written within the kernel radius or
are the edge mode's, a direct kernel. The grid must not be reallocated while a batch runs:
the mapper waits for them (``wait``) before it grows the grid. While the kernels load in
the background the mapper places scans and holds them here (up to HOLD_SCANS), to submit
them in batches once the kernels are there: reading and placing a bag's first scans then
overlaps the load.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future
from types import ModuleType

import numpy as np

from . import engine
from .cell_update import FLAT_LAYERS, UpdateRule
from .grid import GrowingGrid
from .modes import FilterMode, OutputMode
from .sensor_model import BeamEnds, SensorModel

BATCH_SCANS = 32
"""Scans per compiled call at most: enough to pay the call's cost once per many scans, few
enough that the stages start soon after the caller queues them."""
BATCH_VISITS = 1 << 22
"""Ray cell visits per batch at most (9 bytes each while walked: long beams of a big map
make smaller batches)."""
IN_FLIGHT = 3
"""Batches submitted and not yet applied at most; the caller waits for the oldest beyond."""
HOLD_SCANS = 4096
"""Scans placed while the kernels load, at most, before the caller waits for them (a held
scan keeps only its beam ends: 17 bytes a beam)."""


def batchable(rule: UpdateRule, sparse: bool) -> bool:
    """Whether compiled.apply_scans implements ``rule`` wholly (else: insert_scan)."""
    if not sparse or rule.output_mode != OutputMode.TRINARY or not rule.compiled:
        return False
    return not rule.filter_enabled or rule.value_radius == rule.radius or rule.filter_mode == FilterMode.EDGE


class ScanQueue:
    """Placed scans waiting for integration, and the batches running on the helper."""

    def __init__(self) -> None:
        self._beams: list[BeamEnds] = []
        self._visits: list[int] = []  # ray cell visits of each queued scan
        self._queued_visits = 0
        self._running: deque[Future[np.ndarray]] = deque()
        self._applied = (0, 0)  # (scans, forgotten cells) of batches collected since wait()
        self._failure: BaseException | None = None

    def __len__(self) -> int:
        """Scans placed and not yet submitted."""
        return len(self._beams)

    @property
    def idle(self) -> bool:
        """Nothing queued or running."""
        return not self._beams and not self._running

    def add(self, beams: BeamEnds) -> bool:
        """Queue one placed scan; True when a batch is full (``submit`` it)."""
        visits = int(np.abs(beams.ends - beams.origin).sum()) + 2 * beams.count
        self._beams.append(beams)
        self._visits.append(visits)
        self._queued_visits += visits
        return len(self._beams) >= BATCH_SCANS or self._queued_visits >= BATCH_VISITS

    def take(self) -> list[BeamEnds]:
        """The queued scans not submitted, oldest first, for the caller to integrate itself."""
        beams, self._beams, self._visits, self._queued_visits = self._beams, [], [], 0
        return beams

    def submit(self, grid: GrowingGrid, rule: UpdateRule, model: SensorModel, kernels: ModuleType) -> int:
        """Start integrating the queued scans into ``grid``'s layers, in batches of at most
        BATCH_SCANS scans and BATCH_VISITS visits (on the stage threads, or here on a
        one-core machine), each once at most IN_FLIGHT - 1 batches are in flight; how many
        scans were submitted."""
        queued = len(self._beams)
        while self._beams:
            count, visits = 0, 0
            while count < min(len(self._beams), BATCH_SCANS) and visits < BATCH_VISITS:
                visits += self._visits[count]
                count += 1
            beams = self._beams[:count]
            del self._beams[:count], self._visits[:count]
            self._submit_batch(beams, grid, rule, model, kernels)
        self._queued_visits = 0
        return queued

    def _submit_batch(
        self,
        beams: list[BeamEnds],
        grid: GrowingGrid,
        rule: UpdateRule,
        model: SensorModel,
        kernels: ModuleType,
    ) -> None:
        self._collect(IN_FLIGHT - 1)
        counts = np.array([b.count for b in beams], dtype=np.int64)
        offsets = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        origins = np.array([b.origin for b in beams], dtype=np.float64)
        ends = np.concatenate([b.ends for b in beams])
        hit = np.concatenate([b.hit for b in beams])
        boxes = np.array([(b.box.x0, b.box.y0, b.box.x1, b.box.y1) for b in beams], dtype=np.int64)
        box = grid.box
        layers = tuple(grid.layers[name].reshape(-1) for name in FLAT_LAYERS)
        switches, bounds = rule.switches_and_bounds()
        edge = rule.filter_enabled and rule.filter_mode == FilterMode.EDGE
        walk_arguments = (origins, ends, hit, offsets, boxes)
        apply_arguments = (
            boxes, origins, (box.x0, box.y0, box.x1 - box.x0), layers, rule.kernel, switches, bounds,
            (np.float32(model.l_occ), np.float32(model.l_free)), rule.value_radius if edge else 0,
            tuple(rule.gate),
        )  # fmt: skip
        walker, applier = engine.stage("walk"), engine.stage("apply")
        if walker is None or applier is None:
            done: Future[np.ndarray] = Future()
            done.set_result(kernels.apply_scans(*kernels.walk_scans(*walk_arguments), *apply_arguments))
            self._running.append(done)
            return
        walked = walker.submit(kernels.walk_scans, *walk_arguments)
        self._running.append(applier.submit(lambda: kernels.apply_scans(*walked.result(), *apply_arguments)))

    def wait(self) -> tuple[int, int]:
        """Wait for every submitted batch; (scans they integrated, cells that forgot their
        past) since the last wait. A batch's exception is raised here, once all have ended."""
        self._collect(0)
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
