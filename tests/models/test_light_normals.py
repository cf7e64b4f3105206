"""Tests of models.light_normals: the compiled kernel against the NumPy path
(`refine_normals_at_lights` started from the moment's normals) on synthetic stacks, and
against the true normals of Ward fields."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import distribution, hemisphere
from models.errors import InvalidInputError, NonFiniteError, ShapeError
from models.estimators import train
from models.estimators.maps import function_map
from models.field_maps import normals_albedo_from_moments
from models.field_refine import light_view, refine_normals_at_lights
from models.light_normals import LightNormals
from models.reflectance import reflectance_field

DOMAIN = hemisphere(10)

FLOAT32_NORMAL = 2e-5
"""Normals of the kernel (float32 sums, float64 solves) against the NumPy path's
(float32 sums and solves): float32 rounding of 3 x 3 systems of sums over 49 lights
(measured up to ~3e-6 per component)."""

FLOAT32_ALBEDO_REL = 2e-5

BOUNDARY_FRACTION = 0.01
"""Pixels whose mask may differ between the paths: a light within float32 rounding of
the shadow or mirror-cone boundary (measured 0 of 2,000 here)."""

WARD_REFINED_DEG = 1.0
"""The kernel's normals of Ward fields (0.6 diffuse, a lobe of 0.1 at alpha 0.2, tilts
0-50 degrees, 10-degree domain) against the truth (measured at most 0.70 degree, mean
0.28, where the moment errs by 5.0 on average and up to 7.9)."""

WARD_ALBEDO_REL = 0.03
"""Their albedo against rho_d (the lobe's tails outside the cone; measured 2.1 %)."""


def _dome() -> np.ndarray:
    """49 directions on rings 10-70 degrees from +z."""
    t, phi = np.radians(np.arange(10, 80, 10)), np.radians(np.arange(0, 360, 52))
    return np.stack(
        [np.outer(np.sin(t), np.cos(phi)), np.outer(np.sin(t), np.sin(phi)),
         np.outer(np.cos(t), np.ones(7))], axis=-1,
    ).reshape(-1, 3)  # fmt: skip


H = np.stack([distribution(DOMAIN, [x], [1.0]) for x in _dome()])
VIEW = light_view(H, DOMAIN)
FAST = LightNormals(VIEW, DOMAIN)


def _normals(count: int, max_tilt_deg: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.radians(rng.uniform(0.0, max_tilt_deg, count))
    phi = rng.uniform(0.0, 2 * np.pi, count)
    return np.stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.cos(t)], axis=-1)


def _ward_stack(normals: np.ndarray, seed: int) -> np.ndarray:
    """Ward fields (P, n) of random diffuse and specular weights at the normals."""
    rng = np.random.default_rng(seed)
    rho_d = rng.uniform(0.1, 0.9, len(normals))
    rho_s = rng.uniform(0.0, 0.2, len(normals))
    return np.stack(
        [reflectance_field("ward", DOMAIN.vectors, n, rho_d=d, rho_s=s, alpha=0.2)
         for n, d, s in zip(normals, rho_d, rho_s, strict=True)]
    )  # fmt: skip


