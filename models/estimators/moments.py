"""The sums that MMSE training on a large domain needs, block by block: `sample_moments`.

Beyond `models.estimators.methods.FULL_COVARIANCE_MAX_N` directions the Wiener methods
take from the N training vectors F (N, n) only their mean mu, their per-direction
variances, and their products with H through G = F H^t (N, m): G^t G and G^t F
(`models.estimators.methods`). Those are sums over the samples, so they are summed here
one block of rows at a time: the blocks of an array, or rows made where they are summed
(`models.sample_rows.SampleRows`: a dome's prior of 100,000 fields is never held, 1.9 GB
of float64). Each block is centred on its own means and the blocks are merged by the
pairwise update of Chan, Golub and LeVeque (1979), so no sum of squares cancels.

Each core makes and sums its own contiguous share of the blocks (the fields' compiled
loops and the column moments release the GIL, and so do the products), and the shares
are merged in order. While it runs, BLAS runs on one thread in the whole process
(threadpoolctl; the OpenBLAS of NumPy's wheels has no per-thread count): OpenBLAS's
pool spins about 0.1 s after each threaded call, so with its pool the products took the
cores the fields are made on (14.5 CPU s against 8.8 for a dome's prior, in process at
load 10); one thread per core makes the same products in a fraction of that.

Reference: T. F. Chan, G. H. Golub and R. J. LeVeque, "Updating formulae and a pairwise
algorithm for computing sample variances", Stanford CS report STAN-CS-79-773, 1979.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models._jit import cached_njit
from models.estimators.operator import run_in_shares

__all__ = ["SampleMoments", "sample_moments"]

Array = NDArray[np.float64]

_ARRAY_BLOCK_ROWS = 512
"""Rows per block of an explicit array (its centred copy stays in cache)."""


@dataclass(frozen=True)
class SampleMoments:
    """Moments of N training vectors F (N, n) and of G = F H^t (N, m).

    Attributes
    ----------
    count : int
        N.
    mean : (n,) ndarray
        mu = <f>.
    squares : (n,) ndarray
        sum over the samples of (f - mu)^2, per direction.
    seen_mean : (m,) ndarray
        <g> = H mu.
    seen_squares : (m, m) ndarray
        sum of (g - <g>) (g - <g>)^t: N H C H^t.
    cross : (m, n) ndarray
        sum of (g - <g>) (f - mu)^t: N H C.

    Examples
    --------
    >>> F = np.array([[1.0, 2.0], [3.0, 2.0], [2.0, 5.0]])
    >>> mom = sample_moments(F, np.array([[1.0, 1.0]]))
    >>> mom.mean.tolist(), mom.squares.tolist(), mom.cross.tolist()
    ([2.0, 3.0], [2.0, 6.0], [[2.0, 6.0]])
    """

    count: int
    mean: Array
    squares: Array
    seen_mean: Array
    seen_squares: Array
    cross: Array

    def merge(self, other: SampleMoments) -> SampleMoments:
        """The moments of both sets of samples (Chan, Golub and LeVeque's update).

        Examples
        --------
        >>> F, H = np.arange(12.0).reshape(4, 3) ** 2, np.ones((1, 3))
        >>> both = sample_moments(F[:1], H).merge(sample_moments(F[1:], H))
        >>> bool(np.allclose(both.cross, sample_moments(F, H).cross))
        True
        """
        a, b = self.count, other.count
        total = a + b
        weight = a * b / total
        step = other.mean - self.mean
        seen_step = other.seen_mean - self.seen_mean
        return SampleMoments(
            total,
            self.mean + step * (b / total),
            self.squares + other.squares + step * step * weight,
            self.seen_mean + seen_step * (b / total),
            self.seen_squares + other.seen_squares + np.outer(seen_step, seen_step) * weight,
            self.cross + other.cross + np.outer(seen_step, step) * weight,
        )


_blas = threading.Lock()
_blas_users: list[Any] = []
"""The BLAS limit in effect while any `sample_moments` runs (one entry per caller)."""


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """BLAS on one thread in the whole process while any caller is inside (threadpoolctl;
    the OpenBLAS of these wheels has no per-thread count), restored when the last leaves."""
    from threadpoolctl import threadpool_limits

    with _blas:
        _blas_users.append(threadpool_limits(limits=1, user_api="blas") if not _blas_users
                           else _blas_users[0])  # fmt: skip
    try:
        yield
    finally:
        with _blas:
            limiter = _blas_users.pop()
            if not _blas_users:
                limiter.restore_original_limits()


@cached_njit(nogil=True, error_model="numpy")
def _column_moments(F: Array, mean: Array, squares: Array) -> None:
    """mean = the columns' means of F (B, n), squares = their sums of (F - mean)^2."""
    rows, n = F.shape
    mean[:] = 0.0
    squares[:] = 0.0
    for i in range(rows):
        for j in range(n):
            mean[j] += F[i, j]
    for j in range(n):
        mean[j] /= rows
    for i in range(rows):
        for j in range(n):
            d = F[i, j] - mean[j]
            squares[j] += d * d


def _block(F: Array, lit: NDArray[np.intp] | None) -> tuple[Array, Array, Array, Array]:
    """A block's column moments and the columns H sees (made on a worker thread)."""
    mean, squares = np.empty(F.shape[1]), np.empty(F.shape[1])
    _column_moments(F, mean, squares)
    return F, mean, squares, F if lit is None else F[:, lit]


def _seen(block: tuple[Array, Array, Array, Array], H_lit: Array) -> SampleMoments:
    """A block's `SampleMoments` from `_block` (BLAS products, on the calling thread)."""
    F, mean, squares, F_lit = block
    G = F_lit @ H_lit.T  # (B, m)
    seen_mean = G.mean(axis=0)
    G -= seen_mean  # its rows sum to 0: G^t F = G^t (F - 1 mu^t)
    return SampleMoments(F.shape[0], mean, squares, seen_mean, G.T @ G, G.T @ F)


def sample_moments(samples: Any, H: Array) -> SampleMoments:
    """`SampleMoments` of training vectors and a system matrix, summed block by block.

    Parameters
    ----------
    samples : (N, n) ndarray or models.sample_rows.SampleRows
        The vectors (finite, N >= 1), or rows made block by block (`SampleRows.blocks`).
    H : (m, n) ndarray
        The system matrix; only the columns some light reaches are multiplied.

    Returns
    -------
    SampleMoments

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.sample_rows import SampleRows
    >>> spec = {"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 64}
    >>> rows = SampleRows([spec], hemisphere(30))
    >>> H = np.eye(3, rows.n)
    >>> streamed, whole = sample_moments(rows, H), sample_moments(rows.array(), H)
    >>> bool(np.allclose(streamed.cross, whole.cross)), streamed.count
    (True, 64)
    """
    H = np.asarray(H, dtype=np.float64)
    lit: NDArray[np.intp] | None = np.flatnonzero(np.any(H != 0.0, axis=0))
    if lit is not None and lit.size * 2 > H.shape[1]:
        lit = None  # most columns: multiply them all
    H_lit = H if lit is None else np.ascontiguousarray(H[:, lit])
    make: Callable[[int, tuple[int, int]], Array]
    if isinstance(samples, np.ndarray):
        N = samples.shape[0]
        blocks = [(lo, min(lo + _ARRAY_BLOCK_ROWS, N)) for lo in range(0, N, _ARRAY_BLOCK_ROWS)]

        def make(slot: int, block: tuple[int, int]) -> Array:
            return samples[block[0] : block[1]]
    else:
        blocks = samples.blocks()
        longest = max(hi - lo for lo, hi in blocks)
        buffers: dict[int, Array] = {}

        def make(slot: int, block: tuple[int, int]) -> Array:
            buffer = buffers.get(slot)
            if buffer is None:
                buffer = buffers[slot] = np.empty((longest, samples.n))
            out = buffer[: block[1] - block[0]]
            samples.fill(out, *block)
            return out

    shares: dict[int, SampleMoments] = {}

    def run(share: range) -> None:
        total: SampleMoments | None = None
        for i in share:
            part = _seen(_block(make(share.start, blocks[i]), lit), H_lit)
            total = part if total is None else total.merge(part)
        assert total is not None
        shares[share.start] = total

    with _one_blas_thread():
        run_in_shares(run, range(len(blocks)))
    total = None
    for start in sorted(shares):  # the shares in order: the same sums for the same cores
        total = shares[start] if total is None else total.merge(shares[start])
    assert total is not None
    return total
