"""The patent's simulation: Ward fitting against Wiener estimation under near-field light.

``python -m models.simulation`` runs the experiment of the patent's sections 0026-0042:
a 2-D incidence plane, isotropic Ward BRDFs, a linear camera at 45 degrees, and 7
illuminations, each an array of 5 point sources about 0.17 cm apart on a light plane whose
centre is 10 cm from the measured point. The 120 test patterns (all combinations of a
parameter table) are imaged with the ray-exact forward model, 2 % relative camera noise
is added, and the BRDFs are estimated by

- condition ``"1"``: a Ward fit that ignores the light distribution (`models.fitting`,
  each illumination as one ray at its centre angle),
- condition ``"2"``: a Ward fit with the ray-exact forward model,
- condition ``"3"``: Wiener estimation (`models.estimators`, patent eq. 22) trained on a
  larger Ward grid,
- condition ``"model_fit"``: model-constrained estimation (`models.model_fit`), when that
  module is present.

It prints a table like the patent's Table 6 (RMSE against the true patterns on the grid,
estimation seconds, time relative to Wiener) and notes that compare the findings with the
patent's. The parameter tables and light positions of the patent are images that did not
survive in its text; the values chosen here are all in `SimulationConfig`, the one place
that holds the experiment's defaults. Every geometry value and table is a command-line
option, and ``--sweep`` repeats conditions 1 and 2 over values of one geometry option so
a user can see where ignoring the light distribution starts to cost.

Offers
------
- `SimulationConfig`: the experiment's geometry, tables, noise, seed and fit settings.
- `run_simulation`: run it; returns a `SimulationResult` of `ConditionResult`.
- `gap_sweep`: RMSE of conditions 1 and 2 over values of one geometry option.
- `ray_spread_deg`: the angular spread of one illumination's rays.
- `PATENT_TABLE_6`: the patent's published figures.

The table, JSON, plots and command line (``--json``, ``--plot DIR``, ``--sweep
NAME=V1,V2,...``) are `models.simulation_report`'s, so this module writes nothing;
``python -m models.simulation`` runs that command line.

References
----------
.. [1] Patent text, sections 0026-0042 and Table 6 (docs/method.md, 'The patent').
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import statistics
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models._validation import non_negative, positive_int
from models.errors import InvalidInputError, UnknownNameError
from models.estimators import train
from models.fitting import FitResult, fit_reflectance
from models.grid import AngleGrid
from models.lights import SourceArray, rays
from models.noise import NoiseModel, NoNoise, RelativeNoise
from models.reflectance import WARD, parameter_combinations, sample_brdfs
from models.system import simulate_exact, system_matrix

__all__ = [
    "PATENT_TABLE_6",
    "SWEEPABLE",
    "ConditionResult",
    "SimulationConfig",
    "SimulationResult",
    "gap_sweep",
    "ray_spread_deg",
    "run_simulation",
]

Array = NDArray[np.float64]

PATENT_TABLE_6: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "1": MappingProxyType({"rmse": 0.633, "seconds": 2.07}),
        "2": MappingProxyType({"rmse": 0.073, "seconds": 13.8}),
        "3": MappingProxyType({"rmse": 0.179, "seconds": 0.015}),
    }
)
"""The patent's Table 6: RMSE and estimation seconds of its conditions 1, 2 and 3."""

_PATENT_GAP = PATENT_TABLE_6["1"]["rmse"] / PATENT_TABLE_6["2"]["rmse"]
"""The patent's ratio of condition 1's RMSE to condition 2's (about 8.7)."""

_SMALL_GAP_FRACTION = 0.5
"""A gap (RMSE ratio of conditions 1 and 2) below this fraction of the patent's counts as
much smaller than the patent's, and triggers the automatic spacing sweep."""

_REQUIRED_SPEEDUP = 1000.0
"""The patent's finding in kind: Wiener estimation at least this much faster than
condition 2."""

SWEEPABLE: tuple[str, ...] = ("spacing_cm", "distance_cm", "count", "view_deg", "noise")
"""`SimulationConfig` fields `gap_sweep` and ``--sweep`` can vary."""


def _table(values: Mapping[str, Sequence[float]]) -> Mapping[str, tuple[float, ...]]:
    return MappingProxyType({k: tuple(float(x) for x in v) for k, v in values.items()})


