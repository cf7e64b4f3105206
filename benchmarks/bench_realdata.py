"""Real captures: ``python -m benchmarks.bench_realdata --diligent PATH`` (issue 18).

PATH is DiLiGenT's ``ballPNG`` folder (B. Shi et al., "A benchmark dataset and
evaluation for non-Lambertian and uncalibrated photometric stereo", CVPR 2016; a copy
lives in the public repository t-taniai/neuralps under data/DiLiGenT/pmsData/ballPNG):
96 calibrated directional lights with RGB intensities (``light_directions.txt``,
``light_intensities.txt``, read by the client's `brdf_client.rig_files.read_diligent`),
16-bit PNG frames named by ``filenames.txt``, ``mask.png`` and ``Normal_gt.mat``; the
published least-squares normals (``estNormalNonLambert/ballPNG_Normal_l2.mat``, two
folders up) are read when present. The data is not ours: nothing here is committed and
no test uses it.

What it does, with our models only:

- the hemisphere rig: each light split over the 3-degree domain
  (`models.directions.distribution`), intensity 1, the frames divided by each light's RGB
  intensity (the contract's channel gains) and averaged over channels for normals;
- our estimator: Wiener (`models.estimators.train`) on a prior with normals
  (`models.sample_sets`, materials times normals), fields ``W v`` per pixel, normals by
  `models.field_maps.normals_albedo` (the moment) and refined from the field
  in two steps: a Lambertian least-squares fit of the field on the directions the
  lights see (`models.field_refine.refine_normals`, as the service does; those within
  ``--mirror-deg`` of the mirror direction and those in shadow left out, iterated),
  then `models.field_maps.ward_fit` on the same directions started from it
  (``--alpha-max``; ``--no-ward`` skips this, the slow step);
- least-squares photometric stereo computed here (all 96 lights, Woodham 1980) and the
  published baseline's normals (4.10 degrees in the paper);
- the mean angular error of each in the mask against ``Normal_gt.mat``;
- leave-one-light-out relighting: every light predicted from the other 95 by our
  estimator (the field's relit value ``l_j^t W_-j v_-j``, W_-j trained without light j,
  in closed form: ``C_j,-j (C_-j,-j + R_nn)^-1 v_-j`` with C = H R H^t) and by PTM
  (6-term biquadratic, Malzbender et al. 2001) and HSH (order 2, 9 terms, Gautron et
  al. 2004) fitted here per pixel by least squares (their leave-one-out predictions by
  the hat matrix, exact); PSNR over the mask's RGB values, peak 1 (the frames' full
  scale), mean over the 96 lights.

Measured (December 2026, defaults: ``dielectrics`` x 24 normals within 85 degrees,
49,152 fields, relative noise 0.02): least squares 4.29 degrees here (published 4.10);
ours 6.99 by the moment alone (specular lobes pull it, `models.field_maps`), 2.39 after
the Lambertian refinement (2.40 at the 96 lights, `refine_normals_at_lights`), 1.99
after ward_fit (median 1.95, 90th percentile 2.79).
Tried on the way: 8 normals within 80 degrees gave 8.76 / 3.31 (the rim, tilts beyond 75
degrees, was off by 4.4 degrees until the prior's normals reached it); mirror cones of
12 / 20 / 30 / 40 degrees gave 3.44 / 3.30 / 3.01 / 2.75 with those 8 normals, and 40 /
50 degrees 2.39 / 2.54 with 24 (the centre, tilts below 20 degrees, stays worst: 4.2
degrees, its highlight covers the lights' cap); rejecting directions whose field exceeds
the Lambertian fit (residual thresholds 0.03-0.1 of |b|) did not help (2.9-3.0);
ward_fit from the moment's normal with alpha up to 1 traded the lobe for the diffuse
term (11 degrees), bounded to 0.2-0.3 it gave 2.4-2.9 with the rim at 6-11 degrees;
started from the refined normals it gives the 1.99. Relighting: ours 34.24 dB, PTM
34.32, HSH 34.31 (worst light 31.64 / 31.05 / 31.54). Wall time about 12 minutes on two
loaded cores, most of it making the prior's fields and ward_fit (298 s for 15,791
pixels).

Offers ``main`` (the command line), `load_ball`, `least_squares_normals`,
`angular_error_deg`, `basis_loo`, `wiener_loo`.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.directions import DirectionSet, distribution, hemisphere
from models.estimators import train
from models.field_maps import (
    moment_operator,
    normals_albedo,
    normals_albedo_from_moments,
    ward_fit,
)
from models.field_refine import light_view, refine_normals, refine_normals_at_lights
from models.light_normals import LightNormals
from models.sample_sets import sample_set

__all__ = ["angular_error_deg", "basis_loo", "least_squares_normals", "load_ball", "main",
           "wiener_loo"]  # fmt: skip

Array = NDArray[np.float64]


def _png16(path: Path) -> NDArray[Any]:
    import imagecodecs  # a dependency of the server distribution (tifffile's codecs)

    return imagecodecs.png_decode(path.read_bytes())


def load_ball(folder: Path) -> dict[str, Any]:
    """The frames (m, P, 3) in [0, 1] inside the mask, lights, mask, ground truth."""
    import scipy.io

    from brdf_client.rig_files import read_diligent

    rig = read_diligent(folder / "light_directions.txt", folder / "light_intensities.txt",
                        filenames=folder / "filenames.txt")  # fmt: skip
    lights = [ill["directional"] for ill in rig.illuminations]
    directions = np.array([light["direction"] for light in lights])
    intensities = np.array([light["intensity"] for light in lights])
    mask = _png16(folder / "mask.png")
    mask = mask.reshape(*mask.shape[:2], -1)[..., 0] > 0
    frames = []
    for name in rig.filenames:
        image = _png16(folder / name)
        scale = float(np.iinfo(image.dtype).max)  # 16-bit frames (8-bit ones as well)
        frames.append(image[mask].astype(np.float64) / scale)
    gt = scipy.io.loadmat(folder / "Normal_gt.mat")["Normal_gt"][mask]
    published = None
    l2 = folder.parent.parent / "estNormalNonLambert" / f"{folder.name}_Normal_l2.mat"
    if l2.exists():
        data = scipy.io.loadmat(l2)
        key = next(k for k in data if not k.startswith("__"))
        published = data[key][mask]
    return {
        "frames": np.stack(frames), "directions": directions, "intensities": intensities,
        "mask": mask, "gt": gt / np.linalg.norm(gt, axis=1, keepdims=True), "published": published,
    }  # fmt: skip


def angular_error_deg(a: Array, b: Array) -> Array:
    """Per-row angle in degrees between unit vectors."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def least_squares_normals(v: Array, directions: Array) -> Array:
    """Woodham's least squares: b = argmin |L b - v|, n = b / |b|, per pixel (P, m)."""
    b, *_ = np.linalg.lstsq(directions, v.T, rcond=None)
    return (b / np.linalg.norm(b, axis=0, keepdims=True)).T


