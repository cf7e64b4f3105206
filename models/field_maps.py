"""Normals, albedo and Ward kd/ks/gloss maps from reflectance fields on the hemisphere.

On a hemisphere rig (issue 18; docs/method.md, Hemisphere rigs) an estimator gives per pixel the
reflectance field ``f(w) = rho(w; c, n) max(0, n . w)`` on the rig's `DirectionSet`
(``rho`` luminance factors, 1 for a white diffuser). This module turns fields into the
maps RTI viewers and photometric stereo use.

Offers
------
- `moment_operator(domain)`: the (3, n) matrix A of the first moment
  ``M = sum_k Omega_k f(w_k) w_k``, a linear map of the field. The service composes it
  with an estimator: ``(A W) v + A b`` is the moment of a pixel straight from its m values,
  three dot products of length m.
- `normals_albedo_from_moments(M, domain)`: the normal and albedo of moments, a few
  flops per pixel (the clipped-cosine correction below).
- `normals_albedo(fields, domain)`: both steps, the contract of issue 18.
- `ward_fit(fields, domain, camera)`: isotropic Ward's ``rho_d, rho_s, alpha`` and the
  normal fitted to each field (least squares over the sphere, Levenberg-Marquardt).
- `ward_maps(fields, domain, camera)`: the fit as OpenLIME's ``kd, ks, gloss`` maps
  (`models.reflectance.hemisphere.ward_to_rti`).

The clipped cosine. For a Lambertian field ``f = a max(0, n . w)`` the moment over the
whole sphere would be ``a (2 pi / 3) n``; the domain holds the upper hemisphere only, and
for a normal tilted by t the part of the cosine lobe below the horizon is missing. Over
the lune ``{n . w > 0, w_z > 0}`` (dihedral angle pi - t; latitude about its edge
integrates to 4/3) the moment is, exactly,

    I(n) = (4/3) [((pi - t)/2 + sin(2t)/4) n - (sin^2(t)/2) n_perp]

with ``n_perp`` the unit vector in the plane of n and +z at 90 degrees past n (away from
+z). So the moment's direction lies in the plane of n and +z, tilted less than n
(t' = 57.5 degrees at t = 90), its azimuth n's. `normals_albedo_from_moments` undoes
this: it maps the moment's tilt t' back to t and divides its length by |I(t)| (a table
of ``tan(t'/2)``, built once per domain). The table is calibrated on the domain itself
(the moments of Lambertian fields at tilts 0 to 90 degrees, averaged over azimuths),
so the systematic part of the quadrature error (the horizon ring's half cells) cancels;
a domain too coarse for the calibrated tilt to rise monotonically uses the closed form.
Measured on `models.directions.hemisphere` (3 degrees), Lambertian fields at tilts 0 to
85 degrees: normals within 0.01 degree and albedo within 2e-4 (relative) of the truth
(tests/models/test_field_maps.py); the closed form alone is within 0.04 degree and
3.3e-4 there, 0.5 degree and 3.3e-3 on a 10-degree domain.

Specular lobes bias the moment. A lobe around the mirror direction
``r = 2 (n . c) n - c`` pulls the moment towards r, so the normal of
`normals_albedo` tilts too far and the albedo counts the lobe's energy: for Ward
``rho_d = 0.5, rho_s = 0.2, alpha = 0.2`` on the 3-degree domain (camera +z) the
normal is off by 3.9 / 9.1 / 15.2 degrees at tilts 10 / 20 / 30 degrees (it tilts too
far) and the albedo is 1.48 times ``rho_d`` (`SPECULAR_BIAS`). `ward_fit` removes that
bias by fitting the lobe: on Ward fields at tilts up to 40 degrees with alpha in
[0.05, 0.3] it recovers normals within 0.01 degree and ``rho_d, rho_s, alpha`` within
0.1 % (tests/models/test_field_maps.py); broader lobes (alpha near 0.5) trade off
against the diffuse term and may stop in a local minimum (errors up to a degree).

Reference: the moment of a clamped cosine over a lune is a standard integral (e.g.
J. Arvo, "Applications of irradiance tensors to the simulation of non-Lambertian
phenomena", SIGGRAPH '95, for the moments of clamped cosines over spherical polygons);
isotropic Ward as `models.reflectance.WARD`; Levenberg-Marquardt as in K. Madsen,
H. B. Nielsen and O. Tingleff, "Methods for non-linear least squares problems", 2004.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.directions import DirectionSet
from models.errors import InvalidInputError, NonFiniteError, ShapeError
from models.estimators.operator import default_workers
from models.reflectance.families import WARD
from models.reflectance.geometry import GRAZING, unit_vectors
from models.reflectance.hemisphere import OPENLIME_ALPHA_LIMITS, ward_to_rti

__all__ = [
    "SPECULAR_BIAS",
    "moment_operator",
    "normals_albedo",
    "normals_albedo_from_moments",
    "ward_fit",
    "ward_maps",
]

Array = NDArray[np.float64]

SPECULAR_BIAS = {10.0: (3.86, 1.492), 20.0: (9.10, 1.478), 30.0: (15.15, 1.474)}
"""Measured bias of `normals_albedo` on Ward fields ``rho_d = 0.5, rho_s = 0.2,
alpha = 0.2`` (camera +z, 3-degree domain): tilt in degrees -> (normal error in degrees,
albedo / rho_d). benchmarks/bench_fieldmaps.py prints it again."""

_TABLE_SIZE = 4097
"""Entries of the tan(t'/2) table of `normals_albedo_from_moments` (uniform in
tan(t'/2)): linear interpolation errs by < 1e-6 rad of tilt."""

_CORRECTION_BLOCK = 16384
"""Rows per block of `normals_albedo_from_moments` (its dozen 1-D temporaries of a block
fit in a core's L2 cache)."""

_PARALLEL_ROWS = 1 << 17
"""From this many moments on, `normals_albedo_from_moments` spreads its blocks over the
cores (threads)."""

_CALIBRATION_TILTS = 181
"""Tilts 0 to 90 degrees (half a degree apart) of the domain's calibration."""

_CALIBRATION_AZIMUTHS = 12
"""Azimuths averaged per calibration tilt."""

_FIT_ALPHAS = np.geomspace(0.01, 1.0, 15)
"""Ward's alpha grid of `ward_fit`'s start (the family's range is [1e-3, 1])."""

_FIT_ITERATIONS = 12
"""Levenberg-Marquardt steps of `ward_fit` (each pixel stops when it stops improving)."""

_FIT_BLOCK_VALUES = 1 << 20
"""Pixels times directions per block of `ward_fit` (its work arrays stay ~ 100 MB)."""

_NORMAL_STEP = 1e-6
"""Finite-difference step (radians) of the normal's two tangent coordinates."""


def _domain(domain: object) -> DirectionSet:
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            "a field's domain must be a DirectionSet (models.directions), got "
            f"{type(domain).__name__}: normals and Ward maps exist on hemisphere rigs only"
        )
    return domain


def _float_array(values: ArrayLike, last: int, what: str) -> NDArray[np.floating]:
    """A float32/float64 array (others as float64) with `last` values on its last axis,
    finite (one summed pass, as `models._validation.pixel_vectors`)."""
    array = values if isinstance(values, np.ndarray) else np.asarray(values)
    if array.dtype != np.float32 and array.dtype != np.float64:
        if array.dtype.kind not in "iuf":
            raise InvalidInputError(f"{what} must be real numbers, got dtype {array.dtype}")
        array = array.astype(np.float64)
    if array.ndim == 0 or array.shape[-1] != last:
        raise ShapeError(
            f"{what} must have {last} values on the last axis, got shape {array.shape}"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        total = array.sum()
    if not np.isfinite(total) and not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise NonFiniteError(
            f"{what} contain NaN or inf (first at index {tuple(int(i) for i in bad)})"
        )
    return array


@functools.lru_cache(maxsize=32)
def _moment_matrix(domain: DirectionSet) -> Array:
    A = np.ascontiguousarray((domain.solid_angles[:, None] * domain.vectors).T)
    A.flags.writeable = False
    return A


def moment_operator(domain: DirectionSet) -> Array:
    """The (3, n) matrix A of a field's first moment ``M = sum_k Omega_k f(w_k) w_k``.

    ``M = A f`` approximates ``int f(w) w dw`` over the upper hemisphere. Composed with an
    estimator ``f = W v + b`` it gives ``M = (A W) v + A b``: a (3, m) map of pixel values.

    Parameters
    ----------
    domain : DirectionSet
        The incidence domain (n directions).

    Returns
    -------
    A : (3, n) ndarray
        ``A[:, k] = Omega_k w_k`` (read-only).

    Raises
    ------
    InvalidInputError
        If the domain is not a `DirectionSet`.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> domain = hemisphere(3)
    >>> A = moment_operator(domain)
    >>> f = np.maximum(domain.vectors[:, 2], 0.0)  # a white diffuser facing the camera
    >>> (A @ f / (2 * np.pi / 3)).round(3) + 0.0  # the moment 2 pi / 3 along +z
    array([0., 0., 1.])
    """
    return _moment_matrix(_domain(domain))


def _closed_form_moment(t: Array) -> tuple[Array, Array]:
    """The radial (towards n's azimuth) and z components of I(n) at tilt t (the module
    docstring's formula)."""
    along = (4.0 / 3.0) * ((np.pi - t) / 2.0 + np.sin(2.0 * t) / 4.0)
    across = -(2.0 / 3.0) * np.sin(t) ** 2
    return along * np.sin(t) + across * np.cos(t), along * np.cos(t) - across * np.sin(t)


def _calibrated_moment(domain: DirectionSet, t: Array) -> tuple[Array, Array]:
    """The radial and z components of the domain's moment of ``max(0, n . w)``, tilt t,
    averaged over azimuths."""
    phi = 2.0 * np.pi * (np.arange(_CALIBRATION_AZIMUTHS) + 0.5) / _CALIBRATION_AZIMUTHS
    s, c = np.sin(t)[:, None], np.cos(t)[:, None]
    n = np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), c), axis=-1)
    A = _moment_matrix(domain)
    M = np.maximum(n.reshape(-1, 3) @ domain.vectors.T, 0.0) @ A.T
    M = M.reshape(*n.shape)
    radial = (M[..., 0] * np.cos(phi) + M[..., 1] * np.sin(phi)).mean(axis=1)
    return radial, M[..., 2].mean(axis=1)


