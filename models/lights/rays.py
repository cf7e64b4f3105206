"""Near-field light distributions: illuminations as rays and as l_i on an angle grid.

An illumination lights the measured point (the origin, normal +z) from a spread of
incidence angles. As docs/method.md, 'Point sources and anisotropy' says, a point source
at (x, z), z > 0, with intensity I along its axis a and anisotropy mu >= 0 emits
I cos(psi)^mu at the angle psi from its axis; its ray arrives at theta = atan2(x, z) with irradiance

    E = I cos(psi)^mu cos(theta) / r^2,    r^2 = x^2 + z^2.

A source whose axis points away from the point (cos psi < 0) gives E = 0 unless it is
isotropic (mu = 0). The distribution l_i of illumination i on a grid theta_1 < ... <
theta_n is obtained by splitting each ray's E between the two grid angles that bracket
its theta with linear weights; a ray exactly on a grid angle goes wholly to it, and a ray
outside the grid's range is an error (`RayOffGridError`), never dropped. Rays within
`ON_GRID_TOLERANCE_DEG` of the grid's ends are taken to be on them (round-off of atan2).

Offers
------
Illuminations (frozen dataclasses, validated on construction):

- `PointSource`: one source at (x_cm, z_cm) with intensity, anisotropy and axis.
- `PointSources`: one illumination made of several point sources.
- `SourceArray`: the patent's array of ``count`` sources, ``spacing_cm`` apart, on the
  light plane perpendicular to the line from the point to the array's centre.
- `DistantSource`: an ideal distant light, one ray with E = irradiance cos(theta).
- `MeasuredDistribution`: l given directly on the grid.

Functions:

- `Rays` and `rays`: the exact per-ray form (angles in radians, irradiances).
- `distribution_on_grid`: l_i on a grid; `light_matrix`: L (m, n) for m illuminations.
- `ray_matrix`: all rays of m illuminations, theta (K,) and A (m, K), for the ray-exact
  forward model v = s A rho(theta).
- `nominal_angle_deg`: the single angle an illumination is usually idealised to.
- `illumination_from_spec` / `illumination_to_spec`: the rig JSON form (docs/http.md, 'Rigs').

Reference: the patent's sections 0026-0042 (5 point sources 0.17 cm apart on a light
plane 10 cm from the point).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias, TypeVar

import numpy as np
from numpy.typing import NDArray

from models._validation import (
    angle_grid,
    finite_array,
    non_negative,
    number,
    positive,
    positive_int,
)
from models.errors import (
    InvalidInputError,
    RayOffGridError,
    ShapeError,
    UnknownNameError,
)
from models.grid import AngleGrid

__all__ = [
    "ON_GRID_TOLERANCE_DEG",
    "DistantSource",
    "Illumination",
    "MeasuredDistribution",
    "PointSource",
    "PointSources",
    "Rays",
    "SourceArray",
    "distribution_on_grid",
    "illumination_from_spec",
    "illumination_to_spec",
    "light_matrix",
    "nominal_angle_deg",
    "ray_matrix",
    "rays",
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


@dataclass(frozen=True, eq=False)
class Rays:
    """The exact per-ray form of an illumination.

    Parameters
    ----------
    theta : (k,) ndarray
        Incidence angle of each ray in radians.
    E : (k,) ndarray
        Irradiance each ray delivers to the point.

    Examples
    --------
    >>> r = rays(DistantSource(20.0, irradiance=2.0))
    >>> np.degrees(r.theta), r.E
    (array([20.]), array([1.87938524]))
    """

    theta: NDArray[np.float64]
    E: NDArray[np.float64]

    def __post_init__(self) -> None:
        theta = np.array(finite_array(self.theta, "rays: theta"))  # own, read-only copies
        E = np.array(finite_array(self.E, "rays: E"))
        if theta.ndim != 1 or theta.shape != E.shape:
            raise ShapeError(
                f"rays: theta and E must be one-dimensional of equal length, got shapes "
                f"{theta.shape} and {E.shape}"
            )
        theta.flags.writeable = False
        E.flags.writeable = False
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "E", E)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Rays):
            return NotImplemented
        return bool(np.array_equal(self.theta, other.theta) and np.array_equal(self.E, other.E))

    __hash__ = None  # type: ignore[assignment]


def _check_illumination(illumination: object) -> None:
    if not isinstance(illumination, _ILLUMINATION_TYPES):
        raise InvalidInputError(
            "an illumination must be a PointSource, PointSources, SourceArray, DistantSource "
            f"or MeasuredDistribution, got {type(illumination).__name__}"
        )


def _point_source_rays(sources: Sequence[PointSource]) -> Rays:
    x = np.array([s.x_cm for s in sources])
    z = np.array([s.z_cm for s in sources])
    intensity = np.array([s.intensity for s in sources])
    mu = np.array([s.anisotropy for s in sources])
    r2 = x * x + z * z
    r = np.sqrt(r2)
    theta = np.arctan2(x, z)
    # psi is the angle between the axis and the direction from the source to the point.
    has_axis = np.array([s.axis is not None for s in sources])
    axis = np.array([s.axis if s.axis is not None else (0.0, 0.0) for s in sources])
    cos_psi = np.where(has_axis, -(axis[:, 0] * x + axis[:, 1] * z) / r, 1.0)
    emission = intensity * np.power(np.clip(cos_psi, 0.0, 1.0), mu)
    return Rays(theta, emission * np.cos(theta) / r2)


def rays(illumination: Illumination, grid: AngleGrid | None = None) -> Rays:
    """Return the exact rays of an illumination.

    Parameters
    ----------
    illumination : Illumination
        The illumination.
    grid : AngleGrid, optional
        Needed for a `MeasuredDistribution` (its rays are the grid angles).

    Returns
    -------
    Rays
        ``theta`` (k,) in radians and ``E`` (k,).

    Raises
    ------
    InvalidInputError
        For an unknown illumination type, or a measured distribution without a grid.
    ShapeError
        If a measured distribution's length differs from the grid's.

    Examples
    --------
    >>> np.degrees(rays(SourceArray(centre_deg=45, distance_cm=10, count=3)).theta).round(2)
    array([44.03, 45.  , 45.97])
    """
    _check_illumination(illumination)
    if isinstance(illumination, PointSource):
        return _point_source_rays((illumination,))
    if isinstance(illumination, PointSources):
        return _point_source_rays(illumination.sources)
    if isinstance(illumination, SourceArray):
        return _point_source_rays(illumination.point_sources().sources)
    if isinstance(illumination, DistantSource):
        theta = np.deg2rad(np.array([illumination.theta_deg]))
        return Rays(theta, illumination.irradiance * np.cos(theta))
    if grid is None:
        raise InvalidInputError("a measured distribution's rays are its grid angles: give the grid")
    grid = angle_grid(grid)
    return Rays(grid.radians, _measured_on_grid(illumination, grid))


def _measured_on_grid(measured: MeasuredDistribution, grid: AngleGrid) -> NDArray[np.float64]:
    if len(measured.values) != grid.n:
        raise ShapeError(
            f"measured distribution has {len(measured.values)} values but the grid has "
            f"{grid.n} angles; expected one value per grid angle"
        )
    return np.array(measured.values, dtype=np.float64)


def _describe(illumination: Illumination) -> str:
    if isinstance(illumination, PointSources):
        if len(illumination.sources) == 1:
            return _describe(illumination.sources[0])
        return f"point sources ({len(illumination.sources)} sources)"
    if isinstance(illumination, MeasuredDistribution):
        return f"measured distribution ({len(illumination.values)} values)"
    fields = ", ".join(
        f"{f.name}={getattr(illumination, f.name)!r}"
        for f in dataclasses.fields(illumination)
        if getattr(illumination, f.name) is not None
    )
    kind = {PointSource: "point source", SourceArray: "source array"}.get(
        type(illumination), "distant source"
    )
    return f"{kind}({fields})"


def distribution_on_grid(illumination: Illumination, grid: AngleGrid) -> NDArray[np.float64]:
    """Resolve an illumination to its distribution l on a grid.

    Each ray's irradiance is split between the two grid angles that bracket its angle,
    with weights linear in the angle; a ray on a grid angle goes wholly to it.

    Parameters
    ----------
    illumination : Illumination
        The illumination.
    grid : AngleGrid
        The incidence-angle grid.

    Returns
    -------
    l : (n,) ndarray
        The distribution on the grid; ``l.sum()`` equals the total irradiance of the rays.

    Raises
    ------
    RayOffGridError
        If a ray arrives outside the grid's range; the message names the ray's angle,
        the illumination and the range.
    ShapeError
        If a measured distribution's length differs from the grid's.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> grid = AngleGrid.from_range(0, 40, 10)
    >>> distribution_on_grid(DistantSource(25.0), grid).round(4)
    array([0.    , 0.    , 0.4532, 0.4532, 0.    ])
    """
    _check_illumination(illumination)
    grid = angle_grid(grid)
    if isinstance(illumination, MeasuredDistribution):
        return _measured_on_grid(illumination, grid)
    ray_set = rays(illumination)
    theta = ray_set.theta.copy()
    g = grid.radians
    tolerance = math.radians(ON_GRID_TOLERANCE_DEG)
    off = (theta < g[0] - tolerance) | (theta > g[-1] + tolerance)
    if np.any(off):
        off_deg = np.degrees(theta[off])
        shown = ", ".join(f"{angle:.6g}" for angle in off_deg[:5])
        more = f" and {off_deg.size - 5} more" if off_deg.size > 5 else ""
        first, last = grid.range_deg
        raise RayOffGridError(
            f"{off_deg.size} of {theta.size} rays of {_describe(illumination)} arrive outside "
            f"the grid's range [{first:g}, {last:g}] degrees, at {shown}{more} degrees; widen "
            "the grid or move the light"
        )
    np.clip(theta, g[0], g[-1], out=theta)
    if grid.n == 1:
        return np.array([ray_set.E.sum()])
    lower = np.clip(np.searchsorted(g, theta, side="right") - 1, 0, grid.n - 2)
    weight = (theta - g[lower]) / (g[lower + 1] - g[lower])
    return np.bincount(lower, (1.0 - weight) * ray_set.E, minlength=grid.n) + np.bincount(
        lower + 1, weight * ray_set.E, minlength=grid.n
    )


def _each(illuminations: Sequence[Illumination], resolve: Callable[[Illumination], _T]) -> list[_T]:
    """`resolve` applied to each of m >= 1 illuminations; errors get the index in front."""
    if isinstance(illuminations, _ILLUMINATION_TYPES) or not isinstance(illuminations, Sequence):
        raise InvalidInputError("illuminations must be a sequence of illuminations")
    if len(illuminations) == 0:
        raise InvalidInputError("at least one illumination is needed, got none")
    results = []
    for index, illumination in enumerate(illuminations):
        try:
            results.append(resolve(illumination))
        except InvalidInputError as exc:
            raise type(exc)(f"illumination {index}: {exc}") from None
    return results


def light_matrix(illuminations: Sequence[Illumination], grid: AngleGrid) -> NDArray[np.float64]:
    """Stack the distributions of m illuminations.

    Parameters
    ----------
    illuminations : sequence of Illumination
        The m illuminations, m >= 1.
    grid : AngleGrid
        The incidence-angle grid.

    Returns
    -------
    L : (m, n) ndarray
        Row i is l_i on the grid.

    Raises
    ------
    InvalidInputError
        If there is no illumination; errors of `distribution_on_grid` are re-raised with
        the illumination's index in front.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> grid = AngleGrid.from_range(0, 40, 10)
    >>> light_matrix([DistantSource(10.0), DistantSource(35.0)], grid).round(4)
    array([[0.    , 0.9848, 0.    , 0.    , 0.    ],
           [0.    , 0.    , 0.    , 0.4096, 0.4096]])
    """
    return np.stack(_each(illuminations, lambda i: distribution_on_grid(i, grid)))


def ray_matrix(
    illuminations: Sequence[Illumination],
    grid: AngleGrid | None = None,
    to_rays: Callable[[Illumination, AngleGrid | None], Rays] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All rays of m illuminations, for the ray-exact forward model.

    With rho evaluated at every ray's angle, the pixel values are
    ``v = s A rho(theta)``: ``v_i = s sum_k rho(theta_k) E_k`` over the rays k of
    illumination i, with no grid discretisation.

    Parameters
    ----------
    illuminations : sequence of Illumination
        The m illuminations, m >= 1.
    grid : AngleGrid, optional
        Needed only for measured distributions (their rays are the grid angles).
    to_rays : callable, optional
        ``to_rays(illumination, grid) -> Rays``; default `rays` (the exact rays).
        `models.fitting` passes its one-ray-per-illumination reduction here.

    Returns
    -------
    theta : (K,) ndarray
        The angles of all K rays in radians, illumination by illumination.
    A : (m, K) ndarray
        ``A[i, k] = E_k`` when ray k belongs to illumination i, else 0.

    Raises
    ------
    InvalidInputError
        If there is no illumination; errors of `to_rays` are re-raised with the
        illumination's index in front.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> rig = [DistantSource(10.0), SourceArray(centre_deg=30, distance_cm=10, count=2)]
    >>> theta, A = ray_matrix(rig, AngleGrid.from_range(0, 40, 10))
    >>> theta.shape, A.shape
    ((3,), (2, 3))
    >>> (A > 0).sum(axis=1)
    array([1, 2])
    """
    resolve = rays if to_rays is None else to_rays
    ray_sets = _each(illuminations, lambda i: resolve(i, grid))
    theta = np.concatenate([r.theta for r in ray_sets])
    A = np.zeros((len(ray_sets), theta.size))
    start = 0
    for i, ray_set in enumerate(ray_sets):
        A[i, start : start + ray_set.E.size] = ray_set.E
        start += ray_set.E.size
    return theta, A


