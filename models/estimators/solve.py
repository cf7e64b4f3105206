"""Conditioned solves and the predicted error of the linear estimators.

The systems are solved, never inverted: the symmetric positive definite
H R H^t + R_nn is equilibrated (scaled to unit diagonal) and Cholesky-factored after its
condition number has been checked against `MAX_CONDITION_SYSTEM`; H itself is checked
against `MAX_CONDITION_INVERSE`. The training summary carries the condition numbers,
the numerical rank and the predicted error (its per-angle standard deviation and RMSE).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from models.errors import IllConditionedError
from models.estimators.prior import _Prior
from models.system import singular_value_ratio

__all__ = ["MAX_CONDITION_INVERSE", "MAX_CONDITION_SYSTEM"]


_EPS = float(np.finfo(np.float64).eps)

MAX_CONDITION_INVERSE = 1.0 / math.sqrt(_EPS)
"""Largest 2-norm condition number of H accepted by ``inverse`` and ``pseudo_inverse``
(about 6.7e7). Beyond it half of float64's digits are lost to round-off in W, and pixel
values known to float32 precision (about 1e-7) no longer determine rho at all."""

MAX_CONDITION_SYSTEM = 1.0 / (1e4 * _EPS)
"""Largest condition number (after scaling to unit diagonal) of H R H^t + R_nn accepted
by the Wiener estimators (about 4.5e11): Cholesky is backward stable, so the relative
round-off error of W stays below cond * eps = 1e-4."""


def _json_float(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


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


def _error_variance(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) the diagonal of an error covariance E: (n, n), or (n,) when only it is kept."""
    return E if E.ndim == 1 else np.diag(E)


def _error_std(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) standard deviations of an error covariance E (round-off negatives read as 0);
    E is (n, n), or its diagonal (n,) (large domains, `FULL_COVARIANCE_MAX_N`)."""
    return np.sqrt(np.clip(_error_variance(E), 0.0, None))


def _predicted_rmse(E: NDArray[np.float64]) -> float:
    """The RMSE over the n angles that an error covariance E (or its diagonal) predicts,
    sqrt(trace(E) / n)."""
    trace = float(np.trace(E)) if E.ndim == 2 else float(np.sum(E))
    return math.sqrt(max(trace, 0.0) / E.shape[0])


def _summary(
    H: NDArray[np.float64],
    svals: NDArray[np.float64],
    sample_count: int | None,
    condition_system: float,
    max_condition: float,
    rank: int,
    E: NDArray[np.float64],
) -> dict[str, Any]:
    """The training summary; `sample_count` None when there were no samples (no prior)."""
    m, n = H.shape
    return {
        "sample_count": 0 if sample_count is None else sample_count,
        "m": m,
        "n": n,
        "condition_number_H": _json_float(_condition(svals)),
        "rank_H": rank,
        "condition_number_system": _json_float(condition_system),
        "max_condition_number": max_condition,
        "prior": "none" if sample_count is None else "samples",
        "predicted_rmse": _predicted_rmse(E),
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
