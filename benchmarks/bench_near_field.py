"""Per-pixel estimators under near LEDs (`models.near_field`).

Run ``python -m benchmarks.bench_near_field``.

Prints figures, never asserts on them. The rig is issue 18's example: a 13 cm object
(``--size`` pixels square) under 48 LEDs (mu = 1) on four rings at 15-75 degrees,
30-40 cm from its centre, and one at the zenith; the domain is the hemisphere at
``--resolution`` degrees; the prior 2,400 Ward fields (400 materials times 6 normals
within 40 degrees); 2 % relative noise.

- the time to factor the prior (`models.near_field.train_near_field`) and its rank;
- the time to estimate every pixel of the image with its own estimator, in s per Mpx,
  by `NearFieldEstimator.estimate` and by `NearFieldEstimator.estimate_image`, beside
  applying one fixed estimator (the centre pixel's) to the same pixels;
- the same by the general path (M = H(x) B at every pixel, as estimate_image was
  before its tiles' affine rows), and the worst relative deviation of estimate_image
  from estimate over all pixels;
- the worst relative deviation |f - f_x| / |f_x| over ``--check`` pixels (the corners
  and random ones) and 20 fields each, f_x the estimate of the estimator trained at that
  pixel by `models.estimators.train` (the issue's goal: <= 1 %);
- the same deviation for the alternative this module does not take: W D(x) trained at
  ``--anchors`` x ``--anchors`` anchor pixels, interpolated bilinearly, with each LED's
  irradiance change D(x) factored out exactly;
- the ``near_field`` kind (`models.estimators.varying`) on a ``--window`` px square
  corner of an ``--image`` px image of the object (3 channels a pixel, the layout of
  tiles): its s/Mpx, wall and CPU, beside the general per-pixel path
  (`NearFieldEstimator.estimate`, the path the kind took before) on the same pixels in
  the same process, and the worst and 99th-percentile deviation of the kind from each
  pixel's own trained estimator (``--check`` pixels of the window, 20 fields each) and
  from the general path (every pixel of the window).

Every time is the best of ``--repeat`` runs.

Offers
------
- `BENCHMARKS`: the plugin's benchmarks by name (``"near_field"``), for `benchmarks.bench`.
- `bench_near_field`: the benchmark, ``(BenchConfig) -> list[Figure]``.
- `main`: the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from benchmarks.bench import BenchConfig, Benchmark, Figure, best_times, format_figures
from models.directions import hemisphere
from models.domain import system_matrix, training_samples
from models.estimators import PixelWindow, train
from models.estimators.varying import vary_across_image
from models.lights import PointLight, hemisphere_rays
from models.near_field import pixel_points, train_near_field
from models.sample_sets import sample_set

__all__ = ["BENCHMARKS", "bench_near_field", "main"]

_NAME = "near_field"
OBJECT_CM = 13.0
NOISE = {"relative": 0.02}


def _rig() -> list[PointLight]:
    rig = [PointLight((0.0, 0.0, 35.0), mu=1.0, intensity=1000.0)]
    for ring, (elevation, distance) in enumerate([(15, 30.0), (35, 33.0), (55, 37.0), (75, 40.0)]):
        for k in range(12):
            az = math.radians(30.0 * k + 7.5 * ring)
            el = math.radians(elevation)
            S = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                                     math.sin(el)])  # fmt: skip
            rig.append(PointLight(tuple(S), mu=1.0, intensity=1000.0))
    return rig


def _irradiance(rig: Sequence[PointLight], x: np.ndarray) -> np.ndarray:
    return np.array([hemisphere_rays(light, x).E.sum() for light in rig])


def _general_path(est, v: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The per-pixel estimates by M = H(x) B at every pixel (the path of rigs with several
    LEDs per illumination, and of estimate_image before its tiles' affine rows)."""
    out = np.empty((len(points), est.n))
    for start in range(0, len(points), 256):
        block = slice(start, start + 256)
        out[block] = est._solve(v[block], *est._rows(points[block]))
    return out


