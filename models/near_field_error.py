"""The posterior error of each pixel's own estimator under near LEDs.

The estimator trained for a pixel's point x (`models.near_field`) has the error
covariance of the linear MMSE estimate, the posterior covariance

    E(x) = S - S H(x)^t G(x)^-1 H(x) S,    G(x) = H(x) S H(x)^t + R_nn(x),

with S the prior's R (``wiener``) or C (``wiener_affine``) and R_nn(x) the noise model at
the pixel's own signal (as the estimate's solve builds it). Its square-rooted diagonal
is the ``error_std`` of `models.estimators.train` for H(x): what
`models.estimators.Estimator.error_std` of an estimator trained at that pixel says.

Only the diagonal is formed: with G = L L^t (one Cholesky factor a pixel, for all n
directions), diag(S H^t G^-1 H S) is the squared column norms of L^-1 (H S). H(x) S comes
from S's rows gathered at each ray's (at most 3) directions, so a pixel costs one
m x m factorisation and one (m x m) (m x n) product, about m^2 n multiply-adds: 5.6e6
for 49 LEDs on a 3-degree dome (n = 2353). That was 3,675 CPU s/Mpx there, 4.4 times the
kind's estimate of the same 16 x 16 pixels in the same run, at load 15
(``python -m benchmarks.bench_near_field_error``), so it is computed where it is asked
for (a pixel, a sample of points), not for whole images.

Offers
------
- `near_field_error_std(estimator, points_cm)`: (P, n) error standard deviations of the
  estimators trained at P points.

Reference: the posterior covariance of a linear Gaussian model (C. E. Rasmussen and
C. K. I. Williams, Gaussian Processes for Machine Learning, 2006, eq. 2.24), the patent's
eq. 22 at each pixel's H(x).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import IllConditionedError, ShapeError
from models.near_field import NearFieldEstimator, _padded

__all__ = ["near_field_error_std"]

Array = NDArray[np.float64]

_BLOCK = 32
"""Pixels whose H S (m, n) are held at once (32 x 49 x 2353 float64: 30 MB)."""


def near_field_error_std(estimator: NearFieldEstimator, points_cm: ArrayLike) -> Array:
    """The error standard deviation per direction of each point's own estimator.

    Parameters
    ----------
    estimator : NearFieldEstimator
        The per-pixel estimator (`models.near_field.train_near_field`).
    points_cm : (P, 3) or (P, 2) array_like
        Surface points in cm (z = 0 when only x, y are given).

    Returns
    -------
    (P, n) ndarray
        sqrt(diag(S - S H(x)^t (H(x) S H(x)^t + R_nn(x))^-1 H(x) S)) at each point.

    Raises
    ------
    ShapeError, NonFiniteError
        Points not (P, 3) or (P, 2), or not finite.
    RayOffGridError
        An LED not above a point.
    IllConditionedError
        A point whose H S H^t + R_nn is singular.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.domain import system_matrix
    >>> from models.estimators import train
    >>> from models.lights import PointLight
    >>> from models.near_field import train_near_field
    >>> rig = [PointLight((10.0 * x, 5.0, 30.0), mu=1.0) for x in (-1, 0, 1)]
    >>> F = np.eye(29) + 0.5
    >>> near = train_near_field("wiener", rig, hemisphere(30), F, {"sigma": 1e-3})
    >>> std = near_field_error_std(near, [[4.0, -2.0]])
    >>> own = train("wiener", system_matrix(rig, hemisphere(30), point_cm=(4.0, -2.0, 0.0)),
    ...             F, {"sigma": 1e-3})
    >>> bool(np.allclose(std[0], own.error_std, rtol=1e-6, atol=1e-9))
    True
    """
    points = finite_array(points_cm, "points_cm")
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise ShapeError(f"points_cm must be (P, 3) or (P, 2), got shape {points.shape}")
    if points.shape[1] == 2:
        points = np.hstack((points, np.zeros((len(points), 1))))
    S = estimator._gram()[0]
    prior = np.diag(S).copy()
    out = np.empty((len(points), estimator.n))
    for start in range(0, len(points), _BLOCK):
        block = points[start : start + _BLOCK]
        HS, G = _moments(estimator, block, S)
        out[start : start + _BLOCK] = np.sqrt(np.clip(prior - _quadratic(G, HS), 0.0, None))
    return out


def _moments(estimator: NearFieldEstimator, points: Array, S: Array) -> tuple[Array, Array]:
    """H(x) S (P, m, n) and G(x) = H(x) S H(x)^t + R_nn(x) (P, m, m) at P points, the
    illuminations in the rig's order."""
    est = estimator
    P, m, n = len(points), est.m, est.n
    HS = np.empty((P, m, n))
    G = np.empty((P, m, m))
    Hmu = np.empty((P, m))
    fixed, varying = est._fixed, est._varying
    if fixed.size:
        HS[:, fixed] = est._H_fixed @ S
        Hmu[:, fixed] = est._Hmu_fixed
    if varying.size:
        A = est._ray_weights(points, slice(None))  # (P K, n), <= 3 weights a row
        K = A.shape[0] // P
        ray_HS = (A @ S).reshape(P, K, n)
        ray_mu = (A @ est.mu).reshape(P, K)
        HS[:, varying] = ray_HS if est._single else np.matmul(est._owner, ray_HS)
        Hmu[:, varying] = ray_mu if est._single else ray_mu @ est._owner.T
        index, weight = _padded(A, 3)  # each ray's directions and weights
        gathered = np.take_along_axis(HS, index.reshape(P, 1, 3 * K), axis=2)
        ray_G = (gathered.reshape(P, m, K, 3) * weight.reshape(P, 1, K, 3)).sum(axis=3)
        G[:, :, varying] = ray_G if est._single else ray_G @ est._owner.T
    if fixed.size:
        G[:, :, fixed] = HS @ est._H_fixed.T
    G = (G + G.transpose(0, 2, 1)) / 2.0  # the same products two ways: kept symmetric
    est._add_noise(G, Hmu, np.arange(m))
    return HS, G


def _quadratic(G: Array, X: Array) -> Array:
    """diag(X^t G^-1 X) (P, n) of each pixel: squared column norms of L^-1 X, G = L L^t;
    LU where rounding makes a G indefinite, a singular G refused."""
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        try:
            return np.einsum("pmn,pmn->pn", X, np.linalg.solve(G, X))
        except np.linalg.LinAlgError:
            raise IllConditionedError(
                "H R H^t + R_nn is singular at one of these points; the lights give no "
                "independent signal there (add noise to the model or lights to the rig)"
            ) from None
    Z = np.matmul(np.linalg.inv(L), X)
    return np.einsum("pmn,pmn->pn", Z, Z)
