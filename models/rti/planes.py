"""Coefficient planes of an RTI export as linear maps of a linear estimator's pixel vectors.

For a linear estimator the relit value of a pixel under light i, in colour channel k, is
``x[i, k] = g_k (A_i . v_k + c_i)`` (`models.relighting`: A = H_new W, c = H_new b; g the
rig's channel gains; v_k the pixel vector of channel k, or of the one grey channel). With
u the pixel's vectors of all channels end to end (C m values), the relit values of all
lights are x = T u + t (`relit_map`), and every plane of every export is a linear map
``planes = M u + o`` of u, computed once per object:

- `fit_planes(T, t, F)`: the least-squares coefficients of a basis (PTM, HSH; F from
  `models.rti.fit.fit_operator`) in the ``rgb`` layout, plane ``3 j + k`` the j-th
  coefficient of channel k.
- `pca_planes(T, t, u_mean, u_cov, ...)`: a light basis with PCA planes (relight's
  ``mrgb`` layout, which OpenLIME's ``rbf`` and ``bilinear`` types read): principal
  components of the relit values x over the object's pixels (from the mean and covariance
  of u: Cov x = T Cov(u) T^t, so no relit image is ever formed), the basis quantised to
  8 bits as relight stores it (mean ``q / 255``, plane p ``(q - 127) / range_p``), and the
  planes solved by least squares against the *quantised* basis so its rounding is
  compensated. Where the node lights are the relit lights (bilinear nodes) the decoded
  value at a node is x itself up to the planes' truncation and 8-bit rounding.

Reference: relight (CNR-ISTI) src/cli/rtibuilder.cpp (basis and ``range`` of ``info.json``)
and OpenLIME src/ShaderRTI.js (``loadBasis``, the MRGB decoder).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError

__all__ = ["PCAPlanes", "PlaneMap", "fit_planes", "pca_planes", "relit_map"]

MAX_PCA_PLANES = 45
"""15 RGB textures: OpenLIME binds one per 3 planes, WebGL 2 guarantees 16 units."""


@dataclass(frozen=True)
class PlaneMap:
    """Planes of pixels as an affine map of their vectors: planes = u @ M^t + o.

    Attributes
    ----------
    M : (k, d) ndarray
    o : (k,) ndarray

    Examples
    --------
    >>> p = PlaneMap(np.eye(2), np.zeros(2))
    >>> p.apply(np.array([[1.0, 2.0]])).tolist()
    [[1.0, 2.0]]
    """

    M: NDArray[np.float64]
    o: NDArray[np.float64]

    def apply(self, u: ArrayLike) -> NDArray[np.float64]:
        """Planes (..., k) of pixel vectors u (..., d)."""
        return np.asarray(u) @ self.M.T + self.o


def relit_map(
    A: ArrayLike, c: ArrayLike, channels: int, gain: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The affine map from a pixel's vectors u (C m) to its relit RGB values (3 N).

    Parameters
    ----------
    A : (N, m) array_like
        Relighting rows of N lights (`models.relighting.relighting_operator`, already
        times any exposure factor).
    c : (N,) array_like
        Their offsets.
    channels : {1, 3}
        C: a grey stack is shown as grey RGB, an RGB stack channel by channel.
    gain : (C,) array_like, optional
        Channel gains multiplied into the relit values (the rig's channel sensitivities).

    Returns
    -------
    T : (3 N, C m) ndarray
        Row ``3 i + k``: light i, colour k.
    t : (3 N,) ndarray

    Examples
    --------
    >>> T, t = relit_map([[1.0, 2.0]], [0.5], 1)
    >>> T.tolist(), t.tolist()
    ([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]], [0.5, 0.5, 0.5])
    """
    A = finite_array(A, "A")
    c = finite_array(c, "c")
    if A.ndim != 2 or c.shape != (A.shape[0],):
        raise ShapeError(f"A must be (N, m) and c (N,), got {A.shape} and {c.shape}")
    if channels not in (1, 3):
        raise InvalidInputError(f"channels must be 1 or 3, got {channels}")
    g = np.ones(channels) if gain is None else finite_array(gain, "gain").reshape(-1)
    if g.shape != (channels,):
        raise ShapeError(f"gain must have {channels} values, got {g.shape}")
    N, m = A.shape
    T = np.zeros((N, 3, channels * m))
    t = np.zeros((N, 3))
    for k in range(3):
        source = k if channels == 3 else 0
        T[:, k, source * m : (source + 1) * m] = g[source] * A
        t[:, k] = g[source] * c
    return T.reshape(3 * N, channels * m), t.reshape(3 * N)


def fit_planes(T: ArrayLike, t: ArrayLike, F: ArrayLike) -> PlaneMap:
    """Least-squares coefficient planes in the ``rgb`` layout (plane 3 j + k).

    Parameters
    ----------
    T, t : see `relit_map`
        The relit values at the N sample lights.
    F : (k, N) array_like
        The basis' least-squares operator at those lights (`models.rti.fit.fit_operator`).

    Returns
    -------
    PlaneMap
        3 k planes.

    Examples
    --------
    >>> T, t = relit_map([[1.0], [3.0]], [0.0, 0.0], 1)
    >>> planes = fit_planes(T, t, [[0.5, 0.5]])  # the mean of two lights
    >>> planes.apply([[2.0]]).tolist()
    [[4.0, 4.0, 4.0]]
    """
    T = finite_array(T, "T")
    t = finite_array(t, "t")
    F = finite_array(F, "F")
    if F.ndim != 2 or T.shape[0] != 3 * F.shape[1]:
        raise ShapeError(f"F must be (k, N) with 3 N = {T.shape[0]} rows of T, got {F.shape}")
    k3 = np.kron(F, np.eye(3))  # (3 k, 3 N): colour k of coefficient j from colour k
    return PlaneMap(k3 @ T, k3 @ t)