@functools.lru_cache(maxsize=32)
def _tilt_table(domain: DirectionSet) -> tuple[float, Array]:
    """(step, table (3, _TABLE_SIZE)): at ``r = tan(t'/2) = j step`` the rows hold
    ``cos t``, ``sin t / sin t'`` and ``1 / |I(t)|``."""
    t = np.linspace(0.0, np.pi / 2.0, _CALIBRATION_TILTS)
    radial, z = _calibrated_moment(domain, t)
    measured = np.arctan2(radial, z)
    if not (np.all(np.diff(measured) > 0.0) and np.all(radial[1:] > 0.0)):
        radial, z = _closed_form_moment(t)
        measured = np.arctan2(radial, z)
    r = np.tan(measured / 2.0)
    step = float(r[-1]) / (_TABLE_SIZE - 1)
    grid = np.arange(_TABLE_SIZE) * step
    ratio = np.empty_like(t)
    ratio[1:] = np.sin(t[1:]) / np.sin(measured[1:])
    ratio[0] = t[1] / measured[1]  # the limit dt/dt' at the zenith, to O(t^2)
    table = np.stack(
        [np.interp(grid, r, np.cos(t)), np.interp(grid, r, ratio),
         np.interp(grid, r, 1.0 / np.hypot(radial, z))]
    )  # fmt: skip
    table.flags.writeable = False
    return step, table


