"""The log posterior weights of `MixtureEstimator` for a tile of pixels, two ways.

Up to a constant, log w_k(v) = log pi_k - log det L_k - |L_k^-1 (v - H mu_k)|^2 / 2
(docs/method.md, 'The mixture prior'):

- `whitened_log_weights`: by whitening, one GEMM of [v; 1] against the stacked
  [L_k^-1 | -L_k^-1 H mu_k], squared and summed (K m rows per pixel); the float64 path,
  within a few roundings of each squared distance;
- `quadratic_log_weights`: as one quadratic form of v, the features
  [u_i u_j (i <= j); u; 1] of u = v - c against a (K + 1, features) matrix in one
  float64 GEMM (`quadratic_form`): half the products and no square or sum pass, for
  float32 pixels; its rounding grows with |u|^2, so a pixel past the form's bound
  (`QUADRATIC_TOLERANCE`) is whitened instead.

Both lay the result out component-major (K, T), as the softmax of
`MixtureEstimator._weights` reads it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "QUADRATIC_TOLERANCE",
    "buffer_rows",
    "nearest_component",
    "quadratic_form",
    "quadratic_log_weights",
    "whitened_log_weights",
]

QUADRATIC_TOLERANCE = 1e-7
"""Largest rounding error of a float32 pixel's log-weights computed as one quadratic form:
it moves a weight by about twice that, relatively, under four float32 roundings (6e-8
each); a pixel whose bound is above it is whitened instead."""


def buffer_rows(K: int, m: int) -> int:
    """Rows of T float64 values either way works in: the whitened residuals, [v; 1] and
    the log-weights, or the quadratic features and the log-weights with |u|^2.

    Examples
    --------
    >>> buffer_rows(2, 1), buffer_rows(7, 49)
    (6, 1283)
    """
    return max(K * m + m + K + 1, m * (m + 1) // 2 + m + 1 + K + 1)


def quadratic_form(
    G: NDArray[np.float64], H_mu: NDArray[np.float64], pi: NDArray[np.float64],
    log_prior: NDArray[np.float64],
) -> dict[str, Any]:  # fmt: skip
    """The log-weights log_prior_k - |G_k (v - H mu_k)|^2 / 2 as one quadratic form.

    With u = v - c (c = sum_k pi_k H mu_k, so that u is small where the pixels are),
    P_k = G_k^t G_k and d_k = H mu_k - c, the log-weight is
    -u^t P_k u / 2 + (P_k d_k)^t u + log_prior_k - d_k^t P_k d_k / 2: a row of
    coefficients against the features [u_i u_j (i <= j); u; 1]. A last row sums the
    squares u_i^2. The features and their product carry a rounding error of at most
    gamma (a |u|^2 + b |u| + c), gamma = (features + 4) float64 unit roundoffs,
    a = max_k lambda_max(|P_k|) / 2, b = max_k |P_k d_k|, c = max_k |constant_k| (the
    dot-product bound, N. J. Higham, Accuracy and Stability of Numerical Algorithms,
    2002, section 3.1); ``quadratic_limit`` is the largest |u|^2 where it stays below
    `QUADRATIC_TOLERANCE` (-1 when nowhere: every pixel is whitened).

    Parameters
    ----------
    G : (K, m, m) ndarray
        The whitening factors L_k^-1.
    H_mu : (K, m) ndarray
    pi : (K,) ndarray
    log_prior : (K,) ndarray
        log pi_k - log det L_k.

    Returns
    -------
    dict
        ``quadratic`` (K + 1, features), ``centre`` (m,) and ``quadratic_limit``.

    Examples
    --------
    >>> G = np.array([[[1.0]], [[0.5]]])
    >>> form = quadratic_form(G, np.array([[0.0], [2.0]]), np.array([0.5, 0.5]), np.zeros(2))
    >>> form["centre"].tolist(), form["quadratic"].round(3).tolist()
    ([1.0], [[-0.5, -1.0, -0.5], [-0.125, 0.25, -0.125], [1.0, 0.0, 0.0]])
    """
    K, m, _ = G.shape
    centre = pi @ H_mu
    i, j = np.triu_indices(m)
    features = len(i) + m + 1
    form = np.zeros((K + 1, features))
    a = b = c = 0.0
    for k in range(K):
        P = G[k].T @ G[k]
        d = H_mu[k] - centre
        linear = P @ d
        form[k, : len(i)] = np.where(i == j, -0.5, -1.0) * P[i, j]
        form[k, len(i) : -1] = linear
        form[k, -1] = log_prior[k] - 0.5 * float(d @ linear)
        a = max(a, 0.5 * float(np.linalg.eigvalsh(np.abs(P)).max()))
        b = max(b, float(np.linalg.norm(linear)))
        c = max(c, abs(float(form[k, -1])))
    form[K, np.flatnonzero(i == j)] = 1.0
    gamma = (features + 4) * np.finfo(np.float64).eps / 2
    room = QUADRATIC_TOLERANCE / gamma - c
    if room <= 0.0 or a <= 0.0:
        limit = -1.0
    else:  # the root in |u| of a |u|^2 + b |u| = room
        limit = ((-b + math.sqrt(b * b + 4.0 * a * room)) / (2.0 * a)) ** 2
    return {"quadratic": np.ascontiguousarray(form), "centre": centre, "quadratic_limit": limit}


def whitened_log_weights(
    cache: Mapping[str, Any], buffer: NDArray[np.float64], columns: NDArray[Any]
) -> NDArray[np.float64]:
    """The log-weights (K, T) of [v; 1] in columns (m + 1, T), by whitening.

    One GEMM of [v; 1] against [G | -offsets] scaled by sqrt(1/2) (``G_offsets``: the
    halved squared residuals without a separate pass subtracting the offsets), squared,
    and subtracted from ``log_prior`` in m passes over (K, T) slices (a reduction over
    the middle axis of (K, m, T) takes a slower strided loop).


    Examples
    --------
    Two components in one dimension, pixels v = 1 and 3:

    >>> G, H_mu = np.array([[[1.0]], [[0.5]]]), np.array([[0.0], [2.0]])
    >>> cache = quadratic_form(G, H_mu, np.array([0.5, 0.5]), np.zeros(2))
    >>> cache["log_prior"] = np.zeros(2)
    >>> cache["G_offsets"] = np.array([[1.0, 0.0], [0.5, -1.0]]) / np.sqrt(2.0)
    >>> columns = np.array([[1.0, 3.0], [1.0, 1.0]])
    >>> whitened_log_weights(cache, np.empty(buffer_rows(2, 1) * 2), columns).round(3).tolist()
    [[-0.5, -4.5], [-0.125, -0.125]]
    """
    log_prior = cache["log_prior"]
    K = log_prior.shape[0]
    m = columns.shape[0] - 1
    T = columns.shape[1]
    Z = buffer[: K * m * T].reshape(K * m, T)
    augmented = buffer[K * m * T : (K * m + m + 1) * T].reshape(m + 1, T)
    augmented[...] = columns
    np.matmul(cache["G_offsets"], augmented, out=Z)  # L_k^-1 (v - H mu_k) / sqrt(2)
    Z *= Z
    squares = Z.reshape(K, m, T)
    log_w = buffer[(K * m + m + 1) * T : (K * m + m + K + 1) * T].reshape(K, T)
    np.subtract(log_prior[:, None], squares[:, 0], out=log_w)
    for i in range(1, m):
        log_w -= squares[:, i]
    return log_w


def quadratic_log_weights(
    cache: Mapping[str, Any], buffer: NDArray[np.float64], columns: NDArray[Any]
) -> NDArray[np.float64]:
    """The log-weights (K, T) of [v; 1] in columns (m + 1, T), as one quadratic form.

    The features (one product of rows per i for u_i u_j, j >= i) and one GEMM against
    ``quadratic`` (`quadratic_form`); the pixels whose |u|^2 (the GEMM's last row) is past
    ``quadratic_limit`` are whitened (`whitened_log_weights`) instead.


    Examples
    --------
    Two components in one dimension, pixels v = 1 and 3:

    >>> G, H_mu = np.array([[[1.0]], [[0.5]]]), np.array([[0.0], [2.0]])
    >>> cache = quadratic_form(G, H_mu, np.array([0.5, 0.5]), np.zeros(2))
    >>> cache["log_prior"] = np.zeros(2)
    >>> cache["G_offsets"] = np.array([[1.0, 0.0], [0.5, -1.0]]) / np.sqrt(2.0)
    >>> columns = np.array([[1.0, 3.0], [1.0, 1.0]])
    >>> quadratic_log_weights(cache, np.empty(buffer_rows(2, 1) * 2), columns).round(3).tolist()
    [[-0.5, -4.5], [-0.125, -0.125]]
    """
    form = cache["quadratic"]
    K = form.shape[0] - 1
    m = columns.shape[0] - 1
    T = columns.shape[1]
    rows = form.shape[1]
    features = buffer[: rows * T].reshape(rows, T)
    log_w = buffer[rows * T : (rows + K + 1) * T].reshape(K + 1, T)
    products = rows - m - 1
    u = features[products : products + m]
    # the float32 rows widened by a copy, then centred in place: the same float64 values as
    # one mixed-dtype subtract, which casts through a buffer (measured 1.4x slower)
    u[...] = columns[:m]
    np.subtract(u, cache["centre"][:, None], out=u)
    features[-1] = 1.0
    start = 0
    for i in range(m):
        np.multiply(u[i:], u[i], out=features[start : start + m - i])
        start += m - i
    np.matmul(form, features, out=log_w)
    limit = cache["quadratic_limit"]
    if not log_w[K].max() <= limit:  # also where |u|^2 is NaN
        far = np.flatnonzero(~(log_w[K] <= limit))
        exact = np.ones((m + 1, far.size), dtype=columns.dtype)
        exact[:m] = columns[:m, far]
        log_w[:K, far] = whitened_log_weights(cache, np.empty(buffer_rows(K, m) * far.size), exact)
    return log_w[:K]


def nearest_component(
    cache: Mapping[str, Any], v: NDArray[Any], log_w: NDArray[np.float64],
    best: NDArray[np.float64],
) -> None:  # fmt: skip
    """Where the squared distances overflowed (``best`` not finite), give the whole weight
    to the nearest component in whitened distance, scaled before squaring: such a pixel
    is far from every component. ``log_w`` (K, T) and ``best`` (T,) are updated.

    Examples
    --------
    >>> cache = {"G": np.array([[1.0], [0.5]]), "offsets": np.array([0.0, 1.0])}
    >>> log_w, best = np.zeros((2, 1)), np.array([np.inf])
    >>> nearest_component(cache, np.array([[3.0]]), log_w, best)
    >>> log_w.ravel().tolist(), best.tolist()
    ([-inf, 0.0], [0.0])
    """
    K = log_w.shape[0]
    far = np.flatnonzero(~np.isfinite(best))
    Z_far = cache["G"] @ v[far].T.astype(np.float64) - cache["offsets"][:, None]
    Z_far /= np.abs(Z_far).max(axis=0)
    nearest = (Z_far * Z_far).reshape(K, v.shape[1], -1).sum(axis=1).argmin(axis=0)
    log_w[:, far] = -np.inf
    log_w[nearest, far] = 0.0
    best[far] = 0.0
