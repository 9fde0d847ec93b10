"""The edge filter mode (filter_edge): known answers on small maps, the online map equals the
batch rule of the final layers (numpy path, also when the compiled engine is asked for), and
the held-out verdict of heldout_maps."""

from __future__ import annotations

import numpy as np
import pytest

from mrf_occupancy_ros.core import compiled
from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.conversions import log_odds, occupancy_values
from mrf_occupancy_ros.core.filter_modes import gate_thresholds, published_log_odds
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.kernel import mrf_kernel
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine
from support.scans import hokuyo_like
from tools.heldout_maps import wins

GATE = gate_thresholds(0.65, log_odds(0.9))
T_OCC, FLOOR = GATE.occupied_above, GATE.kept_floor
L_HIT, L_MISS = np.float32(log_odds(0.9)), np.float32(log_odds(0.1))


def edge(raw: np.ndarray, observed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(edge map, paper filter F) of a raw map (observed everywhere by default)."""
    raw = raw.astype(np.float32)
    observed = np.ones(raw.shape, dtype=bool) if observed is None else observed
    filtered = filter_map(raw, mrf_kernel())
    return published_log_odds("edge", raw, filtered, observed, GATE, kernel=mrf_kernel()), filtered


def test_only_structures_are_occupied_and_free_space_is_smoothed_with_free_space():
    raw = np.full((9, 12), 2 * L_MISS, dtype=np.float32)  # free space seen twice
    raw[1:8, 6] = 3 * L_HIT  # a wall one cell thick, hit three times
    raw[4, 2] = L_HIT  # a lone single hit: noise
    shown, filtered = edge(raw)
    assert (shown[1:8, 6] == np.maximum(filtered[1:8, 6], FLOOR)).all()  # the wall: as gated
    # Beside the wall: the paper's estimate, pulled toward the wall but never occupied.
    assert shown[4, 5] == filtered[4, 5] and 2 * L_MISS + 1.0 < filtered[4, 5] < T_OCC
    # Away from it, free space averaged with free space only (the lone hit left out).
    assert shown[4, 4] == pytest.approx(2 * L_MISS) and shown[4, 3] == pytest.approx(2 * L_MISS)
    assert shown[4, 2] == pytest.approx(0.2 * L_HIT + 0.8 * 2 * L_MISS)  # the noise hit: its data term
    values = occupancy_values(shown, np.ones(raw.shape, dtype=bool))
    assert (values[1:8, 6] == 100).all() and np.count_nonzero(values == 100) == 7 and values[4, 2] == 0


def test_a_cell_no_beam_reached_is_structure_behind_a_wall_or_inside_one():
    raw = np.full((8, 7), 2 * L_MISS, dtype=np.float32)
    observed = np.ones(raw.shape, dtype=bool)
    raw[:2], observed[:2] = 0.0, False  # behind the wall: never seen
    raw[2] = 3 * L_HIT  # a wall along row 2, seen from below
    raw[5, 2] = raw[5, 4] = 3 * L_HIT  # two posts with a cell between that no beam reached
    raw[5, 3], observed[5, 3] = 0.0, False
    shown, filtered = edge(raw, observed)
    assert filtered[1, 3] > T_OCC and shown[1, 3] == filtered[1, 3]  # the back of the wall
    assert filtered[0, 3] == 0.0 and shown[0, 3] == 0.0  # beyond it: unknown (p = 0.5)
    assert filtered[5, 3] < T_OCC and shown[5, 3] == FLOOR  # between them: part of the structure
    # An unobserved cell beside free space only has no data term: the free cells' average.
    raw[:2] = 2 * L_MISS
    raw[2] = 0.0
    observed[2] = False
    alone, _ = edge(raw, observed)
    assert alone[2, 6] == pytest.approx(2 * L_MISS)


CONFIGS = {
    "trinary": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge")),
    "scale": MapperConfig(
        resolution=0.1, filter=FilterConfig(filter_mode="edge"), output=OutputConfig(output_mode="scale")
    ),
    "5x5": MapperConfig(resolution=0.1, filter=FilterConfig(size=5, filter_mode="edge")),
    "point_kernel": MapperConfig(
        resolution=0.1, filter=FilterConfig("exact", sigma2=1e-4, exact_eps=0.5, filter_mode="edge")
    ),
    "clamped": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge"), clamp=True),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_the_online_map_is_the_edge_map_of_the_online_layers(name: str):
    """Per scan only cells near the scan are refreshed, by the compiled engine (edge_values)
    and by the numpy one alike, bit for bit; the result is G of the whole map."""
    config = CONFIGS[name]
    mapper, reference, gated = OnlineMapper(config), OnlineMapper(config), OnlineMapper(config)
    assert mapper._kernels() is (compiled if compiled.AVAILABLE else None)
    reference.set_engine(Engine.NUMPY)
    for scan, pose in hokuyo_like(3, 30, False):
        mapper.insert_scan(scan, pose)
        reference.insert_scan(scan, pose)
    assert mapper.compiled_scans == (30 if compiled.AVAILABLE else 0) and reference.compiled_scans == 0
    for layer, array in mapper.grid.layers.items():
        assert array.tobytes() == reference.grid[layer].tobytes(), layer
    out = config.output
    shown = published_log_odds(
        "edge", mapper.raw, mapper.filtered, mapper.observed, mapper.rule.gate, kernel=mapper.kernel
    )
    expected = occupancy_values(
        shown, mapper.filtered_known, out.output_mode, out.occupied_thresh, out.free_thresh
    )
    assert np.array_equal(mapper.filtered_values, expected)
    assert np.array_equal(mapper.published_log_odds(), shown)
    gated.set_filter(FilterConfig(config.filter.kernel_mode, config.filter.size, config.filter.sigma2,
                                  config.filter.exact_eps, "gated"))  # fmt: skip
    for scan, pose in hokuyo_like(3, 30, False):
        gated.insert_scan(scan, pose)
    assert np.array_equal(gated.raw, mapper.raw) and np.array_equal(gated.filtered, mapper.filtered)
    assert np.count_nonzero(gated.filtered_values != mapper.filtered_values) > 0


def test_a_live_switch_to_the_edge_mode_gives_the_map_mapped_in_it():
    linear, edged = OnlineMapper(MapperConfig(resolution=0.1)), OnlineMapper(CONFIGS["trinary"])
    for scan, pose in hokuyo_like(4, 20, False):
        linear.insert_scan(scan, pose)
        edged.insert_scan(scan, pose)
    linear.set_filter(FilterConfig(filter_mode="edge"))
    assert linear.filtered_values.tobytes() == edged.filtered_values.tobytes()


def score(hit: float, blocked: float, log_loss: float) -> dict[str, float]:
    return {"hit_rate": hit, "blocked_rate": blocked, "log_loss": log_loss}


def test_a_map_beats_the_raw_one_only_when_no_worse_on_both_rates_and_lower_log_loss():
    raw = score(0.8, 0.01, 0.1)
    assert wins(score(0.81, 0.01, 0.09), raw) and wins(score(0.8, 0.009, 0.09), raw)
    assert not wins(score(0.8, 0.01, 0.09), raw)  # nothing strictly better
    assert not wins(score(0.9, 0.011, 0.05), raw)  # blocks more
    assert not wins(score(0.81, 0.009, 0.1), raw)  # no lower log-loss


def test_a_state_restored_into_the_edge_mode_gets_its_margin_and_its_map():
    linear = OnlineMapper(MapperConfig(resolution=0.1))
    for scan, pose in hokuyo_like(2, 20, False):
        linear.insert_scan(scan, pose)
    rows = np.flatnonzero(linear.observed.any(axis=1))
    cols = np.flatnonzero(linear.observed.any(axis=0))
    box = linear.grid.box
    tight = type(box)(box.x0 + int(cols[0]), box.y0 + int(rows[0]), box.x0 + int(cols[-1]) + 1,
                      box.y0 + int(rows[-1]) + 1)  # fmt: skip
    rows, cols = linear.grid.slices(tight)  # observed cells touch this box's border
    names = ("raw", "filtered", "observed", "filtered_known")
    edged = OnlineMapper(CONFIGS["trinary"])
    edged.restore(tight, {name: getattr(linear, name)[rows, cols].copy() for name in names})
    assert edged.grid.box.x0 <= tight.x0 - 2 and edged.grid.box.x1 >= tight.x1 + 2
    shown = published_log_odds(
        "edge", edged.raw, edged.filtered, edged.observed, edged.rule.gate, kernel=edged.kernel
    )
    assert np.array_equal(edged.filtered_values, occupancy_values(shown, edged.filtered_known))
