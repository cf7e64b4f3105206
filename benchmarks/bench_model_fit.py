"""Benchmark of model-constrained estimation: a `benchmarks.bench` plugin.

Run it with ``python -m benchmarks.bench --only model_fit`` (beside the other benchmarks, in
their table) or on its own with ``python -m benchmarks.bench_model_fit``. On the patent's
simulation (`models.simulation.SimulationConfig` defaults: 7 illuminations of 5 point
sources 0.17 cm apart at 10 cm, view 45 degrees, 2 % relative noise, the 120 Ward test
patterns, the Ward training table as the fitting range) it measures

- the time per pixel of `models.model_fit.ModelFitEstimator.estimate` on one core for a
  large batch of float32 pixel vectors (the 120 test patterns repeated, each pixel with
  its own noise draw; at most `PIXELS`, one million, the size issue 5 names), returning
  parameters, the BRDF on the grid, residuals and flags (goal: 20 microseconds per pixel
  or less), in wall and process CPU time (on a shared machine the CPU time is the
  steadier figure);
- the RMSE of the BRDFs on the grid against the true patterns over the batch, and on its
  first 120 pixels beside condition 2 (per-pattern `scipy.optimize.least_squares` with
  the ray-exact model, `models.fitting`, with the simulation's settings) on the same
  pixels: the noise is drawn with the simulation's seed, so these are exactly the
  simulation's test pixels; and the speed-up over condition 2 (goal: at least 100).

One core: every timed call runs inside ``threadpoolctl.threadpool_limits(limits=1)``,
which sets the thread count of NumPy's BLAS (OpenBLAS) to one at run time and restores it
afterwards; the rest of the fit is NumPy element-wise and reduction code, which runs on
the calling thread. No environment variable is set, so importing this module changes
nothing for any other module. The figure "BLAS threads while timed" reports the limit
that applied, as threadpoolctl saw it.

The large batch is timed once, after a warm-up (it takes seconds); the 120-pixel fit is
the best of ``BenchConfig.repeat`` runs, and condition 2 is timed once.

The hemisphere case (``--hemisphere``, `bench_model_fit_hemisphere`, issue 18): Ward
pixels under 1 % relative noise at normals tilted up to 40 degrees, seen by a dome of
m = 49 directional lights (seven rings of seven), fitted with the normal
(`models.model_fit.HemisphereFitEstimator`) on a ``--resolution`` degree domain, on one
core: pixels/s in wall and CPU time, the mean normal error and the flagged share. With
``--before DIR`` (a checkout of older code, e.g. ``git worktree add /tmp/before main``)
the same case also runs on that tree's ``models`` in a subprocess, alternating with this
tree's runs, and the ratio of CPU times is printed.

Offers
------
- `BENCHMARKS`: the plugin's benchmarks by name (``"model_fit"``), for `benchmarks.bench`.
- `bench_model_fit`: the benchmark, ``(BenchConfig) -> list[Figure]``.
- `PIXELS`, `GOAL_MICROSECONDS`, `REQUIRED_SPEEDUP`.
- `bench_model_fit_hemisphere`: the hemisphere case, ``(BenchConfig) -> list[Figure]``.
- `main`: the command line (``--pixels``, ``--repeat``, ``--json``, ``--hemisphere``,
  ``--resolution``, ``--before``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from benchmarks.bench import BenchConfig, Benchmark, Figure, best_times, format_figures
from models.fitting import WEIGHTINGS, fit_reflectance
from models.model_fit import train_model_fit
from models.reflectance import WARD, parameter_combinations
from models.simulation import SimulationConfig
from models.system import simulate_exact

__all__ = [
    "BENCHMARKS",
    "GOAL_MICROSECONDS",
    "PIXELS",
    "REQUIRED_SPEEDUP",
    "bench_model_fit",
    "bench_model_fit_hemisphere",
    "main",
]

PIXELS = 1_000_000
"""Largest batch timed: issue 5's figure is per pixel on one million pixels. The fit works
in chunks of 65,536 pixels, so its time per pixel does not change beyond that, and the
larger default of `BenchConfig.pixels` (meant for the memory-bound Wiener apply) would
only make the run longer."""
GOAL_MICROSECONDS = 20.0
"""Goal for the time per pixel on one core (issue 5)."""
REQUIRED_SPEEDUP = 100.0
"""Model fit must be at least this many times faster than condition 2 (issue 5)."""
SAME_RMSE = 1e-6
"""Relative RMSE excess over condition 2 that still counts as the same optimum
(condition 2 stops at its optimiser's tolerance)."""
SAME_COST = 1e-9
"""Relative weighted-cost excess over condition 2 that still counts as "<="."""

_NAME = "model_fit"


def _rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(estimate, dtype=np.float64) - truth) ** 2)))


