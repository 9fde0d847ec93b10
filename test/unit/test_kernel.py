"""The MRF kernels: the paper's v_n (section C, Results) and the exact unbounded-grid filter."""

import math

import numpy as np
import pytest

from mrf_occupancy_ros.core.kernel import exact_kernel, kernel_radius, make_kernel, mrf_kernel, window_mass

PAPER_5X5 = np.array(
    [
        [0.028, 0.030, 0.032, 0.030, 0.028],
        [0.030, 0.044, 0.048, 0.044, 0.030],
        [0.032, 0.048, 0.152, 0.048, 0.032],
        [0.030, 0.044, 0.048, 0.044, 0.030],
        [0.028, 0.030, 0.032, 0.030, 0.028],
    ]
)


def stencil(sigma2: float) -> np.ndarray:
    """The 3 x 3 stencil of A' (sigma2-scaled eq. 14) for the 8-neighbourhood."""
    a = np.full((3, 3), -4.0 * sigma2)
    a[1, 1] = 1.0 + 4.0 * 8 * sigma2
    return a


def apply_stencil_on_torus(field: np.ndarray, sigma2: float) -> np.ndarray:
    """A' applied to a periodic field, with np.roll (independent of the module's FFT)."""
    a = stencil(sigma2)
    out = np.zeros_like(field)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out += a[dy + 1, dx + 1] * np.roll(field, (-dy, -dx), axis=(0, 1))
    return out


def apply_stencil_zero_padded(field: np.ndarray, sigma2: float) -> np.ndarray:
    """A' applied to a field that is zero beyond its edges; result is 1 cell larger per side."""
    padded = np.pad(field, 2)
    a = stencil(sigma2)
    out = np.zeros_like(padded)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out += a[dy + 1, dx + 1] * np.roll(padded, (-dy, -dx), axis=(0, 1))
    return out[1:-1, 1:-1]


def reference_inverse(sigma2: float, size: int = 512) -> np.ndarray:
    """inv(A') centre row on a big torus, built here from the stencil (not from kernel.py)."""
    impulse = np.zeros((size, size))
    a = stencil(sigma2)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            impulse[dy % size, dx % size] = a[dy + 1, dx + 1]
    response = np.real(np.fft.ifft2(1.0 / np.fft.fft2(impulse)))
    return np.fft.fftshift(response)


def centred_window(array: np.ndarray, size: int) -> np.ndarray:
    c, h = array.shape[0] // 2, size // 2
    return array[c - h : c + h + 1, c - h : c + h + 1]


# -- the paper's kernel ------------------------------------------------------------------


def test_paper_kernel_3x3_is_point_one_with_point_two_centre():
    kernel = mrf_kernel(3, 0.25)
    expected = np.full((3, 3), 0.1)
    expected[1, 1] = 0.2
    np.testing.assert_allclose(kernel, expected, atol=1e-12)
    assert kernel.dtype == np.float64


def test_paper_kernel_5x5_matches_the_printed_table_to_three_decimals():
    kernel = mrf_kernel(5, 0.25)
    np.testing.assert_array_equal(np.round(kernel, 3), PAPER_5X5)
    assert kernel[2, 2] == pytest.approx(0.152, abs=5e-4)


