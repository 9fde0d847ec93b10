"""Reading CARMEN laser logs (old-style ``FLASER`` and ``ROBOTLASER1`` lines).

Line formats (fields separated by spaces):

- ``FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname
  logger_timestamp``: ranges in metres; (x, y, theta) is the pose of the laser in the world
  frame; beam i points at theta - pi/2 + i * pi / (n - 1) (180 degrees, counter-clockwise).
- ``ROBOTLASER1 laser_type start_angle fov resolution max_range accuracy remission_mode n
  r_1..r_n m e_1..e_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv
  forward_safety side_safety turn_axis ipc_timestamp hostname logger_timestamp``.

Readings at the log's no-return sentinel (the largest reading in the log, e.g. 81.9 m for
SICK lasers) or above a given threshold become +inf, as REP 117 says. Other messages are
counted and ignored; a malformed laser line is counted, never fatal.

Stamps: the ipc_timestamp column, unless it is unusable as ROS time (a stamp zero or
negative, beyond builtin_interfaces/Time's int32 seconds, or out of file order more than
a few small glitches, as in logs whose clock was unset or wrapped at 2^32 s); then the
logger_timestamp column, if usable; else stamps synthesised in file order,
NOMINAL_PERIOD apart. A few stamps slightly earlier than the one before (the Intel lab
log has 4, up to 0.86 s back) are moved up to it, then spread with the repeated ones.
``stamp_note`` says what was done.
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.scan import Pose2D
from ..errors import CarmenError

SENTINEL_MARGIN = 0.05
"""Readings within this many metres of the log's largest reading are no-return."""
LASER_MESSAGES = ("FLASER", "ROBOTLASER1")
MAX_STAMP = 2.0**31 - 1.0
"""Largest stamp in seconds builtin_interfaces/Time holds (int32 seconds: year 2038)."""
NOMINAL_PERIOD = 0.2
"""Seconds between synthesised stamps (a SICK laser logged at 5 Hz)."""
NOMINAL_START = 1.0
"""The first synthesised stamp (s); a zero stamp means "unset" in ROS."""
STAMP_COLUMNS = ("ipc_timestamp", "logger_timestamp")
GLITCH_SHARE = 0.01
"""Largest share of stamps earlier than the one before that a usable column may have..."""
GLITCH_SECONDS = 5.0
"""...and the most seconds each may go back."""


@dataclass(frozen=True)
class CarmenScan:
    """One laser message: stamp in seconds, laser pose in the world, beam geometry."""

    stamp: float
    ranges: np.ndarray  # float32 metres, +inf where there was no return
    angle_min: float
    angle_increment: float
    range_max: float
    laser_pose: Pose2D

    @property
    def angle_max(self) -> float:
        return self.angle_min + self.angle_increment * (self.ranges.size - 1)


@dataclass
class CarmenLog:
    """The laser scans of a log and what else it held."""

    scans: list[CarmenScan] = field(default_factory=list)
    message_counts: Counter[str] = field(default_factory=Counter)
    malformed: int = 0
    no_return_above: float = math.inf
    no_return_readings: int = 0
    retimed: int = 0  # scans whose stamp repeated an earlier one and was spread out
    stamp_source: str = STAMP_COLUMNS[0]  # a column name, or "synthesised"
    stamp_note: str | None = None  # one line on why the stamps are not the ipc_timestamp column


@dataclass(frozen=True)
class _RawScan:
    stamps: tuple[float, float]  # ipc_timestamp, logger_timestamp (NaN if not a number)
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    device_max: float  # the laser's maximum range where the line states it, else inf
    pose: Pose2D


def read_lines(path: str | Path) -> list[str]:
    """The text lines of a log, gzip-compressed or not."""
    path = Path(path)
    with path.open("rb") as handle:
        compressed = handle.read(2) == b"\x1f\x8b"
    opener = gzip.open if compressed else open
    try:
        with opener(path, "rt", encoding="utf-8", errors="replace") as handle:
            return handle.read().splitlines()
    except (OSError, EOFError, zlib.error) as error:
        raise CarmenError(f"cannot read {path}: {error}") from None


def parse_log(lines: Iterable[str], no_return_above: float | None = None) -> CarmenLog:
    """Laser scans of a CARMEN log, in file order. Raises CarmenError if no line of the
    input is a CARMEN message."""
    log = CarmenLog()
    raw: list[_RawScan] = []
    for line in lines:
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        kind = fields[0]
        if not kind.isupper() or not kind.replace("_", "").isalnum():
            log.malformed += 1
            continue
        log.message_counts[kind] += 1
        if kind in LASER_MESSAGES:
            scan = _parse_flaser(fields) if kind == "FLASER" else _parse_robotlaser(fields)
            if scan is None:
                log.malformed += 1
            else:
                raw.append(scan)
    if not log.message_counts or (not raw and log.malformed > sum(log.message_counts.values())):
        raise CarmenError("no CARMEN messages found")
    largest = max((float(np.max(scan.ranges)) for scan in raw), default=math.inf)
    threshold = no_return_above if no_return_above is not None else largest - SENTINEL_MARGIN
    log.no_return_above = threshold
    limit = threshold if math.isfinite(threshold) else largest  # every scan's range_max
    columns = np.array([scan.stamps for scan in raw], dtype=np.float64).reshape(-1, 2)
    chosen, log.stamp_source, log.stamp_note = choose_stamps(columns)
    stamps, log.retimed = spread_repeated_stamps(chosen)
    for scan, stamp in zip(raw, stamps.tolist(), strict=True):
        ranges = scan.ranges.copy()
        no_return = ranges > threshold
        log.no_return_readings += int(np.count_nonzero(no_return))
        ranges[no_return] = np.inf
        range_max = min(scan.device_max, limit)
        log.scans.append(
            CarmenScan(stamp, ranges, scan.angle_min, scan.angle_increment, range_max, scan.pose)
        )
    return log


