"""Distributions of surface normals for the sample sets of hemisphere rigs.

On a hemisphere rig a prior is materials times normals (issue 18): every sample
BRDF is seen through each of a set of surface normals, so that the estimator learns the
fields of tilted surfaces too. The normals are given in a sample set's or a named
prior's ``"normals"`` member:

- ``{"max_tilt_deg": t, "count": K, "seed": s}``: K normals drawn uniformly by solid
  angle over the cap of directions within t degrees of +z (``count`` defaults to
  `DEFAULT_COUNT`, ``seed`` to 0; the same spec gives the same normals);
- ``[[x, y, z], ...]``: explicit unit normals, each facing the camera's side (z > 0).

Offers
------
- `cap_normals(max_tilt_deg, count, seed=...)`: the seeded uniform draws on a cap.
- `normal_distribution(spec)`: parse and validate a ``"normals"`` member.
- `materials_times_normals(params, normals)`: every parameter set with every normal.
- `DEFAULT_COUNT`, `MAX_COUNT`.

Reference: uniform sampling of a spherical cap by solid angle, ``cos(tilt)`` uniform on
``[cos t, 1]`` and the azimuth uniform on ``[0, 2 pi)`` (Archimedes' hat-box theorem; e.g.
M. Pharr, W. Jakob and G. Humphreys, Physically Based Rendering, 3rd ed., section 13.6.3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, number
from models.errors import InvalidInputError, ShapeError
from models.reflectance.geometry import unit_vectors

__all__ = [
    "DEFAULT_COUNT",
    "MAX_COUNT",
    "cap_normals",
    "materials_times_normals",
    "normal_distribution",
]

Array = NDArray[np.float64]

DEFAULT_COUNT = 16
"""Normals drawn per ``{"max_tilt_deg": t}`` spec without a ``count``."""

MAX_COUNT = 10_000
"""Most normals of one distribution."""


def cap_normals(max_tilt_deg: float, count: int, *, seed: int = 0) -> Array:
    """Unit normals drawn uniformly by solid angle within `max_tilt_deg` of +z.

    Parameters
    ----------
    max_tilt_deg : float
        The cap's half angle in degrees, in [0, 90).
    count : int
        How many normals, 1 to `MAX_COUNT`.
    seed : int, optional
        The seed of the draws: the same arguments give the same normals.

    Returns
    -------
    normals : (count, 3) ndarray
        Unit vectors with ``z >= cos(max_tilt_deg)``.

    Raises
    ------
    InvalidInputError
        The tilt is not in [0, 90), the count not in 1 to `MAX_COUNT` or the seed not a
        non-negative integer.

    Examples
    --------
    >>> n = cap_normals(30.0, 4, seed=1)
    >>> n.shape, bool((n[:, 2] >= np.cos(np.radians(30.0)) - 1e-12).all())
    ((4, 3), True)
    >>> cap_normals(0.0, 2).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    tilt = number(max_tilt_deg, "max_tilt_deg")
    if not 0.0 <= tilt < 90.0:
        raise InvalidInputError(f"max_tilt_deg must lie in [0, 90) degrees, got {tilt!r}")
    if isinstance(count, bool) or not isinstance(count, int | np.integer):
        raise InvalidInputError(f"the normals' count must be an integer, got {count!r}")
    if not 1 <= count <= MAX_COUNT:
        raise InvalidInputError(f"the normals' count must lie in 1 to {MAX_COUNT}, got {count}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidInputError(f"the normals' seed must be a non-negative integer, got {seed!r}")
    u = np.random.default_rng(int(seed)).random((int(count), 2))
    cos_t = 1.0 - u[:, 0] * (1.0 - math.cos(math.radians(tilt)))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * u[:, 1]
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=-1)


