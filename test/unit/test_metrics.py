"""Metrics of maps against a ground-truth grid, over the cells the robot could observe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core.scan import Pose2D
from mrf_occupancy_ros.evaluation.metrics import ScanView, align, map_metrics, visibility
from mrf_occupancy_ros.evaluation.truth import World, truth_from_grid


def box_world() -> World:
    """A 12 x 12 room at 0.1 m cells: walls on the border, free inside."""
    occupied = np.zeros((12, 12), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, -1]] = True
    return World("box", occupied, 0.1, (-0.6, -0.6))


def all_round(x=0.05, y=0.05, beams=720, reach=5.0) -> list[ScanView]:
    angles = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    return [ScanView(Pose2D(x, y, 0.0), angles, reach)]


def perfect_maps(world: World) -> tuple[np.ndarray, np.ndarray]:
    values = np.where(world.occupied, 100, 0).astype(np.int8)
    return values, world.occupied.astype(np.float64)


def test_a_360_degree_view_from_the_middle_sees_the_whole_room():
    world = box_world()
    seen = visibility(world, all_round())
    np.testing.assert_array_equal(seen.free, ~world.occupied)
    corners = np.zeros_like(world.occupied)
    corners[[0, 0, -1, -1], [0, -1, 0, -1]] = True
    np.testing.assert_array_equal(seen.surface, world.occupied & ~corners)  # corners hide behind walls


def test_one_ray_sees_the_cells_up_to_the_first_wall_only():
    world = box_world()
    seen = visibility(world, [ScanView(Pose2D(0.05, 0.05, 0.0), np.array([0.0]), 5.0)])
    assert np.flatnonzero(seen.free.any(axis=0)).tolist() == list(range(6, 11))  # cells x 6..10 of row 6
    assert np.argwhere(seen.surface).tolist() == [[6, 11]]
    short = visibility(world, [ScanView(Pose2D(0.05, 0.05, 0.0), np.array([0.0]), 0.2)])
    assert not short.surface.any() and short.free.sum() == 3  # within reach: no wall


def test_perfect_and_ignorant_maps():
    world = box_world()
    seen = visibility(world, all_round())
    values, p = perfect_maps(world)
    perfect = map_metrics(values, p, world, seen)
    assert (perfect.speckle_rate, perfect.free_recall, perfect.wall_recall, perfect.brier) == (
        0.0,
        1.0,
        1.0,
        0.0,
    )
    assert perfect.wall_recall_1cell == 1.0
    assert perfect.free_cells == 100 and perfect.surface_cells == 40 and perfect.far_free_cells == 64
    unknown = map_metrics(np.full(world.shape, -1, np.int8), np.full(world.shape, 0.5), world, seen)
    assert (unknown.free_recall, unknown.wall_recall, unknown.speckle_rate) == (0.0, 0.0, 0.0)
    assert unknown.brier == pytest.approx(0.25)


def test_speckles_count_only_far_from_walls_and_shifted_walls_count_within_one_cell():
    world = box_world()
    seen = visibility(world, all_round())
    values, p = perfect_maps(world)
    values[5, 5] = 100  # 4 cells from the walls: a speckle
    values[1, 5] = 100  # next to a wall: not a speckle, but no longer free
    values[0, 3] = 0  # a wall surface cell missed
    metrics = map_metrics(values, p, world, seen)
    assert metrics.speckle_rate == pytest.approx(1 / 64)
    assert metrics.false_occupied_rate == pytest.approx(2 / 100)
    assert metrics.free_recall == pytest.approx(98 / 100)
    assert metrics.wall_recall == pytest.approx(39 / 40)
    assert metrics.wall_recall_1cell == 1.0  # its wall neighbours are still occupied
    p2 = p.copy()
    p2[5, 5] = 1.0
    assert map_metrics(values, p2, world, seen).brier == pytest.approx(1.0 / 140)


def test_align_places_a_map_window_on_the_truth_grid():
    world = box_world()
    window = np.arange(6, dtype=np.int8).reshape(2, 3)
    placed = align(window, (-0.3, 0.5), 0.1, world, -1)  # cells x 3..5, y 11..12 (one row off the grid)
    assert placed.shape == world.shape
    assert placed[11, 3:6].tolist() == [0, 1, 2] and (placed[:11] == -1).all()
    with pytest.raises(ValueError, match="resolution"):
        align(window, (0.0, 0.0), 0.05, world, -1)
    with pytest.raises(ValueError, match="lattice"):
        align(window, (0.03, 0.0), 0.1, world, -1)


def test_truth_from_an_occupancy_grid_recovers_the_cell_size():
    values = np.array([[0, 100], [-1, 0]], dtype=np.int8)
    truth = truth_from_grid(values, float(np.float32(0.1)), (1.0, 2.0))
    assert truth.resolution == 0.1 and truth.origin == (1.0, 2.0)
    assert truth.occupied.tolist() == [[False, True], [False, False]]