def _reference(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy path: the moment's normals, then `refine_normals_at_lights`."""
    start, _ = normals_albedo_from_moments(values[:, :3].astype(np.float64), DOMAIN)
    return refine_normals_at_lights(values[:, 3:], VIEW, start)


def _error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


class TestLightNormals:
    def test_kernel_matches_the_numpy_path(self) -> None:
        truth = _normals(400, 60.0, 0)
        f = _ward_stack(truth, 1)
        noise = 1 + 0.02 * np.random.default_rng(2).standard_normal((len(f), 3 + FAST.m))
        values = ((f @ FAST.operator.T) * noise).astype(np.float32)
        normals, albedo = FAST.from_values(values)
        expected_n, expected_a = _reference(values)
        assert normals.dtype == np.float32 and albedo.dtype == np.float32
        close = np.all(np.abs(normals - expected_n) < FLOAT32_NORMAL, axis=1)
        close &= np.abs(albedo - expected_a) <= FLOAT32_ALBEDO_REL * np.abs(expected_a)
        assert np.mean(~close) <= BOUNDARY_FRACTION, np.flatnonzero(~close)
        # the refinement moved the normals (a kernel returning its start would fail)
        start, _ = normals_albedo_from_moments(values[:, :3], DOMAIN)
        assert np.median(_error_deg(start, expected_n)) > 100 * FLOAT32_NORMAL

    def test_ward_normals_near_the_truth(self) -> None:
        truth = _normals(200, 50.0, 3)
        f = reflectance_field("ward", DOMAIN.vectors, truth[:, None, :], rho_d=0.6,
                              rho_s=0.1, alpha=0.2)[:, 0]  # fmt: skip
        normals, albedo = FAST.from_values(f @ FAST.operator.T)
        start, _ = normals_albedo_from_moments(f @ FAST.operator[:3].T, DOMAIN)
        after = _error_deg(normals, truth)
        assert np.max(after) < WARD_REFINED_DEG, np.max(after)
        assert np.mean(after) < np.mean(_error_deg(start, truth)) / 3
        assert_allclose(albedo, 0.6, rtol=WARD_ALBEDO_REL)

    def test_lambertian_fields(self) -> None:
        truth = _normals(50, 60.0, 5)
        albedo = np.linspace(0.1, 1.0, 50)
        f = reflectance_field("lambert", DOMAIN.vectors, truth, rho_d=albedo)
        normals, a = FAST.from_values(f @ FAST.operator.T)
        expected_n, expected_a = _reference(f @ FAST.operator.T)
        assert_allclose(normals, expected_n, atol=FLOAT32_NORMAL)
        assert_allclose(a, expected_a, rtol=FLOAT32_ALBEDO_REL)

    def test_of_pixels_is_the_gemm_then_the_kernel(self) -> None:
        rng = np.random.default_rng(6)
        truth = _normals(300, 60.0, 7)
        f = _ward_stack(truth, 8)
        # (P, m) pixel values, 9,000 of them: several blocks, shared by the cores
        v = np.tile((f @ H.T).astype(np.float32), (30, 1))
        v *= (1 + 0.01 * rng.standard_normal(v.shape)).astype(np.float32)
        W = np.linalg.pinv(H)  # a linear estimator (n, m)
        b = 1e-3 * rng.uniform(size=DOMAIN.n)
        normals, albedo = FAST.of_pixels(v, W, b)
        values = (v.astype(np.float64) @ W.T + b) @ FAST.operator.T
        expected_n, expected_a = FAST.from_values(values.astype(np.float32))
        close = np.all(np.abs(normals - expected_n) < FLOAT32_NORMAL, axis=1)
        close &= np.abs(albedo - expected_a) <= FLOAT32_ALBEDO_REL * np.abs(expected_a)
        assert np.mean(~close) <= BOUNDARY_FRACTION

    def test_batch_shape_and_edge_cases(self) -> None:
        f = reflectance_field("lambert", DOMAIN.vectors, [0.0, 0.0, 1.0], rho_d=0.5)
        values = np.broadcast_to(f @ FAST.operator.T, (2, 3, 3 + FAST.m))
        normals, albedo = FAST.from_values(values)
        assert normals.shape == (2, 3, 3) and albedo.shape == (2, 3)
        assert_allclose(normals, np.broadcast_to([0.0, 0.0, 1.0], (2, 3, 3)), atol=1e-5)
        # a zero pixel: +z (the moment's convention) and albedo 0
        zero_n, zero_a = FAST.from_values(np.zeros((1, 3 + FAST.m)))
        assert_allclose(zero_n, [[0.0, 0.0, 1.0]])
        assert_allclose(zero_a, [0.0])
        empty_n, empty_a = FAST.from_values(np.zeros((0, 3 + FAST.m), dtype=np.float32))
        assert empty_n.shape == (0, 3) and empty_a.shape == (0,)

    def test_bad_input(self) -> None:
        with pytest.raises(ShapeError):
            FAST.from_values(np.zeros((4, FAST.m)))
        with pytest.raises(NonFiniteError):
            FAST.from_values(np.full((1, 3 + FAST.m), np.nan))
        with pytest.raises(ShapeError):
            FAST.of_pixels(np.zeros((2, FAST.m)), np.zeros((DOMAIN.n + 1, FAST.m)))
        with pytest.raises(ShapeError):
            FAST.of_pixels(np.zeros((2, 3, FAST.m)), np.zeros((DOMAIN.n, FAST.m)))
        with pytest.raises(InvalidInputError):
            LightNormals(VIEW, DOMAIN, mirror_deg=95.0)
        with pytest.raises(InvalidInputError):
            LightNormals(VIEW, object())  # type: ignore[arg-type]


class TestChannelsAndMaps:
    """`LightNormals.of_map` / `of_fields`: one normal per pixel (of its channels' mean
    row), one albedo per channel at that normal and its mask, through any estimator's
    map of the operator."""

    def _rgb(self) -> tuple[np.ndarray, np.ndarray]:
        """Ward fields (P 3, n) of 120 pixels, channels of diffuse 0.2-0.8 and one lobe."""
        truth = _normals(120, 50.0, 11)
        rng = np.random.default_rng(12)
        rho_d = rng.uniform(0.2, 0.8, (120, 3))
        f = np.stack(
            [reflectance_field("ward", DOMAIN.vectors, n, rho_d=d, rho_s=0.05, alpha=0.2)
             for n, row in zip(truth, rho_d, strict=True) for d in row]
        )  # fmt: skip
        return f, truth

    def _reference(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The NumPy path per channel: the mean row's normal, then each channel's
        Lambertian factor on it (`refine_normals_at_lights` with no step)."""
        rows = values.reshape(-1, 3, 3 + FAST.m)
        normals, _ = _reference(rows.mean(axis=1))
        many = np.repeat(normals, 3, axis=0)
        _, albedo = refine_normals_at_lights(values[:, 3:], VIEW, many, iterations=0)
        return normals, albedo.reshape(-1, 3)

    def _check(self, normals, albedo, expected_n, expected_a) -> None:  # type: ignore[no-untyped-def]
        close = np.all(np.abs(normals - expected_n) < FLOAT32_NORMAL, axis=1)
        bound = FLOAT32_ALBEDO_REL * np.abs(expected_a) + 1e-6
        close &= np.all(np.abs(albedo - expected_a) <= bound, axis=1)
        assert np.mean(~close) <= BOUNDARY_FRACTION, np.flatnonzero(~close)

    def test_one_normal_per_pixel_and_an_albedo_per_channel(self) -> None:
        f, _ = self._rgb()
        estimator = train("pseudo_inverse", H)
        v = (f @ H.T).astype(np.float32)
        normals, albedo = FAST.of_map(estimator.relighting(FAST.operator), v, channels=3)
        assert normals.shape == (120, 3) and albedo.shape == (120, 3)
        values = (v.astype(np.float64) @ estimator.W.T + estimator.b) @ FAST.operator.T
        self._check(normals, albedo, *self._reference(values.astype(np.float32)))
        # the channels differ: a kernel answering one albedo for all would fail
        assert np.min(np.ptp(albedo, axis=1)) > 0.01

    def test_a_map_that_is_not_one_product_gives_the_same(self) -> None:
        f, _ = self._rgb()
        estimator = train("pseudo_inverse", H)
        v = (f @ H.T).astype(np.float32)
        affine = estimator.relighting(FAST.operator)
        A, c = affine.affine
        posterior = function_map(affine.names, lambda x: x @ A.T + c)  # as a mixture's
        assert posterior.affine is None
        expected = FAST.of_map(affine, v, channels=3)
        got = FAST.of_map(posterior, v, channels=3)
        self._check(*got, *expected)
        # fields given: their rows, not the map's
        fields = v.astype(np.float64) @ estimator.W.T + estimator.b
        self._check(*FAST.of_map(posterior, v, channels=3, fields=fields), *expected)
        self._check(*FAST.of_fields(fields, channels=3), *expected)

    def test_bad_channels_and_shapes(self) -> None:
        estimator = train("pseudo_inverse", H)
        values = estimator.relighting(FAST.operator)
        with pytest.raises(ShapeError):
            FAST.of_map(values, np.zeros((4, FAST.m), np.float32), channels=3)
        with pytest.raises(InvalidInputError):
            FAST.of_map(values, np.zeros((3, FAST.m), np.float32), channels=0)
        with pytest.raises(ShapeError):
            FAST.of_fields(np.zeros((2, DOMAIN.n + 1)))
        with pytest.raises(NonFiniteError):
            FAST.of_map(values, np.full((3, FAST.m), np.nan, np.float32), channels=3)
        # a pixel of no light: +z and albedo 0 in every channel
        normals, albedo = FAST.of_map(values, np.zeros((3, FAST.m), np.float32), channels=3)
        assert_allclose(normals, [[0.0, 0.0, 1.0]], atol=1e-6)
        assert_allclose(albedo, 0.0, atol=1e-6)
