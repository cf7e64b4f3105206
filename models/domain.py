"""The incidence domain of a rig: an angle grid in the plane, or hemisphere directions.

One code path for both kinds of rig (issue 18): the light distributions l_i of a rig's
illuminations are vectors over its domain, H = s [l_1 .. l_m]^t, and an estimator learns
from sample vectors on the same domain. An in-plane rig (docs/method.md, Conventions) has an
`AngleGrid` of signed incidence angles and its l_i carry the cosine of the incidence
angle; a hemisphere rig (docs/method.md, Hemisphere rigs) has a `DirectionSet` and its l_i carry no
cosine: what it estimates is the reflectance field f(w) = rho(w; c, n) max(0, n . w),
so v_i = s sum_k l_ik f(w_k).

On a hemisphere domain each ray of an illumination reaching the surface point x is split
over the domain's directions around it with weights that sum to 1
(`models.directions.direction_weights`): l_i sums to the illumination's irradiance at x,
and a ray outside the domain is a `RayOffGridError`, never dropped. Near LEDs reach each
point from another direction and distance: ``point_cm`` names the point (default the
origin, the point a rig is described for).

Offers
------
- `Domain`: ``AngleGrid | DirectionSet``.
- `domain_of(definition)`: a rig definition's domain (``directions`` or ``angles_deg``).
- `is_hemisphere(domain)`.
- `light_matrix(illuminations, domain, *, point_cm=None)`: L (m, n); in the plane
  `models.lights.light_matrix`, unchanged.
- `ray_matrix(illuminations, domain=None, *, point_cm=None)`: every ray of a hemisphere
  rig's illuminations, w (K, 3) and A (m, K), for the ray-exact forward model.
- `channel_gains(illuminations)`: per-channel factors of RGB intensities, (m, C) or None.
- `training_samples(sample_set, domain, *, view_deg=None, camera=(0, 0, 1))`: a sample
  set's (N, n) vectors on the domain: BRDFs on a grid, reflectance fields on directions.

- `system_matrix(illuminations, domain, sensitivity=1.0, *, point_cm=None)`: H = s L
  (also `models.system.system_matrix`, its name there since the patent's grids).

Reference: docs/method.md (Conventions; Hemisphere rigs); the LED model of Queau et al. (2018), see
`models.lights.hemisphere`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import positive
from models.directions import DirectionSet, distribution
from models.errors import GridError, InvalidInputError, ShapeError
from models.grid import AngleGrid
from models.lights import (
    HEMISPHERE_LIGHT_TYPES,
    HemisphereLight,
    Illumination,
    MeasuredDistribution,
    hemisphere_rays,
)
from models.lights import light_matrix as _grid_light_matrix
from models.sample_sets import BrdfSet

__all__ = [
    "Domain",
    "channel_gains",
    "domain_of",
    "is_hemisphere",
    "light_matrix",
    "ray_matrix",
    "system_matrix",
    "training_samples",
]

Domain: TypeAlias = AngleGrid | DirectionSet
"""The incidence domain of a rig."""

AnyIllumination: TypeAlias = Illumination | HemisphereLight

_DEFAULT_CAMERA = (0.0, 0.0, 1.0)


def domain_of(definition: Mapping[str, Any]) -> Domain:
    """The domain of a rig definition.

    Parameters
    ----------
    definition : mapping
        A rig definition (or any mapping) with ``directions`` (a hemisphere rig,
        `DirectionSet.from_spec`) or ``angles_deg`` (an in-plane rig,
        `AngleGrid.from_spec`), not both.

    Returns
    -------
    Domain

    Raises
    ------
    GridError
        Neither or both members, or an invalid domain.

    Examples
    --------
    >>> domain_of({"angles_deg": {"start": 0, "stop": 80, "step": 10}}).n
    9
    >>> domain_of({"directions": {"hemisphere": {"resolution_deg": 30}}}).n
    29
    """
    if not isinstance(definition, Mapping):
        raise GridError(f"a rig definition must be a mapping, got {type(definition).__name__}")
    has_directions = "directions" in definition
    has_angles = "angles_deg" in definition
    if has_directions and has_angles:
        raise GridError(
            "a rig has either directions (hemisphere) or angles_deg (incidence plane), not both"
        )
    if has_directions:
        return DirectionSet.from_spec(definition["directions"])
    if has_angles:
        return AngleGrid.from_spec(definition["angles_deg"])
    raise GridError("a rig needs directions (hemisphere) or angles_deg (incidence plane)")


def is_hemisphere(domain: Domain) -> bool:
    """Whether a domain is a set of hemisphere directions (not an in-plane grid).

    Parameters
    ----------
    domain : Domain

    Returns
    -------
    bool

    Raises
    ------
    InvalidInputError
        Neither an `AngleGrid` nor a `DirectionSet`.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> is_hemisphere(hemisphere(30)), is_hemisphere(AngleGrid.from_list([0, 45]))
    (True, False)
    """
    if isinstance(domain, DirectionSet):
        return True
    if isinstance(domain, AngleGrid):
        return False
    raise InvalidInputError(
        f"a domain must be an AngleGrid or a DirectionSet, got {type(domain).__name__}"
    )


def _checked(illuminations: Sequence[AnyIllumination]) -> list[AnyIllumination]:
    if isinstance(illuminations, Mapping | str | bytes) or not isinstance(illuminations, Sequence):
        raise InvalidInputError("illuminations must be a sequence of illuminations")
    if len(illuminations) == 0:
        raise InvalidInputError("at least one illumination is needed, got none")
    return list(illuminations)


def _hemisphere_row(
    light: AnyIllumination, domain: DirectionSet, point_cm: ArrayLike | None
) -> NDArray[np.float64]:
    if isinstance(light, MeasuredDistribution):
        if len(light.values) != domain.n:
            raise ShapeError(
                f"measured distribution has {len(light.values)} values but the domain has "
                f"{domain.n} directions; expected one value per direction"
            )
        return np.array(light.values, dtype=np.float64)
    if not isinstance(light, HEMISPHERE_LIGHT_TYPES):
        raise InvalidInputError(
            f"a {type(light).__name__} lies in the incidence plane; a hemisphere rig takes "
            "directional, point, points or measured illuminations"
        )
    if point_cm is not None and np.shape(point_cm) != (3,):
        raise ShapeError(f"point_cm must be one point (3,) in cm, got shape {np.shape(point_cm)}")
    rays = hemisphere_rays(light, point_cm)
    return distribution(domain, rays.w, rays.E)


def light_matrix(
    illuminations: Sequence[AnyIllumination],
    domain: Domain,
    *,
    point_cm: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The light distributions of m illuminations on a domain, L (m, n).

    On an `AngleGrid` this is `models.lights.light_matrix` (the in-plane model, with the
    cosine in l). On a `DirectionSet` row i is l_i = sum_k E_ik a_ik, the irradiances
    (under each source's mean intensity, no cosine) of the rays of illumination i that
    reach ``point_cm``, split over the domain (`models.directions.distribution`); a
    measured distribution is its n values.

    Parameters
    ----------
    illuminations : sequence of Illumination or HemisphereLight
        The m illuminations, m >= 1, of the domain's kind (or measured).
    domain : Domain
        The rig's grid or direction set.
    point_cm : (3,) array_like, optional
        The surface point x in cm (hemisphere rigs only; default the origin).

    Returns
    -------
    L : (m, n) ndarray

    Raises
    ------
    InvalidInputError
        No illumination, one of the other kind of rig, a point on an in-plane rig; the
        illumination's index in front of its errors.
    RayOffGridError
        A ray outside the domain or from below the horizon.
    ShapeError
        A measured distribution of the wrong length, a point that is not (3,).

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import DirectionalLight, PointLight
    >>> domain = hemisphere(30)
    >>> L = light_matrix([DirectionalLight((0, 0, 1), 2.0), PointLight((0, 0, 10), mu=1,
    ...                   intensity=100.0)], domain)
    >>> L.shape, L[:, 0].tolist(), L.sum(axis=1).tolist()
    ((2, 29), [2.0, 1.0], [2.0, 1.0])
    """
    lights = _checked(illuminations)
    if not is_hemisphere(domain):
        if point_cm is not None:
            raise InvalidInputError(
                "point_cm is for hemisphere rigs: an in-plane rig's lights reach one point"
            )
        for index, light in enumerate(lights):
            if isinstance(light, HEMISPHERE_LIGHT_TYPES):
                raise InvalidInputError(
                    f"illumination {index}: a {type(light).__name__} is a hemisphere light; an "
                    "in-plane rig takes point_sources, source_array, distant or measured"
                )
        return _grid_light_matrix(lights, domain)  # type: ignore[arg-type]
    rows = []
    for index, light in enumerate(lights):
        try:
            rows.append(_hemisphere_row(light, domain, point_cm))  # type: ignore[arg-type]
        except InvalidInputError as exc:
            raise type(exc)(f"illumination {index}: {exc}") from None
    return np.stack(rows)


