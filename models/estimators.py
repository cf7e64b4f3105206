"""Linear BRDF estimators rho_hat = W v + b, trained once and applied at GEMM speed.

With v = H rho + n (H the (m, n) system matrix, n noise uncorrelated with rho) the
patent's three estimators, and an affine variant, are:

- ``inverse``: W = H^-1 for a square, well-conditioned H (claim 1);
- ``pseudo_inverse``: W = H^+, the Moore-Penrose pseudo-inverse of H's numerical rank;
- ``wiener``: W = R H^t (H R H^t + R_nn)^-1, R = <rho rho^t> over the training samples,
  R_nn = <n n^t> from the noise model (eq. 22); without noise it equals
  <rho v^t><v v^t>^-1 computed from the samples (eq. 15);
- ``wiener_affine``: the linear MMSE estimator with a mean: mu = <rho>, C the samples'
  covariance, W = C H^t (H C H^t + R_nn)^-1 and b = mu - W H mu.
- ``wiener_mixture``: the MMSE estimator under a Gaussian-mixture prior (issue 10;
  docs/method.md, 'The mixture prior'): K components (pi_k, mu_k, C_k), one per sample set
  or from a k-means split, each with its affine W_k, b_k and S_k = H C_k H^t + R_nn; rho_hat(v) =
  sum_k w_k(v) (W_k v + b_k) with w_k proportional to pi_k N(v; H mu_k, S_k), computed in
  log space; with the posterior weights and the posterior error std per pixel. It is the
  one non-linear estimator here (`MixtureEstimator`).

The systems are solved, never inverted: the symmetric positive definite
H R H^t + R_nn is equilibrated (scaled to unit diagonal) and Cholesky-factored after its
condition number has been checked. Every estimator carries its predicted error: the error
covariance E = <(rho - rho_hat)(rho - rho_hat)^t> under the training prior and the noise
model (R - W H R for wiener, C - W H C for wiener_affine, and
(I - W H) R (I - W H)^t + W R_nn W^t for the others), its per-angle standard deviation
and the predicted RMSE sqrt(trace(E) / n).

Offers
------
- `Estimator`: the trained value (W, b, angles, method, noise model, summary, predicted
  error) with `Estimator.estimate` and `Estimator.to_stored` / `Estimator.from_stored`.
- `MixtureEstimator`, `MixturePosterior`: the ``wiener_mixture`` value and what its
  `MixtureEstimator.posterior` returns (mean, weights, error std).
- `train`: the dispatcher over `METHODS` (name -> training function on validated
  inputs; adding a method is one function and one entry) and ``wiener_mixture``.
- `LinearOperator`: y = W v + b prepared for one dtype, the one way to apply a linear
  estimator: to pixel vectors in rows (`Estimator.estimate`) and to image tiles in
  columns (the service's image pipeline), with one overflow rule.
- `MAX_CONDITION_INVERSE`, `MAX_CONDITION_SYSTEM`: the conditioning thresholds.

Reference: the patent's eqs. 7-22 (claims 1-3); the affine form is the standard linear
MMSE estimator with a non-zero prior mean; the mixture form is the MMSE estimator of a
Gaussian-mixture prior under a linear Gaussian model (e.g. C. M. Bishop, Pattern
Recognition and Machine Learning, 2006, sections 2.3.3 and 9.2), with the posterior
covariance of a mixture (the law of total variance).
"""

from __future__ import annotations

import copy
import itertools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix, pixel_vectors
from models.errors import (
    IllConditionedError,
    InvalidInputError,
    OverflowRangeError,
    ShapeError,
    UnknownNameError,
)
from models.grid import AngleGrid
from models.noise import NoiseModel, noise_from_spec
from models.system import singular_value_ratio

__all__ = [
    "MAX_COMPONENTS",
    "MAX_CONDITION_INVERSE",
    "MAX_CONDITION_SYSTEM",
    "METHODS",
    "Estimator",
    "LinearOperator",
    "MixtureEstimator",
    "MixturePosterior",
    "train",
]

_EPS = float(np.finfo(np.float64).eps)

MAX_CONDITION_INVERSE = 1.0 / math.sqrt(_EPS)
"""Largest 2-norm condition number of H accepted by ``inverse`` and ``pseudo_inverse``
(about 6.7e7). Beyond it half of float64's digits are lost to round-off in W, and pixel
values known to float32 precision (about 1e-7) no longer determine rho at all."""

MAX_CONDITION_SYSTEM = 1.0 / (1e4 * _EPS)
"""Largest condition number (after scaling to unit diagonal) of H R H^t + R_nn accepted
by the Wiener estimators (about 4.5e11): Cholesky is backward stable, so the relative
round-off error of W stays below cond * eps = 1e-4."""

_BLOCK_BYTES = 1 << 18
"""Output bytes per block in `Estimator.estimate` (256 KiB): small enough for the L2 cache
and for one BLAS call on it to stay single-threaded, large enough to amortise the call."""

_PARALLEL_MIN_ROWS = 1 << 15
"""Below this many pixels `Estimator.estimate` runs on the calling thread only."""