def nominal_angle_deg(illumination: Illumination, grid: AngleGrid | None = None) -> float:
    """Return the single angle an illumination is idealised to when its spread is ignored.

    A source array's centre direction, a distant source's angle, otherwise the
    irradiance-weighted mean angle of the rays (the grid is needed for a measured
    distribution). This is the patent's condition 1 ("light distribution ignored").

    Parameters
    ----------
    illumination : Illumination
        The illumination.
    grid : AngleGrid, optional
        Needed for a measured distribution (its rays are the grid angles).

    Returns
    -------
    float
        The angle in degrees.

    Raises
    ------
    InvalidInputError
        If the illumination delivers no light (its mean angle is undefined).

    Examples
    --------
    >>> nominal_angle_deg(SourceArray(centre_deg=35, distance_cm=10))
    35.0
    >>> round(nominal_angle_deg(PointSource(x_cm=10.0, z_cm=10.0)), 6)
    45.0
    """
    _check_illumination(illumination)
    if isinstance(illumination, SourceArray):
        return illumination.centre_deg
    if isinstance(illumination, DistantSource):
        return illumination.theta_deg
    ray_set = rays(illumination, grid)
    total = ray_set.E.sum()
    if total <= 0.0:
        raise InvalidInputError(
            f"{_describe(illumination)} delivers no light to the point; its angle is undefined"
        )
    return float(np.degrees(np.dot(ray_set.theta, ray_set.E) / total))


