"""Input checks shared by the modules of `models` (private: not part of the API).

Each check turns a caller's value into the float, int or float64 array the numerical
code needs, or raises the domain error of `models.errors` that says what was wrong and
what was expected. ``what`` names the value in the message (e.g. ``"sensitivity s"``).

- `number`, `non_negative`, `positive`: one finite real number (bools refused).
- `positive_int`: an integer >= 1.
- `real_array`: a float64 array of real numbers (strings, bools, complex refused).
- `finite_array`: the same, with NaN and inf refused (the first one's index named).
- `matrix`: a non-empty finite two-dimensional array, such as H or L.
- `angle_grid`: an `models.grid.AngleGrid`, as functions that need one require.
- `pixel_vectors`: pixel vectors (..., m) for an estimator: real, m values on the last
  axis, finite; float32 and float64 kept, other real types as float64.
"""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.errors import InvalidInputError, NonFiniteError, ShapeError

if TYPE_CHECKING:
    from models.grid import AngleGrid

__all__ = [
    "angle_grid",
    "finite_array",
    "matrix",
    "non_negative",
    "number",
    "pixel_vectors",
    "positive",
    "positive_int",
    "real_array",
]


def number(value: object, what: str, error: type[InvalidInputError] | None = None) -> float:
    """`value` as a finite float.

    Raises `InvalidInputError` if it is not a real number and `NonFiniteError` if it is
    NaN or inf, or `error` for both when it is given.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise (error or InvalidInputError)(f"{what} must be a number, got {value!r}")
    result = float(value)
    if not math.isfinite(result):
        raise (error or NonFiniteError)(f"{what} must be finite, got {result!r}")
    return result


def non_negative(value: object, what: str) -> float:
    """`value` as a finite float >= 0 (see `number`)."""
    result = number(value, what)
    if result < 0.0:
        raise InvalidInputError(f"{what} must be >= 0, got {result!r}")
    return result


def positive(value: object, what: str) -> float:
    """`value` as a finite float > 0 (see `number`)."""
    result = number(value, what)
    if result <= 0.0:
        raise InvalidInputError(f"{what} must be > 0, got {result!r}")
    return result


def positive_int(value: object, what: str) -> int:
    """`value` as an int >= 1; bools and floats (even whole ones) are refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidInputError(f"{what} must be an integer, got {value!r}")
    if value < 1:
        raise InvalidInputError(f"{what} must be >= 1, got {value!r}")
    return int(value)


def real_array(values: ArrayLike, what: str) -> NDArray[np.float64]:
    """`values` as a float64 array (a copy only when a conversion is needed).

    Raises `InvalidInputError` for anything that is not (an array of) real numbers:
    ragged lists, strings, None, bools or complex values.
    """
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"{what} must be a real number or an array of real numbers: {exc}"
        ) from None
    if array.dtype.kind not in "iuf":
        raise InvalidInputError(
            f"{what} must be a real number or an array of real numbers, got values of "
            f"type {array.dtype}"
        )
    return array.astype(np.float64, copy=False)


_SUM_FIRST = 1 << 16
"""Arrays larger than this are summed before their elements are tested (no boolean
temporary of their size: training sets of 10^8 values)."""


def finite_array(values: ArrayLike, what: str) -> NDArray[np.float64]:
    """`values` as a float64 array of finite real numbers (see `real_array`).

    Raises `NonFiniteError` naming the index of the first NaN or inf.
    """
    array = real_array(values, what)
    if array.size > _SUM_FIRST:
        with np.errstate(over="ignore", invalid="ignore"):
            total = np.add.reduce(array, axis=None)
        if np.isfinite(total):
            return array  # a NaN or inf makes the sum one; an overflow falls through
    bad = ~np.isfinite(array)
    if bad.any():
        where = ""
        if array.ndim:
            index = np.unravel_index(int(np.argmax(bad)), array.shape)
            where = f" (first at index {tuple(int(i) for i in index)})"
        raise NonFiniteError(f"{what} contains NaN or inf{where}; expected finite values")
    return array


def matrix(values: ArrayLike, what: str) -> NDArray[np.float64]:
    """`values` as a non-empty finite (rows, columns) float64 array; else `ShapeError`."""
    array = finite_array(values, what)
    if array.ndim != 2 or 0 in array.shape:
        raise ShapeError(f"{what} must be a non-empty (m, n) matrix, got shape {array.shape}")
    return array


def angle_grid(grid: object, what: str = "grid") -> AngleGrid:
    """`grid` itself if it is an `AngleGrid`; else `InvalidInputError`."""
    from models.grid import AngleGrid  # not at the top: models.grid imports this module

    if not isinstance(grid, AngleGrid):
        raise InvalidInputError(
            f"{what} must be an AngleGrid (models.grid), got {type(grid).__name__}; build one "
            "with AngleGrid.from_spec"
        )
    return grid


def pixel_vectors(v: object, m: int) -> NDArray[np.floating]:
    """Pixel vectors for an estimator of m illuminations, checked once.

    float32 and float64 arrays are kept as they are (float32 in, float32 out); other real
    arrays and sequences become float64.

    Raises
    ------
    InvalidInputError
        If the values are not real numbers.
    ShapeError
        If the last axis does not hold m values.
    NonFiniteError
        If a value is NaN or inf (the first one's index named).
    """
    array = v if isinstance(v, np.ndarray) else real_array(v, "pixel values")
    if array.dtype != np.float32 and array.dtype != np.float64:
        if array.dtype.kind not in "iuf":
            raise InvalidInputError(
                f"pixel values must be real numbers, got an array of dtype {array.dtype}"
            )
        array = array.astype(np.float64)
    if array.ndim == 0 or array.shape[-1] != m:
        raise ShapeError(
            f"pixel values must have m = {m} values (one per illumination) on the last "
            f"axis, got shape {array.shape}"
        )
    # one pass without a temporary; NaN and inf propagate into the sum, and only a sum
    # that overflows needs the element-wise look
    with np.errstate(over="ignore", invalid="ignore"):  # an overflowing sum is expected
        total = array.sum()
    if not np.isfinite(total) and not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise NonFiniteError(
            f"pixel values contain NaN or inf (first at index {tuple(int(i) for i in bad)}); "
            "expected finite values"
        )
    return array