@dataclass(frozen=True)
class SimulationConfig:
    """Everything the simulation depends on: the one place holding its chosen values.

    The patent states the geometry (5 sources 0.17 cm apart, 10 cm away, 7 positions,
    view 45 degrees, 2 % noise, 120 test patterns); its tables of light positions (its
    Table 3), test parameters (Table 4) and training parameters (Table 5) did not survive
    and are chosen here:

    - light positions: the centre source at 15, 25, ..., 75 degrees, every 10 degrees
      and symmetric about the mirror direction (+45 degrees), so that every ray of every
      illumination stays on the 0..89 degree grid up to a spacing of 1 cm;
    - test patterns: ``rho_d`` in {0.1, 0.3, 0.5, 0.7}, ``rho_s`` in
      {0.1, 0.3, 0.5, 0.7, 0.9}, ``alpha`` in {0.10, 0.15, ..., 0.35}: 4 x 5 x 6 = 120,
      around the patent's illustrative Ward surface (0.3, 0.7, 0.15, its Fig. 11);
    - training set: ``rho_d`` and ``rho_s`` in {0.05, 0.15, ..., 0.95} and ``alpha`` in
      {0.05, 0.07, ..., 0.41}: 10 x 10 x 19 = 1900 BRDFs, a grid that interleaves the test
      albedos and reaches a little beyond the test lobes (a training set with much
      sharper lobes than the surfaces measured, e.g. ``alpha`` from 0.04, blurs the
      Wiener prior and roughly doubles its error);
    - the fits are bounded by the training table's range (the same prior knowledge the
      Wiener estimator is given), weighted by relative residuals (the noise is relative),
      and refined from the best `fit_starts` points of a coarse table.

    Attributes
    ----------
    view_deg : float
        Camera angle in degrees (the mirror direction is ``theta = +view_deg``).
    angles_deg : (start, stop, step)
        The incidence-angle grid in degrees, stop inclusive.
    positions_deg : tuple of float
        Incidence angle of each illumination's centre source, degrees (m of them).
    distance_cm : float
        Distance from the measured point to each array's centre source.
    count : int
        Point sources per illumination.
    spacing_cm : float
        Distance between neighbouring sources on the light plane.
    noise : float
        Relative camera noise (standard deviation as a fraction of the pixel value).
    sensitivity : float
        Camera total sensitivity s.
    test_parameters, training_parameters : mapping of str to tuple of float
        Ward value lists; the patterns are all their combinations.
    seed : int
        Seed of the camera noise.
    fit_starts, fit_coarse_points : int
        Starting points per fitted pattern, and coarse-table values per parameter.
    fit_weighting : str
        Residual weighting of the fits (`models.fitting.WEIGHTINGS`).
    timing_repeats : int
        The sub-millisecond estimators are timed as the median of this many runs.
    gap_sweep_spacing_cm : tuple of float
        Spacings tried, in order, when the gap between conditions 1 and 2 is much smaller
        than the patent's; the sweep stops at the first that reaches the patent's gap.

    Examples
    --------
    >>> config = SimulationConfig()
    >>> len(config.illuminations()), config.view_deg, config.noise
    (7, 45.0, 0.02)
    >>> round(ray_spread_deg(config), 2)
    3.89
    """

    view_deg: float = 45.0
    angles_deg: tuple[float, float, float] = (0.0, 89.0, 1.0)
    positions_deg: tuple[float, ...] = (15.0, 25.0, 35.0, 45.0, 55.0, 65.0, 75.0)
    distance_cm: float = 10.0
    count: int = 5
    spacing_cm: float = 0.17
    noise: float = 0.02
    sensitivity: float = 1.0
    test_parameters: Mapping[str, tuple[float, ...]] = field(
        default_factory=lambda: _table(
            {
                "rho_d": [0.1, 0.3, 0.5, 0.7],
                "rho_s": [0.1, 0.3, 0.5, 0.7, 0.9],
                "alpha": [0.10, 0.15, 0.20, 0.25, 0.30, 0.35],
            }
        )
    )
    training_parameters: Mapping[str, tuple[float, ...]] = field(
        default_factory=lambda: _table(
            {
                "rho_d": [round(0.05 + 0.1 * k, 2) for k in range(10)],
                "rho_s": [round(0.05 + 0.1 * k, 2) for k in range(10)],
                "alpha": [round(0.05 + 0.02 * k, 2) for k in range(19)],
            }
        )
    )
    seed: int = 20080
    fit_starts: int = 2
    fit_coarse_points: int = 10
    fit_weighting: str = "relative"
    timing_repeats: int = 7
    gap_sweep_spacing_cm: tuple[float, ...] = (0.34, 0.425, 0.51, 0.595, 0.68, 0.85, 1.02)

    def __post_init__(self) -> None:
        object.__setattr__(self, "test_parameters", _table(self.test_parameters))
        object.__setattr__(self, "training_parameters", _table(self.training_parameters))
        if not len(self.positions_deg) > 0:
            raise InvalidInputError("the simulation needs at least one light position")
        object.__setattr__(self, "noise", non_negative(self.noise, "noise (a relative fraction)"))
        for name in ("fit_starts", "fit_coarse_points", "timing_repeats", "count"):
            object.__setattr__(self, name, positive_int(getattr(self, name), name))

    def grid(self) -> AngleGrid:
        """The incidence-angle grid."""
        return AngleGrid.from_range(*self.angles_deg)

    def illuminations(self) -> list[SourceArray]:
        """The m source arrays, one per light position."""
        return [
            SourceArray(
                centre_deg=float(c),
                distance_cm=float(self.distance_cm),
                count=int(self.count),
                spacing_cm=float(self.spacing_cm),
            )
            for c in self.positions_deg
        ]

    def noise_model(self) -> NoiseModel:
        """The camera noise: relative, or none when `noise` is 0."""
        return RelativeNoise(self.noise) if self.noise > 0.0 else NoNoise()

    def fit_bounds(self) -> dict[str, tuple[float, float]]:
        """Bounds of the fits: the training table's range of each parameter."""
        return {k: (min(v), max(v)) for k, v in self.training_parameters.items()}

    def to_dict(self) -> dict[str, Any]:
        """The configuration as JSON-able values."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Mapping):
                value = {k: list(v) for k, v in value.items()}
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out


@dataclass(frozen=True, eq=False)
class ConditionResult:
    """One estimation condition's outcome.

    Attributes
    ----------
    name : str
        ``"1"``, ``"2"``, ``"3"`` (the patent's numbering) or ``"model_fit"``.
    method : str
        What the condition does, in words.
    brdf : (P, n) ndarray
        The estimated BRDFs of the P test patterns.
    rmse : float
        Root mean square error against the true patterns over all patterns and angles.
    pattern_rmse : (P,) ndarray
        The RMSE of each pattern over the angles.
    seconds : float
        Time to estimate all P patterns (training excluded).
    training_seconds : float
        Time to train the estimator (0 for the fits, which have no training).
    failures : int
        Patterns whose fit did not report convergence (0 for linear estimators).
    """

    name: str
    method: str
    brdf: Array
    rmse: float
    pattern_rmse: Array
    seconds: float
    training_seconds: float = 0.0
    failures: int = 0

    @property
    def worst_pattern(self) -> int:
        """Index of the pattern with the largest RMSE."""
        return int(np.argmax(self.pattern_rmse))


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulation run: its inputs, every condition's outcome and the notes.

    Attributes
    ----------
    config : SimulationConfig
    grid : AngleGrid
    test_parameters : dict of str to (P,) ndarray
        The Ward parameters of each test pattern.
    truth : (P, n) ndarray
        The test patterns on the grid.
    training : (N, n) ndarray
        The Wiener training samples.
    pixels : (P, m) ndarray
        The noisy pixel values every condition estimates from.
    conditions : tuple of ConditionResult
    notes : tuple of str
        Findings compared with the patent's, and how the figures were measured.
    sweep : tuple of dict
        Rows of the gap sweep, if one ran (`gap_sweep`).
    """

    config: SimulationConfig
    grid: AngleGrid
    test_parameters: dict[str, Array]
    truth: Array
    training: Array
    pixels: Array
    conditions: tuple[ConditionResult, ...]
    notes: tuple[str, ...]
    sweep: tuple[dict[str, Any], ...] = ()

    def condition(self, name: str) -> ConditionResult:
        """The condition called `name`; `UnknownNameError` if it did not run."""
        for c in self.conditions:
            if c.name == name:
                return c
        raise UnknownNameError(
            f"no condition {name!r} in this run; expected one of "
            f"{', '.join(c.name for c in self.conditions)}"
        )


def _rmse(estimate: Array, truth: Array) -> tuple[float, Array]:
    squared = (estimate - truth) ** 2
    return float(np.sqrt(squared.mean())), np.sqrt(squared.mean(axis=-1))


def _median_seconds(work: Callable[[], object], repeats: int) -> tuple[Any, float]:
    """Run `work` `repeats` times; its last result and the median wall time."""
    times = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = work()
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)


