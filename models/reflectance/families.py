"""The shipped reflectance families (`FAMILIES`, `get_family`): Lambert, Ward,
Cook-Torrance, GGX, Blinn-Phong and Oren-Nayar, as `ReflectanceFamily` values.
"""

from __future__ import annotations

import numpy as np

from models.errors import UnknownNameError
from models.reflectance.family import _HALF_PI, Array, Parameter, ReflectanceFamily
from models.reflectance.geometry import DirectionGeometry
from models.reflectance.lobes import (
    _COOK_TORRANCE_LOBE,
    _GGX_LOBE,
    _WARD_LOBE,
    _two_term_directional_kernel,
    _two_term_kernel,
)

__all__ = [
    "BLINN_PHONG",
    "COOK_TORRANCE",
    "FAMILIES",
    "GGX",
    "LAMBERT",
    "OREN_NAYAR",
    "WARD",
    "get_family",
]


def _lambert(theta: Array, view: Array, rho_d: Array) -> Array:
    """Lambert: ``rho = rho_d`` (a perfect diffuser scaled by its albedo)."""
    return np.asarray(rho_d, dtype=np.float64)


def _lambert_directional(geometry: DirectionGeometry, rho_d: Array) -> Array:
    """Lambert on 3-D rays: ``rho = rho_d``."""
    return np.asarray(rho_d, dtype=np.float64)


def _blinn_phong(theta: Array, view: Array, rho_d: Array, rho_s: Array, shininess: Array) -> Array:
    """Normalised Blinn-Phong (Blinn 1977; normalisation: Real-Time Rendering, eq. 7.49).

    ``f_r = rho_d / pi + rho_s (n + 8) / (8 pi) cos^n delta`` with ``n`` the shininess and
    ``delta = (theta - view) / 2``, so ``rho = rho_d + rho_s (n + 8) / 8 cos^n delta``.

    The ``(n + 8) / (8 pi)`` factor is Real-Time Rendering's approximation of the factor
    that keeps the specular lobe's directional albedo near ``rho_s`` whatever the
    shininess, so ``rho_d + rho_s <= 1`` keeps the model roughly energy conserving (the
    plain ``cos^n`` lobe instead loses energy as ``n`` grows); ``n = 0`` gives a diffuse
    ``rho_s``. It depends on the half vector only, so it is reciprocal.
    """
    return _blinn_phong_lobe(np.cos(0.5 * (theta - view)), rho_d, rho_s, shininess)


def _blinn_phong_lobe(cos_h: Array, rho_d: Array, rho_s: Array, shininess: Array) -> Array:
    """Blinn-Phong's ``rho`` from the cosine of the half vector's angle."""
    return rho_d + rho_s * (shininess + 8.0) / 8.0 * cos_h**shininess


def _blinn_phong_directional(
    geometry: DirectionGeometry, rho_d: Array, rho_s: Array, shininess: Array
) -> Array:
    """Blinn-Phong on 3-D rays: ``cos delta = n . h``."""
    return _blinn_phong_lobe(geometry.cos_h, rho_d, rho_s, shininess)


def _oren_nayar(theta: Array, view: Array, rho_d: Array, sigma: Array) -> Array:
    """The qualitative Oren-Nayar model (Oren and Nayar 1994, eq. 30).

    ``rho = rho_d (A + B max(0, cos(phi_r - phi_i)) sin a tan b)`` with
    ``A = 1 - 0.5 sigma^2 / (sigma^2 + 0.33)``, ``B = 0.45 sigma^2 / (sigma^2 + 0.09)``,
    ``a = max(|theta|, |view|)``, ``b = min(|theta|, |view|)``, ``sigma`` the standard
    deviation of the facet slope angle in radians.

    In the plane the azimuth difference is 0 when the light is on the camera's side
    (``theta`` and ``view`` of opposite signs: backscatter, brightened) and pi when it is
    on the other side (``cos = -1``: the term vanishes). When either angle is 0 the
    azimuth is undefined but ``tan b = 0``. ``sigma = 0`` is Lambert.
    """
    abs_i = np.abs(theta)
    abs_o = np.abs(view)
    a = np.maximum(abs_i, abs_o)
    b = np.minimum(abs_i, abs_o)
    cos_phi = -np.sign(theta) * np.sign(view)
    A, B = _oren_nayar_weights(sigma)
    return rho_d * (A + B * np.maximum(cos_phi, 0.0) * np.sin(a) * np.tan(b))