@pytest.mark.parametrize("n_v", [3, 5, 7, 9, 15])
@pytest.mark.parametrize("sigma2", [0.01, 0.25, 1.0, 10.0])
def test_paper_kernel_sums_to_one_and_is_symmetric(n_v, sigma2):
    kernel = mrf_kernel(n_v, sigma2)
    assert kernel.shape == (n_v, n_v)
    assert kernel.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(kernel, kernel.T, atol=1e-15)
    np.testing.assert_allclose(kernel, kernel[::-1, :], atol=1e-15)
    np.testing.assert_allclose(kernel, kernel[:, ::-1], atol=1e-15)
    assert kernel_radius(kernel) == n_v // 2
    # The centre weight is the largest: the cell's own observation counts most.
    assert kernel[n_v // 2, n_v // 2] == kernel.max()


@pytest.mark.parametrize("n_v", [3, 5, 7])
def test_paper_kernel_inverts_the_circulant_stencil_on_its_torus(n_v):
    # v_n is the middle row of inv(A') for the n_v x n_v circulant A': A' v_n = delta.
    sigma2 = 0.25
    kernel = mrf_kernel(n_v, sigma2)
    delta = np.zeros((n_v, n_v))
    delta[n_v // 2, n_v // 2] = 1.0
    np.testing.assert_allclose(apply_stencil_on_torus(kernel, sigma2), delta, atol=1e-12)


@pytest.mark.parametrize("n_v", [4, 2, 0, -3, 1])
def test_paper_kernel_rejects_even_or_too_small_sizes(n_v):
    with pytest.raises(ValueError, match=r"n_v must be an odd integer >= 3"):
        mrf_kernel(n_v, 0.25)


@pytest.mark.parametrize("n_v", [3.0, "3", None, True, 3.5])
def test_paper_kernel_rejects_non_integer_sizes(n_v):
    with pytest.raises(ValueError, match=r"n_v must be an odd integer"):
        mrf_kernel(n_v, 0.25)


def test_paper_kernel_accepts_numpy_integers():
    np.testing.assert_array_equal(mrf_kernel(np.int64(3), 0.25), mrf_kernel(3, 0.25))


@pytest.mark.parametrize("sigma2", [0.0, -0.25, math.nan, math.inf, -math.inf])
def test_kernels_reject_bad_sigma2(sigma2):
    with pytest.raises(ValueError, match=r"sigma2 must be a finite number > 0"):
        mrf_kernel(3, sigma2)
    with pytest.raises(ValueError, match=r"sigma2 must be a finite number > 0"):
        exact_kernel(sigma2)


# -- the exact kernel --------------------------------------------------------------------


def test_exact_kernel_centre_and_three_by_three_mass_for_sigma2_quarter():
    kernel = exact_kernel(0.25, 1e-3)
    r = kernel_radius(kernel)
    assert kernel[r, r] == pytest.approx(0.141, abs=1e-3)
    assert window_mass(kernel, 3) == pytest.approx(0.41, abs=0.005)
    # The untruncated filter (independent reference) agrees.
    reference = reference_inverse(0.25)
    assert reference.sum() == pytest.approx(1.0, abs=1e-12)
    assert centred_window(reference, 3).sum() == pytest.approx(0.4094, abs=1e-4)


@pytest.mark.parametrize("eps", [1e-2, 1e-3, 1e-5])
def test_exact_kernel_is_the_smallest_odd_window_holding_one_minus_eps(eps):
    kernel = exact_kernel(0.25, eps)
    size = kernel.shape[0]
    assert kernel.shape == (size, size) and size % 2 == 1
    reference = reference_inverse(0.25)
    assert centred_window(reference, size).sum() >= 1.0 - eps
    assert centred_window(reference, size - 2).sum() < 1.0 - eps
    # The window of the untruncated filter, renormalised.
    window = centred_window(reference, size)
    np.testing.assert_allclose(kernel, window / window.sum(), atol=1e-12)


def test_exact_kernel_grows_as_eps_shrinks_and_always_sums_to_one():
    sizes = []
    for eps in (0.1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        kernel = exact_kernel(0.25, eps)
        assert kernel.sum() == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(kernel, kernel.T, atol=1e-15)
        np.testing.assert_allclose(kernel, kernel[::-1, ::-1], atol=1e-15)
        sizes.append(kernel.shape[0])
    assert sizes == sorted(sizes)
    assert sizes[0] < sizes[-1]
    assert exact_kernel(0.25, 1e-3).shape == (27, 27)


def test_exact_kernel_is_the_fixed_point_of_eq_14():
    # With almost no mass dropped, A' applied to the (zero-padded) kernel is a delta: the
    # stencil residual is bounded by what the window cut off (~ eps) and the renormalisation.
    sigma2 = 0.25
    kernel = exact_kernel(sigma2, 1e-9)
    residual = apply_stencil_zero_padded(kernel, sigma2)
    delta = np.zeros_like(residual)
    c = residual.shape[0] // 2
    delta[c, c] = 1.0
    np.testing.assert_allclose(residual, delta, atol=1e-8)
    # A window of the paper size is not: the 3 x 3 kernel is a much shorter filter.
    assert np.abs(apply_stencil_zero_padded(mrf_kernel(3, sigma2), sigma2) - np.pad([[1.0]], 2)).max() > 0.1


@pytest.mark.parametrize("sigma2", [0.05, 1.0, 4.0])
def test_exact_kernel_matches_the_untruncated_filter_for_other_sigma2(sigma2):
    kernel = exact_kernel(sigma2, 1e-4)
    reference = reference_inverse(sigma2, 1024)
    window = centred_window(reference, kernel.shape[0])
    np.testing.assert_allclose(kernel, window / window.sum(), atol=1e-10)
    r = kernel_radius(kernel)
    assert kernel[r, r] == pytest.approx(reference[512, 512], rel=1e-3)


def test_exact_kernel_widens_with_sigma2():
    sizes = [exact_kernel(s, 1e-3).shape[0] for s in (0.05, 0.25, 1.0)]
    assert sizes[0] < sizes[1] < sizes[2]


@pytest.mark.parametrize("eps", [0.0, 1.0, -1e-3, 2.0])
def test_exact_kernel_rejects_bad_eps(eps):
    with pytest.raises(ValueError, match=r"eps must be in \(0, 1\)"):
        exact_kernel(0.25, eps)


def test_exact_kernel_refuses_windows_beyond_max_size():
    with pytest.raises(ValueError, match=r"needs more than 15 x 15 cells"):
        exact_kernel(0.25, 1e-6, max_size=15)


def test_window_mass_of_the_whole_kernel_and_beyond_is_its_sum():
    kernel = exact_kernel(0.25, 1e-3)
    assert window_mass(kernel, kernel.shape[0]) == pytest.approx(1.0, abs=1e-12)
    assert window_mass(kernel, 101) == pytest.approx(1.0, abs=1e-12)
    assert window_mass(kernel, 1) == pytest.approx(kernel[13, 13])


def test_make_kernel_by_name():
    np.testing.assert_array_equal(make_kernel("paper", 5, 0.25), mrf_kernel(5, 0.25))
    np.testing.assert_array_equal(make_kernel("exact", 3, 0.25, 1e-2), exact_kernel(0.25, 1e-2))
    with pytest.raises(ValueError, match=r"kernel mode must be one of \('paper', 'exact'\)"):
        make_kernel("gaussian", 3, 0.25)
