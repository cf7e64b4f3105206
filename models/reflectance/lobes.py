"""Reflectance families in the incidence plane, as luminance factors.

Every family returns the luminance factor ``rho = pi * f_r`` (reflectance relative to a
perfect diffuser, so a perfect diffuser has ``rho = 1``) of an isotropic surface, in the
incidence plane x-z (docs/method.md, 'Incidence plane and signs'): the normal is +z, a
direction is a signed angle from +z (positive towards +x), the camera looks from the angle
``-view`` and ``theta`` is the signed angle of the direction towards the light. The mirror
direction is therefore ``theta = +view``, and ``theta < 0`` lies on the camera's side.

In this plane the half vector of the light and camera directions lies at the angle
``delta = (theta - view) / 2`` from the normal, and the light and the camera both make
the angle ``beta = (theta + view) / 2`` with it (``cos beta = L.h = V.h``).

Offers
------
- `Parameter`: one named model parameter with its valid range.
- `ReflectanceFamily`: a family of reflectance models: its parameters, `validate`,
  `evaluate`, and for the two-term families its `Lobe`.
- `Lobe`: the specular lobe ``g`` of a family of the form ``rho = rho_d + rho_s g``,
  written once with its analytic first and second derivatives in the lobe coordinates
  (``log`` of a lobe width): the families evaluate through it, and `models.model_fit`
  fits with it.
- The families (formulas and references in their evaluators' docstrings):

  - `LAMBERT` (``rho_d``): ``rho = rho_d``.
  - `WARD` (``rho_d, rho_s, alpha``), isotropic Ward [1]_, the patent's model:
    ``rho = rho_d + rho_s exp(-tan^2 delta / alpha^2) / (4 alpha^2 sqrt(cos theta cos view))``.
  - `COOK_TORRANCE` (``rho_d, rho_s, m, f0``): Cook-Torrance [2]_ with the Beckmann
    distribution, Schlick's Fresnel approximation [3]_ and the Torrance-Sparrow geometric
    attenuation, in the normalised microfacet form of Walter et al. [4]_.
  - `GGX` (``rho_d, rho_s, alpha, f0``): the Trowbridge-Reitz (GGX) distribution [8]_
    [4]_ with the height-correlated Smith shadowing-masking function [9]_ and Schlick's
    Fresnel approximation [3]_, the microfacet model of today's renderers.
  - `BLINN_PHONG` (``rho_d, rho_s, shininess``): Blinn-Phong [5]_ with the
    ``(n + 8) / (8 pi)`` normalisation [6]_.
  - `OREN_NAYAR` (``rho_d, sigma``): the qualitative Oren-Nayar model [7]_.

- `FAMILIES`: the families by name; `get_family(name)`.
- `parameter_combinations`: all combinations of per-parameter value lists (the patent's
  "all combinations of the table").
- `sample_brdfs`: those combinations evaluated on an angle grid, one BRDF per row.

Every family here is reciprocal in this parametrisation: being isotropic (symmetric
under the mirror x -> -x) and reciprocal (symmetric under exchanging the light and the
camera), each satisfies ``rho(theta, view) = rho(view, theta)``.

References
----------
.. [1] G. J. Ward, "Measuring and modeling anisotropic reflection", SIGGRAPH '92,
   Computer Graphics 26(2), 265-272, 1992 (eq. 5a, isotropic Gaussian).
.. [2] R. L. Cook and K. E. Torrance, "A reflectance model for computer graphics",
   ACM Transactions on Graphics 1(1), 7-24, 1982.
.. [3] C. Schlick, "An inexpensive BRDF model for physically-based rendering",
   Computer Graphics Forum 13(3), 233-246, 1994.
.. [4] B. Walter, S. R. Marschner, H. Li and K. E. Torrance, "Microfacet models for
   refraction through rough surfaces", EGSR 2007 (eqs. 20, 25).
.. [5] J. F. Blinn, "Models of light reflection for computer synthesized pictures",
   SIGGRAPH '77, Computer Graphics 11(2), 192-198, 1977.
.. [6] T. Akenine-Moller, E. Haines and N. Hoffman, Real-Time Rendering, 3rd ed.,
   section 7.6 (eq. 7.49), 2008.
.. [7] M. Oren and S. K. Nayar, "Generalization of Lambert's reflectance model",
   SIGGRAPH '94, 239-246, 1994 (eq. 30, the qualitative model).
.. [8] T. S. Trowbridge and K. P. Reitz, "Average irregularity representation of a
   rough surface for ray reflection", JOSA 65(5), 531-536, 1975.
.. [9] E. Heitz, "Understanding the masking-shadowing function in microfacet-based
   BRDFs", Journal of Computer Graphics Techniques 3(2), 48-107, 2014 (eq. 99, the
   height-correlated form).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import angle_grid, real_array
from models.errors import (
    InvalidInputError,
    NonFiniteError,
    ParameterRangeError,
    ShapeError,
    UnknownNameError,
)

if TYPE_CHECKING:
    from models.grid import AngleGrid

__all__ = [
    "BLINN_PHONG",
    "COOK_TORRANCE",
    "FAMILIES",
    "GGX",
    "LAMBERT",
    "OREN_NAYAR",
    "WARD",
    "Lobe",
    "Parameter",
    "ReflectanceFamily",
    "get_family",
    "parameter_combinations",
    "sample_brdfs",
]

_HALF_PI = 0.5 * math.pi

Array = NDArray[np.float64]


def _number(value: float) -> str:
    """Format a bound or an offending value for an error message."""
    return f"{value:.10g}"


@dataclass(frozen=True)
class Parameter:
    """One parameter of a reflectance family and its valid range.

    The range is the closed interval ``[low, high]``; ``low_open`` or ``high_open``
    excludes that bound.

    Attributes
    ----------
    name : str
        The parameter's name, as passed to `ReflectanceFamily.evaluate`.
    low, high : float
        The range's bounds (finite, ``low < high``).
    description : str
        What the parameter means, with its unit.
    low_open, high_open : bool
        Whether the bound is excluded from the range.

    Examples
    --------
    >>> p = WARD.parameter('alpha')
    >>> p.range_text, bool(p.contains(0.1)), bool(p.contains(0.0))
    ('[0.001, 1]', True, False)
    """

    name: str
    low: float
    high: float
    description: str
    low_open: bool = False
    high_open: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise InvalidInputError(
                f"parameter {self.name!r}: the range needs finite bounds with low < high, "
                f"got low={self.low!r}, high={self.high!r}"
            )

    @property
    def range_text(self) -> str:
        """The range in interval notation, e.g. ``"(0, 1]"``."""
        opening = "(" if self.low_open else "["
        closing = ")" if self.high_open else "]"
        return f"{opening}{_number(self.low)}, {_number(self.high)}{closing}"

    def contains(self, value: ArrayLike) -> NDArray[np.bool_]:
        """Whether each value lies in the range.

        Parameters
        ----------
        value : array_like
            Values of the parameter, any shape.

        Returns
        -------
        inside : ndarray of bool, the shape of `value`
            False for values outside the range and for NaN.
        """
        v = np.asarray(value, dtype=np.float64)
        above = v > self.low if self.low_open else v >= self.low
        below = v < self.high if self.high_open else v <= self.high
        return above & below


def _first_index(mask: NDArray[np.bool_]) -> tuple[int, ...]:
    """The index of the first True entry of a non-empty boolean mask."""
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(mask)), mask.shape))


def _where(mask: NDArray[np.bool_], arr: Array) -> str:
    """Describe the offending entries of `arr` for an error message."""
    count = int(np.count_nonzero(mask))
    if arr.ndim == 0:
        return f"the value {_number(float(arr))}"
    index = _first_index(mask)
    return f"{count} of {arr.size} values, the first {_number(float(arr[index]))} at index {index}"


def _check_parameter(family: str, parameter: Parameter, value: ArrayLike) -> Array:
    """Validate one parameter's values: real, finite, inside the range."""
    what = f"{family} parameter {parameter.name!r}"
    arr = real_array(value, what)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise NonFiniteError(
            f"{what} must be finite, got {_where(bad, arr)}; expected values in "
            f"{parameter.range_text}"
        )
    outside = ~parameter.contains(arr)
    if outside.any():
        raise ParameterRangeError(
            f"{what} is outside its range {parameter.range_text}: got {_where(outside, arr)}"
        )
    return arr