def _interpolated(rig, domain, F, anchors: int, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The anchor alternative at one point: bilinear W D over the anchors, times D(x)^-1."""
    half = OBJECT_CM / 2.0
    grid = np.linspace(-half, half, anchors)
    i = int(np.clip(np.searchsorted(grid, x[0]) - 1, 0, anchors - 2))
    j = int(np.clip(np.searchsorted(grid, x[1]) - 1, 0, anchors - 2))
    tx = (x[0] - grid[i]) / (grid[i + 1] - grid[i])
    ty = (x[1] - grid[j]) / (grid[j + 1] - grid[j])
    W = np.zeros((domain.n, len(rig)))
    for a, b, weight in ((i, j, (1 - tx) * (1 - ty)), (i + 1, j, tx * (1 - ty)),
                         (i, j + 1, (1 - tx) * ty), (i + 1, j + 1, tx * ty)):  # fmt: skip
        point = np.array([grid[a], grid[b], 0.0])
        H = system_matrix(rig, domain, point_cm=point)
        W += weight * train("wiener", H, F, NOISE).W * _irradiance(rig, point)
    return (v / _irradiance(rig, x)) @ W.T


def _cpu_and_wall(function: Callable[[], object], repeat: int) -> tuple[float, float]:
    """The best CPU (process) and wall seconds of ``repeat`` runs."""
    cpu = wall = float("inf")
    for _ in range(max(1, repeat)):
        c, w = time.process_time(), time.perf_counter()
        function()
        cpu, wall = min(cpu, time.process_time() - c), min(wall, time.perf_counter() - w)
    return cpu, wall


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


def _kind_figures(config, rig, domain, F, est, image: int, window: int, check: int):
    """The near_field kind on a window of an image beside the general per-pixel path."""
    pixel_cm = OBJECT_CM / (image - 1)
    kind = vary_across_image(train("wiener", system_matrix(rig, domain), F, NOISE), est, pixel_cm)
    C = 3
    where = PixelWindow((image, image), 0, 0, window, window, channels=C)
    rng = np.random.default_rng(config.seed + 1)
    corner = pixel_points((image, image), pixel_cm)[:window, :window].reshape(-1, 3)
    points = np.repeat(corner, C, axis=0)
    # values of the scale of each pixel's irradiance (as the image benchmark's)
    v = rng.uniform(0.0, 2.0, (len(points), len(rig))) * est.row_sums(points)
    v32 = v.astype(np.float32)
    pm = kind.pixel_map("brdf").at(where)
    times = {
        "kind": _cpu_and_wall(lambda: pm.rows(v32), config.repeat),
        "general": _cpu_and_wall(lambda: est.estimate(v, points), 1),
    }
    ours = pm.rows(v32).astype(np.float64)
    general = est.estimate(v, points)
    to_general = _relative(ours, general)
    corners = [0, window - 1, window * (window - 1), window * window - 1]
    others = rng.choice(window * window, max(0, check - 4), replace=False)
    chosen = np.concatenate((corners, others))
    trained = []
    for q in chosen:
        H = system_matrix(rig, domain, point_cm=corner[q])
        sample = F[rng.choice(len(F), 20, replace=False)]
        values = sample @ H.T
        own = train("wiener", H, F, NOISE).estimate(values)
        single = PixelWindow((image, image), q // window, q % window, 1, 1, channels=20)
        rows = kind.pixel_map("brdf").at(single).rows(values.astype(np.float32))
        trained.append(_relative(rows.astype(np.float64), own))
    trained = np.concatenate(trained)
    mpx = window * window * C / 1e6  # pixel vectors (a pixel's channels are C of them)
    label = f"near_field kind, {window}x{window} px x {C} channels of a {image} px image"
    return [
        Figure(_NAME, f"{label}: CPU", times["kind"][0] / mpx, "s/Mpx", key="kind_cpu_s_per_mpx"),
        Figure(_NAME, "  the same, wall", times["kind"][1] / mpx, "s/Mpx"),
        Figure(_NAME, "  the general path (estimate, before) on them: CPU",
               times["general"][0] / mpx, "s/Mpx", key="general_cpu_s_per_mpx"),
        Figure(_NAME, "  the same, wall", times["general"][1] / mpx, "s/Mpx"),
        Figure(_NAME, "  CPU time of the kind / the general path",
               times["kind"][0] / times["general"][0], "ratio"),
        Figure(_NAME, f"  worst deviation from each pixel's own estimator ({len(chosen)} px x 20)",
               float(trained.max()), "ratio", "<= 0.01", bool(trained.max() <= 0.01),
               key="kind_worst_deviation"),
        Figure(_NAME, "  99th percentile of it", float(np.percentile(trained, 99)), "ratio",
               "<= 0.01", bool(np.percentile(trained, 99) <= 0.01)),
        Figure(_NAME, "  worst deviation from the general path (all vectors)",
               float(to_general.max()), "ratio", "<= 0.01", bool(to_general.max() <= 0.01)),
        Figure(_NAME, "  99th percentile of it", float(np.percentile(to_general, 99)), "ratio"),
    ]  # fmt: skip


def bench_near_field(
    config: BenchConfig,
    resolution_deg: float = 10.0,
    size: int = 64,
    check: int = 12,
    anchors: int = 5,
    image_px: int = 1024,
    window_px: int = 128,
) -> list[Figure]:
    """Factor, estimate an image and compare with per-pixel trained estimators."""
    domain = hemisphere(resolution_deg)
    rig = _rig()
    prior = sample_set({"model": "ward", "count": 400, "seed": config.seed,
                        "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.5],
                                   "alpha": [0.08, 0.4]},
                        "normals": {"max_tilt_deg": 40.0, "count": 6}})  # fmt: skip
    F = training_samples(prior, domain)
    factor = best_times(
        {"factor": lambda: train_near_field("wiener", rig, domain, F, NOISE)}, config.repeat
    )["factor"]
    est = train_near_field("wiener", rig, domain, F, NOISE)
    points = pixel_points((size, size), OBJECT_CM / (size - 1)).reshape(-1, 3)
    rng = np.random.default_rng(config.seed)
    v = rng.uniform(0.0, 2.0, (len(points), len(rig))) * _irradiance(rig, np.zeros(3))
    fixed = train("wiener", system_matrix(rig, domain), F, NOISE)
    image = v.reshape(size, size, len(rig))
    pixel_cm = OBJECT_CM / (size - 1)
    times = best_times(
        {
            "near": lambda: est.estimate(v, points),
            "image": lambda: est.estimate_image(image, pixel_cm),
            "general": lambda: _general_path(est, v, points),
            "fixed": lambda: fixed.estimate(v),
        },
        config.repeat,
    )
    exact = est.estimate(v, points)
    tiled = est.estimate_image(image, pixel_cm).reshape(len(points), -1)
    tiled_deviation = float(
        (np.linalg.norm(tiled - exact, axis=1) / np.linalg.norm(exact, axis=1)).max()
    )
    corners = [0, size - 1, len(points) - size, len(points) - 1]
    others = rng.choice(len(points), max(0, check - 4), replace=False)
    chosen = np.concatenate((corners, others))
    fields = F[rng.choice(len(F), 20, replace=False)]
    worst = worst_anchors = 0.0
    for x in points[chosen]:
        H = system_matrix(rig, domain, point_cm=x)
        values = fields @ H.T
        own = train("wiener", H, F, NOISE).estimate(values)
        scale = np.linalg.norm(own, axis=1)
        ours = est.estimate(values, np.tile(x, (len(values), 1)))
        worst = max(worst, float((np.linalg.norm(ours - own, axis=1) / scale).max()))
        alternative = _interpolated(rig, domain, F, anchors, x, values)
        worst_anchors = max(
            worst_anchors, float((np.linalg.norm(alternative - own, axis=1) / scale).max())
        )
    mpx = len(points) / 1e6
    return [
        Figure(_NAME, f"domain at {resolution_deg:g} deg, m = {len(rig)} LEDs", domain.n, "n"),
        Figure(_NAME, f"factor the prior ({len(F)} fields)", factor, "s"),
        Figure(_NAME, "  rank r of the factor", est.B.shape[1], "count"),
        Figure(
            _NAME,
            f"per-pixel estimate, {size}x{size} px",
            times["near"] / mpx,
            "s/Mpx",
            key="near_s_per_mpx",
        ),
        Figure(
            _NAME,
            "  the same by estimate_image (16 x 16 tiles)",
            times["image"] / mpx,
            "s/Mpx",
            key="image_s_per_mpx",
        ),
        Figure(
            _NAME,
            "  the general path, M = H(x) B per pixel (before)",
            times["general"] / mpx,
            "s/Mpx",
        ),
        Figure(_NAME, "  one fixed estimator, same pixels", times["fixed"] / mpx, "s/Mpx"),
        Figure(
            _NAME,
            "worst deviation of estimate_image from estimate (all px)",
            tiled_deviation,
            "ratio",
            "<= 0.01",
            tiled_deviation <= 0.01,
            key="image_deviation",
        ),
        Figure(
            _NAME,
            f"worst deviation from each pixel's own estimator ({len(chosen)} px)",
            worst,
            "ratio",
            "<= 0.01",
            worst <= 0.01,
            key="worst_deviation",
        ),
        Figure(
            _NAME,
            f"  {anchors}x{anchors} anchors, bilinear W D(x) instead",
            worst_anchors,
            "ratio",
            "<= 0.01",
            worst_anchors <= 0.01,
        ),
        *_kind_figures(config, rig, domain, F, est, image_px, window_px, check),
    ]


BENCHMARKS: dict[str, Benchmark] = {_NAME: bench_near_field}
"""This plugin's benchmarks by name (`benchmarks.bench` runs them with ``--only near_field``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_near_field [--resolution R] [--json]``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_near_field",
        description="Per-pixel estimators of a 13 cm object under LEDs 30-40 cm away.",
    )
    parser.add_argument("--resolution", type=float, default=10.0, help="domain, degrees")
    parser.add_argument("--size", type=int, default=64, help="image side in pixels")
    parser.add_argument("--check", type=int, default=12, help="pixels compared")
    parser.add_argument("--anchors", type=int, default=5, help="anchors per side")
    parser.add_argument("--image", type=int, default=1024, help="the kind's image side, px")
    parser.add_argument("--window", type=int, default=128, help="the kind's window side, px")
    parser.add_argument("--repeat", type=int, default=3, help="runs per time")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    if min(args.size - 1, args.check - 3, args.anchors - 1, args.repeat) < 1:
        parser.error("--size >= 2, --check >= 4, --anchors >= 2, --repeat >= 1")
    if not 2 <= args.window <= args.image:
        parser.error("2 <= --window <= --image")
    figures = bench_near_field(
        BenchConfig(repeat=args.repeat), args.resolution, args.size, args.check, args.anchors,
        args.image, args.window,
    )  # fmt: skip
    if args.json:
        print(json.dumps([dataclasses.asdict(figure) for figure in figures], indent=2))
    else:
        print(format_figures(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
