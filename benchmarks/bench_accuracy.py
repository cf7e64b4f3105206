"""Accuracy on real materials: ``python -m benchmarks.bench_accuracy`` (issue 10, section 5).

Held-out test materials of several families, each drawn at random (scrambled Sobol,
fixed seeds, ranges inside the families' priors but never the training grid points),
rendered through the ray-exact forward model of the patent rig
(`models.simulation.SimulationConfig`: 7 arrays of 5 sources 0.17 cm apart at 10 cm,
view 45 degrees) with 1 % relative noise, and estimated by

- ``wiener, Ward prior``: plain Wiener (eq. 22) trained on the ``ward-patent`` prior;
- ``wiener, own prior`` (the oracle): plain Wiener trained on the test family's own
  prior component (the one of ``common-materials`` the family belongs to);
- ``wiener, pooled``: plain Wiener trained on all of ``common-materials`` pooled into one
  set (one Gaussian);
- ``wiener_mixture``: the Gaussian-mixture estimator of ``common-materials``, one
  component per family, no family label given;
- ``wiener_mixture, common-materials-2``: the same with the default prior, which adds
  the shiny components of ``polished`` (what covering the tail costs in the middle; the
  goals below stay those of ``common-materials``);
- ``model_fit ward``: the per-pixel Ward fit (`models.model_fit`), bounded by the Ward
  prior's ranges;
- ``model_fit auto``: the per-pixel fit of the best family, when `models.model_fit`
  offers it.

It prints the RMSE (over the test materials and the grid's angles) of each, then the
throughput of ``wiener`` and ``wiener_mixture`` on one million float32 pixels on one
thread (BLAS limited to one thread with threadpoolctl, ``workers=1``) in the same run,
and checks the goals: on every family ``wiener_mixture`` within 1.25x of the oracle or
within 0.01 of it, whichever is looser; on Ward at most 5 % worse than the Ward-prior
Wiener; at least 1/4 of plain Wiener's throughput.

The tail (issue 18, item 5): the 24 reference materials of `benchmarks.materials` (chalk
to mirror, 32 instances each; synthetic stand-ins, the tree holds no measured set),
rendered the same way, and the RMSE of each instance (over the grid's angles) for plain
``wiener`` and ``wiener_mixture`` trained on each named prior of `TAIL_PRIORS`, beside a
Wiener trained on the other reference materials (leave one material out: every
material's instances are estimated by a Wiener that never saw that material). It prints
the 50th, 90th and 99th percentiles and the mean of those RMSEs, and on the mirror-like
materials (`benchmarks.materials.SHINY`) the ratio of the estimate's energy (its integral
over the grid) to the truth's: a rig cannot resolve a lobe narrower than its
illuminations, so what an estimate can get right is that energy, and a ratio far from 1
is the wrong scale. ``--tail-only`` prints the tail alone.

Offers
------
- `TestFamily`, `TEST_FAMILIES`: the held-out test materials and their own priors.
- `AccuracyResult`, `run_accuracy`, `format_table`, `main`.
- `TailResult`, `TAIL_PRIORS`, `PERCENTILES`, `reference_renders`, `instance_rmse`,
  `energy_ratio`, `run_tail`, `format_tail`: the tail on the reference materials.
- `BENCHMARKS`: the `benchmarks.bench` plugin hook (``python -m benchmarks.bench --only
  accuracy``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from benchmarks.bench import BenchConfig, Benchmark, Figure
from benchmarks.materials import REFERENCE_MATERIALS, SHINY
from models.estimators import train
from models.lights import ray_matrix
from models.noise import RelativeNoise
from models.priors import DEFAULT_PRIOR, get_prior
from models.sample_sets import SampleSet, sample_set
from models.simulation import SimulationConfig

__all__ = [
    "BENCHMARKS",
    "NOISE",
    "PERCENTILES",
    "TAIL_PRIORS",
    "TEST_FAMILIES",
    "AccuracyResult",
    "TailResult",
    "TestFamily",
    "energy_ratio",
    "format_table",
    "format_tail",
    "instance_rmse",
    "main",
    "reference_renders",
    "run_accuracy",
    "run_tail",
]

NOISE = 0.01
"""Relative camera noise of the test pixels and of every estimator's noise model."""

TEST_COUNT = 256
"""Held-out materials per family."""

THROUGHPUT_PIXELS = 1_000_000

