"""`ReflectanceFamily`: a named reflectance model, its `Parameter` ranges and its checks.

A family evaluates rho(theta; view, parameters) as a luminance factor in the incidence
plane (the conventions of `models.reflectance`), validating the angles and every
parameter against its range once, then calling its vectorised kernel; and
rho(w; c, n, parameters) on 3-D rays (`ReflectanceFamily.evaluate_directions`: a light
direction w, a camera direction c and a surface normal n, the hemisphere frame (issue 18))
through its directional kernel, the same formula written in the rays' angles
(`models.reflectance.geometry`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import real_array
from models.errors import (
    InvalidInputError,
    NonFiniteError,
    ParameterRangeError,
    ShapeError,
    UnknownNameError,
)
from models.reflectance.geometry import (
    _check_shapes,
    direction_geometry,
    unit_vectors,
)

if TYPE_CHECKING:
    from models.reflectance.lobes import Lobe

__all__ = ["Parameter", "ReflectanceFamily"]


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
    >>> from models.reflectance import WARD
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
    directional_kernel : callable or None
        ``directional_kernel(geometry, **params) -> rho``: the same formula on 3-D rays,
        ``geometry`` a `DirectionGeometry` (use `evaluate_directions`, which validates).

    Examples
    --------
    >>> from models.reflectance import GGX, WARD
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
    directional_kernel: Callable[..., Array] | None = field(default=None, repr=False)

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

    def evaluate_directions(
        self,
        light: ArrayLike,
        normal: ArrayLike = (0.0, 0.0, 1.0),
        camera: ArrayLike = (0.0, 0.0, 1.0),
        **params: ArrayLike,
    ) -> Array:
        """The luminance factor ``rho(w; c, n)`` on 3-D rays.

        Isotropic and reciprocal: ``rho`` depends on the angles between ``n``, ``w``,
        ``c`` only (rotating all three together leaves it unchanged) and is symmetric in
        ``w`` and ``c``. It is 0 where the light or the camera lies on or below the
        tangent plane (``n . w <= 0`` or ``n . c <= 0``). With ``n = +z``, a light at the
        signed in-plane angle ``theta`` (``w = (sin theta, 0, cos theta)``) and the camera
        at ``-view`` it equals `evaluate` ``(theta, view)`` to rounding.

        Parameters
        ----------
        light : (..., n, 3) or (n, 3) array_like
            Unit directions towards the light, in the hemisphere frame (issue 18).
        normal : (3,) or (..., 3) array_like, optional
            Unit surface normals, one per sample (default +z); their leading shape
            broadcasts with the batch.
        camera : (3,) or (..., 3) array_like, optional
            Unit directions towards the camera, one per sample (default +z, the
            orthographic camera along +z).
        **params : array_like
            The family's parameters, each a number or an array; their shapes broadcast to
            the batch shape ``B``.

        Returns
        -------
        rho : ndarray
            Shape ``broadcast(B + (1,), normal.shape[:-1] + (1,),
            camera.shape[:-1] + (1,), light.shape[:-1])``: e.g. ``(P, n)`` for ``P``
            samples (parameter sets and normals) on ``n`` directions.

        Raises
        ------
        UnknownNameError, ParameterRangeError, NonFiniteError, InvalidInputError
            As `validate`; for vectors that are not finite or not of unit length (a zero
            normal among them), `NonFiniteError` or `InvalidInputError`.
        ShapeError
            A last axis is not of length 3, or the shapes do not broadcast.

        Examples
        --------
        >>> from models.reflectance import WARD
        >>> w = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
        >>> WARD.evaluate_directions(w, rho_d=0.3, rho_s=0.2, alpha=0.15).round(4)
        array([2.5222, 0.3178])
        >>> tilted = [[0.6, 0.0, 0.8], [0.0, 0.0, 1.0]]  # two normals, one per sample
        >>> WARD.evaluate_directions(w, tilted, rho_d=0.3, rho_s=0.2, alpha=0.15).shape
        (2, 2)
        """
        if self.directional_kernel is None:
            raise InvalidInputError(f"{self.name} has no 3-D form (no directional kernel)")
        w = unit_vectors(light, "light directions")
        if w.ndim < 2:
            raise ShapeError(
                f"light directions must be an (n, 3) array (one direction per row), got shape "
                f"{w.shape}"
            )
        n = unit_vectors(normal, "normals")[..., None, :]
        c = unit_vectors(camera, "camera directions")[..., None, :]
        checked = self.validate(params)
        batch = np.broadcast_shapes(*(a.shape for a in checked.values()))
        shape = _check_shapes(
            f"{self.name}: the parameter batch (plus a trailing direction axis), normals, "
            "cameras and light directions",
            (*batch, 1),
            n.shape[:-1],
            c.shape[:-1],
            w.shape[:-1],
        )
        geometry = direction_geometry(w, n, c)
        rho = self.directional_kernel(geometry, **{k: a[..., None] for k, a in checked.items()})
        rho = np.where(geometry.visible, rho, 0.0)
        if rho.shape != shape:
            rho = np.broadcast_to(rho, shape).copy()
        return rho