def _blas_threads() -> int:
    """The largest BLAS thread count in effect (0 if threadpoolctl finds no BLAS)."""
    return max((pool["num_threads"] for pool in threadpool_info()), default=0)


def _fit_condition_2(
    simulation: SimulationConfig, subset: np.ndarray, illuminations: Any, grid: Any
) -> Any:
    """Condition 2 of the simulation (Ward fitted with the light distribution modelled)."""
    return fit_reflectance(
        subset,
        illuminations,
        grid,
        simulation.view_deg,
        family=WARD,
        light_distribution="modelled",
        sensitivity=simulation.sensitivity,
        bounds=simulation.fit_bounds(),
        weighting=simulation.fit_weighting,
        starts=simulation.fit_starts,
        coarse_points=simulation.fit_coarse_points,
    )


def _cost_excess(
    simulation: SimulationConfig,
    subset: np.ndarray,
    illuminations: Any,
    parameters: Any,
    cost_2: np.ndarray,
) -> np.ndarray:
    """Relative excess of model_fit's weighted cost over condition 2's, pattern by pattern."""
    predicted = simulate_exact(
        WARD,
        parameters,
        illuminations,
        simulation.view_deg,
        sensitivity=simulation.sensitivity,
    )
    weighted = (subset - predicted) * WEIGHTINGS[simulation.fit_weighting](subset)
    cost = 0.5 * np.sum(weighted**2, axis=-1)
    return (cost - cost_2) / np.maximum(cost_2, 1e-300)