def _check_angle(name: str, value: ArrayLike) -> Array:
    """Validate an angle array in radians: real, finite, inside (-pi/2, pi/2)."""
    arr = real_array(value, f"the angle {name}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise NonFiniteError(
            f"the angle {name} must be finite, got {_where(bad, arr)}; expected radians "
            "inside (-pi/2, pi/2)"
        )
    outside = ~(np.abs(arr) < _HALF_PI)
    if outside.any():
        first = float(arr[_first_index(outside)]) if arr.ndim else float(arr)
        raise InvalidInputError(
            f"the angle {name} must lie inside (-pi/2, pi/2) radians, i.e. (-90, 90) "
            f"degrees, got {_where(outside, arr)} ({_number(math.degrees(first))} degrees)"
        )
    return arr


@dataclass(frozen=True, eq=False)
class ReflectanceFamily:
    """A family of isotropic reflectance models in the incidence plane.

    Attributes
    ----------
    name : str
        The family's name, its key in `FAMILIES`.
    parameters : tuple of Parameter
        The parameters, in their canonical order (the order `parameter_combinations`
        iterates them in, first slowest).
    formula : str
        The luminance factor as a formula in ``theta``, ``view`` and the parameters.
    kernel : callable
        ``kernel(theta, view, **params) -> rho``: the broadcasting evaluator on
        validated arrays (use `evaluate`, which validates).
    lobe : Lobe or None
        For a family of the form ``rho = rho_d + rho_s g(theta; q)`` (its first two
        parameters are ``rho_d`` and ``rho_s``): the lobe ``g`` with its derivatives,
        which ``kernel`` evaluates through. None for the other families.

    Examples
    --------
    >>> import math
    >>> theta, view = np.radians([0.0, 45.0]), math.radians(45.0)
    >>> rho = WARD.evaluate(theta, view, rho_d=0.3, rho_s=0.2, alpha=0.15)
    >>> rho.round(4)
    array([0.3013, 3.4427])
    >>> GGX.parameter_names
    ('rho_d', 'rho_s', 'alpha', 'f0')
    """

    name: str
    parameters: tuple[Parameter, ...]
    formula: str
    kernel: Callable[..., Array] = field(repr=False)
    lobe: Lobe | None = field(default=None, repr=False)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The parameter names in canonical order."""
        return tuple(p.name for p in self.parameters)

    def parameter(self, name: str) -> Parameter:
        """The parameter called `name`; `UnknownNameError` if there is none."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise UnknownNameError(
            f"{self.name} has no parameter {name!r}; expected one of "
            f"{', '.join(self.parameter_names)}"
        )

    def check_names(self, names: Sequence[str] | Mapping[str, object]) -> None:
        """Refuse unknown or missing parameter names with `UnknownNameError`.

        Parameters
        ----------
        names : sequence of str or mapping keyed by str
            The names supplied.
        """
        expected = self.parameter_names
        supplied = list(names)
        unknown = [n for n in supplied if n not in expected]
        if unknown:
            raise UnknownNameError(
                f"unknown {self.name} parameter(s) {', '.join(repr(n) for n in unknown)}; "
                f"expected exactly {', '.join(expected)}"
            )
        missing = [n for n in expected if n not in supplied]
        if missing:
            raise UnknownNameError(
                f"missing {self.name} parameter(s) {', '.join(repr(n) for n in missing)}; "
                f"expected exactly {', '.join(expected)}"
            )

    def validate(self, params: Mapping[str, ArrayLike]) -> dict[str, Array]:
        """Check a set of parameter values and convert them to float64 arrays.

        Parameters
        ----------
        params : mapping of str to array_like
            One value or an array of values per parameter; the arrays' shapes must
            broadcast together (to the batch shape).

        Returns
        -------
        checked : dict of str to ndarray
            The values as float64 arrays of their own shapes, in canonical order.

        Raises
        ------
        UnknownNameError
            A name is not a parameter of the family, or a parameter is missing.
        NonFiniteError
            A value is NaN or infinite.
        ParameterRangeError
            A value lies outside its parameter's range.
        InvalidInputError
            A value is not a real number; or (`ShapeError`) the shapes do not broadcast.
        """
        if not isinstance(params, Mapping):
            raise InvalidInputError(
                f"{self.name} parameters must be a mapping of name to values, got "
                f"{type(params).__name__}"
            )
        self.check_names(params)
        checked = {p.name: _check_parameter(self.name, p, params[p.name]) for p in self.parameters}
        try:
            np.broadcast_shapes(*(a.shape for a in checked.values()))
        except ValueError as exc:
            shapes = ", ".join(f"{k}: {a.shape}" for k, a in checked.items())
            raise ShapeError(
                f"{self.name} parameter arrays must broadcast to one batch shape, got {shapes}"
            ) from exc
        return checked

    def evaluate(self, theta: ArrayLike, view: ArrayLike, **params: ArrayLike) -> Array:
        """The luminance factor ``rho = pi f_r`` at incidence angles `theta`.

        Parameters
        ----------
        theta : (..., n) or (n,) array_like
            Signed incidence angles towards the light, in radians, inside (-pi/2, pi/2).
        view : float or array_like
            The camera angle in radians, inside (-pi/2, pi/2) (the camera looks from
            ``-view``); broadcast against `theta` and the batch.
        **params : array_like
            The family's parameters, each a number or an array; their shapes broadcast
            to the batch shape ``B``.

        Returns
        -------
        rho : ndarray
            Shape ``broadcast(B + (1,), theta.shape, view.shape)``: e.g. ``(N, n)`` for
            ``N`` parameter sets on ``n`` angles, ``(n,)`` for one set.

        Raises
        ------
        UnknownNameError, ParameterRangeError, NonFiniteError, InvalidInputError
            As `validate`, and for angles that are not finite or not inside
            (-pi/2, pi/2).
        """
        theta_arr = _check_angle("theta", theta)
        view_arr = _check_angle("view", view)
        checked = self.validate(params)
        batch = np.broadcast_shapes(*(a.shape for a in checked.values()))
        try:
            shape = np.broadcast_shapes((*batch, 1), theta_arr.shape, view_arr.shape)
        except ValueError as exc:
            raise ShapeError(
                f"{self.name}: the parameter batch shape {batch} (plus a trailing angle axis), "
                f"theta {theta_arr.shape} and view {view_arr.shape} do not broadcast"
            ) from exc
        rho = self.kernel(theta_arr, view_arr, **{k: a[..., None] for k, a in checked.items()})
        if rho.shape != shape:
            rho = np.broadcast_to(rho, shape).copy()
        return rho