GOAL_RATIO = 1.25
GOAL_ABSOLUTE = 0.01
GOAL_WARD = 1.05
GOAL_THROUGHPUT = 0.25

TAIL_PRIORS = ("ward-patent", "common-materials", DEFAULT_PRIOR)
"""The named priors of the tail table: the patent's, the default before issue 18's item 5
(the same run's "before") and the default."""

PERCENTILES = (50, 90, 99)
"""The percentiles of the instances' RMSE the tail table prints."""

LEAVE_ONE_OUT = "wiener, other reference materials"
"""The tail's reference row: a Wiener trained on every reference material but the one
estimated."""


@dataclass(frozen=True)
class TestFamily:
    """Held-out test materials of one family and the prior component they belong to.

    Attributes
    ----------
    name : str
        The row's name.
    samples : mapping
        The test materials' sample-set spec (random draws, their own seed).
    own : str
        The label of the ``common-materials`` component that is the family's own prior.
    """

    name: str
    samples: Mapping[str, Any]
    own: str

    __test__ = False  # not a pytest class


def _random(model: str, ranges: Mapping[str, Any], seed: int) -> dict[str, Any]:
    return {"model": model, "ranges": dict(ranges), "count": TEST_COUNT, "seed": seed}


TEST_FAMILIES: tuple[TestFamily, ...] = (
    TestFamily(
        "Ward",
        _random("ward", {"rho_d": [0.1, 0.7], "rho_s": [0.1, 0.9], "alpha": [0.1, 0.35]}, 101),
        "ward-patent",
    ),
    TestFamily(
        "GGX (dielectric)",
        _random(
            "ggx",
            {"rho_d": [0.05, 0.8], "rho_s": [0.1, 0.9], "alpha": [0.08, 0.4], "f0": [0.03, 0.08]},
            102,
        ),
        "dielectric-ggx",
    ),
    TestFamily(
        "Cook-Torrance",
        _random(
            "cook_torrance",
            {"rho_d": [0.05, 0.8], "rho_s": [0.1, 0.9], "m": [0.08, 0.4], "f0": [0.03, 0.08]},
            103,
        ),
        "dielectric-cook-torrance",
    ),
    TestFamily(
        "metal (GGX)",
        _random(
            "ggx",
            {"rho_d": 0.0, "rho_s": [0.3, 0.9], "alpha": [0.1, 0.4], "f0": [0.6, 0.95]},
            104,
        ),
        "metal",
    ),
    TestFamily(
        "two-lobe layered",
        {
            "lobes": [
                {"model": "lambert", "ranges": {"rho_d": [0.05, 0.5]}},
                {"model": "ward", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.22, 0.4]}},
                {"model": "ward", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.07, 0.14]}},
            ],
            "count": TEST_COUNT,
            "seed": 105,
        },
        "two-lobe",
    ),
    TestFamily(
        "Oren-Nayar + weak lobe",
        {
            "lobes": [
                {"model": "oren_nayar", "ranges": {"rho_d": [0.1, 0.9], "sigma": [0.1, 0.7]}},
                {"model": "ward", "ranges": {"rho_s": [0.005, 0.05], "alpha": [0.2, 0.45]}},
            ],
            "count": TEST_COUNT,
            "seed": 106,
        },
        "rough-diffuse",
    ),
    TestFamily("Lambertian", _random("lambert", {"rho_d": [0.05, 0.95]}, 107), "lambert"),
)
"""The held-out test materials, one row each."""


