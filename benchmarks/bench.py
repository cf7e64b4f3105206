"""Throughput benchmarks of the numerical core: ``python -m benchmarks.bench``.

Prints figures, never asserts on them (timings belong in benchmarks, not tests):

- ``apply``: applying a trained Wiener estimator (n = 90 angles, m = 7 illuminations) to
  4 million float32 pixels, in Mpx/s, beside the rate of merely copying the same output
  bytes (a memory-bound ``np.copyto`` between two preallocated (P, n) float32 arrays) and
  of merely writing them (``fill``), measured in the same run, interleaved; and the ratio
  of the estimate's rate to the copy's (goal >= 0.5).
- ``train``: training ``wiener`` and ``wiener_affine`` with 100,000 sample BRDFs,
  n = 181, m = 16, in seconds (goal < 1 s).

Every figure is the best of ``--repeat`` runs, so a machine shared with other work shows
its uncontended speed as closely as it can.

Offers
------
- `Figure`, `BenchConfig`, `Benchmark`: a measured figure, the run's settings, and the
  signature of a benchmark function ``(BenchConfig) -> list[Figure]``.
- `best_times`: interleaved best-of-n wall times of several callables.
- `BENCHMARKS`: the built-in benchmarks by name; `plugin_names`: the plugins found.
- `run`, `format_figures`, `main`.

Plugin hook: a module ``benchmarks/bench_<name>.py`` that defines
``BENCHMARKS: Mapping[str, Benchmark]`` is a plugin called ``<name>``; ``--only <name>``
imports it and runs its benchmarks (it can reuse `best_times`, `Figure` and
`BenchConfig`). Plugins are found without importing them and are imported only when
selected, so a plain ``python -m benchmarks.bench`` runs none of their import-time code.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import pkgutil
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.baseline import BASELINE_PATH, Baseline, load_baseline, record_baseline
from models.estimators import train
from models.grid import AngleGrid
from models.lights import SourceArray
from models.reflectance import sample_brdfs
from models.system import system_matrix

__all__ = [
    "BENCHMARKS",
    "BenchConfig",
    "Benchmark",
    "Figure",
    "bench_apply",
    "bench_train",
    "best_times",
    "format_figures",
    "main",
    "plugin_names",
    "run",
]

VIEW_DEG = 45.0

_BLAS_THREADS_ENV = {
    name: os.environ.get(name) for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
}
"""The BLAS thread settings NumPy was loaded with (read before any plugin can set them)."""


@dataclass(frozen=True)
class Figure:
    """One measured figure.

    Attributes
    ----------
    benchmark : str
        The benchmark that measured it.
    name : str
        What was measured.
    value : float
        The figure.
    unit : str
        Its unit (``Mpx/s``, ``s``, ``GB/s``, ``ratio``).
    goal : str
        The target, e.g. ``">= 0.5"`` (empty if none).
    met : bool or None
        Whether the goal was met (None if there is no goal).
    key : str
        A stable identifier for programs (tests) that look a figure up; the name is for
        readers and may change ("" when nothing looks it up).
    """

    benchmark: str
    name: str
    value: float
    unit: str
    goal: str = ""
    met: bool | None = None
    key: str = ""


@dataclass(frozen=True)
class BenchConfig:
    """Settings of a benchmark run.

    Attributes
    ----------
    repeat : int
        Runs per measurement; the best is reported.
    pixels : int
        Pixels for the ``apply`` benchmark.
    samples : int
        Training samples for the ``train`` benchmark.
    seed : int
        Seed of the random inputs.
    """

    repeat: int = 5
    pixels: int = 4_000_000
    samples: int = 100_000
    seed: int = 0


Benchmark = Callable[[BenchConfig], list[Figure]]


def best_times(functions: Mapping[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Return the best wall time in seconds of each callable over `repeat` rounds.

    The callables run interleaved, one of each per round, so a change of load on a shared
    machine affects them alike.

    Parameters
    ----------
    functions : mapping of str to callable
        The callables to time, by name.
    repeat : int
        Rounds, >= 1.

    Returns
    -------
    dict of str to float
    """
    best = dict.fromkeys(functions, float("inf"))
    for _ in range(max(1, repeat)):
        for name, function in functions.items():
            start = time.perf_counter()
            function()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def _rig(m: int, grid: AngleGrid, low_deg: float, high_deg: float) -> list[SourceArray]:
    """m of the patent's source arrays (5 sources 0.17 cm apart, 10 cm away)."""
    return [SourceArray(float(c), 10.0) for c in np.linspace(low_deg, high_deg, m)]


def _ward_samples(grid: AngleGrid, count_per_axis: tuple[int, int, int]) -> np.ndarray:
    a, b, c = count_per_axis
    return sample_brdfs(
        "ward",
        grid,
        VIEW_DEG,
        {
            "rho_d": np.linspace(0.02, 0.9, a),
            "rho_s": np.linspace(0.0, 0.8, b),
            "alpha": np.geomspace(0.04, 0.6, c),
        },
    )


