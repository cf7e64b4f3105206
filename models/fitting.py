"""The patent's conventional baselines: per-pattern nonlinear fitting of a reflectance model.

Before Wiener estimation, a BRDF was obtained by fitting a reflectance model (Ward, in the
patent) to each surface point's pixel values with nonlinear least squares, one point at a
time. The patent compares two such fits with its method (sections 0028-0035, Table 6):

- condition 1, the light distribution **ignored**: each illumination is treated as one
  distant light at its centre angle, so the model of pixel ``i`` is
  ``v_i = s * rho(theta_c,i) * E_i`` with ``E_i`` the illumination's total irradiance;
- condition 2, the light distribution **modelled**: the ray-exact forward model of
  `models.system.simulate_exact`, ``v_i = s * sum_k rho(theta_ik) E_ik`` over the rays of
  illumination ``i`` (`models.lights.rays`).

The centre angle of condition 1 is `models.lights.nominal_angle_deg`: the geometric
centre for a source array (the direction of its centre source, the light position the
patent tabulates in its Table 3), the angle of a distant source, and the
irradiance-weighted mean angle ``sum_k E_k theta_k / sum_k E_k`` of the rays for other
illuminations. The ray carries the illumination's total irradiance ``E_i = sum_k E_k``.
Because a white reference measured the same way gives ``s * E_i``, condition 1 is exactly
the conventional practice of dividing by a white reference and assigning the ratio to the
centre angle.

Each pattern is fitted with `scipy.optimize.least_squares` (trust-region reflective,
bounded), started from the best few points of a coarse table of parameter values that is
evaluated for all patterns at once; the fit with the lowest cost wins. The residual is
vectorised over rays and illuminations; the loop over patterns is the method itself
(it is what Wiener estimation replaces with one matrix product).

Offers
------
- `fit_reflectance`: fit a family's parameters to pixel vectors, conditions 1 or 2.
- `FitResult`: the fitted parameters, the BRDFs they give on the grid, costs and flags.
- `centre_ray`: an illumination reduced to one ray at its centre angle (condition 1).
- `LIGHT_DISTRIBUTIONS`: the forward-model variants by name (``"ignored"``,
  ``"modelled"``).
- `WEIGHTINGS`: the residual weightings by name (``"relative"``, ``"absolute"``).

References
----------
.. [1] Patent text, sections 0026-0042 (simulation conditions 1 and 2, Table 6), in
   docs/method.md, 'The patent'.
.. [2] G. J. Ward, "Measuring and modeling anisotropic reflection", SIGGRAPH '92.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from models._validation import angle_grid, finite_array, number, positive, positive_int
from models.errors import InvalidInputError, NonFiniteError, ShapeError, UnknownNameError
from models.grid import AngleGrid
from models.lights import Illumination, Rays, nominal_angle_deg, ray_matrix, rays
from models.reflectance import ReflectanceFamily, get_family

__all__ = [
    "LIGHT_DISTRIBUTIONS",
    "WEIGHTINGS",
    "FitResult",
    "centre_ray",
    "fit_reflectance",
]

Array = NDArray[np.float64]

_COARSE_BLOCK = 4_000_000
"""Largest number of residual entries (patterns x table rows x m) formed at once by the
coarse start search, to bound its memory (about 32 MB of float64)."""

_MAX_COARSE_ROWS = 1_000_000
"""Largest coarse start table (``coarse_points ** p`` rows)."""

_GEOMETRIC_SPAN = 10.0
"""A positive parameter range spanning at least this ratio gets a geometric coarse table
(a lobe width matters by ratio, not difference); a narrower one gets a linear table."""

_RELATIVE_FLOOR = 1e-3
"""Relative weighting divides each residual by ``max(|v_i|, floor * max_i |v_i|)`` so a
pixel near zero cannot dominate a pattern's fit."""


