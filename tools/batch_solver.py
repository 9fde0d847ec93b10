"""Batch MAP solution of eq. 15 on a finite map, for verifying the online filter.

Minimises the posterior energy (eq. 13) of a bounded map: cells on the border simply have
fewer neighbours. The system (sigma2-scaled eq. 14),

    (1 + 4 n_i sigma2) l_i - 4 sigma2 * sum_{i' in N(i)} l_i' = z_i,

is symmetric positive definite and is solved with conjugate gradients.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from mrf_occupancy_ros.core.kernel import validate_sigma2

_NEIGHBOUR_OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]


def posterior_system(shape: tuple[int, int], sigma2: float) -> scipy.sparse.csr_matrix:
    """The sparse matrix A' of eq. 15 for a rows x cols map (row-major cell order)."""
    validate_sigma2(sigma2)
    rows, cols = shape
    index = np.arange(rows * cols).reshape(rows, cols)
    neighbour_count = np.zeros(shape)
    i_parts, j_parts = [], []
    for dy, dx in _NEIGHBOUR_OFFSETS:
        src = index[max(0, -dy) : rows - max(0, dy), max(0, -dx) : cols - max(0, dx)]
        dst = index[max(0, dy) : rows - max(0, -dy), max(0, dx) : cols - max(0, -dx)]
        i_parts.append(src.ravel())
        j_parts.append(dst.ravel())
        neighbour_count.ravel()[src.ravel()] += 1
    off_i = np.concatenate(i_parts)
    off_j = np.concatenate(j_parts)
    diagonal = 1.0 + 4.0 * sigma2 * neighbour_count.ravel()
    data = np.concatenate([diagonal, np.full(off_i.size, -4.0 * sigma2)])
    i = np.concatenate([index.ravel(), off_i])
    j = np.concatenate([index.ravel(), off_j])
    return scipy.sparse.csr_matrix((data, (i, j)), shape=(rows * cols, rows * cols))


def solve_map(observations: np.ndarray, sigma2: float, rtol: float = 1e-10) -> np.ndarray:
    """MAP log-odds map l for accumulated observations z (eq. 15), same shape as z."""
    z = np.asarray(observations, dtype=np.float64)
    system = posterior_system(z.shape, sigma2)
    solution, info = scipy.sparse.linalg.cg(system, z.ravel(), rtol=rtol, maxiter=10 * z.size)
    if info != 0:
        raise RuntimeError(f"conjugate gradients did not converge (info={info})")
    return solution.reshape(z.shape)
