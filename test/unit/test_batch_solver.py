"""Batch MAP solution of eq. 15 on a bounded map, and the online filter it verifies."""

import numpy as np
import pytest
import scipy.ndimage

from mrf_occupancy_ros.core.filtering import filter_map
from mrf_occupancy_ros.core.kernel import exact_kernel, kernel_radius
from tools.batch_solver import posterior_system, solve_map

SIGMA2 = 0.25


def stencil_residual(solution: np.ndarray, observations: np.ndarray, sigma2: float) -> np.ndarray:
    """(1 + 4 n_i sigma2) l_i - 4 sigma2 sum_{i' in N(i)} l_i' - z_i, computed with a 3 x 3
    correlation; a border cell has fewer neighbours (n_i < 8). Independent of the solver's matrix."""
    ring = np.ones((3, 3))
    ring[1, 1] = 0.0
    neighbour_sum = scipy.ndimage.correlate(solution, ring, mode="constant", cval=0.0)
    neighbour_count = scipy.ndimage.correlate(np.ones_like(solution), ring, mode="constant", cval=0.0)
    return (1.0 + 4.0 * sigma2 * neighbour_count) * solution - 4.0 * sigma2 * neighbour_sum - observations


@pytest.fixture(scope="module")
def random_field() -> np.ndarray:
    return np.random.default_rng(20240611).uniform(-2.2, 2.2, (120, 120))


def test_solution_satisfies_the_linear_system(random_field):
    solution = solve_map(random_field, SIGMA2)
    assert solution.shape == random_field.shape
    residual = stencil_residual(solution, random_field, SIGMA2)
    assert np.abs(residual).max() < 1e-7
    # The MAP map is smoother than the observations but keeps their sum (A' is symmetric
    # with unit row sums, so its columns sum to 1 too).
    assert solution.std() < 0.5 * random_field.std()
    assert solution.sum() == pytest.approx(random_field.sum(), abs=1e-6)


def test_posterior_system_rows_for_interior_edge_and_corner_cells():
    system = posterior_system((4, 5), SIGMA2).toarray()
    assert system.shape == (20, 20)
    np.testing.assert_array_equal(system, system.T)
    diagonal = np.diag(system).reshape(4, 5)
    assert diagonal[0, 0] == pytest.approx(1 + 4 * 3 * SIGMA2)  # corner: 3 neighbours
    assert diagonal[0, 2] == pytest.approx(1 + 4 * 5 * SIGMA2)  # edge: 5 neighbours
    assert diagonal[1, 2] == pytest.approx(1 + 4 * 8 * SIGMA2)  # interior: 8 neighbours
    interior = 1 * 5 + 2
    off = np.delete(system[interior], interior)
    assert np.count_nonzero(off) == 8
    assert set(off[off != 0]) == {-4 * SIGMA2}
    # Rows sum to 1: a constant observation field is its own MAP map.
    np.testing.assert_allclose(system.sum(axis=1), 1.0)


def test_constant_observations_give_the_same_constant_map():
    np.testing.assert_allclose(solve_map(np.full((30, 40), 1.7), SIGMA2), 1.7, atol=1e-8)


def test_exact_kernel_filter_matches_the_batch_solution_away_from_the_borders(random_field):
    solution = solve_map(random_field, SIGMA2)
    kernel = exact_kernel(SIGMA2, 1e-5)
    filtered = filter_map(random_field, kernel).astype(np.float64)
    # Within ~20 cells of the border the bounded map's fewer neighbours matter; the
    # unbounded-grid filter is the MAP estimate only in the interior.
    margin = 20
    assert margin <= kernel_radius(kernel)
    inner = (slice(margin, -margin), slice(margin, -margin))
    assert np.abs(filtered[inner] - solution[inner]).max() < 1e-3
    # ... and the border effect is real: at the edge they differ.
    assert np.abs(filtered[0] - solution[0]).max() > 0.05


def test_single_observation_response_is_the_exact_kernel():
    # A lone observation in a big map: the MAP map around it is inv(A') applied to a delta.
    z = np.zeros((81, 81))
    z[40, 40] = 1.0
    solution = solve_map(z, SIGMA2, rtol=1e-12)
    kernel = exact_kernel(SIGMA2, 1e-6)
    r = kernel_radius(kernel)
    np.testing.assert_allclose(solution[40 - r : 40 + r + 1, 40 - r : 40 + r + 1], kernel, atol=1e-6)


def test_bad_sigma2_is_rejected():
    with pytest.raises(ValueError, match="sigma2"):
        solve_map(np.zeros((3, 3)), 0.0)
