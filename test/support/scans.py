"""Core scans (with the laser's pose) that the unit tests map: no messages, no DDS."""

from __future__ import annotations

import math

import numpy as np

from mrf_occupancy_ros.core.scan import LaserScan, Pose2D


def hokuyo_like(seed: int, count: int, clear: bool = False) -> list[tuple[LaserScan, Pose2D]]:
    """Wide scans from a random walk with short and long returns, NaN and no-return readings
    (541 beams over 270 degrees, 0.1-12 m; ``clear`` is the sensor model's clear_on_no_return
    of the caller, which does not change the scans)."""
    rng = np.random.default_rng(seed)
    position, scans = np.zeros(2), []
    increment = math.radians(270.0) / 540
    for _ in range(count):
        position += rng.normal(0.0, 0.6, 2)
        ranges = rng.uniform(0.3, 9.0, 541)
        ranges[rng.random(541) < 0.03] = np.inf
        ranges[rng.random(541) < 0.02] = np.nan
        ranges[rng.random(541) < 0.02] = 40.0  # beyond range_max
        scan = LaserScan(ranges.astype(np.float32), -2.356, -2.356 + 540 * increment, increment, 0.1, 12.0)
        scans.append((scan, Pose2D(*position.tolist(), float(rng.uniform(-math.pi, math.pi)))))
    return scans
