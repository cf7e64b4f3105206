"""The training prior: validated training samples and grid, and their moments.

From N sample BRDFs rho on the grid: the mean mu, the correlation R = <rho rho^t> and
the covariance C = R - mu mu^t (the patent's eq. 22 takes R; the affine and mixture
estimators take mu and C).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import ShapeError
from models.grid import AngleGrid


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
