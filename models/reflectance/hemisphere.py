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
  (the sample sets' fields, `models.sample_sets.SampleSet.fields`); `NormalRays`, the
  rays of K normals prepared once for many blocks of materials, and `add_terms`, a sample
  set's materials (`Term`) added on them.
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

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError
from models.reflectance.families import get_family
from models.reflectance.family import ReflectanceFamily
from models.reflectance.geometry import _components, _dot, direction_geometry, unit_vectors

__all__ = [
    "OPENLIME_ALPHA_LIMITS",
    "NormalRays",
    "Term",
    "add_materials_normals",
    "add_terms",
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
    rays = NormalRays(w, normals, camera)
    return rays.visible, rays.cosine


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
    blocks of materials against the same geometry. `NormalRays` keeps that geometry for
    many calls (blocks of materials).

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
    NormalRays(w, normals, camera).add(out, family, params, scale)


class NormalRays:
    """The (K, n) rays of K normals on a domain, prepared once for many materials.

    `add` is `add_materials_normals` on these rays: the rays' geometry (and each lobe's
    per-ray constants, `models.reflectance.lobes.Lobe.directional_geometry`) is computed
    on the first call for a family and kept, so that a set's fields made in blocks of
    materials cost what they cost in one call.

    Parameters
    ----------
    w : (n, 3) ndarray
        The domain's directions (validated).
    normals : (K, 3) ndarray
        Unit normals (validated).
    camera : (3,) ndarray
        The unit camera direction (validated).

    Examples
    --------
    >>> from models.reflectance import WARD
    >>> w = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    >>> rays = NormalRays(w, np.array([[0.0, 0.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    >>> out = np.zeros((2, 1, 2))
    >>> params = {"rho_d": [0.3, 0.1], "rho_s": [0.2, 0.0], "alpha": [0.15, 0.2]}
    >>> for i in range(2):  # one material at a time: the same as both at once
    ...     rays.add(out[i : i + 1], WARD, {k: v[i : i + 1] for k, v in params.items()},
    ...              rays.cosine)
    >>> out[0].round(4)
    array([[2.5222, 0.2542]])
    """

    def __init__(self, w: Array, normals: Array, camera: Array) -> None:
        self.w, self.normals, self.camera = w, normals, camera
        self._rays = direction_geometry(w, normals[:, None, :], camera[None, :])
        self._lobes: dict[str, tuple[Array, ...]] = {}
        self._scales: tuple[Array, Array] | None = None

    @property
    def visible(self) -> Array:
        """(K, n) ndarray: `ray_scales`' ``visible``, 1 where the ray is visible."""
        return self._scale_pair()[0]

    @property
    def cosine(self) -> Array:
        """(K, n) ndarray: `ray_scales`' ``cosine``, the fields' factor."""
        return self._scale_pair()[1]

    def _scale_pair(self) -> tuple[Array, Array]:
        if self._scales is None:
            shape = (self.normals.shape[0], self.w.shape[0])
            visible = np.broadcast_to(self._rays.visible, shape).astype(np.float64)
            cosine = np.where(visible > 0.0, np.maximum(self.normals @ self.w.T, 0.0), 0.0)
            self._scales = (visible, cosine)
        return self._scales

    def add(
        self, out: Array, family: ReflectanceFamily, params: Mapping[str, ArrayLike],
        scale: Array,
    ) -> None:  # fmt: skip
        """`add_materials_normals` of `family` on these rays (see it for the arguments)."""
        count, K, n = out.shape
        checked = {k: np.broadcast_to(v, (count,)) for k, v in family.validate(params).items()}
        lobe = family.lobe
        if lobe is not None:
            geometry = self._lobes.get(family.name)
            if geometry is None:
                rays = (K, n)
                geometry = tuple(
                    np.ascontiguousarray(np.broadcast_to(np.asarray(g, np.float64), rays))
                    for g in lobe.directional_geometry(self._rays)
                )
                self._lobes[family.name] = geometry
            q = lobe.coordinates(checked)
            lobe.add_rows(out, scale, geometry, checked["rho_d"], checked["rho_s"], q)
            return
        step = max(1, _MATERIAL_BLOCK_VALUES // (K * n))
        for start in range(0, count, step):
            block = slice(start, start + step)
            rho = family.evaluate_directions(
                self.w, self.normals, self.camera, **{k: v[block, None] for k, v in checked.items()}
            )
            out[block] += rho * scale


Term = tuple[int, int, ReflectanceFamily, dict[str, Array]]
"""One family's part of a sample set's materials (`models.sample_sets`): (first material,
count, family, one (count,) array per parameter); a material's value is the sum of the
terms that cover it (a layered set has one term per lobe, a prior one per component)."""


def add_terms(out: Array, terms: Sequence[Term], rays: NormalRays, scale: Array,
              start: int = 0) -> None:  # fmt: skip
    """Add ``rho scale`` of materials ``start .. start + len(out)`` of a set's terms to
    `out`, in place, on the K normals' prepared rays.

    Parameters
    ----------
    out : (count, K, n) ndarray
        C-contiguous float64, material-major.
    terms : sequence of Term
        A set's materials (`models.sample_sets.SampleSet`'s ``_terms``).
    rays : NormalRays
        The K normals' rays on the domain.
    scale : (K, n) ndarray
        ``rays.visible`` (luminance factors) or ``rays.cosine`` (fields).
    start : int
        The material of ``out[0]``.

    Examples
    --------
    >>> from models.reflectance import LAMBERT
    >>> w = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    >>> rays = NormalRays(w, np.array([[0.0, 0.0, 1.0]]), np.array([0.0, 0.0, 1.0]))
    >>> terms = [(0, 4, LAMBERT, {"rho_d": np.array([0.2, 0.4, 0.6, 0.8])})]
    >>> out = np.zeros((2, 1, 2))
    >>> add_terms(out, terms, rays, rays.cosine, start=2)  # materials 2 and 3
    >>> out.reshape(2, 2).round(2).tolist()
    [[0.6, 0.48], [0.8, 0.64]]
    """
    stop = start + out.shape[0]
    for first, count, family, params in terms:
        lo, hi = max(first, start), min(first + count, stop)
        if lo < hi:
            piece = {k: v[lo - first : hi - first] for k, v in params.items()}
            rays.add(out[lo - start : hi - start], family, piece, scale)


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