def normal_distribution(spec: Mapping[str, Any] | ArrayLike) -> Array:
    """The normals of a ``"normals"`` member of a sample set or prior.

    Parameters
    ----------
    spec : mapping or (K, 3) array_like
        ``{"max_tilt_deg": t, "count": K, "seed": s}`` (`cap_normals`; ``count`` and
        ``seed`` optional) or explicit normals with z > 0, normalised here (as light
        directions are: ``[0.5, 0, 0.866]`` is the unit normal it rounds).

    Returns
    -------
    normals : (K, 3) ndarray
        Unit normals.

    Raises
    ------
    InvalidInputError
        Unknown or missing keys, bad values, zero or non-finite normals, or normals that
        face away from the camera's side (z <= 0); `ShapeError` for an array not (K, 3).

    Examples
    --------
    >>> normal_distribution({"max_tilt_deg": 20.0, "count": 3, "seed": 7}).shape
    (3, 3)
    >>> normal_distribution([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])[1].tolist()
    [0.6, 0.0, 0.8]
    >>> normal_distribution([[0.0, 0.0, 2.0]]).tolist()
    [[0.0, 0.0, 1.0]]
    """
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"max_tilt_deg", "count", "seed"}
        if unknown or "max_tilt_deg" not in spec:
            raise InvalidInputError(
                "a normals distribution is {'max_tilt_deg': t, 'count': K, 'seed': s} (count and "
                f"seed optional) or a list of unit normals; got keys {sorted(spec)}"
            )
        return cap_normals(
            spec["max_tilt_deg"], spec.get("count", DEFAULT_COUNT), seed=spec.get("seed", 0)
        )
    normals = unit_vectors(_normalised(spec), "normals")
    if normals.ndim != 2 or not 1 <= normals.shape[0] <= MAX_COUNT:
        raise ShapeError(
            f"explicit normals must be a (K, 3) array with 1 <= K <= {MAX_COUNT}, got shape "
            f"{normals.shape}"
        )
    away = normals[:, 2] <= 0.0
    if away.any():
        raise InvalidInputError(
            f"normals must face the camera's side (z > 0), got {normals[away][0].tolist()} at "
            f"index {int(np.argmax(away))}"
        )
    return normals


def _normalised(spec: ArrayLike) -> Array:
    """Explicit normals scaled to unit length (shape errors are `unit_vectors`' to give)."""
    vectors = finite_array(spec, "normals")
    if vectors.ndim == 0 or vectors.shape[-1] != 3:
        return vectors
    norms = np.linalg.norm(vectors, axis=-1, keepdims=True)
    if not np.all(norms > 0.0):
        index = tuple(int(i) for i in np.unravel_index(int(np.argmin(norms)), norms.shape)[:-1])
        raise InvalidInputError(f"normals must be non-zero vectors, got the zero vector at {index}")
    return vectors / norms


def materials_times_normals(
    params: Mapping[str, ArrayLike], normals: ArrayLike
) -> tuple[dict[str, Array], Array]:
    """Every parameter set with every normal: the samples of a prior with normals.

    Parameters
    ----------
    params : mapping of str to (N,) array_like
        One value per material for each parameter (e.g. `parameter_combinations`).
    normals : (K, 3) array_like
        Unit normals.

    Returns
    -------
    params : dict of str to (N K,) ndarray
        Each material repeated K times (material-major: sample ``i K + k`` is material
        ``i`` under normal ``k``).
    normals : (N K, 3) ndarray
        The normals tiled N times, matching.

    Examples
    --------
    >>> p, n = materials_times_normals({"rho_d": [0.2, 0.8]}, [[0, 0, 1.0], [0.6, 0, 0.8]])
    >>> p["rho_d"].tolist(), n[:, 0].tolist()
    ([0.2, 0.2, 0.8, 0.8], [0.0, 0.6, 0.0, 0.6])
    """
    n = unit_vectors(normals, "normals")
    if n.ndim != 2:
        raise ShapeError(f"normals must be a (K, 3) array, got shape {n.shape}")
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
    sizes = {a.shape for a in arrays.values()}
    if len(sizes) > 1 or any(len(s) != 1 for s in sizes):
        raise ShapeError(f"parameters must be (N,) arrays of one length, got shapes {sizes}")
    count = n.shape[0]
    repeated = {k: np.repeat(a, count) for k, a in arrays.items()}
    materials = next(iter(arrays.values())).shape[0] if arrays else 1
    return repeated, np.tile(n, (materials, 1))