# --- the rig JSON form (docs/http.md, 'Rigs') -----------------------------------------

_POINT_SOURCE_KEYS = {"x_cm", "z_cm", "intensity", "anisotropy", "axis"}
_SOURCE_ARRAY_KEYS = {f.name for f in dataclasses.fields(SourceArray)}
_DISTANT_KEYS = {f.name for f in dataclasses.fields(DistantSource)}
_SPEC_KINDS = ("measured", "point_sources", "source_array", "distant")


def _build(cls: type, spec: object, keys: set[str], required: set[str], what: str) -> Any:
    if not isinstance(spec, Mapping):
        raise InvalidInputError(f"{what} must be an object, got {spec!r}")
    extra = sorted(str(k) for k in set(spec) - keys)
    missing = sorted(required - set(spec))
    if extra or missing:
        raise InvalidInputError(
            f"{what}: "
            + "; ".join(
                ([f"missing {missing}"] if missing else [])
                + ([f"unexpected {extra}"] if extra else [])
            )
            + f"; expected keys {sorted(keys)}"
        )
    kwargs = dict(spec)
    if kwargs.get("axis") is not None:
        axis = kwargs["axis"]
        if not isinstance(axis, Sequence) or isinstance(axis, str | bytes):
            raise InvalidInputError(f"{what}: axis must be a pair [ax, az], got {axis!r}")
        kwargs["axis"] = tuple(axis)
    return cls(**kwargs)