@dataclass(frozen=True, eq=False)
class FitResult:
    """Fitted reflectance parameters for a batch of pixel vectors.

    Attributes
    ----------
    family : str
        The fitted family's name.
    light_distribution : str
        ``"ignored"`` (the patent's condition 1) or ``"modelled"`` (condition 2).
    parameters : dict of str to (...,) ndarray
        The fitted value of each parameter, one per pixel vector (leading axes of `v`).
    brdf : (..., n) ndarray
        The fitted models evaluated on the grid (luminance factors).
    predicted : (..., m) ndarray
        The pixel values the fitted parameters give under the fit's forward model.
    cost : (...,) ndarray
        Half the sum of squared weighted residuals at the solution (as
        `scipy.optimize.least_squares` reports it).
    success : (...,) ndarray of bool
        Whether the optimiser met a convergence criterion.
    nfev : (...,) ndarray of int
        Residual evaluations spent on the pattern, over all its starts.
    angles_deg : (n,) ndarray
        The grid of `brdf`, in degrees.
    """

    family: str
    light_distribution: str
    parameters: dict[str, Array]
    brdf: Array
    predicted: Array
    cost: Array
    success: NDArray[np.bool_]
    nfev: NDArray[np.int64]
    angles_deg: Array


def centre_ray(illumination: Illumination, grid: AngleGrid | None = None) -> Rays:
    """An illumination reduced to one ray at its centre angle, carrying all its irradiance.

    Parameters
    ----------
    illumination : Illumination
        Any illumination of `models.lights`.
    grid : AngleGrid, optional
        Needed for a measured distribution (given on the grid).

    Returns
    -------
    Rays
        One ray: ``theta = [radians(nominal_angle_deg(illumination))]`` and
        ``E = [sum_k E_k]`` over the illumination's exact rays.

    Raises
    ------
    InvalidInputError
        If the illumination delivers no positive total irradiance.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> np.degrees(centre_ray(SourceArray(centre_deg=30, distance_cm=10)).theta)
    array([30.])
    """
    total = float(rays(illumination, grid).E.sum())
    if not total > 0.0:
        raise InvalidInputError(
            f"illumination {illumination!r} delivers a total irradiance of {total!r}; "
            "fitting it as one ray at its centre needs a positive total irradiance"
        )
    centre = math.radians(nominal_angle_deg(illumination, grid))
    return Rays(theta=np.array([centre]), E=np.array([total]))


LIGHT_DISTRIBUTIONS: dict[str, Callable[[Illumination, AngleGrid | None], Rays]] = {
    "ignored": centre_ray,
    "modelled": rays,
}
"""How each illumination's rays enter the forward model, by name: ``"ignored"`` is the
patent's condition 1 (one ray at the centre angle), ``"modelled"`` its condition 2."""


def _relative_weights(v: Array) -> Array:
    """Weights ``1 / max(|v_i|, floor * max|v|)``: the fit of relative residuals, the
    maximum-likelihood fit under relative camera noise (the patent's 2 % noise)."""
    magnitude = np.abs(v)
    peak = magnitude.max(axis=-1, keepdims=True)
    scale = np.maximum(magnitude, _RELATIVE_FLOOR * peak)
    return np.divide(1.0, scale, out=np.ones_like(v), where=scale > 0.0)


def _absolute_weights(v: Array) -> Array:
    """Unit weights: the plain least-squares fit of pixel values."""
    return np.ones_like(v)


WEIGHTINGS: dict[str, Callable[[Array], Array]] = {
    "relative": _relative_weights,
    "absolute": _absolute_weights,
}
"""Residual weightings by name; each maps pixel vectors (..., m) to weights (..., m)."""


@dataclass(frozen=True, eq=False)
class _RayModel:
    """The forward model of one fit: ``v = A rho(theta)``.

    Attributes
    ----------
    theta : (K,) ndarray
        All rays of all illuminations, radians.
    A : (m, K) ndarray
        ``A[i, k] = s * E_k`` for ray ``k`` of illumination ``i``, else 0.
    """

    theta: Array
    A: Array


