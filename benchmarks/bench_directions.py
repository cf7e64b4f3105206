"""Hemisphere domains (models.directions): ``python -m benchmarks.bench_directions``.

Prints figures, never asserts on them:

- the near-uniform set at ``--resolution`` degrees (3 by default): its size beside
  2 pi / delta^2, the time to build it, the ratio of its largest to its smallest solid
  angle, each direction's nearest-neighbour spacing (largest) and the largest hole (the
  farthest of 20,000 random hemisphere directions from the set), in degrees;
- the spherical Voronoi solid angles of the same directions given explicitly (the path
  of explicit domains): time, and their largest deviation from the band cells;
- the triangulation (built on first use) and `direction_weights` of ``--pixels`` rays
  (100,000 by default), in Mrays/s, and the worst linear-precision error of those rays.

Every time is the best of ``--repeat`` runs.

Offers
------
- `BENCHMARKS`: the plugin's benchmarks by name (``"directions"``), for `benchmarks.bench`.
- `bench_directions`: the benchmark, ``(BenchConfig) -> list[Figure]``.
- `main`: the command line (``--resolution``, ``--pixels``, ``--repeat``, ``--json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Sequence

import numpy as np

from benchmarks.bench import BenchConfig, Benchmark, Figure, best_times, format_figures
from models.directions import DirectionSet, direction_weights, hemisphere

__all__ = ["BENCHMARKS", "bench_directions", "main"]

_NAME = "directions"
RESOLUTION_DEG = 3.0
RAYS = 100_000


def _upper(rng: np.random.Generator, count: int) -> np.ndarray:
    z = rng.uniform(0.0, 1.0, count)
    phi = rng.uniform(0.0, 2.0 * np.pi, count)
    s = np.sqrt(1.0 - z * z)
    return np.stack((s * np.cos(phi), s * np.sin(phi), z), axis=1)


def bench_directions(config: BenchConfig, resolution_deg: float = RESOLUTION_DEG) -> list[Figure]:
    """Build, measure and use the hemisphere set at ``resolution_deg`` degrees."""
    rays = min(config.pixels, RAYS) if config.pixels else RAYS
    rng = np.random.default_rng(config.seed)
    build = best_times({"build": lambda: hemisphere(resolution_deg)}, config.repeat)["build"]
    domain = hemisphere(resolution_deg)
    delta = math.radians(90.0 / math.ceil(90.0 / resolution_deg - 1e-9))
    cosines = domain.vectors @ domain.vectors.T
    np.fill_diagonal(cosines, -1.0)
    nearest = np.degrees(np.arccos(np.clip(cosines.max(axis=1), -1.0, 1.0)))
    probes = _upper(rng, 20_000)
    hole = np.degrees(np.arccos(np.clip((probes @ domain.vectors.T).max(axis=1), -1.0, 1.0)))
    explicit = best_times(
        {"voronoi": lambda: DirectionSet.from_vectors(domain.vectors)}, config.repeat
    )["voronoi"]
    voronoi = DirectionSet.from_vectors(domain.vectors)
    deviation = float(np.max(np.abs(voronoi.solid_angles / domain.solid_angles - 1.0)))
    w = _upper(rng, rays)
    triangulate = best_times(
        {"first": lambda: direction_weights(hemisphere(resolution_deg), w[:1])}, config.repeat
    )["first"]
    direction_weights(domain, w[:1])  # the triangulation, built once
    split = best_times({"weights": lambda: direction_weights(domain, w)}, config.repeat)["weights"]
    g = np.array([0.3, -0.5, 0.8])
    linear = float(np.max(np.abs(direction_weights(domain, w) @ (domain.vectors @ g) - w @ g)))
    res = f"{resolution_deg:g} deg"
    return [
        Figure(_NAME, f"directions at {res}", domain.n, "count", key="n"),
        Figure(_NAME, "  2 pi / delta^2", 2.0 * math.pi / delta**2, "count"),
        Figure(_NAME, f"build hemisphere({resolution_deg:g})", build, "s", "< 1", build < 1.0),
        Figure(
            _NAME,
            "largest / smallest solid angle",
            float(domain.solid_angles.max() / domain.solid_angles.min()),
            "ratio",
        ),
        Figure(_NAME, "largest nearest-neighbour spacing", float(nearest.max()), "deg"),
        Figure(_NAME, "smallest nearest-neighbour spacing", float(nearest.min()), "deg"),
        Figure(_NAME, "largest hole (20,000 random directions)", float(hole.max()), "deg"),
        Figure(_NAME, f"Voronoi solid angles of {domain.n} explicit directions", explicit, "s"),
        Figure(_NAME, "  largest relative deviation from the band cells", deviation, "ratio"),
        Figure(_NAME, "triangulation + 1 ray (first use)", triangulate, "s"),
        Figure(_NAME, f"direction_weights, {rays:,} rays", rays / split / 1e6, "Mrays/s"),
        Figure(_NAME, "  worst |sum a_j f(w_j) - f(w)|, f = g . w, |g| = 1", linear, "value"),
    ]


BENCHMARKS: dict[str, Benchmark] = {_NAME: bench_directions}
"""This plugin's benchmarks by name (`benchmarks.bench` runs them with ``--only directions``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_directions [--resolution R] [--json]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_directions",
        description="Build a hemisphere domain and split rays over it.",
    )
    parser.add_argument("--resolution", type=float, default=RESOLUTION_DEG, help="degrees")
    parser.add_argument("--pixels", type=int, default=RAYS, help="rays split")
    parser.add_argument("--repeat", type=int, default=BenchConfig.repeat, help="runs per time")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    if args.pixels < 1 or args.repeat < 1 or not 0 < args.resolution <= 90:
        parser.error("--pixels and --repeat must be >= 1, --resolution in (0, 90]")
    figures = bench_directions(BenchConfig(repeat=args.repeat, pixels=args.pixels), args.resolution)
    if args.json:
        print(json.dumps([dataclasses.asdict(figure) for figure in figures], indent=2))
    else:
        print(format_figures(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
