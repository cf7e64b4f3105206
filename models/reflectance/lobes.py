"""Specular lobes g(theta; q) of the two-term families rho = c_d + c_s g, and their
derivatives: `Lobe` (one formula per family, used to evaluate and to fit).

Ward (isotropic, in plane), Cook-Torrance (Beckmann distribution, V-cavity masking) and
GGX (Trowbridge-Reitz distribution, height-correlated Smith masking); each lobe gives
its per-angle geometry, its value and its first and second derivatives with respect to
the lobe coordinates (log widths), which `models.model_fit` uses, and `Lobe.add_rows`, the
lobe's family over many materials and rays in one compiled loop (the value functions are
`numba.extending.register_jitable`: the same formula runs on arrays in NumPy and on one
ray at a time there, so it has one home).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable
from numpy.typing import ArrayLike

from models._jit import cached_njit
from models.reflectance.family import Array
from models.reflectance.geometry import DirectionGeometry

__all__ = ["Lobe"]


Geometry = tuple[Array, ...]
"""Per-angle constants of a lobe (`Lobe.geometry`): arrays that broadcast together."""


@dataclass(frozen=True, eq=False)
class Lobe:
    """The specular lobe ``g`` of a two-term family ``rho = rho_d + rho_s g(theta; q)``.

    Written once, with its analytic derivatives, so that evaluating a family and fitting
    it (`models.model_fit`) use the same formula. The lobe is a function of the shape
    parameters in *lobe coordinates* ``q``: the natural logarithm of a lobe width (Ward's
    ``alpha``, Cook-Torrance's ``m``, GGX's ``alpha``: positive scales, fitted in log), the
    parameter itself otherwise (a Fresnel ``f0``).

    Attributes
    ----------
    shapes : tuple of str
        The shape parameters' names, in the family's order (after ``rho_d, rho_s``).
    log : tuple of bool
        Per shape parameter, whether its coordinate is its logarithm.
    geometry : callable
        ``geometry(theta, view) -> Geometry``: the per-angle constants (arrays of the
        broadcast shape of `theta` and `view`, radians), computed once per set of rays.
    value : callable
        ``value(geometry, q) -> g``: ``q`` a sequence of Q_s coordinate arrays (e.g. a
        (Q_s, P, 1) ndarray) that broadcast against the geometry; ``g`` of the broadcast
        shape ``S``.
    derivatives : callable
        ``derivatives(geometry, q) -> (g, dg, d2g)``: ``g`` (S), ``dg`` (Q_s, *S) the
        first and ``d2g`` (Q_s, Q_s, *S) the second derivatives with respect to ``q``.
    directional_geometry : callable
        ``directional_geometry(DirectionGeometry) -> Geometry``: the same per-ray
        constants from the angles of 3-D rays (a light, a normal and a camera, see
        `models.reflectance.geometry`), so that `value` and `derivatives` hold on the
        hemisphere as they are; in the plane it agrees with `geometry` to rounding.
    rows : callable
        ``rows(out, scale, geometry, rho_d, rho_s, q)``: the compiled loop of `add_rows`
        (one per lobe: its `value` on one ray at a time).

    Examples
    --------
    >>> from models.reflectance import GGX
    >>> import math
    >>> lobe = GGX.lobe
    >>> q = lobe.coordinates({'alpha': 0.2, 'f0': 0.04})
    >>> g, dg, d2g = lobe.derivatives(lobe.geometry(np.radians([45.0]), math.radians(45.0)), q)
    >>> g.round(6), dg.shape, d2g.shape
    (array([0.515654]), (2, 1), (2, 2, 1))
    """

    shapes: tuple[str, ...]
    log: tuple[bool, ...]
    geometry: Callable[[Array, Array | float], Geometry]
    value: Callable[[Geometry, Sequence[Array]], Array]
    derivatives: Callable[[Geometry, Sequence[Array]], tuple[Array, Array, Array]]
    directional_geometry: Callable[[DirectionGeometry], Geometry]
    rows: Callable[..., None]

    def coordinates(self, params: Mapping[str, ArrayLike]) -> list[Array]:
        """The lobe coordinates ``q`` of natural shape-parameter values.

        Parameters
        ----------
        params : mapping of str to array_like
            At least the shape parameters, by name (positive for a log coordinate).

        Returns
        -------
        q : list of Q_s ndarrays
            ``log(value)`` or ``value`` per shape parameter, in `shapes` order.
        """
        q = []
        for name, log in zip(self.shapes, self.log, strict=True):
            values = np.asarray(params[name], dtype=np.float64)
            q.append(np.log(values) if log else values)
        return q

    def add_rows(
        self,
        out: Array,
        scale: Array,
        geometry: Geometry,
        rho_d: Array,
        rho_s: Array,
        q: Sequence[Array],
    ) -> None:
        """Add ``(rho_d + rho_s g) scale`` of N materials on the rays of K normals to `out`.

        Parameters
        ----------
        out : (N, K, n) ndarray
            C-contiguous float64, added to in place: ``out[i, k, j] += (rho_d[i] +
            rho_s[i] g(geometry[:, k, j]; q[:, i])) scale[k, j]``.
        scale : (K, n) array_like
            A weight per ray: 1 or 0 where the ray is visible or not (the luminance
            factors), or the visible rays' cosine ``max(0, n . w)`` (the fields).
        geometry : tuple of arrays broadcasting to (K, n)
            `directional_geometry` of the rays; finite everywhere (a hidden ray's holds
            normal-incidence values, `models.reflectance.geometry`).
        rho_d, rho_s : (N,) array_like
            The materials' albedos.
        q : sequence of (N,) array_like
            The materials' lobe coordinates (`coordinates`).

        Examples
        --------
        >>> from models.reflectance import WARD
        >>> from models.reflectance.geometry import direction_geometry
        >>> w = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
        >>> rays = direction_geometry(w, np.array([[[0.0, 0.0, 1.0]]]), np.array([[0.0, 0.0, 1.0]]))
        >>> out = np.zeros((1, 1, 2))
        >>> WARD.lobe.add_rows(out, np.ones((1, 2)), WARD.lobe.directional_geometry(rays),
        ...                    np.array([0.3]), np.array([0.2]), [np.log([0.15])])
        >>> out.round(4)  # WARD.evaluate_directions(w, rho_d=0.3, rho_s=0.2, alpha=0.15)
        array([[[2.5222, 0.3178]]])
        """
        if out.ndim != 3 or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous (N, K, n) float64 array")
        rays = out.shape[1:]

        def each(values: ArrayLike, shape: tuple[int, ...]) -> Array:
            return np.ascontiguousarray(np.broadcast_to(np.asarray(values, np.float64), shape))

        self.rows(
            out,
            each(scale, rays),
            tuple(each(g, rays) for g in geometry),
            each(rho_d, out.shape[:1]),
            each(rho_s, out.shape[:1]),
            tuple(each(x, out.shape[:1]) for x in q),
        )


def _two_term_kernel(lobe: Lobe) -> Callable[..., Array]:
    """The evaluator ``rho = rho_d + rho_s g(theta; q)`` of a family with this lobe."""

    def kernel(theta: Array, view: Array, rho_d: Array, rho_s: Array, **shapes: Array) -> Array:
        g = lobe.value(lobe.geometry(theta, view), lobe.coordinates(shapes))
        return rho_d + rho_s * g

    return kernel


def _two_term_directional_kernel(lobe: Lobe) -> Callable[..., Array]:
    """The 3-D evaluator ``rho = rho_d + rho_s g`` of a family with this lobe, on the rays
    of a `DirectionGeometry`."""

    def kernel(geometry: DirectionGeometry, rho_d: Array, rho_s: Array, **shapes: Array) -> Array:
        g = lobe.value(lobe.directional_geometry(geometry), lobe.coordinates(shapes))
        return rho_d + rho_s * g

    return kernel


_EXPONENT_CAP = 600.0
"""Exponents of the Gaussian lobes are capped here: exp(-600) ~ 1e-261 is zero for every
purpose (times the lobe's 1 / (4 alpha^2) <= 2.5e5 it stays below 1e-250), and capping
keeps exp and the products after it out of the slow underflow and subnormal paths (an
exp that underflows costs ten times a normal one on the fitting's hot path)."""


@register_jitable
def _gaussian(t2: Array, log_width: Array) -> tuple[Array, Array, Array]:
    """z = tan^2(delta) / width^2 (capped), exp(-z) and 1 / width^2."""
    inv_width2 = np.exp(-2.0 * log_width)
    z = np.minimum(t2 * inv_width2, _EXPONENT_CAP)
    return z, np.exp(-z), inv_width2


def _ward_geometry(theta: Array, view: Array | float) -> Geometry:
    """Ward: ``tan^2 delta`` and ``1 / (4 sqrt(cos theta cos view))``."""
    t2 = np.tan(0.5 * (theta - view)) ** 2
    return (t2, _ward_weight(np.cos(theta), np.cos(view)))


def _ward_weight(cos_i: Array, cos_o: Array) -> Array:
    """Ward's ``1 / (4 sqrt(cos theta cos view))``."""
    return 0.25 / np.sqrt(cos_i * cos_o)


def _ward_directional_geometry(geometry: DirectionGeometry) -> Geometry:
    """Ward's geometry on 3-D rays: ``tan^2`` of the half vector's angle, the weight."""
    return (geometry.tan2_h, _ward_weight(geometry.cos_i, geometry.cos_o))


@register_jitable
def _ward_lobe(geometry: Geometry, q: Sequence[Array]) -> Array:
    """Isotropic Ward's lobe, in plane (Ward 1992, eq. 5a; docs/method.md, 'The Ward model').

    ``g = exp(-tan^2 delta / alpha^2) / (4 alpha^2 sqrt(cos theta cos view))`` with
    ``delta = (theta - view) / 2`` the half vector's angle from the normal and
    ``q = (log alpha,)``. Ward's ``f_r`` times pi: the ``1/pi`` of the diffuse and
    specular terms cancels.
    """
    t2, w = geometry
    _, gauss, inv_a2 = _gaussian(t2, q[0])
    return gauss * (w * inv_a2)


def _ward_lobe_derivatives(geometry: Geometry, q: Sequence[Array]) -> tuple[Array, Array, Array]:
    """Ward's lobe and its derivatives in ``u = log alpha``.

    ``g = w e^{-2u} exp(-z)``, ``z = tan^2(delta) e^{-2u}``, ``dz/du = -2 z``, so
    ``dg/du = g (2 z - 2)`` and ``d2g/du2 = g ((2 z - 2)^2 - 4 z)``.
    """
    t2, w = geometry
    z, gauss, inv_a2 = _gaussian(t2, q[0])
    g = gauss * (w * inv_a2)
    slope = 2.0 * z - 2.0
    dg = g * slope
    d2g = dg * slope - 4.0 * g * z
    return g, dg[None], d2g[None, None]


def _cook_torrance_geometry(theta: Array, view: Array | float) -> Geometry:
    """Cook-Torrance: ``tan^2 delta``, ``G / (4 cos^4 delta cos theta cos view)`` and
    ``(1 - cos beta)^5`` (Torrance-Sparrow G and Schlick's term depend on the ray only)."""
    delta = 0.5 * (theta - view)
    cos_i, cos_o, cos_h = np.cos(theta), np.cos(view), np.cos(delta)
    cos_b = np.cos(0.5 * (theta + view))
    return _cook_torrance_factors(np.tan(delta) ** 2, cos_i, cos_o, cos_h, cos_b)


def _cook_torrance_factors(
    t2: Array, cos_i: Array, cos_o: Array, cos_h: Array, cos_b: Array
) -> Geometry:
    """Cook-Torrance's geometry from the ray's angles (in the plane or in 3-D)."""
    G = np.minimum(1.0, 2.0 * cos_h * np.minimum(cos_i, cos_o) / cos_b)
    geo = G / (4.0 * cos_h**4 * cos_i * cos_o)
    c5 = (1.0 - cos_b) ** 5
    return (t2, geo, c5)


def _cook_torrance_directional_geometry(geometry: DirectionGeometry) -> Geometry:
    """Cook-Torrance's geometry on 3-D rays."""
    g = geometry
    return _cook_torrance_factors(g.tan2_h, g.cos_i, g.cos_o, g.cos_h, g.cos_b)


@register_jitable
def _cook_torrance_lobe(geometry: Geometry, q: Sequence[Array]) -> Array:
    """Cook-Torrance's lobe: Beckmann D, Schlick F and Torrance-Sparrow G.

    ``f_r = rho_d / pi + rho_s D F G / (4 cos theta cos view)`` (the normalised
    microfacet form of Walter et al. 2007, eq. 20), so

    ``g = exp(-tan^2 delta / m^2) F G / (4 m^2 cos^4 delta cos theta cos view)``,
    ``q = (log m, f0)``:

    - Beckmann (Cook and Torrance 1982): ``D = exp(-tan^2 delta / m^2) / (pi m^2 cos^4 delta)``,
      ``m`` the RMS microfacet slope, ``delta = (theta - view) / 2``.
    - Schlick (1994): ``F = f0 + (1 - f0) (1 - cos beta)^5``, ``beta = (theta + view) / 2``
      the angle between the light (or camera) and the half vector, ``f0`` the normal
      incidence reflectance.
    - Torrance-Sparrow (Cook and Torrance 1982, eq. 4):
      ``G = min(1, 2 cos delta cos view / cos beta, 2 cos delta cos theta / cos beta)``.

    Its specular peak at ``theta = view`` is ``F / (4 m^2 cos^2 view)``.
    """
    t2, geo, c5 = geometry
    _, gauss, inv_m2 = _gaussian(t2, q[0])
    return gauss * (inv_m2 * geo) * (c5 + q[1] * (1.0 - c5))


def _cook_torrance_lobe_derivatives(
    geometry: Geometry, q: Sequence[Array]
) -> tuple[Array, Array, Array]:
    """Cook-Torrance's lobe and its derivatives in ``(u, f0) = (log m, f0)``.

    ``u`` enters as in Ward's lobe (``dg/du = g (2 z - 2)``, ``z = tan^2(delta) / m^2``);
    ``g`` is linear in ``f0``: ``dg/df0 = D' G (1 - c5) / (4 ...)``, ``d2g/df0^2 = 0``.
    """
    t2, geo, c5 = geometry
    z, gauss, inv_m2 = _gaussian(t2, q[0])
    beckmann = gauss * (inv_m2 * geo)
    fresnel_slope = beckmann * (1.0 - c5)  # dg/d f0
    g = beckmann * c5 + fresnel_slope * q[1]
    slope = 2.0 * z - 2.0
    dg = np.empty((2, *g.shape))
    dg[0] = g * slope
    dg[1] = fresnel_slope
    d2g = np.empty((2, 2, *g.shape))
    d2g[0, 0] = g * (slope * slope - 4.0 * z)
    d2g[0, 1] = d2g[1, 0] = fresnel_slope * slope
    d2g[1, 1] = 0.0
    return g, dg, d2g


def _ggx_geometry(theta: Array, view: Array | float) -> Geometry:
    """GGX: ``tan^2 delta``, ``1 / (4 cos^4 delta cos theta cos view)``, ``(1 - cos beta)^5``,
    ``tan^2 theta`` and ``tan^2 view``."""
    delta = 0.5 * (theta - view)
    cos_i, cos_o, cos_h = np.cos(theta), np.cos(view), np.cos(delta)
    cos_b = np.cos(0.5 * (theta + view))
    t2 = np.tan(delta) ** 2
    return _ggx_factors(t2, cos_i, cos_o, cos_h, cos_b, np.tan(theta) ** 2, np.tan(view) ** 2)


def _ggx_factors(
    t2: Array, cos_i: Array, cos_o: Array, cos_h: Array, cos_b: Array, tan2_i: Array, tan2_o: Array
) -> Geometry:
    """The GGX geometry from the ray's angles (in the plane or in 3-D)."""
    geo = 1.0 / (4.0 * cos_h**4 * cos_i * cos_o)
    c5 = (1.0 - cos_b) ** 5
    return (t2, geo, c5, tan2_i, tan2_o)


def _ggx_directional_geometry(geometry: DirectionGeometry) -> Geometry:
    """The GGX geometry on 3-D rays."""
    g = geometry
    return _ggx_factors(g.tan2_h, g.cos_i, g.cos_o, g.cos_h, g.cos_b, g.tan2_i, g.tan2_o)


@register_jitable
def _smith_lambda(y: Array) -> tuple[Array, Array]:
    """Smith's Lambda for GGX, ``(sqrt(1 + y) - 1) / 2`` with ``y = alpha^2 tan^2``, in the
    form without cancellation, and ``R = sqrt(1 + y)``."""
    R = np.sqrt(1.0 + y)
    return y / (2.0 * (1.0 + R)), R


@register_jitable
def _ggx_parts(geometry: Geometry, q: Sequence[Array]) -> tuple[Array, ...]:
    """The factors of the GGX lobe: ``s = alpha^2``, ``D'``, ``Sigma = 1 + Lambda_i +
    Lambda_o``, the Fresnel slope ``1 - c5`` and ``F``."""
    t2, _, c5, tan2_i, tan2_o = geometry
    s = np.exp(2.0 * q[0])
    D = s / (s + t2) ** 2
    lambda_i, _ = _smith_lambda(s * tan2_i)
    lambda_o, _ = _smith_lambda(s * tan2_o)
    return s, D, 1.0 + lambda_i + lambda_o, c5 + q[1] * (1.0 - c5)


@register_jitable
def _ggx_lobe(geometry: Geometry, q: Sequence[Array]) -> Array:
    """The GGX lobe: Trowbridge-Reitz D, height-correlated Smith G, Schlick F.

    ``f_r = rho_d / pi + rho_s D F G / (4 cos theta cos view)`` (Walter et al. 2007,
    eqs. 20, 33), so with ``q = (log alpha, f0)``

    ``g = pi D F G / (4 cos theta cos view)
        = alpha^2 F G / ((alpha^2 + tan^2 delta)^2 4 cos^4 delta cos theta cos view)``:

    - Trowbridge-Reitz (GGX): ``D = alpha^2 / (pi cos^4 delta (alpha^2 + tan^2 delta)^2)``,
      ``alpha`` the roughness, ``delta = (theta - view) / 2``; its projected area
      integrates to 1 over the hemisphere of facet normals.
    - Height-correlated Smith (Heitz 2014, eq. 99):
      ``G = 1 / (1 + Lambda(theta) + Lambda(view))``,
      ``Lambda(x) = (sqrt(1 + alpha^2 tan^2 x) - 1) / 2``.
    - Schlick: ``F = f0 + (1 - f0) (1 - cos beta)^5``, ``beta = (theta + view) / 2``.

    Its specular peak at ``theta = view`` is
    ``F / (4 alpha^2 cos^2 view sqrt(1 + alpha^2 tan^2 view))``.
    """
    geo = geometry[1]
    _, D, Sigma, F = _ggx_parts(geometry, q)
    return D * geo * F / Sigma


def _ggx_lobe_derivatives(geometry: Geometry, q: Sequence[Array]) -> tuple[Array, Array, Array]:
    """The GGX lobe and its derivatives in ``(u, f0) = (log alpha, f0)``.

    With ``s = alpha^2 = e^{2u}``, ``l = log g``:

    - ``log D' = log s - 2 log(s + tan^2 delta)``: with ``r = s / (s + tan^2 delta)``,
      ``d/du = 2 - 4 r`` and ``d2/du2 = -8 r (1 - r)``.
    - ``log G = -log Sigma``, ``Sigma = 1 + Lambda_i + Lambda_o``; with
      ``y = s tan^2 x`` and ``R = sqrt(1 + y)``, ``dLambda/du = y / (2 R)`` and
      ``d2Lambda/du2 = y / R - y^2 / (2 R^3)``, so ``d/du = -Sigma' / Sigma`` and
      ``d2/du2 = -Sigma'' / Sigma + (Sigma' / Sigma)^2``.

    Then ``dg/du = g l'``, ``d2g/du2 = g (l'^2 + l'')``; ``g`` is linear in ``f0``.
    """
    t2, geo, c5, tan2_i, tan2_o = geometry
    s = np.exp(2.0 * q[0])
    r = s / (s + t2)
    D = r / (s + t2)
    first = 2.0 - 4.0 * r
    second = -8.0 * r * (1.0 - r)
    sigma, sigma_1, sigma_2 = 1.0, 0.0, 0.0
    for tan2 in (tan2_i, tan2_o):
        y = s * tan2
        lam, R = _smith_lambda(y)
        sigma = sigma + lam
        sigma_1 = sigma_1 + y / (2.0 * R)
        sigma_2 = sigma_2 + y / R - y * y / (2.0 * R**3)
    ratio = sigma_1 / sigma
    first = first - ratio
    second = second - sigma_2 / sigma + ratio * ratio
    fresnel_slope = D * geo * (1.0 - c5) / sigma  # dg/d f0
    g = D * geo * c5 / sigma + fresnel_slope * q[1]
    dg = np.empty((2, *g.shape))
    dg[0] = g * first
    dg[1] = fresnel_slope
    d2g = np.empty((2, 2, *g.shape))
    d2g[0, 0] = g * (first * first + second)
    d2g[0, 1] = d2g[1, 0] = fresnel_slope * first
    d2g[1, 1] = 0.0
    return g, dg, d2g


# The compiled loops of Lobe.add_rows. In this module so that numba's cache, keyed on
# this file, is rebuilt whenever a lobe's formula changes. error_model="numpy": a
# division by zero gives inf as NumPy's does (and lets the loop be vectorised).


@cached_njit(error_model="numpy", nogil=True)
def _ward_rows(
    out: Array, scale: Array, geometry: Geometry, rho_d: Array, rho_s: Array, q: Geometry
) -> None:
    t2, weight = geometry
    for i in range(out.shape[0]):
        qi = (q[0][i],)
        for k in range(out.shape[1]):
            for j in range(out.shape[2]):
                g = _ward_lobe((t2[k, j], weight[k, j]), qi)
                out[i, k, j] += (rho_d[i] + rho_s[i] * g) * scale[k, j]


@cached_njit(error_model="numpy", nogil=True)
def _cook_torrance_rows(
    out: Array, scale: Array, geometry: Geometry, rho_d: Array, rho_s: Array, q: Geometry
) -> None:
    t2, geo, c5 = geometry
    for i in range(out.shape[0]):
        qi = (q[0][i], q[1][i])
        for k in range(out.shape[1]):
            for j in range(out.shape[2]):
                g = _cook_torrance_lobe((t2[k, j], geo[k, j], c5[k, j]), qi)
                out[i, k, j] += (rho_d[i] + rho_s[i] * g) * scale[k, j]


@cached_njit(error_model="numpy", nogil=True)
def _ggx_rows(
    out: Array, scale: Array, geometry: Geometry, rho_d: Array, rho_s: Array, q: Geometry
) -> None:
    t2, geo, c5, tan2_i, tan2_o = geometry
    for i in range(out.shape[0]):
        qi = (q[0][i], q[1][i])
        for k in range(out.shape[1]):
            for j in range(out.shape[2]):
                ray = (t2[k, j], geo[k, j], c5[k, j], tan2_i[k, j], tan2_o[k, j])
                g = _ggx_lobe(ray, qi)
                out[i, k, j] += (rho_d[i] + rho_s[i] * g) * scale[k, j]


_WARD_LOBE = Lobe(
    shapes=("alpha",),
    log=(True,),
    geometry=_ward_geometry,
    value=_ward_lobe,
    derivatives=_ward_lobe_derivatives,
    directional_geometry=_ward_directional_geometry,
    rows=_ward_rows,
)
_COOK_TORRANCE_LOBE = Lobe(
    shapes=("m", "f0"),
    log=(True, False),
    geometry=_cook_torrance_geometry,
    value=_cook_torrance_lobe,
    derivatives=_cook_torrance_lobe_derivatives,
    directional_geometry=_cook_torrance_directional_geometry,
    rows=_cook_torrance_rows,
)
_GGX_LOBE = Lobe(
    shapes=("alpha", "f0"),
    log=(True, False),
    geometry=_ggx_geometry,
    value=_ggx_lobe,
    derivatives=_ggx_lobe_derivatives,
    directional_geometry=_ggx_directional_geometry,
    rows=_ggx_rows,
)