def _fit_condition(
    name: str,
    method: str,
    light_distribution: str,
    config: SimulationConfig,
    pixels: Array,
    grid: AngleGrid,
    truth: Array,
) -> ConditionResult:
    illuminations = config.illuminations()
    start = time.perf_counter()
    fit: FitResult = fit_reflectance(
        pixels,
        illuminations,
        grid,
        config.view_deg,
        family=WARD,
        light_distribution=light_distribution,
        sensitivity=config.sensitivity,
        bounds=config.fit_bounds(),
        weighting=config.fit_weighting,
        starts=config.fit_starts,
        coarse_points=config.fit_coarse_points,
    )
    seconds = time.perf_counter() - start
    rmse, per_pattern = _rmse(fit.brdf, truth)
    return ConditionResult(
        name=name,
        method=method,
        brdf=fit.brdf,
        rmse=rmse,
        pattern_rmse=per_pattern,
        seconds=seconds,
        failures=int(np.count_nonzero(~fit.success)),
    )


def _simulate_pixels(config: SimulationConfig, params: Mapping[str, Array]) -> Array:
    """The test patterns' noisy pixel values (P, m), ray-exact, seeded."""
    clean = simulate_exact(
        WARD, params, config.illuminations(), config.view_deg, sensitivity=config.sensitivity
    )
    return config.noise_model().sample(clean, np.random.default_rng(config.seed))


