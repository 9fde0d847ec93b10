"""The gated filter mode (filter_modes): what it keeps, that the online map equals the
batch one, that both engines agree, and that a live switch of mode changes only the values."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mrf_occupancy_ros.core.config import FilterConfig, MapperConfig, OutputConfig
from mrf_occupancy_ros.core.conversions import log_odds, occupancy_values
from mrf_occupancy_ros.core.filter_modes import gate_thresholds, published_log_odds
from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.kernel import mrf_kernel
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.modes import Engine, FilterMode
from mrf_occupancy_ros.evaluation.metrics import truth_values
from mrf_occupancy_ros.evaluation.truth import World
from support.images import pixel_at, read_png
from support.scans import hokuyo_like
from tools.filter_report import BEGIN, END, modes_figure, seed_markdown, targets, write_results
from tools.filter_study import seed_runs, simulated_world
from tools.filter_variants import GATED, HEADLINE, NO_LINE_TEST, PAPER

GATE = gate_thresholds(0.65, log_odds(0.9))
T_OCC, FLOOR = GATE.occupied_above, GATE.kept_floor
L_HIT, L_MISS = np.float32(log_odds(0.9)), np.float32(log_odds(0.1))


def layers(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L, F, observed) of a raw map observed everywhere, F the paper's filter of it."""
    raw = raw.astype(np.float32)
    return raw, filter_map(raw, mrf_kernel()), np.ones(raw.shape, dtype=bool)


def test_the_gate_removes_a_lone_hit_and_keeps_a_thin_wall_and_a_confident_cell():
    raw = np.full((9, 12), 2 * L_MISS, dtype=np.float32)  # free space seen twice
    raw[4, 2] = 2 * L_HIT  # a lone cell hit in two scans: confident
    raw[1, 9] = L_HIT  # a lone single hit: noise
    raw[2:8, 6] = L_HIT  # a wall one cell thick, each cell hit once
    raw, filtered, observed = layers(raw)
    linear = published_log_odds("linear", raw, filtered, observed, GATE)
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert np.array_equal(linear, filtered)
    assert (filtered[2:8, 6] < T_OCC).all()  # the paper's filter erodes the whole wall
    assert (gated[3:7, 6] == FLOOR).all() and FLOOR > T_OCC  # the gate keeps it, just occupied
    # Its two ends, hit once with free space seen twice beyond, look like noise on a wall's side.
    assert gated[2, 6] == filtered[2, 6] and gated[7, 6] == filtered[7, 6]
    assert filtered[1, 9] < T_OCC and gated[1, 9] == filtered[1, 9]  # the lone hit stays filtered away
    assert gated[4, 2] == max(filtered[4, 2], FLOOR)
    changed = gated != filtered
    assert changed.sum() == 5  # the four wall cells and the confident cell, nothing else
    values = occupancy_values(gated, observed)
    assert (values[3:7, 6] == 100).all() and values[4, 2] == 100 and values[1, 9] == 0
    before = published_log_odds("gated", raw, filtered, observed, GATE, line_test=False)
    assert before[2, 6] == before[7, 6] == FLOOR  # the rule without the line test kept them