def illumination_from_spec(spec: Mapping[str, Any]) -> Illumination:
    """Build an illumination from its rig JSON form.

    Parameters
    ----------
    spec : mapping
        Exactly one of ``{"measured": [l_1, ..., l_n]}``,
        ``{"point_sources": [{"x_cm", "z_cm", "intensity"?, "anisotropy"?, "axis"?}, ...]}``,
        ``{"source_array": {"centre_deg", "distance_cm", "count"?, "spacing_cm"?,
        "intensity"?, "anisotropy"?}}`` or ``{"distant": {"theta_deg", "irradiance"?}}``.

    Returns
    -------
    Illumination

    Raises
    ------
    UnknownNameError
        If the kind is not one of the four.
    InvalidInputError
        If the form or a value is invalid.

    Examples
    --------
    >>> illumination_from_spec({'distant': {'theta_deg': 30}})
    DistantSource(theta_deg=30.0, irradiance=1.0)
    >>> illumination_from_spec({'source_array': {'centre_deg': 15, 'distance_cm': 10}}).count
    5
    """
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise InvalidInputError(
            f"an illumination must be an object with exactly one of the keys {list(_SPEC_KINDS)}"
        )
    ((kind, body),) = spec.items()
    if kind == "measured":
        if not isinstance(body, Sequence) or isinstance(body, str | bytes):
            raise InvalidInputError("measured must be a list of numbers, one per grid angle")
        return MeasuredDistribution(tuple(body))
    if kind == "point_sources":
        if not isinstance(body, Sequence) or isinstance(body, str | bytes):
            raise InvalidInputError("point_sources must be a list of point-source objects")
        return PointSources(
            tuple(
                _build(PointSource, item, _POINT_SOURCE_KEYS, {"x_cm", "z_cm"}, f"point source {i}")
                for i, item in enumerate(body)
            )
        )
    if kind == "source_array":
        return _build(
            SourceArray, body, _SOURCE_ARRAY_KEYS, {"centre_deg", "distance_cm"}, "source_array"
        )
    if kind == "distant":
        return _build(DistantSource, body, _DISTANT_KEYS, {"theta_deg"}, "distant")
    raise UnknownNameError(
        f"unknown illumination kind {kind!r}; expected one of {list(_SPEC_KINDS)}"
    )


def illumination_to_spec(illumination: Illumination) -> dict[str, Any]:
    """Return the rig JSON form of an illumination (inverse of `illumination_from_spec`).

    Parameters
    ----------
    illumination : Illumination
        The illumination.

    Returns
    -------
    dict
        One key (``measured``, ``point_sources``, ``source_array`` or ``distant``) with
        its JSON-able body. A single `PointSource` is written as ``point_sources`` with
        one entry.

    Examples
    --------
    >>> illumination_to_spec(DistantSource(30.0))
    {'distant': {'theta_deg': 30.0, 'irradiance': 1.0}}
    """
    _check_illumination(illumination)
    if isinstance(illumination, MeasuredDistribution):
        return {"measured": list(illumination.values)}
    if isinstance(illumination, PointSource | PointSources):
        sources = (illumination,) if isinstance(illumination, PointSource) else illumination.sources
        entries = []
        for source in sources:
            entry: dict[str, Any] = dataclasses.asdict(source)
            if source.axis is None:
                del entry["axis"]
            else:
                entry["axis"] = list(source.axis)
            entries.append(entry)
        return {"point_sources": entries}
    kind = "source_array" if isinstance(illumination, SourceArray) else "distant"
    return {kind: dataclasses.asdict(illumination)}
