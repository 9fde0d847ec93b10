"""The edge filter mode (filter_edge): known answers on small maps, the online map equals the
batch rule of the final layers (numpy path, also when the compiled engine is asked for), and
the held-out verdict of heldout_maps."""

from __future__ import annotations

import numpy as np
import pytest
from test_compiled import hokuyo_like

from mrf_occupancy_ros import cell_update, compiled
from mrf_occupancy_ros.conversions import log_odds, occupancy_values
from mrf_occupancy_ros.filter_modes import gate_thresholds, published_log_odds
from mrf_occupancy_ros.filtering import filter_map
from mrf_occupancy_ros.heldout_maps import wins
from mrf_occupancy_ros.kernel import mrf_kernel
from mrf_occupancy_ros.mapper import FilterConfig, MapperConfig, OnlineMapper, OutputConfig

GATE = gate_thresholds(0.65, log_odds(0.9))
T_OCC, FLOOR = GATE.occupied_above, GATE.kept_floor
L_HIT, L_MISS = np.float32(log_odds(0.9)), np.float32(log_odds(0.1))


def edge(raw: np.ndarray, observed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(edge map, paper filter F) of a raw map (observed everywhere by default)."""
    raw = raw.astype(np.float32)
    observed = np.ones(raw.shape, dtype=bool) if observed is None else observed
    filtered = filter_map(raw, mrf_kernel())
    return published_log_odds("edge", raw, filtered, observed, GATE, kernel=mrf_kernel()), filtered


def test_free_space_beside_a_wall_is_not_pulled_toward_it_and_a_lone_hit_goes():
    raw = np.full((9, 12), 2 * L_MISS, dtype=np.float32)  # free space seen twice
    raw[1:8, 6] = 3 * L_HIT  # a wall one cell thick, hit three times
    raw[4, 2] = L_HIT  # a lone single hit: noise
    shown, filtered = edge(raw)
    assert (shown[1:8, 6] == np.maximum(filtered[1:8, 6], FLOOR)).all()  # the wall: as gated
    # Beside the wall, F is pulled up toward it; the edge map averages free space only.
    assert filtered[4, 5] > 2 * L_MISS + 1.0 and shown[4, 5] == pytest.approx(2 * L_MISS)
    assert shown[4, 2] == pytest.approx(0.2 * L_HIT + 0.8 * 2 * L_MISS) and shown[4, 2] < 0
    values = occupancy_values(shown, np.ones(raw.shape, dtype=bool))
    assert (values[1:8, 6] == 100).all() and (values[:, 5] == 0).all() and values[4, 2] == 0


def test_a_cell_inside_a_wall_that_no_beam_reached_is_part_of_it():
    raw = np.full((7, 7), 2 * L_MISS, dtype=np.float32)
    observed = np.ones(raw.shape, dtype=bool)
    raw[2:5, 2:5] = 3 * L_HIT  # a pillar seen from outside: its centre was never observed
    raw[3, 3], observed[3, 3] = 0.0, False
    observed[0, :] = False  # a row beyond the free space, never seen
    raw[0, :] = 0.0
    shown, filtered = edge(raw, observed)
    assert shown[3, 3] == max(filtered[3, 3], FLOOR)
    # An unobserved cell with only free neighbours averages them (no data term of its own).
    assert shown[0, 0] == pytest.approx(2 * L_MISS)
    # Unobserved, touching the pillar only diagonally and between no two of its cells: not structure.
    raw[:, :] = 0.0
    observed[:, :] = False
    raw[3, 3], observed[3, 3] = 3 * L_HIT, True
    alone, _ = edge(raw, observed)
    assert alone[2, 2] == 0.0 and alone[3, 3] == max(filter_map(raw, mrf_kernel())[3, 3], FLOOR)


CONFIGS = {
    "trinary": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge")),
    "scale": MapperConfig(
        resolution=0.1, filter=FilterConfig(filter_mode="edge"), output=OutputConfig(mode="scale")
    ),
    "5x5": MapperConfig(resolution=0.1, filter=FilterConfig(size=5, filter_mode="edge")),
    "point_kernel": MapperConfig(
        resolution=0.1, filter=FilterConfig("exact", sigma2=1e-4, exact_eps=0.5, filter_mode="edge")
    ),
    "clamped": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="edge"), clamp=True),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_the_online_map_is_the_edge_map_of_the_online_layers(name: str, monkeypatch):
    """Per scan only cells near the scan are refreshed, by the numpy path even where the
    compiled engine is asked for (it has no edge mode); the result is G of the whole map."""
    config = CONFIGS[name]

    def refuse(*args):
        raise AssertionError("the compiled engine has no edge mode")

    mapper, gated = OnlineMapper(config), OnlineMapper(config)
    assert mapper.use_compiled == compiled.AVAILABLE and "edge" not in cell_update.COMPILED_FILTER_MODES
    monkeypatch.setattr(compiled, "apply_cells", refuse)
    for scan, pose in hokuyo_like(3, 30, False):
        mapper.insert_scan(scan, pose)
    out = config.output
    shown = published_log_odds(
        "edge", mapper.raw, mapper.filtered, mapper.observed, config.gate, kernel=mapper.kernel
    )
    expected = occupancy_values(shown, mapper.filtered_known, out.mode, out.occupied_thresh, out.free_thresh)
    assert np.array_equal(mapper.filtered_values, expected)
    assert np.array_equal(mapper.published_log_odds(), shown)
    monkeypatch.undo()
    gated.set_filter(FilterConfig(config.filter.mode, config.filter.size, config.filter.sigma2,
                                  config.filter.exact_eps, "gated"))  # fmt: skip
    for scan, pose in hokuyo_like(3, 30, False):
        gated.insert_scan(scan, pose)
    assert np.array_equal(gated.raw, mapper.raw) and np.array_equal(gated.filtered, mapper.filtered)
    changed = np.count_nonzero(gated.filtered_values != mapper.filtered_values)
    assert changed > 10 if mapper.radius else changed == 0  # with a 1 x 1 kernel both are L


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
