"""Queued scans (OnlineMapper.queue_scan, scan_queue) give bit for bit the maps of inserting
them one at a time, whatever the rule, the batch boundaries, the grid's growth and the
machine's cores; the compiled beam ends are numpy's."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_compiled import CONFIGS

from mrf_occupancy_ros.core import compiled, engine, scan_queue
from mrf_occupancy_ros.core.config import FilterConfig
from mrf_occupancy_ros.core.grid import GrowingGrid
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine
from mrf_occupancy_ros.core.scan import LaserScan, Pose2D
from mrf_occupancy_ros.core.sensor_model import SensorModel, beam_ends
from mrf_occupancy_ros.errors import Reason, ScanRejected
from support.examples import examples
from support.scans import hokuyo_like

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")

CHANGE = replace(CONFIGS["clear_clamp"], clamp=False, change_scans=3)


def assert_same_maps(queued: OnlineMapper, reference: OnlineMapper) -> None:
    assert queued.grid.box == reference.grid.box
    for layer, array in reference.grid.layers.items():
        assert queued.grid[layer].tobytes() == array.tobytes(), layer
    assert (queued.revision, queued.changed_cells) == (reference.revision, reference.changed_cells)


@pytest.mark.parametrize("name", [*CONFIGS, "change3"])
def test_queued_scans_make_the_maps_of_scans_inserted_one_by_one_on_numpy(name):
    config = CHANGE if name == "change3" else CONFIGS[name]
    queued, reference = OnlineMapper(config), OnlineMapper(replace(config, engine=Engine.NUMPY))
    for scan, pose in hokuyo_like(21, 75, config.sensor.clear_on_no_return):
        queued.queue_scan(scan, pose)
    for scan, pose in hokuyo_like(21, 75, config.sensor.clear_on_no_return):
        reference.insert_scan(scan, pose)
    batched = scan_queue.batchable(queued.rule, queued._sparse)
    assert batched == ("scale" not in name and name != "gated_point_kernel")  # else inserted at once
    assert_same_maps(queued, reference)
    assert queued.observed.sum() > 10_000
    if name == "change3":
        assert reference.changed_cells > 0


def test_the_edge_modes_values_refreshed_once_per_batch_are_those_refreshed_after_each_scan(monkeypatch):
    """apply_scans refreshes the edge mode's values over the union of a batch's cells, after
    it: the same bits as numpy's refresh after every scan, for batches that overlap, with a
    5 x 5 kernel (radius 3) and change detection forgetting cells."""
    monkeypatch.setattr(scan_queue, "BATCH_SCANS", 6)
    config = replace(CHANGE, filter=FilterConfig(size=5, filter_mode="edge"))
    queued, reference = OnlineMapper(config), OnlineMapper(replace(config, engine=Engine.NUMPY))
    assert scan_queue.batchable(queued.rule, queued._sparse) and queued.rule.value_radius == 3
    for scan, pose in hokuyo_like(31, 75, config.sensor.clear_on_no_return):
        queued.queue_scan(scan, pose)
        reference.insert_scan(scan, pose)
    assert_same_maps(queued, reference)
    assert reference.changed_cells > 0
    assert (queued.filtered_values == 100).sum() > 10 and (queued.filtered_values == 0).sum() > 10_000


@pytest.mark.parametrize("pattern", ["never", "always", "alternating"])
def test_batches_split_between_the_workers_or_not_make_the_same_maps(monkeypatch, pattern):
    """With a split rule the walker may add a batch's D to L beside the applier filtering the
    batch before: chosen batch by batch (SPLIT_BELOW), each way and switching back and forth,
    L and F get every scan's update in scan order."""
    monkeypatch.setattr(scan_queue, "BATCH_SCANS", 3)
    monkeypatch.setattr(scan_queue, "SPLIT_BELOW", 0.0 if pattern == "never" else 1e9)
    if pattern == "alternating":
        turns = iter(range(1000))
        monkeypatch.setattr(scan_queue, "split", lambda rule: next(turns) % 2 == 0)
        apply_scans = compiled.apply_scans

        def slow_unsplit(*arguments):  # the walker would add the next batch's L first
            if all(arguments[8][::6]):  # filter_enabled and raw_enabled
                time.sleep(0.02)
            return apply_scans(*arguments)

        monkeypatch.setattr(compiled, "apply_scans", slow_unsplit)
    config = CONFIGS["paper3"]
    queued, reference = OnlineMapper(config), OnlineMapper(replace(config, engine=Engine.NUMPY))
    assert scan_queue.split(queued.rule) or pattern == "alternating"
    for scan, pose in hokuyo_like(40, 120):
        queued.queue_scan(scan, pose)
        reference.insert_scan(scan, pose)
    assert_same_maps(queued, reference)


def test_a_map_read_between_scans_shows_every_scan_queued_before(monkeypatch):
    """Reading a layer integrates the queue; a rule changed between scans applies from the
    next scan on, as with insert_scan."""
    monkeypatch.setattr(scan_queue, "BATCH_SCANS", 7)
    config = CONFIGS["gated3"]
    queued, reference = OnlineMapper(config), OnlineMapper(config)
    scans = hokuyo_like(5, 40)
    for k, (scan, pose) in enumerate(scans):
        if k == 20:
            queued.set_change_scans(4)
            reference.set_change_scans(4)
        queued.queue_scan(scan, pose)
        reference.insert_scan(scan, pose)
        if k % 9 == 4:
            assert queued.filtered_values.tobytes() == reference.filtered_values.tobytes()
            assert queued.revision == reference.revision == k + 1
    assert_same_maps(queued, reference)