def bench_apply(config: BenchConfig) -> list[Figure]:
    """Estimate speed against the memory-bound copy of the same output (n = 90, m = 7)."""
    grid = AngleGrid.from_range(0, 89, 1)
    H = system_matrix(_rig(7, grid, 8.0, 80.0), grid)
    wiener = train("wiener", H, _ward_samples(grid, (6, 6, 10)), {"relative": 0.02}, grid)
    affine = train("wiener_affine", H, _ward_samples(grid, (6, 6, 10)), {"relative": 0.02}, grid)
    P, n = config.pixels, grid.n
    rng = np.random.default_rng(config.seed)
    v = rng.uniform(0.0, 0.2, (P, 7)).astype(np.float32)
    out = np.empty((P, n), dtype=np.float32)
    source = np.empty_like(out)
    out.fill(0.0)  # touch every page before timing
    source.fill(1.0)
    times = best_times(
        {
            "copy": lambda: np.copyto(out, source),
            "write": lambda: out.fill(0.5),
            "wiener": lambda: wiener.estimate(v, out=out),
            "affine": lambda: affine.estimate(v, out=out),
            "single_gemm": lambda: np.matmul(v, wiener.W.T.astype(np.float32), out=out),
        },
        config.repeat,
    )
    times["allocating"] = best_times({"a": lambda: wiener.estimate(v)}, config.repeat)["a"]
    rate = {name: P / t / 1e6 for name, t in times.items()}
    ratio = rate["wiener"] / rate["copy"]
    output_gb = out.nbytes / 1e9
    name = "apply"
    return [
        Figure(
            name, f"estimate, wiener, float32, P={P}, n={n}, m=7, into out", rate["wiener"], "Mpx/s"
        ),
        Figure(name, "estimate, wiener_affine (W v + b), into out", rate["affine"], "Mpx/s"),
        Figure(name, "estimate, wiener, allocating its result", rate["allocating"], "Mpx/s"),
        Figure(
            name, "one np.matmul(v, W^t, out=out) call, for reference", rate["single_gemm"], "Mpx/s"
        ),
        Figure(name, "memory-bound copy of the output bytes (np.copyto)", rate["copy"], "Mpx/s"),
        Figure(name, "  as bandwidth (read + write)", 2 * output_gb / times["copy"], "GB/s"),
        Figure(name, "memory-bound write of the output bytes (fill)", rate["write"], "Mpx/s"),
        Figure(name, "estimate rate / copy rate", ratio, "ratio", ">= 0.5", ratio >= 0.5),
    ]


def bench_train(config: BenchConfig) -> list[Figure]:
    """Training time with many samples (n = 181, m = 16)."""
    grid = AngleGrid.from_list(np.linspace(-88.0, 88.0, 181))
    H = system_matrix(_rig(16, grid, -80.0, 80.0), grid)
    per_axis = max(2, round(config.samples ** (1 / 3)))
    samples = _ward_samples(grid, (per_axis, per_axis, per_axis + 1))
    samples = np.resize(samples, (config.samples, grid.n))  # exactly the count asked for
    noise = {"relative": 0.02}
    times = best_times(
        {
            method: (lambda method=method: train(method, H, samples, noise, grid))
            for method in ("wiener", "wiener_affine")
        },
        config.repeat,
    )
    label = f"N={config.samples}, n={grid.n}, m=16"
    return [
        Figure(
            "train", f"train wiener, {label}", times["wiener"], "s", "< 1", times["wiener"] < 1.0
        ),
        Figure(
            "train",
            f"train wiener_affine, {label}",
            times["wiener_affine"],
            "s",
            "< 1",
            times["wiener_affine"] < 1.0,
        ),
    ]


BENCHMARKS: dict[str, Benchmark] = {"apply": bench_apply, "train": bench_train}
"""The built-in benchmarks by name."""


_PLUGIN_PREFIX = "bench_"


def plugin_names() -> list[str]:
    """Names of the benchmark plugins: ``X`` for each module ``benchmarks/bench_X.py``.

    The modules are found on disk, not imported: a plugin's import side effects (such
    as setting BLAS thread variables) happen only when it is selected.
    """
    import benchmarks

    return sorted(
        info.name.removeprefix(_PLUGIN_PREFIX)
        for info in pkgutil.iter_modules(benchmarks.__path__)
        if info.name.startswith(_PLUGIN_PREFIX)
    )


def _plugin_benchmarks(name: str) -> dict[str, Benchmark]:
    """Import ``benchmarks.bench_<name>`` and return its ``BENCHMARKS``."""
    module = importlib.import_module(f"benchmarks.{_PLUGIN_PREFIX}{name}")
    found = getattr(module, "BENCHMARKS", None)
    if not isinstance(found, Mapping) or not found:
        raise KeyError(
            f"benchmark plugin benchmarks.{_PLUGIN_PREFIX}{name} defines no BENCHMARKS; run it "
            f"on its own with python -m benchmarks.{_PLUGIN_PREFIX}{name}"
        )
    return dict(found)


