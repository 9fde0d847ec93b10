"""The four shared CARMEN logs, imported and replayed with config/real_lidar.yaml.

The poses are SLAM-corrected, so a consistent map puts most scan end points on occupied
cells. Floors below are the values measured when the parameters were chosen (README,
"Real laser logs"), less 0.02; occupied cell counts may grow at most 5 % (crispness). The
Intel log is also mapped with every 10th scan held out: the published (edge) map must beat
the raw one on the held-out beams, as docs/real_data/heldout.md says it does.
Skipped when ../shared/datasets is absent (a user's fresh clone, CI).

The whole logs (406 to 4791 scans, 4 to 40 s each here) are mapped by ``make real-data``
only (marker real_data); ``make test`` maps the first 200 scans of each with the same
checks, against the values this code measured on them (PREFIXES, HELD_OUT_INTEL_200).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from mrf_occupancy_ros.bench.recordings import log_source, scores, split_map
from mrf_occupancy_ros.files.params import load_params_file
from support.paths import DATASETS, needs
from tools.heldout_maps import wins
from tools.real_data import DEFAULT_PARAMS, evaluate

# dataset: (endpoints on occupied raw, filtered), (occupied cells raw, filtered), (free share raw, filtered)
MEASURED = {
    "aces-austin": ((0.465, 0.440), (10466, 11296), (0.966, 0.964)),
    "fr079": ((0.691, 0.691), (15547, 17784), (0.913, 0.902)),
    "intel-lab": ((0.655, 0.651), (12538, 15824), (0.943, 0.930)),
    "mit-csail": ((0.717, 0.709), (15021, 18033), (0.954, 0.948)),
}
PREFIXES = {
    "aces-austin": (200, ((0.550, 0.511), (7425, 8021), (0.969, 0.971))),
    "fr079": (200, ((0.824, 0.823), (2226, 2920), (0.964, 0.957))),
    "intel-lab": (200, ((0.700, 0.686), (4937, 6550), (0.961, 0.952))),
    "mit-csail": (200, ((0.738, 0.727), (8885, 10869), (0.962, 0.957))),
}
"""dataset: (first scans, MEASURED's numbers on them, measured by this code)."""
HELD_OUT_INTEL = {"raw": (0.587, 0.0025, 0.0405), "edge": (0.591, 0.0024, 0.0371)}
"""Intel log, held-out beams (docs/real_data/heldout.md): hit rate, blocked rate, log-loss."""
HELD_OUT_INTEL_200 = {"raw": (0.5525, 0.00174, 0.04515), "edge": (0.5632, 0.00167, 0.04258)}
"""The same of its first 200 scans, measured by this code."""


def assert_consistent(log: Path, measured: tuple, workdir: Path, scans: int | None = None) -> None:
    """The raw and filtered maps of ``log`` (every scan integrated) as consistent with its
    scans as ``measured`` says, less 0.02, with at most 5 % more occupied cells."""
    result, mapper = evaluate(log, load_params_file(DEFAULT_PARAMS), workdir)
    endpoints, occupied, free = measured
    assert result.scans == mapper.revision  # every scan integrated and changed the map
    assert scans is None or result.scans == scans
    for value, got in zip(endpoints, (result.raw, result.filtered), strict=True):
        assert got.endpoints_on_occupied >= value - 0.02
    for value, got in zip(occupied, (result.raw, result.filtered), strict=True):
        assert 0 < got.occupied_cells <= 1.05 * value
    for value, got in zip(free, (result.raw, result.filtered), strict=True):
        assert got.free_share >= value - 0.02


@pytest.mark.real_data
@needs(DATASETS)
@pytest.mark.parametrize("name", sorted(MEASURED))
def test_real_log_maps_are_consistent_with_their_scans(name: str, tmp_path: Path) -> None:
    (log,) = (DATASETS / name).glob("*.log.gz")
    assert_consistent(log, MEASURED[name], tmp_path)


def first_scans(log: Path, scans: int, folder: Path) -> Path:
    """A copy of ``log`` cut before its scan number ``scans`` + 1 (with the odometry and
    parameter lines before it), as ``folder``/<dataset>/<log name>."""
    lines, kept = [], 0
    with gzip.open(log, "rt") as source:
        for line in source:
            if line.startswith("FLASER"):
                if kept == scans:
                    break
                kept += 1
            lines.append(line)
    prefix = folder / log.parent.name / log.name
    prefix.parent.mkdir(parents=True)
    with gzip.open(prefix, "wt") as target:
        target.writelines(lines)
    return prefix


@needs(DATASETS)
@pytest.mark.parametrize("name", sorted(PREFIXES))
def test_the_first_scans_of_each_log_are_consistent_with_them(name: str, tmp_path: Path) -> None:
    (log,) = (DATASETS / name).glob("*.log.gz")
    scans, measured = PREFIXES[name]
    assert_consistent(first_scans(log, scans, tmp_path / "logs"), measured, tmp_path, scans=scans)


@needs(DATASETS)
@pytest.mark.parametrize(
    ("scans", "expected"),
    [pytest.param(None, HELD_OUT_INTEL, marks=pytest.mark.real_data, id="whole"),
     pytest.param(200, HELD_OUT_INTEL_200, id="first_200")],
)  # fmt: skip
def test_the_published_map_of_the_intel_log_beats_the_raw_one_on_held_out_beams(
    tmp_path: Path, scans: int | None, expected: dict[str, tuple[float, float, float]]
) -> None:
    (log,) = (DATASETS / "intel-lab").glob("*.log.gz")
    log = log if scans is None else first_scans(log, scans, tmp_path / "logs")
    values = load_params_file(DEFAULT_PARAMS)
    assert values["filter_mode"] == "edge"
    results = scores(*split_map(log_source(log, tmp_path), values), modes=("edge",))
    for label, (hit, blocked, log_loss) in expected.items():
        got = results[label]
        assert got["hit_rate"] == pytest.approx(hit, abs=0.001)
        assert got["blocked_rate"] == pytest.approx(blocked, abs=0.0001)
        assert got["log_loss"] == pytest.approx(log_loss, abs=0.0005)
    assert wins(results["edge"], results["raw"])
