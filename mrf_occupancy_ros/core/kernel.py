"""MRF filter kernels v_n (paper section C) and the exact unbounded-grid filter.

The posterior energy (eq. 13) with a second-order (8-neighbour) quadratic prior has the
stationarity condition (eq. 14/15), multiplied through by sigma^2:

    (1 + 4 n_n sigma2) l_i - 4 sigma2 * sum_{i' in N(i)} l_i' = z_i

so the MAP map is A'^-1 z. A kernel here is an odd-sized square float64 array ``v`` whose
centre weight applies to the cell itself; the filtered map is the correlation
``F[i, j] = sum_{a, b} v[a, b] * L[i + a - r, j + b - r]`` (v is symmetric, so this is also
a convolution). Row index = +y, column index = +x, in cells.
"""

from __future__ import annotations

import numpy as np

from .modes import KernelMode

NEIGHBOUR_COUNT = 8
"""n_n: neighbours of a cell in the second-order neighbourhood system (Fig. 1)."""


def validate_sigma2(sigma2: float) -> None:
    if not np.isfinite(sigma2) or sigma2 <= 0.0:
        raise ValueError(f"sigma2 must be a finite number > 0, got {sigma2!r}")


def _stencil_eigenvalues(sigma2: float, shape: tuple[int, int]) -> np.ndarray:
    """Eigenvalues of the circulant A' on a torus of ``shape`` cells (2-D DFT order)."""
    cos_y = np.cos(2.0 * np.pi * np.fft.fftfreq(shape[0]))[:, None]
    cos_x = np.cos(2.0 * np.pi * np.fft.fftfreq(shape[1]))[None, :]
    neighbour_sum = 2.0 * cos_x + 2.0 * cos_y + 4.0 * cos_x * cos_y  # 8 neighbours
    return 1.0 + 4.0 * NEIGHBOUR_COUNT * sigma2 - 4.0 * sigma2 * neighbour_sum


def _torus_inverse_row(sigma2: float, size: int) -> np.ndarray:
    """The row of inv(A') on a ``size`` x ``size`` torus for the centre cell, reshaped."""
    response = np.real(np.fft.ifft2(1.0 / _stencil_eigenvalues(sigma2, (size, size))))
    return np.fft.fftshift(response)  # cell (size // 2, size // 2) is the centre


def mrf_kernel(n_v: int = 3, sigma2: float = 0.25) -> np.ndarray:
    """The paper's kernel v_n: the middle row of inv(A') on an n_v x n_v torus.

    n_v = 3, sigma2 = 0.25 gives 0.2 at the centre and 0.1 elsewhere (the paper prints the
    centre as 0.12, a typo: its own vector says 0.2). Weights sum to 1.
    """
    if isinstance(n_v, bool) or not isinstance(n_v, (int, np.integer)):
        raise ValueError(f"n_v must be an odd integer >= 3, got {n_v!r}")
    if n_v < 3 or n_v % 2 == 0:
        raise ValueError(f"n_v must be an odd integer >= 3, got {n_v}")
    validate_sigma2(sigma2)
    return _torus_inverse_row(sigma2, int(n_v))


def exact_kernel(sigma2: float = 0.25, eps: float = 1e-3, max_size: int = 1023) -> np.ndarray:
    """The MAP filter of the unbounded grid (eq. 16 with no borders), truncated.

    inv(A') is computed by FFT on a torus large enough that wrap-around is negligible, then
    cut to the smallest odd window holding at least 1 - eps of its mass and renormalised to
    sum 1. For sigma2 = 0.25 the centre weight is 0.141 and a 3 x 3 window holds only 41 %
    of the mass (eps = 1e-3 needs 27 x 27): the paper's n_v = 3 kernel is a much shorter
    filter than the MAP estimate it is derived from.
    """
    validate_sigma2(sigma2)
    if not 0.0 < eps < 1.0:
        raise ValueError(f"eps must be in (0, 1), got {eps!r}")
    torus = 64
    while True:
        response = _torus_inverse_row(sigma2, torus)
        centre = torus // 2
        radius = _radius_holding(response, centre, 1.0 - eps)
        # Accept once the window is well inside the torus (wrap-around mass < eps / 10).
        if radius is not None and 4 * (2 * radius + 1) <= torus:
            break
        if torus >= 4 * max_size:
            raise ValueError(
                f"exact kernel for sigma2 {sigma2} and exact_eps {eps} needs more than "
                f"{max_size} x {max_size} cells"
            )
        torus *= 2
    window = response[centre - radius : centre + radius + 1, centre - radius : centre + radius + 1]
    return window / window.sum()


def _radius_holding(response: np.ndarray, centre: int, mass: float) -> int | None:
    """Smallest r such that the (2r+1)^2 window around centre holds ``mass``, or None."""
    for radius in range(centre):
        window = response[centre - radius : centre + radius + 1, centre - radius : centre + radius + 1]
        if window.sum() >= mass:
            return radius
    return None


def window_mass(kernel: np.ndarray, size: int) -> float:
    """Share of ``kernel``'s mass inside the centred ``size`` x ``size`` window."""
    radius = kernel.shape[0] // 2
    half = size // 2
    if half > radius:
        return float(kernel.sum())
    return float(kernel[radius - half : radius + half + 1, radius - half : radius + half + 1].sum())


def kernel_radius(kernel: np.ndarray) -> int:
    """Half width r of a (2r+1) x (2r+1) kernel, in cells."""
    return kernel.shape[0] // 2


def make_kernel(mode: KernelMode | str, size: int, sigma2: float, eps: float = 1e-3) -> np.ndarray:
    """Kernel by mode: ``paper`` (mrf_kernel(size, sigma2)) or ``exact``."""
    if KernelMode.of(mode) == KernelMode.PAPER:
        return mrf_kernel(size, sigma2)
    return exact_kernel(sigma2, eps)
