"""How to map a bag: its scan topics, pose source, fixed frame and clocks, chosen from what
it holds (bag_survey) and what the user asked for, each choice with a one-line reason.

- Scans: the topics asked for, else the bag's only LaserScan topic, else ``/scan`` among
  several; otherwise the user must choose.
- Poses and the fixed frame: the pose source placing the most scans, ``map`` preferred
  between those placing about as many (pose_choice.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ReplayError
from ..ingest.diagnosis import InputSpan
from ..ingest.messages import TransformSample
from .coverage import ScanTimes
from .pose_choice import PlanOptions, PoseChoice, choose_poses
from .survey import BagSurvey, StreamSurvey, survey_bag
from .typestore import NS, OCCUPANCY_GRID

__all__ = ["BagPlan", "PlanOptions", "plan_bag", "plan_from_survey"]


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
    topic). ``remarks`` are said in the plan line, ``placed`` is how many scans the pose
    source places by the stamps (coverage), ``inputs`` its inputs' spans, ``alternative``
    a pose source that would place more and ``candidates`` every one scored (pose_choice)."""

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
    remarks: tuple[str, ...] = ()
    placed: int = 0
    inputs: tuple[InputSpan, ...] = ()
    alternative: str = ""
    candidates: tuple[tuple[str, int], ...] = ()
    start_ns: int = 0
    end_ns: int = 0

    @property
    def scan_topic(self) -> str:
        return self.scan_topics[0]

    def summary(self) -> str:
        """The choices in one line."""
        scans = ", ".join(self.scan_topics)
        return (
            f"{self.path.name}: {self.scan_count} scans on {scans}; poses {self.pose_source}; "
            f"fixed frame {self.fixed_frame}" + "".join(f"; {remark}" for remark in self.remarks)
        )


def plan_bag(path: Path, options: PlanOptions | None = None) -> BagPlan:
    """Survey the bag and choose how to map it (default options: detect everything);
    raises ReplayError or bag_io.BagError."""
    return plan_from_survey(survey_bag(path), options or PlanOptions())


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
        "start_ns": survey.start_ns,
        "end_ns": survey.end_ns,
    }
    stamps = np.concatenate([s.stamps_ns for s in scans]) if scans else np.zeros(0, np.int64)
    times = ScanTimes.of(stamps, options.pose_tolerance, options.pose_buffer_span)
    choice = choose_poses(survey, options, frames, reference, times)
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