def _model_fit_condition(
    config: SimulationConfig, pixels: Array, grid: AngleGrid, truth: Array
) -> ConditionResult | None:
    if importlib.util.find_spec("models.model_fit") is None:
        return None
    from models.model_fit import train_model_fit

    start = time.perf_counter()
    estimator = train_model_fit(
        WARD,
        config.illuminations(),
        grid,
        config.view_deg,
        sensitivity=config.sensitivity,
        parameters={k: list(v) for k, v in config.training_parameters.items()},
        noise=config.noise_model(),
    )
    training_seconds = time.perf_counter() - start
    result, seconds = _median_seconds(lambda: estimator.estimate(pixels), config.timing_repeats)
    brdf = np.asarray(result.brdf, dtype=np.float64)
    rmse, per_pattern = _rmse(brdf, truth)
    return ConditionResult(
        name="model_fit",
        method="Ward model fit (models.model_fit)",
        brdf=brdf,
        rmse=rmse,
        pattern_rmse=per_pattern,
        seconds=seconds,
        training_seconds=training_seconds,
        failures=int(np.count_nonzero(~np.asarray(result.converged))),
    )


def ray_spread_deg(config: SimulationConfig) -> float:
    """Angular width (degrees) of the rays of the illumination nearest the mirror angle.

    Examples
    --------
    >>> round(ray_spread_deg(SimulationConfig(spacing_cm=0.595)), 2)
    13.57
    """
    illuminations = config.illuminations()
    nearest = min(
        range(len(illuminations)),
        key=lambda i: abs(config.positions_deg[i] - config.view_deg),
    )
    theta = np.degrees(rays(illuminations[nearest]).theta)
    return float(theta.max() - theta.min())