def stamp_problem(column: np.ndarray) -> str | None:
    """Why a column of stamps (s, file order) cannot be ROS time, or None if it can."""
    if column.size == 0:
        return None
    if not np.all(np.isfinite(column)):
        return "not all numbers"
    if np.all(column == 0.0):
        return "all zero"
    if np.any(column <= 0.0):
        return f"{np.count_nonzero(column <= 0.0)} zero or negative"
    if np.any(column > MAX_STAMP):
        return f"{np.count_nonzero(column > MAX_STAMP)} beyond ROS time (2^31 s)"
    back = -np.diff(column)
    glitches = back[back > 0.0]
    if glitches.size > GLITCH_SHARE * column.size or np.any(glitches > GLITCH_SECONDS):
        return f"{glitches.size} out of file order, up to {glitches.max():.3g} s back"
    return None


def choose_stamps(columns: np.ndarray) -> tuple[np.ndarray, str, str | None]:
    """The stamps to use from the (n, 2) ipc / logger columns, in file order: (stamps,
    their source, a note saying what was done, or None for the ipc column as it is)."""
    problems = []
    for index, name in enumerate(STAMP_COLUMNS):
        column = columns[:, index]
        problem = stamp_problem(column)
        if problem is None:
            notes = [f"{'; '.join(problems)}: using {name}"] if problems else []
            glitches = int(np.count_nonzero(np.diff(column) < 0.0))
            if glitches:
                back = float(np.max(-np.diff(column)))
                notes.append(
                    f"{name}: {glitches} stamps before the one before them (by {back:.3g} s at most) moved up"
                )
            return np.maximum.accumulate(column), name, "; ".join(notes) or None
        problems.append(f"{name} unusable ({problem})")
    synthesised = NOMINAL_START + NOMINAL_PERIOD * np.arange(columns.shape[0])
    note = f"{'; '.join(problems)}: stamps synthesised in file order, {NOMINAL_PERIOD} s apart"
    return synthesised, "synthesised", note


def spread_repeated_stamps(stamps: np.ndarray) -> tuple[np.ndarray, int]:
    """Make repeated stamps unique, keeping file order: a run of k scans sharing a stamp
    is spread evenly up to the next distinct stamp (or over k seconds at the end).

    Some logs print stamps with six significant digits (mit-csail: two distinct values for
    406 scans), which would pair every scan with one pose. Returns the stamps and how many
    were changed.
    """
    out = stamps.astype(np.float64).copy()
    changed = 0
    start = 0
    while start < out.size:
        end = start + 1
        while end < out.size and stamps[end] == stamps[start]:
            end += 1
        count = end - start
        if count > 1:
            following = stamps[end] if end < out.size else stamps[start] + count
            step = (following - stamps[start]) / count if following > stamps[start] else 1.0 / count
            out[start:end] = stamps[start] + step * np.arange(count)
            changed += count - 1
        start = end
    return out, changed


def _floats(fields: list[str]) -> np.ndarray | None:
    try:
        values = np.array(fields, dtype=np.float64)
    except ValueError:
        return None
    return values if np.all(np.isfinite(values)) else None


def _number(text: str) -> float:
    """A stamp field as a float; NaN if it is not a finite number."""
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def _parse_flaser(fields: list[str]) -> _RawScan | None:
    try:
        count = int(fields[1])
    except (IndexError, ValueError):
        return None
    if count < 2 or len(fields) != count + 11:
        return None
    numbers = _floats(fields[2 : count + 8])  # ranges, pose, odometry
    if numbers is None:
        return None
    ranges = numbers[:count].astype(np.float32)
    x, y, theta = numbers[count : count + 3]
    stamps = (_number(fields[count + 8]), _number(fields[count + 10]))
    increment = math.pi / (count - 1)
    return _RawScan(stamps, ranges, -math.pi / 2, increment, math.inf, Pose2D(x, y, theta))


def _parse_robotlaser(fields: list[str]) -> _RawScan | None:
    try:
        count = int(fields[8])
        remissions = int(fields[9 + count])
    except (IndexError, ValueError):
        return None
    tail = 10 + count + remissions
    if count < 2 or len(fields) != tail + 14:
        return None
    header = _floats(fields[2:7])
    numbers = _floats(fields[9 : 9 + count] + fields[tail : tail + 3])
    if header is None or numbers is None:
        return None
    start_angle, _fov, resolution, max_range, _accuracy = header
    ranges = numbers[:count].astype(np.float32)
    x, y, theta = numbers[count : count + 3]
    stamps = (_number(fields[tail + 11]), _number(fields[tail + 13]))
    return _RawScan(
        stamps, ranges, float(start_angle), float(resolution), float(max_range), Pose2D(x, y, theta)
    )
