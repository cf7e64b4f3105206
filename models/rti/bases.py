"""Light bases of RTI formats: the functions of a light direction that weigh coefficient planes.

An RTI image stores, per pixel, k coefficients c_j (per colour channel); under a light of
unit direction l = (lx, ly, lz) (the hemisphere frame of docs/method.md: x right, y
towards the image's top row, z out of the surface) the pixel's value is sum_j b_j(l) c_j.
The bases here are those of the public decoders, term for term (order, normalisation
and constants), so that coefficients fitted in them decode in those viewers to what was fitted:

- `ptm_basis`: the biquadratic polynomial of Malzbender et al. 2001 in relight's and
  OpenLIME's order, b = (1, lx, ly, lx^2, lx ly, ly^2).
- `hsh_basis`: hemispherical harmonics (Gautron et al. 2004) of order 2 (4 terms) or 3
  (9 terms) as OpenLIME's ShaderRTI evaluates them: its constant pi = 3.1415, its
  elevation floor (theta at most pi/2 - 0.15).
- `legacy_hsh_basis`: the same functions as relight (and RTIViewer's ``.rti`` files)
  evaluate them: pi to float precision, theta at most pi/2 - 0.01.
- `light_basis(kind, directions)`: the dispatcher over `LIGHT_BASES`.
- `unit_directions(directions)`: validated unit light directions; `lights_above(lights,
  min_z)`: a capture's lights normalised, those at or below ``z = min_z`` left out.
- `bilinear_nodes(resolution)`, `bilinear_weights(directions, resolution)`: OpenLIME's
  ``bilinear`` (``bln``) light basis, a resolution x resolution grid of light directions
  on the octahedral map of the hemisphere, rotated 45 degrees, and the bilinear weights of
  a light over its nodes.

References: T. Malzbender, D. Gelb, H. Wolters, "Polynomial texture maps", SIGGRAPH 2001;
P. Gautron, J. Krivanek, S. Pattanaik, K. Bouatouch, "A novel hemispherical basis for
accurate and efficient rendering", EGSR 2004; OpenLIME (CNR-ISTI) src/ShaderRTI.js;
relight (CNR-ISTI) src/rti.cpp.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError, UnknownNameError

__all__ = [
    "LIGHT_BASES",
    "bilinear_nodes",
    "bilinear_weights",
    "hsh_basis",
    "legacy_hsh_basis",
    "light_basis",
    "lights_above",
    "ptm_basis",
    "unit_directions",
]

_OPENLIME_PI = 3.1415
"""OpenLIME's HSH uses this rounded pi in every term (its decoder is what shows a fit)."""
_OPENLIME_MIN_ELEVATION = 0.15
"""OpenLIME clamps theta to at most pi/2 - 0.15 rad before evaluating HSH."""
_LEGACY_MIN_ELEVATION = 0.01
"""relight (and RTIViewer files) clamp theta to at most pi/2 - 0.01 rad."""
MAX_BILINEAR_RESOLUTION = 64


def unit_directions(directions: ArrayLike) -> NDArray[np.float64]:
    """Validate light directions (..., 3) with z >= 0 and return them normalised.

    Raises
    ------
    ShapeError
        If the last axis is not 3.
    InvalidInputError
        If a direction is zero, not finite, or below the horizon (z < 0).

    Examples
    --------
    >>> unit_directions([[0, 0, 2], [1, 0, 1]]).round(4).tolist()
    [[0.0, 0.0, 1.0], [0.7071, 0.0, 0.7071]]
    """
    d = finite_array(directions, "directions")
    if d.ndim < 1 or d.shape[-1] != 3:
        raise ShapeError(f"directions must have 3 components on the last axis, got {d.shape}")
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(norm <= 0):
        raise InvalidInputError("a light direction is the zero vector")
    d = d / norm
    if np.any(d[..., 2] < -1e-12):
        raise InvalidInputError("a light direction points below the horizon (z < 0)")
    return d


