"""Speed on the hemisphere (issue 18, "Speed"): ``python -m benchmarks.bench_fieldmaps``.

With m = 49 directional lights (rings at 15-60 degrees from the camera) on the 3-degree
hemisphere domain (2353 directions), prints, never asserts:

- training: the 100,000 sample fields of a prior with normals (``dielectrics`` x
  normals within 60 degrees) made block by block on every core and summed into
  ``wiener`` (`models.sample_rows.SampleRows`, `models.estimators.train`), in seconds,
  CPU seconds and the process's peak RSS (goal: < 10 s); then the same fields in one
  array for the maps below; with ``--before REV`` also those fields made by REV's tree
  (in a child process);
- normals and albedo maps of a stack of ``--pixels`` float32 pixels: the moment operator
  composed with W (`models.field_maps.moment_operator`, A W + A b, applied by
  `models.estimators.LinearOperator` over the stack's columns) and the clipped-cosine
  correction (`normals_albedo_from_moments`), in Mpx/s (goal: >= 10);
- refined normals and albedo as the service computes them: the fields on the seen
  directions and `models.field_refine.refine_normals` (``--before REV``: also that
  function as committed at REV, on the same fields), then the same least squares on what
  the lights see (`models.field_refine.refine_normals_at_lights`), in s/Mpx; and the
  same by `models.light_normals.LightNormals` (one GEMM per block and a compiled
  per-pixel kernel) on the same pixels, its Mpx/s beside the NumPy path's and how far
  its answers are from `refine_normals_at_lights`';
- refined normals and albedo maps of the ``--pixels`` stack by `LightNormals.of_pixels`,
  in Mpx/s beside the moment maps' (goal: >= 10);
- a relit 256 x 256 tile under a new light: the light's distribution on the domain,
  ``r = W^t l`` (m values) and ``r^t v`` over the tile's (m, 256 x 256) float32 stack,
  in ms (goal: < 5 ms);
- ward_fit's throughput (fields per second) and the moment's specular bias on Ward
  fields (`models.field_maps.SPECULAR_BIAS`, measured again).

Every time is the best of ``--repeat`` runs, wall clock, on however many cores the
process gets (the figures say how loaded the machine was: ``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import time
import types
from collections.abc import Callable, Sequence

import numpy as np

from models.directions import distribution, hemisphere
from models.estimators import LinearOperator, train
from models.field_maps import (
    SPECULAR_BIAS,
    moment_operator,
    normals_albedo,
    normals_albedo_from_moments,
    ward_fit,
)
from models.field_refine import light_view, refine_normals, refine_normals_at_lights
from models.light_normals import LightNormals
from models.reflectance import reflectance_field
from models.sample_rows import SampleRows
from models.sample_sets import sample_set

__all__ = ["main", "rig_directions"]

GOALS = {"train_s": 10.0, "normals_mpx_s": 10.0, "relight_ms": 5.0}


def rig_directions(m: int = 49) -> np.ndarray:
    """m light directions on rings 15 to 60 degrees from +z (a dome's), plus the zenith."""
    rings = [(15.0, 6), (30.0, 12), (45.0, 14), (60.0, 16)]
    out = [[0.0, 0.0, 1.0]]
    for tilt, count in rings:
        t = math.radians(tilt)
        for k in range(count):
            phi = 2 * math.pi * (k + 0.5 * (count % 2)) / count
            out.append([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])
    directions = np.array(out)
    if len(directions) != m:
        raise SystemExit(f"this rig has {len(directions)} lights, not {m}")
    return directions


_CPU: dict[str, float] = {}
"""The CPU seconds (all threads) of the best run of each timed step, by step name."""


def _best(run: Callable[[], object], repeat: int, name: str = "") -> float:
    best, cpu = math.inf, math.inf
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        run()
        elapsed = time.perf_counter() - start
        if elapsed < best:
            best, cpu = elapsed, time.process_time() - start_cpu
    _CPU[name] = cpu
    return best


def _prior_spec(samples_wanted: int) -> dict:  # type: ignore[type-arg]
    materials = sample_set({"prior": "dielectrics"}).count
    per_material = max(1, math.ceil(samples_wanted / materials))
    return {"prior": "dielectrics", "normals": {"max_tilt_deg": 60.0, "count": per_material}}


_FIELDS_AT = """
import json, sys, time
from models.directions import hemisphere
from models.sample_sets import sample_set
domain = hemisphere(3)
spec = json.loads(sys.argv[1])
start, start_cpu = time.perf_counter(), time.process_time()
fields = sample_set(spec).fields(domain.vectors)
print(json.dumps([time.perf_counter() - start, time.process_time() - start_cpu]))
"""


def _fields_at(revision: str, spec: dict) -> tuple[float, float]:  # type: ignore[type-arg]
    """Wall and CPU seconds of the same fields made by the tree of a git revision (its
    files extracted to a temporary directory, run there in a child process)."""
    import json
    import tempfile

    with tempfile.TemporaryDirectory(prefix="bench-fields-") as tree:
        archive = subprocess.run(["git", "archive", revision], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tree], input=archive.stdout, check=True)
        env = {**os.environ, "PYTHONPATH": tree}
        out = subprocess.run(
            [sys.executable, "-c", _FIELDS_AT, json.dumps(spec)], cwd=tree, env=env,
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
    wall, cpu = json.loads(out.strip().splitlines()[-1])
    return float(wall), float(cpu)


def _training(domain, H, samples_wanted: int, repeat: int, before: str | None):  # type: ignore[no-untyped-def]
    spec = _prior_spec(samples_wanted)
    SampleRows([spec], hemisphere(30)).array()  # the compiled loops loaded, untimed
    estimator = None

    def fit() -> None:  # the fields made block by block and summed (models.sample_rows)
        nonlocal estimator
        estimator = train("wiener", H, SampleRows([spec], domain), {"relative": 0.02})

    trained = _best(fit, repeat, "train")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    count = sample_set(spec).count
    print(f"training: {count} fields on {domain.n} directions made and wiener trained from "
          f"them in {trained:.2f} s, {_CPU['train']:.2f} CPU s, peak RSS {peak:.0f} MB "
          f"(goal < {GOALS['train_s']:.0f} s)")  # fmt: skip
    start, start_cpu = time.perf_counter(), time.process_time()
    samples = SampleRows([spec], domain).array()[:samples_wanted]
    made, made_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    print(f"fields in one array (for the maps below): {samples.shape[0]} of {domain.n} "
          f"directions made in {made:.2f} s, {made_cpu:.2f} CPU s")  # fmt: skip
    if before is not None:
        wall, cpu = _fields_at(before, spec)
        print(f"fields at {before}: the same {count} made in {wall:.2f} s, "
              f"{cpu:.2f} CPU s ({cpu / made_cpu:.1f} x the CPU s)")  # fmt: skip
    return estimator, samples


def _maps(domain, estimator, pixels: int, repeat: int) -> None:  # type: ignore[no-untyped-def]
    A = moment_operator(domain)
    operator = LinearOperator(A @ estimator.W, A @ estimator.b, np.float32)
    rng = np.random.default_rng(0)
    stack = rng.uniform(0.0, 1.0, (estimator.m, pixels)).astype(np.float32)  # (m, Q)
    moments = np.empty((3, pixels), dtype=np.float32)

    def product() -> None:
        operator.apply(stack, moments, layout="columns")

    def correction() -> None:
        normals_albedo_from_moments(moments.T, domain)

    t_product = _best(product, repeat, "product")
    t_correction = _best(correction, repeat, "correction")
    total = t_product + t_correction
    cpu = _CPU["product"] + _CPU["correction"]
    rate = pixels / 1e6
    print(
        f"normals + albedo of {pixels} float32 pixels: moment (A W) {rate / t_product:.1f} "
        f"Mpx/s, correction {rate / t_correction:.1f} Mpx/s, both {rate / total:.1f} Mpx/s "
        f"wall, {rate / cpu:.1f} Mpx per CPU s (goal >= {GOALS['normals_mpx_s']:.0f}); "
        f"{total / rate:.3f} s/Mpx"
    )


def _refine_at(revision: str) -> Callable[..., object]:
    """`refine_normals` as committed at a git revision (its module run as a copy)."""
    path = "models/field_refine.py"
    source = subprocess.run(
        ["git", "show", f"{revision}:{path}"], capture_output=True, text=True, check=True
    ).stdout
    module = types.ModuleType(f"_field_refine_at_{revision}")
    module.__file__ = f"{revision}:{path}"
    sys.modules[module.__name__] = module
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module.refine_normals  # type: ignore[no-any-return]


def _refined(domain, estimator, samples, H, pixels: int, repeat: int, before: str | None) -> None:  # type: ignore[no-untyped-def]
    """The service's normals and albedo (service.images.field_outputs): the composed
    moment (A W v + A b) as the start, the fields W v + b on the seen directions only and
    `models.field_refine.refine_normals` on them (and, with ``before``, that function as
    committed at that revision, on the same fields), then the same least squares at the
    lights (`refine_normals_at_lights` on ``average W v + average b``), per Mpx beside the
    moment's path. The pixels are what the rig sees of the training fields, 1 % noise."""
    normals_albedo_from_moments(np.ones((1, 3)), domain)  # its table, once, untimed
    rng = np.random.default_rng(0)
    clean = samples[rng.integers(0, samples.shape[0], pixels)] @ H.T
    v = (clean * (1 + 0.01 * rng.standard_normal(clean.shape))).astype(np.float32)  # (Q, m)
    seen = H.sum(axis=0) > 0
    A = moment_operator(domain)
    moment = LinearOperator(A @ estimator.W, A @ estimator.b, np.float32)
    operator = LinearOperator(estimator.W[seen], estimator.b[seen], np.float32)
    M = np.empty((pixels, 3), dtype=np.float32)
    fields = np.empty((pixels, int(seen.sum())), dtype=np.float32)
    start: list[np.ndarray] = []

    def field() -> None:
        moment.apply(v, M)
        start[:] = [normals_albedo_from_moments(M, domain)[0]]
        operator.apply(v, fields)

    def refine() -> None:
        refine_normals(fields, domain, start[0], seen=seen)

    t_field = _best(field, repeat, "field")
    if before is not None:
        earlier = _refine_at(before)
        t_before = _best(lambda: earlier(fields, domain, start[0], seen=seen), 1, "before")
        _print_refined(f"{int(seen.sum())} seen directions, refine_normals at {before}",
                       pixels, t_field, t_before, "field", "before")  # fmt: skip
    t_refine = _best(refine, repeat, "refine")
    _print_refined(f"{int(seen.sum())} seen directions", pixels, t_field, t_refine, "field",
                   "refine")  # fmt: skip
    view = light_view(H, domain)
    lights = LinearOperator(
        np.vstack([A @ estimator.W, view.average @ estimator.W]),
        np.concatenate([A @ estimator.b, view.average @ estimator.b]), np.float32,
    )  # fmt: skip
    both = np.empty((pixels, 3 + estimator.m), dtype=np.float32)
    values: list[np.ndarray] = []

    def seen_by_lights() -> None:
        lights.apply(v, both)
        values[:] = [normals_albedo_from_moments(both[:, :3], domain)[0], both[:, 3:]]

    def refine_at_lights() -> None:
        refine_normals_at_lights(values[1], view, values[0])

    t_values = _best(seen_by_lights, repeat, "values")
    t_at = _best(refine_at_lights, repeat, "at_lights")
    _print_refined(f"at the {estimator.m} lights (refine_normals_at_lights)", pixels,
                   t_values, t_at, "values", "at_lights")  # fmt: skip
    fast = LightNormals(view, domain)
    fast.of_pixels(v[:16], estimator.W, estimator.b)  # compiled (or loaded), untimed
    answers: list[tuple[np.ndarray, np.ndarray]] = []

    def kernel() -> None:
        answers[:] = [fast.of_pixels(v, estimator.W, estimator.b)]

    t_fast = _best(kernel, repeat, "fast")
    print(
        f"  the same by models.light_normals (one GEMM and the numba kernel) on the same "
        f"pixels: {pixels / 1e6 / t_fast:.2f} Mpx/s wall, {pixels / 1e6 / _CPU['fast']:.2f} "
        f"Mpx per CPU s, {(t_values + t_at) / t_fast:.0f} times the NumPy path's wall "
        f"speed"
    )
    reference_n, reference_a = refine_normals_at_lights(values[1], view, values[0])
    normals, albedo = answers[0]
    cosine = np.clip(np.sum(normals * reference_n, axis=1), -1.0, 1.0)
    apart = np.degrees(np.arccos(cosine))
    relative = np.abs(albedo - reference_a) / np.maximum(np.abs(reference_a), 1e-30)
    print(
        f"  against refine_normals_at_lights: normals apart by median {np.median(apart):.1e}"
        f", max {apart.max():.1e} deg ({np.mean(apart > 1e-3) * 100:.2f} % beyond 1e-3 deg),"
        f" albedo median relative {np.median(relative):.1e}"
    )


def _print_refined(label: str, pixels: int, first: float, steps: float, *names: str) -> None:
    total = first + steps
    cpu = sum(_CPU[name] for name in names)
    print(
        f"refined normals + albedo of {pixels} float32 pixels, {label}: start and values "
        f"{first / pixels * 1e6:.2f} s/Mpx, refinement {steps / pixels * 1e6:.2f} s/Mpx, "
        f"both {total / pixels * 1e6:.2f} s/Mpx wall ({pixels / 1e6 / total:.3f} Mpx/s), "
        f"{cpu / pixels * 1e6:.2f} CPU s/Mpx ({pixels / 1e6 / cpu:.2f} Mpx per CPU s)"
    )


def _fast_maps(domain, estimator, samples, H, pixels: int, repeat: int) -> None:  # type: ignore[no-untyped-def]
    """Normals and albedo maps of a stack of ``pixels`` float32 pixels by
    `models.light_normals.LightNormals.of_pixels` (the refined answer, at the lights)
    beside the moment maps of `_maps` (the unrefined one), same process. The pixels are
    what the rig sees of the training fields, 1 % noise (uniform random values would be
    no surface's: their masks take more steps)."""
    fast = LightNormals(light_view(H, domain), domain)
    fast.of_pixels(np.ones((16, estimator.m), np.float32), estimator.W, estimator.b)
    rng = np.random.default_rng(0)
    seen = samples @ H.T  # (N, m)
    stack = seen[rng.integers(0, seen.shape[0], pixels)].astype(np.float32)  # (Q, m)
    stack *= (1 + 0.01 * rng.standard_normal(stack.shape)).astype(np.float32)
    seconds = _best(lambda: fast.of_pixels(stack, estimator.W, estimator.b), repeat, "maps")
    rate = pixels / 1e6
    print(
        f"refined normals + albedo of {pixels} float32 pixels by models.light_normals: "
        f"{rate / seconds:.1f} Mpx/s wall, {rate / _CPU['maps']:.1f} Mpx per CPU s (goal >= "
        f"{GOALS['normals_mpx_s']:.0f}); {seconds / rate:.3f} s/Mpx"
    )


def _relight(domain, estimator, repeat: int) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    tile = rng.uniform(0.0, 1.0, (estimator.m, 256 * 256)).astype(np.float32)
    W_t = np.ascontiguousarray(estimator.W.T)  # (m, n)
    light = np.array([[math.sin(0.5) * math.cos(1.0), math.sin(0.5) * math.sin(1.0),
                       math.cos(0.5)]])  # fmt: skip

    def relight() -> np.ndarray:
        l_new = distribution(domain, light, [1.0])
        r = (W_t @ l_new).astype(np.float32)
        return (r @ tile).reshape(256, 256)

    seconds = _best(relight, repeat, "relight")
    print(
        f"relit 256 x 256 tile under a new light: {seconds * 1e3:.2f} ms wall, "
        f"{_CPU['relight'] * 1e3:.2f} CPU ms (goal < {GOALS['relight_ms']:.0f} ms)"
    )


def _ward(domain, repeat: int) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(2)
    P = 64
    t = np.radians(rng.uniform(0, 40, P))
    phi = rng.uniform(0, 2 * np.pi, P)
    n = np.stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.cos(t)], -1)
    f = reflectance_field("ward", domain.vectors, n, rho_d=0.4, rho_s=0.3, alpha=0.15)
    seconds = _best(lambda: ward_fit(f, domain), repeat, "ward")
    print(
        f"ward_fit: {P / seconds:.1f} fields/s wall, {P / _CPU['ward']:.1f} per CPU s, on "
        f"{domain.n} directions"
    )
    for tilt in SPECULAR_BIAS:
        nv = np.array([math.sin(math.radians(tilt)), 0.0, math.cos(math.radians(tilt))])
        field = reflectance_field("ward", domain.vectors, nv, rho_d=0.5, rho_s=0.2, alpha=0.2)
        normal, albedo = normals_albedo(field, domain)
        error = math.degrees(math.acos(min(1.0, float(normal @ nv))))
        print(
            f"  moment's bias at tilt {tilt:4.1f} deg (Ward 0.5, 0.2, 0.2): normal "
            f"{error:.2f} deg, albedo / rho_d {float(albedo) / 0.5:.3f}"
        )


def main(argv: Sequence[str] | None = None) -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--pixels", type=int, default=2_000_000)
    parser.add_argument("--refine-pixels", type=int, default=50_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--before", metavar="REV", help="also time the fields and refine_normals of git REV"
    )
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    domain = hemisphere(3)
    directions = rig_directions()
    H = np.stack([distribution(domain, d[None], [1.0]) for d in directions])
    estimator, samples = _training(domain, H, args.samples, 1, args.before)
    _maps(domain, estimator, args.pixels, args.repeat)
    _fast_maps(domain, estimator, samples, H, args.pixels, args.repeat)
    _refined(domain, estimator, samples, H, args.refine_pixels, args.repeat, args.before)
    _relight(domain, estimator, max(args.repeat, 20))
    _ward(domain, 1)


if __name__ == "__main__":
    main()
