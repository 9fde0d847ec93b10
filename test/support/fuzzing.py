"""Hypothesis strategies for the fuzz tests: streams of valid and malformed LaserScan and
pose messages, and a runner that feeds a stream to a pipeline under test and to a reference
pipeline that gets only the valid messages, checking the invariants after every message.

Events of a stream:

- ``Pair``: a valid pose and a scan at the same fresh stamp of the stream's 50 ms grid;
  the scan's geometry is consistent, its readings may be anything REP 117 allows (NaN,
  +-inf, negative, zero, huge). The reference gets these, and only these.
- ``BadScan``: a valid scan spoilt by one to three definite malformations (each alone
  makes validate_scan reject it), stamped at the newest pose (it would be integrated if
  it were accepted) unless the stamp is the malformation.
- ``BadPose``: a pose with NaN / +-inf / zero / degenerate quaternion or position, or a
  wrong frame, or a zero stamp.
- ``OddPose``: a well-formed pose at a stamp far in the future, far in the past, or just
  off the grid, possibly at 1e9 m; ``OddScan``: a valid scan far in the future or past.
  Neither may ever match a valid message (stamps are kept apart by construction).
- ``FarPair``: a valid scan with a pose beyond scan.MAX_COORDINATE (1e9 m and more).
- ``Advance``: the clock moves on (waiting scans expire).

Stamps are chosen relative to the stream's clock when an event is sent, so the same
strategies serve the core (clock = the grid) and the node (clock = wall time).
Float32 message fields hold float32 values, as on the wire.

How many streams: support.examples (make test: a few, derandomised; make fuzz: many, fresh).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any

import numpy as np
from hypothesis import strategies as st

from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.core.scan import LaserScan as Scan  # stamps are chosen when sent
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from support.messages import geometry_pose, header, stamp_ns

GRID_NS = 50_000_000
"""Valid messages are stamped on a 50 ms grid; odd stamps are never on it."""
BUFFER_SPAN = 30.0
MAX_CELLS = 200_000
BYTES_PER_CELL = 11
SPECIALS = (math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-45, 1e-30, 1e9, 1e30, 3.4e38)


def f32(value: float) -> float:
    """The float32 value a message field holds (as sent over DDS)."""
    with np.errstate(over="ignore"):
        return float(np.float32(value))


# -- message field values -------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    """The fields of a geometry_msgs/PoseStamped (stamp chosen when sent)."""

    x: float
    y: float
    z: float = 0.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0
    frame: str = "map"


@dataclass(frozen=True)
class Stamp:
    """How a message is stamped: ``grid`` (the pair's stamp), ``newest`` (the newest valid
    stamp), ``zero``, or ``offset`` seconds from the clock plus ``odd_ns`` (off the grid)."""

    kind: str
    offset: float = 0.0
    odd_ns: int = 1


@dataclass(frozen=True)
class Pair:
    pose: Pose
    scan: Scan


@dataclass(frozen=True)
class BadScan:
    scan: Scan
    stamp: Stamp
    malformations: tuple[str, ...]


@dataclass(frozen=True)
class BadPose:
    pose: Pose
    stamp: Stamp
    malformation: str


@dataclass(frozen=True)
class OddPose:
    pose: Pose
    stamp: Stamp


@dataclass(frozen=True)
class OddScan:
    scan: Scan
    stamp: Stamp


@dataclass(frozen=True)
class FarPair:
    pose: Pose
    scan: Scan


@dataclass(frozen=True)
class Advance:
    seconds: float


Event = Pair | BadScan | BadPose | OddPose | OddScan | FarPair | Advance


def quaternion(yaw: float) -> dict[str, float]:
    return {"qz": math.sin(yaw / 2.0), "qw": math.cos(yaw / 2.0)}


# -- strategies -----------------------------------------------------------------------
@st.composite
def ranges(draw: st.DrawFn, count: int) -> np.ndarray:
    """``count`` float32 readings: mostly 0.2-6 m, a drawn share of special values."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = rng.uniform(0.2, 6.0, count).astype(np.float32)
    share = draw(st.sampled_from((0.0, 0.0, 0.05, 0.5, 1.0)))
    specials = np.array(draw(st.lists(st.sampled_from(SPECIALS), min_size=1, max_size=4)), dtype=np.float32)
    chosen = rng.random(count) < share
    values[chosen] = rng.choice(specials, int(chosen.sum()))
    return values


