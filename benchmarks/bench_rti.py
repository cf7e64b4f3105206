"""RTI exports of a synthetic dome capture: PSNR at lights left out of the capture.

A relief (a bumpy height field, normals up to ~50 degrees) of spatially varying Ward
material is captured under a 49-light dome (directional lights, rings at 15-75 degrees of
elevation, the hemisphere frame of docs/method.md, 'Hemisphere rigs') with 1 % noise.
A Wiener estimator of reflectance fields on a hemisphere domain (materials times normals)
relights it; its
relighting is exported as PTM, HSH (9 terms) and OpenLIME's bilinear basis with PCA planes
(`models.rti`, the functions the export endpoint uses), quantised to 8 bits, and decoded
at held-out lights between the dome's with the formats' formulas.

Printed, in dB over 8-bit display values (the relit values times one exposure, clipped to
[0, 1], peak 1):

- each export against our relit images at the held-out lights (what the export is meant
  to carry);
- our relighting, each export, and PTM/HSH fitted directly to the 49 captured images
  (what relight does with a capture) against the *captured* images at the held-out lights
  (simulated with the same forward model and noise-free).

- each bilinear export, at several node resolutions R, also against the bilinear blend
  of our relit images at the nodes around each held-out light (what the format can carry:
  only quantisation and PCA truncation separate them) and at its own nodes.

- with ``--colour``, PTM/HSH exports in ``rgb`` and ``lrgb`` of the scene with its diffuse
  part tinted (orange and blue halves) and its gloss white, against ours and the capture.

Run: ``python -m benchmarks.bench_rti [--size 128] [--resolution 16] [--resolutions 8,32]
[--gloss 0] [--colour]``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from models.directions import distribution, hemisphere
from models.estimators import train
from models.noise import RelativeNoise
from models.normals import cap_normals
from models.reflectance.hemisphere import reflectance_field, sample_fields
from models.rti.bases import bilinear_nodes, bilinear_weights, light_basis
from models.rti.colour import lrgb_planes
from models.rti.fit import dequantise, fit_operator, quantise_planes
from models.rti.planes import fit_planes, pca_planes, relit_map


def _dome(rings=(15, 30, 45, 60, 75), counts=(14, 12, 10, 8, 5)) -> np.ndarray:
    lights = []
    for ring, (elevation, count) in enumerate(zip(rings, counts, strict=True)):
        e = math.radians(elevation)
        for k in range(count):
            a = 2 * math.pi * (k + 0.5 * (ring % 2)) / count
            lights.append([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return np.array(lights)


def _held_out(count: int = 8, seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    elevation = np.radians(rng.uniform(20, 70, count))
    azimuth = rng.uniform(0, 2 * math.pi, count)
    return np.c_[
        np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)
    ]


def _scene(size: int, seed: int = 3):
    """Normals (P, 3) and Ward parameters (P,) of a bumpy relief of two materials."""
    y, x = np.mgrid[0:size, 0:size] / size
    height = 0.06 * np.sin(9 * x) * np.cos(7 * y) + 0.04 * np.exp(
        -((x - 0.5) ** 2 + (y - 0.5) ** 2) / 0.02
    )
    gy, gx = np.gradient(height, 1 / size)
    normals = np.dstack([-gx, gy, np.ones_like(gx)])  # image rows go down, y up
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    left = x < 0.5
    rho_d = np.where(left, 0.6, 0.3) + 0.1 * np.random.default_rng(seed).uniform(size=x.shape)
    rho_s = np.where(left, 0.05, 0.2)
    alpha = np.where(left, 0.3, 0.2)
    return normals.reshape(-1, 3), rho_d.ravel(), rho_s.ravel(), alpha.ravel()


def _fields(domain, normals, rho_d, rho_s, alpha, block=4096) -> np.ndarray:
    out = np.empty((normals.shape[0], domain.n))
    for s in range(0, normals.shape[0], block):
        e = slice(s, s + block)
        out[e] = reflectance_field(
            "ward", domain.vectors, normals[e], rho_d=rho_d[e], rho_s=rho_s[e], alpha=alpha[e]
        )
    return out


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.clip(a, 0, 1), np.clip(b, 0, 1)
    return 10 * math.log10(1.0 / np.mean((a - b) ** 2))


def _colour_figures(domain, dome, held, W, scene, fit_lights) -> None:
    """PTM/HSH in ``rgb`` and ``lrgb`` on the scene with coloured diffuse and white gloss.

    Each pixel's diffuse part is tinted (orange on the left half, blue on the right) and
    its specular part is not, so its colour changes with the light: lrgb (one colour per
    pixel) cannot follow that exactly, rgb can.
    """
    normals, rho_d, rho_s, alpha = scene
    size = math.isqrt(normals.shape[0])  # the scene is size x size, row after row
    tint = ((np.arange(normals.shape[0]) % size) >= size // 2).astype(int)
    colours = np.array([[1.0, 0.75, 0.45], [0.45, 0.7, 1.0]])[tint]  # (P, 3)
    f_d = _fields(domain, normals, rho_d, 0 * rho_s, alpha)
    f_s = _fields(domain, normals, 0 * rho_d, rho_s, alpha)
    L = np.array([distribution(domain, [d], [1.0]) for d in dome])
    L_held = np.array([distribution(domain, [d], [1.0]) for d in held])
    rng = np.random.default_rng(1)
    v, truth, ours = [], [], []
    for c in range(3):
        f = colours[:, c : c + 1] * f_d + f_s
        clean = f @ L.T
        v.append(clean * (1 + 0.01 * rng.standard_normal(clean.shape)))
        truth.append(f @ L_held.T)
    exposure = 1.0 / np.percentile(v[0] @ (distribution(domain, [[0, 0, 1]], [1.0]) @ W), 99.5)
    ours = np.stack([(vc @ (L_held @ W).T) * exposure for vc in v], axis=-1)  # (P, T, 3)
    truth = np.stack(truth, axis=-1) * exposure
    print(f"colour scene: ours vs captured {_psnr(ours, truth):6.2f} dB")
    Ls = np.array([distribution(domain, [d], [1.0]) for d in fit_lights])
    A = (Ls @ W) * exposure
    for kind in ("ptm", "hsh"):
        B = light_basis(kind, fit_lights)
        F = fit_operator(B)
        rgb = np.stack([vc @ (F @ A).T for vc in v], axis=-1)  # (P, k, 3)
        rgb_planes = rgb.reshape(rgb.shape[0], -1)  # plane 3 j + c
        Bh = light_basis(kind, held)  # (T, k)
        decoded_rgb = np.einsum(
            "pjc,tj->ptc", dequantise(quantise_planes(rgb_planes)).reshape(rgb.shape), Bh
        )
        lrgb = dequantise(quantise_planes(lrgb_planes(rgb_planes, B)))
        decoded_lrgb = lrgb[:, None, :3] * (lrgb[:, 3:] @ Bh.T)[:, :, None]
        print(
            f"colour scene, {kind} rgb export vs ours: {_psnr(decoded_rgb, ours):6.2f} dB, vs "
            f"captured: {_psnr(decoded_rgb, truth):6.2f} dB; lrgb export vs ours: "
            f"{_psnr(decoded_lrgb, ours):6.2f} dB, vs captured: "
            f"{_psnr(decoded_lrgb, truth):6.2f} dB"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=96, help="image side in pixels")
    parser.add_argument("--resolution", type=int, default=24, help="bilinear nodes per side")
    parser.add_argument(
        "--resolutions",
        type=lambda text: [int(r) for r in text.split(",")],
        default=[8, 16, 32],
        help="more bilinear resolutions to compare (comma-separated)",
    )
    parser.add_argument("--domain-deg", type=float, default=6.0, help="domain resolution")
    parser.add_argument("--gloss", type=float, default=1.0, help="factor on rho_s (0: matte)")
    parser.add_argument(
        "--colour", action="store_true", help="also the coloured scene's rgb and lrgb figures"
    )
    args = parser.parse_args(argv)

    domain = hemisphere(args.domain_deg)
    dome, held = _dome(), _held_out()
    L = np.array([distribution(domain, [d], [1.0]) for d in dome])  # (m, n)
    L_held = np.array([distribution(domain, [d], [1.0]) for d in held])
    normals, rho_d, rho_s, alpha = _scene(args.size)
    rho_s = rho_s * args.gloss
    f = _fields(domain, normals, rho_d, rho_s, alpha)  # (P, n)
    rng = np.random.default_rng(0)
    v_clean = f @ L.T
    v = v_clean * (1 + 0.01 * rng.standard_normal(v_clean.shape))
    truth_held = f @ L_held.T  # the capture at the held-out lights, noise-free

    grid = np.linspace(0, 1, 5)
    params = {
        "rho_d": np.repeat(grid * 0.9 + 0.05, 25),
        "rho_s": np.tile(np.repeat(grid * 0.6, 5), 5),
        "alpha": np.tile(np.linspace(0.08, 0.5, 5), 25),
    }
    samples = sample_fields("ward", domain.vectors, params, cap_normals(60.0, 40, seed=1))
    estimator = train("wiener", L, samples=samples, noise=RelativeNoise(0.01))
    W = np.asarray(estimator.W)

    exposure = 1.0 / np.percentile(v @ (distribution(domain, [[0, 0, 1]], [1.0]) @ W), 99.5)
    ours_held = (v @ (L_held @ W).T) * exposure  # (P, T)
    truth = truth_held * exposure
    print(
        f"# {args.size}x{args.size} px, m = {len(dome)} dome lights, {len(held)} held out, "
        f"domain {domain.n} directions ({args.domain_deg} deg), rho_s x {args.gloss}"
    )
    print(f"ours (W^t l) vs captured at held-out lights: {_psnr(ours_held, truth):6.2f} dB")

    def relit_rows(lights):
        Ls = np.array([distribution(domain, [d], [1.0]) for d in lights])
        return (Ls @ W) * exposure, np.zeros(len(lights))

    fit_lights = hemisphere(10.0).vectors
    fit_lights = fit_lights[fit_lights[:, 2] >= math.sin(math.radians(10))]
    if args.colour:
        _colour_figures(domain, dome, held, W, (normals, rho_d, rho_s, alpha), fit_lights)
    for kind in ("ptm", "hsh"):
        A, c = relit_rows(fit_lights)
        T, t = relit_map(A, c, 1)
        planes = fit_planes(T, t, fit_operator(light_basis(kind, fit_lights)))
        values = dequantise(quantise_planes(planes.apply(v)))  # (P, 3 k)
        decoded = values[:, 0::3] @ light_basis(kind, held).T
        print(
            f"{kind} export vs ours: {_psnr(decoded, ours_held):6.2f} dB; "
            f"vs captured: {_psnr(decoded, truth):6.2f} dB"
        )
        direct = (
            (v * exposure) @ fit_operator(light_basis(kind, dome)).T @ light_basis(kind, held).T
        )
        print(f"{kind} fitted to the captured images vs captured: {_psnr(direct, truth):6.2f} dB")

    for R in sorted({*args.resolutions, args.resolution}):
        A, c = relit_rows(bilinear_nodes(R))
        T, t = relit_map(A, c, 1)
        pca = pca_planes(T, t, v.mean(axis=0), np.cov(v, rowvar=False), max_planes=45)
        r = dequantise(quantise_planes(pca.planes.apply(v)))
        mean, basis = pca.basis()
        w = bilinear_weights(held, R)  # (T, R^2)
        decoded = (w @ mean[:, 0])[None, :] + r @ (w @ basis[:, :, 0].T).T
        # what the format can carry between nodes: the bilinear blend of our node images
        blend = (v @ A.T) @ w.T
        nodes_decoded = mean[:, 0][None, :] + r @ basis[:, :, 0]
        nodes_ours = v @ A.T
        worst = np.max(np.abs(np.clip(nodes_decoded, 0, 1) - np.clip(nodes_ours, 0, 1)))
        print(
            f"bln export (R = {R:2d}, {r.shape[1]} planes) vs ours: "
            f"{_psnr(decoded, ours_held):6.2f} dB; vs captured: {_psnr(decoded, truth):6.2f} dB; "
            f"vs the blend of our node images: {_psnr(decoded, blend):6.2f} dB; at its nodes "
            f"vs ours: {_psnr(nodes_decoded, nodes_ours):6.2f} dB (max {255 * worst:.2f} codes, "
            f"PCA truncation RMS {255 * pca.rms_truncation:.3f} codes)"
        )


if __name__ == "__main__":
    main()
