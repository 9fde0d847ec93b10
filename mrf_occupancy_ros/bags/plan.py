"""How to map a bag: its scan topics, pose source, fixed frame and clocks, chosen from what
it holds (bag_survey) and what the user asked for, each choice with a one-line reason.

- Scans: the topics asked for, else the bag's only LaserScan topic, else ``/scan`` among
  several; otherwise the user must choose.
- Poses and the fixed frame: for each candidate fixed frame in turn (the one asked for,
  else ``map``, then ``odom``, then the root of the scans' frame tree), the TF chain from
  it to every scan frame if the tree has one, else a pose topic in that frame (the laser
  mounting then from TF when the tree links the base to the scans, else laser_x/y/yaw).
  A pose topic asked for is used as it is, in its own frame.
- Clocks: an input whose clock offset (bag_survey) differs from the scans' by more than
  CLOCK_SKEW_LIMIT was stamped on another clock. A TF chain with such an edge is passed
  over for the next candidate (said in a note); where none is left, or the user chose that
  fixed frame, the edge's stamps are shifted onto the scans' clock, and a pose topic's
  too. The replay clock is the bag's log time plus the scans' offset, so a robot whose
  stamps are hours from the recorder's is replayed on its own clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from itertools import pairwise
from pathlib import Path

from ..errors import ReplayError
from ..ingest.frame_tree import FrameTree
from ..ingest.messages import POSE_TYPES, TransformSample
from .survey import BagSurvey, StreamSurvey, survey_bag
from .typestore import NS, OCCUPANCY_GRID

CLOCK_SKEW_LIMIT = 2.0
"""Seconds between two inputs' clock offsets beyond which they are on different clocks
(more than tf's usual future-dating of 0.1 - 1 s, or a recorder's latency)."""
PREFERRED_POSE_TOPICS = ("/pose", "/odom")
"""Pose topics tried first, in this order, among those in the fixed frame."""


@dataclass(frozen=True)
class PlanOptions:
    """What the user asked for; None or empty means detect it."""

    scan_topics: tuple[str, ...] = ()
    pose_topic: str | None = None
    fixed_frame: str | None = None
    preferred_fixed_frame: str = "map"
    base_frame: str = "base_link"
    truth_topic: str = "/ground_truth"


@dataclass(frozen=True)
class PoseChoice:
    """What places a bag's scans (the BagPlan fields of that name); ``skewed`` names the
    moving edges of a TF chain on another clock, with their child frame and shift (s)."""

    pose_topic: str | None
    pose_type: str | None
    fixed_frame: str
    base_frame: str | None
    pose_source: str
    timeless: tuple[TransformSample, ...] = ()
    transforms: tuple[tuple[int, TransformSample], ...] = ()
    clock_shifts_ns: dict[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    skewed: dict[str, tuple[str, float]] = field(default_factory=dict)

    def noted(self, *notes: str) -> PoseChoice:
        """The same choice with ``notes`` said before its own."""
        return replace(self, notes=(*notes, *self.notes))


@dataclass(frozen=True)
class BagPlan:
    """A bag checked for replay: what to read and how to place its scans.

    ``pose_topic`` None means TF places the scans (through ``base_frame`` and the laser_x /
    laser_y / laser_yaw mounting when ``base_frame`` is set); with a pose topic,
    ``base_frame`` set means TF gives the mounting from it to the scans. ``timeless`` are
    transforms valid at any time, fed before the first message; ``transforms`` the /tf
    samples of the moving edges used, as (log time ns, sample) in log-time order, already
    shifted onto the scans' clock; ``clock_shifts_ns`` what was added to the stamps of a
    child frame's transforms (key: the frame) or is added to the pose topic's (key: the
    topic)."""

    path: Path
    scan_topics: tuple[str, ...]
    scan_frames: tuple[str, ...]
    pose_topic: str | None
    pose_type: str | None
    fixed_frame: str
    base_frame: str | None
    pose_source: str
    truth_topic: str | None
    scan_count: int
    clock_offset_ns: int = 0
    timeless: tuple[TransformSample, ...] = ()
    transforms: tuple[tuple[int, TransformSample], ...] = ()
    clock_shifts_ns: dict[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def scan_topic(self) -> str:
        return self.scan_topics[0]

    def summary(self) -> str:
        """The choices in one line."""
        scans = ", ".join(self.scan_topics)
        return (
            f"{self.path.name}: {self.scan_count} scans on {scans}; poses {self.pose_source}; "
            f"fixed frame {self.fixed_frame}"
        )


def plan_bag(path: Path, options: PlanOptions = PlanOptions()) -> BagPlan:
    """Survey the bag and choose how to map it; raises ReplayError or bag_io.BagError."""
    return plan_from_survey(survey_bag(path), options)


def plan_from_survey(survey: BagSurvey, options: PlanOptions) -> BagPlan:
    scans = _scan_topics(survey, options.scan_topics)
    frames = tuple(dict.fromkeys(f for s in scans for f in s.frames))
    reference = next((s.offset for s in scans if s.offset is not None), 0.0)
    truth = _truth_topic(survey, options.truth_topic)
    common = {
        "path": survey.path,
        "scan_topics": tuple(s.topic for s in scans),
        "scan_frames": frames,
        "truth_topic": truth,
        "scan_count": sum(s.count for s in scans),
        "clock_offset_ns": round(reference * NS),
    }
    choice = _pose_choice(survey, options, frames, reference)
    fields = {name: getattr(choice, name) for name in PoseChoice.__dataclass_fields__ if name != "skewed"}
    return BagPlan(**common, **fields)


def _listing(topics: list[str] | dict[str, str]) -> str:
    return ", ".join(sorted(topics)) or "none"


def _scan_topics(survey: BagSurvey, asked: tuple[str, ...]) -> list[StreamSurvey]:
    for topic in asked:
        if topic not in survey.topics:
            raise ReplayError(f"{survey.path}: no topic {topic} (topics: {_listing(survey.topics)})")
        if topic not in survey.scans:
            raise ReplayError(
                f"{survey.path}: {topic} is {survey.topics[topic]}, not sensor_msgs/msg/LaserScan"
            )
    if asked:
        return [survey.scans[t] for t in dict.fromkeys(asked)]
    if len(survey.scans) == 1:
        return list(survey.scans.values())
    if "/scan" in survey.scans:
        return [survey.scans["/scan"]]
    if not survey.scans:
        raise ReplayError(f"{survey.path}: no LaserScan topic (topics: {_listing(survey.topics)})")
    raise ReplayError(
        f"{survey.path}: {len(survey.scans)} LaserScan topics ({_listing(survey.scans)}): "
        "choose with --scan-topic"
    )


def _truth_topic(survey: BagSurvey, topic: str) -> str | None:
    if topic not in survey.topics:
        return None
    if survey.topics[topic] != OCCUPANCY_GRID:
        raise ReplayError(f"{survey.path}: {topic} is {survey.topics[topic]}, not {OCCUPANCY_GRID}")
    return topic


def _skew(offset: float | None, reference: float) -> float:
    """Seconds to add to an input's stamps to put them on the scans' clock (0 if near)."""
    if offset is None or abs(reference - offset) <= CLOCK_SKEW_LIMIT:
        return 0.0
    return reference - offset


def _pose_choice(
    survey: BagSurvey, options: PlanOptions, frames: tuple[str, ...], reference: float
) -> PoseChoice:
    tree = survey.structure()
    if options.pose_topic is not None:
        return _topic_choice(survey, tree, options, frames, reference, _pose_topic(survey, options))
    roots = [tree.root(f) for f in (*frames, options.base_frame) if f in tree]
    candidates = (
        [options.fixed_frame] if options.fixed_frame else [options.preferred_fixed_frame, "odom", *roots]
    )
    notes: list[str] = []
    fallback: PoseChoice | None = None
    for fixed in dict.fromkeys(candidates):
        chains = _tf_chains(tree, fixed, frames, options.base_frame)
        if chains is not None:
            choice = _tf_choice(survey, fixed, chains, frames, options, reference)
            if not choice.skewed or options.fixed_frame:
                return choice.noted(*notes)
            them = "them" if len(choice.skewed) > 1 else "it"
            notes.append(
                f"{_skew_text(choice.skewed)}: not mapping in {fixed} "
                f"(--fixed-frame {fixed} shifts {them} onto the scans' clock)"
            )
            fallback = fallback or choice
        pose = _pose_topic_in(survey, fixed)
        if pose is not None:
            return _topic_choice(survey, tree, options, frames, reference, pose).noted(*notes)
    if fallback is not None:
        return fallback.noted(*notes, "nothing else places the scans: shifted onto the scans' clock")
    raise ReplayError(_no_pose_source(survey, candidates, frames))


def _skew_text(skewed: dict[str, tuple[str, float]]) -> str:
    """'map -> odom is stamped 22.29 s behind the scans (another clock)'."""
    parts = [
        f"{name} is stamped {abs(shift):.2f} s {'behind' if shift > 0 else 'ahead of'} the scans"
        for name, (_, shift) in skewed.items()
    ]
    return "; ".join(parts) + " (another clock)"


def _tf_chains(
    tree: FrameTree, fixed: str, frames: tuple[str, ...], base: str
) -> dict[str, list[str]] | None:
    """The chain from ``fixed`` to each scan frame, or to ``base`` (key '') when no scan
    frame is in the tree; None if the tree does not connect them."""
    if frames and all(f in tree for f in frames):
        chains = {f: tree.chain(fixed, f) for f in frames}
        return None if any(c is None for c in chains.values()) else chains  # type: ignore[return-value]
    if base in tree and not any(f in tree for f in frames):
        chain = tree.chain(fixed, base)
        return None if chain is None else {"": chain}
    return None


def _tf_choice(
    survey: BagSurvey,
    fixed: str,
    chains: dict[str, list[str]],
    frames: tuple[str, ...],
    options: PlanOptions,
    reference: float,
) -> PoseChoice:
    timeless = survey.timeless()
    constant = {sample.child for sample in timeless}
    used = {child for chain in chains.values() for child in _children(survey, chain)}
    dynamic = used - constant
    skewed = {}
    for child in sorted(dynamic):
        edge = survey.edges[child]
        shift = _skew(edge.offset, reference)
        if shift:
            skewed[f"{edge.parent} -> {child}"] = (child, shift)
    shifts = {child: round(shift * NS) for child, shift in skewed.values()}
    via_base = "" in chains
    chain = chains.get("", chains[frames[0]] if frames else [])
    source = "tf: " + " -> ".join(chain) + (" + laser_x/y/yaw" if via_base else "")
    shifted = skewed and options.fixed_frame
    return PoseChoice(
        pose_topic=None,
        pose_type=None,
        fixed_frame=fixed,
        base_frame=options.base_frame if via_base else None,
        pose_source=source,
        timeless=tuple(timeless),
        transforms=_transforms(survey, dynamic, shifts),
        clock_shifts_ns=shifts,
        notes=(f"{_skew_text(skewed)}: shifted onto the scans' clock",) if shifted else (),
        skewed=skewed,
    )


def _transforms(
    survey: BagSurvey, children: set[str], shifts_ns: dict[str, int]
) -> tuple[tuple[int, TransformSample], ...]:
    """The samples of the edges of ``children``, shifted, in log-time order."""
    merged = [
        item for child in sorted(children) for item in survey.edges[child].samples(shifts_ns.get(child, 0))
    ]
    merged.sort(key=lambda item: item[0])
    return tuple(merged)


def _children(survey: BagSurvey, chain: list[str]) -> list[str]:
    """The child frame of each edge along a chain of frames."""
    children = []
    for a, b in pairwise(chain):
        edge = survey.edges.get(b)
        children.append(b if edge is not None and edge.parent == a else a)
    return children


def _pose_topic(survey: BagSurvey, options: PlanOptions) -> StreamSurvey:
    topic = options.pose_topic
    assert topic is not None
    if topic not in survey.topics:
        raise ReplayError(f"{survey.path}: no topic {topic} (topics: {_listing(survey.topics)})")
    if topic not in survey.poses:
        raise ReplayError(
            f"{survey.path}: {topic} is {survey.topics[topic]}, not one of {', '.join(POSE_TYPES)}"
        )
    return survey.poses[topic]


def _pose_topic_in(survey: BagSurvey, fixed: str) -> StreamSurvey | None:
    """The first pose topic (PREFERRED_POSE_TOPICS first) whose poses are all in ``fixed``."""
    ordered = [*(t for t in PREFERRED_POSE_TOPICS if t in survey.poses), *sorted(survey.poses)]
    for topic in dict.fromkeys(ordered):
        if survey.poses[topic].frames == (fixed,):
            return survey.poses[topic]
    return None


def _topic_choice(
    survey: BagSurvey,
    tree: FrameTree,
    options: PlanOptions,
    frames: tuple[str, ...],
    reference: float,
    pose: StreamSurvey,
) -> PoseChoice:
    fixed = options.fixed_frame or (pose.frames[0] if pose.frames else options.preferred_fixed_frame)
    if options.fixed_frame and pose.frames and pose.frames != (fixed,):
        raise ReplayError(f"{survey.path}: {pose.topic} is in {', '.join(pose.frames)}, not {fixed}")
    base = (
        pose.child_frames[0] if len(pose.child_frames) == 1 and pose.child_frames[0] else options.base_frame
    )
    mounts = {f: tree.chain(base, f) for f in frames if f in tree}
    mounted = bool(frames) and len(mounts) == len(frames) and all(c is not None for c in mounts.values())
    mount = f"tf: {' -> '.join(mounts[frames[0]] or [])}" if mounted else "laser_x/y/yaw"
    timeless = survey.timeless() if mounted else []
    constant = {sample.child for sample in timeless}
    moving = (
        {c for chain in mounts.values() if chain for c in _children(survey, chain)} - constant
        if mounted
        else set()
    )
    shift = _skew(pose.offset, reference)
    notes = (f"{pose.topic} is stamped {abs(shift):.2f} s {'behind' if shift > 0 else 'ahead of'} the scans "
             "(another clock): shifted onto the scans' clock",) if shift else ()  # fmt: skip
    return PoseChoice(
        pose_topic=pose.topic,
        pose_type=pose.msgtype,
        fixed_frame=fixed,
        base_frame=base if mounted else None,
        pose_source=f"topic: {pose.topic} ({pose.msgtype}) + {mount}",
        timeless=tuple(timeless),
        transforms=_transforms(survey, moving, {}),
        clock_shifts_ns={pose.topic: round(shift * NS)} if shift else {},
        notes=notes,
    )


def _no_pose_source(survey: BagSurvey, candidates: list[str], frames: tuple[str, ...]) -> str:
    tried = " or ".join(dict.fromkeys(candidates))
    poses = (
        ", ".join(f"{t} in {'/'.join(s.frames) or '?'}" for t, s in sorted(survey.poses.items())) or "none"
    )
    laser = ", ".join(frames) or "(no frame id)"
    return (
        f"{survey.path}: nothing places the scans in {tried}: TF does not link it to the laser frame "
        f"{laser}, and no pose topic is in it (pose topics: {poses}); "
        "choose with --pose-topic or --fixed-frame"
    )