def _ptm_basis(d: Array) -> Array:
    u, w = d[:, 0], d[:, 1]
    return np.stack([u * u, w * w, u * w, u, w, np.ones_like(u)], axis=1)


def _hsh_basis(d: Array) -> Array:
    """Hemispherical harmonics of order 2 (Gautron et al. 2004), 9 terms."""
    cos_t = np.clip(d[:, 2], 0.0, 1.0)
    phi = np.arctan2(d[:, 1], d[:, 0])
    s = np.sqrt(np.maximum(cos_t - cos_t * cos_t, 0.0))
    c2 = 2.0 * cos_t - 1.0
    q = cos_t * cos_t - cos_t
    return np.stack([
        np.full_like(cos_t, 1.0 / math.sqrt(2 * math.pi)),
        math.sqrt(6 / math.pi) * np.cos(phi) * s,
        math.sqrt(3 / (2 * math.pi)) * c2,
        math.sqrt(6 / math.pi) * np.sin(phi) * s,
        math.sqrt(30 / math.pi) * np.cos(2 * phi) * q,
        math.sqrt(30 / math.pi) * np.cos(phi) * c2 * s,
        math.sqrt(5 / (2 * math.pi)) * (1 - 6 * cos_t + 6 * cos_t * cos_t),
        math.sqrt(30 / math.pi) * np.sin(phi) * c2 * s,
        math.sqrt(30 / math.pi) * np.sin(2 * phi) * q,
    ], axis=1)  # fmt: skip