def system_matrix(
    illuminations: Sequence[Illumination | HemisphereLight],
    domain: Domain,
    sensitivity: float = 1.0,
    *,
    point_cm: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Return the system matrix H = s L.

    Parameters
    ----------
    illuminations : sequence of Illumination or HemisphereLight
        The rig's m illuminations.
    domain : Domain
        The n incidence angles of an in-plane rig, or the n directions of a hemisphere
        rig (`models.domain`).
    sensitivity : float
        The camera's total sensitivity s, > 0.
    point_cm : (3,) array_like, optional
        The surface point the lights reach (hemisphere rigs; default the origin).

    Returns
    -------
    H : (m, n) ndarray

    Raises
    ------
    RayOffGridError
        If a ray of an illumination lies outside the domain (see `models.domain`).
    InvalidInputError
        For an invalid sensitivity or illumination.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10) for c in (15, 45, 75)]
    >>> H = system_matrix(rig, AngleGrid.from_range(0, 89, 1), sensitivity=2.0)
    >>> H.shape, bool((H >= 0).all())
    ((3, 90), True)
    >>> from models.directions import hemisphere
    >>> from models.lights import DirectionalLight
    >>> float(system_matrix([DirectionalLight((0, 0, 1))], hemisphere(30), 2.0).sum())
    2.0
    """
    s = positive(sensitivity, "sensitivity s")
    return s * light_matrix(illuminations, domain, point_cm=point_cm)


def ray_matrix(
    illuminations: Sequence[AnyIllumination],
    domain: DirectionSet | None = None,
    *,
    point_cm: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every ray of a hemisphere rig's illuminations, for the ray-exact forward model.

    With the field evaluated on each ray's own direction, the pixel values are
    ``v = s A f(w)``: ``v_i = s sum_k E_k f(w_k)`` over the rays k of illumination i
    (no split over the domain). A measured distribution's rays are the domain's
    directions with its values.

    Parameters
    ----------
    illuminations : sequence of HemisphereLight or MeasuredDistribution
        The m illuminations.
    domain : DirectionSet, optional
        Needed only for measured distributions.
    point_cm : (3,) array_like, optional
        The surface point the rays reach (default the origin).

    Returns
    -------
    w : (K, 3) ndarray
        The unit directions of all K rays, illumination by illumination.
    A : (m, K) ndarray
        ``A[i, k] = E_k`` when ray k belongs to illumination i, else 0.

    Raises
    ------
    InvalidInputError
        An in-plane illumination, a measured one without its domain; the index in front.
    RayOffGridError
        An LED not above the point.

    Examples
    --------
    >>> from models.lights import DirectionalLight, PointLight, PointLights
    >>> rig = [DirectionalLight((0, 0, 1)), PointLights((PointLight((1, 0, 5)),
    ...                                                  PointLight((-1, 0, 5))))]
    >>> w, A = ray_matrix(rig)
    >>> w.shape, (A > 0).sum(axis=1).tolist()
    ((3, 3), [1, 2])
    """
    ray_sets = []
    for index, light in enumerate(_checked(illuminations)):
        try:
            if isinstance(light, MeasuredDistribution):
                if not isinstance(domain, DirectionSet):
                    raise InvalidInputError(
                        "a measured distribution's rays are its domain's directions: give the "
                        "domain"
                    )
                ray_sets.append((domain.vectors, _hemisphere_row(light, domain, None)))
                continue
            if not isinstance(light, HEMISPHERE_LIGHT_TYPES):
                raise InvalidInputError(
                    f"a {type(light).__name__} lies in the incidence plane; the hemisphere's "
                    "exact rays come from directional, point, points or measured illuminations"
                )
            if point_cm is not None and np.shape(point_cm) != (3,):
                raise ShapeError(
                    f"point_cm must be one point (3,) in cm, got shape {np.shape(point_cm)}"
                )
            rays = hemisphere_rays(light, point_cm)
            ray_sets.append((rays.w, rays.E))
        except InvalidInputError as exc:
            raise type(exc)(f"illumination {index}: {exc}") from None
    w = np.concatenate([r[0] for r in ray_sets])
    A = np.zeros((len(ray_sets), w.shape[0]))
    start = 0
    for i, (_, E) in enumerate(ray_sets):
        A[i, start : start + E.size] = E
        start += E.size
    return w, A


