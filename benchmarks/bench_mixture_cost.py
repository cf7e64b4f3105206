"""Where ``wiener_mixture``'s time goes: ``python -m benchmarks.bench_mixture_cost`` (issue 20).

On the pixels of `benchmarks.bench_accuracy`'s throughput figure (1M float32 pixels of the
seven test families, shuffled, so every tile mixes components; one thread, BLAS limited
to one thread), interleaved in one process (the machine is shared: ratios within one run
are what counts), it prints in ms per 1M pixels and as a multiple of plain Wiener:

- ``wiener``: `Estimator.estimate` of the Ward-prior Wiener (n x m operator);
- ``wiener_mixture``: `MixtureEstimator.estimate` (K = 7), and its rate over Wiener's;
- ``mixture weights``: the posterior weights alone (the whitening GEMM, log-weights,
  softmax), per tile as the estimator runs them;
- ``dense GEMM, K (m + 1) columns``: the one product a fused kernel without sort or
  scatter would take (every component's [w_k v, w_k] against the stacked [W_k^t; b_k^t]);
- ``affine GEMM, m + 1 columns``: one component's product (a pixel wholly of one
  component), the floor per active component;
- ``features and GEMM as estimated``: what the estimate does after the weights, on the
  mixture's own weights (computed before the timing): the features w_k [v; 1] formed
  component-major per estimator tile and their GEMM (the transposed operand) against the
  stacked operator into the output. Unlike the dense GEMM's figure (random features
  already in rows, in cache) it is the product as the estimator pays for it.

It also prints the mean number of components per pixel whose weight is not dropped. Each
figure is printed as wall time and as the CPU time of the process (``time.process_time``,
best of the runs each): on a loaded machine a wall figure also holds the time the process
waited for a core, so both are printed and compared.
With ``--before REV`` it times, interleaved with the others, the `MixtureEstimator` of
``models/estimators/mixture.py`` and its ``mixture_weights`` as committed at git revision
REV (``git show``), on the same stored estimator: a before/after ratio from one run.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
import types
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from benchmarks.bench_accuracy import NOISE, TEST_FAMILIES, _render
from models.estimators import MixtureEstimator, train
from models.priors import get_prior
from models.sample_sets import sample_set
from models.simulation import SimulationConfig
from models.system import system_matrix

__all__ = ["main", "run_costs"]

_TILE = 1 << 12
"""Pixels per product in the GEMM rows (a tile in cache, as the estimators take)."""


def _best(
    runs: dict[str, Callable[[], object]], repeat: int
) -> tuple[dict[str, float], dict[str, float]]:
    """The best wall and the best CPU seconds of each run, interleaved."""
    wall = dict.fromkeys(runs, math.inf)
    cpu = dict.fromkeys(runs, math.inf)
    for _ in range(max(1, repeat)):
        for name, run in runs.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            run()
            wall[name] = min(wall[name], time.perf_counter() - start)
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
    return wall, cpu


def _module_at(revision: str, name: str) -> types.ModuleType:
    """The module ``models.estimators.<name>`` as committed at a git revision, run as a copy."""
    path = f"models/estimators/{name}.py"
    source = subprocess.run(
        ["git", "show", f"{revision}:{path}"], capture_output=True, text=True, check=True
    ).stdout
    module = types.ModuleType(f"_{name}_at_{revision}")
    module.__file__ = f"{revision}:{path}"
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module


def _mixture_at(revision: str) -> type:
    """`MixtureEstimator` as committed at a git revision, with the log-weights of
    ``mixture_weights`` at that revision too (swapped in while its module is run)."""
    current = sys.modules["models.estimators.mixture_weights"]
    sys.modules["models.estimators.mixture_weights"] = _module_at(revision, "mixture_weights")
    try:
        return _module_at(revision, "mixture").MixtureEstimator
    finally:
        sys.modules["models.estimators.mixture_weights"] = current


def run_costs(
    pixels: int = 1_000_000, repeat: int = 3, before: str | None = None
) -> dict[str, Any]:
    """``wall`` and ``cpu``: seconds per run of each figure (see the module docstring), by
    name; ``active``: the mean number of components per pixel kept."""
    config = SimulationConfig()
    grid = config.grid()
    H = system_matrix(config.illuminations(), grid, config.sensitivity)
    noise = {"relative": NOISE}
    prior = get_prior("common-materials")
    sets = {label: s.brdfs(grid, config.view_deg) for label, s in prior.components}
    ward = train("wiener", H, sets["ward-patent"], noise, grid)
    mixture = train("wiener_mixture", H, list(sets.values()), noise, grid, labels=list(sets))
    assert isinstance(mixture, MixtureEstimator)
    rng = np.random.default_rng(1)
    v = np.concatenate([_render(sample_set(f.samples), config, rng)[0] for f in TEST_FAMILIES])
    v = v.astype(np.float32)[rng.integers(0, len(v), pixels)]
    out = np.zeros((pixels, grid.n), dtype=np.float32)
    K, m, n = mixture.K, mixture.m, mixture.n
    dense = np.ascontiguousarray(rng.random((K * (m + 1), n)), dtype=np.float32)
    features = np.ascontiguousarray(rng.random((_TILE, K * (m + 1))), dtype=np.float32)
    affine = np.ascontiguousarray(dense[: m + 1])
    tile_out = np.empty((_TILE, n), dtype=np.float32)
    tiles = range(0, pixels, _TILE)
    weights_tile = (1 << 21) // (n * 4)  # `MixtureEstimator`'s tile rows

    def gemm(columns: np.ndarray) -> None:
        for start in tiles:
            rows = min(_TILE, pixels - start)
            np.matmul(features[:rows, : columns.shape[0]], columns, out=tile_out[:rows])

    def weights() -> None:
        for start in range(0, pixels, weights_tile):
            mixture._weights(v[start : start + weights_tile])

    starts = range(0, pixels, weights_tile)
    columns = np.ones((m + 1, pixels), dtype=np.float32)
    columns[:m] = v.T
    tile_weights = [
        mixture._weights(v[s : s + weights_tile], exact_zeros=False).astype(np.float32)
        for s in starts
    ]
    stacked = mixture._cache["operator"][np.dtype(np.float32)]
    formed = np.empty(K * (m + 1) * weights_tile, dtype=np.float32)  # contiguous per tile

    def as_estimated() -> None:
        for start, w in zip(starts, tile_weights, strict=True):
            rows = w.shape[1]
            features = formed[: K * (m + 1) * rows].reshape(K, m + 1, rows)
            np.multiply(w[:, None, :], columns[None, :, start : start + rows], out=features)
            product = features.reshape(K * (m + 1), rows).T
            np.matmul(product, stacked, out=out[start : start + rows])

    runs: dict[str, Callable[[], object]] = {
        "wiener": lambda: ward.estimate(v, out=out, workers=1),
        "wiener_mixture": lambda: mixture.estimate(v, out=out, workers=1),
        "mixture weights": weights,
        "dense GEMM, K (m + 1) columns": lambda: gemm(dense),
        "affine GEMM, m + 1 columns": lambda: gemm(affine),
        "features and GEMM as estimated": as_estimated,
    }
    if before is not None:
        earlier = _mixture_at(before).from_stored(*mixture.to_stored())
        runs[f"wiener_mixture at {before}"] = lambda: earlier.estimate(v, out=out, workers=1)
    with threadpool_limits(limits=1):
        wall, cpu = _best(runs, repeat)
        w = mixture.posterior(v[:100_000], error_std=False, workers=1).weights
    assert w is not None
    return {"wall": wall, "cpu": cpu, "active": float((w > 1e-7).sum(axis=1).mean())}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_mixture_cost [--pixels N] [--repeat N]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_mixture_cost", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--pixels", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3, help="timing runs (best kept)")
    parser.add_argument("--before", metavar="REV", help="also time the mixture of git REV")
    args = parser.parse_args(argv)
    result = run_costs(args.pixels, args.repeat, args.before)
    wall, cpu = result["wall"], result["cpu"]
    ms = 1e9 / args.pixels  # seconds per run to ms per 1M pixels
    print(f"| {args.pixels} float32 pixels, one thread | ms per 1M px | x wiener "
          "| CPU ms per 1M px | x wiener (CPU) |")  # fmt: skip
    print("|---|---|---|---|---|")
    for name in wall:
        print(
            f"| {name} | {wall[name] * ms:.0f} | {wall[name] / wall['wiener']:.2f} "
            f"| {cpu[name] * ms:.0f} | {cpu[name] / cpu['wiener']:.2f} |"
        )
    mixtures = ["wiener_mixture"] + ([f"wiener_mixture at {args.before}"] if args.before else [])
    print()
    for name in mixtures:
        print(
            f"{name} / wiener rate: {wall['wiener'] / wall[name]:.3f} (wall), "
            f"{cpu['wiener'] / cpu[name]:.3f} (CPU)"
        )
    print(f"components per pixel with weight > 1e-7: {result['active']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