def _lambert(theta: Array, view: Array, rho_d: Array) -> Array:
    """Lambert: ``rho = rho_d`` (a perfect diffuser scaled by its albedo)."""
    return np.asarray(rho_d, dtype=np.float64)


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

    Examples
    --------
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


def _two_term_kernel(lobe: Lobe) -> Callable[..., Array]:
    """The evaluator ``rho = rho_d + rho_s g(theta; q)`` of a family with this lobe."""

    def kernel(theta: Array, view: Array, rho_d: Array, rho_s: Array, **shapes: Array) -> Array:
        g = lobe.value(lobe.geometry(theta, view), lobe.coordinates(shapes))
        return rho_d + rho_s * g

    return kernel


_EXPONENT_CAP = 600.0
"""Exponents of the Gaussian lobes are capped here: exp(-600) ~ 1e-261 is zero for every
purpose (times the lobe's 1 / (4 alpha^2) <= 2.5e5 it stays below 1e-250), and capping
keeps exp and the products after it out of the slow underflow and subnormal paths (an
exp that underflows costs ten times a normal one on the fitting's hot path)."""


def _gaussian(t2: Array, log_width: Array) -> tuple[Array, Array, Array]:
    """z = tan^2(delta) / width^2 (capped), exp(-z) and 1 / width^2."""
    inv_width2 = np.exp(-2.0 * log_width)
    z = np.minimum(t2 * inv_width2, _EXPONENT_CAP)
    return z, np.exp(-z), inv_width2


