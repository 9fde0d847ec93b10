"""Exact grid traversal of rays (Amanatides & Woo), checked against independent references."""

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mrf_occupancy_ros.core.raycast import ray_lengths, traverse
from support.examples import examples

Point = tuple[float, float]

# |coordinate| is 0 or > 1e-200, so dy / dx stays finite: a run of a nearly vertical ray
# (|dx| < |dy| * 1e-308) is test_nearly_vertical_ray_from_a_cell_boundary below.
coordinate = st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False).filter(
    lambda v: v == 0.0 or abs(v) > 1e-200
)
# Multiples of 1/4: rays through exact lattice corners and along grid lines are common.
dyadic = st.integers(-120, 120).map(lambda k: k / 4)
point = st.tuples(coordinate, coordinate)
dyadic_point = st.tuples(dyadic, dyadic)
any_point = st.one_of(point, dyadic_point)


def cells_of(start: Point, end: Point) -> list[tuple[int, int]]:
    rays = traverse(np.array(start), np.array([end]))
    return list(zip(rays.x.tolist(), rays.y.tolist(), strict=True))


def reference_walk(start: Point, end: Point) -> tuple[list[tuple[int, int]], Fraction | None]:
    """Amanatides & Woo in exact rational arithmetic (floats convert to Fractions exactly),
    x step first on a tie. Also returns the smallest gap between the next x and y crossing
    parameters seen (None if there never were both), to recognise near-ties."""
    sx, sy, ex, ey = (Fraction(v) for v in (*start, *end))
    i, j = math.floor(sx), math.floor(sy)
    end_i, end_j = math.floor(ex), math.floor(ey)
    dx, dy = ex - sx, ey - sy
    step_x, step_y = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    cells, gap = [(i, j)], None
    while (i, j) != (end_i, end_j):
        t_x = ((i + (step_x > 0)) - sx) / dx if i != end_i else None
        t_y = ((j + (step_y > 0)) - sy) / dy if j != end_j else None
        if t_x is not None and t_y is not None:
            gap = abs(t_x - t_y) if gap is None else min(gap, abs(t_x - t_y))
        if t_y is None or (t_x is not None and t_x <= t_y):
            i += step_x
        else:
            j += step_y
        cells.append((i, j))
    return cells, gap


def segment_meets_cells(start: Point, end: Point, cx: np.ndarray, cy: np.ndarray, pad: float) -> np.ndarray:
    """Slab test: does the segment meet the square [c, c + 1]^2 grown by ``pad`` (shrunk if
    negative)? Vectorised over cells (cx, cy)."""
    t0 = np.zeros(cx.shape)
    t1 = np.ones(cx.shape)
    inside = np.ones(cx.shape, dtype=bool)
    for s, e, c in ((start[0], end[0], cx), (start[1], end[1], cy)):
        lo, hi = c - pad, c + 1.0 + pad
        d = e - s
        if d == 0.0:
            inside &= (lo <= s) & (s <= hi)
            continue
        with np.errstate(over="ignore"):  # a nearly axis-aligned segment: t goes to +-inf
            ta, tb = (lo - s) / d, (hi - s) / d
        t0 = np.maximum(t0, np.minimum(ta, tb))
        t1 = np.minimum(t1, np.maximum(ta, tb))
    return inside & (t0 <= t1)


def check_traversal(start: Point, end: Point) -> list[tuple[int, int]]:
    """Assert every property of an exact traversal; returns the cells."""
    cells = cells_of(start, end)
    first, last = (math.floor(start[0]), math.floor(start[1])), (math.floor(end[0]), math.floor(end[1]))
    assert cells[0] == first, "starts at the start cell"
    assert cells[-1] == last, "ends at the end cell"
    assert len(cells) == abs(last[0] - first[0]) + abs(last[1] - first[1]) + 1
    assert len(set(cells)) == len(cells), "each cell visited once"
    sign = (np.sign(last[0] - first[0]), np.sign(last[1] - first[1]))
    for (ax, ay), (bx, by) in itertools.pairwise(cells):
        assert abs(bx - ax) + abs(by - ay) == 1, "4-connected"
        assert (bx - ax) in (0, sign[0]) and (by - ay) in (0, sign[1]), "steps toward the end"
    visited = np.array(cells)
    scale = 1e-9 * max(1.0, *map(abs, (*start, *end)))
    # No cell off the segment: each visited square (closed, plus rounding slack) meets it.
    assert segment_meets_cells(start, end, visited[:, 0], visited[:, 1], scale).all(), "cell off the segment"
    # No cell skipped: every cell whose interior the segment clearly enters is visited.
    xs = np.arange(min(first[0], last[0]) - 1, max(first[0], last[0]) + 2)
    ys = np.arange(min(first[1], last[1]) - 1, max(first[1], last[1]) + 2)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    crossed = segment_meets_cells(start, end, gx, gy, -scale)
    missing = set(zip(gx[crossed].tolist(), gy[crossed].tolist(), strict=True)) - set(cells)
    assert not missing, f"cells on the segment not visited: {sorted(missing)[:5]}"
    return cells


@settings(max_examples=examples(quick=150, full=1000), deadline=None)
@given(any_point, any_point)
@example((0.5, 0.5), (0.5, 0.5))
@example((-3.25, -7.75), (-3.25, 9.5))
@example((2.0, 2.0), (-2.0, -2.0))
def test_traversal_is_exact(start, end):
    check_traversal(start, end)