def run(names: Sequence[str] | None = None, config: BenchConfig | None = None) -> list[Figure]:
    """Run benchmarks and return their figures.

    Parameters
    ----------
    names : sequence of str, optional
        Built-in benchmarks (keys of `BENCHMARKS`) and plugins (`plugin_names`; each runs
        all the benchmarks its module defines). Default: the built-in benchmarks only,
        so no plugin is imported.
    config : BenchConfig, optional

    Raises
    ------
    KeyError
        For an unknown name, or a plugin that defines no ``BENCHMARKS``.
    """
    config = config or BenchConfig()
    selected = list(BENCHMARKS) if not names else list(names)
    plugins = plugin_names()
    unknown = [name for name in selected if name not in BENCHMARKS and name not in plugins]
    if unknown:
        raise KeyError(
            f"unknown benchmark(s) {unknown}; built-in: {sorted(BENCHMARKS)}, plugins: {plugins}"
        )
    figures: list[Figure] = []
    for name in selected:
        if name in BENCHMARKS:
            figures.extend(BENCHMARKS[name](config))
            continue
        for benchmark in _plugin_benchmarks(name).values():
            figures.extend(benchmark(config))
    return figures


def _machine() -> dict[str, Any]:
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpus": os.cpu_count(),
        "load_average_1min": None if load is None else round(load[0], 2),
        "blas_threads_env": {k: v for k, v in _BLAS_THREADS_ENV.items() if v is not None},
    }


def format_figures(
    figures: Sequence[Figure], baselines: Mapping[str, Baseline] | None = None
) -> str:
    """Return the figures as an aligned text table.

    With ``baselines`` (benchmark name -> `benchmarks.baseline.Baseline`), a "vs baseline"
    column shows each figure over the recorded one ("-" where none was recorded).
    """
    width = max((len(f.name) for f in figures), default=10)
    header = f"{'benchmark':<10} {'figure':<{width}} {'value':>10} {'unit':<6}"
    if baselines is not None:
        header += f" {'vs baseline':<22}"
    lines = [header + " goal"]
    for f in figures:
        goal = "" if not f.goal else f"{f.goal} ({'met' if f.met else 'NOT met'})"
        line = f"{f.benchmark:<10} {f.name:<{width}} {f.value:>10.4g} {f.unit:<6}"
        if baselines is not None:
            base = baselines.get(f.benchmark)
            line += f" {'-' if base is None else base.column(f.name, f.value, f.unit):<22}"
        lines.append(f"{line} {goal}")
    return "\n".join(lines)


def _baseline_settings(config: BenchConfig) -> dict[str, Any]:
    """What the figures depend on (not how often they were measured)."""
    return {k: v for k, v in dataclasses.asdict(config).items() if k != "repeat"}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench [--only NAME ...] [--repeat N] [--json]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        help="benchmarks or plugins to run (default: the built-in benchmarks)",
    )
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    parser.add_argument("--repeat", type=int, default=BenchConfig.repeat, help="runs per figure")
    parser.add_argument("--pixels", type=int, default=BenchConfig.pixels, help="pixels for apply")
    parser.add_argument(
        "--samples", type=int, default=BenchConfig.samples, help="samples for train"
    )
    parser.add_argument("--seed", type=int, default=BenchConfig.seed)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--baseline",
        type=Path,
        default=BASELINE_PATH,
        help="recorded figures of the last release, printed beside these (vs baseline)",
    )
    parser.add_argument(
        "--record-baseline",
        action="store_true",
        help="write this run's figures into --baseline as the figures to compare against",
    )
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join([*BENCHMARKS, *(f"{name} (plugin)" for name in plugin_names())]))
        return 0
    if args.repeat < 1 or args.pixels < 1 or args.samples < 2:
        parser.error("--repeat and --pixels must be >= 1, --samples >= 2")
    config = BenchConfig(
        repeat=args.repeat, pixels=args.pixels, samples=args.samples, seed=args.seed
    )
    try:
        figures = run(args.only, config)
    except KeyError as exc:
        parser.error(str(exc))
    machine = _machine()
    if args.json:
        print(
            json.dumps(
                {
                    "machine": machine,
                    "config": dataclasses.asdict(config),
                    "figures": [dataclasses.asdict(f) for f in figures],
                },
                indent=2,
            )
        )
    else:
        # a baseline measured with other settings would compare other figures
        settings = _baseline_settings(config)
        baselines = {}
        for name in {f.benchmark for f in figures}:
            base = load_baseline(f"bench.{name}", args.baseline)
            if base is not None and base.matches(settings):
                baselines[name] = base
        print("machine: " + ", ".join(f"{k}={v}" for k, v in machine.items()))
        print(f"best of {config.repeat} runs each")
        print(format_figures(figures, baselines))
        for name, base in sorted(baselines.items()):
            print(
                f"(vs baseline, {name}: above 1 better; recorded at {base.where}; "
                f"this run at load {os.getloadavg()[0]:.1f})"
            )
    if args.record_baseline:
        for name in sorted({f.benchmark for f in figures}):
            values = {f.name: f.value for f in figures if f.benchmark == name}
            record_baseline(f"bench.{name}", values, _baseline_settings(config), args.baseline)
        print(f"recorded these figures as the baseline in {args.baseline}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
