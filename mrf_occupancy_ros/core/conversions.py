"""Value conversions: log-odds, probabilities and nav_msgs/OccupancyGrid cell values.

OccupancyGrid values are int8: 0..100 occupancy in percent, -1 unknown.

- ``trinary`` (what map_server loads and Nav2 expects): 100 where p > occupied_thresh,
  0 where p < free_thresh, -1 otherwise and where the cell is unknown.
- ``scale``: round(100 p), -1 where unknown.

Thresholds are compared in the log-odds domain, so no per-cell exp is needed for trinary.
"""

from __future__ import annotations

import math

import numpy as np

from .modes import OutputMode

UNKNOWN = -1


def log_odds(p: float) -> float:
    """ln(p / (1 - p)) for 0 < p < 1."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {p}")
    return math.log(p / (1.0 - p))


def probability(log_odds_values: np.ndarray) -> np.ndarray:
    """p = 1 / (1 + exp(-l)), elementwise, as float64."""
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(log_odds_values, dtype=np.float64)))


def validate_thresholds(occupied_thresh: float, free_thresh: float) -> None:
    if not 0.0 < free_thresh <= occupied_thresh < 1.0:
        raise ValueError(
            f"need 0 < free_thresh <= occupied_thresh < 1, got {free_thresh} and {occupied_thresh}"
        )


def occupancy_values(
    log_odds_values: np.ndarray,
    known: np.ndarray,
    mode: OutputMode | str = OutputMode.TRINARY,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> np.ndarray:
    """OccupancyGrid int8 values of log-odds cells; ``known`` False gives -1."""
    mode = OutputMode.of(mode)
    if mode == OutputMode.TRINARY:
        validate_thresholds(occupied_thresh, free_thresh)
        values = np.full(log_odds_values.shape, UNKNOWN, dtype=np.int8)
        values[log_odds_values > log_odds(occupied_thresh)] = 100
        values[log_odds_values < log_odds(free_thresh)] = 0
    else:
        values = np.rint(100.0 * probability(log_odds_values)).astype(np.int8)
    values[~known] = UNKNOWN
    return values