@st.composite
def valid_scans(draw: st.DrawFn) -> Scan:
    """A scan whose geometry validate_scan accepts (angle_max the last beam's, or one past)."""
    count = draw(st.sampled_from((1, 2, 3, 5, 90, 181, 361, 720)))
    angle_min = f32(draw(st.floats(-math.pi, math.pi)))
    if count == 1:
        increment = f32(draw(st.floats(1e-4, 0.1)))
    else:
        increment = f32(draw(st.floats(0.1, 2.0 * math.pi)) / (count - 1))
    steps = count - 1 + draw(st.sampled_from((0, 0, 0, 1)))
    range_min = f32(draw(st.sampled_from((0.0, 0.05, 0.1, 0.5))))
    range_max = f32(draw(st.sampled_from((range_min, 4.0, 8.0, 30.0, 1e30))))
    return Scan(
        draw(ranges(count)), angle_min, f32(angle_min + increment * steps), increment, range_min, range_max
    )


def resized(scan: Scan, count: int) -> Scan:
    return replace(
        scan, ranges=np.resize(scan.ranges, count) if scan.ranges.size else np.ones(count, np.float32)
    )


COUNT_MALFORMATIONS: dict[str, Callable[[Scan, float], Scan]] = {
    "empty": lambda s, v: replace(s, ranges=s.ranges[:0]),
    "too_many_ranges": lambda s, v: resized(s, s.ranges.size + 3 + int(v * 500)),
    "too_few_ranges": lambda s, v: resized(s, s.ranges.size - 3) if s.ranges.size > 3 else resized(s, 7),
    "huge_increment": lambda s, v: resized(replace(s, angle_increment=3.4e38), 3),
    "tiny_increment": lambda s, v: resized(
        replace(s, angle_increment=1e-45, angle_max=f32(s.angle_min + 1.0)), 3
    ),
    "angle_max_inconsistent": lambda s, v: replace(
        s, angle_max=f32(s.angle_max + s.angle_increment * (2.5 + 100.0 * v))
    ),
}
"""Malformations of the number of ranges against the angles: one at most per scan (two
could cancel out)."""
OTHER_MALFORMATIONS: dict[str, Callable[[Scan, float], Scan]] = {
    "zero_increment": lambda s, v: replace(s, angle_increment=0.0),
    "negative_increment": lambda s, v: replace(s, angle_increment=-abs(s.angle_increment) - 1e-6),
    "nan_increment": lambda s, v: replace(s, angle_increment=math.nan),
    "inf_increment": lambda s, v: replace(s, angle_increment=math.inf),
    "nan_angle_min": lambda s, v: replace(s, angle_min=math.nan),
    "inf_angle_max": lambda s, v: replace(s, angle_max=-math.inf if v < 0.5 else math.inf),
    "reversed_angles": lambda s, v: replace(s, angle_max=f32(s.angle_min - 0.01 - v)),
    "angles_wider_than_two_turns": lambda s, v: replace(s, angle_max=f32(s.angle_min + 13.0 + 1e3 * v)),
    "nan_range_min": lambda s, v: replace(s, range_min=math.nan),
    "inf_range_max": lambda s, v: replace(s, range_max=math.inf),
    "negative_range_min": lambda s, v: replace(s, range_min=f32(-0.01 - v)),
    "range_min_above_range_max": lambda s, v: replace(s, range_min=f32(s.range_max * 2.0 + 1.0)),
}
"""Malformations each of which makes a scan invalid whatever else is wrong with it."""
SCAN_MALFORMATIONS = {**COUNT_MALFORMATIONS, **OTHER_MALFORMATIONS}


@st.composite
def bad_scans(draw: st.DrawFn) -> BadScan:
    counts = draw(st.lists(st.sampled_from(sorted(COUNT_MALFORMATIONS)), max_size=1))
    others = draw(
        st.lists(st.sampled_from(sorted(OTHER_MALFORMATIONS)), min_size=1 - len(counts), max_size=2)
    )
    names = list(dict.fromkeys([*others, *counts]))
    scan = draw(valid_scans())
    for name in names:
        scan = SCAN_MALFORMATIONS[name](scan, draw(st.floats(0.0, 1.0)))
    zero = draw(st.booleans()) and draw(st.booleans())
    return BadScan(
        scan, Stamp("zero") if zero else Stamp("newest"), (*names, *(("zero_stamp",) if zero else ()))
    )


