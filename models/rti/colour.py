"""Colour layouts of RTI coefficient planes beyond ``rgb``: relight's and PTM's ``lrgb``.

In the ``rgb`` layout each colour channel c has its own coefficients c_c (k,) of a light
basis b(l) (`models.rti.bases`): the value is b(l) . c_c. In ``lrgb`` (PTM_1.2's LRGB,
relight's ``lrgb``, OpenLIME's LRGB shader) a pixel has one colour C (3,) and one set of
luminance coefficients c_L (k,): the value of channel c is C_c (b(l) . c_L), planes 0-2
the colour and planes 3 .. 3 + k - 1 the luminance coefficients.

`lrgb_planes(coefficients, basis)` turns rgb-layout coefficients into lrgb planes: the
luminance is the channels' mean, c_L = (c_0 + c_1 + c_2) / 3, and each channel's colour
the least-squares factor of its relighting on the luminance's over N sample lights where
the basis is B (N, k), with G = B^t B / N:
C_c = (c_c^t G c_L) / (c_L^t G c_L), so the colours of a pixel average 1. A grey pixel
(equal channels) is exact; a pixel whose luminance vanishes gets C = (1, 1, 1).

Reference: T. Malzbender, D. Gelb, H. Wolters, "Polynomial texture maps", SIGGRAPH 2001
(LRGB PTMs); OpenLIME (CNR-ISTI) src/ShaderRTI.js (the LRGB decoder).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import ShapeError

__all__ = ["lrgb_planes"]

_DARK = 1e-12
"""Luminance energies (c_L^t G c_L) at most this are black: their colour is (1, 1, 1)."""


def lrgb_planes(coefficients: ArrayLike, basis: ArrayLike) -> NDArray[np.float64]:
    """lrgb planes (..., 3 + k) of rgb-layout coefficients (..., 3 k), plane 3 j + c.

    Parameters
    ----------
    coefficients : (..., 3 k) array_like
        Coefficient j of channel c at index 3 j + c.
    basis : (N, k) array_like
        The basis at the lights the colour is fitted over.

    Returns
    -------
    (..., 3 + k) ndarray
        Colour (3) then luminance coefficients (k).

    Raises
    ------
    ShapeError
        If the coefficients are not 3 k per pixel or the basis not (N, k).

    Examples
    --------
    >>> c = np.array([[2.0, 1.0, 0.0, 0.2, 0.1, 0.0]])  # k = 2, a red-orange pixel
    >>> lrgb_planes(c, np.eye(2)).round(3).tolist()
    [[2.0, 1.0, 0.0, 1.0, 0.1]]
    """
    c = finite_array(coefficients, "coefficients")
    B = finite_array(basis, "basis")
    if c.ndim < 1 or c.shape[-1] % 3 or B.ndim != 2 or B.shape[1] != c.shape[-1] // 3:
        raise ShapeError(
            f"coefficients must be (..., 3 k) and basis (N, k), got {c.shape} and {B.shape}"
        )
    G = B.T @ B / B.shape[0]
    per_channel = c.reshape(*c.shape[:-1], -1, 3)  # (..., k, 3)
    luminance = per_channel.mean(axis=-1)  # (..., k)
    weighted = luminance @ G  # (..., k)
    energy = np.einsum("...j,...j->...", weighted, luminance)
    dark = energy <= _DARK
    colour = (
        np.einsum("...jc,...j->...c", per_channel, weighted)
        / np.where(dark, 1.0, energy)[..., None]
    )
    colour[dark] = 1.0
    return np.concatenate([colour, luminance], axis=-1)