def _ray_model(
    illuminations: Sequence[Illumination],
    grid: AngleGrid,
    sensitivity: float,
    light_distribution: str,
) -> _RayModel:
    to_rays = LIGHT_DISTRIBUTIONS.get(light_distribution)
    if to_rays is None:
        raise UnknownNameError(
            f"unknown light distribution treatment {light_distribution!r}; expected one of "
            f"{', '.join(LIGHT_DISTRIBUTIONS)}"
        )
    theta, A = ray_matrix(illuminations, grid, to_rays)
    return _RayModel(theta=theta, A=sensitivity * A)


def _checked_bounds(
    family: ReflectanceFamily, bounds: Mapping[str, Sequence[float]] | None
) -> tuple[Array, Array]:
    """Lower and upper bounds in the family's parameter order, checked against its ranges.

    An open end of a family's range is moved inside it by ``1e-9`` of the range's width.
    """
    given = dict(bounds or {})
    unknown = [name for name in given if name not in family.parameter_names]
    if unknown:
        raise UnknownNameError(
            f"bounds for unknown {family.name} parameter(s) "
            f"{', '.join(repr(n) for n in unknown)}; expected some of "
            f"{', '.join(family.parameter_names)}"
        )
    lower, upper = [], []
    for p in family.parameters:
        inset = 1e-9 * (p.high - p.low)
        low = p.low + inset if p.low_open else p.low
        high = p.high - inset if p.high_open else p.high
        if p.name in given:
            pair = given[p.name]
            try:
                lo_given, hi_given = (float(x) for x in pair)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(
                    f"bounds for {family.name} parameter {p.name!r} must be a pair "
                    f"(low, high) of numbers, got {pair!r}"
                ) from exc
            if not (math.isfinite(lo_given) and math.isfinite(hi_given)):
                raise NonFiniteError(
                    f"bounds for {family.name} parameter {p.name!r} must be finite, got "
                    f"({lo_given!r}, {hi_given!r})"
                )
            if not (p.contains(lo_given) and p.contains(hi_given) and lo_given < hi_given):
                raise InvalidInputError(
                    f"bounds ({lo_given:g}, {hi_given:g}) for {family.name} parameter "
                    f"{p.name!r} must satisfy low < high inside its range {p.range_text}"
                )
            low, high = lo_given, hi_given
        lower.append(low)
        upper.append(high)
    return np.array(lower), np.array(upper)