def gap_sweep(
    config: SimulationConfig,
    name: str,
    values: Sequence[float],
    *,
    stop_at_patent_gap: bool = False,
) -> list[dict[str, Any]]:
    """RMSE of conditions 1 and 2 as one geometry option varies.

    Parameters
    ----------
    config : SimulationConfig
        The base configuration.
    name : str
        The `SimulationConfig` field to vary, one of `SWEEPABLE`.
    values : sequence of float
        Its values, in the order tried.
    stop_at_patent_gap : bool, default False
        Stop after the first value whose gap (condition 1 RMSE / condition 2 RMSE)
        reaches the patent's.

    Returns
    -------
    rows : list of dict
        ``{name: value, "ray_spread_deg", "rmse_1", "rmse_2", "gap"}`` per value tried.

    Raises
    ------
    UnknownNameError
        If `name` is not sweepable.
    """
    if name not in SWEEPABLE:
        raise UnknownNameError(f"cannot sweep {name!r}; expected one of {', '.join(SWEEPABLE)}")
    grid = config.grid()
    rows: list[dict[str, Any]] = []
    for value in values:
        if name == "count" and value != int(value):
            raise InvalidInputError(f"count must be a whole number of sources, got {value!r}")
        swept = dataclasses.replace(config, **{name: int(value) if name == "count" else value})
        params = parameter_combinations(WARD, swept.test_parameters)
        truth = WARD.evaluate(grid.radians, math.radians(swept.view_deg), **params)
        pixels = _simulate_pixels(swept, params)
        c1 = _fit_condition("1", "", "ignored", swept, pixels, grid, truth)
        c2 = _fit_condition("2", "", "modelled", swept, pixels, grid, truth)
        gap = c1.rmse / c2.rmse if c2.rmse > 0.0 else math.inf
        rows.append(
            {
                name: value,
                "ray_spread_deg": ray_spread_deg(swept),
                "rmse_1": c1.rmse,
                "rmse_2": c2.rmse,
                "gap": gap,
            }
        )
        if stop_at_patent_gap and gap >= _PATENT_GAP:
            break
    return rows


def _notes(
    config: SimulationConfig,
    conditions: Sequence[ConditionResult],
    sweep: Sequence[dict[str, Any]],
    sweep_name: str | None,
) -> list[str]:
    by_name = {c.name: c for c in conditions}
    c1, c2, c3 = by_name["1"], by_name["2"], by_name["3"]
    gap = c1.rmse / c2.rmse if c2.rmse > 0.0 else math.inf
    speedup = c2.seconds / c3.seconds if c3.seconds > 0.0 else math.inf
    spread = ray_spread_deg(config)
    notes = [
        f"Patent Table 6: RMSE 0.633 / 0.073 / 0.179 and 2.07 s / 13.8 s / 0.015 s for "
        f"conditions 1 / 2 / 3 (a gap of {_PATENT_GAP:.1f}x between 1 and 2).",
        f"Geometry: {len(config.positions_deg)} illuminations of {config.count} sources "
        f"{config.spacing_cm:g} cm apart at {config.distance_cm:g} cm; the rays of one "
        f"illumination span {spread:.2f} degrees.",
        (
            f"Condition 1 RMSE {c1.rmse:.4f} > condition 2 RMSE {c2.rmse:.4f}: ignoring the "
            f"light distribution costs accuracy (gap {gap:.2f}x)."
            if c1.rmse > c2.rmse
            else f"Condition 1 RMSE {c1.rmse:.4f} is NOT above condition 2 RMSE "
            f"{c2.rmse:.4f}: with this geometry ignoring the light distribution costs "
            "nothing measurable."
        ),
        (
            f"Wiener estimation is {speedup:,.0f}x faster than condition 2 "
            f"({'meets' if speedup >= _REQUIRED_SPEEDUP else 'MISSES'} the >= "
            f"{_REQUIRED_SPEEDUP:,.0f}x of the patent's finding)."
        ),
        f"Timing: fits are timed once over all {c1.pattern_rmse.size} patterns; the "
        f"linear estimators as the median of {config.timing_repeats} runs, training "
        "excluded (the patent times estimation only).",
    ]
    if gap < _SMALL_GAP_FRACTION * _PATENT_GAP:
        notes.append(
            f"The gap between conditions 1 and 2 ({c1.rmse:.3f} vs {c2.rmse:.3f}, "
            f"{gap:.2f}x) is much smaller than the patent's (0.633 vs 0.073): a "
            f"{spread:.1f}-degree spread of rays barely blurs Ward lobes as wide as these "
            "test patterns', so treating each illumination as one distant light costs "
            "little here."
        )
    if sweep and sweep_name is not None:
        reached = [row for row in sweep if row["gap"] >= _PATENT_GAP]
        if reached:
            row = reached[0]
            notes.append(
                f"A gap of the patent's size appears at {sweep_name} = {row[sweep_name]:g} "
                f"(rays spanning {row['ray_spread_deg']:.1f} degrees): condition 1 RMSE "
                f"{row['rmse_1']:.3f} vs condition 2 RMSE {row['rmse_2']:.3f} "
                f"({row['gap']:.1f}x); rerun with --{sweep_name.replace('_', '-')} "
                f"{row[sweep_name]:g} for the full table."
            )
        else:
            last = sweep[-1]
            notes.append(
                f"No {sweep_name} swept (up to {last[sweep_name]:g}, gap {last['gap']:.1f}x) "
                f"reaches the patent's gap of {_PATENT_GAP:.1f}x."
            )
    failures = sum(c.failures for c in conditions)
    if failures:
        notes.append(f"{failures} fit(s) did not report convergence (their result is used).")
    return notes


