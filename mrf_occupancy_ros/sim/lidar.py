"""A simulated 2-D lidar: ranges cast into a ground-truth World, then made noisy.

Rays are traversed exactly through the world's cells (raycast.traverse, all beams of a
scan at once); a ray's true range is the distance from the laser to where it enters its
first occupied cell, +inf if there is none within the maximum range. Measured ranges add
Gaussian noise, spurious short returns (uniform between range_min and the true range)
and dropouts (+inf), in that order of precedence: dropout, spurious, noise. Anything
beyond range_max reads +inf ("no return", REP 117). Beams a lidar does not use read NaN.
Units: metres and radians; poses are the laser's in the world (map) frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..evaluation.truth import World, cast_rays


@dataclass(frozen=True)
class Lidar:
    """Beam geometry and noise of a planar laser scanner."""

    angle_min: float
    angle_increment: float
    count: int
    range_min: float
    range_max: float
    noise_std: float = 0.0
    spurious_rate: float = 0.0
    dropout_rate: float = 0.0
    unused_beams: tuple[int, ...] = ()
    frame_id: str = "laser"

    @property
    def angles(self) -> np.ndarray:
        """Beam angles relative to the laser heading (rad)."""
        return self.angle_min + self.angle_increment * np.arange(self.count)


CORRIDOR_LIDAR = Lidar(
    angle_min=-math.pi / 2,
    angle_increment=math.pi / 4,
    count=5,
    range_min=0.01,
    range_max=0.9,
    noise_std=0.1,
    unused_beams=(2,),
)
"""The paper's sensor at 0.1 m cells: beams at -pi/2, -pi/4, +pi/4, +pi/2 (the straight-ahead
beam a LaserScan needs for even spacing reads NaN), 9 cells range, noise of one cell."""

OFFICE_LIDAR = Lidar(
    angle_min=-math.pi,
    angle_increment=2.0 * math.pi / 360,
    count=360,
    range_min=0.1,
    range_max=12.0,
    noise_std=0.015,
    spurious_rate=0.01,
    dropout_rate=0.02,
)
"""A typical 360-beam, 12 m indoor lidar: 1.5 cm range noise, 1 % spurious short returns
(dust, glass, crosstalk) and 2 % dropouts (dark or specular surfaces)."""

ROOM_LIDAR = Lidar(
    angle_min=-3.0 * math.pi / 4,
    angle_increment=math.pi / 720,
    count=1081,
    range_min=0.06,
    range_max=20.0,
    noise_std=0.015,
    spurious_rate=0.005,
    dropout_rate=0.01,
)
"""A 270 degree, 1081-beam (0.25 degree), 20 m lidar of the Hokuyo UST-20LX kind, for the
changing worlds: 1.5 cm range noise, 0.5 % spurious short returns and 1 % dropouts."""


def true_ranges(lidar: Lidar, world: World, x: float, y: float, yaw: float) -> np.ndarray:
    """Noise-free ranges (m) of every beam from the laser pose; +inf beyond range_max."""
    hits = cast_rays(world, x, y, yaw + lidar.angles, lidar.range_max)
    return np.where(hits.distance <= lidar.range_max, hits.distance, np.inf)


def measure(
    lidar: Lidar, world: World, x: float, y: float, yaw: float, rng: np.random.Generator
) -> np.ndarray:
    """One noisy scan (float32 ranges) from the laser pose; draws 4 x count numbers from rng."""
    truth = true_ranges(lidar, world, x, y, yaw)
    noise = rng.normal(0.0, lidar.noise_std, lidar.count) if lidar.noise_std > 0 else np.zeros(lidar.count)
    spurious = rng.random(lidar.count) < lidar.spurious_rate
    spurious_at = rng.random(lidar.count)
    dropout = rng.random(lidar.count) < lidar.dropout_rate
    ranges = truth + noise
    reach = np.minimum(truth, lidar.range_max)
    ranges = np.where(spurious, lidar.range_min + spurious_at * (reach - lidar.range_min), ranges)
    ranges = np.where(dropout | (ranges > lidar.range_max), np.inf, ranges)
    ranges[list(lidar.unused_beams)] = np.nan
    return ranges.astype(np.float32)