def _coarse_table(lower: Array, upper: Array, points: int) -> Array:
    """All combinations of ``points`` values per parameter spanning the bounds, (C, p).

    A positive range wider than `_GEOMETRIC_SPAN` is spaced geometrically, others
    linearly.
    """
    axes = []
    for low, high in zip(lower, upper, strict=True):
        if low > 0.0 and high / low >= _GEOMETRIC_SPAN:
            axes.append(np.geomspace(low, high, points))
        else:
            axes.append(np.linspace(low, high, points))
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def _best_starts(predicted: Array, v: Array, weights: Array, starts: int) -> NDArray[np.intp]:
    """For each pattern, the rows of the coarse table with the lowest weighted cost.

    Parameters
    ----------
    predicted : (C, m) ndarray
        Pixel values of the coarse table's parameter sets.
    v, weights : (P, m) ndarray
        Pixel vectors and their residual weights.
    starts : int
        How many rows to return per pattern.

    Returns
    -------
    best : (P, starts) ndarray of int
        Row indices, best first.
    """
    C, m = predicted.shape
    block = max(1, _COARSE_BLOCK // max(1, C * m))
    best = np.empty((v.shape[0], starts), dtype=np.intp)
    for first in range(0, v.shape[0], block):
        rows = slice(first, first + block)
        residual = (predicted[None, :, :] - v[rows, None, :]) * weights[rows, None, :]
        cost = np.einsum("pcm,pcm->pc", residual, residual)
        part = np.argpartition(cost, starts - 1, axis=1)[:, :starts]
        order = np.argsort(np.take_along_axis(cost, part, axis=1), axis=1)
        best[rows] = np.take_along_axis(part, order, axis=1)
    return best


def _pixel_array(v: ArrayLike, m: int) -> Array:
    arr = finite_array(v, "pixel values")
    if arr.ndim == 0 or arr.shape[-1] != m:
        raise ShapeError(
            f"pixel values must have shape (..., m) with m = {m} (one value per "
            f"illumination), got shape {arr.shape}"
        )
    return arr


def fit_reflectance(
    v: ArrayLike,
    illuminations: Sequence[Illumination],
    grid: AngleGrid,
    view_deg: float,
    *,
    family: str | ReflectanceFamily = "ward",
    light_distribution: str = "modelled",
    sensitivity: float = 1.0,
    bounds: Mapping[str, Sequence[float]] | None = None,
    weighting: str = "relative",
    starts: int = 3,
    coarse_points: int = 10,
) -> FitResult:
    """Fit a reflectance family to each pixel vector by bounded nonlinear least squares.

    Parameters
    ----------
    v : (..., m) array_like
        Pixel values, one per illumination; leading axes are pixels (patterns).
    illuminations : sequence of m illuminations
        The rig's illuminations (any kind `models.lights.rays` accepts).
    grid : AngleGrid
        The grid the fitted BRDFs are returned on (and measured distributions use).
    view_deg : float
        The camera angle in degrees, inside (-90, 90).
    family : str or ReflectanceFamily, default "ward"
        The model fitted.
    light_distribution : {"modelled", "ignored"}, default "modelled"
        ``"modelled"``: the ray-exact forward model (the patent's condition 2);
        ``"ignored"``: each illumination as one ray at its centre angle carrying its total
        irradiance (condition 1, see `centre_ray`).
    sensitivity : float, default 1.0
        The camera's total sensitivity s (> 0).
    bounds : mapping of str to (low, high), optional
        Bounds of some or all parameters, each inside the family's range; the others are
        bounded by their range.
    weighting : {"relative", "absolute"}, default "relative"
        ``"relative"`` minimises relative residuals ``(model_i - v_i) / |v_i|`` (maximum
        likelihood under relative noise); ``"absolute"`` the plain residuals.
    starts : int, default 3
        How many of the best coarse-table points each pattern is refined from.
    coarse_points : int, default 10
        Values per parameter in the coarse start table (``coarse_points ** p`` rows).

    Returns
    -------
    FitResult
        Parameters ``(...,)``, BRDFs ``(..., n)``, predicted pixels ``(..., m)``, cost,
        success and evaluation counts, for the leading shape of `v`.

    Raises
    ------
    ShapeError
        If the last axis of `v` is not m.
    NonFiniteError
        If `v` holds NaN or inf.
    UnknownNameError
        For an unknown family, light distribution treatment, weighting or bounded
        parameter.
    InvalidInputError
        For invalid bounds, counts, sensitivity or view, or no illuminations.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.system import simulate_exact
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10) for c in range(15, 80, 10)]
    >>> v = simulate_exact('ward', {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.15}, rig, 45.0)
    >>> fit = fit_reflectance(v, rig, AngleGrid.from_range(0, 89, 1), 45.0)
    >>> {k: round(float(x), 4) for k, x in fit.parameters.items()}
    {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.15}
    """
    fam = get_family(family)
    grid = angle_grid(grid)
    weigh = _weighting(weighting)
    starts = positive_int(starts, "starts")
    coarse_points = positive_int(coarse_points, "coarse_points")
    s = positive(sensitivity, "sensitivity s")
    view = _view_radians(view_deg)

    model = _ray_model(illuminations, grid, s, light_distribution)
    m = model.A.shape[0]
    pixels = _pixel_array(v, m)
    batch = pixels.shape[:-1]
    flat = pixels.reshape(-1, m)
    weights = weigh(flat)
    lower, upper = _checked_bounds(fam, bounds)
    names = fam.parameter_names

    # The rays' angles are validated once here; the optimiser then calls the family's
    # kernel directly (its parameters stay inside the validated bounds).
    fam.evaluate(model.theta, view, **dict(zip(names, lower, strict=True)))

    predict = _predictor(fam, model, view)
    table = _start_table(lower, upper, coarse_points)
    n_starts = min(starts, table.shape[0])
    first_points = _best_starts(predict(table), flat, weights, n_starts)

    fitted, cost, success, nfev = _fit_each(
        predict, flat, weights, table, first_points, lower, upper
    )
    P = flat.shape[0]
    parameters = {name: fitted[:, j].reshape(batch) for j, name in enumerate(names)}
    brdf = fam.kernel(grid.radians, view, **{n: fitted[:, j, None] for j, n in enumerate(names)})
    brdf = np.broadcast_to(brdf, (P, grid.n)).reshape(*batch, grid.n).copy()
    return FitResult(
        family=fam.name,
        light_distribution=light_distribution,
        parameters=parameters,
        brdf=brdf,
        predicted=predict(fitted).reshape(*batch, m),
        cost=cost.reshape(batch),
        success=success.reshape(batch),
        nfev=nfev.reshape(batch),
        angles_deg=np.array(grid.degrees),
    )


def _start_table(lower: Array, upper: Array, coarse_points: int) -> Array:
    count = len(lower)
    if coarse_points**count > _MAX_COARSE_ROWS:
        raise InvalidInputError(
            f"coarse_points={coarse_points} makes a start table of "
            f"{coarse_points**count} rows for {count} parameters; at most "
            f"{_MAX_COARSE_ROWS} are allowed"
        )
    return _coarse_table(lower, upper, coarse_points)


def _weighting(weighting: str) -> Callable[[Array], Array]:
    weigh = WEIGHTINGS.get(weighting)
    if weigh is None:
        raise UnknownNameError(
            f"unknown weighting {weighting!r}; expected one of {', '.join(WEIGHTINGS)}"
        )
    return weigh


def _view_radians(view_deg: float) -> float:
    view_value = number(view_deg, "view_deg")
    if not abs(view_value) < 90.0:
        raise InvalidInputError(
            f"view_deg must be a finite angle inside (-90, 90) degrees, got {view_deg!r}"
        )
    return math.radians(view_value)


def _predictor(fam: ReflectanceFamily, model: _RayModel, view: float) -> Callable[[Array], Array]:
    """Pixel values (..., m) for parameter sets x (..., p) of the family on the rays."""
    names = fam.parameter_names

    def predict(x: Array) -> Array:
        params = {name: x[..., j, None] for j, name in enumerate(names)}
        rho = fam.kernel(model.theta, view, **params)
        # a kernel constant in theta (Lambert) returns the parameters' shape
        return np.broadcast_to(rho, (*x.shape[:-1], model.theta.size)) @ model.A.T

    return predict


def _fit_each(
    predict: Callable[[Array], Array],
    flat: Array,
    weights: Array,
    table: Array,
    first_points: Array,
    lower: Array,
    upper: Array,
) -> tuple[Array, Array, Array, Array]:
    """Each pixel fitted from its best starts by SciPy's trust-region reflective solver,
    the best of its fits kept: the parameters, cost, success flag and evaluation count
    per pixel."""
    P = flat.shape[0]
    fitted = np.empty((P, table.shape[1]))
    cost = np.empty(P)
    success = np.zeros(P, dtype=bool)
    nfev = np.zeros(P, dtype=np.int64)
    for p in range(P):
        target, weight = flat[p], weights[p]

        def residual(x: Array, target: Array = target, weight: Array = weight) -> Array:
            return (predict(x) - target) * weight

        results = [
            least_squares(residual, table[row], bounds=(lower, upper), x_scale="jac", method="trf")
            for row in first_points[p]
        ]
        best = min(results, key=lambda result: result.cost)
        nfev[p] = sum(result.nfev for result in results)
        fitted[p] = best.x
        cost[p] = best.cost
        success[p] = best.success
    return fitted, cost, success, nfev
