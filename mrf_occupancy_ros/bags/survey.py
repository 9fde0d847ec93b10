"""What a bag holds, read once before it is mapped: its topics, the frames and clocks of its
scans and poses, and its tree of transforms (bag_plan decides from this how to map it).

Every scan's and pose's header stamp is kept (read from the serialised bytes, not decoded),
so that the plan can count the scans each pose source places (coverage) before mapping.

Clocks: a topic's (or a transform edge's) clock offset is the median of header stamp minus
log time over its messages, in seconds. The log time is the recorder's clock, so two
inputs whose offsets differ by seconds were stamped on different clocks. Scans and poses
are sampled (the first SAMPLED of each topic); every transform is read.
"""

from __future__ import annotations

import array
import statistics
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import Rejected
from ..ingest.frame_tree import FrameTree, Rigid
from ..ingest.messages import POSE_TYPES, TransformFields, TransformSample, frame_id, transform_sample
from .reader import BagReader
from .typestore import LASER_SCAN, NS, TF_STATIC_TOPIC, TF_TOPIC, TF_TYPES

SAMPLED = 50
"""Scans and poses read per topic for their frames and clock."""
CONSTANT_TOLERANCE = 1e-9
"""Largest change (m, or quaternion component) of a transform that never changes."""


@dataclass(frozen=True)
class StreamSurvey:
    """A scan or pose topic: its type, message count, the frames and clock offset (s) of its
    sampled messages (None when every sampled stamp was zero), and every message's header
    stamp (ns, log-time order)."""

    topic: str
    msgtype: str
    count: int
    frames: tuple[str, ...]
    child_frames: tuple[str, ...]
    offset: float | None
    stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), compare=False)


@dataclass
class EdgeSurvey:
    """The transforms of one child frame in its parent over the whole bag: for a dynamic
    edge every sample (log time and stamp in ns, translation and rotation), kept so that the
    mapping pass need not read /tf again."""

    parent: str
    child: str
    static: bool
    count: int = 0
    first: Rigid | None = None
    constant: bool = True
    log_ns: array.array = field(default_factory=lambda: array.array("q"))
    stamps_ns: array.array = field(default_factory=lambda: array.array("q"))
    values: array.array = field(default_factory=lambda: array.array("d"))

    @property
    def offset(self) -> float | None:
        """Median stamp minus log time (s) of a dynamic edge's nonzero stamps, None for a
        static one."""
        offsets = [s - t for s, t in zip(self.stamps_ns, self.log_ns, strict=True) if s > 0]
        return statistics.median(offsets) / NS if offsets else None

    def add(self, sample: TransformSample, log_ns: int) -> None:
        self.count += 1
        value = sample.value
        if self.first is None:
            self.first = value
        elif self.constant and value != self.first:  # most republished fixed joints are equal
            a = self.first
            pairs = zip(a.translation + a.rotation, value.translation + value.rotation, strict=True)
            self.constant = max(abs(x - y) for x, y in pairs) <= CONSTANT_TOLERANCE
        if not self.static:
            self.log_ns.append(log_ns)
            self.stamps_ns.append(sample.stamp_ns)
            self.values.extend(value.translation + value.rotation)

    def samples(self, shift_ns: int = 0) -> Iterator[tuple[int, TransformSample]]:
        """(log time ns, sample) of a dynamic edge, stamps moved by ``shift_ns``."""
        for k, (log_ns, stamp_ns) in enumerate(zip(self.log_ns, self.stamps_ns, strict=True)):
            v = self.values[7 * k : 7 * k + 7]
            value = Rigid((v[0], v[1], v[2]), (v[3], v[4], v[5], v[6]))
            yield log_ns, TransformSample(self.parent, self.child, stamp_ns + shift_ns, value)


