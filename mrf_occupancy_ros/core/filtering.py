"""Applying a kernel v_n to log-odds arrays (eq. 17 for a whole map, eq. 19 per update).

Kernels are symmetric, so correlation and convolution agree. Small kernels are applied
directly, large ones (the exact kernel) by FFT; both accumulate in float64. scipy is
imported on first use (scipy.signal alone takes a second to import, and the per-scan path
of the compiled engine never needs it).
"""

from __future__ import annotations

import numpy as np

DIRECT_MAX_TAPS = 49
"""Kernels with at most this many weights (7 x 7) are applied directly, larger by FFT."""


def filter_update(update: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """v_n applied to an update patch: the full result, r cells larger on every side."""
    radius = kernel.shape[0] // 2
    if kernel.size <= DIRECT_MAX_TAPS:
        import scipy.ndimage

        padded = np.pad(update.astype(np.float32, copy=False), radius)
        return scipy.ndimage.correlate(padded, kernel, mode="constant", cval=0.0)
    import scipy.signal

    return scipy.signal.fftconvolve(update.astype(np.float64), kernel, mode="full").astype(np.float32)


def filter_map(log_odds: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """v_n applied to a whole map, with zero (unobserved) cells beyond its edges."""
    if kernel.size <= DIRECT_MAX_TAPS:
        import scipy.ndimage

        return scipy.ndimage.correlate(log_odds.astype(np.float32, copy=False), kernel, mode="constant")
    import scipy.signal

    return scipy.signal.fftconvolve(log_odds.astype(np.float64), kernel, mode="same").astype(np.float32)


def dilate_known(observed: np.ndarray, radius: int, pad: bool) -> np.ndarray:
    """Cells with an observed cell within ``radius`` (Chebyshev); ``pad`` grows the array
    by radius on each side, else the result has the input's shape."""
    if pad:
        observed = np.pad(observed, radius)
    if radius == 0:
        return observed.copy()
    import scipy.ndimage

    return scipy.ndimage.maximum_filter(observed, size=2 * radius + 1, mode="constant", cval=False)