def basis_loo(v: Array, B: Array) -> Array:
    """Leave-one-light-out predictions (m, Q) of a per-pixel least-squares fit of the
    columns of v (m, Q) on the basis B (m, k): ``v - e / (1 - h)``, hat-matrix exact."""
    Q, _ = np.linalg.qr(B)
    hat = np.sum(Q * Q, axis=1)
    residual = v - Q @ (Q.T @ v)
    return v - residual / (1.0 - hat)[:, None]


def wiener_loo(v: Array, C: Array, R_nn: Array) -> Array:
    """Leave-one-light-out predictions (m, Q) of the Wiener estimate relit under the
    left-out light: ``C_j,-j (C_-j,-j + R_nn)^-1 v_-j`` for every j at once, from
    K = C + R_nn: ``v_j - [K^-1 v]_j / [K^-1]_jj`` (the noise-free prediction, since the
    noise is independent between lights)."""
    K_inv = np.linalg.inv(C + R_nn)  # m x m, m = 96: the LOO identity needs K^-1's diagonal
    return v - (K_inv @ v) / np.diag(K_inv)[:, None]


def _psnr(predicted: Array, actual: Array) -> float:
    mse = float(np.mean((predicted - actual) ** 2))
    return 10.0 * math.log10(1.0 / mse)


def _system_matrix(domain: DirectionSet, directions: Array) -> Array:
    return np.stack([distribution(domain, d[None], [1.0]) for d in directions])


def _prior_fields(domain: DirectionSet, args: argparse.Namespace) -> Array:
    spec = {"prior": args.prior, "normals": {"max_tilt_deg": args.max_tilt, "count": args.normals,
                                             "seed": 1}}  # fmt: skip
    return sample_set(spec).fields(domain.vectors)


def run(args: argparse.Namespace) -> None:
    """Load, train, estimate, compare and print."""
    data = load_ball(Path(args.diligent))
    frames, directions, gains = data["frames"], data["directions"], data["intensities"]
    normalised = frames / gains[:, None, :]  # (m, P, 3): the contract's channel gains
    v = normalised.mean(axis=2)  # (m, P)
    P = v.shape[1]
    print(f"DiLiGenT {Path(args.diligent).name}: {len(directions)} lights, {P} pixels in the mask")

    ls = least_squares_normals(v.T, directions)
    rows = [("least squares (computed here)", ls)]
    if data["published"] is not None:
        rows.append(("least squares (published, estNormalNonLambert)", data["published"]))

    domain = hemisphere(args.resolution)
    H = _system_matrix(domain, directions)
    start = time.perf_counter()
    samples = _prior_fields(domain, args)
    made = time.perf_counter() - start
    start = time.perf_counter()
    estimator = train("wiener", H, samples, {"relative": args.noise})
    trained = time.perf_counter() - start
    print(f"prior {args.prior!r} x {args.normals} normals (tilt <= {args.max_tilt} deg): "
          f"{samples.shape[0]} fields on {domain.n} directions, made in {made:.1f} s, "
          f"trained (wiener, relative noise {args.noise}) in {trained:.1f} s")  # fmt: skip
    fields = estimator.estimate(v.T)
    moment, _ = normals_albedo(fields, domain)
    A = moment_operator(domain)
    composed, _ = normals_albedo_from_moments(v.T @ (A @ estimator.W).T, domain)
    rows.append(("ours: Wiener field, moment (normals_albedo)", moment))
    seen = H.sum(axis=0) > 0
    refined, _ = refine_normals(fields, domain, moment, seen=seen, mirror_deg=args.mirror_deg,
                                shadow_cos=args.shadow_cos, iterations=args.iterations)  # fmt: skip
    rows.append((f"ours: + Lambertian refinement, {int(seen.sum())} seen directions", refined))
    view = light_view(H, domain)
    at_lights, _ = refine_normals_at_lights(
        fields @ view.average.T, view, moment, mirror_deg=args.mirror_deg,
        shadow_cos=args.shadow_cos, iterations=args.iterations,
    )  # fmt: skip
    rows.append((f"ours: + the same at the {len(directions)} lights", at_lights))
    fast = LightNormals(view, domain, mirror_deg=args.mirror_deg, shadow_cos=args.shadow_cos,
                        iterations=args.iterations)  # fmt: skip
    fast_normals, _ = fast.of_pixels(v.T.astype(np.float32), estimator.W, estimator.b)
    rows.append(("ours: the same by models.light_normals (float32 kernel)", fast_normals))
    if args.ward:
        start = time.perf_counter()
        sub = DirectionSet.from_vectors(domain.vectors[seen])
        fit = ward_fit(fields[:, seen], sub, alpha_max=args.alpha_max, normals=refined)
        rows.append((f"ours: + ward_fit from it (alpha <= {args.alpha_max})", fit["normals"]))
        print(f"ward_fit of {P} fields on the seen directions: {time.perf_counter() - start:.0f} s")
    print("\nmean angular error in the mask against Normal_gt (goal <= 2.5, published "
          "baseline 4.10):")  # fmt: skip
    for label, normals in rows:
        err = angular_error_deg(normals, data["gt"])
        print(f"  {label:58s} {err.mean():6.2f} deg  (median {np.median(err):.2f}, "
              f"90th {np.percentile(err, 90):.2f})")  # fmt: skip
    print(
        f"  (the composed fast path A W agrees with the field's moment within "
        f"{angular_error_deg(composed, moment).max():.2g} deg)"
    )

    _relighting(normalised, gains, directions, H, samples, args.noise)


