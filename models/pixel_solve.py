"""Many small symmetric positive definite systems, one a pixel: a compiled Cholesky.

Under near lights every pixel has its own m x m system G y = v (m the number of
illuminations, 10-150; `models.near_field`). LAPACK through ``numpy.linalg.solve`` on a
stack of them spends most of its time per call, not per flop; this kernel factors
``lanes`` pixels' matrices at once with the pixels innermost, so each step of the
factorisation is one vector operation over them.

Offers
------
- `cholesky_solve(G, rhs)`: y = G^-1 rhs for each pixel, and the pixels whose G is not
  positive definite (their y is left to the caller).

Reference: the Cholesky-Crout factorisation (G. H. Golub and C. F. Van Loan, Matrix
Computations, 4th ed., 2013, algorithm 4.2.1), forward and back substitution.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models._jit import cached_njit

__all__ = ["cholesky_solve"]

_LANES = 32
"""Pixels factored together (their matrices stay in the core's cache)."""


def cholesky_solve(
    G: NDArray[np.float64], rhs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """y = G^-1 rhs for P symmetric positive definite systems.

    Parameters
    ----------
    G : (P, m, m) ndarray
        Each pixel's matrix (its lower triangle is read).
    rhs : (P, m, C) ndarray
        Each pixel's C right-hand sides.

    Returns
    -------
    y : (P, m, C) ndarray
        The solutions (undefined where ``failed``).
    failed : (P,) bool ndarray
        The pixels whose G is not numerically positive definite.

    Examples
    --------
    >>> G = np.array([[[4.0, 2.0], [2.0, 3.0]], [[1.0, 2.0], [2.0, 1.0]]])
    >>> y, failed = cholesky_solve(G, np.ones((2, 2, 1)))
    >>> np.round(y[0, :, 0], 6).tolist(), failed.tolist()
    ([0.125, 0.25], [False, True])
    """
    G = np.ascontiguousarray(G, dtype=np.float64)
    rhs = np.ascontiguousarray(rhs, dtype=np.float64)
    y = np.empty_like(rhs)
    failed = np.zeros(G.shape[0], dtype=np.bool_)
    _kernel(G, rhs, y, failed, _LANES)
    return y, failed


@cached_njit()
def _kernel(G, rhs, y, failed, lanes):  # pragma: no cover (compiled)
    P, m, _ = G.shape
    C = rhs.shape[2]
    A = np.empty((m, m, lanes))
    Y = np.empty((m, C, lanes))
    for p0 in range(0, P, lanes):
        q = min(lanes, P - p0)
        for i in range(m):
            for j in range(i + 1):
                for p in range(q):
                    A[i, j, p] = G[p0 + p, i, j]
            for c in range(C):
                for p in range(q):
                    Y[i, c, p] = rhs[p0 + p, i, c]
        for j in range(m):
            for k in range(j):
                for p in range(q):
                    A[j, j, p] -= A[j, k, p] * A[j, k, p]
            for p in range(q):
                if not A[j, j, p] > 0.0:  # not positive definite (or NaN): mark, go on
                    failed[p0 + p] = True
                    A[j, j, p] = 1.0
                A[j, j, p] = np.sqrt(A[j, j, p])
            for i in range(j + 1, m):
                for k in range(j):
                    for p in range(q):
                        A[i, j, p] -= A[i, k, p] * A[j, k, p]
                for p in range(q):
                    A[i, j, p] /= A[j, j, p]
        for c in range(C):
            for i in range(m):
                for k in range(i):
                    for p in range(q):
                        Y[i, c, p] -= A[i, k, p] * Y[k, c, p]
                for p in range(q):
                    Y[i, c, p] /= A[i, i, p]
            for i in range(m - 1, -1, -1):
                for k in range(i + 1, m):
                    for p in range(q):
                        Y[i, c, p] -= A[k, i, p] * Y[k, c, p]
                for p in range(q):
                    Y[i, c, p] /= A[i, i, p]
        for i in range(m):
            for c in range(C):
                for p in range(q):
                    y[p0 + p, i, c] = Y[i, c, p]