def valid_poses(x: st.SearchStrategy[float] | None = None) -> st.SearchStrategy[Pose]:
    """Poses of the base in the 6 x 6 m around the origin, any heading, frame map or /map."""
    coordinate = st.floats(-3.0, 3.0)
    return st.builds(
        lambda x, y, yaw, frame: Pose(x, y, **quaternion(yaw), frame=frame),
        coordinate if x is None else x,
        coordinate,
        st.floats(-math.pi, math.pi),
        st.sampled_from(("map", "map", "/map")),
    )


POSE_MALFORMATIONS: dict[str, Callable[[Pose, float], Pose]] = {
    "nan_x": lambda p, v: replace(p, x=math.nan),
    "inf_y": lambda p, v: replace(p, y=math.inf if v < 0.5 else -math.inf),
    "nan_z": lambda p, v: replace(p, z=math.nan),
    "zero_quaternion": lambda p, v: replace(p, qx=0.0, qy=0.0, qz=0.0, qw=0.0),
    "nan_quaternion": lambda p, v: replace(p, qx=math.nan),
    "inf_quaternion": lambda p, v: replace(p, qw=math.inf),
    "vanishing_quaternion": lambda p, v: replace(p, qx=0.0, qy=0.0, qz=1e-200, qw=1e-200),
    "overflowing_quaternion": lambda p, v: replace(p, qz=1e200, qw=1e200),
    "wrong_frame": lambda p, v: replace(
        p, frame=("odom", "", "map_", "MAP", "/odom", "base_link")[int(v * 5.99)]
    ),
    "zero_stamp": lambda p, v: p,
}


@st.composite
def bad_poses(draw: st.DrawFn) -> BadPose:
    name = draw(st.sampled_from(sorted(POSE_MALFORMATIONS)))
    pose = POSE_MALFORMATIONS[name](draw(valid_poses()), draw(st.floats(0.0, 1.0)))
    stamp = Stamp("zero") if name == "zero_stamp" else Stamp("offset", draw(st.floats(-5.0, 0.0)), 7)
    return BadPose(pose, stamp, name)


FAR = st.sampled_from((1e9, -1e9, 1.0e7 + 1e3, -5e8, 1e300))
FUTURE = st.floats(BUFFER_SPAN + 1.0, 1e6)  # past the pose buffer's span: such poses are refused
PAST = st.floats(-1e3, -(BUFFER_SPAN + 1.0))  # older than the pose buffer


