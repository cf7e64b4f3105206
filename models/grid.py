"""Incidence-angle grids.

The BRDF rho and every light distribution l_i are vectors over a grid of n incidence
angles theta_1 < ... < theta_n (docs/method.md, 'Incidence plane and signs': signed angles
from the surface normal +z, positive towards +x, all inside (-90, 90) degrees).

Offers
------
- `AngleGrid`: an immutable, strictly increasing grid of angles, with constructors
  `AngleGrid.from_range`, `AngleGrid.from_list` and `AngleGrid.from_spec` (the rig JSON's
  ``angles_deg``: ``{"start", "stop", "step"}`` or an explicit list) and `AngleGrid.to_spec`.
- `MAX_GRID_SIZE`: the largest number of angles a grid may hold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import number, real_array
from models.errors import GridError, InvalidInputError

__all__ = ["MAX_GRID_SIZE", "AngleGrid", "grid_size"]

MAX_GRID_SIZE = 100_000
"""Largest number of angles in a grid (a step of 0.002 degrees over (-90, 90)); beyond it
a grid is almost certainly a mistake and would only exhaust memory."""

_RANGE_KEYS = frozenset({"start", "stop", "step"})


class AngleGrid:
    """An immutable, strictly increasing grid of incidence angles inside (-90, 90) degrees.

    Build one with `from_range`, `from_list` or `from_spec`; the plain constructor takes
    the angles in degrees and validates them like `from_list`.

    Parameters
    ----------
    degrees : (n,) array_like
        The angles in degrees, strictly increasing, each inside (-90, 90).

    Attributes
    ----------
    degrees : (n,) ndarray
        The angles in degrees (float64, read-only).
    radians : (n,) ndarray
        The same angles in radians (float64, read-only).
    n : int
        The number of angles.

    Raises
    ------
    GridError
        If the grid is empty, too large, not one-dimensional, not finite, not strictly
        increasing or not inside (-90, 90) degrees.

    Examples
    --------
    >>> grid = AngleGrid.from_range(0, 89, 1)
    >>> grid.n, float(grid.degrees[-1])
    (90, 89.0)
    >>> AngleGrid.from_list([-30, 0, 45]).radians.round(4)
    array([-0.5236,  0.    ,  0.7854])
    """

    __slots__ = ("_degrees", "_radians")

    def __init__(self, degrees: ArrayLike) -> None:
        values = _validated_degrees(degrees)
        values.flags.writeable = False
        radians = np.deg2rad(values)
        radians.flags.writeable = False
        self._degrees: NDArray[np.float64] = values
        self._radians: NDArray[np.float64] = radians

    @classmethod
    def from_range(cls, start: float, stop: float, step: float) -> AngleGrid:
        """Build the grid ``start, start + step, ...`` up to ``stop``.

        ``stop`` is included when it falls on the grid (within ``1e-9 * step``, see
        `grid_size`).
        The angles are computed as ``start + k * step`` so they do not accumulate
        rounding error.

        Parameters
        ----------
        start, stop : float
            First angle and upper end, in degrees.
        step : float
            Spacing in degrees, > 0.

        Returns
        -------
        AngleGrid

        Raises
        ------
        GridError
            If a value is not a finite number, ``step <= 0``, ``stop < start``, the grid
            would hold more than `MAX_GRID_SIZE` angles or lies outside (-90, 90).
        """
        start_f = number(start, "angle grid start", GridError)
        stop_f = number(stop, "angle grid stop", GridError)
        step_f = number(step, "angle grid step", GridError)
        if step_f <= 0.0:
            raise GridError(f"angle grid step must be > 0 degrees, got {step_f!r}")
        if stop_f < start_f:
            raise GridError(
                f"angle grid stop ({stop_f!r}) must not be below start ({start_f!r}) degrees"
            )
        span = (stop_f - start_f) / step_f
        if span + 1 > MAX_GRID_SIZE:
            raise GridError(
                f"angle grid from {start_f!r} to {stop_f!r} by {step_f!r} degrees would hold "
                f"about {math.floor(span) + 1} angles; at most {MAX_GRID_SIZE} are allowed"
            )
        count = grid_size(start_f, stop_f, step_f)
        degrees = start_f + step_f * np.arange(count, dtype=np.float64)
        if abs(degrees[-1] - stop_f) <= _STOP_TOLERANCE * step_f:
            degrees[-1] = stop_f  # the stop the user wrote, not start + k * step rounded
        return cls(degrees)

    @classmethod
    def from_list(cls, values: ArrayLike) -> AngleGrid:
        """Build a grid from explicit angles in degrees (strictly increasing).

        Parameters
        ----------
        values : (n,) array_like
            The angles in degrees.

        Returns
        -------
        AngleGrid

        Raises
        ------
        GridError
            As the constructor.
        """
        return cls(values)

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any] | Sequence[float] | AngleGrid) -> AngleGrid:
        """Build a grid from the rig JSON's ``angles_deg``.

        Parameters
        ----------
        spec : mapping or sequence or AngleGrid
            ``{"start": ..., "stop": ..., "step": ...}`` (see `from_range`), or an explicit
            increasing list of angles in degrees (see `from_list`). An `AngleGrid` is
            returned as it is.

        Returns
        -------
        AngleGrid

        Raises
        ------
        GridError
            If the mapping's keys are not exactly start, stop and step, or the grid is
            invalid.
        """
        if isinstance(spec, AngleGrid):
            return spec
        if isinstance(spec, Mapping):
            keys = set(spec)
            if keys != _RANGE_KEYS:
                missing = sorted(_RANGE_KEYS - keys)
                extra = sorted(str(k) for k in keys - _RANGE_KEYS)
                raise GridError(
                    "angle grid mapping must have exactly the keys start, stop, step"
                    + (f"; missing {missing}" if missing else "")
                    + (f"; unexpected {extra}" if extra else "")
                )
            return cls.from_range(spec["start"], spec["stop"], spec["step"])
        if isinstance(spec, str | bytes):
            raise GridError(
                "angle grid must be a mapping {start, stop, step} or a list of angles, "
                f"got the string {spec!r}"
            )
        return cls.from_list(spec)

    @property
    def degrees(self) -> NDArray[np.float64]:
        """(n,) ndarray: the angles in degrees (read-only)."""
        return self._degrees

    @property
    def radians(self) -> NDArray[np.float64]:
        """(n,) ndarray: the angles in radians (read-only)."""
        return self._radians

    @property
    def n(self) -> int:
        """int: the number of angles."""
        return int(self._degrees.shape[0])

    @property
    def range_deg(self) -> tuple[float, float]:
        """tuple of float: the first and last angle in degrees."""
        return float(self._degrees[0]), float(self._degrees[-1])

    def to_spec(self) -> list[float]:
        """Return the angles in degrees as a JSON-able list of floats."""
        return [float(x) for x in self._degrees]

    def __len__(self) -> int:
        return self.n

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, AngleGrid):
            return NotImplemented
        return bool(np.array_equal(self._degrees, other._degrees))

    def __hash__(self) -> int:
        return hash(self._degrees.tobytes())

    def __repr__(self) -> str:
        first, last = self.range_deg
        return f"AngleGrid(n={self.n}, from {first:g} to {last:g} degrees)"

    def __reduce__(self) -> tuple[type[AngleGrid], tuple[list[float]]]:
        return (AngleGrid, (self.to_spec(),))

    def __setattr__(self, name: str, value: object) -> None:
        if hasattr(self, "_radians"):
            raise AttributeError("AngleGrid is immutable")
        object.__setattr__(self, name, value)


_STOP_TOLERANCE = 1e-9
"""A stop within this fraction of a step of a grid angle is on the grid (rounding)."""


def grid_size(start: float, stop: float, step: float) -> int:
    """Number of angles of the grid ``start, start + step, ...`` up to ``stop``.

    The one count of a range grid (`AngleGrid.from_range` builds it; the service checks
    its limits with it before building anything): ``stop`` counts when it lies within
    ``1e-9 * step`` of a grid angle.

    Parameters
    ----------
    start, stop : float
        First angle and upper end, in degrees (``stop >= start``).
    step : float
        Spacing in degrees, > 0.

    Returns
    -------
    int

    Examples
    --------
    >>> grid_size(0, 89, 1), grid_size(0, 0.3, 0.1), grid_size(10, 10, 5)
    (90, 4, 1)
    """
    return math.floor((stop - start) / step + _STOP_TOLERANCE) + 1


def _validated_degrees(degrees: ArrayLike) -> NDArray[np.float64]:
    try:
        values = np.array(real_array(degrees, "angle grid"), dtype=np.float64)  # own copy
    except InvalidInputError as exc:
        raise GridError(f"{exc}; expected a list of numbers (angles in degrees)") from None
    if values.ndim != 1:
        raise GridError(f"angle grid must be one-dimensional, got shape {values.shape}")
    if values.size == 0:
        raise GridError("angle grid must hold at least one angle, got none")
    if values.size > MAX_GRID_SIZE:
        raise GridError(
            f"angle grid holds {values.size} angles; at most {MAX_GRID_SIZE} are allowed"
        )
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise GridError(f"angle grid value at index {bad} is not finite: {values[bad]!r}")
    outside = np.flatnonzero((values <= -90.0) | (values >= 90.0))
    if outside.size:
        bad = int(outside[0])
        raise GridError(
            f"angle grid value {values[bad]!r} degrees (index {bad}) lies outside the open "
            "interval (-90, 90)"
        )
    steps = np.diff(values)
    not_increasing = np.flatnonzero(steps <= 0.0)
    if not_increasing.size:
        bad = int(not_increasing[0])
        raise GridError(
            "angle grid must be strictly increasing, but value "
            f"{values[bad + 1]!r} (index {bad + 1}) follows {values[bad]!r}"
        )
    return values
