"""Lights anywhere above the object: directional lights and point LEDs.

In the hemisphere frame (x to the right of the image, y towards its top row, +z out of
the object's mean surface z = 0) a light reaches a surface point x along rays. On
hemisphere rigs a ray's irradiance E carries no cosine: the reflectance field
f(w) = rho(w; c, n) max(0, n . w) has it, so v_i = s sum_k l_ik f(w_k).

- A directional light from the unit direction w with intensity I gives one ray (w, I).
- A point LED at S with unit axis a, anisotropy mu >= 0 and intensity I gives the ray
  from w = (S - x) / |S - x| with the irradiance of the near-field photometric-stereo
  model, E = I max(0, a . (x - S) / |x - S|)^mu / |x - S|^2 (mu = 0 isotropic, 1 a
  Lambertian LED; no axis: pointing at the origin, a = -S / |S|).
- Several LEDs lit together are one illumination (the patent's arrays).

An intensity is one number or one per colour channel ([r, g, b]); rays carry the
sources' mean intensity (the one light distribution of H) and their colour, the
per-channel factor I_c / mean(I) (`models.domain.channel_gains`).

Offers
------
- `DirectionalLight`, `PointLight`, `PointLights`: frozen, validated illuminations.
- `HemisphereLight`: any of the three.
- `directional_from_angles(azimuth_deg, elevation_deg)`: the relight shorthand's light.
- `HemisphereRays` and `hemisphere_rays(light, point_cm)`: the rays reaching a point,
  vectorised over many points.

Reference: Y. Queau, B. Durix, T. Wu, D. Cremers, F. Lauze and J.-D. Durou, "LED-based
photometric stereo: modeling, calibration and numerical solution", J. Math. Imaging
Vis. 60, 313-340, 2018 (the LED model, eq. 2.5 there).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, non_negative, number
from models.errors import InvalidInputError, RayOffGridError, ShapeError

__all__ = [
    "HEMISPHERE_LIGHT_TYPES",
    "DirectionalLight",
    "HemisphereLight",
    "HemisphereRays",
    "PointLight",
    "PointLights",
    "directional_from_angles",
    "hemisphere_rays",
]

Array = NDArray[np.float64]

_HORIZON_Z = 1e-12
"""A unit direction with |z| below this lies on the horizon (rounding); below -it, under."""

Intensity: TypeAlias = float | tuple[float, ...]


def _vector3(value: object, what: str) -> tuple[float, float, float]:
    if not isinstance(value, Sequence | np.ndarray) or isinstance(value, str | bytes):
        raise InvalidInputError(f"{what} must be [x, y, z], got {value!r}")
    if len(value) != 3:
        raise ShapeError(f"{what} must be [x, y, z] (3 numbers), got {len(value)} values")
    x, y, z = (number(c, f"{what}[{i}]") for i, c in enumerate(value))
    return x, y, z


def _unit3(value: object, what: str) -> tuple[float, float, float]:
    v = np.array(_vector3(value, what))
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise InvalidInputError(f"{what} must not be the zero vector")
    # a unit vector (to rounding) is kept bit for bit, so a spec written back reads the same
    if abs(norm - 1.0) > 4.0 * np.finfo(np.float64).eps:
        v = v / norm
    return float(v[0]), float(v[1]), float(v[2])


def _intensity(value: object, what: str) -> Intensity:
    if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str | bytes):
        channels = tuple(non_negative(c, f"{what}[{i}]") for i, c in enumerate(value))
        if not channels:
            raise InvalidInputError(f"{what} must be a number or one per channel, got []")
        if not any(channels):
            raise InvalidInputError(
                f"{what} per channel must not be all zero (its colour is undefined); give 0"
            )
        return channels
    return non_negative(value, what)


def _mean(intensity: Intensity) -> float:
    return float(np.mean(intensity)) if isinstance(intensity, tuple) else intensity


def _channels(intensity: Intensity) -> int | None:
    return len(intensity) if isinstance(intensity, tuple) else None


@dataclass(frozen=True)
class DirectionalLight:
    """A distant light: one ray from a fixed direction, the same at every point.

    Parameters
    ----------
    direction : (3,) tuple of float
        Towards the light, z >= 0 (normalised on construction).
    intensity : float or tuple of float
        The irradiance I of a surface facing it, >= 0, or one per channel (not all 0).

    Raises
    ------
    InvalidInputError
        A zero or below-the-horizon direction, a negative intensity.

    Examples
    --------
    >>> DirectionalLight((0.0, 0.0, 2.0), (1.0, 0.5, 0.5)).direction
    (0.0, 0.0, 1.0)
    """

    direction: tuple[float, float, float]
    intensity: Intensity = 1.0

    def __post_init__(self) -> None:
        owner = "directional light"
        w = _unit3(self.direction, f"{owner}: direction")
        if w[2] < -_HORIZON_Z:
            raise InvalidInputError(
                f"{owner}: direction {list(w)} points below the horizon (z < 0); lights "
                "lie above the object (z >= 0)"
            )
        if abs(w[2]) <= _HORIZON_Z:
            w = (w[0], w[1], 0.0)
        object.__setattr__(self, "direction", w)
        object.__setattr__(self, "intensity", _intensity(self.intensity, f"{owner}: intensity"))


def directional_from_angles(
    azimuth_deg: float, elevation_deg: float, intensity: Intensity = 1.0
) -> DirectionalLight:
    """A directional light from its azimuth and elevation (the relight query's shorthand).

    The direction is (cos e cos a, cos e sin a, sin e): the azimuth a from +x towards +y,
    the elevation e above the z = 0 plane.

    Parameters
    ----------
    azimuth_deg : float
        Any finite angle in degrees.
    elevation_deg : float
        In [0, 90] degrees.
    intensity : float or tuple of float
        As `DirectionalLight`'s (default 1).

    Returns
    -------
    DirectionalLight

    Raises
    ------
    InvalidInputError
        A non-finite azimuth or an elevation outside [0, 90].

    Examples
    --------
    >>> light = directional_from_angles(90.0, 30.0)
    >>> np.round(light.direction, 6).tolist()
    [0.0, 0.866025, 0.5]
    >>> directional_from_angles(0.0, 90.0).direction
    (0.0, 0.0, 1.0)
    """
    a = np.radians(number(azimuth_deg, "azimuth_deg"))
    elevation = number(elevation_deg, "elevation_deg")
    if not 0.0 <= elevation <= 90.0:
        raise InvalidInputError(
            f"elevation_deg must lie in [0, 90] degrees (above the object), got {elevation!r}"
        )
    if elevation == 90.0:  # exactly the zenith, not cos(pi/2) = 6e-17 beside it
        return DirectionalLight((0.0, 0.0, 1.0), intensity)
    e = np.radians(elevation)
    direction = (np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e))
    return DirectionalLight(tuple(float(c) for c in direction), intensity)  # type: ignore[arg-type]


@dataclass(frozen=True)
class PointLight:
    """A point LED near the object (the model of near-field photometric stereo).

    Parameters
    ----------
    position_cm : (3,) tuple of float
        S in cm, above the surface (z > 0).
    axis : (3,) tuple of float or None
        The direction the LED points along (normalised); None points at the origin.
    mu : float
        Anisotropy >= 0: emission I cos(psi)^mu at the angle psi from the axis.
    intensity : float or tuple of float
        I along the axis, >= 0, or one per channel (not all 0).

    Raises
    ------
    InvalidInputError
        An LED on or below the surface, a zero axis, a negative mu or intensity.

    Examples
    --------
    >>> led = PointLight((0.0, 0.0, 10.0), mu=1.0)
    >>> led.resolved_axis()
    (0.0, 0.0, -1.0)
    """

    position_cm: tuple[float, float, float]
    axis: tuple[float, float, float] | None = None
    mu: float = 0.0
    intensity: Intensity = 1.0

    def __post_init__(self) -> None:
        owner = "point light"
        position = _vector3(self.position_cm, f"{owner}: position_cm")
        if not position[2] > 0.0:
            raise InvalidInputError(
                f"{owner}: position_cm {list(position)} lies on or below the surface "
                "(z <= 0); an LED needs z > 0"
            )
        object.__setattr__(self, "position_cm", position)
        if self.axis is not None:
            object.__setattr__(self, "axis", _unit3(self.axis, f"{owner}: axis"))
        object.__setattr__(self, "mu", non_negative(self.mu, f"{owner}: mu"))
        object.__setattr__(self, "intensity", _intensity(self.intensity, f"{owner}: intensity"))

    def resolved_axis(self) -> tuple[float, float, float]:
        """The unit axis: the given one, or from S towards the origin.

        Returns
        -------
        (3,) tuple of float

        Examples
        --------
        >>> PointLight((3.0, 0.0, 4.0)).resolved_axis()
        (-0.6, -0.0, -0.8)
        """
        if self.axis is not None:
            return self.axis
        s = np.array(self.position_cm)
        a = -s / np.linalg.norm(s)
        return float(a[0]), float(a[1]), float(a[2])


@dataclass(frozen=True)
class PointLights:
    """One illumination of several point LEDs lit together.

    Parameters
    ----------
    points : tuple of PointLight
        At least one; their per-channel intensities hold the same number of channels.

    Raises
    ------
    InvalidInputError
        No LED, something else than a `PointLight`, channel counts that disagree.

    Examples
    --------
    >>> pair = PointLights((PointLight((1.0, 0.0, 9.0)), PointLight((-1.0, 0.0, 9.0))))
    >>> len(pair.points)
    2
    """

    points: tuple[PointLight, ...]

    def __post_init__(self) -> None:
        owner = "points"
        if isinstance(self.points, PointLight) or not isinstance(self.points, Sequence):
            raise InvalidInputError(f"{owner} must be a sequence of point lights")
        points = tuple(self.points)
        if not points:
            raise InvalidInputError(f"{owner}: at least one point light is needed, got none")
        for index, point in enumerate(points):
            if not isinstance(point, PointLight):
                raise InvalidInputError(
                    f"{owner}: item {index} must be a PointLight, got {type(point).__name__}"
                )
        counts = {_channels(p.intensity) for p in points} - {None}
        if len(counts) > 1:
            raise InvalidInputError(
                f"{owner}: the LEDs' intensities give different channel counts "
                f"{sorted(counts)}; one illumination has one number of channels"
            )
        object.__setattr__(self, "points", points)


HemisphereLight: TypeAlias = DirectionalLight | PointLight | PointLights
"""Any illumination of the hemisphere (besides a measured distribution)."""

HEMISPHERE_LIGHT_TYPES = (DirectionalLight, PointLight, PointLights)
"""The classes of `HemisphereLight`, for isinstance checks."""


@dataclass(frozen=True, eq=False)
class HemisphereRays:
    """The rays of one illumination reaching one point (or P points).

    Parameters
    ----------
    w : (..., K, 3) ndarray
        Unit directions towards the sources, z >= 0.
    E : (..., K) ndarray
        Irradiances under the sources' mean intensities (no cosine).
    colour : (K, C) ndarray or None
        Each source's I_c / mean(I) (a scalar source: 1 in every channel); None when every
        source is scalar.

    Examples
    --------
    >>> r = hemisphere_rays(DirectionalLight((0, 0, 1), 2.0))
    >>> r.w.tolist(), r.E.tolist(), r.colour
    ([[0.0, 0.0, 1.0]], [2.0], None)
    """

    w: Array
    E: Array
    colour: Array | None


def _sources(light: HemisphereLight) -> tuple[PointLight, ...] | None:
    if isinstance(light, PointLights):
        return light.points
    if isinstance(light, PointLight):
        return (light,)
    return None


def _colour(intensities: Sequence[Intensity]) -> Array | None:
    counts = {_channels(i) for i in intensities} - {None}
    if not counts:
        return None
    (C,) = counts
    return np.array(
        [np.asarray(i) / _mean(i) if isinstance(i, tuple) else np.ones(C) for i in intensities]
    )


def _point_cm(point_cm: ArrayLike | None) -> Array:
    if point_cm is None:
        return np.zeros(3)
    x = finite_array(point_cm, "point_cm")
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ShapeError(f"point_cm must be (3,) or (P, 3) in cm, got shape {x.shape}")
    return x


def hemisphere_rays(light: HemisphereLight, point_cm: ArrayLike | None = None) -> HemisphereRays:
    """The rays of an illumination reaching a surface point (or many).

    Parameters
    ----------
    light : HemisphereLight
        The illumination.
    point_cm : (3,) or (..., 3) array_like, optional
        The point(s) x in cm (default the origin); leading axes broadcast.

    Returns
    -------
    HemisphereRays
        ``w`` (..., K, 3), ``E`` (..., K) and ``colour`` (module docstring).

    Raises
    ------
    ShapeError
        A point that is not (..., 3).
    RayOffGridError
        An LED not above a point (its ray would arrive from below the horizon).
    InvalidInputError
        Something that is not a hemisphere light.

    Examples
    --------
    >>> led = PointLight((0.0, 0.0, 10.0), intensity=100.0)
    >>> hemisphere_rays(led).E.tolist()
    [1.0]
    >>> hemisphere_rays(led, [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]).E.round(4).tolist()
    [[1.0], [0.5]]
    """
    x = _point_cm(point_cm)
    if isinstance(light, DirectionalLight):
        lead = x.shape[:-1]
        w = np.broadcast_to(np.array(light.direction), (*lead, 1, 3)).copy()
        E = np.full((*lead, 1), _mean(light.intensity))
        return HemisphereRays(w, E, _colour([light.intensity]))
    sources = _sources(light)
    if sources is None:
        raise InvalidInputError(
            "a hemisphere light must be a DirectionalLight, PointLight or PointLights, got "
            f"{type(light).__name__}"
        )
    S = np.array([p.position_cm for p in sources])  # (K, 3)
    a = np.array([p.resolved_axis() for p in sources])
    mu = np.array([p.mu for p in sources])
    intensity = np.array([_mean(p.intensity) for p in sources])
    w, E = led_rays(S, a, mu, intensity, x)
    return HemisphereRays(w, E, _colour([p.intensity for p in sources]))


def led_rays(S: Array, a: Array, mu: Array, intensity: Array, x: Array) -> tuple[Array, Array]:
    """The LED model's rays from K sources (S, a, mu, I: (K, 3), (K, 3), (K,), (K,)) to
    points x (..., 3): w (..., K, 3) and E = I max(0, a . (x - S)/|x - S|)^mu / |x - S|^2."""
    d = S - x[..., None, :]  # (..., K, 3), from the point towards the sources
    r = np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = d / r[..., None]
    below = ~(w[..., 2] > _HORIZON_Z)  # also an LED at the point itself (r = 0: NaN)
    if below.any():
        where = np.argwhere(below)[0]
        raise RayOffGridError(
            f"point light {int(where[-1])} at {S[where[-1]].tolist()} cm is not above the "
            f"point {x[tuple(where[:-1])].tolist() if x.ndim > 1 else x.tolist()} cm: its "
            "ray would arrive from on or below the horizon"
        )
    cos_psi = -np.einsum("...kj,kj->...k", w, a)
    E = intensity * np.power(np.maximum(cos_psi, 0.0), mu) / (r * r)
    return w, E
