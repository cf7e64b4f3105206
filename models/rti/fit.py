"""Least-squares fits of relit images into a light basis, and per-plane 8-bit quantisation.

A relit image at T sample lights is, per pixel and channel, a vector x (T,); its fit in a
basis B (T, k) (`models.rti.bases`) is the coefficient vector c = argmin ||B c - x||, one
product c = F x with F (k, T) the least-squares operator of B. Relighting of a linear
estimator is itself linear in the pixel vector v (`models.relighting`: x = A v + c0), so
the coefficients are c = (F A) v + F c0: the fit of a whole image is one matrix per
channel, computed once.

Offers
------
- `fit_operator(B, weights=None)`: F (k, T), the (weighted) least-squares operator,
  refusing a rank-deficient basis (lights that cannot tell its terms apart).
- `fit_coefficients(x, B)`: coefficients (..., k) of values (..., T).
- `Quantised`, `quantise_planes(planes)`: 8-bit codes per plane with relight's
  ``scale``/``bias`` (value = (code / 255 - bias) * scale); `dequantise(q)`.

Reference: relight (CNR-ISTI) src/rti.cpp and OpenLIME src/ShaderRTI.js for the
``(c/255 - bias) scale`` convention of ``info.json`` materials.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import IllConditionedError, InvalidInputError, ShapeError

__all__ = ["Quantised", "dequantise", "fit_coefficients", "fit_operator", "quantise_planes"]

_RCOND = 1e-10
"""Singular values of the scaled basis below this times the largest are a rank loss."""
_FLAT = 1e-12
"""A plane whose range is below this (relative to 1) is constant: its scale is set to 1."""


def fit_operator(B: ArrayLike, weights: ArrayLike | None = None) -> NDArray[np.float64]:
    """The least-squares operator F (k, T) of a basis at T lights: c = F x.

    Parameters
    ----------
    B : (T, k) array_like
        The basis at the sample lights.
    weights : (T,) array_like, optional
        Non-negative weights of the lights (e.g. solid angles); uniform when omitted.

    Returns
    -------
    (k, T) ndarray

    Raises
    ------
    IllConditionedError
        If the lights do not determine every term (rank of B below k).

    Examples
    --------
    >>> from models.rti.bases import ptm_basis, unit_directions
    >>> rng = np.random.default_rng(0)
    >>> lights = unit_directions(np.c_[rng.uniform(-0.6, 0.6, (20, 2)), np.ones(20)])
    >>> B = ptm_basis(lights)
    >>> np.allclose(fit_operator(B) @ B, np.eye(6))
    True
    """
    B = finite_array(B, "B")
    if B.ndim != 2 or B.shape[0] < B.shape[1]:
        raise ShapeError(f"B must be (T, k) with T >= k lights, got {B.shape}")
    sqrt_w = np.ones(B.shape[0])
    if weights is not None:
        w = finite_array(weights, "weights")
        if w.shape != (B.shape[0],) or np.any(w < 0):
            raise ShapeError(f"weights must be ({B.shape[0]},) and non-negative")
        sqrt_w = np.sqrt(w)
    Bw = B * sqrt_w[:, None]
    norms = np.linalg.norm(Bw, axis=0)
    if np.any(norms == 0):
        raise IllConditionedError("a basis term is zero at every sample light")
    U, s, Vt = scipy.linalg.svd(Bw / norms, full_matrices=False, check_finite=False)
    if s[-1] <= _RCOND * s[0]:
        raise IllConditionedError(
            f"the {B.shape[0]} sample lights do not determine the {B.shape[1]} basis terms "
            f"(rank {int(np.sum(s > _RCOND * s[0]))}); use lights spread over the hemisphere"
        )
    # c = diag(1/norms) V diag(1/s) U^t diag(sqrt_w) x
    return ((Vt.T / s) @ U.T) / norms[:, None] * sqrt_w[None, :]


def fit_coefficients(x: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
    """Least-squares coefficients (..., k) of values x (..., T) in a basis B (T, k).

    Examples
    --------
    >>> from models.rti.bases import hsh_basis, unit_directions
    >>> rng = np.random.default_rng(1)
    >>> lights = unit_directions(np.c_[rng.uniform(-0.7, 0.7, (40, 2)), np.ones(40)])
    >>> B = hsh_basis(lights)
    >>> c = rng.normal(size=(2, 9))
    >>> np.allclose(fit_coefficients(c @ B.T, B), c)
    True
    """
    x = finite_array(x, "x")
    F = fit_operator(B)
    if x.shape[-1] != F.shape[1]:
        raise ShapeError(f"x has {x.shape[-1]} values on its last axis, B has {F.shape[1]} lights")
    return x @ F.T


@dataclass(frozen=True)
class Quantised:
    """Coefficient planes as 8-bit codes: value = (code / 255 - bias) * scale.

    Attributes
    ----------
    codes : (..., k) uint8 ndarray
        One code per pixel and plane.
    scale : (k,) ndarray
        Per plane: the range of its values (1 for a constant plane).
    bias : (k,) ndarray
        Per plane: -min / scale, so code 0 is the plane's minimum.

    Examples
    --------
    >>> q = quantise_planes([[0.0, 2.0], [1.0, 4.0]])
    >>> q.codes.tolist(), q.scale.tolist(), q.bias.tolist()
    ([[0, 0], [255, 255]], [1.0, 2.0], [-0.0, -1.0])
    """

    codes: NDArray[np.uint8]
    scale: NDArray[np.float64]
    bias: NDArray[np.float64]


def quantise_planes(
    planes: ArrayLike, limits: tuple[ArrayLike, ArrayLike] | None = None
) -> Quantised:
    """Quantise each plane (last axis) to 8 bits over its own range of values.

    Parameters
    ----------
    planes : (..., k) array_like
        Coefficient values, planes on the last axis.
    limits : ((k,), (k,)) array_likes, optional
        Each plane's lowest and highest value over the whole image, when ``planes`` is a
        part of it (a tile): every part is then quantised alike. Default: the planes' own.

    Returns
    -------
    Quantised

    Examples
    --------
    >>> q = quantise_planes(np.linspace(-1, 1, 11)[:, None])
    >>> float(np.max(np.abs(dequantise(q)[:, 0] - np.linspace(-1, 1, 11)))) <= 1 / 255
    True
    """
    x = finite_array(planes, "planes")
    if x.ndim < 1 or x.size == 0:
        raise ShapeError(f"planes must have a last axis and values, got {x.shape}")
    flat = x.reshape(-1, x.shape[-1])
    if limits is None:
        low, high = flat.min(axis=0), flat.max(axis=0)
    else:
        low, high = (finite_array(a, "limits").reshape(-1) for a in limits)
        if low.shape != (x.shape[-1],) or high.shape != low.shape:
            raise ShapeError(f"limits must be two ({x.shape[-1]},) arrays")
        if np.any(high < low):
            raise InvalidInputError("limits: a plane's highest value is below its lowest")
    scale = high - low
    flat_planes = scale <= _FLAT * np.maximum(1.0, np.abs(high))
    scale = np.where(flat_planes, 1.0, scale)
    bias = -low / scale
    codes = np.rint((x - low) / scale * 255.0)
    np.clip(codes, 0, 255, out=codes)
    return Quantised(codes.astype(np.uint8), scale, bias)


def dequantise(q: Quantised) -> NDArray[np.float64]:
    """The values (..., k) the codes stand for: (code / 255 - bias) * scale.

    Examples
    --------
    >>> dequantise(Quantised(np.array([0, 255], np.uint8)[:, None], np.array([2.0]),
    ...                      np.array([0.5]))).tolist()
    [[-1.0], [1.0]]
    """
    return (q.codes / 255.0 - q.bias) * q.scale
