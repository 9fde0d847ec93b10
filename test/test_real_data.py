"""The four shared CARMEN logs, imported and replayed with config/real_lidar.yaml.

The poses are SLAM-corrected, so a consistent map puts most scan end points on occupied
cells. Floors below are the values measured when the parameters were chosen (README,
"Real laser logs"), less 0.02; occupied cell counts may grow at most 5 % (crispness).
Skipped when ../shared/datasets is absent (a user's fresh clone).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mrf_occupancy_ros.params import load_params_file
from mrf_occupancy_ros.real_data import DEFAULT_DATASETS, DEFAULT_PARAMS, evaluate

# dataset: (endpoints on occupied raw, filtered), (occupied cells raw, filtered), (free share raw, filtered)
MEASURED = {
    "aces-austin": ((0.705, 0.444), (16404, 9904), (0.936, 0.960)),
    "fr079": ((0.856, 0.858), (21908, 26341), (0.874, 0.850)),
    "intel-lab": ((0.839, 0.779), (16970, 19192), (0.916, 0.904)),
    "mit-csail": ((0.871, 0.759), (20245, 19143), (0.919, 0.921)),
}


@pytest.mark.skipif(not DEFAULT_DATASETS.is_dir(), reason="../shared/datasets is not present")
@pytest.mark.parametrize("name", sorted(MEASURED))
def test_real_log_maps_are_consistent_with_their_scans(name: str, tmp_path: Path) -> None:
    (log,) = (DEFAULT_DATASETS / name).glob("*.log.gz")
    result, mapper = evaluate(log, load_params_file(DEFAULT_PARAMS), tmp_path)
    endpoints, occupied, free = MEASURED[name]
    assert result.scans == mapper.revision  # every scan integrated and changed the map
    for measured, got in zip(endpoints, (result.raw, result.filtered), strict=True):
        assert got.endpoints_on_occupied >= measured - 0.02
    for measured, got in zip(occupied, (result.raw, result.filtered), strict=True):
        assert 0 < got.occupied_cells <= 1.05 * measured
    for measured, got in zip(free, (result.raw, result.filtered), strict=True):
        assert got.free_share >= measured - 0.02
