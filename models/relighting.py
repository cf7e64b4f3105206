"""Relighting: the camera's pixel value of an estimated BRDF under a new illumination.

A pixel under an illumination with system-matrix row h_new = s l_new^t
(docs/method.md, 'Relighting') has the value v_new = h_new rho. With an estimated BRDF
rho_hat that is

    v_new = s l_new^t rho_hat,

and for a linear estimator rho_hat = W v + b it is one dot product with the stored pixel
vector v itself:

    v_new = (h_new W) v + h_new b,

so a relit image needs neither the BRDF maps nor more than m numbers per pixel.

Offers
------
- `relighting_operator(H_new, W, b)`: ``(A, c)`` with ``A = H_new W`` (T, m) and
  ``c = H_new b`` (T,), the map from pixel vectors to relit values of a linear estimator.
- `relight_pixels(v, A, c)`: ``v A^t + c`` for pixel vectors on the last axis.
- `relight_brdf(rho, H_new)`: ``rho H_new^t`` for BRDFs on the last axis (any estimator).

Reference: the patent's eqs. 1-5 (v_i = s rho^t l_i) applied to a new l_i.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix
from models.errors import ShapeError

__all__ = ["relight_brdf", "relight_pixels", "relighting_operator"]


def relighting_operator(
    H_new: ArrayLike, W: ArrayLike, b: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the linear map from pixel vectors to relit values.

    Parameters
    ----------
    H_new : (T, n) array_like
        System-matrix rows ``s l_new^t`` of the T new illuminations on the estimator's grid
        (`models.system.system_matrix`).
    W : (n, m) array_like
        The estimator's matrix.
    b : (n,) array_like, optional
        The estimator's offset (zero when omitted).

    Returns
    -------
    A : (T, m) ndarray
        ``H_new W``.
    c : (T,) ndarray
        ``H_new b``.

    Raises
    ------
    ShapeError
        If the shapes do not chain (H_new's n against W's n, b's length).

    Examples
    --------
    >>> H_new = np.array([[0.0, 1.0, 0.0]])
    >>> W = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    >>> relighting_operator(H_new, W, np.array([0.0, 0.1, 0.0]))
    (array([[0.5, 0.5]]), array([0.1]))
    """
    H_new = matrix(H_new, "new system matrix H_new")
    W = matrix(W, "estimator matrix W")
    n = W.shape[0]
    if H_new.shape[1] != n:
        raise ShapeError(
            f"H_new must have one column per grid angle of W (n = {n}), got shape {H_new.shape}"
        )
    b = np.zeros(n) if b is None else finite_array(b, "estimator offset b")
    if b.shape != (n,):
        raise ShapeError(f"the offset b must have shape ({n},), got {b.shape}")
    return H_new @ W, H_new @ b


def relight_pixels(v: ArrayLike, A: ArrayLike, c: ArrayLike) -> NDArray[np.floating]:
    """Relit values of pixel vectors: ``v A^t + c``.

    Parameters
    ----------
    v : (..., m) array_like
        Normalised pixel vectors (the rig's units) on the last axis; float32 stays float32.
    A : (T, m) array_like
        From `relighting_operator`.
    c : (T,) array_like
        From `relighting_operator`.

    Returns
    -------
    (..., T) ndarray
        The relit value under each new illumination.

    Raises
    ------
    ShapeError
        If the last axis of ``v`` is not m.

    Examples
    --------
    >>> A, c = np.array([[0.5, 0.5]]), np.array([0.1])
    >>> relight_pixels(np.array([[1.0, 3.0]]), A, c)
    array([[2.1]])
    """
    v = np.asarray(v)
    dtype = np.float32 if v.dtype == np.float32 else np.float64
    A = np.asarray(A, dtype=dtype)
    if v.ndim == 0 or A.ndim != 2 or v.shape[-1] != A.shape[1]:
        raise ShapeError(
            f"pixel vectors must have m = {A.shape[-1]} values on the last axis, got {v.shape}"
        )
    out = np.matmul(v.astype(dtype, copy=False), A.T)
    out += np.asarray(c, dtype=dtype)
    return out


def relight_brdf(rho: ArrayLike, H_new: ArrayLike) -> NDArray[np.floating]:
    """Relit values of BRDFs: ``rho H_new^t`` (``s l_new^t rho`` per BRDF).

    Parameters
    ----------
    rho : (..., n) array_like
        BRDFs on the grid of ``H_new`` (luminance factors); float32 stays float32.
    H_new : (T, n) array_like
        System-matrix rows of the new illuminations.

    Returns
    -------
    (..., T) ndarray

    Raises
    ------
    ShapeError
        If the last axis of ``rho`` is not n.

    Examples
    --------
    >>> relight_brdf(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 1.0, 0.0], [0.5, 0.0, 0.5]]))
    array([[2., 2.]])
    """
    rho = np.asarray(rho)
    dtype = np.float32 if rho.dtype == np.float32 else np.float64
    H_new = np.asarray(H_new, dtype=dtype)
    if rho.ndim == 0 or H_new.ndim != 2 or rho.shape[-1] != H_new.shape[1]:
        raise ShapeError(f"BRDFs must have n = {H_new.shape[-1]} values on the last axis")
    return np.matmul(rho.astype(dtype, copy=False), H_new.T)