def _illumination_colour(light: AnyIllumination) -> NDArray[np.float64] | None:
    """(C,) per-channel factor of one illumination, None for a scalar one."""
    if not isinstance(light, HEMISPHERE_LIGHT_TYPES):
        return None
    rays = hemisphere_rays(light)
    if rays.colour is None:
        return None
    E = rays.E
    # weighted by the rays' irradiance at the origin: exact for one-colour illuminations
    weights = E if E.sum() > 0.0 else np.ones_like(E)
    return (weights @ rays.colour) / weights.sum()


def channel_gains(illuminations: Sequence[AnyIllumination]) -> NDArray[np.float64] | None:
    """Per-channel gains of RGB intensities: gains[i, c] = I_ic / mean_c(I_i).

    H is built with each light's mean intensity (`light_matrix`); the pixel values of
    channel c under illumination i are divided by ``gains[i, c]`` before estimating. For
    an illumination of several LEDs the gain is the irradiance-weighted mean (at the
    origin) of theirs, exact when they share one colour. Scalar illuminations have gain 1
    in every channel.

    Parameters
    ----------
    illuminations : sequence of Illumination or HemisphereLight
        The m illuminations.

    Returns
    -------
    gains : (m, C) ndarray or None
        None when every intensity is one number.

    Raises
    ------
    InvalidInputError
        Illuminations whose channel counts disagree, or none.

    Examples
    --------
    >>> from models.lights import DirectionalLight
    >>> channel_gains([DirectionalLight((0, 0, 1), (2.0, 1.0, 0.0)),
    ...                DirectionalLight((1, 0, 1), 0.5)]).tolist()
    [[2.0, 1.0, 0.0], [1.0, 1.0, 1.0]]
    >>> channel_gains([DirectionalLight((0, 0, 1))]) is None
    True
    """
    colours = [_illumination_colour(light) for light in _checked(illuminations)]
    counts = {c.size for c in colours if c is not None}
    if not counts:
        return None
    if len(counts) > 1:
        first = {c.size: i for i, c in reversed(list(enumerate(colours))) if c is not None}
        raise InvalidInputError(
            "the illuminations' intensities give different channel counts: "
            + ", ".join(
                f"{C} (illumination {i})" for C, i in sorted(first.items(), key=lambda kv: kv[1])
            )
            + "; every light of a rig has the same channels"
        )
    (C,) = counts
    return np.stack([np.ones(C) if c is None else c for c in colours])