def _relighting(
    normalised: Array, gains: Array, directions: Array, H: Array, samples: Array, noise: float
) -> None:
    m, P, _ = normalised.shape
    flat = normalised.reshape(m, -1)  # (m, P 3)
    actual = (normalised * gains[:, None, :]).reshape(m, -1)
    HS = samples @ H.T  # (N, m): what the rig sees of each sample
    C = HS.T @ HS / samples.shape[0]
    R_nn = np.diag(noise**2 * np.diag(C))
    predictions = {
        "ours: Wiener field relit, l_j^t W_-j v_-j": wiener_loo(flat, C, R_nn),
        "PTM (6 terms, fitted here)": basis_loo(flat, _ptm_basis(directions)),
        "HSH (order 2, 9 terms, fitted here)": basis_loo(flat, _hsh_basis(directions)),
    }
    print(
        "\nleave-one-light-out relighting, PSNR over the mask's RGB (peak 1), mean over "
        f"the {m} lights:"
    )
    for label, predicted in predictions.items():
        relit = (predicted.reshape(m, P, 3) * gains[:, None, :]).reshape(m, -1)
        per_light = [_psnr(relit[j], actual[j]) for j in range(m)]
        print(f"  {label:48s} {np.mean(per_light):6.2f} dB  (worst light {min(per_light):.2f})")


def main(argv: Sequence[str] | None = None) -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--diligent", required=True, help="DiLiGenT's ballPNG folder")
    parser.add_argument("--prior", default="dielectrics", help="named prior (models.priors)")
    parser.add_argument("--normals", type=int, default=24, help="normals per material")
    parser.add_argument("--max-tilt", type=float, default=85.0, help="normals' cap, degrees")
    parser.add_argument("--noise", type=float, default=0.02, help="relative noise of training")
    parser.add_argument("--resolution", type=float, default=3.0, help="domain, degrees")
    parser.add_argument("--iterations", type=int, default=6, help="refinement iterations")
    parser.add_argument("--shadow-cos", type=float, default=0.1, help="refinement: n . w above")
    parser.add_argument("--mirror-deg", type=float, default=40.0, help="refinement: cone left out")
    parser.add_argument("--no-ward", dest="ward", action="store_false", help="skip ward_fit")
    parser.add_argument("--alpha-max", type=float, default=0.3, help="ward_fit's largest alpha")
    run(parser.parse_args(argv))


if __name__ == "__main__":
    main()
