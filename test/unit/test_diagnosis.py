"""The one-line diagnosis of a map missing scans, from the counters and the pose inputs,
as the node gets it from its pose source (ingest.diagnosis)."""

from __future__ import annotations

from collections import Counter

from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.ingest.diagnosis import InputSpan, diagnose, source_inputs
from mrf_occupancy_ros.ingest.frame_tree import FrameTree, Rigid
from mrf_occupancy_ros.ingest.pipeline import PipelineStats
from mrf_occupancy_ros.ingest.pose_sync import TfPoses, TopicPoses


def stats(integrated: int, **rejected: int) -> PipelineStats:
    received = integrated + sum(rejected.values())
    return PipelineStats(
        scans_received=received, scans_integrated=integrated, scans_rejected=Counter(rejected),
        first_scan_stamp=100.0, last_scan_stamp=100.0 + 0.1 * (received - 1),
    )  # fmt: skip


def test_nothing_is_said_while_90_percent_are_integrated():
    assert diagnose(stats(90, no_pose_within_tolerance=10), [], 0.1) is None
    assert diagnose(PipelineStats(), [], 0.1) is None


def test_a_sparse_pose_topic_is_named_with_its_rate_against_the_scans():
    poses = TopicPoses(tolerance=0.1)
    for t in (110.0, 130.0):
        poses.add(t, Pose2D(0.0, 0.0, 0.0))
    (span,) = source_inputs(poses, "/pose_goal")
    assert span == InputSpan("/pose_goal", 2, 110.0, 130.0)
    line = diagnose(stats(4, no_pose_within_tolerance=1021, scan_older_than_pose_buffer=3), [span], 0.1)
    assert line == (
        "4/1028 scans integrated: no_pose_within_tolerance 1021 (/pose_goal: 2 over 20.0 s (0.05 Hz) against "
        "scans: 1028 over 102.7 s (10 Hz): no poses within pose_tolerance 0.1 s; a denser pose source, or a "
        "larger pose_tolerance), scan_older_than_pose_buffer 3 (/pose_goal starts 10.0 s after the first "
        "scan)"
    )


def test_a_late_edge_of_the_tree_is_named_with_the_option_that_maps_more():
    tree = FrameTree()
    tree.set_transform("base_link", "laser", 0.0, Rigid(), static=True)
    for k in range(100):
        tree.set_transform("odom", "base_link", 100.0 + 0.1 * k, Rigid(), static=False)
    for k in range(10):
        tree.set_transform("map", "odom", 112.0 + k, Rigid(), static=False)
    spans = source_inputs(TfPoses(tree, "map"))
    assert [span.name for span in spans] == ["odom -> base_link", "map -> odom"]
    line = diagnose(stats(70, tf_not_connected=30), spans, 0.1, "--fixed-frame odom places 100")
    assert line == (
        "70/100 scans integrated: tf_not_connected 30 (map -> odom starts 12.0 s after the first scan); "
        "--fixed-frame odom places 100"
    )
