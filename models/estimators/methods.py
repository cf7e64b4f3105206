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

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from models.errors import IllConditionedError, InvalidInputError
from models.estimators.linear import Estimator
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