@pytest.mark.parametrize("split_below", [0.0, 1e9], ids=["unsplit", "split"])
def test_the_grid_grows_between_batches_as_it_grows_scan_by_scan(monkeypatch, split_below):
    """A scan beyond the grid queues a growth after the running batches and returns (the
    batches are slowed here so that they still run); a scan past max_cells is rejected at
    once, queueing nothing. With split batches the walker adds L only after the growth."""
    monkeypatch.setattr(scan_queue, "BATCH_SCANS", 5)
    monkeypatch.setattr(scan_queue, "SPLIT_BELOW", split_below)
    apply_scans = compiled.apply_scans

    def slow(*arguments):
        time.sleep(0.01)
        return apply_scans(*arguments)

    monkeypatch.setattr(compiled, "apply_scans", slow)
    config = replace(CONFIGS["paper3"], max_cells=400_000, grow_chunk=16)
    queued, reference = OnlineMapper(config), OnlineMapper(config)
    walk = [(scan, Pose2D(3.0 * k, 1.5 * k, pose.yaw)) for k, (scan, pose) in enumerate(hokuyo_like(8, 40))]
    outcomes, queued_growths = [], 0
    for scan, pose in walk:
        try:
            reference.insert_scan(scan, pose)
            expected = None
        except ScanRejected as error:
            expected = error.reason
        window = queued._queue.window
        try:
            queued.queue_scan(scan, pose)
            outcomes.append((expected, None))
        except ScanRejected as error:
            outcomes.append((expected, error.reason))
        queued_growths += queued._queue.window not in (None, window)
    assert all(expected == got for expected, got in outcomes)
    assert sum(got == Reason.MAP_TOO_LARGE for _, got in outcomes) > 5  # the walk leaves max_cells
    assert queued_growths >= 3
    assert_same_maps(queued, reference)


def test_a_failed_growth_stops_the_batches_after_it(monkeypatch):
    """Growths that fail on the applier (here: no memory for the new layers) leave the
    grid as it was: no batch placed in the window they were to make runs on layers its
    cells fall outside of, and the first growth's error is raised when the maps are read."""
    monkeypatch.setattr(scan_queue, "BATCH_SCANS", 5)
    events: list[str] = []
    grow_to, apply_scans = GrowingGrid.grow_to, compiled.apply_scans

    def failing_growth(grid, target):
        events.append("growth")
        if events.count("growth") >= 2:
            raise MemoryError("no room for the grown layers")
        grow_to(grid, target)

    def counted(*arguments):
        events.append("batch")
        return apply_scans(*arguments)

    monkeypatch.setattr(GrowingGrid, "grow_to", failing_growth)
    monkeypatch.setattr(compiled, "apply_scans", counted)
    queued = OnlineMapper(replace(CONFIGS["paper3"], grow_chunk=16))
    for k, (scan, pose) in enumerate(hokuyo_like(30, 40)):
        queued.queue_scan(scan, Pose2D(2.0 * k, 1.0 * k, pose.yaw))
    with pytest.raises(MemoryError, match="no room"):
        queued.flush()
    failed = [i for i, event in enumerate(events) if event == "growth"][1]
    assert "batch" not in events[failed:] and events.count("growth") > 3  # scans kept coming


def test_one_core_integrates_each_batch_in_the_callers_thread(monkeypatch):
    monkeypatch.setattr(engine, "stage", lambda name: None)
    config = CONFIGS["edge3"]
    queued, reference = OnlineMapper(config), OnlineMapper(config)
    for scan, pose in hokuyo_like(9, 70):
        queued.queue_scan(scan, pose)
        reference.insert_scan(scan, pose)
    assert_same_maps(queued, reference)


def test_a_queued_mapper_copies_and_pickles_with_its_scans_integrated():
    import copy
    import pickle

    config = CONFIGS["paper3"]
    queued, reference = OnlineMapper(config), OnlineMapper(config)
    for scan, pose in hokuyo_like(4, 10):
        queued.queue_scan(scan, pose)
        reference.insert_scan(scan, pose)
    for twin in (copy.deepcopy(queued), pickle.loads(pickle.dumps(queued))):
        assert_same_maps(twin, reference)


reading = st.one_of(
    st.floats(-1.0, 50.0, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 0.05, 30.0, 20.0]),
)


@settings(max_examples=examples(quick=150, full=600), deadline=None)
@given(
    st.lists(reading, min_size=1, max_size=60),
    st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-7, 7)),
    st.booleans(),
    st.sampled_from([math.inf, 8.0]),
    st.sampled_from([math.inf, 20.0]),
    st.sampled_from([0.05, 0.037, 1.0]),
)
def test_compiled_beam_ends_are_numpys(ranges, pose, clear, no_return_range, max_range, resolution):
    scan = LaserScan(np.array(ranges, dtype=np.float32), -2.0, 2.0, 0.0123, 0.05, 30.0)
    model = SensorModel(clear_on_no_return=clear, no_return_range=no_return_range, max_range=max_range)
    reference = beam_ends(scan, Pose2D(*pose), model, resolution)
    fast = beam_ends(scan, Pose2D(*pose), model, resolution, compiled)
    assert fast.box == reference.box
    for name in ("origin", "ends", "hit"):
        assert getattr(fast, name).tobytes() == getattr(reference, name).tobytes(), name
