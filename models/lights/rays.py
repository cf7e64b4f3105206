"""Illuminations as rays and as l_i on an angle grid: `Rays`, `rays`,
`distribution_on_grid`, the rig's `light_matrix` and exact `ray_matrix`, and
`nominal_angle_deg`.

Each ray's irradiance E is split between the two grid angles that bracket its theta
with linear weights; a ray outside the grid's range is an error (`RayOffGridError`),
never dropped.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models._validation import angle_grid, finite_array
from models.errors import InvalidInputError, RayOffGridError, ShapeError
from models.grid import AngleGrid
from models.lights.sources import (
    _ILLUMINATION_TYPES,
    _T,
    ON_GRID_TOLERANCE_DEG,
    DistantSource,
    Illumination,
    MeasuredDistribution,
    PointSource,
    PointSources,
    SourceArray,
)

__all__ = [
    "Rays",
    "distribution_on_grid",
    "light_matrix",
    "nominal_angle_deg",
    "ray_matrix",
    "rays",
]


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
