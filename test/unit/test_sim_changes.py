"""Changing worlds (sim.changes): the changing room, the people corridor, ChangingWorld."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrf_occupancy_ros.evaluation.truth import World, cast_rays
from mrf_occupancy_ros.sim.changes import ChangingWorld, WorldChange, changing_room, people_corridor
from mrf_occupancy_ros.sim.lidar import ROOM_LIDAR
from mrf_occupancy_ros.sim.worlds import minimum_clearance, pacing


def by_label(world: ChangingWorld) -> dict[str, WorldChange]:
    return {change.label: change for change in world.changes}


def test_the_room_changes_exactly_its_masks_at_the_change_time():
    world, _ = changing_room(10.0, 20.0)
    base = world.base
    assert base.shape == (160, 240) and base.resolution == 0.05 and base.origin == (0.0, 0.0)
    assert base.occupied[0:2, 60].all() and not base.occupied[2, 60]  # outer walls: two cells
    assert world.change_times() == (10.0,)
    changes = by_label(world)
    counts = {label: int(change.mask.sum()) for label, change in changes.items()}
    # doorway 0.9 m x 0.1 m; box 0.6 m x 0.6 m; cabinet 1.2 m x 0.5 m, moved 1.5 m (no overlap)
    assert counts == {"door_closed": 36, "box_removed": 144, "box_moved_from": 240, "box_moved_to": 240}
    assert [changes[label].occupied for label in counts] == [True, False, False, True]
    for change in world.changes:  # each change turns cells that were the other way
        assert (base.occupied[change.mask] != change.occupied).all()
    assert world.static_at(9.999) is base and world.static_at(-1.0) is base
    after = world.static_at(10.0)
    assert np.count_nonzero(after.occupied != base.occupied) == sum(counts.values())
    for change in world.changes:
        assert (after.occupied[change.mask] == change.occupied).all()
    np.testing.assert_array_equal(world.static_at(1e6).occupied, after.occupied)
    partition = base.occupied[2:-2, 160:162]  # the partition at x = 8.0 m, two cells thick
    assert np.count_nonzero(~partition.all(axis=1)) == 18 and after.occupied[2:-2, 160:162].all()
    np.testing.assert_array_equal(world.at(15.0).occupied, after.occupied)  # no people in the room


def test_the_room_robot_paces_clear_of_everything_and_sees_every_change():
    world, trajectory = changing_room(300.0, 600.0)
    assert trajectory.duration == 600.0 and 60_001 <= trajectory.times.size <= 60_200
    for t in (0.0, 600.0):
        assert minimum_clearance(world.static_at(t), trajectory) >= 1.4
    period = 2 * 5.0 / 0.5 + 2 * math.pi  # two 5 m legs at 0.5 m/s, two half turns at 1 rad/s
    t = np.linspace(0.0, period, 40)
    np.testing.assert_allclose(trajectory.pose_at(t + 20 * period), trajectory.pose_at(t), atol=1e-9)
    speed, yaw_rate = trajectory.velocity_at(np.array([5.0, 10.0 + math.pi / 2, 15.0]))
    np.testing.assert_allclose([speed[0], speed[2], yaw_rate[1]], [0.5, 0.5, -1.0], atol=1e-6)
    x, y, yaw = trajectory.pose_at(t)
    hits = {}
    for state in ("before", "after"):
        static = world.static_at(0.0 if state == "before" else 300.0)
        hit = np.zeros(static.shape, dtype=bool)
        for pose in zip(x, y, yaw, strict=True):
            rays = cast_rays(static, pose[0], pose[1], pose[2] + ROOM_LIDAR.angles, ROOM_LIDAR.range_max)
            first = rays.first_hit[rays.first_hit >= 0]
            hit[rays.cells.y[first], rays.cells.x[first]] = True
        hits[state] = hit
    changes = by_label(world)
    seen = {
        label: int((hits["after" if c.occupied else "before"] & c.mask).sum()) for label, c in changes.items()
    }
    assert seen["door_closed"] >= 18 and seen["box_removed"] >= 24  # the door's face, two faces of the box
    assert seen["box_moved_from"] >= 24 and seen["box_moved_to"] >= 24  # the cabinet's front, both places


def test_the_room_refuses_a_change_outside_the_trajectory():
    with pytest.raises(ValueError, match="within the trajectory"):
        changing_room(20.0, 20.0)
    with pytest.raises(ValueError, match="within the trajectory"):
        changing_room(0.0, 20.0)


def test_pacing_turns_in_place_through_the_right_hand_heading():
    trajectory = pacing((0.0, 0.0), (2.0, 0.0), 30.0, speed=1.0, turn_rate=2.0)
    x, y, yaw = trajectory.pose_at(
        np.array([1.0, 2.0 + math.pi / 4, 3.0 + math.pi / 2, 4.0 + 3 * math.pi / 4])
    )
    np.testing.assert_allclose(x, [1.0, 2.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(y, 0.0, atol=1e-12)
    np.testing.assert_allclose(yaw, [0.0, -math.pi / 2, -math.pi, -math.pi / 2], atol=1e-9)
    assert trajectory.yaw.min() >= -math.pi - 1e-12 and trajectory.yaw.max() <= 1e-12


def test_people_walk_the_corridor_in_their_windows_and_inside_its_free_space():
    duration = 60.0
    world, _ = people_corridor(duration)
    base = world.base
    assert base.shape == (60, 400) and world.changes == () and len(world.walkers) == 6
    starts = np.array([walker.start for walker in world.walkers])
    ends = np.array([walker.end for walker in world.walkers])
    assert (np.diff(starts) > 0).all() and starts[0] >= 0.0 and starts[-1] < duration / 2
    assert world.walkers_gone_at() == ends.max() <= 0.8 * duration
    speeds = [20.5 / walker.path.duration for walker in world.walkers]
    assert all(1.0 <= speed <= 1.5 + 1e-3 for speed in speeds) and speeds == sorted(speeds, reverse=True)
    for walker in world.walkers:
        np.testing.assert_allclose(walker.path.y, walker.path.y[0])  # along the corridor
        assert abs(walker.path.x[-1] - walker.path.x[0]) == pytest.approx(20.5, abs=0.01)
        one = ChangingWorld(base, (), (walker,))
        middle = walker.start + walker.path.duration / 2
        disc = one.people_cells(middle, middle)
        assert 70 <= disc.sum() <= 90  # a disc of radius 0.25 m: pi r^2 / (0.05 m)^2 = 78.5 cells
        assert not (disc & base.occupied).any() and world.at(middle).occupied[disc].all()
        cx, cy = walker.positions(np.array([middle]))
        rows, cols = np.nonzero(disc)
        assert np.hypot((cols + 0.5) * 0.05 - cx, (rows + 0.5) * 0.05 - cy).max() <= 0.25
        np.testing.assert_array_equal(one.at(middle).occupied, base.occupied | disc)
        assert one.at(walker.start - 0.01) is base and one.at(walker.end + 0.01) is base  # absent outside
    assert world.at(world.walkers_gone_at() + 0.01) is base and world.at(-1.0) is base


def test_people_cells_cover_the_paths_and_keep_off_the_robot():
    world, trajectory = people_corridor(60.0)
    everything = world.people_cells(0.0, 60.0)
    assert not (everything & world.base.occupied).any()
    for walker in world.walkers:
        inside = (walker.path.x > 0.0) & (walker.path.x < 20.0)
        cols = np.floor(walker.path.x[inside] / 0.05).astype(int)
        rows = np.floor(walker.path.y[inside] / 0.05).astype(int)
        assert world.people_cells(walker.start, walker.start + walker.path.duration)[rows, cols].all()
    lanes = {float(walker.path.y[0]) for walker in world.walkers}
    assert lanes <= {1.75, 2.4}
    assert np.count_nonzero(everything.any(axis=1)) == 10 * len(lanes)  # 0.5 m discs: 10 rows a lane
    people = World("people", everything, 0.05, (0.0, 0.0))
    assert minimum_clearance(people, trajectory) >= 0.5
    assert minimum_clearance(world.base, trajectory) >= 0.6
    first = min(walker.start for walker in world.walkers)
    assert not world.people_cells(0.0, first - 1e-6).any()
    window = world.people_cells(10.0, 12.0)
    assert window.any() and not (window & ~everything).any() and window.sum() < everything.sum()


def test_people_are_drawn_by_the_seed():
    a, _ = people_corridor(60.0, walkers=4, seed=3)
    b, _ = people_corridor(60.0, walkers=4, seed=3)
    c, _ = people_corridor(60.0, walkers=4, seed=4)
    assert [w.start for w in a.walkers] == [w.start for w in b.walkers]
    np.testing.assert_array_equal(a.people_cells(0.0, 60.0), b.people_cells(0.0, 60.0))
    assert [w.start for w in a.walkers] != [w.start for w in c.walkers]
    with pytest.raises(ValueError, match=r"duration over 25\.6 s"):
        people_corridor(25.0)


def test_a_changing_world_checks_its_changes():
    world, _ = changing_room(10.0, 20.0)
    late, early = world.changes[0], WorldChange(5.0, world.changes[1].mask, False, "box_removed")
    with pytest.raises(ValueError, match="sorted by time"):
        ChangingWorld(world.base, (late, early))
    with pytest.raises(ValueError, match="bool of shape"):
        ChangingWorld(world.base, (WorldChange(1.0, np.zeros((3, 3), dtype=bool), True, "x"),))
    assert ChangingWorld(world.base, ()).walkers_gone_at() == 0.0
