"""What places a bag's scans, chosen by coverage: every pose source that could (the TF
chain from each candidate fixed frame, each pose topic in one) is scored by the scans it
places (coverage.py: stamps only, before mapping), and the plan takes the one placing most.

- Candidate fixed frames: the one asked for, else the preferred one (``map``), ``odom``,
  then the roots of the scans' frame tree. From each: the TF chain to every scan frame,
  or, when no scan frame is in any transform, to the base (then mounted at laser_x/y/yaw);
  and each pose topic in that frame (the laser mount from TF when the tree links the base
  to the scans, else laser_x/y/yaw). A pose topic asked for is used as it is.
- The choice: candidates placing at least CLOSE_SHARE of the most placed are close; of
  them the earliest fixed frame wins (``map`` before ``odom`` only between candidates that
  place about as many: a localiser started late still gives ``map``), and in that frame
  the one placing most (TF before a topic on a tie). A pose topic placing less than
  MIN_TOPIC_SHARE of the scans (a navigation goal) is no candidate while anything else is.
  A close candidate placing more is said in the plan line, with the option that picks it;
  a better-placed frame passed over on coverage, in a note.
- Clocks: a TF chain with a moving edge stamped on another clock (CLOCK_SKEW_LIMIT) is
  passed over (said in a note) unless nothing else is left or its fixed frame was asked
  for; then the edge's stamps are shifted onto the scans' clock, and a pose topic's too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from itertools import pairwise

import numpy as np

from ..errors import ReplayError
from ..ingest.diagnosis import InputSpan
from ..ingest.frame_tree import FrameTree
from ..ingest.messages import POSE_TYPES, TransformSample
from .coverage import ScanTimes, input_span
from .survey import BagSurvey, StreamSurvey
from .typestore import NS

CLOCK_SKEW_LIMIT = 2.0
"""Seconds between two inputs' clock offsets beyond which they are on different clocks
(more than tf's usual future-dating of 0.1 - 1 s, or a recorder's latency)."""
PREFERRED_POSE_TOPICS = ("/pose", "/odom")
"""Pose topics tried first, in this order, among those in a fixed frame (ties)."""
CLOSE_SHARE = 0.8
"""Candidates placing at least this share of the best one's scans are about as good."""
MIN_TOPIC_SHARE = 0.1
"""A pose topic placing fewer than this share of the scans wins only when alone."""


@dataclass(frozen=True)
class PlanOptions:
    """What the user asked for (None or empty means detect it), and the parameters the
    coverage and the assumed laser mount depend on (s, s; m, m, rad)."""

    scan_topics: tuple[str, ...] = ()
    pose_topic: str | None = None
    fixed_frame: str | None = None
    preferred_fixed_frame: str = "map"
    base_frame: str = "base_link"
    truth_topic: str = "/ground_truth"
    pose_tolerance: float = 0.1
    pose_buffer_span: float = 30.0
    laser_mount: tuple[float, float, float] = (0.0, 0.0, 0.0)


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
    remarks: tuple[str, ...] = ()
    placed: int = 0
    inputs: tuple[InputSpan, ...] = ()
    alternative: str = ""
    candidates: tuple[tuple[str, int], ...] = ()
    skewed: dict[str, tuple[str, float]] = field(default_factory=dict)

    def noted(self, *notes: str) -> PoseChoice:
        """The same choice with ``notes`` said before its own."""
        return replace(self, notes=(*notes, *self.notes))

    @property
    def pick(self) -> str:
        """The option that picks this choice."""
        return f"--pose-topic {self.pose_topic}" if self.pose_topic else f"--fixed-frame {self.fixed_frame}"


def choose_poses(
    survey: BagSurvey, options: PlanOptions, frames: tuple[str, ...], reference: float, scans: ScanTimes
) -> PoseChoice:
    """The pose source of the scans in ``frames`` (see the module docstring); ``reference``
    is the scans' clock offset (s). Raises ReplayError when nothing places them."""
    tree = survey.structure()
    if options.pose_topic is not None:
        pose = _pose_topic(survey, options)
        return _topic_choice(survey, tree, options, frames, reference, pose, scans)
    roots = [tree.root(f) for f in (*frames, options.base_frame) if f in tree]
    order = list(
        dict.fromkeys(
            [options.fixed_frame] if options.fixed_frame else [options.preferred_fixed_frame, "odom", *roots]
        )
    )
    notes: list[str] = []
    fallback: PoseChoice | None = None
    candidates: list[PoseChoice] = []
    for fixed in order:
        chains = _tf_chains(tree, fixed, frames, options.base_frame)
        if chains is not None:
            choice = _tf_choice(survey, fixed, chains, frames, options, reference, scans)
            if not choice.skewed or options.fixed_frame:
                candidates.append(choice)
            else:
                them = "them" if len(choice.skewed) > 1 else "it"
                notes.append(
                    f"{_skew_text(choice.skewed)}: not mapping in {fixed} "
                    f"(--fixed-frame {fixed} shifts {them} onto the scans' clock)"
                )
                fallback = fallback or choice
        for pose in _pose_topics_in(survey, fixed):
            candidates.append(_topic_choice(survey, tree, options, frames, reference, pose, scans))
    if candidates:
        return _best(candidates, order, scans.stamps_ns.size).noted(*notes)
    if fallback is not None:
        return fallback.noted(*notes, "nothing else places the scans: shifted onto the scans' clock")
    raise ReplayError(_no_pose_source(survey, order, frames))


