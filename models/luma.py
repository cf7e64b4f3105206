"""Luma: the grey value of RGB pixels, a weighted sum of the three channels.

A grey rendering of a colour image (IIIF's ``gray`` and ``bitonal`` qualities) weighs
the channels by the luma coefficients of ITU-R BT.709 (the sRGB primaries):

    Y' = 0.2126 R' + 0.7152 G' + 0.0722 B'.

Offers
------
- `REC709_LUMA`: the three weights, float32.
- `luma(rgb)`: (..., 3) values -> (..., 1) grey values (one product over the last axis).

Reference: Recommendation ITU-R BT.709-6 (2015), item 3.2.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.errors import ShapeError

__all__ = ["REC709_LUMA", "luma"]

REC709_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
"""The BT.709 luma weights of R, G and B (they sum to 1)."""


def luma(rgb: NDArray[np.floating]) -> NDArray[np.floating]:
    """Grey values of RGB values on the last axis.

    Parameters
    ----------
    rgb : (..., 3) ndarray
        Colour values (any scale; float32 stays float32).

    Returns
    -------
    (..., 1) ndarray
        ``rgb @ REC709_LUMA`` with the channel axis kept (length 1).

    Raises
    ------
    ShapeError
        If the last axis does not have 3 channels.

    Examples
    --------
    >>> image = np.ones((2, 2, 3), dtype=np.float32)
    >>> grey = luma(image)
    >>> grey.shape, grey.dtype.name, round(float(grey[0, 0, 0]), 6)
    ((2, 2, 1), 'float32', 1.0)
    >>> luma(np.array([[1.0, 0.0, 0.0]]))[0].round(4).tolist()
    [0.2126]
    """
    if rgb.ndim < 1 or rgb.shape[-1] != 3:
        raise ShapeError(f"luma takes RGB values on the last axis, got shape {rgb.shape}")
    return (rgb @ REC709_LUMA)[..., None]
