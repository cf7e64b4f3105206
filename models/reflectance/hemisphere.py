"""Reflectance fields on the hemisphere and Ward's parameters as RTI viewers take them.

On a hemisphere rig (issue 18) the estimators estimate, per pixel, the
reflectance field ``f(w) = rho(w; c, n) max(0, n . w)`` on the rig's set of incidence
directions: ``rho`` the family's luminance factor (`ReflectanceFamily.evaluate_directions`),
``c`` the camera direction, ``n`` the pixel's normal. A white diffuser facing the camera
(``rho = 1``, ``n = +z``) has the field ``max(0, w_z)``.

Offers
------
- `hemisphere_directions(directions)`: validate an (n, 3) set of unit directions with
  z >= 0 (until `models.directions` provides a direction set value).
- `reflectance_field(family, directions, normal, camera, **params)`: the field.
- `sample_fields(family, directions, params, normals, camera)`: the fields of materials
  times normals, the training samples of a prior with normals.
- `add_materials_normals(out, family, w, normals, camera, params, scale)` and
  `ray_scales(w, normals, camera)`: many materials times normals added into one array
  (the sample sets' fields, `models.sample_sets.SampleSet.fields`).
- `ward_to_rti`, `ward_from_rti`: isotropic Ward's ``rho_d, rho_s, alpha`` to and from
  the ``kd, ks, gloss`` maps of OpenLIME's BRDF layer; `OPENLIME_ALPHA_LIMITS`.

The RTI mapping. OpenLIME's BRDF shader (``ShaderBRDF``, cnr-isti-vclab/openlime) shades
``(kd / pi + ks spec) max(0, n . l)`` with ``spec = exp(-tan^2 delta / alpha^2) /
(4 pi alpha^2 sqrt(cos theta_i cos theta_o))``, the camera at +z; our Ward
``f_r = rho / pi = rho_d / pi + rho_s exp(-tan^2 delta / alpha^2) /
(4 pi alpha^2 sqrt(cos theta_i cos theta_o))`` is the same with ``kd = rho_d`` and
``ks = rho_s`` (linear values, before any sRGB encoding of the maps). The gloss map
encodes ``alpha`` between the limits ``(a_0, a_1)`` (the shader's ``alphaLimits``,
default (0.01, 0.5)) through the fourth root:
``alpha = (a_1^(1/4) - gloss (a_1^(1/4) - a_0^(1/4)))^4``, so gloss 0 is the roughest
``a_1`` and gloss 1 the sharpest ``a_0``; alphas outside the limits are clipped.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError
from models.reflectance.families import get_family
from models.reflectance.family import ReflectanceFamily
from models.reflectance.geometry import _components, _dot, direction_geometry, unit_vectors

__all__ = [
    "OPENLIME_ALPHA_LIMITS",
    "add_materials_normals",
    "hemisphere_directions",
    "ray_scales",
    "reflectance_field",
    "sample_fields",
    "ward_from_rti",
    "ward_to_rti",
]

Array = NDArray[np.float64]

OPENLIME_ALPHA_LIMITS = (0.01, 0.5)
"""OpenLIME's default ``alphaLimits`` of the Ward gloss map (sharpest, roughest)."""

_BLOCK_VALUES = 1 << 18
"""Rays per block of `sample_fields`: the geometry's dozen temporaries stay at a few tens
of megabytes however many samples there are (memory traffic, not arithmetic, bounds the
speed of these element-wise kernels)."""

_GLOSS_EXPONENT = 4.0
"""OpenLIME's ``ISO_WARD_EXPONENT``: gloss is linear in ``alpha^(1/4)``."""


