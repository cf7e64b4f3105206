"""Domain exceptions of the numerical core.

Every error `models` raises for bad input or an unsolvable system is a `BRDFModelError`
(a `ValueError`), so callers (the service) can render all of them as client errors.

- `BRDFModelError`: base class.
- `InvalidInputError`: a value, shape or specification that is not acceptable.
- `NonFiniteError`: NaN or inf in an input.
- `ShapeError`: an array of the wrong shape.
- `GridError`: an invalid angle grid.
- `RayOffGridError`: a light ray whose incidence angle lies outside the grid.
- `ParameterRangeError`: a reflectance parameter outside its family's valid range.
- `UnknownNameError`: an unknown method, family or noise model name.
- `IllConditionedError`: a system that cannot be solved reliably (carries its
  condition number).
- `OverflowRangeError`: finite pixel values whose estimate leaves the floating-point range.
- `FlatFieldError`: white frames not brighter than the dark level (carries where).
- `NonFiniteSampleError`: NaN or inf in image samples (carries where).
"""

from __future__ import annotations

__all__ = [
    "BRDFModelError",
    "FlatFieldError",
    "GridError",
    "IllConditionedError",
    "InvalidInputError",
    "NonFiniteError",
    "NonFiniteSampleError",
    "OverflowRangeError",
    "ParameterRangeError",
    "RayOffGridError",
    "ShapeError",
    "UnknownNameError",
]


class BRDFModelError(ValueError):
    """Base class of the domain errors of `models`."""


class InvalidInputError(BRDFModelError):
    """An input value, shape or specification is not acceptable."""


class NonFiniteError(InvalidInputError):
    """An input contains NaN or inf."""


class ShapeError(InvalidInputError):
    """An array does not have the expected shape."""


class GridError(InvalidInputError):
    """An angle grid is empty, not increasing, or outside (-90, 90) degrees."""


class RayOffGridError(GridError):
    """A light ray arrives at an incidence angle outside the grid."""


class ParameterRangeError(InvalidInputError):
    """A reflectance-model parameter lies outside its valid range."""


class UnknownNameError(InvalidInputError):
    """An unknown estimator method, reflectance family or noise model name."""


class IllConditionedError(BRDFModelError):
    """A system is singular, ill-conditioned or of the wrong shape for the method.

    Attributes
    ----------
    condition_number : float or None
        The 2-norm condition number of the offending matrix, when it is defined.
    """

    def __init__(self, message: str, condition_number: float | None = None) -> None:
        super().__init__(message)
        self.condition_number = condition_number


class OverflowRangeError(NonFiniteError):
    """Finite pixel values that an estimator takes beyond the floating-point range.

    Attributes
    ----------
    peak : float
        The largest magnitude of the pixel values.
    """

    def __init__(self, message: str, peak: float) -> None:
        super().__init__(message)
        self.peak = peak


class _Located:
    """Where in a stack (m, ...) the first offending sample is, and how many there are."""

    def __init__(self, message: str, frame: int, position: tuple[int, ...], count: int) -> None:
        super().__init__(message)  # type: ignore[call-arg]
        self.frame = frame
        self.position = position
        self.count = count


class FlatFieldError(_Located, InvalidInputError):
    """White frames not brighter than the dark level somewhere: no flat-field possible.

    Attributes
    ----------
    frame : int
        The first offending frame (0-based illumination index).
    position : tuple of int
        Its index within the frame (e.g. row, column, channel).
    count : int
        How many samples are offending.
    """


class NonFiniteSampleError(_Located, NonFiniteError):
    """Image samples that are NaN or inf (attributes as `FlatFieldError`)."""