def normals_albedo_from_moments(
    moments: ArrayLike, domain: DirectionSet
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Unit normals and albedo from first moments of fields (`moment_operator`).

    The moment of a Lambertian field ``a max(0, n . w)`` on the upper hemisphere is
    ``a I(n)`` (module docstring): its azimuth is n's, its tilt t' a monotone function
    of n's tilt t. The tilt is mapped back through a table of ``tan(t'/2)`` and the
    albedo is ``|M| / |I(t)|``. A moment tilted beyond the table's end (at or below the
    horizon, e.g. a specular or noisy field) gets a normal on the horizon; a zero
    moment, or one pointing straight down, the normal +z and albedo ``|M| / |I(0)|``.

    Parameters
    ----------
    moments : (..., 3) array_like
        First moments ``M = A f``; float32 stays float32.
    domain : DirectionSet
        The domain the moments were taken on (its calibration table).

    Returns
    -------
    normals : (..., 3) ndarray
        Unit normals (z >= 0).
    albedo : (...) ndarray
        The albedo (rho of the Lambertian field; 1 for a white diffuser).

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        Moments not (..., 3), with NaN or inf, or not real; a domain that is not a
        `DirectionSet`.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> domain = hemisphere(3)
    >>> n = np.array([np.sin(0.6), 0.0, np.cos(0.6)])  # tilted 34 degrees towards +x
    >>> M = moment_operator(domain) @ (0.7 * np.maximum(domain.vectors @ n, 0.0))
    >>> normal, albedo = normals_albedo_from_moments(M, domain)
    >>> bool(np.allclose(normal, n, atol=1e-4)), round(float(albedo), 3)
    (True, 0.7)
    """
    step, table = _tilt_table(_domain(domain))
    M = _float_array(moments, 3, "moments")
    batch = M.shape[:-1]
    rows = M.reshape(-1, 3)
    dtype = rows.dtype
    base = np.ascontiguousarray(table.T, dtype=dtype)  # (_TABLE_SIZE, 3)
    slope = np.zeros_like(base)
    slope[:-1] = base[1:] - base[:-1]
    normals = np.empty((rows.shape[0], 3), dtype=dtype)
    albedo = np.empty(rows.shape[0], dtype=dtype)
    inv_step = dtype.type(1.0 / step)

    def run(begin: int) -> None:
        block = slice(begin, begin + _CORRECTION_BLOCK)
        _correct(rows[block], inv_step, base, slope, normals[block], albedo[block])

    starts = range(0, rows.shape[0], _CORRECTION_BLOCK)
    workers = min(default_workers(), len(starts))
    if workers <= 1 or rows.shape[0] < _PARALLEL_ROWS:
        for begin in starts:
            run(begin)
    else:  # NumPy's ufuncs release the GIL: the blocks run side by side
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, starts))
    return normals.reshape(*batch, 3), albedo.reshape(batch)


def _correct(
    M: NDArray[np.floating],
    inv_step: np.floating,
    base: NDArray[np.floating],
    slope: NDArray[np.floating],
    normals: NDArray[np.floating],
    albedo: NDArray[np.floating],
) -> None:
    """`normals_albedo_from_moments` on one cache-sized block of rows, into the outputs:
    every temporary is a 1-D block (the block stays in cache, memory traffic bounds the
    speed)."""
    x, y, z = M[:, 0], M[:, 1], M[:, 2]
    planar = np.sqrt(x * x + y * y)
    length = np.sqrt(planar * planar + z * z)
    # tan(t'/2), t' the moment's tilt; |M| + M_z > 0 unless M is zero or straight down
    position = planar / np.maximum(length + z, np.finfo(M.dtype).tiny)
    position *= inv_step
    np.minimum(position, _TABLE_SIZE - 1.0, out=position)
    index = position.astype(np.intp)
    position -= index
    # (B, 3): cos t, sin t / sin t' and 1 / |I(t)|, linear between the table's entries
    values = np.take(base, index, axis=0)
    values += position[:, None] * np.take(slope, index, axis=0)
    cos_t, ratio = values[:, 0], values[:, 1]
    flat = planar == 0.0
    scale = ratio / np.where(flat, 1.0, length)
    scale[flat] = 0.0
    cos_t[flat] = 1.0
    # interpolated sin and cos are unit to O(step^2) only: normalise
    inverse = 1.0 / np.sqrt((planar * scale) ** 2 + cos_t * cos_t)
    scale *= inverse
    normals[:, 0] = x * scale
    normals[:, 1] = y * scale
    np.multiply(cos_t, inverse, out=normals[:, 2])
    np.multiply(length, values[:, 2], out=albedo)


def normals_albedo(
    fields: ArrayLike, domain: DirectionSet
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Unit normals and albedo of reflectance fields: the moment, then its correction.

    ``normals_albedo_from_moments(fields @ A.T, domain)`` with A the `moment_operator`:
    exact (to the domain's quadrature) for Lambertian fields at any tilt, biased towards
    the mirror direction for specular ones (module docstring, `SPECULAR_BIAS`; use
    `ward_fit` for those).

    Parameters
    ----------
    fields : (..., n) array_like
        Reflectance fields ``f(w) = rho max(0, n . w)`` on the domain; float32 stays
        float32.
    domain : DirectionSet
        The incidence domain (n directions).

    Returns
    -------
    normals : (..., 3) ndarray
        Unit normals.
    albedo : (...) ndarray
        The albedo.

    Raises
    ------
    ShapeError
        If the fields do not hold n values on the last axis.
    NonFiniteError
        If a field holds NaN or inf.
    InvalidInputError
        If the domain is not a `DirectionSet` or the fields are not real numbers.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> n = [[0.0, 0.0, 1.0], [0.0, np.sin(1.2), np.cos(1.2)]]  # +z, 69 degrees to +y
    >>> f = reflectance_field("lambert", domain.vectors, n, rho_d=[0.5, 0.9])
    >>> normals, albedo = normals_albedo(f, domain)
    >>> (normals.round(3) + 0.0).tolist(), albedo.round(3).tolist()
    ([[0.0, 0.0, 1.0], [0.0, 0.932, 0.362]], [0.5, 0.9])
    """
    dom = _domain(domain)
    f = _float_array(fields, dom.n, "reflectance fields")
    A = _moment_matrix(dom).astype(f.dtype, copy=False)
    return normals_albedo_from_moments(f @ A.T, dom)