def bench_model_fit(config: BenchConfig) -> list[Figure]:
    """Model fit against condition 2 on the simulation's test set, on one core.

    Parameters
    ----------
    config : BenchConfig
        ``pixels`` (capped at `PIXELS`, at least the 120 test patterns) is the batch
        timed for microseconds per pixel; ``repeat`` the runs of the 120-pixel fit.

    Returns
    -------
    list of Figure
    """
    simulation = SimulationConfig()
    grid = simulation.grid()
    illuminations = simulation.illuminations()
    test = parameter_combinations(WARD, simulation.test_parameters)
    patterns = test["rho_d"].size
    pixels = max(min(config.pixels, PIXELS), patterns)
    truth = WARD.evaluate(grid.radians, math.radians(simulation.view_deg), **test)
    clean = simulate_exact(
        WARD, test, illuminations, simulation.view_deg, sensitivity=simulation.sensitivity
    )
    pattern_of = np.arange(pixels) % patterns
    noisy = simulation.noise_model().sample(
        clean[pattern_of], np.random.default_rng(simulation.seed)
    )
    v = noisy.astype(np.float32)
    subset = noisy[:patterns]  # the simulation's test pixels (same seed, same draws)

    start = time.perf_counter()
    estimator = train_model_fit(
        WARD,
        illuminations,
        grid,
        simulation.view_deg,
        sensitivity=simulation.sensitivity,
        parameters={name: list(values) for name, values in simulation.training_parameters.items()},
        noise=simulation.noise_model(),
    )
    training_seconds = time.perf_counter() - start

    with threadpool_limits(limits=1):
        threads = _blas_threads()
        estimator.estimate(v[:4096])  # warm up
        wall, cpu = time.perf_counter(), time.process_time()
        batch = estimator.estimate(v)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        small = estimator.estimate(subset)
        small_seconds = best_times({"small": lambda: estimator.estimate(subset)}, config.repeat)
        start = time.perf_counter()
        condition_2 = _fit_condition_2(simulation, subset, illuminations, grid)
        condition_2_seconds = time.perf_counter() - start

    # both minimise the same weighted residual: compare the optima pattern by pattern
    excess = _cost_excess(simulation, subset, illuminations, small.parameters, condition_2.cost)
    lower_or_equal = int(np.count_nonzero(excess <= SAME_COST))
    microseconds = wall / pixels * 1e6
    rmse, rmse_2 = _rmse(small.brdf, truth), _rmse(condition_2.brdf, truth)
    speedup = condition_2_seconds / small_seconds["small"]
    table = estimator.summary["table_size"]
    failures = int(np.count_nonzero(~condition_2.success))
    return [
        Figure(_NAME, f"training (Ward, table of {table} lobe widths)", training_seconds, "s"),
        Figure(_NAME, "BLAS threads while timed", threads, "count", "1", threads == 1, "threads"),
        Figure(
            _NAME,
            f"estimate {pixels:,} float32 pixels, wall time per pixel",
            microseconds,
            "us",
            f"<= {GOAL_MICROSECONDS:g}",
            microseconds <= GOAL_MICROSECONDS,
        ),
        Figure(_NAME, "  process CPU time per pixel", cpu / pixels * 1e6, "us"),
        Figure(_NAME, "  RMSE over the batch", _rmse(batch.brdf, truth[pattern_of]), "rho"),
        Figure(
            _NAME,
            "  pixels flagged",
            int(np.count_nonzero(~batch.converged)),
            "count",
            key="flagged",
        ),
        Figure(_NAME, f"RMSE of model_fit, the {patterns} test pixels", rmse, "rho", key="rmse"),
        Figure(_NAME, "RMSE of condition 2, the same pixels", rmse_2, "rho", key="rmse_2"),
        Figure(
            _NAME,
            "  relative RMSE excess of model_fit over condition 2",
            rmse / rmse_2 - 1.0,
            "ratio",
            f"<= {SAME_RMSE:g}",
            rmse <= rmse_2 * (1.0 + SAME_RMSE),
            "rmse_excess",
        ),
        Figure(
            _NAME,
            "patterns where model_fit's weighted cost <= condition 2's",
            lower_or_equal,
            "count",
            f"{patterns}",
            lower_or_equal == patterns,
            "patterns_no_worse",
        ),
        Figure(_NAME, "  largest relative cost excess", float(excess.max()), "ratio"),
        Figure(_NAME, "condition 2 fits not converged", failures, "count"),
        Figure(_NAME, f"model_fit, {patterns} pixels", small_seconds["small"], "s"),
        Figure(_NAME, f"condition 2, {patterns} pixels", condition_2_seconds, "s"),
        Figure(
            _NAME,
            "speed-up of model_fit over condition 2",
            speedup,
            "x",
            f">= {REQUIRED_SPEEDUP:g}",
            speedup >= REQUIRED_SPEEDUP,
        ),
        Figure(_NAME, "predicted RMSE at training", float(estimator.predicted_rmse), "rho"),
    ]


HEMISPHERE_PIXELS = 4096
"""Pixels of the hemisphere case (its chunks are 65,536 pixels: a few thousand show the
per-pixel cost of the blocked fit; the slow few are finished together per chunk)."""