def wall_seen_from_below(wall: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L, F, observed): a wall along row 2 with the given log-odds, unobserved behind it
    (rows 0 and 1), free space seen twice in front of it (rows 3 to 7)."""
    raw = np.full((8, len(wall)), 2 * L_MISS, dtype=np.float32)
    raw[2] = wall
    raw, filtered, _ = layers(raw)
    observed = np.ones(raw.shape, dtype=bool)
    observed[:2] = False
    return raw, filtered, observed


def test_a_noise_hit_standing_in_front_of_a_wall_is_not_kept():
    raw, filtered, observed = wall_seen_from_below([L_HIT] * 10)
    raw[3, 5] = L_HIT  # a range-noise hit one cell in front of the wall, seen free around it
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert (gated[2] == np.maximum(filtered[2], FLOOR)).all()  # the wall: every cell kept
    assert gated[3, 5] == filtered[3, 5] < T_OCC  # the hit: every line through it ends seen free
    before = published_log_odds("gated", raw, filtered, observed, GATE, line_test=False)
    assert before[3, 5] == FLOOR  # the rule without the line test kept it: it touches the wall


def test_with_clamping_above_minus_l_occ_a_cell_at_the_floor_is_seen_free():
    raw, filtered, observed = wall_seen_from_below([L_HIT] * 10)
    raw[3, 5] = L_HIT
    raw = np.clip(raw, np.float32(-2.0), np.float32(3.5))  # OctoMap's clamp: one miss reaches -2
    clamped = gate_thresholds(0.65, log_odds(0.9), clamp_min=-2.0)
    assert clamped.seen_free_below == np.nextafter(np.float32(-2.0), np.float32(0.0)) > GATE.seen_free_below
    assert published_log_odds("gated", raw, filtered, observed, clamped)[3, 5] == filtered[3, 5]
    assert published_log_odds("gated", raw, filtered, observed, GATE)[3, 5] == FLOOR  # nothing seen free


def test_a_wall_cell_missed_once_still_carries_the_wall_but_one_seen_free_does_not():
    once = [L_HIT, L_HIT, L_HIT, L_MISS, L_HIT, L_HIT, L_HIT]  # an overshooting beam crossed col 3
    raw, filtered, observed = wall_seen_from_below(once)
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert (gated[2, [0, 1, 2, 4, 5, 6]] == FLOOR).all()
    twice = [L_HIT, L_HIT, L_HIT, 2 * L_MISS, L_HIT, L_HIT, L_HIT]
    raw, filtered, observed = wall_seen_from_below(twice)
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert (gated[2, [1, 5]] == FLOOR).all()
    assert gated[2, 2] == filtered[2, 2] and gated[2, 4] == filtered[2, 4]  # seen free on every line


def test_a_weak_hit_touching_a_confident_cell_is_kept():
    raw, filtered, observed = wall_seen_from_below([2 * L_HIT] * 8)  # a wall hit twice a cell
    raw[3, 4] = L_HIT  # a single hit on its face: the fringe of a surface hit repeatedly
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert gated[3, 4] == max(filtered[3, 4], FLOOR)


def test_a_net_single_hit_is_not_confident():
    raw = np.full((5, 5), L_MISS, dtype=np.float32)
    raw[2, 2] = L_HIT + L_HIT + L_MISS  # two hits and a miss: 2.197, just l_occ by rounding
    raw, filtered, observed = layers(raw)
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert raw[2, 2] > T_OCC and gated[2, 2] == filtered[2, 2] < T_OCC


def test_where_f_already_says_occupied_the_gate_changes_nothing():
    raw = np.full((7, 7), 5 * L_HIT, dtype=np.float32)  # a block hit five times
    raw, filtered, observed = layers(raw)
    gated = published_log_odds("gated", raw, filtered, observed, GATE)
    assert (filtered[1:-1, 1:-1] > FLOOR).all() and np.array_equal(gated[1:-1, 1:-1], filtered[1:-1, 1:-1])


def test_unknown_filter_modes_are_refused():
    with pytest.raises(ValueError, match="filter mode must be one of"):
        FilterMode.of("median")
    with pytest.raises(ValueError, match="filter mode must be one of"):
        FilterConfig(filter_mode="robust")


CONFIGS = {
    "gated_trinary": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="gated")),
    "gated_scale": MapperConfig(
        resolution=0.1, filter=FilterConfig(filter_mode="gated"), output=OutputConfig(output_mode="scale")
    ),
    "gated_exact_dense": MapperConfig(
        resolution=0.1, filter=FilterConfig("exact", sigma2=1.0, filter_mode="gated")
    ),
    # A 1 x 1 kernel (r = 0): the gate still looks 1 cell out, so the mapper keeps that margin.
    "gated_point_kernel": MapperConfig(
        resolution=0.1, filter=FilterConfig("exact", sigma2=1e-4, exact_eps=0.5, filter_mode="gated")
    ),
    # The same in scale mode, where an unknown cell in that margin must read -1, not 50.
    "gated_point_kernel_scale": MapperConfig(
        resolution=0.1,
        filter=FilterConfig("exact", sigma2=1e-4, exact_eps=0.5, filter_mode="gated"),
        output=OutputConfig(output_mode="scale"),
    ),
    # Clamped at the OctoMap floor, above -l_occ: cells at the floor are seen free.
    "gated_clamped": MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode="gated"), clamp=True),
}


@pytest.mark.parametrize("name", CONFIGS)
@pytest.mark.parametrize("engine", list(Engine))
def test_the_online_map_is_the_gate_of_the_online_layers(name: str, engine: Engine):
    """Per scan, only cells near the scan are refreshed; the result is G of the whole map."""
    config = CONFIGS[name]
    mapper = OnlineMapper(replace(config, engine=engine))
    assert not name.startswith("gated_point_kernel") or mapper.kernel.shape == (1, 1)
    for scan, pose in hokuyo_like(3, 40, False):
        mapper.insert_scan(scan, pose)
    out = config.output
    shown = published_log_odds("gated", mapper.raw, mapper.filtered, mapper.observed, mapper.rule.gate)
    expected = occupancy_values(
        shown, mapper.filtered_known, out.output_mode, out.occupied_thresh, out.free_thresh
    )
    assert np.array_equal(mapper.filtered_values, expected)
    assert np.array_equal(mapper.published_log_odds(), shown)
    linear = occupancy_values(mapper.filtered, mapper.filtered_known, out.output_mode, out.occupied_thresh)
    changed = np.count_nonzero(mapper.filtered_values != linear)
    assert changed > 100 if mapper.radius else changed == 0  # a 1 x 1 kernel erodes nothing to keep


def test_switching_the_mode_live_keeps_f_and_changes_only_the_values():
    config = MapperConfig(resolution=0.1)
    mapper, gated_throughout = (
        OnlineMapper(config),
        OnlineMapper(replace(config, filter=FilterConfig(filter_mode="gated"))),
    )
    for scan, pose in hokuyo_like(4, 30, False):
        mapper.insert_scan(scan, pose)
        gated_throughout.insert_scan(scan, pose)
    filtered, linear_values = mapper.filtered.copy(), mapper.filtered_values.copy()
    mapper.set_filter(FilterConfig(filter_mode="gated"))
    assert mapper.filtered.tobytes() == filtered.tobytes()  # same kernel: F is not recomputed
    assert mapper.filtered_values.tobytes() == gated_throughout.filtered_values.tobytes()
    mapper.set_filter(FilterConfig())
    assert mapper.filtered_values.tobytes() == linear_values.tobytes()


def metrics(wall: float, speckle: float, brier: float, ms: float | None = None) -> dict[str, float]:
    """Replay metrics of one map as the study stores them (with ``ms``: an online map's)."""
    row = {"speckle_rate": speckle, "false_occupied_rate": 0.0, "free_recall": 0.9, "wall_recall": wall,
           "wall_recall_1cell": wall, "brier": brier}  # fmt: skip
    return row if ms is None else row | {"scan_ms": ms, "batch_disagreements": 0}


def test_the_study_report_states_each_target_from_the_numbers(tmp_path):
    worlds = {
        "w": {
            "raw": metrics(0.5, 0.01, 0.2, 0.0),
            "online": {PAPER.label: metrics(0.1, 0.0, 0.1, 1.0), GATED.label: metrics(0.6, 0.0, 0.12, 1.5)},
            "sweep": {},
        }
    }
    met = {what: ok for _, what, *_, ok in targets(worlds, {})}
    assert met == {
        "wall recall ≥ raw": True,
        "speckle ≤ 1.5 × paper": True,
        "Brier ≤ paper": False,
        "per-scan cost ≤ 2 × paper": True,
    }
    document = tmp_path / "filtering.md"
    document.write_text(f"# Title\n\n{BEGIN}\nold\n{END}\nafter\n")
    write_results(document, "new\n")
    assert document.read_text() == f"# Title\n\n{BEGIN}\nnew\n{END}\nafter\n"


def test_the_seed_study_counts_the_runs_where_each_target_holds():
    raw = metrics(0.5, 0.01, 0.2)
    runs = [  # the gated mode meets wall and speckle in the first run, only Brier in the second
        {"raw": raw, PAPER.label: metrics(0.1, 0.0, 0.10), GATED.label: metrics(0.6, 0.0, 0.12),
         NO_LINE_TEST.label: metrics(0.7, 0.01, 0.13)},
        {"raw": raw, PAPER.label: metrics(0.1, 0.0, 0.12), GATED.label: metrics(0.4, 0.01, 0.11),
         NO_LINE_TEST.label: metrics(0.7, 0.01, 0.13)},
    ]  # fmt: skip
    lines = seed_markdown("w", runs)
    assert "wall recall ≥ raw / speckle ≤ 1.5 × paper / Brier ≤ paper" in lines[1]
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in lines if line.startswith("| ")}
    assert rows[GATED.label] == ["0.50%", "0.00%", "90.0%", "50.0%", "50.0%", "0.1150", "1 / 1 / 1 |"]
    assert rows[NO_LINE_TEST.label][-1] == "2 / 0 / 0 |"
    assert rows["raw"][-1] == " |" and rows[PAPER.label][-1] == " |"