@st.composite
def odd_poses(draw: st.DrawFn) -> OddPose:
    pose = draw(st.one_of(valid_poses(), valid_poses(x=FAR)))
    offset = draw(st.one_of(FUTURE, PAST, st.floats(-BUFFER_SPAN + 1.0, -0.5)))
    return OddPose(pose, Stamp("offset", offset, draw(st.integers(1, GRID_NS // 2 - 1))))


@st.composite
def odd_scans(draw: st.DrawFn) -> OddScan:
    offset = draw(st.one_of(FUTURE, st.floats(-1e6, -(1e3 + 2.0)), st.sampled_from((-1.7e9, -3e9))))
    return OddScan(draw(valid_scans()), Stamp("offset", offset, draw(st.integers(1, GRID_NS // 2 - 1))))


def events() -> st.SearchStrategy[Event]:
    """One event; valid pairs are about a third of them."""
    return st.one_of(
        st.builds(Pair, valid_poses(), valid_scans()),
        st.builds(Pair, valid_poses(), valid_scans()),
        bad_scans(),
        bad_poses(),
        odd_poses(),
        odd_scans(),
        st.builds(FarPair, valid_poses(x=FAR), valid_scans()),
        st.builds(Advance, st.sampled_from((0.2, 0.6, 1.5))),
    )


# -- building messages ----------------------------------------------------------------
def namespace_scan(scan: Scan, nanoseconds: int) -> Any:
    """A duck-typed LaserScan, as the rosbags reader gives (ranges: a float32 ndarray)."""
    return SimpleNamespace(header=header(stamp_ns(nanoseconds), "laser"), **vars(scan))


def namespace_pose(pose: Pose, nanoseconds: int) -> Any:
    """A duck-typed PoseStamped of ``pose``'s fields."""
    geometry = geometry_pose(pose.x, pose.y, pose.z, (pose.qx, pose.qy, pose.qz, pose.qw))
    return SimpleNamespace(header=header(stamp_ns(nanoseconds), pose.frame), pose=geometry)


# -- running a stream -----------------------------------------------------------------
def fingerprint(mapper: OnlineMapper) -> tuple[Any, ...]:
    """The grid's window and a CRC of every layer: equal means (all but surely) bit-for-bit."""
    return (mapper.grid.box, *(zlib.crc32(layer) for layer in mapper.grid.layers.values()))


@dataclass
class Outcome:
    """What the stream did: messages sent and valid scans that reached the map."""

    messages: int = 0
    pairs: int = 0


class StreamRunner:
    """Sends a stream's messages with ``send(topic, msg, now)`` to the pipeline under test
    (``under_test``) and its valid pairs to ``reference`` too, checking after every message
    that nothing but a valid pair changed the map. ``clock()`` is the stream's time (ns),
    ``advance(seconds)`` lets time pass; ``build_scan`` / ``build_pose`` make messages."""

    def __init__(
        self,
        send: Callable[[str, Any, float], None],
        under_test: ScanPipeline,
        reference: ScanPipeline,
        clock: Callable[[], int],
        advance: Callable[[float], None],
        build_scan: Callable[[Scan, int], Any] = namespace_scan,
        build_pose: Callable[[Pose, int], Any] = namespace_pose,
    ):
        self.send = send
        self.under_test = under_test
        self.reference = reference
        self.clock = clock
        self.advance = advance
        self.build_scan = build_scan
        self.build_pose = build_pose
        self.newest_ns = 0
        self.last_grid_ns = 0
        self.outcome = Outcome()

    def run(self, stream: list[Event]) -> None:
        build_scan, build_pose = self.build_scan, self.build_pose
        for event in stream:
            if isinstance(event, Advance):
                self.advance(event.seconds)
                continue
            if isinstance(event, Pair | FarPair):
                stamp = self.grid_stamp()
                self.message("pose", build_pose(event.pose, stamp), valid=isinstance(event, Pair))
                self.message("scan", build_scan(event.scan, stamp), valid=isinstance(event, Pair))
                if isinstance(event, Pair):
                    self.newest_ns = stamp
                continue
            stamp = self.resolve(event.stamp)
            if isinstance(event, BadScan | OddScan):
                self.message("scan", build_scan(event.scan, stamp), valid=False)
            else:
                self.message("pose", build_pose(event.pose, stamp), valid=False)

    def grid_stamp(self) -> int:
        """A fresh stamp on the grid, at or after the clock."""
        stamp = max(self.clock(), self.last_grid_ns + GRID_NS)
        stamp = -(-stamp // GRID_NS) * GRID_NS
        self.last_grid_ns = stamp
        return stamp

    def resolve(self, stamp: Stamp) -> int:
        if stamp.kind == "zero":
            return 0
        if stamp.kind == "newest":
            return self.newest_ns or self.grid_stamp()
        return self.clock() + round(stamp.offset * 1e9) // GRID_NS * GRID_NS + stamp.odd_ns

    def message(self, topic: str, msg: Any, valid: bool) -> None:
        pipeline = self.under_test
        stats = pipeline.stats
        before = fingerprint(pipeline.mapper), stats.scans_integrated
        now = self.now()
        self.send(topic, msg, now)
        self.outcome.messages += 1
        if valid:
            reference = self.reference
            (reference.add_scan_msg if topic == "scan" else reference.add_pose_msg)(msg, now)
            self.outcome.pairs += topic == "scan"
        elif stats.scans_integrated == before[1]:
            assert fingerprint(pipeline.mapper) == before[0], f"a rejected {topic} changed the map: {msg}"
        check_invariants(pipeline)

    def now(self) -> float:
        return self.clock() * 1e-9


def check_invariants(pipeline: ScanPipeline) -> None:
    """received = integrated + rejected + waiting; the map within max_cells and its bytes."""
    stats, grid = pipeline.stats, pipeline.mapper.grid
    rejected = sum(stats.scans_rejected.values())
    assert stats.scans_received == stats.scans_integrated + rejected + pipeline.scans_waiting
    assert grid.box.cells <= grid.max_cells and grid.nbytes <= BYTES_PER_CELL * grid.max_cells