def lights_above(lights: ArrayLike, min_z: float) -> NDArray[np.float64]:
    """A capture's light directions (T, 3), normalised, without those at or below z = min_z.

    Unlike `unit_directions` nothing is refused: a zero vector (which stays zero) and a
    light below the horizon are left out like one at grazing incidence.

    Parameters
    ----------
    lights : (T, 3) array_like
        Light directions, any length (finite).
    min_z : float
        The lowest z kept (exclusive).

    Returns
    -------
    (T', 3) ndarray
        The unit directions kept, in their order.

    Raises
    ------
    ShapeError
        If the lights are not (T, 3).

    Examples
    --------
    >>> lights_above([[0, 0, 2], [1, 0, 0], [0, 0, 0], [3, 0, 4]], 0.02).tolist()
    [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
    """
    d = finite_array(lights, "light directions")
    if d.ndim != 2 or d.shape[1] != 3:
        raise ShapeError(f"lights must be (T, 3), got {d.shape}")
    norms = np.linalg.norm(d, axis=1, keepdims=True)
    unit = d / np.where(norms > 0, norms, 1.0)
    return unit[unit[:, 2] > min_z]


def ptm_basis(directions: ArrayLike) -> NDArray[np.float64]:
    """The PTM basis (1, lx, ly, lx^2, lx ly, ly^2) at light directions.

    Parameters
    ----------
    directions : (..., 3) array_like
        Light directions (normalised here).

    Returns
    -------
    (..., 6) ndarray

    Examples
    --------
    >>> ptm_basis([0.6, 0.0, 0.8]).round(4).tolist()
    [1.0, 0.6, 0.0, 0.36, 0.0, 0.0]
    """
    d = unit_directions(directions)
    lx, ly = d[..., 0], d[..., 1]
    return np.stack([np.ones_like(lx), lx, ly, lx * lx, lx * ly, ly * ly], axis=-1)


def _hsh(directions: ArrayLike, order: int, pi: float, min_elevation: float) -> NDArray[np.float64]:
    if order not in (2, 3):
        raise InvalidInputError(f"HSH order must be 2 (4 terms) or 3 (9 terms), got {order}")
    d = unit_directions(directions)
    phi = np.arctan2(d[..., 1], d[..., 0])
    phi = np.where(phi < 0, 2 * pi + phi, phi)
    theta = np.minimum(np.arccos(np.clip(d[..., 2], -1.0, 1.0)), math.pi / 2 - min_elevation)
    cos_p, sin_p = np.cos(phi), np.sin(phi)
    t = np.cos(theta)
    t2 = t * t
    root = np.sqrt(np.maximum(t - t2, 0.0))
    terms = [
        np.full_like(t, 1.0 / math.sqrt(2 * pi)),
        math.sqrt(6 / pi) * cos_p * root,
        math.sqrt(3 / (2 * pi)) * (2 * t - 1),
        math.sqrt(6 / pi) * root * sin_p,
    ]
    if order == 3:
        terms += [
            math.sqrt(30 / pi) * np.cos(2 * phi) * (t2 - t),
            math.sqrt(30 / pi) * cos_p * (2 * t - 1) * root,
            math.sqrt(5 / (2 * pi)) * (1 - 6 * t + 6 * t2),
            math.sqrt(30 / pi) * (2 * t - 1) * root * sin_p,
            math.sqrt(30 / pi) * (t2 - t) * np.sin(2 * phi),
        ]
    return np.stack(terms, axis=-1)


def hsh_basis(directions: ArrayLike, order: int = 3) -> NDArray[np.float64]:
    """Hemispherical harmonics at light directions, as OpenLIME evaluates them.

    Parameters
    ----------
    directions : (..., 3) array_like
        Light directions (normalised here).
    order : {2, 3}
        4 or 9 terms.

    Returns
    -------
    (..., 4) or (..., 9) ndarray

    Examples
    --------
    >>> hsh_basis([0, 0, 1], order=2).round(4).tolist()
    [0.3989, 0.0, 0.691, 0.0]
    >>> hsh_basis([[0, 0, 1], [1, 0, 1]]).shape
    (2, 9)
    """
    return _hsh(directions, order, _OPENLIME_PI, _OPENLIME_MIN_ELEVATION)


def legacy_hsh_basis(directions: ArrayLike, order: int = 3) -> NDArray[np.float64]:
    """Hemispherical harmonics as relight and RTIViewer's ``.rti`` files evaluate them.

    The same terms as `hsh_basis` with pi to double precision and theta at most
    pi/2 - 0.01: the basis in which a ``.rti`` file's coefficients were fitted.

    Examples
    --------
    >>> legacy_hsh_basis([0, 0, 1], order=2).round(4).tolist()
    [0.3989, 0.0, 0.691, 0.0]
    """
    return _hsh(directions, order, math.pi, _LEGACY_MIN_ELEVATION)


def _hsh2(directions: ArrayLike) -> NDArray[np.float64]:
    return hsh_basis(directions, order=2)