def test_the_study_scores_online_maps_like_the_batch_sweep_on_the_corridor(tmp_path):
    """The headline maps, mapped online with the mode as a parameter, score as the batch
    rows of the same variants (they differ by the float rounding of F only), and the gated
    mode keeps at least the raw map's walls while the paper's filter loses most."""
    world = simulated_world("corridor", repeats=1, figure=tmp_path / "corridor_modes.png")
    assert (tmp_path / "corridor_modes.png").read_bytes().startswith(b"\x89PNG")
    for variant in HEADLINE:
        online, batch = world["online"][variant.label], world["sweep"][variant.label]
        assert online["batch_disagreements"] <= 2, variant.label
        for key in ("speckle_rate", "false_occupied_rate", "free_recall", "wall_recall", "brier"):
            assert online[key] == pytest.approx(batch[key], abs=0.005), (variant.label, key)
    raw, paper, gated = world["raw"], world["online"][PAPER.label], world["online"][GATED.label]
    assert paper["wall_recall"] < 0.5 * raw["wall_recall"] <= gated["wall_recall"]
    assert gated["brier"] < raw["brier"] and gated["scan_ms"] > 0.0
    [seed_one] = seed_runs("corridor", 1, tmp_path)  # simulated again: seed 1 is the bundled bag
    assert seed_one["raw"] == raw
    assert seed_one[GATED.label] == world["sweep"][GATED.label]


