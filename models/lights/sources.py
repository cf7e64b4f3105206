"""The illuminations of a rig, as validated frozen values (docs/method.md): a
`PointSource`, `PointSources` lit together, a `SourceArray` on a light plane, a
`DistantSource` and a `MeasuredDistribution` given on the grid (`Illumination`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias, TypeVar

import numpy as np
from numpy.typing import NDArray

from models._validation import finite_array, non_negative, number, positive, positive_int
from models.errors import InvalidInputError, ShapeError

__all__ = [
    "ON_GRID_TOLERANCE_DEG",
    "DistantSource",
    "Illumination",
    "MeasuredDistribution",
    "PointSource",
    "PointSources",
    "SourceArray",
]


ON_GRID_TOLERANCE_DEG = 1e-9
"""A ray this close (in degrees) outside the grid's first or last angle is taken to be on
it: atan2 of a position written to land on a grid end may miss it by a few ulps."""


def _incidence_angle(value: object, what: str) -> float:
    result = number(value, what)
    if not -90.0 < result < 90.0:
        raise InvalidInputError(
            f"{what} must lie in the open interval (-90, 90) degrees, got {result!r}"
        )
    return result


@dataclass(frozen=True)
class PointSource:
    """A point source in the incidence plane.

    Parameters
    ----------
    x_cm, z_cm : float
        Position in cm; ``z_cm > 0`` (above the surface).
    intensity : float
        Radiant intensity I along the axis (arbitrary consistent units), >= 0.
    anisotropy : float
        mu >= 0 of the emission profile I cos(psi)^mu (0 isotropic, 1 Lambertian LED).
    axis : (2,) tuple of float or None
        Direction (ax, az) the source points along; normalised to unit length on
        construction. None (default) points at the measured point (the origin).

    Examples
    --------
    >>> from models.lights import rays
    >>> source = PointSource(x_cm=1.7, z_cm=9.8, anisotropy=1.0)
    >>> r = rays(source)
    >>> round(float(np.degrees(r.theta[0])), 3), r.theta.shape
    (9.841, (1,))
    """

    x_cm: float
    z_cm: float
    intensity: float = 1.0
    anisotropy: float = 0.0
    axis: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        owner = "point source"
        set_ = object.__setattr__
        set_(self, "x_cm", number(self.x_cm, f"{owner}: x_cm"))
        set_(self, "z_cm", positive(self.z_cm, f"{owner}: z_cm"))
        set_(self, "intensity", non_negative(self.intensity, f"{owner}: intensity"))
        set_(self, "anisotropy", non_negative(self.anisotropy, f"{owner}: anisotropy"))
        if self.axis is not None:
            if (
                not isinstance(self.axis, Sequence)
                or isinstance(self.axis, str | bytes)
                or len(self.axis) != 2
            ):
                raise InvalidInputError(
                    f"{owner}: axis must be a pair (ax, az) or null, got {self.axis!r}"
                )
            ax = number(self.axis[0], f"{owner}: axis[0]")
            az = number(self.axis[1], f"{owner}: axis[1]")
            norm = math.hypot(ax, az)
            if norm == 0.0:
                raise InvalidInputError(f"{owner}: axis must not be the zero vector")
            set_(self, "axis", (ax / norm, az / norm))


@dataclass(frozen=True)
class PointSources:
    """One illumination made of several point sources lit together.

    Parameters
    ----------
    sources : tuple of PointSource
        At least one source (a list is converted to a tuple).

    Examples
    --------
    >>> from models.lights import rays
    >>> pair = PointSources((PointSource(1.0, 9.0), PointSource(-1.0, 9.0)))
    >>> rays(pair).theta.shape
    (2,)
    """

    sources: tuple[PointSource, ...]

    def __post_init__(self) -> None:
        if isinstance(self.sources, PointSource) or not isinstance(self.sources, Sequence):
            raise InvalidInputError(
                f"point sources: sources must be a sequence of PointSource, got {self.sources!r}"
            )
        sources = tuple(self.sources)
        if not sources:
            raise InvalidInputError("point sources: at least one source is needed, got none")
        for index, source in enumerate(sources):
            if not isinstance(source, PointSource):
                raise InvalidInputError(
                    f"point sources: source {index} must be a PointSource, got {source!r}"
                )
        object.__setattr__(self, "sources", sources)


@dataclass(frozen=True)
class SourceArray:
    """The patent's source array: evenly spaced point sources on a light plane.

    The array's centre lies at ``distance_cm`` from the measured point in the direction
    ``centre_deg``; its ``count`` sources lie ``spacing_cm`` apart on the line through the
    centre perpendicular to the direction towards the point (the light plane seen in the
    incidence plane), symmetric about the centre. Every source has the intensity and
    anisotropy given, and its axis is the light plane's normal towards the point (the
    array is one board of LEDs), so the centre source points at the point.

    Parameters
    ----------
    centre_deg : float
        Direction of the centre, in (-90, 90) degrees.
    distance_cm : float
        Distance of the centre from the point, > 0.
    count : int
        Number of sources, >= 1.
    spacing_cm : float
        Distance between neighbouring sources, >= 0.
    intensity : float
        Intensity of each source, >= 0.
    anisotropy : float
        mu >= 0 of each source.

    Examples
    --------
    >>> from models.lights import rays
    >>> array = SourceArray(centre_deg=30, distance_cm=10, count=5, spacing_cm=0.17)
    >>> array.positions_cm().shape
    (5, 2)
    >>> np.degrees(rays(array).theta).round(2)
    array([28.05, 29.03, 30.  , 30.97, 31.95])
    """

    centre_deg: float
    distance_cm: float
    count: int = 5
    spacing_cm: float = 0.17
    intensity: float = 1.0
    anisotropy: float = 0.0

    def __post_init__(self) -> None:
        owner = "source array"
        set_ = object.__setattr__
        set_(self, "centre_deg", _incidence_angle(self.centre_deg, f"{owner}: centre_deg"))
        set_(self, "distance_cm", positive(self.distance_cm, f"{owner}: distance_cm"))
        set_(self, "count", positive_int(self.count, f"{owner}: count"))
        set_(self, "spacing_cm", non_negative(self.spacing_cm, f"{owner}: spacing_cm"))
        set_(self, "intensity", non_negative(self.intensity, f"{owner}: intensity"))
        set_(self, "anisotropy", non_negative(self.anisotropy, f"{owner}: anisotropy"))
        lowest = self.positions_cm()[:, 1].min()
        if lowest <= 0.0:
            raise InvalidInputError(
                f"{owner}: with centre_deg={self.centre_deg}, distance_cm={self.distance_cm}, "
                f"count={self.count} and spacing_cm={self.spacing_cm} a source lies at "
                f"z = {lowest:.6g} cm, on or below the surface; every source needs z > 0"
            )

    def positions_cm(self) -> NDArray[np.float64]:
        """Return the source positions.

        Returns
        -------
        (count, 2) ndarray
            (x, z) of each source in cm, ordered along the light plane towards +x.
        """
        t = math.radians(self.centre_deg)
        centre = self.distance_cm * np.array([math.sin(t), math.cos(t)])
        along = np.array([math.cos(t), -math.sin(t)])  # in the light plane, towards +x
        offsets = (np.arange(self.count) - (self.count - 1) / 2.0) * self.spacing_cm
        return centre + offsets[:, None] * along

    def point_sources(self) -> PointSources:
        """Return the array as a `PointSources` illumination."""
        t = math.radians(self.centre_deg)
        normal = (-math.sin(t), -math.cos(t))  # the light plane's normal, towards the point
        return PointSources(
            tuple(
                PointSource(
                    float(x),
                    float(z),
                    intensity=self.intensity,
                    anisotropy=self.anisotropy,
                    axis=normal,
                )
                for x, z in self.positions_cm()
            )
        )


@dataclass(frozen=True)
class DistantSource:
    """An ideal distant light: one ray at theta with E = irradiance cos(theta).

    Parameters
    ----------
    theta_deg : float
        Incidence angle in (-90, 90) degrees.
    irradiance : float
        Irradiance of a surface facing the light, >= 0.

    Examples
    --------
    >>> from models.lights import rays
    >>> np.degrees(rays(DistantSource(30.0)).theta)
    array([30.])
    """

    theta_deg: float
    irradiance: float = 1.0

    def __post_init__(self) -> None:
        owner = "distant source"
        set_ = object.__setattr__
        set_(self, "theta_deg", _incidence_angle(self.theta_deg, f"{owner}: theta_deg"))
        set_(self, "irradiance", non_negative(self.irradiance, f"{owner}: irradiance"))


@dataclass(frozen=True)
class MeasuredDistribution:
    """A light distribution measured directly on the grid.

    Parameters
    ----------
    values : (n,) tuple of float
        l(theta_1) .. l(theta_n), finite and >= 0, in the units of E.

    Examples
    --------
    >>> from models.lights import distribution_on_grid
    >>> from models.grid import AngleGrid
    >>> grid = AngleGrid.from_list([0, 10, 20])
    >>> distribution_on_grid(MeasuredDistribution((0.0, 0.5, 0.25)), grid)
    array([0.  , 0.5 , 0.25])
    """

    values: tuple[float, ...]

    def __post_init__(self) -> None:
        owner = "measured distribution"
        values = finite_array(self.values, f"{owner}: values")
        if values.ndim != 1 or values.size == 0:
            raise ShapeError(
                f"{owner}: values must be a non-empty list of numbers, got shape {values.shape}"
            )
        if np.any(values < 0.0):
            bad = int(np.flatnonzero(values < 0.0)[0])
            raise InvalidInputError(
                f"{owner}: values must be >= 0 (irradiances), index {bad} is {values[bad]}"
            )
        object.__setattr__(self, "values", tuple(float(x) for x in values))


Illumination: TypeAlias = (
    PointSource | PointSources | SourceArray | DistantSource | MeasuredDistribution
)
"""Any one illumination of a rig."""

_T = TypeVar("_T")

_ILLUMINATION_TYPES = (PointSource, PointSources, SourceArray, DistantSource, MeasuredDistribution)