@dataclass(frozen=True)
class PCAPlanes:
    """A light basis with PCA planes, quantised as relight writes it.

    Attributes
    ----------
    planes : PlaneMap
        The k planes of a pixel, solved against the quantised basis.
    mean_codes : (N, 3) uint8 ndarray
        The mean relit value per light and colour, ``q / 255``.
    basis_codes : (k, N, 3) uint8 ndarray
        Plane p's weight per light and colour, ``(q - 127) / ranges[p]``.
    ranges : (k,) ndarray
    rms_truncation : float
        Predicted RMS of the relit values the k planes leave out (before rounding).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> T, t = relit_map(rng.uniform(0, 0.1, (16, 4)), np.zeros(16), 1)
    >>> pca = pca_planes(T, t, np.full(4, 1.0), np.eye(4), max_planes=6)
    >>> pca.basis_codes.shape, pca.planes.M.shape
    ((6, 16, 3), (6, 4))
    """

    planes: PlaneMap
    mean_codes: NDArray[np.uint8]
    basis_codes: NDArray[np.uint8]
    ranges: NDArray[np.float64]
    rms_truncation: float

    def basis(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The dequantised ``(mean (N, 3), basis (k, N, 3))`` a decoder reads."""
        mean = self.mean_codes / 255.0
        basis = (self.basis_codes.astype(np.float64) - 127.0) / self.ranges[:, None, None]
        return mean, basis


def pca_planes(
    T: ArrayLike,
    t: ArrayLike,
    u_mean: ArrayLike,
    u_cov: ArrayLike,
    *,
    max_planes: int = 27,
    tolerance: float = 0.25 / 255,
) -> PCAPlanes:
    """Principal planes of the relit values x = T u + t over an object's pixels.

    Parameters
    ----------
    T, t : see `relit_map`
        Relit RGB values at the basis' N lights (bilinear nodes or RBF lights).
    u_mean : (d,) array_like
        Mean of the pixel vectors u over the object.
    u_cov : (d, d) array_like
        Their covariance. The components are those of the relit values' second moments
        about the stored mean (the mean clipped to [0, 1] and rounded to 8 bits).
    max_planes : int
        At most this many planes (a multiple of 3, at most 45).
    tolerance : float
        Fewest planes (a multiple of 3) whose predicted RMS truncation is at most this.

    Returns
    -------
    PCAPlanes

    Raises
    ------
    InvalidInputError
        If ``max_planes`` is not a positive multiple of 3 up to 45.

    Examples
    --------
    >>> T, t = relit_map(np.ones((4, 1)), np.zeros(4), 1)  # one image shown at 4 lights
    >>> pca = pca_planes(T, t, [0.5], [[0.01]], max_planes=3)
    >>> mean, basis = pca.basis()
    >>> x = pca.planes.apply([[0.7]]) @ basis.reshape(3, -1) + mean.ravel()
    >>> bool(np.all(np.abs(x - 0.7) < 1 / 255))
    True
    """
    T = finite_array(T, "T")
    t = finite_array(t, "t")
    u_mean = finite_array(u_mean, "u_mean")
    u_cov = finite_array(u_cov, "u_cov")
    if isinstance(max_planes, bool) or max_planes % 3 or not 3 <= max_planes <= MAX_PCA_PLANES:
        raise InvalidInputError(
            f"max_planes must be a multiple of 3 from 3 to {MAX_PCA_PLANES}, got {max_planes}"
        )
    d = T.shape[1]
    if u_mean.shape != (d,) or u_cov.shape != (d, d) or t.shape != (T.shape[0],):
        raise ShapeError(f"u_mean must be ({d},), u_cov ({d}, {d}) and t ({T.shape[0]},)")
    N = T.shape[0] // 3
    mean = T @ u_mean + t
    mean_codes = np.clip(np.rint(mean * 255.0), 0, 255).astype(np.uint8)
    mean_q = mean_codes / 255.0
    # second moments about the stored mean: a mean outside [0, 1] (highlights brighter
    # than full scale) is clipped there, and the planes must carry the difference
    D, E = scipy.linalg.eigh((u_cov + u_cov.T) / 2, check_finite=False)
    S = E * np.sqrt(np.maximum(D, 0.0))
    spread = np.column_stack([T @ S, mean - mean_q])
    U, sigma, _ = scipy.linalg.svd(spread, full_matrices=True, check_finite=False)
    variance = np.zeros(3 * N)
    variance[: sigma.size] = sigma**2
    k = 3
    while k < max_planes and np.sqrt(variance[k:].sum() / (3 * N)) > tolerance:
        k += 3
    k = min(k, 3 * N)
    rms = float(np.sqrt(variance[k:].sum() / (3 * N)))
    directions = U[:, :k]  # (3 N, k) orthonormal
    peak = np.max(np.abs(directions), axis=0)
    ranges = 127.0 / np.where(peak > 0, peak, 1.0)
    basis_codes = np.clip(np.rint(directions * ranges + 127.0), 0, 255).astype(np.uint8)
    Bq = (basis_codes.astype(np.float64) - 127.0) / ranges
    # planes by least squares against the quantised basis: its rounding is compensated
    solve = scipy.linalg.pinv(Bq, check_finite=False)
    planes = PlaneMap(solve @ T, solve @ (t - mean_q))
    return PCAPlanes(
        planes=planes,
        mean_codes=mean_codes.reshape(N, 3),
        basis_codes=np.ascontiguousarray(basis_codes.T.reshape(k, N, 3)),
        ranges=ranges,
        rms_truncation=rms,
    )