def _ward_geometry(theta: Array, view: Array | float) -> Geometry:
    """Ward: ``tan^2 delta`` and ``1 / (4 sqrt(cos theta cos view))``."""
    t2 = np.tan(0.5 * (theta - view)) ** 2
    w = 0.25 / np.sqrt(np.cos(theta) * np.cos(view))
    return (t2, w)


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
    G = np.minimum(1.0, 2.0 * cos_h * np.minimum(cos_i, cos_o) / cos_b)
    t2 = np.tan(delta) ** 2
    geo = G / (4.0 * cos_h**4 * cos_i * cos_o)
    c5 = (1.0 - cos_b) ** 5
    return (t2, geo, c5)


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
    geo = 1.0 / (4.0 * cos_h**4 * cos_i * cos_o)
    c5 = (1.0 - cos_b) ** 5
    return (t2, geo, c5, np.tan(theta) ** 2, np.tan(view) ** 2)


def _smith_lambda(y: Array) -> tuple[Array, Array]:
    """Smith's Lambda for GGX, ``(sqrt(1 + y) - 1) / 2`` with ``y = alpha^2 tan^2``, in the
    form without cancellation, and ``R = sqrt(1 + y)``."""
    R = np.sqrt(1.0 + y)
    return y / (2.0 * (1.0 + R)), R