# --- Ward's fit ------------------------------------------------------------------------


def _tangent_frame(n: Array) -> tuple[Array, Array]:
    """Two unit vectors (P, 3) completing each normal to an orthonormal frame."""
    helper = np.where(np.abs(n[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(n, u)


def _ward_geometry(w: Array, n: Array, c: Array) -> tuple[Array, tuple[Array, Array]]:
    """``max(0, n . w)`` (P, n) and Ward's lobe geometry ``(tan^2 delta, 1 / (4 sqrt(cos_i
    cos_o)))`` (`models.reflectance.lobes`) for one camera, the visible rays' only (the
    others hold tan^2 = inf, so the lobe is 0 there).

    Faster than `models.reflectance.geometry.direction_geometry` for this case: with one
    camera, ``s = w + c`` depends on the direction only and ``n . s = cos_i + cos_o``, so
    ``tan^2 delta = (|s|^2 - (n . s)^2) / (n . s)^2`` costs one GEMM and a few passes;
    its rounding (``|s|^2`` to 1e-16) moves the exponent ``tan^2 / alpha^2`` by < 1e-9 for
    alpha >= 1e-3.
    """
    cos_i = n @ w.T
    cos_o = n @ c
    s2 = np.einsum("kj,kj->k", w + c, w + c)
    n_s = cos_i + cos_o[:, None]
    visible = (cos_i > GRAZING) & (cos_o[:, None] > GRAZING)
    with np.errstate(divide="ignore", invalid="ignore"):
        t2 = np.maximum(s2 - n_s * n_s, 0.0) / (n_s * n_s)
        weight = 0.25 / np.sqrt(cos_i * cos_o[:, None])
    t2 = np.where(visible, t2, np.inf)
    weight = np.where(visible, weight, 0.0)
    return np.where(visible, cos_i, 0.0), (t2, weight)


def _ward_basis(w: Array, n: Array, c: Array, log_alpha: Array) -> tuple[Array, Array, Array]:
    """The diffuse basis ``max(0, n . w)`` (P, n), the lobe times it and its derivative
    in ``log alpha`` (0 on rays that are not visible)."""
    cosine, geometry = _ward_geometry(w, n, c)
    lobe = WARD.lobe
    assert lobe is not None
    g, dg, _ = lobe.derivatives(geometry, [log_alpha[:, None]])
    return cosine, g * cosine, dg[0] * cosine


def _linear_terms(f: Array, omega: Array, b1: Array, b2: Array) -> tuple[Array, Array, Array]:
    """Non-negative least squares of f on (b1, b2) weighted by omega, per row: rho_d,
    rho_s and the weighted residual sum of squares."""
    wb1, wb2 = b1 * omega, b2 * omega
    g11 = np.einsum("pk,pk->p", wb1, b1)
    g12 = np.einsum("pk,pk->p", wb1, b2)
    g22 = np.einsum("pk,pk->p", wb2, b2)
    y1 = np.einsum("pk,pk->p", wb1, f)
    y2 = np.einsum("pk,pk->p", wb2, f)
    tiny = 1e-300
    det = g11 * g22 - g12 * g12
    with np.errstate(divide="ignore", invalid="ignore"):
        rd = (g22 * y1 - g12 * y2) / det
        rs = (g11 * y2 - g12 * y1) / det
        only_d = np.maximum(y1, 0.0) / np.maximum(g11, tiny)
        only_s = np.maximum(y2, 0.0) / np.maximum(g22, tiny)
    both = (rd >= 0.0) & (rs >= 0.0) & (np.abs(det) > 1e-12 * g11 * g22)
    # the better of the two one-term fits where the pair is not feasible
    res_d = -only_d * y1
    res_s = -only_s * y2
    # Ward's ranges [0, 1] (a lobe too sharp for the domain would otherwise take any
    # weight); the residual is the clipped pair's
    rho_d = np.minimum(np.where(both, rd, np.where(res_d <= res_s, only_d, 0.0)), 1.0)
    rho_s = np.minimum(np.where(both, rs, np.where(res_d <= res_s, 0.0, only_s)), 1.0)
    model = rho_d[:, None] * b1 + rho_s[:, None] * b2
    residual = np.einsum("pk,pk->p", omega * (f - model), f - model)
    return rho_d, rho_s, residual


def _grid_start(
    f: Array, w: Array, omega: Array, n: Array, c: Array, alpha_max: float
) -> tuple[Array, Array, Array, Array]:
    """The best alpha of `_FIT_ALPHAS` per row at normal n: rho_d, rho_s, log alpha and
    the residual."""
    P = f.shape[0]
    lobe = WARD.lobe
    assert lobe is not None
    cosine, geometry = _ward_geometry(w, n, c)
    best = (np.zeros(P), np.zeros(P), np.zeros(P), np.full(P, np.inf))
    for alpha in _FIT_ALPHAS[np.less_equal(_FIT_ALPHAS, alpha_max * (1 + 1e-12))]:
        log_alpha = np.full(P, math.log(alpha))
        b2 = lobe.value(geometry, [log_alpha[:, None]]) * cosine
        rho_d, rho_s, residual = _linear_terms(f, omega, cosine, b2)
        better = residual < best[3]
        best = tuple(
            np.where(better, new, old)
            for new, old in zip((rho_d, rho_s, log_alpha, residual), best, strict=True)
        )  # type: ignore[assignment]
    return best


def _ward_model(
    w: Array, n: Array, c: Array, rho_d: Array, rho_s: Array, log_alpha: Array
) -> Array:
    """The Ward field (P, n) of per-row parameters."""
    lobe = WARD.lobe
    assert lobe is not None
    cosine, geometry = _ward_geometry(w, n, c)
    g = lobe.value(geometry, [log_alpha[:, None]])
    return (rho_d[:, None] + rho_s[:, None] * g) * cosine


def _rotate(n: Array, u: Array, v: Array, du: Array, dv: Array) -> Array:
    moved = n + du[:, None] * u + dv[:, None] * v
    moved /= np.linalg.norm(moved, axis=1, keepdims=True)
    return moved


def _ward_fit_block(
    f: Array, domain: DirectionSet, c: Array, alpha_max: float, given: Array | None
) -> dict[str, Array]:
    """`ward_fit` on one block of rows."""
    P = f.shape[0]
    w, omega = domain.vectors, domain.solid_angles
    moment_normal = normals_albedo(f, domain)[0] if given is None else given
    # the half vector of the brightest direction: the normal a sharp lobe points to
    peak = w[np.argmax(f, axis=1)]
    half = peak + c
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    start = [(n0, _grid_start(f, w, omega, n0, c, alpha_max)) for n0 in (moment_normal, half)]
    pick = start[1][1][3] < start[0][1][3]
    n = np.where(pick[:, None], start[1][0], start[0][0])
    rho_d, rho_s, log_alpha, residual = (
        np.where(pick, b, a) for a, b in zip(start[0][1], start[1][1], strict=True)
    )
    damping = np.full(P, 1e-3)
    log_min, log_max = math.log(WARD.parameters[2].low), math.log(alpha_max)
    for _ in range(_FIT_ITERATIONS):
        u, v = _tangent_frame(n)
        b1, b2, db2 = _ward_basis(w, n, c, log_alpha)
        model = rho_d[:, None] * b1 + rho_s[:, None] * b2
        columns = [b1, b2, rho_s[:, None] * db2]
        for axis in (u, v):
            nudged = n + _NORMAL_STEP * axis
            nudged /= np.linalg.norm(nudged, axis=1, keepdims=True)
            shifted = _ward_model(w, nudged, c, rho_d, rho_s, log_alpha)
            columns.append((shifted - model) / _NORMAL_STEP)
        J = np.stack(columns, axis=1)  # (P, 5, n)
        JW = J * omega
        JTJ = np.einsum("pik,pjk->pij", JW, J)
        JTr = np.einsum("pik,pk->pi", JW, f - model)
        diag = np.einsum("pii->pi", JTJ)
        system = JTJ + (damping[:, None] * np.maximum(diag, 1e-300))[:, :, None] * np.eye(5)
        try:
            step = np.linalg.solve(system, JTr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        step = np.nan_to_num(step)
        trial_d = np.clip(rho_d + step[:, 0], 0.0, 1.0)
        trial_s = np.clip(rho_s + step[:, 1], 0.0, 1.0)
        trial_a = np.clip(log_alpha + step[:, 2], log_min, log_max)
        trial_n = _rotate(n, u, v, step[:, 3], step[:, 4])
        trial_n[:, 2] = np.maximum(trial_n[:, 2], 1e-6)
        trial_n /= np.linalg.norm(trial_n, axis=1, keepdims=True)
        trial_model = _ward_model(w, trial_n, c, trial_d, trial_s, trial_a)
        trial_res = np.einsum("pk,pk->p", omega * (f - trial_model), f - trial_model)
        better = trial_res < residual
        rho_d = np.where(better, trial_d, rho_d)
        rho_s = np.where(better, trial_s, rho_s)
        log_alpha = np.where(better, trial_a, log_alpha)
        n = np.where(better[:, None], trial_n, n)
        residual = np.where(better, trial_res, residual)
        damping = np.clip(np.where(better, damping / 3.0, damping * 4.0), 1e-9, 1e9)
    energy = np.einsum("pk,pk->p", omega * f, f)
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.where(energy > 0.0, np.sqrt(residual / energy), 0.0)
    return {
        "normals": n, "rho_d": rho_d, "rho_s": rho_s, "alpha": np.exp(log_alpha),
        "residual": relative,
    }  # fmt: skip


def ward_fit(
    fields: ArrayLike,
    domain: DirectionSet,
    camera: ArrayLike = (0.0, 0.0, 1.0),
    *,
    alpha_max: float = 1.0,
    normals: ArrayLike | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Isotropic Ward fitted to each field, with its normal.

    Minimises ``sum_k Omega_k (f(w_k) - (rho_d + rho_s g(w_k; n, c, alpha)) max(0,
    n . w_k))^2`` (Ward's lobe g as `models.reflectance.WARD`) over the normal n and
    Ward's parameters in their ranges: ``rho_d, rho_s`` in [0, 1], ``alpha`` in [1e-3,
    alpha_max]. Start: the better (smaller
    residual) of the moment's normal (`normals_albedo`) and the half vector of the
    field's brightest direction, each with the best alpha of a grid from 0.01 to 1 and
    non-negative least squares for ``rho_d, rho_s``; then Levenberg-Marquardt
    steps, a pixel's step kept only when it lowers its residual. Lobes narrower than the
    domain resolves (alpha below about half the spacing in radians) are fitted as what
    the samples show.

    Parameters
    ----------
    fields : (..., n) array_like
        Reflectance fields on the domain.
    domain : DirectionSet
        The incidence domain (n directions).
    camera : (3,) array_like, optional
        The unit direction towards the camera (default +z).
    alpha_max : float, optional
        The largest alpha fitted, in [0.01, 1] (default Ward's whole range). A domain
        that covers a cap only (a rig's lights within 45 degrees of the camera) cannot
        tell a broad lobe from the diffuse term: a bound such as OpenLIME's 0.5 keeps
        the fit from trading one for the other.
    normals : (..., 3) array_like, optional
        Starting normals, one per field, tried instead of the moment's (e.g. a robust
        Lambertian fit's).

    Returns
    -------
    dict of str to ndarray
        ``normals`` (..., 3), ``rho_d``, ``rho_s``, ``alpha`` and ``residual`` (...): the
        fit's RMS residual relative to the field's (0 for a zero field), float64.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        As `normals_albedo`; a camera that is not one unit vector with z > 0.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> n = [0.0, np.sin(0.4), np.cos(0.4)]
    >>> f = reflectance_field("ward", domain.vectors, n, rho_d=0.4, rho_s=0.3, alpha=0.2)
    >>> fit = ward_fit(f, domain)
    >>> [round(float(fit[k]), 3) for k in ("rho_d", "rho_s", "alpha")]
    [0.4, 0.3, 0.2]
    >>> bool(np.allclose(fit["normals"], n, atol=1e-4))
    True
    """
    dom = _domain(domain)
    f = np.asarray(_float_array(fields, dom.n, "reflectance fields"), dtype=np.float64)
    c = unit_vectors(camera, "the camera direction")
    if c.shape != (3,) or c[2] <= 0.0:
        raise InvalidInputError(f"the camera must be one unit vector with z > 0, got {c.tolist()}")
    limit = float(alpha_max) if isinstance(alpha_max, int | float) else math.nan
    if not 0.01 <= limit <= WARD.parameters[2].high:
        raise InvalidInputError(f"alpha_max must lie in [0.01, 1], got {alpha_max!r}")
    batch = f.shape[:-1]
    rows = f.reshape(-1, dom.n)
    starts = None
    if normals is not None:
        starts = unit_vectors(normals, "starting normals")
        if starts.shape != (*batch, 3):
            raise ShapeError(f"starting normals must be {(*batch, 3)}, got {starts.shape}")
        starts = starts.reshape(-1, 3)
    out: dict[str, Any] = {}
    step = max(1, _FIT_BLOCK_VALUES // dom.n)
    for start in range(0, rows.shape[0], step):
        block = slice(start, start + step)
        given = None if starts is None else starts[block]
        part = _ward_fit_block(rows[block], dom, c, limit, given)
        for key, value in part.items():
            out.setdefault(key, []).append(value)
    result = {k: np.concatenate(v) if v else np.empty((0,)) for k, v in out.items()}
    if not rows.shape[0]:
        result = {k: np.empty((0, 3) if k == "normals" else (0,)) for k in
                  ("normals", "rho_d", "rho_s", "alpha", "residual")}  # fmt: skip
    return {
        k: v.reshape(*batch, 3) if k == "normals" else v.reshape(batch) for k, v in result.items()
    }


def ward_maps(
    fields: ArrayLike,
    domain: DirectionSet,
    camera: ArrayLike = (0.0, 0.0, 1.0),
    *,
    alpha_limits: tuple[float, float] = OPENLIME_ALPHA_LIMITS,
) -> dict[str, NDArray[np.float64]]:
    """OpenLIME's ``kd, ks, gloss`` maps of isotropic Ward fitted to each field.

    `ward_fit`'s ``rho_d, rho_s, alpha`` through `models.reflectance.ward_to_rti`:
    ``kd = rho_d``, ``ks = rho_s`` and gloss linear in ``alpha^(1/4)`` between the
    viewer's alpha limits (0 the roughest, 1 the sharpest; alphas beyond them clipped).

    Parameters
    ----------
    fields : (..., n) array_like
        Reflectance fields on the domain.
    domain : DirectionSet
        The incidence domain (n directions).
    camera : (3,) array_like, optional
        The unit direction towards the camera (default +z).
    alpha_limits : (2,) tuple of float, optional
        OpenLIME's ``alphaLimits`` (sharpest, roughest).

    Returns
    -------
    dict of str to ndarray
        ``kd``, ``ks`` and ``gloss``, each (...).

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        As `ward_fit`.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> f = reflectance_field("ward", domain.vectors, rho_d=0.2, rho_s=0.5, alpha=0.1)
    >>> {k: round(float(v), 3) for k, v in ward_maps(f, domain).items()}
    {'kd': 0.2, 'ks': 0.5, 'gloss': 0.531}
    """
    fit = ward_fit(fields, domain, camera)
    kd, ks, gloss = ward_to_rti(fit["rho_d"], fit["rho_s"], fit["alpha"], alpha_limits)
    return {"kd": kd, "ks": ks, "gloss": gloss}