def _oren_nayar_weights(sigma: Array) -> tuple[Array, Array]:
    """Oren-Nayar's ``A`` and ``B`` of the facet slope deviation ``sigma``."""
    sigma2 = sigma * sigma
    A = 1.0 - 0.5 * sigma2 / (sigma2 + 0.33)
    B = 0.45 * sigma2 / (sigma2 + 0.09)
    return A, B


def _oren_nayar_directional(geometry: DirectionGeometry, rho_d: Array, sigma: Array) -> Array:
    """Oren-Nayar on 3-D rays.

    ``max(0, cos(phi_r - phi_i)) sin a tan b = max(0, t) / max(cos theta_i, cos theta_o)``
    with ``t = sin theta_i sin theta_o cos(phi_r - phi_i)`` the dot product of the
    light's and the camera's projections on the tangent plane (`DirectionGeometry`'s
    ``tangent_dot``): ``sin a sin b = sin theta_i sin theta_o`` and ``b``, the smaller
    angle, has the larger cosine. No azimuth is needed, so none is undefined.
    """
    A, B = _oren_nayar_weights(sigma)
    cos_b = np.maximum(geometry.cos_i, geometry.cos_o)
    return rho_d * (A + B * np.maximum(geometry.tangent_dot, 0.0) / cos_b)


_RHO_D = Parameter("rho_d", 0.0, 1.0, "diffuse albedo (luminance factor of the diffuse part)")
_RHO_S = Parameter("rho_s", 0.0, 1.0, "specular albedo (weight of the specular lobe)")

LAMBERT = ReflectanceFamily(
    name="lambert",
    parameters=(_RHO_D,),
    formula="rho = rho_d",
    kernel=_lambert,
    directional_kernel=_lambert_directional,
)
"""Lambert's perfect diffuser scaled by ``rho_d``."""

WARD = ReflectanceFamily(
    name="ward",
    parameters=(
        _RHO_D,
        _RHO_S,
        Parameter("alpha", 1e-3, 1.0, "RMS slope of the surface (lobe width, dimensionless)"),
    ),
    formula=(
        "rho = rho_d + rho_s exp(-tan^2(delta)/alpha^2) / (4 alpha^2 sqrt(cos theta cos view)),"
        " delta = (theta - view)/2"
    ),
    kernel=_two_term_kernel(_WARD_LOBE),
    lobe=_WARD_LOBE,
    directional_kernel=_two_term_directional_kernel(_WARD_LOBE),
)
"""Isotropic Ward (the patent's model), exactly as docs/method.md, 'The Ward model'."""

COOK_TORRANCE = ReflectanceFamily(
    name="cook_torrance",
    parameters=(
        _RHO_D,
        _RHO_S,
        Parameter("m", 1e-3, 1.0, "Beckmann RMS microfacet slope (roughness, dimensionless)"),
        Parameter("f0", 0.0, 1.0, "Fresnel reflectance at normal incidence (Schlick)"),
    ),
    formula=(
        "rho = rho_d + rho_s D' F G / (4 cos theta cos view), D' = pi D = exp(-tan^2(delta)/m^2)"
        " / (m^2 cos^4 delta), F = f0 + (1 - f0)(1 - cos beta)^5, G = min(1, 2 cos delta"
        " min(cos theta, cos view) / cos beta), delta = (theta - view)/2, beta = (theta + view)/2"
    ),
    kernel=_two_term_kernel(_COOK_TORRANCE_LOBE),
    lobe=_COOK_TORRANCE_LOBE,
    directional_kernel=_two_term_directional_kernel(_COOK_TORRANCE_LOBE),
)
"""Cook-Torrance: Beckmann distribution, Schlick Fresnel, Torrance-Sparrow geometry."""