def _ggx_parts(geometry: Geometry, q: Sequence[Array]) -> tuple[Array, ...]:
    """The factors of the GGX lobe: ``s = alpha^2``, ``D'``, ``Sigma = 1 + Lambda_i +
    Lambda_o``, the Fresnel slope ``1 - c5`` and ``F``."""
    t2, _, c5, tan2_i, tan2_o = geometry
    s = np.exp(2.0 * q[0])
    D = s / (s + t2) ** 2
    lambda_i, _ = _smith_lambda(s * tan2_i)
    lambda_o, _ = _smith_lambda(s * tan2_o)
    return s, D, 1.0 + lambda_i + lambda_o, c5 + q[1] * (1.0 - c5)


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


_WARD_LOBE = Lobe(
    shapes=("alpha",),
    log=(True,),
    geometry=_ward_geometry,
    value=_ward_lobe,
    derivatives=_ward_lobe_derivatives,
)
_COOK_TORRANCE_LOBE = Lobe(
    shapes=("m", "f0"),
    log=(True, False),
    geometry=_cook_torrance_geometry,
    value=_cook_torrance_lobe,
    derivatives=_cook_torrance_lobe_derivatives,
)
_GGX_LOBE = Lobe(
    shapes=("alpha", "f0"),
    log=(True, False),
    geometry=_ggx_geometry,
    value=_ggx_lobe,
    derivatives=_ggx_lobe_derivatives,
)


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
    cos_h = np.cos(0.5 * (theta - view))
    return rho_d + rho_s * (shininess + 8.0) / 8.0 * cos_h**shininess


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
    sigma2 = sigma * sigma
    A = 1.0 - 0.5 * sigma2 / (sigma2 + 0.33)
    B = 0.45 * sigma2 / (sigma2 + 0.09)
    return rho_d * (A + B * np.maximum(cos_phi, 0.0) * np.sin(a) * np.tan(b))


_RHO_D = Parameter("rho_d", 0.0, 1.0, "diffuse albedo (luminance factor of the diffuse part)")
_RHO_S = Parameter("rho_s", 0.0, 1.0, "specular albedo (weight of the specular lobe)")

