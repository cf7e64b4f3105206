"""`DirectionGeometry`: the angles of a light, a camera and a surface normal in 3-D.

The families' formulas are written in the angles between the normal ``n``, the direction
towards the light ``w``, the direction towards the camera ``c`` and their half vector
``h = (w + c) / |w + c|`` (the hemisphere frame of issue 18: +z out of the object's mean surface).
`direction_geometry` computes them once per set of rays, in forms without cancellation
(``tan^2`` from a cross product, not from ``1 - cos^2``), so that a family evaluates the
same physics in 3-D as in the incidence plane: there, with ``n = +z``, a light at the
signed angle ``theta`` and the camera at ``-view``, ``cos_h = cos delta`` with
``delta = (theta - view) / 2`` and ``cos_b = cos beta`` with ``beta = (theta + view) / 2``.

A ray is *visible* when the light and the camera both lie above the tangent plane, by
more than `GRAZING` in cosine (``n . w > GRAZING`` and ``n . c > GRAZING``: closer to it,
Ward's ``1 / sqrt(cos theta_i cos theta_o)`` would overflow for no physical meaning).
Every family's luminance factor is 0 on the other rays; their entries of the geometry
hold normal-incidence values (all cosines 1, all tangents 0), so that a formula
evaluated there stays finite and is then masked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import real_array
from models.errors import InvalidInputError, NonFiniteError, ShapeError

__all__ = [
    "GRAZING",
    "UNIT_TOLERANCE",
    "DirectionGeometry",
    "direction_geometry",
    "unit_or_zenith",
    "unit_vectors",
]

Array = NDArray[np.float64]

UNIT_TOLERANCE = 1e-6
"""Largest accepted ``| |v| - 1 |`` of a unit vector (float32 rounding passes, a vector
that was never normalised does not); accepted vectors are normalised exactly."""


GRAZING = 1e-12
"""Rays whose light or camera cosine with the normal is at most this are not visible
(within 1e-12 rad of the tangent plane)."""


def unit_vectors(values: ArrayLike, what: str) -> Array:
    """Validate an array of 3-D unit vectors and normalise it to float64 rounding.

    Parameters
    ----------
    values : (..., 3) array_like
        Unit vectors along the last axis.
    what : str
        What the vectors are, for error messages.

    Returns
    -------
    v : (..., 3) ndarray
        The vectors divided by their norms.

    Raises
    ------
    ShapeError
        The last axis does not have length 3.
    NonFiniteError
        An entry is NaN or infinite.
    InvalidInputError
        A vector's norm differs from 1 by more than `UNIT_TOLERANCE` (a zero vector
        among them).

    Examples
    --------
    >>> unit_vectors([[0.0, 0.6, 0.8], [0.0, 0.0, 1.0]], "normals").shape
    (2, 3)
    >>> unit_vectors([0.0, 0.0, 0.0], "the normal")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    models.errors.InvalidInputError: the normal must be unit vectors (|v| = 1 within 1e-06), ...
    """
    v = real_array(values, what)
    if v.ndim == 0 or v.shape[-1] != 3:
        raise ShapeError(f"{what} must have a last axis of length 3 (x, y, z), got shape {v.shape}")
    if not np.isfinite(v).all():
        raise NonFiniteError(f"{what} must be finite, got NaN or infinite components")
    norm = np.sqrt(np.einsum("...k,...k->...", v, v))
    bad = ~(np.abs(norm - 1.0) <= UNIT_TOLERANCE)
    if bad.any():
        index = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
        raise InvalidInputError(
            f"{what} must be unit vectors (|v| = 1 within {UNIT_TOLERANCE:g}), got norm "
            f"{float(norm[index]):.6g} at index {index}"
        )
    return v / norm[..., None]


def unit_or_zenith(vectors: ArrayLike) -> Array:
    """Vectors (..., 3) divided by their norms; a zero vector (no signal) becomes +z.

    Examples
    --------
    >>> unit_or_zenith([[0.0, 3.0, 4.0], [0.0, 0.0, 0.0]]).tolist()
    [[0.0, 0.6, 0.8], [0.0, 0.0, 1.0]]
    """
    v = np.asarray(vectors, dtype=np.float64)
    norm = np.sqrt(np.einsum("...k,...k->...", v, v))[..., None]
    return np.where(norm > 0, v / np.maximum(norm, 1e-300), [0.0, 0.0, 1.0])


def _dot(a: tuple[Array, ...], b: tuple[Array, ...]) -> Array:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross2(a: tuple[Array, ...], b: tuple[Array, ...]) -> Array:
    """``|a x b|^2`` from the components, accurate when ``a`` and ``b`` are nearly
    parallel (``|a|^2 |b|^2 - (a . b)^2`` would cancel)."""
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    return x * x + y * y + z * z


def _components(v: ArrayLike) -> tuple[Array, ...]:
    arr = np.asarray(v, dtype=np.float64)
    return arr[..., 0], arr[..., 1], arr[..., 2]


@dataclass(frozen=True)
class DirectionGeometry:
    """The angles of rays between light directions, normals and cameras.

    Every attribute is an array of the broadcast shape ``S`` of the rays.

    Attributes
    ----------
    cos_i, cos_o : ndarray
        ``n . w`` and ``n . c``: the cosines of the light's and the camera's angles from
        the normal (``cos theta``, ``cos view`` in the plane).
    cos_h : ndarray
        ``n . h``: the cosine of the half vector's angle from the normal (``cos delta``).
    tan2_h : ndarray
        ``tan^2`` of that angle, ``|n x h|^2 / (n . h)^2``.
    cos_b : ndarray
        ``w . h = c . h = |w + c| / 2``: the cosine of the angle between the light (or the
        camera) and the half vector (``cos beta``).
    tan2_i, tan2_o : ndarray
        ``tan^2`` of the light's and the camera's angles from the normal (``tan2_i`` as
        ``1 / cos_i^2 - 1``: to rounding of 1, not relative to its size).
    tangent_dot : ndarray
        ``w . c - (n . w)(n . c)``: the dot product of the light's and the camera's
        projections on the tangent plane, ``sin theta_i sin theta_o cos(phi_i - phi_o)``.
    visible : ndarray of bool
        Whether the light and the camera both lie above the tangent plane.

    Examples
    --------
    >>> g = direction_geometry([[0.6, 0.0, 0.8]], [0.0, 0.0, 1.0], [-0.6, 0.0, 0.8])
    >>> g.cos_h.round(6), g.tan2_h, g.visible
    (array([1.]), array([0.]), array([ True]))
    """

    cos_i: Array
    cos_o: Array
    cos_h: Array
    tan2_h: Array
    cos_b: Array
    tan2_i: Array
    tan2_o: Array
    tangent_dot: Array
    visible: NDArray[np.bool_]


def direction_geometry(light: ArrayLike, normal: ArrayLike, camera: ArrayLike) -> DirectionGeometry:
    """The geometry of rays from unit light directions, normals and camera directions.

    Parameters
    ----------
    light, normal, camera : (..., 3) array_like
        Unit vectors (towards the light, out of the surface, towards the camera) whose
        leading shapes broadcast together to ``S``; already validated (`unit_vectors`).

    Returns
    -------
    geometry : DirectionGeometry
        Arrays of shape ``S``; normal-incidence values where a ray is not visible.

    Examples
    --------
    >>> g = direction_geometry([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.6, 0.0, 0.8])
    >>> float(g.cos_i), float(g.cos_o), round(float(g.tan2_o), 6)
    (1.0, 0.8, 0.5625)
    """
    # component arrays: the rays' shape S without a trailing axis of 3, so no (S, 3)
    # temporaries (np.cross and sums over a last axis of 3 cost ten times more)
    w, n, c = _components(light), _components(normal), _components(camera)
    cos_i = _dot(n, w)
    cos_o = _dot(n, c)
    s = (w[0] + c[0], w[1] + c[1], w[2] + c[2])  # along the half vector, |s| = 2 cos_b
    visible = (cos_i > GRAZING) & (cos_o > GRAZING)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        n_s = _dot(n, s)
        s_len = np.sqrt(_dot(s, s))
        cos_h = n_s / s_len
        tan2_h = _cross2(n, s) / (n_s * n_s)
        # 1 / cos^2 - 1 cancels as cos_i -> 1, where tan^2 is near 0 and only enters
        # GGX's Smith term as 1 + alpha^2 tan^2 / 4: harmless there, and a third cheaper
        # than the cross product on the (P, n) rays
        tan2_i = 1.0 / (cos_i * cos_i) - 1.0
        tan2_o = _cross2(n, c) / (cos_o * cos_o)
    cos_b = 0.5 * s_len
    tangent_dot = _dot(w, c) - cos_i * cos_o

    everywhere = bool(visible.all())

    def _seen(values: Array, hidden: float) -> Array:
        return values if everywhere else np.where(visible, values, hidden)

    return DirectionGeometry(
        cos_i=_seen(cos_i, 1.0),
        cos_o=_seen(cos_o, 1.0),
        cos_h=_seen(cos_h, 1.0),
        tan2_h=_seen(tan2_h, 0.0),
        cos_b=_seen(cos_b, 1.0),
        tan2_i=_seen(tan2_i, 0.0),
        tan2_o=_seen(tan2_o, 0.0),
        tangent_dot=_seen(tangent_dot, 0.0),
        visible=np.asarray(visible),
    )


def _check_shapes(what: str, *shapes: tuple[int, ...]) -> tuple[int, ...]:
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError as exc:
        raise ShapeError(f"{what}: shapes {', '.join(map(str, shapes))} do not broadcast") from exc