def _hemisphere_case(resolution_deg: float, pixels: int) -> dict[str, float]:
    """Fit the hemisphere case once on one core: seconds (wall, CPU) and accuracy."""
    from models.directions import hemisphere
    from models.domain import ray_matrix
    from models.lights import DirectionalLight
    from models.reflectance import reflectance_field

    rig = [
        DirectionalLight((math.sin(t) * math.cos(p + t), math.sin(t) * math.sin(p + t),
                          math.cos(t)))
        for t in np.radians([10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0])
        for p in np.radians(np.arange(0.0, 360.0, 360.0 / 7.0))
    ]  # fmt: skip
    rays, A = ray_matrix(rig)
    fit = train_model_fit("ward", rig, hemisphere(resolution_deg), predict=False)
    rng = np.random.default_rng(18)
    tilt = rng.uniform(0.0, math.radians(40.0), pixels)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, pixels)
    normals = np.stack(
        [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=1
    )
    params = {
        "rho_d": rng.uniform(0.1, 0.8, pixels),
        "rho_s": rng.uniform(0.05, 0.5, pixels),
        "alpha": rng.uniform(0.1, 0.4, pixels),
    }
    clean = reflectance_field("ward", rays, normals, (0.0, 0.0, 1.0), **params) @ A.T
    v = (clean * (1.0 + 0.01 * rng.standard_normal(clean.shape))).astype(np.float32)
    with threadpool_limits(limits=1):
        fit.estimate(v[:64])  # warm up
        wall, cpu = time.perf_counter(), time.process_time()
        result = fit.estimate(v)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    cosine = np.clip(np.sum(np.asarray(result.normals) * normals, axis=1), -1.0, 1.0)
    return {
        "wall": wall,
        "cpu": cpu,
        "normal_deg": float(np.degrees(np.arccos(cosine)).mean()),
        "flagged": float(np.mean(~result.converged)),
        "n": float(fit.domain.n),
    }


def _hemisphere_before(tree: str, resolution_deg: float, pixels: int) -> dict[str, float]:
    """`_hemisphere_case` on another tree's ``models`` (a subprocess: one package per
    interpreter), run from this file so the case is the same."""
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})\n"
        "import bench_model_fit as b\n"
        f"print(json.dumps(b._hemisphere_case({resolution_deg!r}, {pixels!r})))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True,
        check=False,
    )  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"the hemisphere case failed on {tree}:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_model_fit_hemisphere(
    config: BenchConfig, resolution_deg: float = 15.0, before: str | None = None
) -> list[Figure]:
    """The hemisphere case (see the module's docstring), ``config.repeat`` alternated
    runs of this tree (and of ``before``'s); the figures are the runs' best CPU time."""
    pixels = max(1, min(config.pixels, PIXELS))
    name = f"{_NAME}_hemisphere"
    runs: dict[str, list[dict[str, float]]] = {"now": [], "before": []}
    for _ in range(max(1, config.repeat)):
        runs["now"].append(_hemisphere_case(resolution_deg, pixels))
        if before is not None:
            runs["before"].append(_hemisphere_before(before, resolution_deg, pixels))
    figures = []
    for label, results in runs.items():
        if not results:
            continue
        best = min(results, key=lambda run: run["cpu"])
        what = f"{pixels:,} pixels, m = 49, {best['n']:.0f} directions ({label})"
        figures += [
            Figure(name, f"{what}: pixels/s (CPU)", pixels / best["cpu"], "px/s", key=label),
            Figure(name, "  CPU time per pixel", best["cpu"] / pixels * 1e6, "us"),
            Figure(name, "  wall time per pixel", best["wall"] / pixels * 1e6, "us"),
            Figure(name, "  mean normal error", best["normal_deg"], "deg"),
            Figure(name, "  pixels flagged", best["flagged"], "ratio"),
        ]
    if runs["before"]:
        now = min(run["cpu"] for run in runs["now"])
        old = min(run["cpu"] for run in runs["before"])
        figures.append(Figure(name, "speed-up over --before (CPU)", old / now, "x", key="speedup"))
    return figures


BENCHMARKS: dict[str, Benchmark] = {_NAME: bench_model_fit}
"""This plugin's benchmarks by name (`benchmarks.bench` runs them with ``--only model_fit``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_model_fit [--pixels N] [--repeat R] [--json]
    [--hemisphere [--resolution DEG] [--before DIR]]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_model_fit",
        description="Time model-constrained estimation on one core against condition 2.",
    )
    parser.add_argument(
        "--pixels", type=int, default=None,
        help=f"batch size timed (at most {PIXELS:,}; hemisphere default {HEMISPHERE_PIXELS:,})",
    )  # fmt: skip
    parser.add_argument(
        "--repeat", type=int, default=BenchConfig.repeat, help="runs of the 120-pixel fit"
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--hemisphere", action="store_true", help="the hemisphere case")
    parser.add_argument("--resolution", type=float, default=15.0, help="its domain, degrees")
    parser.add_argument("--before", default=None, help="a checkout of older code to compare")
    args = parser.parse_args(argv)
    if args.hemisphere:
        pixels = HEMISPHERE_PIXELS if args.pixels is None else args.pixels
    else:
        pixels = PIXELS if args.pixels is None else args.pixels
    if pixels < 1 or args.repeat < 1:
        parser.error("--pixels and --repeat must be >= 1")
    config = BenchConfig(repeat=args.repeat, pixels=pixels)
    if args.hemisphere:
        figures = bench_model_fit_hemisphere(config, args.resolution, args.before)
    else:
        figures = bench_model_fit(config)
    if args.json:
        print(json.dumps([dataclasses.asdict(figure) for figure in figures], indent=2))
    else:
        print(format_figures(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
