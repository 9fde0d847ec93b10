"""ScanPipeline with TF as the pose source: transforms in, scans placed by their frame's
chain, waiting for late transforms, every rejection counted and changing nothing."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mrf_occupancy_ros.core.config import MapperConfig
from mrf_occupancy_ros.core.mapper import OnlineMapper
from mrf_occupancy_ros.errors import Reason
from mrf_occupancy_ros.ingest.frame_tree import FrameTree
from mrf_occupancy_ros.ingest.pipeline import ScanPipeline
from mrf_occupancy_ros.ingest.pose_sync import ScanSynchronizer, TfPoses
from support.messages import scan_msg, stamp, tf_msg, transform

RESOLUTION = 0.1


def tf_pipeline(max_scan_wait: float = 0.5) -> ScanPipeline:
    mapper = OnlineMapper(MapperConfig(resolution=RESOLUTION))
    source = TfPoses(FrameTree(span=10.0), "map", tolerance=0.05)
    return ScanPipeline(mapper, ScanSynchronizer(source, max_scan_wait, max_waiting=5))


THREE_BEAMS = {"ranges": [1.0, 2.0, 3.0], "angle_min": -0.5, "angle_max": 0.5, "angle_increment": 0.5}


def test_a_scan_waits_for_the_transform_after_its_stamp_then_is_placed_by_the_chain():
    pipeline = tf_pipeline()
    pipeline.add_transforms_msg(tf_msg(transform(0.0, "base_link", "laser", x=0.5)), now=1.0, static=True)
    pipeline.add_transforms_msg(tf_msg(transform(1.0, "map", "base_link", x=1.0)), now=1.0, static=False)
    pipeline.add_scan_msg(scan_msg(1.5, **THREE_BEAMS), now=1.5)
    assert pipeline.scans_waiting == 1 and pipeline.stats.scans_integrated == 0
    pipeline.add_transforms_msg(tf_msg(transform(2.0, "map", "base_link", x=2.0)), now=1.6, static=False)
    assert pipeline.scans_waiting == 0 and pipeline.stats.scans_integrated == 1
    mapper = pipeline.mapper
    hit = np.argwhere(mapper.raw > 0)  # the middle beam, 2 m straight ahead of the laser at x = 2.0
    ends = {
        (
            round(mapper.origin[0] + (c + 0.5) * RESOLUTION, 2),
            round(mapper.origin[1] + (r + 0.5) * RESOLUTION, 2),
        )
        for r, c in hit
    }
    assert (4.05, 0.05) in ends
    assert pipeline.stats.transforms_received == 3 and not pipeline.stats.transforms_rejected


def test_scans_without_transforms_expire_with_their_own_reasons():
    pipeline = tf_pipeline()
    pipeline.add_transforms_msg(tf_msg(transform(1.0, "map", "base_link")), now=1.0, static=False)
    pipeline.add_transforms_msg(tf_msg(transform(0.0, "base_link", "laser")), now=1.0, static=True)
    pipeline.add_scan_msg(scan_msg(1.3, **THREE_BEAMS), now=1.3)  # base_link never moves on
    pipeline.add_scan_msg(scan_msg(1.3, frame="rear_laser", **THREE_BEAMS), now=1.3)  # not in the tree at all
    pipeline.poll(now=1.9)
    assert dict(pipeline.stats.scans_rejected) == {Reason.NO_TRANSFORM: 1, Reason.NOT_CONNECTED: 1}
    assert pipeline.mapper.shape == (0, 0)


def test_a_laser_mounted_upside_down_maps_its_mirrored_scan():
    """An upside-down laser's beam at +a points at -a in the robot's frame: its scan read
    backwards is the upright laser's."""
    upright, inverted = tf_pipeline(), tf_pipeline()
    for pipeline, roll in ((upright, 0.0), (inverted, math.pi)):
        pipeline.add_transforms_msg(
            tf_msg(transform(0.0, "base_link", "laser", x=0.3, roll=roll)), 1.0, static=True
        )
        pipeline.add_transforms_msg(
            tf_msg(transform(1.0, "map", "base_link", x=1.0, yaw=0.4)), 1.0, static=False
        )
    ranges = [1.0, 1.5, 2.0, 2.5, 3.0]
    forward = scan_msg(1.0, ranges=ranges, angle_min=-0.6, angle_max=0.6, angle_increment=0.3)
    backward = scan_msg(1.0, ranges=ranges[::-1], angle_min=-0.6, angle_max=0.6, angle_increment=0.3)
    forward.header.frame_id = backward.header.frame_id = "laser"
    upright.add_scan_msg(forward, now=1.0)
    inverted.add_scan_msg(backward, now=1.0)
    assert upright.stats.scans_integrated == inverted.stats.scans_integrated == 1
    assert upright.mapper.origin == inverted.mapper.origin
    np.testing.assert_allclose(upright.mapper.raw, inverted.mapper.raw)
    assert np.count_nonzero(upright.mapper.raw > 0) == 5


@pytest.mark.parametrize(
    ("bad", "static", "reason"),
    [
        (transform(0.0, "map", "base_link"), False, Reason.ZERO_STAMP),
        (transform(1.0, "", "base_link"), False, Reason.BAD_TRANSFORM),
        (transform(1.0, "map", "base_link", x=math.nan), False, Reason.BAD_TRANSFORM),
        (transform(1.0, "base_link", "map"), False, Reason.TF_LOOP),
        (transform(5000.0, "map", "base_link", x=9.0), False, Reason.FUTURE_TRANSFORM),
    ],
    ids=["zero stamp", "no parent", "nan", "loop", "from the future"],
)
def test_bad_transforms_are_counted_and_change_nothing(bad, static, reason):
    pipeline = tf_pipeline()
    pipeline.add_transforms_msg(tf_msg(transform(1.0, "map", "base_link", x=1.0)), now=1.0, static=False)
    before = pipeline.source.tree.lookup("map", "base_link", 1.0, 0.0)
    pipeline.add_transforms_msg(tf_msg(bad), now=1.0, static=static)
    assert dict(pipeline.stats.transforms_rejected) == {reason: 1}
    assert pipeline.source.tree.lookup("map", "base_link", 1.0, 0.0) == before
    assert len(pipeline.source.tree) == 1


def test_a_pose_message_is_not_what_a_tf_pipeline_takes():
    pipeline = tf_pipeline()
    pose = SimpleNamespace(header=SimpleNamespace(stamp=stamp(1.0), frame_id="map"), pose=None)
    pipeline.add_pose_msg(pose, now=1.0)
    assert dict(pipeline.stats.poses_rejected) == {Reason.NOT_TOPIC_POSES: 1}