LAMBERT = ReflectanceFamily(
    name="lambert",
    parameters=(_RHO_D,),
    formula="rho = rho_d",
    kernel=_lambert,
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


def parameter_combinations(
    family: str | ReflectanceFamily,
    values: Mapping[str, Sequence[float] | ArrayLike],
    *,
    max_count: int | None = None,
) -> dict[str, Array]:
    """All combinations of per-parameter value lists (a cartesian product).

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    values : mapping of str to sequence of float
        A non-empty 1-D list of values (or one number) for every parameter of the family.
    max_count : int, optional
        Refuse (`InvalidInputError`) a product of more than this many combinations.

    Returns
    -------
    combinations : dict of str to (N,) ndarray
        ``N`` = the product of the lists' lengths. The parameters vary in the family's
        canonical order with the first slowest (row-major, like nested loops with the
        first parameter outermost).

    Raises
    ------
    UnknownNameError, ParameterRangeError, NonFiniteError
        As `ReflectanceFamily.validate`.
    ShapeError
        A list is empty or not one-dimensional.

    Examples
    --------
    >>> values = {'rho_d': [0.1, 0.5], 'rho_s': 0.2, 'alpha': [0.1, 0.2, 0.3]}
    >>> combos = parameter_combinations('ward', values)
    >>> combos['rho_d'].tolist(), combos['alpha'].tolist()
    ([0.1, 0.1, 0.1, 0.5, 0.5, 0.5], [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    """
    fam = get_family(family)
    if not isinstance(values, Mapping):
        raise InvalidInputError(
            f"{fam.name} parameter values must be a mapping of name to a list of values, got "
            f"{type(values).__name__}"
        )
    fam.check_names(values)
    axes = []
    for p in fam.parameters:
        arr = np.atleast_1d(_check_parameter(fam.name, p, values[p.name]))
        if arr.ndim != 1 or arr.size == 0:
            raise ShapeError(
                f"{fam.name} parameter {p.name!r}: expected a non-empty list of values, got an "
                f"array of shape {arr.shape}"
            )
        axes.append(arr)
    count = math.prod(a.size for a in axes)
    if max_count is not None and count > max_count:
        raise InvalidInputError(
            f"{fam.name}: the parameter lists make {count} combinations, more than the "
            f"limit of {max_count}"
        )
    grids = np.meshgrid(*axes, indexing="ij")
    return {p.name: g.ravel() for p, g in zip(fam.parameters, grids, strict=True)}


def sample_brdfs(
    family: str | ReflectanceFamily,
    grid: AngleGrid,
    view_deg: float,
    values: Mapping[str, Sequence[float] | ArrayLike],
    *,
    max_count: int | None = None,
) -> Array:
    """Sample BRDFs on a grid: all combinations of the parameter lists, evaluated.

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    grid : AngleGrid
        The incidence angles (its ``.radians``, shape (n,)).
    view_deg : float
        The camera angle in degrees, inside (-90, 90).
    values : mapping of str to sequence of float
        As `parameter_combinations`.
    max_count : int, optional
        As `parameter_combinations`.

    Returns
    -------
    rho : (N, n) ndarray
        One luminance-factor BRDF per row, rows in `parameter_combinations` order.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> values = {'rho_d': [0.1, 0.5], 'rho_s': [0.3], 'alpha': [0.1, 0.2], 'f0': 0.04}
    >>> rho = sample_brdfs('ggx', AngleGrid.from_range(0, 89, 1), 45.0, values)
    >>> rho.shape
    (4, 90)
    """
    fam = get_family(family)
    grid = angle_grid(grid)
    view = real_array(view_deg, "view_deg")
    if view.ndim != 0:
        raise ShapeError(f"view_deg must be one number, got an array of shape {view.shape}")
    if not math.isfinite(float(view)):
        raise NonFiniteError(f"view_deg must be finite, got {float(view)!r}")
    if not abs(float(view)) < 90.0:
        raise InvalidInputError(
            f"view_deg must be a finite angle inside (-90, 90) degrees, got {float(view)!r}"
        )
    combos = parameter_combinations(fam, values, max_count=max_count)
    return fam.evaluate(grid.radians, math.radians(float(view)), **combos)