def _best(candidates: list[PoseChoice], order: list[str], scan_count: int) -> PoseChoice:
    """The candidate to map with (module docstring), with what it beat said."""
    dense = [c for c in candidates if c.pose_topic is None or c.placed >= MIN_TOPIC_SHARE * scan_count]
    pool = dense or candidates
    most = max(c.placed for c in pool)
    close = [c for c in pool if c.placed >= CLOSE_SHARE * most]
    frame = next(f for f in order if any(c.fixed_frame == f for c in close))
    winner = max((c for c in close if c.fixed_frame == frame), key=lambda c: c.placed)
    remarks, alternative = list(winner.remarks), ""
    better = max(close, key=lambda c: c.placed)
    if better.placed > winner.placed:
        remarks.append(
            f"{better.fixed_frame} would place {better.placed - winner.placed} more scans ({better.pick})"
        )
        alternative = f"{better.pick} places {better.placed}"
    notes = []
    for earlier in order[: order.index(frame)]:
        passed = [c for c in candidates if c.fixed_frame == earlier]
        if passed:
            best = max(passed, key=lambda c: c.placed)
            source = best.pose_topic or best.pose_source
            notes.append(
                f"not mapping in {earlier}: {source} places {best.placed} of {scan_count} scans, "
                f"{winner.pose_topic or winner.pose_source} {winner.placed} ({best.pick} maps with it)"
            )
    scores = tuple((c.pose_source, c.placed) for c in candidates)
    chosen = replace(winner, remarks=tuple(remarks), alternative=alternative, candidates=scores)
    return chosen.noted(*notes)


def _skew(offset: float | None, reference: float) -> float:
    """Seconds to add to an input's stamps to put them on the scans' clock (0 if near)."""
    if offset is None or abs(reference - offset) <= CLOCK_SKEW_LIMIT:
        return 0.0
    return reference - offset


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


def _mount_remark(frames: tuple[str, ...], base: str, options: PlanOptions) -> str:
    """What is assumed of a laser that no transform mounts."""
    x, y, yaw = options.laser_mount
    laser = ", ".join(f for f in frames if f) or "(no frame id)"
    return f"{laser} in no transform: mounted on {base} at laser_x/y/yaw {x:g} m, {y:g} m, {yaw:g} rad"


def _placed(
    survey: BagSurvey, children: set[str], shifts_ns: dict[str, int], scans: ScanTimes
) -> tuple[np.ndarray, tuple[InputSpan, ...]]:
    """Which scans the moving edges of ``children`` place together, and those edges' spans."""
    placed, spans = scans.everywhere(), []
    for child in sorted(children):
        edge = survey.edges[child]
        stamps = np.array(edge.stamps_ns, dtype=np.int64) + shifts_ns.get(child, 0)
        placed &= scans.by_edge(stamps)
        spans.append(input_span(f"{edge.parent} -> {child}", stamps))
    return placed, tuple(spans)


def _tf_choice(
    survey: BagSurvey,
    fixed: str,
    chains: dict[str, list[str]],
    frames: tuple[str, ...],
    options: PlanOptions,
    reference: float,
    scans: ScanTimes,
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
    chain = chains[""] if via_base else (chains[frames[0]] if frames else [])
    source = "tf: " + " -> ".join(chain) + (" + laser_x/y/yaw" if via_base else "")
    shifted = skewed and options.fixed_frame
    placed, inputs = _placed(survey, dynamic, shifts, scans)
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
        remarks=(_mount_remark(frames, options.base_frame, options),) if via_base else (),
        placed=int(placed.sum()),
        inputs=inputs,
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


def _listing(topics: list[str] | dict[str, str]) -> str:
    return ", ".join(sorted(topics)) or "none"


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


def _pose_topics_in(survey: BagSurvey, fixed: str) -> list[StreamSurvey]:
    """The pose topics whose poses are all in ``fixed``, PREFERRED_POSE_TOPICS first."""
    ordered = [*(t for t in PREFERRED_POSE_TOPICS if t in survey.poses), *sorted(survey.poses)]
    return [survey.poses[t] for t in dict.fromkeys(ordered) if survey.poses[t].frames == (fixed,)]


def _topic_choice(
    survey: BagSurvey,
    tree: FrameTree,
    options: PlanOptions,
    frames: tuple[str, ...],
    reference: float,
    pose: StreamSurvey,
    scans: ScanTimes,
) -> PoseChoice:
    named = pose.frames[0] if pose.frames and pose.frames[0] else None  # an unnamed frame names none
    fixed = options.fixed_frame or named or options.preferred_fixed_frame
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
    stamps = pose.stamps_ns + round(shift * NS)
    placed, mount_inputs = _placed(survey, moving, {}, scans)
    unmounted = survey.edges and not any(f in tree for f in frames)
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
        remarks=(_mount_remark(frames, base, options),) if unmounted else (),
        placed=int((placed & scans.by_poses(stamps)).sum()),
        inputs=(input_span(pose.topic, stamps), *mount_inputs),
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
