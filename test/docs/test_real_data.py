"""The four shared CARMEN logs, imported and replayed with config/real_lidar.yaml.

The poses are SLAM-corrected, so a consistent map puts most scan end points on occupied
cells. Floors below are the values measured when the parameters were chosen (README,
"Real laser logs"), less 0.02; occupied cell counts may grow at most 5 % (crispness). The
Intel log is also mapped with every 10th scan held out: the published (edge) map must beat
the raw one on the held-out beams, as docs/real_data/heldout.md says it does.
Skipped when ../shared/datasets is absent (a user's fresh clone, CI).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mrf_occupancy_ros.files.params import load_params_file
from support.paths import DATASETS, needs
from tools.heldout_maps import log_source, scores, split_map, wins
from tools.real_data import DEFAULT_PARAMS, evaluate

# dataset: (endpoints on occupied raw, filtered), (occupied cells raw, filtered), (free share raw, filtered)
MEASURED = {
    "aces-austin": ((0.465, 0.440), (10466, 11296), (0.966, 0.964)),
    "fr079": ((0.691, 0.691), (15547, 17784), (0.913, 0.902)),
    "intel-lab": ((0.655, 0.651), (12538, 15824), (0.943, 0.930)),
    "mit-csail": ((0.717, 0.709), (15021, 18033), (0.954, 0.948)),
}
HELD_OUT_INTEL = {"raw": (0.587, 0.0025, 0.0405), "edge": (0.591, 0.0024, 0.0371)}
"""Intel log, held-out beams (docs/real_data/heldout.md): hit rate, blocked rate, log-loss."""


@needs(DATASETS)
@pytest.mark.parametrize("name", sorted(MEASURED))
def test_real_log_maps_are_consistent_with_their_scans(name: str, tmp_path: Path) -> None:
    (log,) = (DATASETS / name).glob("*.log.gz")
    result, mapper = evaluate(log, load_params_file(DEFAULT_PARAMS), tmp_path)
    endpoints, occupied, free = MEASURED[name]
    assert result.scans == mapper.revision  # every scan integrated and changed the map
    for measured, got in zip(endpoints, (result.raw, result.filtered), strict=True):
        assert got.endpoints_on_occupied >= measured - 0.02
    for measured, got in zip(occupied, (result.raw, result.filtered), strict=True):
        assert 0 < got.occupied_cells <= 1.05 * measured
    for measured, got in zip(free, (result.raw, result.filtered), strict=True):
        assert got.free_share >= measured - 0.02


@needs(DATASETS)
def test_the_published_map_of_the_intel_log_beats_the_raw_one_on_held_out_beams(tmp_path: Path) -> None:
    (log,) = (DATASETS / "intel-lab").glob("*.log.gz")
    values = load_params_file(DEFAULT_PARAMS)
    assert values["filter_mode"] == "edge"
    results = scores(*split_map(log_source(log, tmp_path), values), modes=("edge",))
    for label, (hit, blocked, log_loss) in HELD_OUT_INTEL.items():
        got = results[label]
        assert got["hit_rate"] == pytest.approx(hit, abs=0.001)
        assert got["blocked_rate"] == pytest.approx(blocked, abs=0.0001)
        assert got["log_loss"] == pytest.approx(log_loss, abs=0.0005)
    assert wins(results["edge"], results["raw"])