def training_samples(
    sample_set: Any,
    domain: Domain,
    *,
    view_deg: float | None = None,
    camera: ArrayLike = _DEFAULT_CAMERA,
) -> NDArray[np.float64]:
    """A sample set's training vectors on a domain.

    On an `AngleGrid` the BRDFs ``sample_set.brdfs(grid, view_deg)``; on a
    `DirectionSet` the reflectance fields ``sample_set.fields(domain.vectors, None,
    camera)`` (materials times the set's normals, +z without), or an explicit
    `models.sample_sets.BrdfSet`'s vectors as they are (fields on the domain).

    Parameters
    ----------
    sample_set : models.sample_sets.SampleSet
        The set.
    domain : Domain
        The rig's domain.
    view_deg : float, optional
        The camera angle of an in-plane rig (required there, refused on the hemisphere).
    camera : (3,) array_like, optional
        The unit direction towards the camera of a hemisphere rig (default +z).

    Returns
    -------
    (N, n) ndarray

    Raises
    ------
    InvalidInputError
        A missing or misplaced view_deg or camera; errors of the set.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.sample_sets import sample_set
    >>> s = sample_set({"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 4})
    >>> training_samples(s, AngleGrid.from_range(0, 80, 10), view_deg=45.0).shape
    (4, 9)
    >>> f = training_samples(s, hemisphere(30))
    >>> f.shape, bool(np.all(f[:, -12:] == 0.0))  # f = rho max(0, n . w): 0 on the horizon
    ((4, 29), True)
    """
    if not is_hemisphere(domain):
        if view_deg is None:
            raise InvalidInputError("an in-plane rig's samples need its view_deg")
        if not np.array_equal(np.asarray(camera, dtype=float), _DEFAULT_CAMERA):
            raise InvalidInputError(
                "camera is for hemisphere rigs; an in-plane rig's camera is its view_deg"
            )
        return sample_set.brdfs(domain, view_deg)
    if view_deg is not None:
        raise InvalidInputError(
            "view_deg is for in-plane rigs; a hemisphere rig's camera is its camera direction"
        )
    if isinstance(sample_set, BrdfSet):  # explicit vectors: fields given on the domain
        if sample_set.values.shape[1] != domain.n:
            raise ShapeError(
                f"the explicit samples have {sample_set.values.shape[1]} values each but the "
                f"domain has n = {domain.n} directions; expected one value per direction"
            )
        return sample_set.values.copy()
    return sample_set.fields(domain.vectors, None, camera)