def hemisphere_directions(directions: ArrayLike) -> Array:
    """Validate a set of incidence directions on the upper hemisphere.

    Parameters
    ----------
    directions : (n, 3) array_like
        Unit vectors with z >= 0, in the hemisphere frame (issue 18).

    Returns
    -------
    w : (n, 3) ndarray
        The directions, normalised to float64 rounding.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        Not an (n, 3) array with n >= 1; NaN or infinite components; a vector not of
        unit length or below the horizon (z < 0).

    Examples
    --------
    >>> hemisphere_directions([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]).shape
    (2, 3)
    """
    w = unit_vectors(directions, "directions")
    if w.ndim != 2 or w.shape[0] == 0:
        raise ShapeError(f"directions must be an (n, 3) array with n >= 1, got shape {w.shape}")
    below = w[:, 2] < 0.0
    if below.any():
        raise InvalidInputError(
            f"directions must lie on the upper hemisphere (z >= 0), got {w[below][0].tolist()} "
            f"at index {int(np.argmax(below))}"
        )
    return w


def reflectance_field(
    family: str | ReflectanceFamily,
    directions: ArrayLike,
    normal: ArrayLike = (0.0, 0.0, 1.0),
    camera: ArrayLike = (0.0, 0.0, 1.0),
    **params: ArrayLike,
) -> Array:
    """The reflectance field ``f(w) = rho(w; c, n) max(0, n . w)`` on directions.

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    directions : (..., n, 3) or (n, 3) array_like
        Unit directions towards the light.
    normal : (3,) or (..., 3) array_like, optional
        Unit normals, one per sample (default +z).
    camera : (3,) or (..., 3) array_like, optional
        Unit camera directions, one per sample (default +z).
    **params : array_like
        The family's parameters (batch shape ``B``).

    Returns
    -------
    f : ndarray
        The shape of `ReflectanceFamily.evaluate_directions`'s ``rho``.

    Examples
    --------
    >>> w = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.0, -1.0]]
    >>> reflectance_field("lambert", w, rho_d=0.5).tolist()
    [0.5, 0.4, 0.0]
    """
    fam = get_family(family)
    rho = fam.evaluate_directions(directions, normal, camera, **params)
    w = unit_vectors(directions, "light directions")
    n = unit_vectors(normal, "normals")[..., None, :]
    cosine = np.maximum(_dot(_components(n), _components(w)), 0.0)
    return rho * cosine


def sample_fields(
    family: str | ReflectanceFamily,
    directions: ArrayLike,
    params: Mapping[str, ArrayLike],
    normals: ArrayLike = ((0.0, 0.0, 1.0),),
    camera: ArrayLike = (0.0, 0.0, 1.0),
) -> Array:
    """The fields of every material under every normal: the samples of a prior.

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    directions : (n, 3) array_like
        The domain's directions (`hemisphere_directions`).
    params : mapping of str to (N,) array_like
        One value per material for each parameter (e.g. `parameter_combinations`).
    normals : (K, 3) array_like, optional
        Unit normals (e.g. `models.normals.normal_distribution`); default +z only.
    camera : (3,) array_like, optional
        The unit camera direction (default +z).

    Returns
    -------
    f : (N K, n) ndarray
        One field per row, material-major (row ``i K + k`` is material ``i`` under
        normal ``k``, `models.normals.materials_times_normals`).

    Examples
    --------
    >>> from models.normals import cap_normals
    >>> w = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
    >>> params = {"rho_d": [0.2, 0.6], "rho_s": [0.1, 0.3], "alpha": [0.1, 0.2]}
    >>> sample_fields("ward", w, params, cap_normals(30.0, 5, seed=0)).shape
    (10, 2)
    """
    fam = get_family(family)
    w = hemisphere_directions(directions)
    c = unit_vectors(camera, "the camera direction")
    if c.shape != (3,):
        raise ShapeError(f"the camera direction must be one (3,) vector, got shape {c.shape}")
    from models.normals import materials_times_normals  # models.normals imports this package

    fam.check_names(params)
    repeated, n = materials_times_normals(params, normals)
    return _rows_in_blocks(reflectance_field, fam, w, n, c, repeated)


