"""models.rti: light bases against their closed forms, fits, quantisation, PCA planes.

The decoders here are written from the formats (OpenLIME's ShaderRTI: a PTM pixel is
sum_j b_j(l) (c_j / 255 - bias_j) scale_j; an MRGB pixel is mean(l) + sum_p B_p(l) r_p
with B_p = (q - 127) / range_p) and never call models.rti's own evaluation of them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import hemisphere
from models.errors import IllConditionedError, InvalidInputError, UnknownNameError
from models.rti.bases import (
    bilinear_nodes,
    bilinear_weights,
    hsh_basis,
    legacy_hsh_basis,
    light_basis,
    ptm_basis,
)
from models.rti.colour import lrgb_planes
from models.rti.fit import dequantise, fit_coefficients, fit_operator, quantise_planes
from models.rti.planes import fit_planes, pca_planes, relit_map

RNG_SEED = 19


def _lights(count: int, seed: int = RNG_SEED, max_tilt: float = 0.8) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-max_tilt, max_tilt, (count, 2))
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) < max_tilt]
    return np.c_[xy, np.sqrt(1 - (xy**2).sum(axis=1))]


class TestBases:
    def test_ptm_terms_in_openlime_order(self) -> None:
        lx, ly = 0.3, -0.4
        light = [lx, ly, math.sqrt(1 - lx * lx - ly * ly)]
        assert_allclose(ptm_basis(light), [1, lx, ly, lx * lx, lx * ly, ly * ly], rtol=1e-12)

    def test_hsh_closed_form_at_one_light(self) -> None:
        # Gautron et al.'s terms with OpenLIME's pi = 3.1415, written out
        pi = 3.1415
        theta, phi = 0.6, 2.2
        light = [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
        c = math.cos(theta)
        r = math.sqrt(c - c * c)
        expected = [
            1 / math.sqrt(2 * pi),
            math.sqrt(6 / pi) * math.cos(phi) * r,
            math.sqrt(3 / (2 * pi)) * (2 * c - 1),
            math.sqrt(6 / pi) * r * math.sin(phi),
            math.sqrt(30 / pi) * math.cos(2 * phi) * (c * c - c),
            math.sqrt(30 / pi) * math.cos(phi) * (2 * c - 1) * r,
            math.sqrt(5 / (2 * pi)) * (1 - 6 * c + 6 * c * c),
            math.sqrt(30 / pi) * (2 * c - 1) * r * math.sin(phi),
            math.sqrt(30 / pi) * (c * c - c) * math.sin(2 * phi),
        ]
        assert_allclose(hsh_basis(light), expected, rtol=1e-9, atol=1e-12)
        assert_allclose(hsh_basis(light, order=2), expected[:4], rtol=1e-9, atol=1e-12)

    def test_hsh_clamps_elevation_as_openlime(self) -> None:
        grazing = [math.cos(0.05), 0.0, math.sin(0.05)]  # 0.05 rad above the horizon
        floor = [math.cos(0.15), 0.0, math.sin(0.15)]
        assert_allclose(hsh_basis(grazing), hsh_basis(floor), rtol=1e-12)

    def test_legacy_hsh_is_orthonormal_on_the_hemisphere(self) -> None:
        domain = hemisphere(1.0)
        H = legacy_hsh_basis(domain.vectors)
        gram = (H * domain.solid_angles[:, None]).T @ H
        assert_allclose(gram, np.eye(9), atol=2e-2)

    def test_unknown_basis_and_bad_directions(self) -> None:
        with pytest.raises(UnknownNameError):
            light_basis("sh9", [[0, 0, 1]])
        with pytest.raises(InvalidInputError):
            ptm_basis([0.0, 0.0, -1.0])
        with pytest.raises(InvalidInputError):
            hsh_basis([[np.nan, 0, 1]])
        with pytest.raises(InvalidInputError):
            hsh_basis([0, 0, 1], order=4)

    def test_bilinear_nodes_on_openlime_grid(self) -> None:
        R = 7
        nodes = bilinear_nodes(R)
        assert nodes.shape == (R * R, 3)
        assert_allclose(np.linalg.norm(nodes, axis=1), 1.0, rtol=1e-12)
        assert np.all(nodes[:, 2] >= 0)
        # OpenLIME's map: x = ((lx + ly) / s + 1) / 2 (R - 1), y = ((ly - lx) / s + 1) / 2 (R - 1)
        s = np.abs(nodes).sum(axis=1)
        x = ((nodes[:, 0] + nodes[:, 1]) / s + 1) / 2 * (R - 1)
        y = ((nodes[:, 1] - nodes[:, 0]) / s + 1) / 2 * (R - 1)
        index = np.rint(x) + np.rint(y) * R
        assert_allclose(index, np.arange(R * R))
        assert_allclose(x, np.rint(x), atol=1e-9)

    def test_bilinear_weights_interpolate_and_sum_to_one(self) -> None:
        R = 6
        weights = bilinear_weights(bilinear_nodes(R), R)
        assert_allclose(weights, np.eye(R * R), atol=1e-9)
        w = bilinear_weights(_lights(50), R)
        assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)
        assert np.all(w >= -1e-12) and np.all((w > 1e-12).sum(axis=1) <= 4)
        with pytest.raises(InvalidInputError):
            bilinear_nodes(1)


class TestFit:
    def test_recovers_coefficients_in_the_basis(self) -> None:
        lights = _lights(60)
        B = hsh_basis(lights)
        c = np.random.default_rng(1).normal(size=(3, 4, 9))
        assert_allclose(fit_coefficients(c @ B.T, B), c, atol=1e-9)

    def test_residual_orthogonal_to_the_basis(self) -> None:
        lights = _lights(40)
        B = ptm_basis(lights)
        x = np.random.default_rng(2).uniform(0, 1, (5, lights.shape[0]))
        residual = x - fit_coefficients(x, B) @ B.T
        assert_allclose(residual @ B, 0.0, atol=1e-10)

    def test_weighted_fit_solves_weighted_normal_equations(self) -> None:
        lights = _lights(40)
        B = ptm_basis(lights)
        w = np.random.default_rng(3).uniform(0.5, 2.0, lights.shape[0])
        x = np.random.default_rng(4).uniform(0, 1, lights.shape[0])
        c = fit_operator(B, w) @ x
        assert_allclose((B * w[:, None]).T @ (B @ c - x), 0.0, atol=1e-10)

    def test_lights_in_one_plane_cannot_fit_ptm(self) -> None:
        theta = np.linspace(-1.2, 1.2, 15)
        lights = np.c_[np.sin(theta), np.zeros_like(theta), np.cos(theta)]
        with pytest.raises(IllConditionedError):
            fit_operator(ptm_basis(lights))


class TestQuantise:
    def test_round_trip_within_half_a_step(self) -> None:
        planes = np.random.default_rng(5).normal(size=(64, 64, 9)) * [1, 2, 3, 4, 5, 6, 7, 8, 9]
        q = quantise_planes(planes)
        assert q.codes.dtype == np.uint8
        assert q.codes.min() == 0 and q.codes.max() == 255
        # decode as the format says: (c / 255 - bias) * scale
        decoded = (q.codes / 255.0 - q.bias) * q.scale
        assert np.all(np.abs(decoded - planes) <= q.scale / 510 * (1 + 1e-9))
        assert_allclose(dequantise(q), decoded)

    def test_constant_plane(self) -> None:
        q = quantise_planes(np.full((4, 2), 0.25))
        assert_allclose((q.codes / 255.0 - q.bias) * q.scale, 0.25, atol=1e-12)


class TestPlanes:
    def test_fit_planes_are_the_fit_of_the_relit_values(self) -> None:
        rng = np.random.default_rng(6)
        lights = _lights(50)
        N, m = lights.shape[0], 5
        A, c = rng.uniform(0, 0.3, (N, m)), rng.uniform(0, 0.1, N)
        gain = np.array([1.0, 0.8, 0.6])
        T, t = relit_map(A, c, 3, gain)
        B = ptm_basis(lights)
        planes = fit_planes(T, t, fit_operator(B))
        v = rng.uniform(0, 1, (10, 3, m))
        coefficients = planes.apply(v.reshape(10, -1)).reshape(10, 6, 3)
        relit = gain[None, :, None] * (v @ A.T + c)  # (10, 3, N)
        expected, *_ = np.linalg.lstsq(B, relit.reshape(30, N).T, rcond=None)
        assert_allclose(coefficients.transpose(0, 2, 1).reshape(30, 6), expected.T, atol=1e-9)

    def test_pca_planes_decode_to_the_relit_values(self) -> None:
        rng = np.random.default_rng(7)
        R, m = 8, 6
        nodes = bilinear_nodes(R)
        A = rng.uniform(0, 0.15, (R * R, m)) * (0.5 + nodes[:, 2:3])
        T, t = relit_map(A, np.full(R * R, 0.02), 1)
        v = rng.uniform(0, 1, (4000, m))
        pca = pca_planes(T, t, v.mean(axis=0), np.cov(v.T), max_planes=9)
        # rank 6, and the mean's 8-bit rounding (0.29 codes RMS) a seventh direction
        assert pca.planes.M.shape[0] == 9
        q = quantise_planes(pca.planes.apply(v))
        r = (q.codes / 255.0 - q.bias) * q.scale  # (P, k)
        mean = pca.mean_codes / 255.0  # (N, 3)
        basis = (pca.basis_codes - 127.0) / pca.ranges[:, None, None]  # (k, N, 3)
        decoded = mean[None] + np.einsum("pk,knc->pnc", r, basis)
        relit = v @ A.T + 0.02
        error = decoded - relit[:, :, None]
        assert np.sqrt(np.mean(error**2)) < 0.6 / 255
        assert np.max(np.abs(error)) < 3 / 255

    def test_bad_plane_counts(self) -> None:
        T, t = relit_map(np.ones((4, 1)), np.zeros(4), 1)
        with pytest.raises(InvalidInputError):
            pca_planes(T, t, [0.5], [[0.01]], max_planes=4)
        with pytest.raises(InvalidInputError):
            relit_map(np.ones((4, 1)), np.zeros(4), 2)


class TestTiledQuantisation:
    def test_limits_quantise_a_part_as_the_whole(self) -> None:
        rng = np.random.default_rng(4)
        planes = rng.normal(size=(40, 30, 5))
        whole = quantise_planes(planes)
        low, high = planes.min(axis=(0, 1)), planes.max(axis=(0, 1))
        part = quantise_planes(planes[10:20, 5:9], limits=(low, high))
        assert_allclose(part.scale, whole.scale, rtol=1e-12)
        assert_allclose(part.bias, whole.bias, rtol=1e-12)
        assert np.array_equal(part.codes, whole.codes[10:20, 5:9])

    def test_bad_limits(self) -> None:
        with pytest.raises(InvalidInputError):
            quantise_planes(np.zeros((2, 2)), limits=(np.ones(2), np.zeros(2)))


class TestLRGB:
    def test_a_colour_times_one_luminance_is_exact(self) -> None:
        rng = np.random.default_rng(2)
        lights = hemisphere(10.0).vectors
        B = ptm_basis(lights)  # (N, 6)
        luminance = rng.normal(size=(50, 6))
        colour = rng.uniform(0.2, 1.5, size=(50, 3))
        rgb = (luminance[:, :, None] * colour[:, None, :]).reshape(50, 18)  # plane 3 j + c
        planes = lrgb_planes(rgb, B)
        # a colour times one luminance is the lrgb layout itself: decoded the same
        decoded = planes[:, :3, None] * (planes[:, 3:] @ B.T)[:, None, :]
        expected = np.einsum("pjc,nj->pcn", rgb.reshape(50, 6, 3), B)
        assert_allclose(decoded, expected, rtol=1e-9, atol=1e-12)
        assert_allclose(planes[:, :3].mean(axis=1), 1.0, rtol=1e-12)

    def test_the_colour_is_the_least_squares_factor(self) -> None:
        lights = hemisphere(10.0).vectors
        B = ptm_basis(lights)
        rng = np.random.default_rng(3)
        rgb = rng.normal(size=(1, 18))
        planes = lrgb_planes(rgb, B)
        shading = B @ planes[0, 3:]  # the luminance at the lights
        for c in range(3):
            relit = B @ rgb[0].reshape(6, 3)[:, c]
            best = (relit @ shading) / (shading @ shading)
            assert_allclose(planes[0, c], best, rtol=1e-10)

    def test_black_pixels_have_a_white_colour(self) -> None:
        planes = lrgb_planes(np.zeros((2, 18)), np.eye(6))
        assert planes[:, :3].tolist() == [[1.0, 1.0, 1.0]] * 2