LIGHT_BASES: dict[str, Callable[[ArrayLike], NDArray[np.float64]]] = {
    "ptm": ptm_basis,
    "hsh": hsh_basis,
    "hsh2": _hsh2,
}
"""Bases by name: ``ptm`` (6 terms), ``hsh`` (order 3, 9 terms), ``hsh2`` (order 2, 4)."""


def light_basis(kind: str, directions: ArrayLike) -> NDArray[np.float64]:
    """The basis ``kind`` (a key of `LIGHT_BASES`) at light directions, (..., k).

    Raises
    ------
    UnknownNameError
        If ``kind`` is not a basis.

    Examples
    --------
    >>> light_basis("ptm", [[0, 0, 1]]).shape, light_basis("hsh2", [[0, 0, 1]]).shape
    ((1, 6), (1, 4))
    """
    try:
        basis = LIGHT_BASES[kind]
    except KeyError:
        raise UnknownNameError(
            f"unknown RTI basis {kind!r}; expected one of {sorted(LIGHT_BASES)}"
        ) from None
    return basis(directions)


def _check_resolution(resolution: int) -> int:
    if isinstance(resolution, bool) or int(resolution) != resolution:
        raise InvalidInputError(f"the bilinear resolution must be an integer, got {resolution!r}")
    resolution = int(resolution)
    if not 2 <= resolution <= MAX_BILINEAR_RESOLUTION:
        raise InvalidInputError(
            f"the bilinear resolution must be 2 to {MAX_BILINEAR_RESOLUTION}, got {resolution}"
        )
    return resolution


def bilinear_nodes(resolution: int) -> NDArray[np.float64]:
    """The light directions of the nodes of OpenLIME's bilinear basis, (R * R, 3).

    Node (i, j) (index ``i + j R``) sits at u = 2 i / (R - 1) - 1, v = 2 j / (R - 1) - 1
    of the square, where u = (lx + ly) / s and v = (ly - lx) / s with
    s = |lx| + |ly| + |lz|: the octahedral map of the upper hemisphere turned by
    45 degrees (the square's corners are the horizon's points at +-x, +-y).

    Parameters
    ----------
    resolution : int
        R, 2 to 64.

    Returns
    -------
    (R * R, 3) ndarray
        Unit vectors.

    Examples
    --------
    >>> nodes = bilinear_nodes(3)
    >>> nodes[4].tolist(), nodes[0].round(4).tolist()
    ([0.0, 0.0, 1.0], [0.0, -1.0, 0.0])
    """
    R = _check_resolution(resolution)
    t = np.linspace(-1.0, 1.0, R)
    u, v = np.meshgrid(t, t)  # u varies along a row: index i + j R
    u, v = u.ravel(), v.ravel()
    lx, ly = (u - v) / 2, (u + v) / 2
    lz = np.maximum(1.0 - np.abs(lx) - np.abs(ly), 0.0)
    d = np.stack([lx, ly, lz], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def bilinear_weights(directions: ArrayLike, resolution: int) -> NDArray[np.float64]:
    """Weights (..., R * R) of lights over the bilinear nodes, as OpenLIME computes them.

    The light's (u, v) on the node grid, the cell clamped to the grid (a light outside
    extrapolates from the border cell, as OpenLIME does), bilinear weights of its corners.

    Examples
    --------
    >>> w = bilinear_weights([0, 0, 1], 3)
    >>> float(w[4]), float(w.sum())
    (1.0, 1.0)
    """
    R = _check_resolution(resolution)
    d = unit_directions(directions)
    s = np.abs(d).sum(axis=-1)
    x = ((d[..., 0] + d[..., 1]) / s + 1.0) / 2.0 * (R - 1)
    y = ((d[..., 1] - d[..., 0]) / s + 1.0) / 2.0 * (R - 1)
    sx = np.clip(np.floor(x), 0, R - 2).astype(np.int64)
    sy = np.clip(np.floor(y), 0, R - 2).astype(np.int64)
    dx, dy = x - sx, y - sy
    out = np.zeros((*d.shape[:-1], R * R))
    flat = out.reshape(-1, R * R)
    rows = np.arange(flat.shape[0])
    for ox, oy, weight in (
        (0, 0, (1 - dx) * (1 - dy)),
        (1, 0, dx * (1 - dy)),
        (0, 1, (1 - dx) * dy),
        (1, 1, dx * dy),
    ):
        index = (sx + ox + (sy + oy) * R).ravel()
        np.add.at(flat, (rows, index), np.ravel(weight))
    return out
