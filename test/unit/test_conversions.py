"""Log-odds <-> probability and OccupancyGrid values (trinary and scale)."""

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core.conversions import (
    UNKNOWN,
    log_odds,
    occupancy_values,
    probability,
    validate_thresholds,
)


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def test_log_odds_and_probability_are_inverse():
    for p in (1e-6, 0.1, 0.25, 0.5, 0.65, 0.9, 1 - 1e-6):
        assert log_odds(p) == pytest.approx(logit(p), rel=1e-12, abs=1e-15)
        assert probability(np.array([log_odds(p)]))[0] == pytest.approx(p, rel=1e-12)
    assert log_odds(0.5) == 0.0
    assert probability(np.array([0.0]))[0] == 0.5
    # Saturates without overflow warnings.
    np.testing.assert_array_equal(probability(np.array([-1e4, 1e4])), [0.0, 1.0])


@pytest.mark.parametrize("p", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_log_odds_rejects_non_probabilities(p):
    with pytest.raises(ValueError, match="probability must be in"):
        log_odds(p)


def test_trinary_values():
    p = np.array([0.01, 0.2, 0.2499, 0.3, 0.5, 0.64, 0.651, 0.9, 0.999])
    values = occupancy_values(np.log(p / (1 - p)), np.ones(p.shape, bool))
    assert values.dtype == np.int8
    assert values.tolist() == [0, 0, 0, -1, -1, -1, 100, 100, 100]


def test_trinary_exact_threshold_boundaries():
    # p exactly at a threshold is neither occupied (p > 0.65) nor free (p < 0.25).
    occ, free = logit(0.65), logit(0.25)
    up, down = np.inf, -np.inf
    cells = np.array(
        [
            occ,
            np.nextafter(occ, up),
            np.nextafter(occ, down),
            free,
            np.nextafter(free, down),
            np.nextafter(free, up),
        ]
    )
    values = occupancy_values(cells, np.ones(cells.shape, bool), "trinary", 0.65, 0.25)
    assert values.tolist() == [-1, 100, -1, -1, 0, -1]
    # Equal thresholds: only p == thresh itself is unknown.
    equal = occupancy_values(np.array([logit(0.5), 0.01, -0.01]), np.ones(3, bool), "trinary", 0.5, 0.5)
    assert equal.tolist() == [-1, 100, 0]


def test_scale_values_are_rounded_percent():
    rng = np.random.default_rng(0)
    cells = rng.normal(0.0, 3.0, 10_000)
    values = occupancy_values(cells, np.ones(cells.shape, bool), "scale")
    expected = np.round(100.0 / (1.0 + np.exp(-cells)))
    near_half = np.abs(100.0 / (1.0 + np.exp(-cells)) % 1.0 - 0.5) < 1e-9
    np.testing.assert_array_equal(values[~near_half], expected[~near_half])
    assert values.min() >= 0 and values.max() <= 100
    p = np.array([0.0049, 0.0051, 0.5, 0.994, 0.996])
    assert occupancy_values(np.log(p / (1 - p)), np.ones(5, bool), "scale").tolist() == [0, 1, 50, 99, 100]
    # Extreme log-odds saturate to 0 and 100 (no int8 overflow).
    assert occupancy_values(np.array([-500.0, 500.0]), np.ones(2, bool), "scale").tolist() == [0, 100]


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_unknown_cells_are_minus_one(mode):
    cells = np.array([[-5.0, 5.0], [0.0, 1.0]], dtype=np.float32)
    known = np.array([[True, False], [False, True]])
    values = occupancy_values(cells, known, mode)
    assert values[0, 1] == UNKNOWN == -1 and values[1, 0] == -1
    assert values[0, 0] == {"trinary": 0, "scale": 1}[mode]
    assert values[1, 1] == {"trinary": 100, "scale": 73}[mode]


def test_float32_log_odds_layers_are_accepted():
    cells = np.array([-3.0, 0.0, 3.0], dtype=np.float32)
    assert occupancy_values(cells, np.ones(3, bool)).tolist() == [0, -1, 100]
    assert occupancy_values(cells, np.ones(3, bool), "scale").tolist() == [5, 50, 95]


def test_bad_mode_and_thresholds_are_rejected():
    with pytest.raises(ValueError, match="output mode"):
        occupancy_values(np.zeros(1), np.ones(1, bool), "raw")
    for occupied, free in ((0.25, 0.65), (1.0, 0.25), (0.65, 0.0)):
        with pytest.raises(ValueError, match="free_thresh <= occupied_thresh"):
            validate_thresholds(occupied, free)
        with pytest.raises(ValueError):
            occupancy_values(np.zeros(1), np.ones(1, bool), "trinary", occupied, free)
