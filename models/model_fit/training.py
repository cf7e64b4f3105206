"""Training of the model fit: `train_model_fit` and `train_model_selection`.

Training precomputes per rig the exact rays of every illumination as the ray matrix A
(m, K) of `models.lights.ray_matrix` (A[i, k] = E_k for the rays k of illumination i),
the diffuse response a = s A 1, and a table over the shape parameters q_j of the
unit-lobe pixel vectors b_j = s A g(theta; q_j); then measures the predicted error on
noisy simulated pixels of the parameter grid.

``model_fit`` registers its `models.estimators.kinds.Training` here: it fits the family a
request names, within the ranges of its parameter grid or prior.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from models._validation import finite_array
from models.directions import DirectionSet
from models.domain import is_hemisphere
from models.domain import ray_matrix as domain_ray_matrix
from models.errors import InvalidInputError, UnknownNameError
from models.estimators.kinds import Training, TrainingInput, TrainingRig, register_training
from models.grid import AngleGrid
from models.lights import ray_matrix
from models.model_fit.estimator import ModelFitEstimator, _tolerances
from models.model_fit.hemisphere import DEFAULT_MAX_TILT_DEG, HemisphereFitEstimator
from models.model_fit.kernels import (
    MODEL_FIT_FAMILIES,
    FloatArray,
    _internal_from_natural,
    _Kernel,
    _kernel_for,
)
from models.model_fit.selection import AUTO, ModelSelectionEstimator
from models.model_fit.stored import noise_spec
from models.noise import NoiseModel, noise_from_spec
from models.reflectance import ReflectanceFamily, get_family, parameter_combinations

__all__ = ["train_model_fit", "train_model_selection"]


_MAX_TABLE_ENTRIES = 1024
_PREDICTION_SAMPLES = 2000
_PREDICTION_SEED = 20240613


def train_model_fit(
    family: str | ReflectanceFamily,
    illuminations: Sequence[Any],
    grid: AngleGrid | DirectionSet | Mapping[str, float] | Sequence[float],
    view_deg: float | None = None,
    sensitivity: float = 1.0,
    parameters: Mapping[str, Sequence[float]] | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    *,
    weighting: str | None = None,
    residual_tolerance: float | None = None,
    max_iterations: int | None = None,
    predict: bool = True,
    families: Sequence[str] | None = None,
    camera: ArrayLike = (0.0, 0.0, 1.0),
    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG,
) -> ModelFitEstimator | HemisphereFitEstimator | ModelSelectionEstimator:
    """Train a model-constrained estimator for a rig and a reflectance family (on a
    hemisphere rig, ``grid`` a `DirectionSet`: with the normal, `models.model_fit.hemisphere`).

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family to fit, one of `MODEL_FIT_FAMILIES`; or ``"auto"``: model selection
        per pixel over `families` (`train_model_selection`, whose parameters then apply).
    illuminations : sequence of illuminations
        The rig's m illuminations (`models.lights` values); their exact rays
        (`models.lights.ray_matrix`) are the forward model.
    grid : AngleGrid, grid spec or DirectionSet
        The grid of the returned BRDFs (and of measured distributions), or the directions.
    view_deg : float
        Camera angle in degrees, inside (-90, 90) (None on a hemisphere rig).
    sensitivity : float, optional
        Camera total sensitivity s (> 0).
    parameters : mapping of str to sequence of float, optional
        Parameter values like docs/http.md, 'Sample sets' (``{"rho_d": [...], ...}``): the range
        (min..max) of each list bounds the fit, and the shape parameters' values join the
        seeding table. A parameter left out is fitted over the family's valid range
        (`models.reflectance`), except that a lobe width (Ward's alpha, Cook-Torrance's
        m) starts at 0.02 rather than 1e-3: Ward's rho_d and rho_s in [0, 1], alpha in
        [0.02, 1].
    noise : NoiseModel or noise spec, optional
        The camera noise; it calibrates the residual test that flags pixels inconsistent
        with the model, and the simulated pixels of the predicted RMSE.
    weighting : {"relative", "absolute"}, optional
        Residual weighting (see `ModelFitEstimator`). Default: "absolute" for absolute or
        covariance noise, "relative" otherwise (relative noise, or none given).
    residual_tolerance : float, optional
        Relative RMS residual above which a pixel is flagged as inconsistent with the
        model. Default: 4 times the relative noise, or 2 % with no noise model; with
        absolute weighting 0.5 % of rms(v) plus 4 noise standard deviations.
    max_iterations : int, optional
        Iteration limit of the fit; default 200 for Ward, 300 for Cook-Torrance.
    predict : bool, optional
        Measure ``predicted_rmse`` by fitting simulated noisy pixels of (at most 2000 of)
        the training parameter combinations with a fixed seed.

    families : sequence of str, optional
        With ``family="auto"`` only: the families to select from (default: all of
        `MODEL_FIT_FAMILIES`).
    camera, max_tilt_deg : optional
        Hemisphere rigs: the camera direction (+z) and the normal's tilt bound (80 deg).

    Returns
    -------
    ModelFitEstimator
        Or a `ModelSelectionEstimator` for ``"auto"``.

    Raises
    ------
    UnknownNameError
        For a family that cannot be fitted or an unknown parameter name.
    ParameterRangeError
        For parameter values outside the family's valid range.
    InvalidInputError
        For an empty rig, a bad view angle or sensitivity, or bad tolerances.

    Examples
    --------
    Fit Ward's model to the pixel vector of a Ward surface under the patent's rig:

    >>> from models.lights import SourceArray
    >>> from models.system import simulate_exact
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit("ward", rig, {"start": 0, "stop": 89, "step": 1}, 45.0,
    ...                       predict=False)
    >>> v = simulate_exact("ward", {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.15}, rig, 45.0)
    >>> result = fit.estimate(v)
    >>> {k: round(float(x), 6) for k, x in result.parameters.items()}
    {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.15}
    >>> result.brdf.shape, bool(result.converged)
    ((90,), True)
    """
    if isinstance(family, str) and family == AUTO:
        return train_model_selection(
            illuminations, grid, view_deg, sensitivity, parameters, noise,  # type: ignore[arg-type]
            families=families, weighting=weighting, residual_tolerance=residual_tolerance,
            max_iterations=max_iterations, predict=predict, camera=camera,
            max_tilt_deg=max_tilt_deg,
        )  # fmt: skip
    if families is not None:
        raise InvalidInputError(
            f'families applies to model selection (family "auto") only, not to {family!r}'
        )
    resolved, kernel = _kernel_for(family)
    domain = _fit_domain(grid, view_deg)
    noise_model = _noise_model(noise)
    values = _parameter_values(resolved, kernel, parameters)
    estimator = _model_fit_estimator(
        resolved, kernel, values, illuminations, domain, view_deg, sensitivity,
        noise_model, weighting, residual_tolerance, max_iterations,
        {"camera": camera, "max_tilt_deg": max_tilt_deg},
    )  # fmt: skip
    if not predict:
        return estimator
    predicted, checked = _measure_rmse(estimator, resolved, values, noise_model)
    summary = {**estimator.summary, "predicted_rmse_samples": checked}
    return dataclasses.replace(estimator, predicted_rmse=predicted, summary=summary)


def _fit_domain(
    grid: AngleGrid | DirectionSet | Mapping[str, float] | Sequence[float],
    view_deg: float | None,
) -> AngleGrid | DirectionSet:
    """The fit's domain: a hemisphere rig's directions (no view angle), else the grid."""
    if isinstance(grid, DirectionSet):
        if view_deg is not None:
            raise InvalidInputError(
                "a hemisphere rig has no view_deg: its camera is a direction (camera)"
            )
        return grid
    if view_deg is None:
        raise InvalidInputError("an in-plane model fit needs view_deg, the camera angle")
    return grid if isinstance(grid, AngleGrid) else AngleGrid.from_spec(grid)


def _noise_model(noise: NoiseModel | Mapping[str, Any] | None) -> NoiseModel | None:
    """The noise model of a noise spec mapping, a model or None."""
    if isinstance(noise, Mapping):
        return noise_from_spec(noise)
    if noise is not None and not isinstance(noise, NoiseModel):
        raise InvalidInputError(
            f"noise must be a NoiseModel, a noise spec mapping or None, got {type(noise).__name__}"
        )
    return noise


def _model_fit_estimator(
    resolved: ReflectanceFamily,
    kernel: _Kernel,
    values: Mapping[str, FloatArray],
    illuminations: Sequence[Any],
    angle_grid: AngleGrid | DirectionSet,
    view_deg: float | None,
    sensitivity: float,
    noise_model: NoiseModel | None,
    weighting: str | None,
    residual_tolerance: float | None,
    max_iterations: int | None,
    hemisphere: Mapping[str, Any],
) -> ModelFitEstimator | HemisphereFitEstimator:
    """The estimator of a family on the rig's exact rays, before its error is measured
    (``hemisphere``: the camera and the tilt bound of a hemisphere fit)."""
    bounds = {name: (float(np.min(vals)), float(np.max(vals))) for name, vals in values.items()}
    if isinstance(angle_grid, DirectionSet):
        theta, A = domain_ray_matrix(illuminations, angle_grid)
    else:
        theta, A = ray_matrix(illuminations, angle_grid)
    m = A.shape[0]

    spec = noise_spec(noise_model)
    if weighting is None:
        weighting = "absolute" if spec and ("sigma" in spec or "covariance" in spec) else "relative"
    relative, absolute = _tolerances(spec, m, weighting)
    # the estimator's constructor checks the weighting, the tolerances and the limit

    table = _shape_table(kernel, values, bounds)
    summary = {
        "model": resolved.name,
        "illumination_count": m,
        "ray_count": int(A.shape[1]),
        "table_size": int(next(iter(table.values())).size),
        "bounds": {name: [low, high] for name, (low, high) in bounds.items()},
        "seeding": "variable projection over the shape-parameter table",
        "solver": "batched bounded damped Newton (Levenberg-Marquardt) with analytic "
        "derivatives of the ray-exact model",
        "weighting": weighting,
    }
    limit = max_iterations if max_iterations is not None else kernel.max_iterations
    tolerance = relative if residual_tolerance is None else residual_tolerance
    if isinstance(angle_grid, DirectionSet):
        summary["unknowns"] = "the family's parameters and the normal"
        return HemisphereFitEstimator(
            family=resolved.name, domain=angle_grid, camera=hemisphere["camera"],
            sensitivity=sensitivity, ray_w=theta, A=A, bounds=bounds, table=table,
            noise=noise_model, weighting=weighting, residual_tolerance=tolerance,
            absolute_tolerance=absolute, max_iterations=limit,
            max_tilt_deg=hemisphere["max_tilt_deg"], summary=summary,
        )  # fmt: skip
    return ModelFitEstimator(
        family=resolved.name,
        angles_deg=angle_grid.degrees,
        view_deg=view_deg,
        sensitivity=sensitivity,
        ray_theta=theta,
        A=A,
        bounds=bounds,
        table=table,
        noise=noise_model,
        weighting=weighting,
        residual_tolerance=relative if residual_tolerance is None else residual_tolerance,
        absolute_tolerance=absolute,
        max_iterations=kernel.max_iterations if max_iterations is None else max_iterations,
        summary=summary,
    )


def train_model_selection(
    illuminations: Sequence[Any],
    grid: AngleGrid | Mapping[str, float] | Sequence[float],
    view_deg: float,
    sensitivity: float = 1.0,
    parameters: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    *,
    families: Sequence[str] | None = None,
    weighting: str | None = None,
    residual_tolerance: float | None = None,
    max_iterations: int | None = None,
    predict: bool = True,
    camera: ArrayLike = (0.0, 0.0, 1.0),
    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG,
) -> ModelSelectionEstimator:
    """Train model selection per pixel (``model: "auto"``) over several families.

    Each family gets a `ModelFitEstimator` trained as `train_model_fit` trains it; see
    `ModelSelectionEstimator` for the criterion that picks a family per pixel.

    Parameters
    ----------
    illuminations, grid, view_deg, sensitivity, noise
        As `train_model_fit`.
    parameters : mapping of str to mapping, optional
        Per family (by name) its parameter values as `train_model_fit` takes them; a
        family left out is fitted over its default range.
    families : sequence of str, optional
        The families, distinct, each in `MODEL_FIT_FAMILIES`; default: all of them.
    weighting, residual_tolerance, max_iterations, camera, max_tilt_deg
        As `train_model_fit`, for every family (the iteration limit defaults per family).
    predict : bool, optional
        Measure ``predicted_rmse`` on simulated noisy pixels of every family's training
        combinations (at most 2000 in all, split between the families), fitted by
        selection; the summary also gives how often the pixels' own family was chosen.

    Returns
    -------
    ModelSelectionEstimator

    Raises
    ------
    UnknownNameError
        For a family that cannot be fitted, or parameters for a family not listed.
    InvalidInputError
        For an empty or repeated list of families; as `train_model_fit` otherwise.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.system import simulate_exact
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> auto = train_model_selection(rig, grid, 45.0, noise={'relative': 0.01}, predict=False)
    >>> auto.families
    ('ward', 'cook_torrance', 'ggx')
    >>> v = simulate_exact('ggx', {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.2, 'f0': 0.3}, rig, 45.0)
    >>> result = auto.estimate(v)
    >>> str(result.family), round(float(result.parameters['alpha']), 6)
    ('ggx', 0.2)
    >>> bool(np.isnan(result.parameters['m']))  # not a GGX parameter
    True
    """
    names = MODEL_FIT_FAMILIES if families is None else tuple(families)
    if isinstance(families, str) or not names:
        raise InvalidInputError(
            f"families must be a non-empty list of family names (some of "
            f"{', '.join(MODEL_FIT_FAMILIES)}), got {families!r}"
        )
    for name in names:
        _kernel_for(name)
    if len(set(names)) != len(names):
        raise InvalidInputError(f"families must be distinct, got {list(names)}")
    given = dict(parameters or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise UnknownNameError(
            f"parameters for {unknown}, which are not among the families {list(names)}"
        )
    if isinstance(noise, Mapping):
        noise = noise_from_spec(noise)
    components = tuple(
        train_model_fit(
            name,
            illuminations,
            grid,
            view_deg,
            sensitivity,
            given.get(name),
            noise,
            weighting=weighting,
            residual_tolerance=residual_tolerance,
            max_iterations=max_iterations,
            predict=False,
            camera=camera,
            max_tilt_deg=max_tilt_deg,
        )
        for name in names
    )
    summary = {
        "model": AUTO,
        "families": list(names),
        "criterion": "BIC-like: C / sigma^2 + k ln m with the noise model's residual "
        "variance, else m ln(C / m) + k ln m (C the weighted squared residual, k the "
        "family's parameter count, m the illuminations)",
        "components": {e.family: dict(e.summary) for e in components},  # type: ignore[union-attr]
    }
    estimator = ModelSelectionEstimator(components, summary=summary)  # type: ignore[arg-type]
    if not predict:
        return estimator
    predicted, checked, own = _measure_selection_rmse(estimator, given)
    return dataclasses.replace(
        estimator,
        predicted_rmse=predicted,
        summary={**summary, "predicted_rmse_samples": checked, "own_family_chosen": own},
    )


def _measure_selection_rmse(
    estimator: ModelSelectionEstimator, given: Mapping[str, Mapping[str, Sequence[float]]]
) -> tuple[float, int, float]:
    """RMSE of selected BRDFs on simulated noisy pixels of every family's training
    combinations, their count, and the fraction fitted with their own family."""
    rng = np.random.default_rng(_PREDICTION_SEED)
    per_family = max(_PREDICTION_SAMPLES // len(estimator.estimators), 1)
    pixels, truths, labels = [], [], []
    for component in estimator.estimators:
        fitter = component._fitter
        family = get_family(component.family)
        values = _parameter_values(family, fitter.kernel, given.get(component.family))
        combos = parameter_combinations(family, {k: list(v) for k, v in values.items()})
        count = next(iter(combos.values())).size
        if count > per_family:
            pick = np.sort(rng.choice(count, per_family, replace=False))
            combos = {name: vals[pick] for name, vals in combos.items()}
        v, truth = _simulated(component, family, combos, rng)
        if component.noise is not None:
            v = component.noise.sample(v, rng)
        pixels.append(v)
        truths.append(truth)
        labels += [component.family] * v.shape[0]
    result = estimator.estimate(np.concatenate(pixels))
    truth = np.concatenate(truths)
    valid = np.all(np.isfinite(result.brdf), axis=1)
    own = float(np.mean(result.family == np.array(labels)))
    if not np.any(valid):
        return float("nan"), truth.shape[0], own
    rmse = float(np.sqrt(np.mean((result.brdf[valid] - truth[valid]) ** 2)))
    return rmse, truth.shape[0], own


def _parameter_values(
    family: ReflectanceFamily,
    kernel: _Kernel,
    parameters: Mapping[str, Sequence[float]] | None,
) -> dict[str, FloatArray]:
    """Per-parameter value lists (N_p,): the given ones (validated) or the default range.

    The default range is the family's valid range (`models.reflectance.Parameter`), with
    the low end of a shape parameter raised to its ``default_low`` where it has one.
    """
    names = [parameter.name for parameter in family.parameters]
    given = dict(parameters or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise UnknownNameError(
            f"unknown parameters {unknown} for {family.name!r}; expected some of {names}"
        )
    default_low = {shape.name: shape.default_low for shape in kernel.shapes}
    values = {}
    for parameter in family.parameters:
        name = parameter.name
        if name in given:
            array = finite_array(given[name], f"the values of {name!r}").reshape(-1)
            if array.size == 0:
                raise InvalidInputError(f"the values of {name!r} must not be empty")
        else:
            low = default_low.get(name)
            array = np.array([parameter.low if low is None else low, parameter.high])
        values[name] = array
    # the family checks its own valid ranges (and names) on the extremes
    family.validate({name: np.array([array.min(), array.max()]) for name, array in values.items()})
    return values


def _shape_table(
    kernel: _Kernel, values: Mapping[str, FloatArray], bounds: Mapping[str, tuple[float, float]]
) -> dict[str, FloatArray]:
    """All combinations of dense per-shape-parameter grids (plus the given values)."""
    axes = []
    for shape in kernel.shapes:
        low, high = bounds[shape.name]
        if shape.log:
            span = math.log(high / low)
            count = min(max(math.ceil(span / shape.step) + 1, 2), shape.max_count)
            dense = np.exp(np.linspace(math.log(low), math.log(high), count))
        else:
            count = min(max(math.ceil((high - low) / shape.step) + 1, 2), shape.max_count)
            dense = np.linspace(low, high, count)
        dense[0], dense[-1] = low, high  # exactly the bounds, not exp(log(bound))
        merged = np.unique(np.concatenate([dense, values[shape.name]]))
        # values a rounding apart are one entry (equal entries would make the seeding's
        # parabola degenerate)
        distinct = np.diff(merged) > 1e-9 * np.maximum(np.abs(merged[1:]), 1e-300)
        axes.append(merged[np.concatenate([[True], distinct])])
    mesh = np.meshgrid(*axes, indexing="ij")
    size = mesh[0].size
    if size > _MAX_TABLE_ENTRIES:
        raise InvalidInputError(
            f"the shape-parameter table would have {size} entries; at most "
            f"{_MAX_TABLE_ENTRIES} are supported (give fewer shape-parameter values)"
        )
    return {shape.name: axis.reshape(-1) for shape, axis in zip(kernel.shapes, mesh, strict=True)}


def _measure_rmse(
    estimator: ModelFitEstimator,
    family: ReflectanceFamily,
    values: Mapping[str, FloatArray],
    noise: NoiseModel | None,
) -> tuple[float, int]:
    """RMSE of fitted BRDFs on simulated (noisy) pixels of the training combinations."""
    combos = parameter_combinations(family, {name: list(vals) for name, vals in values.items()})
    count = next(iter(combos.values())).size
    rng = np.random.default_rng(_PREDICTION_SEED)
    if count > _PREDICTION_SAMPLES:
        pick = np.sort(rng.choice(count, _PREDICTION_SAMPLES, replace=False))
        combos = {name: vals[pick] for name, vals in combos.items()}
        count = _PREDICTION_SAMPLES
    v, truth = _simulated(estimator, family, combos, rng)
    if noise is not None:
        v = noise.sample(v, rng)
    fitted = estimator.estimate(v).brdf
    valid = np.all(np.isfinite(fitted), axis=1)
    if not np.any(valid):
        return float("nan"), count
    return float(np.sqrt(np.mean((fitted[valid] - truth[valid]) ** 2))), count


_PREDICTION_TILT_DEG = 40.0
"""Hemisphere fits: the simulated pixels of the predicted RMSE have normals tilted up to
this (or the fit's tilt bound), at uniform azimuths."""


def _simulated(
    estimator: ModelFitEstimator | HemisphereFitEstimator,
    family: ReflectanceFamily,
    combos: Mapping[str, FloatArray],
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Noise-free pixel vectors (P, m) of parameter combinations and their true BRDFs
    (P, n); on a hemisphere rig fields of normals drawn from ``rng`` (tilts up to
    `_PREDICTION_TILT_DEG`), in the plane without drawing."""
    fitter = estimator._fitter
    x = _internal_from_natural(fitter.kernel, combos)
    if not isinstance(estimator, HemisphereFitEstimator):
        truth = family.evaluate(
            np.deg2rad(estimator.angles_deg), math.radians(estimator.view_deg), **combos
        )
        return fitter.model(x), truth
    count = x.shape[1]
    top = math.radians(min(_PREDICTION_TILT_DEG, estimator.max_tilt_deg))
    tilt, azimuth = rng.uniform(0.0, top, count), rng.uniform(0.0, 2.0 * math.pi, count)
    x = np.concatenate([x, [np.tan(tilt) * np.cos(azimuth), np.tan(tilt) * np.sin(azimuth)]])
    return fitter.model(x), fitter.fitted(x, np.float64)[1]


def _fit(
    rig: TrainingRig, given: TrainingInput
) -> ModelFitEstimator | HemisphereFitEstimator | ModelSelectionEstimator:
    """``model_fit``'s `models.estimators.kinds.Training`: the named family on the rig; on a
    hemisphere rig with the normal per pixel (`models.model_fit.hemisphere`)."""
    if given.family is None:
        raise InvalidInputError('model_fit needs the family to fit (e.g. "ward")')
    hemisphere = {"camera": rig.camera} if is_hemisphere(rig.domain) else {}
    return train_model_fit(
        given.family,
        rig.illuminations,
        rig.domain,
        rig.view_deg,
        rig.sensitivity,
        parameters=given.parameters,
        noise=given.noise,
        families=given.families,
        **hemisphere,
    )


register_training(Training("model_fit", _fit, fits_family=True, from_vectors=False))