def _json_float(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    array = np.array(array, dtype=np.float64, copy=True, order="C")
    array.flags.writeable = False
    return array


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True, eq=False)
class Estimator:
    """A trained linear estimator rho_hat = W v + b.

    Parameters
    ----------
    W : (n, m) array_like
        The estimation matrix.
    b : (n,) array_like
        The offset (zero except for ``wiener_affine``).
    angles_deg : (n,) array_like or AngleGrid
        The incidence angles of the estimated BRDF, in degrees.
    method : str
        The training method, a key of `METHODS`.
    noise : NoiseModel or mapping or None
        The noise model assumed in training (its JSON form is accepted).
    summary : dict
        JSON-able training summary: ``sample_count``, ``condition_number_H``,
        ``condition_number_system``, ``rank_H``, ``max_condition_number``, ``prior``,
        ``m``, ``n``, ``predicted_rmse``.
    error_covariance : (n, n) array_like
        The predicted error covariance under the training prior.

    The arrays are stored as read-only float64 copies. Two estimators are equal when
    all their parts are.

    Examples
    --------
    >>> W = Estimator(np.eye(2), np.zeros(2), [0.0, 10.0], 'inverse', None, {}, np.zeros((2, 2)))
    >>> W.estimate(np.array([[1.0, 2.0]], dtype=np.float32))
    array([[1., 2.]], dtype=float32)
    >>> W.m, W.n, W.predicted_rmse
    (2, 2, 0.0)
    """

    W: NDArray[np.float64]
    b: NDArray[np.float64]
    angles_deg: NDArray[np.float64]
    method: str
    noise: NoiseModel
    summary: dict[str, Any]
    error_covariance: NDArray[np.float64]
    _operator: dict[Any, LinearOperator] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        W = finite_array(self.W, "estimator matrix W")
        if W.ndim != 2 or 0 in W.shape:
            raise ShapeError(f"estimator matrix W must be a non-empty (n, m) matrix, got {W.shape}")
        n = W.shape[0]
        b = finite_array(self.b, "estimator offset b")
        if b.shape != (n,):
            raise ShapeError(
                f"estimator offset b must have shape ({n},) for W {W.shape}, got {b.shape}"
            )
        angles = (
            self.angles_deg.degrees if isinstance(self.angles_deg, AngleGrid) else self.angles_deg
        )
        angles = finite_array(angles, "estimator angles_deg")
        if angles.shape != (n,):
            raise ShapeError(
                f"estimator angles_deg must have shape ({n},) for W {W.shape}, got {angles.shape}"
            )
        E = finite_array(self.error_covariance, "estimator error_covariance")
        if E.shape != (n, n):
            raise ShapeError(
                f"estimator error_covariance must have shape ({n}, {n}), got {E.shape}"
            )
        if not isinstance(self.method, str) or self.method not in METHODS:
            raise UnknownNameError(
                f"unknown estimator method {self.method!r}; expected one of {list(METHODS)}"
            )
        if not isinstance(self.summary, Mapping):
            raise InvalidInputError(f"estimator summary must be a mapping, got {self.summary!r}")
        W, b = _read_only(W), _read_only(b)
        set_(self, "W", W)
        set_(self, "b", b)
        set_(self, "angles_deg", _read_only(angles))
        set_(self, "error_covariance", _read_only(E))
        set_(self, "noise", noise_from_spec(self.noise))
        set_(self, "summary", copy.deepcopy(dict(self.summary)))
        # the operands of the product, cast once per dtype
        set_(
            self,
            "_operator",
            {np.dtype(t): LinearOperator(W, b, t) for t in (np.float32, np.float64)},
        )

    @property
    def n(self) -> int:
        """int: the number of angles of the estimated BRDF."""
        return int(self.W.shape[0])

    @property
    def m(self) -> int:
        """int: the number of illuminations (pixel values per estimate)."""
        return int(self.W.shape[1])

    @property
    def error_std(self) -> NDArray[np.float64]:
        """(n,) ndarray: the predicted standard deviation of the error at each angle."""
        return np.sqrt(np.clip(np.diag(self.error_covariance), 0.0, None))

    @property
    def predicted_rmse(self) -> float:
        """float: the predicted RMSE over the angles, sqrt(trace(E) / n)."""
        return math.sqrt(max(float(np.trace(self.error_covariance)), 0.0) / self.n)

    def estimate(
        self,
        v: ArrayLike,
        *,
        out: NDArray[Any] | None = None,
        workers: int | None = None,
        overflow: Literal["inf", "raise"] = "inf",
    ) -> NDArray[Any]:
        """Estimate BRDFs from pixel values: rho_hat = W v + b.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel values, one vector of m values per pixel on the last axis. float32 stays
            float32 (computed with a float32 copy of W); other real types give float64.
        out : (..., n) ndarray, optional
            A C-contiguous array of the result's shape and dtype to write into (reusing
            one avoids the page faults of a fresh allocation for large batches).
        workers : int, optional
            Threads to use for large batches (default: the CPUs available). The matrix
            product releases the GIL, so the threads run in parallel.
        overflow : {"inf", "raise"}
            What a product that leaves the floating-point range gives: inf, or an
            `OverflowRangeError` (`LinearOperator.apply`).

        Returns
        -------
        rho_hat : (..., n) ndarray
            The estimated BRDFs on `angles_deg` (inf where finite pixel values are so
            large that the product leaves the floating-point range).

        Raises
        ------
        OverflowRangeError
            With ``overflow="raise"``, if the product leaves the floating-point range.
        ShapeError
            If the last axis of `v` does not hold m values.
        NonFiniteError
            If `v` holds NaN or inf.
        InvalidInputError
            If `v` is not real-valued.
        """
        v = pixel_vectors(v if isinstance(v, np.ndarray) else np.asarray(v), self.m)
        m = self.m
        shape = (*v.shape[:-1], self.n)
        if out is None:
            out = np.empty(shape, dtype=v.dtype)
        elif not (
            isinstance(out, np.ndarray)
            and out.shape == shape
            and out.dtype == v.dtype
            and out.flags.c_contiguous
            and out.flags.writeable
        ):
            raise ShapeError(
                f"out must be a writeable C-contiguous {v.dtype} array of shape {shape}, got "
                + (f"{out.dtype} {out.shape}" if isinstance(out, np.ndarray) else repr(out))
            )
        if np.may_share_memory(out, v):
            raise InvalidInputError("out must not share memory with the pixel values v")
        self._operator[v.dtype].apply(
            v.reshape(-1, m),
            out.reshape(-1, self.n),
            workers=_default_workers() if workers is None else max(1, int(workers)),
            overflow=overflow,
        )
        return out

    def to_stored(self) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        """Return the estimator's arrays and JSON-able metadata.

        Returns
        -------
        arrays : dict of str to ndarray
            ``W`` (n, m), ``b`` (n,) and ``error_covariance`` (n, n).
        metadata : dict
            ``kind`` ("linear"), ``method``, ``angles_deg``, ``noise`` (its JSON form) and
            ``summary``.
        """
        arrays = {"W": self.W, "b": self.b, "error_covariance": self.error_covariance}
        metadata = {
            "kind": "linear",
            "method": self.method,
            "angles_deg": [float(x) for x in self.angles_deg],
            "noise": self.noise.to_spec(),
            "summary": copy.deepcopy(self.summary),
        }
        return arrays, metadata

    @classmethod
    def from_stored(cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]) -> Estimator:
        """Rebuild an estimator from the output of `to_stored`.

        Parameters
        ----------
        arrays : mapping of str to array_like
            ``W`` (n, m), ``b`` (n,) and ``error_covariance`` (n, n).
        metadata : mapping
            ``kind`` (must be ``"linear"``), ``method``, ``angles_deg``, ``summary`` and
            optionally ``noise`` (its JSON form; absent or null for none).

        Returns
        -------
        Estimator
            Equal to the estimator that was stored.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a linear estimator or a part is missing.
        """
        kind = metadata.get("kind") if isinstance(metadata, Mapping) else None
        if kind != "linear":
            raise InvalidInputError(f"stored estimator is of kind {kind!r}, expected 'linear'")
        missing = [k for k in ("W", "b", "error_covariance") if k not in arrays]
        missing += [k for k in ("method", "angles_deg", "summary") if k not in metadata]
        if missing:
            raise InvalidInputError(f"stored linear estimator lacks {missing}")
        return cls(
            W=arrays["W"],
            b=arrays["b"],
            angles_deg=metadata["angles_deg"],
            method=metadata["method"],
            noise=noise_from_spec(metadata.get("noise")),
            summary=metadata["summary"],
            error_covariance=arrays["error_covariance"],
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Estimator):
            return NotImplemented
        return (
            self.method == other.method
            and self.noise == other.noise
            and self.summary == other.summary
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in ("W", "b", "angles_deg", "error_covariance")
            )
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"Estimator(method={self.method!r}, n={self.n}, m={self.m}, "
            f"noise={self.noise.to_spec()!r}, predicted_rmse={self.predicted_rmse:.4g})"
        )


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
            C-contiguous output of the operator's dtype (written and returned).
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
        """out = v @ W^t (+ b), in cache-sized row blocks, split over `workers` threads."""
        P, n = out.shape
        m = v.shape[1]
        operator = self._rows
        affine = self.affine
        rows = max(64, _BLOCK_BYTES // (n * out.itemsize))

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


# --- training --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Prior:
    """Moments of the training samples: count N, mean mu (n,), the correlation
    R = <rho rho^t> (n, n) and the covariance C = R - mu mu^t (n, n)."""

    count: int
    mu: NDArray[np.float64]
    R: NDArray[np.float64]
    C: NDArray[np.float64]


def _prior(samples: NDArray[np.float64] | None, centred: bool) -> _Prior | None:
    if samples is None:
        return None
    N = samples.shape[0]
    mu = samples.mean(axis=0)
    if centred:
        centred_samples = samples - mu
        C = centred_samples.T @ centred_samples / N
        R = C + np.outer(mu, mu)
    else:
        R = samples.T @ samples / N
        C = R - np.outer(mu, mu)
    return _Prior(N, mu, R, C)


def _samples(samples: ArrayLike | None, n: int) -> NDArray[np.float64] | None:
    if samples is None:
        return None
    S = finite_array(samples, "training samples")
    if S.ndim != 2 or S.shape[1] != n or S.shape[0] == 0:
        raise ShapeError(
            f"training samples must have shape (N, {n}) with N >= 1 (one BRDF on the grid per "
            f"row), got {S.shape}"
        )
    return S


def _angles(angles_deg: ArrayLike | AngleGrid | None, n: int) -> NDArray[np.float64]:
    if angles_deg is None:
        return np.arange(n, dtype=np.float64)
    if isinstance(angles_deg, AngleGrid):
        angles_deg = angles_deg.degrees
    angles = finite_array(angles_deg, "angles_deg")
    if angles.shape != (n,):
        raise ShapeError(f"angles_deg must have {n} angles (H has {n} columns), got {angles.shape}")
    return angles


def _singular_values(H: NDArray[np.float64]) -> NDArray[np.float64]:
    return scipy.linalg.svdvals(H)


_condition = singular_value_ratio


def _solve_spd(
    A: NDArray[np.float64], B: NDArray[np.float64], what: str, zero_row: str
) -> tuple[NDArray, float]:
    """Solve A X = B for symmetric positive definite A after scaling A to unit diagonal.

    Returns X and the condition number of the scaled A; refuses a singular or
    ill-conditioned A with `IllConditionedError`. `zero_row` says in words what a zero
    diagonal entry of A means for its illumination.
    """
    A = (A + A.T) / 2.0
    if not np.all(np.isfinite(A)):
        raise IllConditionedError(
            f"{what} overflows (entries beyond float64 range): the system matrix, samples "
            "or noise are too large; rescale them (e.g. intensities or sensitivity)",
            math.inf,
        )
    d = np.diag(A).copy()
    if np.any(d <= 0.0):
        i = int(np.flatnonzero(d <= 0.0)[0])
        raise IllConditionedError(
            f"{what} is singular: illumination {i} {zero_row} and there is no noise to "
            "regularise it; remove it, or give more varied samples, or a noise model",
            math.inf,
        )
    scale = 1.0 / np.sqrt(d)
    A_scaled = A * np.outer(scale, scale)
    try:
        eigenvalues = np.linalg.eigvalsh(A_scaled)
    except np.linalg.LinAlgError:
        raise IllConditionedError(
            f"{what} has no reliable eigenvalues (LAPACK did not converge)", math.inf
        ) from None
    condition = float(eigenvalues[-1] / eigenvalues[0]) if eigenvalues[0] > 0 else math.inf
    if not condition <= MAX_CONDITION_SYSTEM:
        raise IllConditionedError(
            f"{what} is singular or ill-conditioned (condition number {condition:.3g} after "
            f"scaling, limit {MAX_CONDITION_SYSTEM:.3g}): the training samples do not excite "
            "every direction the illuminations see; give more varied samples or a noise model",
            condition,
        )
    try:
        factor = scipy.linalg.cho_factor(A_scaled, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise IllConditionedError(
            f"{what} is not positive definite (Cholesky failed)", condition
        ) from None
    Y = scipy.linalg.cho_solve(factor, B * scale[:, None], check_finite=False)
    return Y * scale[:, None], condition


def _symmetric(E: NDArray[np.float64]) -> NDArray[np.float64]:
    return (E + E.T) / 2.0


def _summary(
    H: NDArray[np.float64],
    svals: NDArray[np.float64],
    prior: _Prior | None,
    condition_system: float,
    max_condition: float,
    rank: int,
    E: NDArray[np.float64],
) -> dict[str, Any]:
    m, n = H.shape
    return {
        "sample_count": 0 if prior is None else prior.count,
        "m": m,
        "n": n,
        "condition_number_H": _json_float(_condition(svals)),
        "rank_H": rank,
        "condition_number_system": _json_float(condition_system),
        "max_condition_number": max_condition,
        "prior": "none" if prior is None else "samples",
        "predicted_rmse": math.sqrt(max(float(np.trace(E)), 0.0) / n),
    }


def _direct_error(
    W: NDArray[np.float64], H: NDArray[np.float64], prior: _Prior | None, R_nn: NDArray
) -> NDArray[np.float64]:
    """(I - W H) R (I - W H)^t + W R_nn W^t; the first term needs the prior."""
    E = W @ R_nn @ W.T
    if prior is not None:
        bias = np.eye(H.shape[1]) - W @ H
        E = E + bias @ prior.R @ bias.T
    return _symmetric(E)


def _numerical_rank(svals: NDArray[np.float64], shape: tuple[int, int]) -> int:
    # the LAPACK / NumPy convention: singular values below max(m, n) eps s_max are zero
    return int(np.count_nonzero(svals > max(shape) * _EPS * svals[0]))


def _direct_estimator(
    method: str,
    W: NDArray[np.float64],
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
    svals: NDArray[np.float64],
    condition: float,
    rank: int,
) -> Estimator:
    """The estimator of a W computed from H alone (inverse, pseudo-inverse), with its
    predicted error under the samples' prior when samples are given."""
    prior = _prior(samples, centred=False)
    R_nn = noise.covariance(H, None if prior is None else prior.R)
    E = _direct_error(W, H, prior, R_nn)
    summary = _summary(H, svals, prior, condition, MAX_CONDITION_INVERSE, rank, E)
    return Estimator(W, np.zeros(H.shape[1]), angles_deg, method, noise, summary, E)


def _train_inverse(
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
) -> Estimator:
    """W = H^-1 for a square, well-conditioned H (claim 1); see `train`."""
    m, n = H.shape
    svals = _singular_values(H)
    condition = _condition(svals)
    if m != n:
        raise IllConditionedError(
            f"inverse needs a square system matrix, but H is {m} x {n} ({m} illuminations, "
            f"{n} angles); use pseudo_inverse or wiener, or a grid of {m} angles",
            _json_float(condition),
        )
    if not condition <= MAX_CONDITION_INVERSE:
        raise IllConditionedError(
            f"H is singular or ill-conditioned (condition number {condition:.3g}, limit "
            f"{MAX_CONDITION_INVERSE:.3g}); its inverse would amplify noise and round-off "
            "beyond use; use wiener with training samples",
            condition,
        )
    W = scipy.linalg.solve(H, np.eye(n), check_finite=False)  # the estimator is H^-1 itself
    return _direct_estimator("inverse", W, H, samples, noise, angles_deg, svals, condition, n)


def _train_pseudo_inverse(
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
) -> Estimator:
    """W = H^+ (Moore-Penrose, of H's numerical rank); see `train`.

    Singular values below max(m, n) eps s_max count as zero; the condition number of the
    part kept, s_max / s_rank, must not exceed `MAX_CONDITION_INVERSE`.
    """
    U, svals, Vt = scipy.linalg.svd(H, full_matrices=False, check_finite=False)
    rank = _numerical_rank(svals, H.shape)
    if rank == 0:
        raise IllConditionedError("H is zero: no illumination lights any grid angle", math.inf)
    condition_kept = float(svals[0] / svals[rank - 1])
    if condition_kept > MAX_CONDITION_INVERSE:
        raise IllConditionedError(
            f"H is ill-conditioned: its singular values fall to {svals[rank - 1]:.3g} against "
            f"{svals[0]:.3g} (condition number {condition_kept:.3g}, limit "
            f"{MAX_CONDITION_INVERSE:.3g}); the pseudo-inverse would amplify noise beyond use; "
            "use wiener with training samples",
            condition_kept,
        )
    W = (Vt[:rank].T / svals[:rank]) @ U[:, :rank].T
    return _direct_estimator(
        "pseudo_inverse", W, H, samples, noise, angles_deg, svals, condition_kept, rank
    )


def _mmse_estimator(
    method: str,
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
    centred: bool,
) -> Estimator:
    """The linear MMSE estimator of the samples' prior: with S the correlation R
    (``centred=False``, b = 0) or the covariance C (``centred=True``, b = mu - W H mu),
    W = S H^t (H S H^t + R_nn)^-1 and the error covariance S - W H S.

    Relative noise always takes its power from R = <rho rho^t> (the signal power).
    """
    if samples is None:
        raise InvalidInputError(
            f"{method} learns from training samples: give samples, an (N, n) array of BRDFs "
            "on the grid"
        )
    prior = _prior(samples, centred)
    assert prior is not None
    if centred:
        S, name, zero_row = prior.C, "H C H^t + R_nn", "does not vary over the training samples"
    else:
        S, name, zero_row = prior.R, "H R H^t + R_nn", "gives no signal on the training samples"
    R_nn = noise.covariance(H, prior.R)
    HS = H @ S  # (m, n); H S H^t + R_nn is symmetric, so W^t solves it against H S
    X, condition = _solve_spd(HS @ H.T + R_nn, HS, name, zero_row)
    W = X.T
    b = prior.mu - W @ (H @ prior.mu) if centred else np.zeros(H.shape[1])
    E = _symmetric(S - W @ HS)
    svals = _singular_values(H)
    summary = _summary(
        H, svals, prior, condition, MAX_CONDITION_SYSTEM, _numerical_rank(svals, H.shape), E
    )
    return Estimator(W, b, angles_deg, method, noise, summary, E)


def _train_wiener(
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
) -> Estimator:
    """W = R H^t (H R H^t + R_nn)^-1 with R = <rho rho^t> (eq. 22); see `train`."""
    return _mmse_estimator("wiener", H, samples, noise, angles_deg, centred=False)


def _train_wiener_affine(
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
) -> Estimator:
    """W = C H^t (H C H^t + R_nn)^-1, b = mu - W H mu (mean and covariance); see `train`."""
    return _mmse_estimator("wiener_affine", H, samples, noise, angles_deg, centred=True)


Trainer = Callable[[NDArray, NDArray | None, NoiseModel, NDArray], Estimator]

METHODS: dict[str, Trainer] = {
    "inverse": _train_inverse,
    "pseudo_inverse": _train_pseudo_inverse,
    "wiener": _train_wiener,
    "wiener_affine": _train_wiener_affine,
}
"""The linear training methods by name; each takes (H, samples or None, noise model,
angles). ``wiener_mixture`` (`MixtureEstimator`) is the one non-linear method of `train`."""


def train(
    method: str,
    H: ArrayLike,
    samples: ArrayLike | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    angles_deg: ArrayLike | AngleGrid | None = None,
    *,
    components: int | None = None,
    weights: ArrayLike | None = None,
    labels: Sequence[str] | None = None,
) -> Estimator | MixtureEstimator:
    """Train an estimator.

    Parameters
    ----------
    method : str
        ``inverse``, ``pseudo_inverse``, ``wiener``, ``wiener_affine`` (see `METHODS`) or
        ``wiener_mixture``.
    H : (m, n) array_like
        The system matrix.
    samples : (N, n) array_like, or sequence of (N_k, n) array_like, optional
        Training BRDFs on the grid. Required by the Wiener methods; for the others they
        are the prior of the predicted error (without them only the noise term is
        predicted and ``summary["prior"]`` is ``"none"``). For ``wiener_mixture``: a
        sequence of K sets, one component each, or one set split into `components`.
    noise : NoiseModel or mapping or None
        The noise model or its JSON form (None: no noise). Relative noise needs samples;
        for ``wiener_mixture`` its R_nn = diag(r^2 diag(H R H^t)) takes R = <rho rho^t>
        over all samples pooled (docs/method.md, 'The mixture prior'), one R_nn for all components.
    angles_deg : (n,) array_like or AngleGrid, optional
        The grid's angles in degrees (default: the indices 0 .. n-1).
    components : int, optional
        ``wiener_mixture`` with one set: split it into this many components by k-means++
        in BRDF space (fixed seed; default 1).
    weights : (K,) array_like, optional
        ``wiener_mixture``: the prior weights pi_k (positive, normalised here; default
        proportional to the components' sample counts).
    labels : sequence of str, optional
        ``wiener_mixture``: a name per component (default ``"component k"``).

    Returns
    -------
    Estimator or MixtureEstimator
        A `MixtureEstimator` for ``wiener_mixture``: its predicted error is measured on
        the training samples themselves, seen through H with noise drawn from the noise
        model (fixed seed) and estimated, each component weighted by pi_k.

    Raises
    ------
    UnknownNameError
        For an unknown method.
    IllConditionedError
        For a non-square, singular or ill-conditioned H (inverse, pseudo_inverse) or a
        singular or ill-conditioned H R H^t + R_nn (wiener, wiener_affine); it carries
        the condition number.
    ShapeError, NonFiniteError, InvalidInputError
        For inputs of the wrong shape, with NaN or inf, or missing samples.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.reflectance import sample_brdfs
    >>> from models.system import system_matrix
    >>> grid = AngleGrid.from_range(0, 89, 1)
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10) for c in range(15, 80, 10)]
    >>> H = system_matrix(rig, grid)
    >>> values = {'rho_d': [0.1, 0.5, 0.9], 'rho_s': [0.1, 0.5], 'alpha': [0.1, 0.3]}
    >>> samples = sample_brdfs('ward', grid, 45.0, values)
    >>> W = train('wiener', H, samples, {'relative': 0.02}, angles_deg=grid)
    >>> W.method, W.W.shape, round(W.predicted_rmse, 4)
    ('wiener', (90, 7), 0.0479)
    >>> W.estimate(H @ samples[0]).shape
    (90,)
    """
    if method == "wiener_mixture":
        H = matrix(H, "system matrix H")
        n = H.shape[1]
        sets = _component_samples(samples, n, components)
        if labels is None:
            labels = [f"component {k}" for k in range(len(sets))]
        elif len(labels) != len(sets):
            raise InvalidInputError(
                f"{len(sets)} components need {len(sets)} labels, got {len(labels)}"
            )
        return _train_wiener_mixture(
            H, sets, noise_from_spec(noise), _angles(angles_deg, n), weights, list(labels)
        )
    trainer = METHODS.get(method) if isinstance(method, str) else None
    if trainer is None:
        raise UnknownNameError(
            f"unknown estimator method {method!r}; expected one of {[*METHODS, 'wiener_mixture']}"
        )
    given = [k for k, v in (("components", components), ("weights", weights), ("labels", labels))
             if v is not None]  # fmt: skip
    if given:
        raise InvalidInputError(f"{', '.join(given)} apply to wiener_mixture only, not {method}")
    H = matrix(H, "system matrix H")
    n = H.shape[1]
    return trainer(H, _samples(samples, n), noise_from_spec(noise), _angles(angles_deg, n))


def _component_samples(
    samples: ArrayLike | Sequence[ArrayLike] | None, n: int, components: int | None
) -> list[NDArray[np.float64]]:
    """The K component sets of wiener_mixture: the sets given, or one set split."""
    if samples is None:
        raise InvalidInputError(
            "wiener_mixture learns from training samples: give a list of (N_k, n) sets (one "
            "per component), or one (N, n) set and a number of components"
        )
    if isinstance(samples, np.ndarray) or (
        isinstance(samples, Sequence) and samples and not isinstance(samples[0], np.ndarray)
        and np.ndim(samples[0]) == 1
    ):  # fmt: skip
        pooled = _samples(samples, n)
        assert pooled is not None
        return _split(pooled, 1 if components is None else int(components))
    if components is not None:
        raise InvalidInputError(
            "components splits one sample set; a list of sets is already one component each"
        )
    if not isinstance(samples, Sequence) or not 1 <= len(samples) <= MAX_COMPONENTS:
        raise InvalidInputError(
            f"wiener_mixture takes 1 to {MAX_COMPONENTS} component sample sets, got "
            f"{len(samples) if isinstance(samples, Sequence) else type(samples).__name__}"
        )
    sets = []
    for k, values in enumerate(samples):
        S = _samples(values, n)
        assert S is not None
        if S.shape[0] < 2:
            raise InvalidInputError(
                f"component {k} has {S.shape[0]} sample; a component needs at least 2 to have "
                "a covariance"
            )
        sets.append(S)
    return sets


# --- the mixture-prior estimator (wiener_mixture) ----------------------------------------

MAX_COMPONENTS = 32
"""Most components of a `MixtureEstimator` (each costs m + 1 columns of its GEMM)."""

_KMEANS_SEED = 0
"""Seed of the k-means++ split of one pooled set into components: the same set, the same
split."""

_KMEANS_ITERATIONS = 50

_PREDICTION_SEED = 0
"""Seed of the noise drawn for the predicted error of a mixture estimator."""

_MIXTURE_BLOCK_BYTES = 1 << 21
"""Output bytes per tile of `MixtureEstimator` (2 MiB)."""

_NEGLIGIBLE = {np.dtype(np.float32): 1e-7, np.dtype(np.float64): 2.0**-80}
"""A posterior weight below this (1e-7 for float32 results, about 1e-24 for float64) is
dropped: its component moves the result by less than the weight times the spread of the
component estimates, which is float32's rounding (6e-8 relative) for float32 results. A
pixel whose other weights are all below it is estimated by its dominant component alone.
Each dropped component saves an (m + 1)-column product per pixel, the main cost of
`MixtureEstimator._tile`."""


@dataclass(frozen=True)
class MixturePosterior:
    """What `MixtureEstimator.posterior` returns for P pixels.

    Attributes
    ----------
    brdf : (..., n) ndarray
        The posterior mean sum_k w_k (W_k v + b_k).
    weights : (..., K) ndarray or None
        The posterior weights w_k(v) of the components (rows sum to 1).
    error_std : (..., n) ndarray or None
        The posterior standard deviation of rho at each angle:
        sqrt(sum_k w_k (diag E_k + (rho_hat_k - rho_hat)^2)).

    Examples
    --------
    >>> import numpy as np
    >>> H = np.array([[1.0, 0.5], [0.2, 1.0]])
    >>> dark, bright = np.full((20, 2), 0.1), np.full((20, 2), 0.9)
    >>> dark[::2] += 0.02; bright[::2] += 0.05
    >>> mixture = train("wiener_mixture", H, [dark, bright], {"sigma": 0.01})
    >>> post = mixture.posterior(bright[0] @ H.T)
    >>> post.weights.round(3).tolist(), post.brdf.shape, post.error_std.shape
    ([0.0, 1.0], (2,), (2,))
    """

    brdf: NDArray[Any]
    weights: NDArray[Any] | None = None
    error_std: NDArray[Any] | None = None


@dataclass(frozen=True, eq=False)
class MixtureEstimator:
    """The MMSE estimator under a Gaussian-mixture prior (method ``wiener_mixture``).

    The prior is K Gaussians (pi_k, mu_k, C_k), one per component sample set. Per
    component, with S_k = H C_k H^t + R_nn = L_k L_k^t (Cholesky):
    W_k = C_k H^t S_k^-1, b_k = mu_k - W_k H mu_k and E_k = C_k - W_k H C_k. For a pixel v

        log w_k(v) = log pi_k - log det L_k - |L_k^-1 (v - H mu_k)|^2 / 2 + const,

    normalised in log space (so the weights are finite and sum to 1 for any finite v),
    and rho_hat(v) = sum_k w_k(v) (W_k v + b_k). With K = 1 it is ``wiener_affine``.

    Parameters
    ----------
    pi : (K,) array_like
        Prior weights (positive, summing to 1).
    mu : (K, n) array_like
        Component means.
    W : (K, n, m) array_like
        Component estimation matrices.
    b : (K, n) array_like
        Component offsets.
    L : (K, m, m) array_like
        Lower Cholesky factors of S_k.
    E : (K, n, n) array_like
        Component error covariances.
    H_mu : (K, m) array_like
        H mu_k, the components' mean pixel vectors.
    angles_deg : (n,) array_like or AngleGrid
    noise : NoiseModel or mapping or None
    summary : dict
        JSON-able training summary (as `Estimator`, plus ``components``,
        ``component_counts``, ``component_labels`` and ``weights``).
    error_covariance : (n, n) array_like
        The predicted error covariance of rho_hat over the prior (see `train`).
    labels : sequence of str
        One label per component (e.g. the prior component's name).

    The arrays are stored as read-only float64 copies.

    Examples
    --------
    >>> import numpy as np
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.sample_sets import sample_set
    >>> from models.system import system_matrix
    >>> grid = AngleGrid.from_range(0, 80, 10)
    >>> H = system_matrix([SourceArray(c, 10.0) for c in (12, 27, 41, 56, 69)], grid)
    >>> sets = [sample_set(s).brdfs(grid, 45.0) for s in (
    ...     {"model": "lambert", "ranges": {"rho_d": [0.05, 0.95]}, "count": 64},
    ...     {"model": "ward", "ranges": {"rho_d": [0, 0.3], "rho_s": [0.3, 0.9],
    ...      "alpha": [0.1, 0.3]}, "count": 64})]
    >>> mixture = train("wiener_mixture", H, sets, {"relative": 0.01}, grid,
    ...                 labels=["matte", "glossy"])
    >>> mixture.K, mixture.n, mixture.m
    (2, 9, 5)
    >>> w = mixture.posterior(sets[1][:3] @ H.T, error_std=False).weights
    >>> bool((w[:, 1] > 0.99).all())  # glossy pixels take the glossy component
    True
    >>> MixtureEstimator.from_stored(*mixture.to_stored()) == mixture
    True
    """

    pi: NDArray[np.float64]
    mu: NDArray[np.float64]
    W: NDArray[np.float64]
    b: NDArray[np.float64]
    L: NDArray[np.float64]
    E: NDArray[np.float64]
    H_mu: NDArray[np.float64]
    angles_deg: NDArray[np.float64]
    noise: NoiseModel
    summary: dict[str, Any]
    error_covariance: NDArray[np.float64]
    labels: tuple[str, ...]
    method: str = "wiener_mixture"
    _cache: dict[str, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        W = finite_array(self.W, "mixture matrices W")
        if W.ndim != 3 or 0 in W.shape or W.shape[0] > MAX_COMPONENTS:
            raise ShapeError(
                f"mixture matrices W must have shape (K, n, m) with 1 <= K <= {MAX_COMPONENTS}, "
                f"got {W.shape}"
            )
        K, n, m = W.shape
        expected = {
            "pi": (K,),
            "mu": (K, n),
            "b": (K, n),
            "L": (K, m, m),
            "E": (K, n, n),
            "H_mu": (K, m),
            "error_covariance": (n, n),
        }
        for name, shape in expected.items():
            value = finite_array(getattr(self, name), f"mixture {name}")
            if value.shape != shape:
                raise ShapeError(f"mixture {name} must have shape {shape}, got {value.shape}")
            set_(self, name, _read_only(value))
        set_(self, "W", _read_only(W))
        if np.any(self.pi <= 0) or not math.isclose(float(self.pi.sum()), 1.0, rel_tol=1e-9):
            raise InvalidInputError(
                f"mixture weights pi must be positive and sum to 1, got {self.pi.tolist()}"
            )
        diagonal = np.diagonal(self.L, axis1=1, axis2=2)
        if np.any(diagonal <= 0) or np.any(np.triu(self.L, 1)):
            raise InvalidInputError(
                "mixture factors L must be lower triangular with a positive diagonal"
            )
        angles = (
            self.angles_deg.degrees if isinstance(self.angles_deg, AngleGrid) else self.angles_deg
        )
        angles = finite_array(angles, "estimator angles_deg")
        if angles.shape != (n,):
            raise ShapeError(f"estimator angles_deg must have shape ({n},), got {angles.shape}")
        set_(self, "angles_deg", _read_only(angles))
        labels = tuple(str(label) for label in self.labels)
        if len(labels) != K:
            raise ShapeError(f"a mixture of {K} components needs {K} labels, got {len(labels)}")
        set_(self, "labels", labels)
        if self.method != "wiener_mixture":
            raise UnknownNameError(
                f"a mixture estimator's method is wiener_mixture, not {self.method!r}"
            )
        if not isinstance(self.summary, Mapping):
            raise InvalidInputError(f"estimator summary must be a mapping, got {self.summary!r}")
        set_(self, "noise", noise_from_spec(self.noise))
        set_(self, "summary", copy.deepcopy(dict(self.summary)))
        # whitening: z_k = L_k^-1 v - L_k^-1 H mu_k for all k with one GEMM of v against
        # [L_1^-1; ...; L_K^-1]^t (m, K m); a triangular solve against I forms L_k^-1 (as
        # scikit-learn's precision Cholesky factors), and S_k's conditioning was checked
        # in training
        G = np.concatenate(
            [
                scipy.linalg.solve_triangular(Lk, np.eye(m), lower=True, check_finite=False)
                for Lk in self.L
            ]
        )
        offsets = np.einsum("kij,kj->ki", G.reshape(K, m, m), self.H_mu).ravel()
        log_det = np.log(diagonal).sum(axis=1)
        # [W_k^t; b_k^t] stacked over k: (K (m + 1), n), applied to [w_k v, w_k]_k
        operator = np.concatenate(
            [np.vstack([Wk.T, bk]) for Wk, bk in zip(self.W, self.b, strict=True)]
        )
        set_(
            self,
            "_cache",
            {
                "G": np.ascontiguousarray(G),
                "offsets": offsets,
                "G_offsets": np.ascontiguousarray(np.hstack([G, -offsets[:, None]])),
                "log_prior": np.log(self.pi) - log_det,
                "operator": {
                    np.dtype(t): np.ascontiguousarray(operator, dtype=t)
                    for t in (np.float32, np.float64)
                },
                "E_diag": np.ascontiguousarray(np.diagonal(self.E, axis1=1, axis2=2)),
                "active": {},
                "bits": (1 << np.arange(K)).astype(np.uint16 if K <= 16 else np.int64),
            },
        )

    @property
    def K(self) -> int:  # noqa: N802 (the symbol K of the mixture)
        """int: the number of components."""
        return int(self.W.shape[0])

    @property
    def n(self) -> int:
        """int: the number of angles of the estimated BRDF."""
        return int(self.W.shape[1])

    @property
    def m(self) -> int:
        """int: the number of illuminations."""
        return int(self.W.shape[2])

    @property
    def error_std(self) -> NDArray[np.float64]:
        """(n,) ndarray: the predicted standard deviation of the error over the prior."""
        return np.sqrt(np.clip(np.diag(self.error_covariance), 0.0, None))

    @property
    def predicted_rmse(self) -> float:
        """float: the predicted RMSE over the prior, sqrt(trace(E) / n)."""
        return math.sqrt(max(float(np.trace(self.error_covariance)), 0.0) / self.n)

    def _pixels(self, v: ArrayLike) -> NDArray[Any]:
        return pixel_vectors(v if isinstance(v, np.ndarray) else np.asarray(v), self.m)

    def _weights(
        self, v: NDArray[Any], buffer: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Posterior weights (K, T) of a tile of pixels (T, m), in float64.

        Laid out component-major, so every reduction over the K components is an
        element-wise operation over the T pixels. `buffer` (at least (K m + m + 1) T float64)
        holds the whitened residuals and [v; 1] (a fresh large array would cost page
        faults per tile).
        """
        cache = self._cache
        K, m = self.K, self.m
        T = v.shape[0]
        if buffer is None:
            buffer = np.empty((K * m + m + 1) * T)
        Z = buffer[: K * m * T].reshape(K * m, T)
        # [v; 1] (m + 1, T) against [G | -offsets]: the residuals in one GEMM, without a
        # separate pass subtracting the offsets
        augmented = buffer[K * m * T : (K * m + m + 1) * T].reshape(m + 1, T)
        augmented[:m] = v.T
        augmented[m] = 1.0
        with np.errstate(over="ignore", invalid="ignore"):
            np.matmul(cache["G_offsets"], augmented, out=Z)  # L_k^-1 (v - H mu_k)
            Z *= Z
            # the sum over each component's m rows as m - 1 additions of (K, T) slices: a
            # reduction over the middle axis of (K, m, T) takes a slower strided loop
            squares = Z.reshape(K, m, T)
            log_w = squares[:, 0].copy()
            for i in range(1, m):
                log_w += squares[:, i]
            log_w *= -0.5
            log_w += cache["log_prior"][:, None]
            best = log_w.max(axis=0)
        if not np.all(np.isfinite(best)):
            # the squared distances overflow: such a pixel is far from every component, and
            # the nearest one (in whitened distance, scaled before squaring) takes its weight
            far = np.flatnonzero(~np.isfinite(best))
            Z_far = cache["G"] @ v[far].T.astype(np.float64) - cache["offsets"][:, None]
            Z_far /= np.abs(Z_far).max(axis=0)
            nearest = (Z_far * Z_far).reshape(K, m, -1).sum(axis=1).argmin(axis=0)
            log_w[:, far] = -np.inf
            log_w[nearest, far] = 0.0
            best[far] = 0.0
        log_w -= best
        if v.dtype == np.float32:
            # float32 weights for float32 results: exp runs on twice the SIMD lanes, and a
            # weight below float32's range (log weight < -103) cannot matter
            w32 = np.exp(log_w.astype(np.float32))
            w32 /= w32.sum(axis=0)
            return w32
        # below -700 exp is a denormal (slow) or zero, and such a weight cannot matter
        np.maximum(log_w, -700.0, out=log_w)
        w = np.exp(log_w, out=log_w)
        w /= w.sum(axis=0)
        return w

    def _scratch(self, rows: int, dtype: np.dtype[Any]) -> dict[str, NDArray[Any]]:
        """Per-thread work arrays of `_tile` for tiles of up to `rows` pixels."""
        K, m, n = self.K, self.m, self.n
        augmented = np.ones((rows, m + 1), dtype=dtype)
        return {
            "Z": np.empty((K * m + m + 1) * rows),
            "augmented": augmented,
            "sorted": np.empty((m + 1) * rows, dtype=dtype),
            "features": np.empty(rows * K * (m + 1), dtype=dtype),
            "result": np.empty((rows, n), dtype=dtype),
        }

    def _active_operator(
        self, code: int, dtype: np.dtype[Any]
    ) -> tuple[NDArray[Any], NDArray[Any]]:
        """The components of an active-set bit mask and their stacked [W_k^t; b_k^t] rows."""
        key = (code, dtype)
        found = self._cache["active"].get(key)
        if found is None:
            m = self.m
            components = np.flatnonzero([(code >> k) & 1 for k in range(self.K)])
            rows = np.concatenate([np.arange(k * (m + 1), (k + 1) * (m + 1)) for k in components])
            found = (components, np.ascontiguousarray(self._cache["operator"][dtype][rows]))
            self._cache["active"][key] = found  # a benign race: both threads store the same
        return found

    def _tile(
        self, v: NDArray[Any], out: NDArray[Any], weights_out: NDArray[Any] | None,
        std_out: NDArray[Any] | None, scratch: dict[str, NDArray[Any]],
    ) -> None:  # fmt: skip
        """Estimate one tile: weights, then GEMMs over the stacked [W_k^t; b_k^t].

        A component whose weight is below `_NEGLIGIBLE` of the result's dtype contributes
        less than the result's rounding and is skipped. The pixels are grouped by their
        set of active components (sorted, so each group's rows are contiguous) and each
        group takes one GEMM of [w_k v, w_k] over its active k against their
        [W_k^t; b_k^t] rows: m + 1 columns for a pixel wholly of one component (as
        wiener_affine), at most K (m + 1).
        """
        T, m = v.shape
        K = self.K
        w = self._weights(v, scratch["Z"])  # (K, T)
        if weights_out is not None:
            weights_out[...] = w.T
        augmented = scratch["augmented"][:T]
        augmented[:, :m] = v
        # the active set of each pixel as a bit mask (16 bits or fewer sort by radix)
        code = self._cache["bits"] @ (w > _NEGLIGIBLE[v.dtype]).astype(self._cache["bits"].dtype)
        with np.errstate(over="ignore", invalid="ignore"):
            if np.all(code == code[0]):
                self._group(int(code[0]), w, augmented.T, out, scratch)
            else:
                order = np.argsort(code, kind="stable")
                ordered_code = code[order]
                edges = [0, *(np.flatnonzero(ordered_code[1:] != ordered_code[:-1]) + 1), T]
                # pixels in columns, so that forming each group's features multiplies
                # rows of its pixel count, not rows of m + 1
                ordered = scratch["sorted"][: (m + 1) * T].reshape(m + 1, T)
                np.take(augmented.T, order, axis=1, out=ordered)
                ordered_w = np.take(w, order, axis=1)  # (K, T)
                result = scratch["result"][:T]
                for lo, hi in itertools.pairwise(edges):
                    self._group(int(ordered_code[lo]), ordered_w[:, lo:hi], ordered[:, lo:hi],
                                result[lo:hi], scratch)  # fmt: skip
                out[order] = result
        if std_out is None:
            return
        operator = self._cache["operator"][np.dtype(np.float64)].reshape(K, m + 1, self.n)
        with np.errstate(over="ignore", invalid="ignore"):
            Y = np.einsum("tj,kjn->tkn", augmented.astype(np.float64), operator)  # components
            mean = np.einsum("kt,tkn->tn", w, Y)
            spread = np.einsum("kt,tkn->tn", w, (Y - mean[:, None, :]) ** 2)
            variance = w.T @ self._cache["E_diag"] + spread
        np.sqrt(np.clip(variance, 0.0, None), out=std_out)

    def _group(
        self, code: int, w: NDArray[Any], augmented: NDArray[Any], out: NDArray[Any],
        scratch: dict[str, NDArray[Any]],
    ) -> None:  # fmt: skip
        """out = sum over the active k of w_k [v, 1] [W_k^t; b_k^t] for one group.

        `w` (K, count) are the group's weights, `augmented` (m + 1, count) its [v; 1] in
        columns; the GEMMs take their transposes (BLAS reads them as they are).
        """
        components, operator = self._active_operator(code, augmented.dtype)
        if components.size == 1:  # its weight is 1 to the result's precision
            np.matmul(augmented.T, operator, out=out)
            return
        width, count = augmented.shape
        features = scratch["features"][: count * components.size * width]
        features = features.reshape(components.size, width, count)
        np.multiply(w[components, None, :], augmented[None, :, :], out=features)
        np.matmul(features.reshape(-1, count).T, operator, out=out)

    def _run(
        self, v: NDArray[Any], out: NDArray[Any], weights: NDArray[Any] | None,
        std: NDArray[Any] | None, workers: int | None,
    ) -> None:  # fmt: skip
        P = v.shape[0]
        # larger tiles than `Estimator.estimate`'s: each group of active components costs
        # Python overhead per tile
        rows = max(64, _MIXTURE_BLOCK_BYTES // (self.n * out.itemsize))
        if std is not None:
            rows = max(16, rows // self.K)

        def run(lo: int, hi: int) -> None:
            scratch = self._scratch(min(rows, max(hi - lo, 1)), v.dtype)
            for start in range(lo, hi, rows):
                stop = min(start + rows, hi)
                self._tile(
                    v[start:stop],
                    out[start:stop],
                    None if weights is None else weights[start:stop],
                    None if std is None else std[start:stop],
                    scratch,
                )

        workers = _default_workers() if workers is None else max(1, int(workers))
        if workers <= 1 or P < _PARALLEL_MIN_ROWS:
            run(0, P)
            return
        edges = np.linspace(0, P, workers + 1).astype(np.int64)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run, int(lo), int(hi)) for lo, hi in itertools.pairwise(edges)]
            for future in futures:
                future.result()

    def posterior(
        self,
        v: ArrayLike,
        *,
        weights: bool = True,
        error_std: bool = True,
        workers: int | None = None,
    ) -> MixturePosterior:
        """The posterior mean, and optionally weights and error std, of pixel vectors.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel values; float32 stays float32, other real types give float64.
        weights, error_std : bool
            Whether to compute the posterior weights (..., K) and the posterior standard
            deviation (..., n).
        workers : int, optional
            Threads for large batches (default: the CPUs available).

        Returns
        -------
        MixturePosterior

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            As `Estimator.estimate`.
        """
        v = self._pixels(v)
        lead = v.shape[:-1]
        flat = np.ascontiguousarray(v.reshape(-1, self.m))
        out = np.empty((flat.shape[0], self.n), dtype=v.dtype)
        w = np.empty((flat.shape[0], self.K), dtype=v.dtype) if weights else None
        std = np.empty((flat.shape[0], self.n), dtype=v.dtype) if error_std else None
        self._run(flat, out, w, std, workers)
        return MixturePosterior(
            out.reshape(*lead, self.n),
            None if w is None else w.reshape(*lead, self.K),
            None if std is None else std.reshape(*lead, self.n),
        )

    def estimate(
        self, v: ArrayLike, *, out: NDArray[Any] | None = None, workers: int | None = None
    ) -> NDArray[Any]:
        """The posterior mean rho_hat = sum_k w_k(v) (W_k v + b_k).

        Parameters, returns and errors as `Estimator.estimate`.
        """
        v = self._pixels(v)
        shape = (*v.shape[:-1], self.n)
        if out is None:
            out = np.empty(shape, dtype=v.dtype)
        elif not (
            isinstance(out, np.ndarray)
            and out.shape == shape
            and out.dtype == v.dtype
            and out.flags.c_contiguous
            and out.flags.writeable
        ):
            raise ShapeError(
                f"out must be a writeable C-contiguous {v.dtype} array of shape {shape}, got "
                + (f"{out.dtype} {out.shape}" if isinstance(out, np.ndarray) else repr(out))
            )
        if np.may_share_memory(out, v):
            raise InvalidInputError("out must not share memory with the pixel values v")
        flat = np.ascontiguousarray(v.reshape(-1, self.m))
        self._run(flat, out.reshape(-1, self.n), None, None, workers)
        return out

    _ARRAYS = ("pi", "mu", "W", "b", "L", "E", "H_mu", "error_covariance")

    def to_stored(self) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        """Return the estimator's arrays and JSON-able metadata.

        Returns
        -------
        arrays : dict of str to ndarray
            ``pi`` (K,), ``mu`` (K, n), ``W`` (K, n, m), ``b`` (K, n), ``L`` (K, m, m),
            ``E`` (K, n, n), ``H_mu`` (K, m) and ``error_covariance`` (n, n).
        metadata : dict
            ``kind`` ("mixture"), ``method``, ``angles_deg``, ``noise``, ``labels`` and
            ``summary``.
        """
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        metadata = {
            "kind": "mixture",
            "method": self.method,
            "angles_deg": [float(x) for x in self.angles_deg],
            "noise": self.noise.to_spec(),
            "labels": list(self.labels),
            "summary": copy.deepcopy(self.summary),
        }
        return arrays, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> MixtureEstimator:
        """Rebuild an estimator from the output of `to_stored`.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a mixture estimator or a part is missing.
        """
        kind = metadata.get("kind") if isinstance(metadata, Mapping) else None
        if kind != "mixture":
            raise InvalidInputError(f"stored estimator is of kind {kind!r}, expected 'mixture'")
        missing = [k for k in cls._ARRAYS if k not in arrays]
        missing += [k for k in ("angles_deg", "labels", "summary") if k not in metadata]
        if missing:
            raise InvalidInputError(f"stored mixture estimator lacks {missing}")
        return cls(
            **{name: arrays[name] for name in cls._ARRAYS},
            angles_deg=metadata["angles_deg"],
            noise=noise_from_spec(metadata.get("noise")),
            summary=metadata["summary"],
            labels=tuple(metadata["labels"]),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MixtureEstimator):
            return NotImplemented
        return (
            self.noise == other.noise
            and self.summary == other.summary
            and self.labels == other.labels
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in (*self._ARRAYS, "angles_deg")
            )
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"MixtureEstimator(K={self.K}, n={self.n}, m={self.m}, "
            f"noise={self.noise.to_spec()!r}, predicted_rmse={self.predicted_rmse:.4g})"
        )


def _split(samples: NDArray[np.float64], K: int) -> list[NDArray[np.float64]]:
    """Split one pooled set into K clusters: k-means++ in BRDF space, fixed seed."""
    if not 1 <= K <= MAX_COMPONENTS:
        raise InvalidInputError(f"components must lie in [1, {MAX_COMPONENTS}], got {K}")
    if K == 1:
        return [samples]
    if samples.shape[0] < 2 * K:
        raise InvalidInputError(
            f"{samples.shape[0]} samples cannot be split into {K} components of at least 2 "
            "samples each; give more samples or fewer components"
        )
    import scipy.cluster.vq  # only this path needs it

    try:
        _, label = scipy.cluster.vq.kmeans2(
            samples, K, iter=_KMEANS_ITERATIONS, minit="++", missing="raise",
            check_finite=False, rng=np.random.default_rng(_KMEANS_SEED),
        )  # fmt: skip
    except scipy.cluster.vq.ClusterError:
        raise InvalidInputError(
            f"k-means left a component empty when splitting {samples.shape[0]} samples into "
            f"{K}: the samples have fewer than {K} distinct clusters; use fewer components"
        ) from None
    return [samples[label == k] for k in range(K)]


def _mixture_weights(weights: ArrayLike | None, counts: list[int]) -> NDArray[np.float64]:
    if weights is None:
        pi = np.asarray(counts, dtype=np.float64)
    else:
        pi = finite_array(weights, "mixture weights")
        if pi.shape != (len(counts),) or np.any(pi <= 0):
            raise InvalidInputError(
                f"mixture weights must be {len(counts)} positive numbers (one per component), "
                f"got {np.asarray(weights).tolist()}"
            )
    return pi / pi.sum()


def _train_wiener_mixture(
    H: NDArray[np.float64],
    components: list[NDArray[np.float64]],
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
    weights: ArrayLike | None,
    labels: list[str],
) -> MixtureEstimator:
    """One affine MMSE estimator per component, and the mixture's predicted error."""
    pooled = np.concatenate(components)
    pooled_prior = _prior(pooled, centred=True)
    assert pooled_prior is not None
    R_nn = noise.covariance(H, pooled_prior.R)  # relative noise: from the pooled samples
    n = H.shape[1]
    counts = [int(c.shape[0]) for c in components]
    pi = _mixture_weights(weights, counts)
    parts: dict[str, list[NDArray[np.float64]]] = {k: [] for k in ("mu", "W", "b", "L", "E", "Hmu")}
    conditions = []
    for k, samples in enumerate(components):
        prior = pooled_prior if len(components) == 1 else _prior(samples, centred=True)
        assert prior is not None
        HC = H @ prior.C
        S = HC @ H.T + R_nn
        X, condition = _solve_spd(
            S, HC, f"H C H^t + R_nn of component {k} ({labels[k]})",
            "does not vary over the component's samples",
        )  # fmt: skip
        conditions.append(condition)
        W = X.T
        S = (S + S.T) / 2.0
        scale = 1.0 / np.sqrt(np.diag(S))
        try:  # S = D L_s L_s^t D with D = diag(1 / scale): L = D L_s
            L_scaled = np.linalg.cholesky(S * np.outer(scale, scale))
        except np.linalg.LinAlgError:
            raise IllConditionedError(
                f"H C H^t + R_nn of component {k} ({labels[k]}) is not positive definite "
                "(Cholesky failed)",
                condition,
            ) from None
        parts["L"].append(L_scaled / scale[:, None])
        parts["mu"].append(prior.mu)
        parts["W"].append(W)
        parts["b"].append(prior.mu - W @ (H @ prior.mu))
        parts["E"].append(_symmetric(prior.C - W @ HC))
        parts["Hmu"].append(H @ prior.mu)
    stacked = {k: np.stack(v) for k, v in parts.items()}
    provisional = MixtureEstimator(
        pi, stacked["mu"], stacked["W"], stacked["b"], stacked["L"], stacked["E"],
        stacked["Hmu"], angles_deg, noise, {}, np.zeros((n, n)), tuple(labels),
    )  # fmt: skip
    # the predicted error over the prior: every training sample seen through H with the
    # noise model's noise (seeded), estimated, each component weighted by pi_k
    rng = np.random.default_rng(_PREDICTION_SEED)
    E = np.zeros((n, n))
    for k, samples in enumerate(components):
        v = noise.sample(samples @ H.T, rng)
        error = provisional.estimate(v, workers=1) - samples
        E += pi[k] * (error.T @ error) / samples.shape[0]
    E = _symmetric(E)
    svals = _singular_values(H)
    summary = _summary(
        H, svals, pooled_prior, max(conditions), MAX_CONDITION_SYSTEM,
        _numerical_rank(svals, H.shape), E,
    )  # fmt: skip
    known = float(np.einsum("k,kii->", pi, stacked["E"]))
    summary.update(
        prior="mixture",
        components=len(components),
        component_labels=list(labels),
        component_counts=counts,
        weights=[float(x) for x in pi],
        component_conditions=[_json_float(c) for c in conditions],
        predicted_rmse_component_known=math.sqrt(max(known, 0.0) / n),
    )
    return MixtureEstimator(
        pi, stacked["mu"], stacked["W"], stacked["b"], stacked["L"], stacked["E"],
        stacked["Hmu"], angles_deg, noise, summary, E, tuple(labels),
    )  # fmt: skip