def run_simulation(
    config: SimulationConfig | None = None,
    *,
    sweep: tuple[str, Sequence[float]] | None = None,
    auto_sweep: bool = True,
) -> SimulationResult:
    """Run the patent's simulation.

    Parameters
    ----------
    config : SimulationConfig, optional
        Geometry, tables and settings; the defaults are the documented choices.
    sweep : (name, values), optional
        Also run `gap_sweep` over these values of the field `name`.
    auto_sweep : bool, default True
        Without `sweep`, when the gap between conditions 1 and 2 is much smaller than
        the patent's, sweep ``config.gap_sweep_spacing_cm`` until it reaches it.

    Returns
    -------
    SimulationResult

    Raises
    ------
    BRDFModelError
        For an invalid configuration (e.g. rays off the grid, parameters out of range).
    """
    config = config or SimulationConfig()
    grid = config.grid()
    view = math.radians(config.view_deg)
    test_params = parameter_combinations(WARD, config.test_parameters)
    truth = WARD.evaluate(grid.radians, view, **test_params)
    pixels = _simulate_pixels(config, test_params)

    # Training first: it checks that every ray lies on the grid before the slow fits run.
    start = time.perf_counter()
    H = system_matrix(config.illuminations(), grid, config.sensitivity)
    training = sample_brdfs(WARD, grid, config.view_deg, config.training_parameters)
    estimator = train("wiener", H, training, noise=config.noise_model())
    training_seconds = time.perf_counter() - start

    conditions = [
        _fit_condition(
            "1", "Ward fit, light distribution ignored", "ignored", config, pixels, grid, truth
        ),
        _fit_condition(
            "2", "Ward fit, light distribution modelled", "modelled", config, pixels, grid, truth
        ),
    ]
    wiener, seconds = _median_seconds(lambda: estimator.estimate(pixels), config.timing_repeats)
    rmse, per_pattern = _rmse(wiener, truth)
    conditions.append(
        ConditionResult(
            name="3",
            method="Wiener estimation",
            brdf=np.asarray(wiener),
            rmse=rmse,
            pattern_rmse=per_pattern,
            seconds=seconds,
            training_seconds=training_seconds,
        )
    )
    model_fit = _model_fit_condition(config, pixels, grid, truth)
    if model_fit is not None:
        conditions.append(model_fit)

    rows: list[dict[str, Any]] = []
    sweep_name = None
    if sweep is not None:
        sweep_name, values = sweep
        rows = gap_sweep(config, sweep_name, values)
    elif auto_sweep:
        gap = conditions[0].rmse / conditions[1].rmse if conditions[1].rmse > 0 else math.inf
        if gap < _SMALL_GAP_FRACTION * _PATENT_GAP and config.gap_sweep_spacing_cm:
            sweep_name = "spacing_cm"
            rows = gap_sweep(
                config, sweep_name, config.gap_sweep_spacing_cm, stop_at_patent_gap=True
            )

    return SimulationResult(
        config=config,
        grid=grid,
        test_parameters=test_params,
        truth=truth,
        training=training,
        pixels=pixels,
        conditions=tuple(conditions),
        notes=tuple(_notes(config, conditions, rows, sweep_name)),
        sweep=tuple(rows),
    )


if __name__ == "__main__":
    # the command line is models.simulation_report's; the experiment stays here
    from models.simulation_report import main

    sys.exit(main())
