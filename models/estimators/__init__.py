"""BRDF estimators rho_hat = W v + b, trained once and applied at GEMM speed.

With v = H rho + n (H the (m, n) system matrix, n noise uncorrelated with rho) the
patent's three estimators, an affine variant and a mixture prior, one module per
concept:

- `models.estimators.kinds`: the one interface of every kind (`BrdfEstimator`, whose
  ``estimation`` returns an `Estimation`) and the registry of stored kinds (`KINDS`,
  `register_kind`, `estimator_from_stored`);
- `models.estimators.maps`: `PixelMap`, what an estimator computes per pixel of an
  image (BRDF maps, its other maps and layers, relit values under new lights);
- `models.estimators.operator`: `LinearOperator`, the one way a linear product
  y = W v + b happens (pixel rows and image tiles alike, with one overflow rule);
- `models.estimators.linear`: `Estimator`, the trained linear value and its stored form;
- `models.estimators.methods`: the linear methods by name (`METHODS`: ``inverse``,
  ``pseudo_inverse``, ``wiener``, ``wiener_affine``), each with its predicted error;
- `models.estimators.mixture`: ``wiener_mixture``, `MixtureEstimator` and
  `MixturePosterior`, split by `models.estimators.kmeans` when one set is given;
- `models.estimators.prior` and `models.estimators.solve`: the training samples'
  moments, the conditioned solves and the predicted-error summary;
- `models.estimators.training`: `train`, the dispatcher over all of them;
- `models.estimators.varying`: `VaryingEstimator`, each pixel's own estimator under near
  LEDs, applied exactly at every pixel (one m x m solve a pixel, tiled).

Every estimator carries its predicted error: the error covariance
E = <(rho - rho_hat)(rho - rho_hat)^t> under the training prior and the noise model, its
per-angle standard deviation and the predicted RMSE sqrt(trace(E) / n).

Reference: the patent's eqs. 7-22 (claims 1-3); the affine form is the standard linear
MMSE estimator with a non-zero prior mean; the mixture form is the MMSE estimator of a
Gaussian-mixture prior under a linear Gaussian model (e.g. C. M. Bishop, Pattern
Recognition and Machine Learning, 2006, sections 2.3.3 and 9.2).
"""

from models.estimators.kinds import (
    KINDS,
    BrdfEstimator,
    Estimation,
    estimation_at,
    estimator_from_stored,
    register_kind,
)
from models.estimators.linear import Estimator
from models.estimators.maps import PixelMap, PixelWindow
from models.estimators.methods import METHODS
from models.estimators.mixture import MAX_COMPONENTS, MixtureEstimator, MixturePosterior
from models.estimators.operator import LinearOperator
from models.estimators.solve import MAX_CONDITION_INVERSE, MAX_CONDITION_SYSTEM
from models.estimators.training import train

__all__ = [
    "KINDS",
    "MAX_COMPONENTS",
    "MAX_CONDITION_INVERSE",
    "MAX_CONDITION_SYSTEM",
    "METHODS",
    "BrdfEstimator",
    "Estimation",
    "Estimator",
    "LinearOperator",
    "MixtureEstimator",
    "MixturePosterior",
    "PixelMap",
    "PixelWindow",
    "estimation_at",
    "estimator_from_stored",
    "register_kind",
    "train",
]