@dataclass
class BagSurvey:
    """Topics, scan and pose streams, and transform edges (by child frame) of one bag."""

    path: Path
    topics: dict[str, str]
    message_counts: dict[str, int]
    scans: dict[str, StreamSurvey]
    poses: dict[str, StreamSurvey]
    edges: dict[str, EdgeSurvey]
    tf_topics: tuple[str, ...]
    start_ns: int
    end_ns: int = 0

    def structure(self) -> FrameTree:
        """The frame tree's shape (every edge as a timeless identity), for chains and roots."""
        tree = FrameTree()
        for edge in self.edges.values():
            tree.set_transform(edge.parent, edge.child, 0.0, Rigid(), static=True)
        return tree

    def timeless(self) -> list[TransformSample]:
        """The transforms valid at any time: /tf_static, and /tf edges that never change
        (ROS 1's robot_state_publisher republishes fixed joints on /tf, stamped ahead)."""
        return [
            TransformSample(e.parent, e.child, 0, e.first)
            for e in self.edges.values()
            if e.first is not None and (e.static or e.constant)
        ]


def survey_bag(path: Path) -> BagSurvey:
    """Read the bag's topics, sampled scans and poses, and every transform; raises BagError."""
    with BagReader(path) as reader:
        topics = reader.topics
        scan_topics = [t for t, kind in topics.items() if kind == LASER_SCAN]
        pose_topics = [t for t, kind in topics.items() if kind in POSE_TYPES]
        tf_topics = tuple(t for t in (TF_TOPIC, TF_STATIC_TOPIC) if topics.get(t) in TF_TYPES)
        samples: dict[str, list[tuple[int, object]]] = {t: [] for t in scan_topics + pose_topics}
        stamps = {t: array.array("q") for t in samples}
        edges: dict[str, EdgeSurvey] = {}
        for topic, log_ns, raw in reader.raw_messages([*scan_topics, *pose_topics, *tf_topics]):
            if topic in tf_topics:
                _add_transforms(
                    edges, reader.transforms(raw, topics[topic]), log_ns, topic == TF_STATIC_TOPIC
                )
                continue
            stamps[topic].append(reader.stamp_ns(raw))
            if len(samples[topic]) < SAMPLED:
                samples[topic].append((log_ns, reader.decode(raw, topics[topic])))
        counts = {t: reader.message_count([t]) for t in topics}
        streams = {
            t: _stream(t, topics[t], counts[t], samples[t], np.array(stamps[t], np.int64)) for t in samples
        }
        return BagSurvey(
            path=path,
            topics=topics,
            message_counts=counts,
            scans={t: streams[t] for t in scan_topics},
            poses={t: streams[t] for t in pose_topics},
            edges=edges,
            tf_topics=tf_topics,
            start_ns=reader.start_ns,
            end_ns=reader.end_ns,
        )


def _add_transforms(
    edges: dict[str, EdgeSurvey], transforms: list[TransformFields], log_ns: int, static: bool
) -> None:
    for transform in transforms:
        try:
            sample = transform_sample(*transform, static)
        except Rejected:
            continue  # the mapping pass counts it
        edge = edges.get(sample.child)
        if edge is None or edge.parent != sample.parent or edge.static != static:
            edge = edges[sample.child] = EdgeSurvey(sample.parent, sample.child, static)
        edge.add(sample, log_ns)


def _stream(
    topic: str, msgtype: str, count: int, sampled: list[tuple[int, object]], stamps_ns: np.ndarray
) -> StreamSurvey:
    frames: dict[str, None] = {}
    children: dict[str, None] = {}
    offsets = []
    for log_ns, message in sampled:
        header = message.header  # type: ignore[attr-defined]
        frames[frame_id(message)] = None
        child = getattr(message, "child_frame_id", None)
        if child is not None:
            children[str(child).lstrip("/")] = None
        stamp_ns = int(header.stamp.sec) * NS + int(header.stamp.nanosec)
        if stamp_ns != 0:
            offsets.append(stamp_ns - log_ns)
    offset = statistics.median(offsets) / NS if offsets else None
    return StreamSurvey(topic, msgtype, count, tuple(frames), tuple(children), offset, stamps_ns)
