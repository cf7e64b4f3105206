"""Each pixel's posterior error std under near LEDs (`models.near_field_error`).

Run ``python -m benchmarks.bench_near_field_error``.

Prints figures, never asserts on them. The rig, prior and noise are
`benchmarks.bench_near_field`'s (49 LEDs 30-40 cm from a 13 cm object, 2,400 Ward fields,
2 % relative noise) on the hemisphere at ``--resolution`` degrees. In one process:

- the ``near_field`` kind's estimate of a ``--window`` px square corner of an
  ``--image`` px image, one vector a pixel, in CPU s/Mpx;
- `models.near_field_error.near_field_error_std` of the same pixels, in CPU s/Mpx, and
  its ratio to the estimate;
- its worst relative deviation from `models.estimators.train`'s ``error_std`` at the
  pixel's own H(x), over ``--check`` pixels (the corners and random ones), and the
  principal point's worst deviation there.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence

import numpy as np

from benchmarks.bench_near_field import NOISE, OBJECT_CM, _rig
from models.directions import hemisphere
from models.domain import system_matrix, training_samples
from models.estimators import PixelWindow, train
from models.estimators.varying import vary_across_image
from models.near_field import pixel_points, train_near_field
from models.near_field_error import near_field_error_std
from models.sample_sets import sample_set

__all__ = ["main"]


def _cpu(function: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(max(1, repeat)):
        start = time.process_time()
        function()
        best = min(best, time.process_time() - start)
    return best


def main(argv: Sequence[str] | None = None) -> int:
    """Print the figures (see the module's docstring)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_near_field_error")
    parser.add_argument("--resolution", type=float, default=3.0, help="domain, degrees")
    parser.add_argument("--image", type=int, default=1024, help="image side, px")
    parser.add_argument("--window", type=int, default=16, help="window side, px")
    parser.add_argument("--check", type=int, default=6, help="pixels compared")
    parser.add_argument("--repeat", type=int, default=2, help="runs per time")
    args = parser.parse_args(argv)
    domain, rig = hemisphere(args.resolution), _rig()
    prior = sample_set({"model": "ward", "count": 400, "seed": 0,
                        "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.5],
                                   "alpha": [0.08, 0.4]},
                        "normals": {"max_tilt_deg": 40.0, "count": 6}})  # fmt: skip
    F = training_samples(prior, domain)
    near = train_near_field("wiener", rig, domain, F, NOISE)
    base = train("wiener", system_matrix(rig, domain), F, NOISE)
    pixel_cm = OBJECT_CM / (args.image - 1)
    kind = vary_across_image(base, near, pixel_cm)
    w = args.window
    window = PixelWindow((args.image, args.image), 0, 0, w, w)
    points = pixel_points((args.image, args.image), pixel_cm)[:w, :w].reshape(-1, 3)
    rng = np.random.default_rng(1)
    v = (rng.uniform(0.0, 2.0, (len(points), len(rig))) * near.row_sums(points)).astype(np.float32)
    brdf = kind.pixel_map("brdf").at(window)
    near_field_error_std(near, points[:1])  # S = B B^t, once per estimator
    estimate = _cpu(lambda: brdf.rows(v), args.repeat)
    error = _cpu(lambda: near_field_error_std(near, points), args.repeat)
    mpx = len(points) / 1e6
    corners = [0, w - 1, w * (w - 1), w * w - 1]
    chosen = np.concatenate((corners, rng.choice(w * w, max(0, args.check - 4), replace=False)))
    std = near_field_error_std(near, points[chosen])
    worst = centre = 0.0
    for k, q in enumerate(chosen):
        own = train("wiener", system_matrix(rig, domain, point_cm=points[q]), F, NOISE).error_std
        worst = max(worst, float(np.max(np.abs(std[k] - own)) / own.max()))
        centre = max(centre, float(np.max(np.abs(base.error_std - own)) / own.max()))
    print(f"domain {args.resolution:g} deg (n = {domain.n}), m = {len(rig)}, rank of the prior "
          f"{near.B.shape[1]}, {w}x{w} px of a {args.image} px image")  # fmt: skip
    print(f"near_field estimate: {estimate / mpx:.1f} CPU s/Mpx")
    ratio = error / estimate
    print(f"per-pixel error_std: {error / mpx:.1f} CPU s/Mpx ({ratio:.1f}x the estimate)")
    print(f"worst deviation from each pixel's trained error_std ({len(chosen)} px): {worst:.2e}")
    print(f"the principal point's error_std there: {centre:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