def test_the_modes_figure_shows_truth_raw_and_each_mode_on_one_lattice(tmp_path):
    scans = list(hokuyo_like(2, 20, False))
    maps = {mode: OnlineMapper(MapperConfig(resolution=0.1, filter=FilterConfig(filter_mode=mode)))
            for mode in ("linear", "gated")}  # fmt: skip
    for mapper in maps.values():
        for scan, pose in scans:
            mapper.insert_scan(scan, pose)
    raw = maps["linear"]
    occupied = np.zeros((10, 20), dtype=bool)
    occupied[2, 5] = True  # 1.0 m east and 2.0 m north of the map's origin, in the truth's grid
    truth = World("t", occupied, 0.1, (raw.origin[0] + 1.0, raw.origin[1] + 2.0))
    figure = modes_figure(tmp_path / "f" / "modes.png", truth, raw, maps)
    pixels = read_png(tmp_path / "f" / "modes.png")
    truth_panel = truth_values(truth, raw.raw_values.shape, raw.resolution, raw.origin)
    assert truth_panel[22, 15] == 100 and (truth_panel == 100).sum() == 1  # row 20 + 2, column 10 + 5
    assert (truth_panel == 0).sum() == occupied.size - 1 and truth_panel[0, 0] == -1  # outside: unknown
    assert [ax.get_title(loc="left") for ax in figure.axes] == ["truth", "raw", "linear", "gated"]
    truth_ax = figure.axes[0]
    x, y = raw.origin[0] + 1.55, raw.origin[1] + 2.25  # the occupied cell's centre (cell 15, 22), map frame
    assert pixel_at(truth_ax, x, y, pixels).max() < 40
    assert (
        pixel_at(truth_ax, x + 0.2, y, pixels).min() > 240
        and pixel_at(truth_ax, x, y + 0.2, pixels).min() > 240
    )
    for ax, values in zip(
        figure.axes[1:], [raw.raw_values, *(m.filtered_values for m in maps.values())], strict=True
    ):
        row, col = np.argwhere(values == 100)[0]  # an occupied cell of each map is drawn black
        centre = (raw.origin[0] + (col + 0.5) * raw.resolution, raw.origin[1] + (row + 0.5) * raw.resolution)
        assert pixel_at(ax, *centre, pixels).max() < 40
    elsewhere = OnlineMapper(MapperConfig(resolution=0.2))  # another lattice
    elsewhere.insert_scan(*scans[0])
    with pytest.raises(ValueError, match="not on the raw map's lattice"):
        modes_figure(tmp_path / "g.png", truth, raw, {"other": elsewhere})
