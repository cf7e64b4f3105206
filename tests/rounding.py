"""Tolerances for comparing one floating-point result computed two ways.

BLAS promises no particular order of summation: a product computed in one block and the
same product split over threads, tiled, or run on another CPU's kernels (OpenBLAS picks
Haswell, SkylakeX, Zen, ... kernels by CPU) may round differently. What it does promise
is the classical bound on a dot product of n terms evaluated in any order (with or without
FMA), |fl(x . y) - x . y| <= gamma_n |x| . |y| with gamma_n = n u / (1 - n u) and u the
unit round-off of the dtype (Higham, Accuracy and Stability of Numerical Algorithms,
2nd ed., eq. 3.5). Two such evaluations differ by at most twice that. Tests compare with
`assert_same_product` instead of asserting bitwise equality.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["assert_same_product", "product_rounding"]


def product_rounding(
    v: ArrayLike, W: ArrayLike, b: ArrayLike | None, dtype: Any
) -> NDArray[np.float64]:
    """Bound on |y1 - y2| for two evaluations in ``dtype`` of y = v W^t + b.

    Parameters
    ----------
    v : (..., m) array_like
        The vectors.
    W : (k, m) array_like
        The map.
    b : (k,) array_like, optional
        The offset, summed as one more term.
    dtype : numpy dtype
        The dtype both evaluations ran in.

    Returns
    -------
    bound : (..., k) ndarray
        Twice gamma_n times the scale of each result's terms, sum_j |v_j| |W_ij| + |b_i|.
    """
    W = np.abs(np.asarray(W, dtype=np.float64))
    scale = np.abs(np.asarray(v, dtype=np.float64)) @ W.T
    n = W.shape[1]
    if b is not None:
        scale = scale + np.abs(np.asarray(b, dtype=np.float64))
        n += 1
    u = float(np.finfo(dtype).eps) / 2
    gamma = n * u / (1 - n * u)
    return 2 * gamma * scale


def assert_same_product(
    actual: NDArray[Any], expected: NDArray[Any], v: ArrayLike, W: ArrayLike, b: ArrayLike | None
) -> None:
    """Assert that two evaluations of v W^t + b agree within `product_rounding`."""
    assert actual.shape == expected.shape and actual.dtype == expected.dtype
    bound = product_rounding(v, W, b, actual.dtype)
    difference = np.abs(actual.astype(np.float64) - expected.astype(np.float64))
    worst = np.unravel_index(np.argmax(difference - bound), difference.shape)
    assert np.all(difference <= bound), (
        f"the evaluations differ by {difference[worst]:.3g} at {worst}, beyond the "
        f"{actual.dtype} rounding bound {bound[worst]:.3g} of that result's terms"
    )
