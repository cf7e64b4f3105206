"""The linear training methods by name (`METHODS`), one function each.

- ``inverse``: W = H^-1 for a square, well-conditioned H (claim 1);
- ``pseudo_inverse``: W = H^+, the Moore-Penrose pseudo-inverse of H's numerical rank;
- ``wiener``: W = R H^t (H R H^t + R_nn)^-1, R = <rho rho^t> over the training samples,
  R_nn = <n n^t> from the noise model (eq. 22); without noise it equals
  <rho v^t><v v^t>^-1 computed from the samples (eq. 15);
- ``wiener_affine``: the linear MMSE estimator with a mean: mu = <rho>, C the samples'
  covariance, W = C H^t (H C H^t + R_nn)^-1 and b = mu - W H mu.

Each predicts its error: E = R - W H R for wiener, C - W H C for wiener_affine, and
(I - W H) R (I - W H)^t + W R_nn W^t for the others. Adding a method is one function and
one entry of `METHODS`.

Reference: the patent's eqs. 7-22 (claims 1-3); the affine form is the standard linear
MMSE estimator with a non-zero prior mean.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from models.errors import IllConditionedError, InvalidInputError
from models.estimators.linear import Estimator
from models.estimators.moments import sample_moments
from models.estimators.prior import _prior
from models.estimators.solve import (
    MAX_CONDITION_INVERSE,
    MAX_CONDITION_SYSTEM,
    _condition,
    _direct_error,
    _json_float,
    _numerical_rank,
    _singular_values,
    _solve_spd,
    _summary,
    _symmetric,
)
from models.noise import NoiseModel

__all__ = ["METHODS"]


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
    if H.shape[1] > FULL_COVARIANCE_MAX_N:
        E_diagonal, count = _direct_error_diagonal(W, H, samples, noise)
        summary = _summary(H, svals, count, condition, MAX_CONDITION_INVERSE, rank, E_diagonal)
        return Estimator(W, np.zeros(H.shape[1]), angles_deg, method, noise, summary, E_diagonal)
    prior = _prior(samples, centred=False)
    R_nn = noise.covariance(H, None if prior is None else prior.R)
    E = _direct_error(W, H, prior, R_nn)
    count = None if prior is None else prior.count
    summary = _summary(H, svals, count, condition, MAX_CONDITION_INVERSE, rank, E)
    return Estimator(W, np.zeros(H.shape[1]), angles_deg, method, noise, summary, E)


def _direct_error_diagonal(
    W: NDArray[np.float64],
    H: NDArray[np.float64],
    samples: NDArray[np.float64] | None,
    noise: NoiseModel,
) -> tuple[NDArray[np.float64], int | None]:
    """The diagonal (n,) of `_direct_error`'s (I - W H) R (I - W H)^t + W R_nn W^t for
    n > `FULL_COVARIANCE_MAX_N`, without an n x n matrix: the bias term is the mean
    square of the samples' residuals f - W H f (in blocks of samples), the noise term
    diag(W R_nn W^t); and the sample count (None without samples)."""
    m = H.shape[0]
    if samples is None:
        R_nn = noise.covariance(H, None)
        return np.einsum("im,mk,ik->i", W, R_nn, W), None
    N = samples.shape[0]
    G = _seen_through(samples, H)  # (N, m): H f of every sample
    # relative noise needs diag(H R H^t) only: the identity system with R_v = H R H^t
    R_nn = noise.covariance(np.eye(m), G.T @ G / N)
    E_diagonal = np.einsum("im,mk,ik->i", W, R_nn, W)
    bias = np.zeros(H.shape[1])
    for start in range(0, N, _BLOCK_ROWS):
        block = slice(start, start + _BLOCK_ROWS)
        residual = samples[block] - G[block] @ W.T
        bias += np.einsum("ij,ij->j", residual, residual)
    return E_diagonal + bias / N, N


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
    if H.shape[1] > FULL_COVARIANCE_MAX_N:
        return _mmse_estimator_large(method, H, samples, noise, angles_deg, centred)
    prior = _prior(samples, centred)
    assert prior is not None
    S, name, zero_row = _mmse_words(prior.C if centred else prior.R, centred)
    R_nn = noise.covariance(H, prior.R)
    HS = H @ S  # (m, n); H S H^t + R_nn is symmetric, so W^t solves it against H S
    X, condition = _solve_spd(HS @ H.T + R_nn, HS, name, zero_row)
    W = X.T
    b = prior.mu - W @ (H @ prior.mu) if centred else np.zeros(H.shape[1])
    E = _symmetric(S - W @ HS)
    svals = _singular_values(H)
    summary = _summary(
        H, svals, prior.count, condition, MAX_CONDITION_SYSTEM, _numerical_rank(svals, H.shape), E
    )
    return Estimator(W, b, angles_deg, method, noise, summary, E)


def _mmse_words(S: NDArray[np.float64], centred: bool) -> tuple[NDArray[np.float64], str, str]:
    """S with the name of H S H^t + R_nn and what a zero diagonal entry of it means."""
    if centred:
        return S, "H C H^t + R_nn", "does not vary over the training samples"
    return S, "H R H^t + R_nn", "gives no signal on the training samples"


FULL_COVARIANCE_MAX_N = 1024
"""Largest n whose estimators keep the full (n, n) error covariance (every in-plane
grid); beyond it inverse and pseudo_inverse keep its diagonal too
(`_direct_error_diagonal`). Beyond it (hemisphere domains: 2353 directions at 3
degrees) MMSE training never forms
the n x n prior S (R or C: N n^2 flops): it takes S's products with H from the samples F,
H S = G^t F / N and H S H^t = G^t G / N with G = F H^t (centred: G - <G>), about
2 m N n flops, and keeps only the error covariance's diagonal, the per-direction variances
diag(S) - diag(W H S) that ``predicted_rmse`` and ``error_std`` are made of."""

_BLOCK_ROWS = 4096
"""Samples per block of the residuals of `_direct_error_diagonal`."""

STREAMED = frozenset({"wiener", "wiener_affine"})
"""The methods that train on a large domain from the samples' sums alone
(`models.estimators.moments`): they take `models.sample_rows.SampleRows` as they are."""


def _seen_through(samples: NDArray[np.float64], H: NDArray[np.float64]) -> NDArray[np.float64]:
    """``samples @ H^t`` over the columns of H that some light reaches only (a directional
    light's ray is split over a few directions: 3 of 2353 per row on a dome)."""
    lit = np.flatnonzero(np.any(H != 0.0, axis=0))
    if lit.size * 2 > H.shape[1]:
        return samples @ H.T
    return samples[:, lit] @ H[:, lit].T


def _mmse_estimator_large(
    method: str,
    H: NDArray[np.float64],
    samples: Any,
    noise: NoiseModel,
    angles_deg: NDArray[np.float64],
    centred: bool,
) -> Estimator:
    """`_mmse_estimator` for n > `FULL_COVARIANCE_MAX_N`: the same W and b, the error
    covariance's diagonal (n,) only, from the samples' `models.estimators.moments`
    (an (N, n) array or `models.sample_rows.SampleRows`, summed block by block)."""
    moments = sample_moments(samples, H)
    N, m = moments.count, H.shape[0]
    mu, seen = moments.mean, moments.seen_mean
    C_v = moments.seen_squares / N  # H C H^t
    R_v = C_v + np.outer(seen, seen)  # H R H^t
    # relative noise needs diag(H R H^t) only: the noise models' covariance of the
    # identity system with R_v is theirs of (H, R)
    R_nn = noise.covariance(np.eye(m), R_v)
    HS = moments.cross / N  # H C (m, n)
    variance = moments.squares / N  # diag(C)
    if not centred:  # R = C + mu mu^t
        HS = HS + np.outer(seen, mu)
        variance = variance + mu * mu
    _, name, zero_row = _mmse_words(HS, centred)
    X, condition = _solve_spd((C_v if centred else R_v) + R_nn, HS, name, zero_row)
    W = X.T
    b = mu - W @ (H @ mu) if centred else np.zeros(H.shape[1])
    E_diagonal = variance - np.einsum("ij,ji->i", W, HS)
    svals = _singular_values(H)
    summary = _summary(
        H, svals, N, condition, MAX_CONDITION_SYSTEM, _numerical_rank(svals, H.shape), E_diagonal
    )
    return Estimator(W, b, angles_deg, method, noise, summary, E_diagonal)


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