@settings(max_examples=examples(quick=100, full=600), deadline=None)
@given(any_point, any_point)
def test_traversal_equals_the_exact_reference_away_from_ties(start, end):
    cells = cells_of(start, end)
    expected, gap = reference_walk(start, end)
    if gap is not None and gap < Fraction(1, 10**9):
        return  # near a corner either order is exact; test_traversal_is_exact covers it
    assert cells == expected


@settings(max_examples=examples(quick=50, full=300), deadline=None)
@given(dyadic_point, dyadic_point)
@example((-3.5, -0.5), (9.0, 3.0))
@example((-11.5, 3.5), (1.0, 7.0))
@example((0.5, 0.5), (3.5, 7.5))
def test_exact_corner_takes_the_x_step_first(start, end):
    # raycast's contract: "Where the segment passes exactly through a lattice corner, the x
    # step is taken first." Exact rational reference, ties included.
    assert cells_of(start, end) == reference_walk(start, end)[0]


@settings(max_examples=examples(quick=50, full=200), deadline=None)
@given(dyadic, dyadic, st.integers(-40, 40), st.booleans())
def test_axis_aligned_rays_stay_in_one_row_or_column(fixed, begin, length, along_x):
    start = (begin, fixed) if along_x else (fixed, begin)
    end = (begin + length, fixed) if along_x else (fixed, begin + length)
    cells = check_traversal(start, end)
    constant = math.floor(fixed)
    assert all((c[1] if along_x else c[0]) == constant for c in cells)


@pytest.mark.parametrize("end", [(-1e-307, 50.0), (-1.1125369292536007e-308, 2.0), (-5e-324, 1.0)])
def test_nearly_vertical_ray_from_a_cell_boundary(end):
    # Starting on the boundary x = 0 and moving (barely) toward -x: the first x crossing is
    # at distance 0 and dy / dx overflows to inf; 0 * inf must not become a NaN cell index.
    cells = check_traversal((0.0, 0.0), end)
    assert cells[:2] == [(0, 0), (-1, 0)]
    assert cells[-1] == (-1, math.floor(end[1]))


def test_diagonal_through_corners_is_a_staircase():
    # (0.5, 0.5) -> (3.5, 3.5) passes exactly through the corners (1, 1), (2, 2), (3, 3).
    assert cells_of((0.5, 0.5), (3.5, 3.5)) == [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2), (3, 3)]
    # The opposite direction, with negative coordinates.
    cells = check_traversal((-0.5, -0.5), (-3.5, -3.5))
    assert cells[0] == (-1, -1) and cells[-1] == (-4, -4) and len(cells) == 7


def test_known_rays():
    assert cells_of((0.5, 0.5), (3.5, 0.5)) == [(0, 0), (1, 0), (2, 0), (3, 0)]
    assert cells_of((0.5, 0.5), (0.5, -2.5)) == [(0, 0), (0, -1), (0, -2), (0, -3)]
    assert cells_of((0.2, 0.1), (2.9, 1.0)) == [(0, 0), (1, 0), (2, 0), (2, 1)]
    # Starting exactly on a boundary: cell [i, i + 1) holds x = i.
    assert cells_of((1.0, 0.5), (-0.5, 0.5)) == [(1, 0), (0, 0), (-1, 0)]
    assert cells_of((-1.0, -1.0), (-1.0, -1.0)) == [(-1, -1)]


@settings(max_examples=examples(quick=30, full=100), deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), point)
def test_short_rays_far_from_the_origin(x, y, offset):
    start = (x, y)
    end = (x + offset[0] / 4, y + offset[1] / 4)
    check_traversal(start, end)


@settings(max_examples=examples(quick=30, full=100), deadline=None)
@given(any_point, st.lists(any_point, min_size=0, max_size=25))
def test_many_rays_at_once_equal_one_at_a_time(start, ends):
    rays = traverse(np.array(start), np.array(ends, dtype=np.float64).reshape(-1, 2))
    assert rays.offsets.shape == (len(ends) + 1,)
    assert rays.offsets[0] == 0 and rays.offsets[-1] == rays.x.size == rays.y.size
    np.testing.assert_array_equal(
        np.diff(rays.offsets), ray_lengths(np.array(start), np.array(ends).reshape(-1, 2))
    )
    for b, end in enumerate(ends):
        a, z = rays.offsets[b], rays.offsets[b + 1]
        assert list(zip(rays.x[a:z].tolist(), rays.y[a:z].tolist(), strict=True)) == cells_of(start, end)
        assert (rays.x[rays.last[b]], rays.y[rays.last[b]]) == (math.floor(end[0]), math.floor(end[1]))


def test_no_rays():
    rays = traverse(np.array([0.5, 0.5]), np.zeros((0, 2)))
    assert rays.x.size == 0 and rays.offsets.tolist() == [0]


@pytest.mark.parametrize("n", [1, 360, 5000])
def test_dense_sampling_of_a_fan_of_rays_is_covered(n):
    # A laser-like fan: every cell that a dense sample of points along each ray falls in
    # is visited by that ray.
    start = np.array([3.3, -7.6])
    angles = np.linspace(-np.pi, np.pi, n, endpoint=False)
    lengths = np.random.default_rng(n).uniform(0.0, 40.0, n)
    ends = start + lengths[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rays = traverse(start, ends)
    t = np.linspace(0.0, 1.0, 2001)
    for b in range(0, n, max(1, n // 50)):
        samples = np.floor(start + t[:, None] * (ends[b] - start)).astype(np.int64)
        a, z = rays.offsets[b], rays.offsets[b + 1]
        visited = set(zip(rays.x[a:z].tolist(), rays.y[a:z].tolist(), strict=True))
        assert set(map(tuple, samples.tolist())) <= visited
