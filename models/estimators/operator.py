"""The one way a linear estimator y = W v + b is applied: `LinearOperator`.

Prepared once for a dtype, it applies W to pixel vectors in rows (`Estimator.estimate`)
and to image tiles in columns (the service's image pipeline), in cache-sized blocks on
a thread pool, with one overflow rule (`LinearOperator.check_overflow`).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import OverflowRangeError

__all__ = ["LinearOperator", "run_in_shares"]


_BLOCK_BYTES = 1 << 22
"""Output bytes per block in `Estimator.estimate` (4 MiB), large enough to amortise the
call: OpenBLAS threads a GEMM of more than 2^18 multiply-adds, and with 256 KiB blocks the
fields of a 3-degree dome's 101 seen directions (49 lights, 50,000 pixels) took 9.3 CPU s
per Mpx (55 s wall at load 11) in 77 multithreaded calls, against 0.72 (3.9 s) in 4 MiB
blocks."""

_MIN_BLOCK_ROWS = 512
"""Fewest rows per block whatever the output width: on a hemisphere domain (n = 2353) the
256 KiB rule gave 64-row blocks, and 157 small GEMMs of 10,000 pixels took 5.3 s against
0.2 s in 1,024-row blocks (multithreaded OpenBLAS under load: a thread start per call)."""

_PARALLEL_MIN_ROWS = 1 << 15
"""Below this many pixels `Estimator.estimate` runs on the calling thread only."""

_SERIAL_MADDS = 1 << 18
"""Multiply-adds per row block that OpenBLAS computes on the calling thread (its default
threshold, GEMM_MULTITHREAD_THRESHOLD 4 x 65,536). Above it the GEMM wakes the BLAS
pool, whose threads then spin for about 0.1 s (2^28 cycles): a service estimating
10,000 pixels of 90 angles 70 times a second in one 7.2M multiply-add GEMM spent 12 of
its 18 CPU ms per request there. In blocks under it the pool sleeps, and the threads of
`LinearOperator.apply` are the only parallelism (no second level): 10,000 x 7 -> 90
float32 pixels took 1.4 CPU ms instead of 13 (in process, 100 calls 10 ms apart, load 8),
and 4M pixels on two threads 2.7-4.4 Mpx/s against 0.6-0.8."""

_SERIAL_MIN_ROWS = 128
"""Fewest rows of a block under `_SERIAL_MADDS`: a wider operator (a hemisphere domain's
thousands of outputs) keeps the large multithreaded blocks of `_BLOCK_BYTES`."""


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_in_shares(run: Callable[[range], object], starts: range) -> None:
    """``run(part)`` on one contiguous share of the block ``starts`` per core, side by side.

    Examples
    --------
    >>> done = []
    >>> run_in_shares(lambda part: done.extend(part), range(0, 10, 2))
    >>> sorted(done)
    [0, 2, 4, 6, 8]
    """
    workers = min(default_workers(), len(starts))
    if workers <= 1:
        run(starts)
        return
    share = -(-len(starts) // workers)
    parts = [starts[i : i + share] for i in range(0, len(starts), share)]
    with ThreadPoolExecutor(max_workers=len(parts)) as pool:
        list(pool.map(run, parts))


class LinearOperator:
    """y = W v + b for many vectors v at once, prepared for one dtype.

    The one way a linear estimator is applied: to pixel vectors in rows (``v`` (P, m) ->
    ``y`` (P, k), `Estimator.estimate`) and to image tiles in columns (``v`` (m, Q) ->
    ``y`` (k, Q), the service's tiled float32 image path), with one overflow rule.

    Overflow rule: finite pixel values whose product leaves the dtype's range overflow.
    The bound ``max|v| * max_i sum_j |W_ij| + max|b| <= max(dtype) / 2`` proves, from the
    m inputs alone, that no result of a batch can; only a batch that fails the bound has
    its results looked at (``headroom`` multiplies the bound and the results, for a gain
    applied afterwards). An overflowing batch gives inf (``overflow="inf"``) or an
    `OverflowRangeError` (``overflow="raise"``).

    Parameters
    ----------
    W : (k, m) array_like
        The map.
    b : (k,) array_like, optional
        The offset (zero when omitted).
    dtype : {numpy.float32, numpy.float64}
        The dtype of the vectors and results.
    headroom : float, optional
        Factor (>= 1) by which the results are scaled afterwards (a channel gain).

    Examples
    --------
    >>> op = LinearOperator(np.array([[1.0, 2.0], [0.0, 1.0]]), np.array([0.5, 0.0]), np.float64)
    >>> op.apply(np.array([[1.0, 1.0]]), np.empty((1, 2))).tolist()
    [[3.5, 1.0]]
    >>> op.apply(np.array([[1.0], [1.0]]), np.empty((2, 1)), layout="columns").ravel().tolist()
    [3.5, 1.0]
    >>> op.apply(np.full((1, 2), 1e308), np.empty((1, 2)), overflow="raise")
    Traceback (most recent call last):
    ...
    models.errors.OverflowRangeError: the pixel values reach magnitude 1e+308, ...
    """

    def __init__(
        self, W: ArrayLike, b: ArrayLike | None, dtype: Any, *, headroom: float = 1.0
    ) -> None:
        self.dtype = np.dtype(dtype)
        W64 = np.asarray(W, dtype=np.float64)
        k = W64.shape[0]
        b64 = np.zeros(k) if b is None else np.asarray(b, dtype=np.float64)
        self.k, self.m = int(k), int(W64.shape[1])
        self.affine = bool(np.any(b64))
        # rows: v (P, m) @ W^t (m, k) is one GEMM; with an offset, [W^t; b^t] (m + 1, k)
        # applied to [v, 1] adds b inside the same GEMM
        rows = np.vstack([W64.T, b64]) if self.affine else W64.T
        self._rows = np.ascontiguousarray(rows, dtype=self.dtype)
        # columns: W (k, m) @ v (m, Q): OpenBLAS runs this shape well on several threads,
        # while (Q, m) @ (m, k) straight into fresh output pages was measured several
        # times slower
        self._columns = np.ascontiguousarray(W64, dtype=self.dtype)
        self._offset = np.asarray(b64, dtype=self.dtype)[:, None]
        self.row_norm = float(np.max(np.abs(W64).sum(axis=1), initial=0.0))
        self.headroom = float(headroom)
        self._bound_offset = float(np.max(np.abs(b64), initial=0.0))
        self._safe = float(np.finfo(self.dtype).max) / 2

    def apply(
        self,
        v: NDArray[Any],
        out: NDArray[Any],
        *,
        layout: Literal["rows", "columns"] = "rows",
        workers: int = 1,
        overflow: Literal["inf", "raise"] = "inf",
    ) -> NDArray[Any]:
        """out = W v + b for every vector.

        Parameters
        ----------
        v : (P, m) or (m, Q) ndarray
            Finite vectors of the operator's dtype, in rows or in columns.
        out : (P, k) or (k, Q) ndarray
            Output of the operator's dtype (written and returned): C-contiguous in rows;
            in columns any view whose rows or columns are contiguous (e.g. the transpose
            of a (Q, k) block of a larger output: the product writes it directly).
        layout : {"rows", "columns"}
            Where the vectors are.
        workers : int
            Threads for large batches in rows (the product releases the GIL).
        overflow : {"inf", "raise"}
            See the class's overflow rule.

        Returns
        -------
        out : ndarray

        Raises
        ------
        OverflowRangeError
            With ``overflow="raise"``, for a batch whose results leave the range.
        """
        if layout == "columns":
            # finite values beyond the float range give inf, for the rule to judge
            with np.errstate(over="ignore", invalid="ignore"):
                np.matmul(self._columns, v, out=out)
                if self.affine:
                    out += self._offset
        else:
            self._apply_rows(v, out, workers)
        if overflow == "raise":
            self.check_overflow(v, out)
        return out

    def check_overflow(self, v: NDArray[Any], out: NDArray[Any]) -> None:
        """Raise `OverflowRangeError` if the results ``out`` of ``v`` overflow (the rule)."""
        peak = float(max(v.max(), -v.min())) if v.size else 0.0
        if (peak * self.row_norm + self._bound_offset) * self.headroom <= self._safe:
            return
        with np.errstate(over="ignore", invalid="ignore"):
            largest = float(np.max(np.abs(out), initial=0.0)) * self.headroom
        if math.isfinite(largest) and largest <= float(np.finfo(self.dtype).max):
            return
        raise OverflowRangeError(
            f"the pixel values reach magnitude {peak:.3g}, which this estimator (largest "
            f"absolute row sum {self.row_norm:.3g}) takes beyond the {self.dtype.name} range "
            "(the estimate would overflow); expected pixel values on the scale of the rig's",
            peak,
        )

    def _apply_rows(self, v: NDArray[Any], out: NDArray[Any], workers: int) -> None:
        """out = v @ W^t (+ b) in row blocks (`_SERIAL_MADDS`), split over `workers` threads."""
        P, n = out.shape
        m = v.shape[1]
        operator = self._rows
        affine = self.affine
        if n == 1:  # one output (a relit value): a matrix-vector product, measured 2x faster
            with np.errstate(over="ignore", invalid="ignore"):
                np.matmul(v, self._columns[0], out=out[:, 0])
                if affine:
                    out += self._offset[:, 0]
            return
        serial = _SERIAL_MADDS // ((m + affine) * n)
        if serial >= _SERIAL_MIN_ROWS:  # single-threaded BLAS blocks (see _SERIAL_MADDS)
            rows = serial
        else:
            rows = max(_MIN_BLOCK_ROWS, _BLOCK_BYTES // (n * out.itemsize))

        def run(lo: int, hi: int) -> None:
            if affine:
                augmented = np.ones((rows, m + 1), dtype=v.dtype)
            for start in range(lo, hi, rows):
                stop = min(start + rows, hi)
                if affine:
                    block_v = augmented[: stop - start]
                    block_v[:, :m] = v[start:stop]
                else:
                    block_v = v[start:stop]
                # finite values beyond the float range give inf, for the rule to judge
                with np.errstate(over="ignore", invalid="ignore"):
                    np.matmul(block_v, operator, out=out[start:stop])

        if workers <= 1 or P < _PARALLEL_MIN_ROWS:
            run(0, P)
            return
        edges = np.linspace(0, P, workers + 1).astype(np.int64)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run, int(lo), int(hi)) for lo, hi in itertools.pairwise(edges)]
            for future in futures:
                future.result()