GGX = ReflectanceFamily(
    name="ggx",
    parameters=(
        _RHO_D,
        _RHO_S,
        Parameter(
            "alpha", 1e-3, 1.0, "GGX roughness alpha (Trowbridge-Reitz width, dimensionless)"
        ),
        Parameter("f0", 0.0, 1.0, "Fresnel reflectance at normal incidence (Schlick)"),
    ),
    formula=(
        "rho = rho_d + rho_s D' F G / (4 cos theta cos view), D' = pi D = alpha^2 / (cos^4 delta"
        " (alpha^2 + tan^2 delta)^2), F = f0 + (1 - f0)(1 - cos beta)^5, G = 1 / (1 +"
        " Lambda(theta) + Lambda(view)), Lambda(x) = (sqrt(1 + alpha^2 tan^2 x) - 1)/2,"
        " delta = (theta - view)/2, beta = (theta + view)/2"
    ),
    kernel=_two_term_kernel(_GGX_LOBE),
    lobe=_GGX_LOBE,
    directional_kernel=_two_term_directional_kernel(_GGX_LOBE),
)
"""GGX: Trowbridge-Reitz distribution, height-correlated Smith G, Schlick Fresnel."""

BLINN_PHONG = ReflectanceFamily(
    name="blinn_phong",
    parameters=(
        _RHO_D,
        _RHO_S,
        Parameter("shininess", 0.0, 1e4, "Blinn-Phong exponent n of cos(delta) (dimensionless)"),
    ),
    formula="rho = rho_d + rho_s (n + 8)/8 cos^n(delta), n = shininess, delta = (theta - view)/2",
    kernel=_blinn_phong,
    directional_kernel=_blinn_phong_directional,
)
"""Normalised Blinn-Phong with the ``(n + 8) / (8 pi)`` factor."""

OREN_NAYAR = ReflectanceFamily(
    name="oren_nayar",
    parameters=(
        _RHO_D,
        Parameter("sigma", 0.0, _HALF_PI, "standard deviation of the facet slope angle, radians"),
    ),
    formula=(
        "rho = rho_d (A + B max(0, cos dphi) sin a tan b), A = 1 - 0.5 s^2/(s^2 + 0.33),"
        " B = 0.45 s^2/(s^2 + 0.09), s = sigma, a = max(|theta|, |view|),"
        " b = min(|theta|, |view|), cos dphi = -sign(theta) sign(view)"
    ),
    kernel=_oren_nayar,
    directional_kernel=_oren_nayar_directional,
)
"""The qualitative Oren-Nayar model of rough diffuse surfaces."""

FAMILIES: dict[str, ReflectanceFamily] = {
    f.name: f for f in (LAMBERT, WARD, COOK_TORRANCE, BLINN_PHONG, OREN_NAYAR, GGX)
}
"""The reflectance families by name."""


def get_family(name: str | ReflectanceFamily) -> ReflectanceFamily:
    """The reflectance family called `name`.

    Parameters
    ----------
    name : str or ReflectanceFamily
        A key of `FAMILIES`; a family is returned as it is.

    Returns
    -------
    family : ReflectanceFamily

    Raises
    ------
    UnknownNameError
        No family has that name.

    Examples
    --------
    >>> get_family('ward').parameter_names
    ('rho_d', 'rho_s', 'alpha')
    >>> get_family('cook_torrance').formula[:28]
    "rho = rho_d + rho_s D' F G /"
    """
    if isinstance(name, ReflectanceFamily):
        return name
    family = FAMILIES.get(name) if isinstance(name, str) else None
    if family is None:
        raise UnknownNameError(
            f"unknown reflectance family {name!r}; expected one of {', '.join(FAMILIES)}"
        )
    return family
