"""The planner over random frame trees: no input ends in anything but a plan or a one-line
ReplayError. Trees with missing, cyclic and disconnected edges, several roots, the scans'
frame absent from the tree or equal to the fixed frame; random stamps of scans, poses and
transforms; random options. Built as surveys, without bags, so hundreds run in seconds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrf_occupancy_ros.bags.plan import BagPlan, PlanOptions, plan_from_survey
from mrf_occupancy_ros.bags.survey import BagSurvey, EdgeSurvey, StreamSurvey
from mrf_occupancy_ros.errors import ReplayError
from mrf_occupancy_ros.ingest.frame_tree import Rigid
from mrf_occupancy_ros.ingest.messages import POSE_TYPES, TransformSample
from support.examples import DERANDOMIZE, examples

FRAMES = ("map", "odom", "base_link", "base_footprint", "laser", "laser_rear", "world", "")
SCAN_TYPE = "sensor_msgs/msg/LaserScan"
NS = 1_000_000_000
T0_NS = 1_000 * NS

frames = st.sampled_from(FRAMES)
named = frames.filter(bool)  # a transform's frames: messages.transform_from_msg refuses an empty one
stamps = st.lists(st.integers(-2, 200).map(lambda k: T0_NS + k * NS // 10 if k >= 0 else 0), max_size=30)
offsets = st.none() | st.floats(-100.0, 100.0)


@st.composite
def surveys(draw: st.DrawFn) -> BagSurvey:
    """A survey with random scans, poses and edges (each child one parent, loops allowed;
    both frames of an edge named, as the survey keeps only transforms between named frames)."""
    edges: dict[str, EdgeSurvey] = {}
    for parent, child, static, times in draw(
        st.lists(st.tuples(named, named, st.booleans(), stamps), max_size=8)
    ):
        edge = edges[child] = EdgeSurvey(parent, child, static)
        for k, stamp in enumerate(times or [T0_NS]):
            moved = Rigid((0.01 * k * draw(st.integers(0, 1)), 0.0, 0.0))
            edge.add(TransformSample(parent, child, stamp, moved), stamp + draw(st.integers(-3, 3)) * NS)
    streams = {}
    for topic, kind in draw(
        st.lists(st.tuples(st.sampled_from(["/scan", "/scan_rear", "/pose", "/odom", "/goal"]),
                           st.sampled_from([SCAN_TYPE, *POSE_TYPES])), max_size=5, unique_by=lambda t: t[0])
    ):  # fmt: skip
        times = np.array(draw(stamps), dtype=np.int64)
        streams[topic] = StreamSurvey(
            topic, kind, times.size, tuple(draw(st.lists(frames, max_size=2, unique=True))),
            tuple(draw(st.lists(frames, max_size=1))), draw(offsets), times,
        )  # fmt: skip
    return BagSurvey(
        path=Path("fuzz.bag"),
        topics={topic: stream.msgtype for topic, stream in streams.items()},
        message_counts={topic: stream.count for topic, stream in streams.items()},
        scans={t: s for t, s in streams.items() if s.msgtype == SCAN_TYPE},
        poses={t: s for t, s in streams.items() if s.msgtype in POSE_TYPES},
        edges=edges,
        tf_topics=("/tf",),
        start_ns=T0_NS,
        end_ns=T0_NS + 20 * NS,
    )


options = st.builds(
    PlanOptions,
    scan_topics=st.sampled_from([(), ("/scan",), ("/scan", "/scan_rear")]),
    pose_topic=st.none() | st.sampled_from(["/pose", "/goal", "/missing"]),
    fixed_frame=st.none() | frames.filter(bool),
    preferred_fixed_frame=st.sampled_from(["map", "odom"]),
    base_frame=frames.filter(bool),
    pose_tolerance=st.sampled_from([0.0, 0.1, 5.0]),
    pose_buffer_span=st.sampled_from([0.1, 30.0]),
)


@settings(
    max_examples=examples(150, 1000),
    deadline=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(surveys(), options)
def test_any_frame_tree_gives_a_plan_or_one_line(survey, asked):
    try:
        plan = plan_from_survey(survey, asked)
    except ReplayError as error:
        assert "\n" not in str(error) and str(error).startswith("fuzz.bag")
        return
    assert isinstance(plan, BagPlan) and "\n" not in plan.summary()
    assert 0 <= plan.placed <= plan.scan_count
    assert plan.fixed_frame and all(placed <= plan.scan_count for _, placed in plan.candidates)
