"""The frame tree: rigid transforms, chains, tf2's interpolation rules, and the projection of
a laser's pose onto the map plane (upright, upside down, tilted)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.errors import Reason
from mrf_occupancy_ros.ingest.frame_tree import FrameTree, Rigid, planar


def about_z(yaw: float, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Rigid:
    return Rigid((x, y, z), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def about_x(angle: float) -> Rigid:
    return Rigid(rotation=(math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)))


def close(a: Rigid, b: Rigid, tol: float = 1e-12) -> bool:
    sign = 1.0 if np.dot(a.rotation, b.rotation) >= 0 else -1.0  # q and -q are one rotation
    return bool(
        np.allclose(a.translation, b.translation, atol=tol)
        and np.allclose(a.rotation, sign * np.array(b.rotation), atol=tol)
    )


def test_planar_transforms_compose_like_poses():
    rng = np.random.default_rng(2)
    for _ in range(50):
        a, b = (Pose2D(*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi)) for _ in range(2))
        composed = planar(about_z(a.yaw, a.x, a.y).compose(about_z(b.yaw, b.x, b.y)))
        expected = a.compose(b)
        pose, mirrored = composed
        assert not mirrored
        assert (pose.x, pose.y) == pytest.approx((expected.x, expected.y), abs=1e-12)
        assert math.remainder(pose.yaw - expected.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_a_transform_and_its_inverse_cancel():
    t = Rigid(
        (1.0, -2.0, 0.5), tuple(np.array([0.1, 0.7, -0.2, 0.6]) / np.linalg.norm([0.1, 0.7, -0.2, 0.6]))
    )
    assert close(t.compose(t.inverse()), Rigid())
    assert close(t.inverse().compose(t), Rigid())
    assert t.rotate((1.0, 0.0, 0.0)) == pytest.approx(
        t.compose(Rigid((1.0, 0.0, 0.0))).translation - np.array(t.translation)
    )


def test_interpolation_is_linear_in_translation_and_slerp_in_rotation():
    a, b = about_z(0.0, 0.0, 0.0), about_z(math.pi / 2, 2.0, 4.0)
    middle = a.interpolate(b, 0.25)
    assert middle.translation == pytest.approx((0.5, 1.0, 0.0))
    assert close(middle, about_z(math.pi / 8, 0.5, 1.0))
    assert close(about_z(3.0).interpolate(about_z(-3.0), 0.5), about_z(math.pi))  # the short way round


def robot_tree() -> FrameTree:
    """map -> odom (a correction at 1 s and 3 s), odom -> base_link at 1.0, 1.5, 2.0 s, and a
    static base_link -> laser."""
    tree = FrameTree(span=30.0)
    for t in (1.0, 3.0):
        assert tree.set_transform("map", "odom", t, about_z(0.0, 1.0, 0.0), static=False)
    for t, x in ((1.0, 0.0), (1.5, 1.0), (2.0, 2.0)):
        assert tree.set_transform("odom", "base_link", t, about_z(0.0, x, 0.0), static=False)
    assert tree.set_transform("base_link", "laser", 0.0, about_z(math.pi, 0.2, 0.0), static=True)
    return tree


def test_a_chain_is_composed_from_the_fixed_frame_down_and_up():
    tree = robot_tree()
    assert tree.chain("map", "laser") == ["map", "odom", "base_link", "laser"]
    assert tree.chain("laser", "odom") == ["laser", "base_link", "odom"]
    assert tree.root("laser") == "map" and "laser" in tree and "nowhere" not in tree
    laser = tree.lookup("map", "laser", 1.25, tolerance=0.1)
    assert close(laser, about_z(math.pi, 1.0 + 0.5 + 0.2, 0.0))
    odom_in_laser = tree.lookup("laser", "odom", 1.25, tolerance=0.1)
    assert close(odom_in_laser, laser.compose(Rigid()).inverse().compose(about_z(0.0, 1.0, 0.0)))
    assert len(tree) == 6 and tree.duration == 2.0
    assert tree.edges == {"odom": ("map", False), "base_link": ("odom", False), "laser": ("base_link", True)}


def test_lookups_follow_tf2s_rules():
    tree = robot_tree()
    assert tree.lookup("map", "elsewhere", 1.5, 0.1) == Reason.NOT_CONNECTED
    assert tree.covers("map", "laser", 2.0)
    assert not tree.covers("map", "laser", 2.2)  # odom -> base_link's newest is 2.0: a scan would wait
    assert tree.lookup("odom", "laser", 2.05, tolerance=0.1) == tree.lookup("odom", "laser", 2.0, 0.1)
    assert tree.lookup("odom", "laser", 2.2, tolerance=0.1) == Reason.NO_TRANSFORM
    assert tree.lookup("odom", "laser", 0.8, tolerance=0.1) == Reason.TF_TOO_OLD
    exact = tree.lookup("odom", "base_link", 1.5, tolerance=0.0)
    assert close(exact, about_z(0.0, 1.0, 0.0))
    # a gap between samples is interpolated whatever its length, as tf2 does
    assert close(tree.lookup("map", "odom", 2.5, 0.0), about_z(0.0, 1.0, 0.0))


def test_loops_are_refused_and_a_new_parent_starts_a_new_edge():
    tree = robot_tree()
    assert not tree.set_transform("laser", "map", 1.0, Rigid(), static=False)
    assert not tree.set_transform("base_link", "base_link", 1.0, Rigid(), static=False)
    assert tree.set_transform("world", "odom", 1.0, about_z(0.0, 5.0), static=True)
    assert tree.chain("map", "laser") is None and tree.root("laser") == "world"
    assert close(tree.lookup("world", "odom", 123.0, 0.0), about_z(0.0, 5.0))


def test_a_path_kept_from_a_lookup_follows_every_change_of_the_tree():
    """Paths are kept between lookups: a new edge, a re-parented frame and clear() must
    each give the lookups the tree as it is now, never a path found before."""
    tree = FrameTree()
    tree.set_transform("odom", "base", 0.0, about_z(0.0, x=1.0), static=True)
    assert tree.lookup("map", "base", 0.0, 0.1) == Reason.NOT_CONNECTED  # kept: not connected
    assert not tree.covers("map", "base", 0.0)
    tree.set_transform("map", "odom", 0.0, about_z(0.0, x=10.0), static=True)
    assert close(tree.lookup("map", "base", 0.0, 0.1), about_z(0.0, x=11.0))
    assert tree.covers("map", "base", 5.0)
    tree.set_transform("map", "base", 0.0, about_z(0.0, x=3.0), static=True)  # base re-parented
    assert close(tree.lookup("map", "base", 0.0, 0.1), about_z(0.0, x=3.0))
    assert close(tree.lookup("odom", "base", 0.0, 0.1), about_z(0.0, x=-7.0))  # odom <- map -> base
    tree.set_transform("map", "base", 0.0, about_z(0.0, x=3.0), static=False)  # static to dynamic
    assert not tree.covers("map", "base", 5.0) and tree.covers("map", "base", 0.0)
    tree.clear()
    assert tree.lookup("map", "base", 0.0, 0.1) == Reason.NOT_CONNECTED


def test_an_edge_keeps_its_span_and_restarts_when_its_clock_jumps_back():
    tree = FrameTree(span=2.0, capacity=100)
    for k in range(50):
        tree.set_transform("odom", "base_link", 100.0 + 0.1 * k, about_z(0.0, float(k)), static=False)
    assert tree.duration == pytest.approx(2.0)
    assert tree.lookup("odom", "base_link", 102.0, 0.05) == Reason.TF_TOO_OLD
    tree.set_transform("odom", "base_link", 1.0, about_z(0.0, -1.0), static=False)  # the bag looped
    assert len(tree) == 1 and close(tree.lookup("odom", "base_link", 1.0, 0.0), about_z(0.0, -1.0))


def test_a_laser_upside_down_is_mirrored_and_a_tilted_one_refused():
    pose, mirrored = planar(about_z(0.3, 1.0, 2.0).compose(about_x(math.pi)))
    assert mirrored and (pose.x, pose.y, pose.yaw) == pytest.approx((1.0, 2.0, 0.3))
    pose, mirrored = planar(about_z(0.3).compose(about_x(0.09)))
    assert not mirrored and pose.yaw == pytest.approx(0.3)
    assert planar(about_z(0.3).compose(about_x(0.11))) == Reason.NOT_LEVEL
    assert planar(about_x(math.pi / 2)) == Reason.NOT_LEVEL