@dataclass
class AccuracyResult:
    """The table: RMSE by family and method, throughput and goals.

    Attributes
    ----------
    methods : list of str
        Column names.
    rmse : dict of str to dict of str to float or None
        ``rmse[family][method]`` (None: the method is not available).
    throughput : dict of str to float
        Mpx/s of ``wiener`` and ``wiener_mixture``.
    goals : list of (str, bool)
        Each goal and whether it was met.
    notes : list of str
    """

    methods: list[str]
    rmse: dict[str, dict[str, float | None]] = field(default_factory=dict)
    throughput: dict[str, float] = field(default_factory=dict)
    goals: list[tuple[str, bool]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _render(
    samples: SampleSet, config: SimulationConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy ray-exact pixels (N, m) and the true BRDFs on the grid (N, n)."""
    view = math.radians(config.view_deg)
    theta, A = ray_matrix(config.illuminations())
    clean = config.sensitivity * (samples.evaluate(theta, view) @ A.T)
    return RelativeNoise(NOISE).sample(clean, rng), samples.brdfs(config.grid(), config.view_deg)


def _rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(estimate, dtype=np.float64) - truth) ** 2)))


def _model_fit(family: str, config: SimulationConfig) -> Any:
    from models.model_fit import train_model_fit

    parameters = {k: [min(v), max(v)] for k, v in config.training_parameters.items()}
    return train_model_fit(
        family,
        config.illuminations(),
        config.grid(),
        config.view_deg,
        config.sensitivity,
        parameters=parameters if family == "ward" else None,
        noise={"relative": NOISE},
    )


def run_accuracy(
    families: Sequence[TestFamily] = TEST_FAMILIES,
    *,
    throughput_pixels: int = THROUGHPUT_PIXELS,
    repeat: int = 3,
    model_fit: bool = True,
) -> AccuracyResult:
    """Measure the table (see the module docstring).

    Parameters
    ----------
    families : sequence of TestFamily
    throughput_pixels : int
        Pixels of the throughput figures (0: skip them).
    repeat : int
        Timing runs; the best is kept.
    model_fit : bool
        Whether to run the (slower) model_fit columns.
    """
    config = SimulationConfig()
    grid = config.grid()
    from models.system import system_matrix

    H = system_matrix(config.illuminations(), grid, config.sensitivity)
    noise = {"relative": NOISE}
    prior = get_prior("common-materials")
    labels = [label for label, _ in prior.components]
    sets = {label: s.brdfs(grid, config.view_deg) for label, s in prior.components}
    ward = train("wiener", H, sets["ward-patent"], noise, grid)
    pooled = train("wiener", H, np.concatenate(list(sets.values())), noise, grid)
    mixture = train("wiener_mixture", H, list(sets.values()), noise, grid, labels=labels)
    own = {label: train("wiener", H, values, noise, grid) for label, values in sets.items()}
    default = get_prior(DEFAULT_PRIOR)
    default_mixture = train(
        "wiener_mixture", H, [s.brdfs(grid, config.view_deg) for _, s in default.components],
        noise, grid, labels=[label for label, _ in default.components],
    )  # fmt: skip
    estimators: dict[str, Any] = {
        "wiener, Ward prior": ward.estimate,
        "wiener, own prior": None,
        "wiener, pooled": pooled.estimate,
        "wiener_mixture": mixture.estimate,
        f"wiener_mixture, {DEFAULT_PRIOR}": default_mixture.estimate,
    }
    result = AccuracyResult(methods=[*estimators, "model_fit ward", "model_fit auto"])
    fits: dict[str, Any] = {}
    if model_fit:
        fits["model_fit ward"] = _model_fit("ward", config)
        try:
            fits["model_fit auto"] = _model_fit("auto", config)
        except Exception as exc:  # the family "auto" is teammate work (issue 10, section 3)
            result.notes.append(f"model_fit auto not available: {exc}"[:200])
    rng = np.random.default_rng(20260)
    for family in families:
        pixels, truth = _render(sample_set(family.samples), config, rng)
        row: dict[str, float | None] = {}
        for name, estimate in estimators.items():
            if name == "wiener, own prior":
                row[name] = _rmse(own[family.own].estimate(pixels), truth)
            else:
                row[name] = _rmse(estimate(pixels), truth)
        for name in ("model_fit ward", "model_fit auto"):
            fit = fits.get(name)
            row[name] = None if fit is None else _rmse(fit.estimate(pixels).brdf, truth)
        result.rmse[family.name] = row
        oracle, got = row["wiener, own prior"], row["wiener_mixture"]
        assert oracle is not None and got is not None
        bound = max(GOAL_RATIO * oracle, oracle + GOAL_ABSOLUTE)
        result.goals.append(
            (f"{family.name}: mixture {got:.4f} <= max(1.25 x, +0.01) of oracle = {bound:.4f}",
             got <= bound)
        )  # fmt: skip
        if family.own == "ward-patent":
            limit = GOAL_WARD * row["wiener, Ward prior"]  # type: ignore[operator]
            result.goals.append(
                (f"{family.name}: mixture {got:.4f} <= 1.05 x Ward-prior wiener = {limit:.4f}",
                 got <= limit)
            )  # fmt: skip
    if throughput_pixels > 0:
        rng = np.random.default_rng(1)
        v = np.concatenate(
            [_render(sample_set(f.samples), config, rng)[0] for f in families]
        ).astype(np.float32)
        v = v[rng.integers(0, v.shape[0], throughput_pixels)]
        out = np.empty((throughput_pixels, grid.n), dtype=np.float32)
        out.fill(0.0)
        best = {"wiener": math.inf, "wiener_mixture": math.inf}
        with threadpool_limits(limits=1):
            for _ in range(max(1, repeat)):
                for name, estimator in (("wiener", ward), ("wiener_mixture", mixture)):
                    start = time.perf_counter()
                    estimator.estimate(v, out=out, workers=1)
                    best[name] = min(best[name], time.perf_counter() - start)
        result.throughput = {k: throughput_pixels / t / 1e6 for k, t in best.items()}
        ratio = result.throughput["wiener_mixture"] / result.throughput["wiener"]
        result.throughput["ratio"] = ratio
        result.goals.append((f"throughput ratio {ratio:.3f} >= 0.25 (K = {mixture.K})",
                             ratio >= GOAL_THROUGHPUT))  # fmt: skip
    return result


def format_table(result: AccuracyResult) -> str:
    """The result as a Markdown table, throughput and goals."""
    header = "| test materials | " + " | ".join(result.methods) + " |"
    lines = [header, "|" + "---|" * (len(result.methods) + 1)]
    for family, row in result.rmse.items():
        cells = ["n/a" if row.get(m) is None else f"{row[m]:.4f}" for m in result.methods]
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    if result.throughput:
        t = result.throughput
        lines += [
            "",
            f"throughput, {THROUGHPUT_PIXELS // 1_000_000}M float32 pixels, one thread: "
            f"wiener {t['wiener']:.1f} Mpx/s, wiener_mixture {t['wiener_mixture']:.1f} Mpx/s, "
            f"ratio {t['ratio']:.3f}",
        ]
    lines += ["", "goals:"]
    lines += [f"- [{'met' if met else 'NOT met'}] {text}" for text, met in result.goals]
    lines += [f"- note: {note}" for note in result.notes]
    return "\n".join(lines)


@dataclass
class TailResult:
    """The tail table: RMSE percentiles and shiny energy ratios by prior and method.

    Attributes
    ----------
    rmse : dict of str to ndarray
        Each row's RMSE of every reference instance (material-major, `REFERENCE_MATERIALS`
        order), by row name (``"PRIOR, METHOD"`` or `LEAVE_ONE_OUT`).
    energy : dict of str to ndarray
        Each row's energy ratios (estimate over truth) on the `SHINY` instances.
    """

    rmse: dict[str, np.ndarray] = field(default_factory=dict)
    energy: dict[str, np.ndarray] = field(default_factory=dict)

    def percentiles(self, row: str) -> dict[int, float]:
        """The `PERCENTILES` of a row's instance RMSEs."""
        values = np.percentile(self.rmse[row], PERCENTILES)
        return {p: float(v) for p, v in zip(PERCENTILES, values, strict=True)}


def reference_renders(
    config: SimulationConfig, rng: np.random.Generator
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Noisy ray-exact pixels (32, m) and true BRDFs (32, n) of each reference material."""
    return {m.name: _render(sample_set(m.samples), config, rng) for m in REFERENCE_MATERIALS}


def instance_rmse(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N,) RMSE over the angles of each estimated BRDF (N, n) against the truth."""
    error = np.asarray(estimate, dtype=np.float64) - truth
    return np.sqrt(np.mean(error * error, axis=-1))


def energy_ratio(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N,) the estimate's integral over the grid's angles over the truth's (same grid)."""
    return np.sum(np.asarray(estimate, dtype=np.float64), axis=-1) / np.sum(truth, axis=-1)


def _tail_estimators(
    H: np.ndarray, config: SimulationConfig, priors: Sequence[str]
) -> dict[str, Any]:
    """``wiener`` and ``wiener_mixture`` of each named prior, by row name."""
    grid, noise = config.grid(), {"relative": NOISE}
    out: dict[str, Any] = {}
    for name in priors:
        prior = get_prior(name)
        sets = [s.brdfs(grid, config.view_deg) for _, s in prior.components]
        out[f"{name}, wiener"] = train("wiener", H, np.concatenate(sets), noise, grid)
        if len(sets) > 1:
            labels = [label for label, _ in prior.components]
            out[f"{name}, wiener_mixture"] = train(
                "wiener_mixture", H, sets, noise, grid, labels=labels
            )
    return out


def run_tail(priors: Sequence[str] = TAIL_PRIORS, *, seed: int = 20261) -> TailResult:
    """Measure the tail table on the reference materials (see the module docstring)."""
    from models.system import system_matrix

    config = SimulationConfig()
    grid = config.grid()
    H = system_matrix(config.illuminations(), grid, config.sensitivity)
    renders = reference_renders(config, np.random.default_rng(seed))
    result = TailResult()
    for row, estimator in _tail_estimators(H, config, priors).items():
        estimates = {k: estimator.estimate(v) for k, (v, _) in renders.items()}
        result.rmse[row] = np.concatenate(
            [instance_rmse(estimates[k], t) for k, (_, t) in renders.items()]
        )
        result.energy[row] = np.concatenate(
            [energy_ratio(estimates[k], renders[k][1]) for k in renders if k in SHINY]
        )
    rmse, energy = [], []
    for name, (v, truth) in renders.items():
        others = np.concatenate([t for k, (_, t) in renders.items() if k != name])
        estimate = train("wiener", H, others, {"relative": NOISE}, grid).estimate(v)
        rmse.append(instance_rmse(estimate, truth))
        if name in SHINY:
            energy.append(energy_ratio(estimate, truth))
    result.rmse[LEAVE_ONE_OUT] = np.concatenate(rmse)
    result.energy[LEAVE_ONE_OUT] = np.concatenate(energy)
    return result


def format_tail(result: TailResult) -> str:
    """The tail as a Markdown table."""
    count = len(REFERENCE_MATERIALS)
    lines = [
        f"tail: RMSE (luminance factor) of each of the {count} reference materials' instances "
        f"(benchmarks.materials, synthetic), percentiles over all of them; energy = "
        f"integral of the estimate over the truth's on the {len(SHINY)} mirror-like materials",
        "",
        "| prior, method | "
        + " | ".join(f"p{p}" for p in PERCENTILES)
        + " | mean | energy median | energy min | energy max |",
        "|" + "---|" * (len(PERCENTILES) + 5),
    ]
    for row, values in result.rmse.items():
        cells = [f"{v:.3f}" for v in result.percentiles(row).values()]
        ratio = result.energy[row]
        cells += [f"{values.mean():.3f}"]
        cells += [f"{x:.3f}" for x in (np.median(ratio), ratio.min(), ratio.max())]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figures(config: BenchConfig) -> list[Figure]:
    result = run_accuracy(repeat=config.repeat)
    figures = [
        Figure("accuracy", f"RMSE {family}, {method}", value, "rmse")
        for family, row in result.rmse.items()
        for method, value in row.items()
        if value is not None
    ]
    figures += [
        Figure("accuracy", f"throughput {name}", value, "Mpx/s" if name != "ratio" else "ratio")
        for name, value in result.throughput.items()
    ]
    tail = run_tail()
    for row in tail.rmse:
        figures += [
            Figure("accuracy", f"tail RMSE p{p} {row}", value, "rmse")
            for p, value in tail.percentiles(row).items()
        ]
        figures.append(
            Figure("accuracy", f"tail energy median {row}", float(np.median(tail.energy[row])),
                   "ratio")
        )  # fmt: skip
    return figures


BENCHMARKS: Mapping[str, Benchmark] = {"accuracy": _figures}
"""The `benchmarks.bench` plugin hook."""


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_accuracy [--no-model-fit] [--json]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_accuracy", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--pixels", type=int, default=THROUGHPUT_PIXELS,
                        help="pixels of the throughput figures (0: skip)")  # fmt: skip
    parser.add_argument("--repeat", type=int, default=3, help="timing runs (best kept)")
    parser.add_argument("--no-model-fit", action="store_true", help="skip the model_fit columns")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--tail-only", action="store_true",
                        help="print the tail on the reference materials only")  # fmt: skip
    args = parser.parse_args(argv)
    tail = run_tail()
    if args.tail_only:
        if args.json:
            print(json.dumps({row: tail.percentiles(row) for row in tail.rmse}, indent=2))
        else:
            print(format_tail(tail))
        return 0
    result = run_accuracy(
        throughput_pixels=args.pixels, repeat=args.repeat, model_fit=not args.no_model_fit
    )
    if args.json:
        tails = {row: tail.percentiles(row) for row in tail.rmse}
        print(json.dumps({**result.__dict__, "tail": tails}, indent=2))
    else:
        print(format_table(result) + "\n\n" + format_tail(tail))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