def _rows_in_blocks(
    evaluate: object,
    family: ReflectanceFamily,
    w: Array,
    normals: Array,
    camera: Array,
    params: Mapping[str, Array],
) -> Array:
    """``evaluate(family, w, normals, camera, **params)`` for P rows of (P,) parameters
    and (P, 3) normals on (n, 3) directions, in blocks of rows, into one (P, n) array."""
    rows = normals.shape[0]
    out = np.empty((rows, w.shape[0]))
    step = max(1, _BLOCK_VALUES // w.shape[0])
    for start in range(0, rows, step):
        block = slice(start, start + step)
        out[block] = evaluate(  # type: ignore[operator]
            family, w, normals[block], camera, **{k: v[block] for k, v in params.items()}
        )
    return out


_MATERIAL_BLOCK_VALUES = 1 << 20
"""Rays per block of `add_materials_normals`' NumPy path (families without a lobe): the
(K, n) geometry of the normals is computed once per block of materials."""


def ray_scales(w: Array, normals: Array, camera: Array) -> tuple[Array, Array]:
    """The weights of `add_materials_normals` on the (K, n) rays of K normals.

    Parameters
    ----------
    w : (n, 3) ndarray
        The domain's directions (validated).
    normals : (K, 3) ndarray
        Unit normals (validated).
    camera : (3,) ndarray
        The unit camera direction (validated).

    Returns
    -------
    visible : (K, n) ndarray
        1 where the ray is visible (`models.reflectance.geometry.GRAZING`), else 0.
    cosine : (K, n) ndarray
        ``max(0, n . w)`` where the ray is visible, else 0: the fields' factor.

    Examples
    --------
    >>> visible, cosine = ray_scales(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
    ...                              np.array([[0.0, 0.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    >>> visible.tolist(), cosine.tolist()
    ([[1.0, 0.0]], [[1.0, 0.0]])
    """
    shown = direction_geometry(w, normals[:, None, :], camera[None, :]).visible
    visible = np.broadcast_to(shown, (normals.shape[0], w.shape[0])).astype(np.float64)
    cosine = np.where(visible > 0.0, np.maximum(normals @ w.T, 0.0), 0.0)
    return visible, cosine


def add_materials_normals(
    out: Array,
    family: ReflectanceFamily,
    w: Array,
    normals: Array,
    camera: Array,
    params: Mapping[str, ArrayLike],
    scale: Array,
) -> None:
    """Add ``rho(w; c, n) scale`` of N materials times K normals to `out`, in place.

    ``rho`` is `ReflectanceFamily.evaluate_directions`. A family with a lobe (Ward,
    Cook-Torrance, GGX) runs its compiled loop (`models.reflectance.lobes.Lobe.add_rows`)
    on the normals' (K, n) geometry, computed once; the others are evaluated in NumPy, in
    blocks of materials against the same geometry.

    Parameters
    ----------
    out : (N, K, n) ndarray
        C-contiguous float64, material-major (``out.reshape(N K, n)`` row ``i K + k`` is
        material ``i`` under normal ``k``).
    family : ReflectanceFamily
    w : (n, 3) ndarray
        The domain's directions (validated).
    normals : (K, 3) ndarray
        Unit normals (validated).
    camera : (3,) ndarray
        The unit camera direction (validated).
    params : mapping of str to (N,) array_like
        One value per material for each parameter (validated here).
    scale : (K, n) ndarray
        `ray_scales`' ``visible`` (luminance factors) or ``cosine`` (fields).

    Examples
    --------
    >>> from models.reflectance import GGX
    >>> w = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    >>> n, c = np.array([[0.0, 0.0, 1.0]]), np.array([0.0, 0.0, 1.0])
    >>> params = {"rho_d": [0.1, 0.5], "rho_s": [0.5, 0.2], "alpha": [0.1, 0.3], "f0": 0.04}
    >>> out = np.zeros((2, 1, 2))
    >>> add_materials_normals(out, GGX, w, n, c, params, ray_scales(w, n, c)[0])
    >>> bool(np.allclose(out, GGX.evaluate_directions(
    ...     w, rho_d=[[0.1], [0.5]], rho_s=[[0.5], [0.2]], alpha=[[0.1], [0.3]], f0=0.04)))
    True
    """
    count, K, n = out.shape
    checked = {k: np.broadcast_to(v, (count,)) for k, v in family.validate(params).items()}
    lobe = family.lobe
    if lobe is not None:
        rays = direction_geometry(w, normals[:, None, :], camera[None, :])
        q = lobe.coordinates(checked)
        lobe.add_rows(out, scale, lobe.directional_geometry(rays), checked["rho_d"],
                      checked["rho_s"], q)  # fmt: skip
        return
    step = max(1, _MATERIAL_BLOCK_VALUES // (K * n))
    for start in range(0, count, step):
        block = slice(start, start + step)
        rho = family.evaluate_directions(
            w, normals, camera, **{k: v[block, None] for k, v in checked.items()}
        )
        out[block] += rho * scale


def _gloss_roots(alpha_limits: tuple[float, float]) -> tuple[float, float]:
    limits = finite_array(alpha_limits, "alpha_limits")
    if limits.shape != (2,) or not 0.0 < limits[0] < limits[1]:
        raise InvalidInputError(
            f"alpha_limits must be (sharpest, roughest) with 0 < sharpest < roughest, got "
            f"{limits.tolist()}"
        )
    root0, root1 = limits ** (1.0 / _GLOSS_EXPONENT)
    return float(root0), float(root1)


def ward_to_rti(
    rho_d: ArrayLike,
    rho_s: ArrayLike,
    alpha: ArrayLike,
    alpha_limits: tuple[float, float] = OPENLIME_ALPHA_LIMITS,
) -> tuple[Array, Array, Array]:
    """Isotropic Ward's parameters as the ``kd``, ``ks``, ``gloss`` maps of RTI viewers.

    Parameters
    ----------
    rho_d, rho_s, alpha : array_like
        `WARD`'s parameters (any broadcasting shapes; ``alpha > 0``).
    alpha_limits : (2,) tuple of float, optional
        The viewer's ``(a_0, a_1)`` (OpenLIME's ``alphaLimits``).

    Returns
    -------
    kd, ks, gloss : ndarray
        ``kd = rho_d``, ``ks = rho_s`` and ``gloss = (a_1^(1/4) - alpha^(1/4)) /
        (a_1^(1/4) - a_0^(1/4))`` clipped to [0, 1] (module docstring).

    Examples
    --------
    >>> kd, ks, gloss = ward_to_rti(0.4, 0.2, [0.01, 0.5, 0.1])
    >>> gloss.round(4).tolist()
    [1.0, 0.0, 0.5309]
    """
    kd = finite_array(rho_d, "rho_d")
    ks = finite_array(rho_s, "rho_s")
    a = finite_array(alpha, "alpha")
    if not (a > 0.0).all():
        raise InvalidInputError("Ward's alpha must be positive")
    root0, root1 = _gloss_roots(alpha_limits)
    gloss = np.clip((root1 - a ** (1.0 / _GLOSS_EXPONENT)) / (root1 - root0), 0.0, 1.0)
    return kd, ks, gloss


def ward_from_rti(
    kd: ArrayLike,
    ks: ArrayLike,
    gloss: ArrayLike,
    alpha_limits: tuple[float, float] = OPENLIME_ALPHA_LIMITS,
) -> tuple[Array, Array, Array]:
    """Isotropic Ward's ``rho_d, rho_s, alpha`` from RTI ``kd``, ``ks``, ``gloss`` maps.

    Parameters
    ----------
    kd, ks, gloss : array_like
        The maps' linear values; gloss in [0, 1].
    alpha_limits : (2,) tuple of float, optional
        The viewer's ``(a_0, a_1)``.

    Returns
    -------
    rho_d, rho_s, alpha : ndarray
        ``alpha = (a_1^(1/4) - gloss (a_1^(1/4) - a_0^(1/4)))^4``.

    Examples
    --------
    >>> rho_d, rho_s, alpha = ward_from_rti(0.4, 0.2, [0.0, 1.0])
    >>> alpha.round(6).tolist()
    [0.5, 0.01]
    """
    rho_d = finite_array(kd, "kd")
    rho_s = finite_array(ks, "ks")
    g = finite_array(gloss, "gloss")
    if not ((g >= 0.0) & (g <= 1.0)).all():
        raise InvalidInputError("gloss must lie in [0, 1]")
    root0, root1 = _gloss_roots(alpha_limits)
    alpha = (root1 - g * (root1 - root0)) ** _GLOSS_EXPONENT
    return rho_d, rho_s, alpha
