"""Tests of models.field_maps: normals, albedo and Ward maps from reflectance fields,
against closed forms (Lambertian and Ward fields at tilted normals)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import DirectionSet, hemisphere
from models.errors import InvalidInputError, NonFiniteError, ShapeError
from models.field_maps import (
    SPECULAR_BIAS,
    _closed_form_moment,
    moment_operator,
    normals_albedo,
    normals_albedo_from_moments,
    ward_fit,
    ward_maps,
)
from models.reflectance import reflectance_field, ward_to_rti

DOMAIN = hemisphere(3)

LAMBERT_NORMAL_DEG = 0.01
"""Normals of Lambertian fields on the 3-degree domain, calibrated table (measured 0.003)."""

LAMBERT_ALBEDO_REL = 2e-4
"""Albedo of Lambertian fields on the 3-degree domain (measured 2e-5 after calibration)."""

COARSE_NORMAL_DEG = 0.2
"""The same on a 10-degree domain: the azimuthal part of its quadrature error remains
(measured 0.10 degree)."""

COARSE_ALBEDO_REL = 2e-3

CLOSED_FORM_REL = 5e-4
"""The 3-degree domain's moment of a clamped cosine against the lune's closed form
(quadrature; measured 3.3e-4 at the horizon)."""

WARD_NORMAL_DEG = 0.01
WARD_PARAMETER_REL = 1e-3
"""Ward fields at tilts <= 40 degrees, alpha in [0.05, 0.3]: the fit's tolerances
(measured exact to 1e-6 on 300 random materials)."""


def _normals(tilt_deg: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    t = np.radians(tilt_deg)
    return np.stack([np.sin(t) * np.cos(azimuth), np.sin(t) * np.sin(azimuth), np.cos(t)], -1)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


class TestNormalsAlbedo:
    @pytest.mark.parametrize(
        ("domain", "normal_tol", "albedo_tol"),
        [(DOMAIN, LAMBERT_NORMAL_DEG, LAMBERT_ALBEDO_REL),
         (hemisphere(10), COARSE_NORMAL_DEG, COARSE_ALBEDO_REL)],
    )  # fmt: skip
    def test_lambertian_fields_at_tilted_normals(
        self, domain: DirectionSet, normal_tol: float, albedo_tol: float
    ) -> None:
        rng = np.random.default_rng(3)
        tilt = np.concatenate([np.arange(0.0, 86.0, 5.0), rng.uniform(0, 85, 40)])
        n = _normals(tilt, rng.uniform(0, 2 * np.pi, tilt.size))
        albedo = rng.uniform(0.05, 1.0, tilt.size)
        f = reflectance_field("lambert", domain.vectors, n, rho_d=albedo)
        normals, estimate = normals_albedo(f, domain)
        assert np.max(_angle_deg(normals, n)) <= normal_tol
        assert_allclose(estimate, albedo, rtol=albedo_tol)
        assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-12)

    def test_moment_is_the_closed_form_of_the_clipped_lobe(self) -> None:
        t = np.radians(np.arange(0.0, 90.1, 7.5))
        n = _normals(np.degrees(t), np.zeros_like(t))
        M = np.maximum(n @ DOMAIN.vectors.T, 0.0) @ moment_operator(DOMAIN).T
        radial, z = _closed_form_moment(t)
        assert_allclose(M[:, 0], radial, rtol=CLOSED_FORM_REL, atol=CLOSED_FORM_REL)
        assert_allclose(M[:, 2], z, rtol=CLOSED_FORM_REL, atol=CLOSED_FORM_REL)
        # t = 0 is the full cosine lobe, 2 pi / 3; at t = 90 the moment tilts 57.5 degrees
        assert_allclose(z[0], 2 * math.pi / 3, rtol=1e-15)
        assert math.degrees(math.atan2(radial[-1], z[-1])) == pytest.approx(57.518, abs=1e-3)

    def test_composes_with_a_linear_estimator(self) -> None:
        # the moments of W v + b are (A W) v + A b: the service's fast path
        rng = np.random.default_rng(5)
        W = rng.uniform(0.0, 1.0, (DOMAIN.n, 7))
        b = rng.uniform(0.0, 0.1, DOMAIN.n)
        v = rng.uniform(0.0, 1.0, (11, 7))
        A = moment_operator(DOMAIN)
        direct = normals_albedo(v @ W.T + b, DOMAIN)
        composed = normals_albedo_from_moments(v @ (A @ W).T + A @ b, DOMAIN)
        for one, other in zip(direct, composed, strict=True):
            assert_allclose(one, other, rtol=1e-10, atol=1e-12)

    def test_float32_and_batch_shapes(self) -> None:
        n = _normals(np.array([[10.0, 30.0], [50.0, 70.0]]), np.array([[0.1, 1.0], [2.0, 3.0]]))
        f = reflectance_field("lambert", DOMAIN.vectors, n, rho_d=0.5)
        normals, albedo = normals_albedo(f.astype(np.float32), DOMAIN)
        assert normals.shape == (2, 2, 3) and albedo.shape == (2, 2)
        assert normals.dtype == np.float32 and albedo.dtype == np.float32
        assert np.max(_angle_deg(normals.astype(np.float64), n)) < 0.05  # float32 rounding
        assert_allclose(albedo, 0.5, rtol=1e-3)

    def test_large_batches_in_threaded_blocks(self) -> None:
        # past _PARALLEL_ROWS the blocks run on threads: the same answers as alone
        M = np.random.default_rng(8).uniform(-0.5, 1.0, (140_000, 3))
        normals, albedo = normals_albedo_from_moments(M, DOMAIN)
        for rows in (slice(0, 7), slice(70_001, 70_009), slice(139_990, None)):
            alone = normals_albedo_from_moments(M[rows], DOMAIN)
            assert_allclose(normals[rows], alone[0], rtol=1e-12, atol=1e-15)
            assert_allclose(albedo[rows], alone[1], rtol=1e-12)

    def test_zero_and_downward_moments(self) -> None:
        normals, albedo = normals_albedo_from_moments([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]], DOMAIN)
        assert_allclose(normals, [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
        assert albedo[0] == 0.0
        # a moment at the horizon (beyond any Lambertian one) gets a normal on the horizon
        normals, _ = normals_albedo_from_moments([[1.0, 0.0, 0.0]], DOMAIN)
        assert_allclose(normals, [[1.0, 0.0, 0.0]], atol=1e-12)

    def test_specular_bias_is_as_stated(self) -> None:
        for tilt, (error_deg, ratio) in SPECULAR_BIAS.items():
            n = _normals(np.array(tilt), np.array(0.0))
            f = reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.5, rho_s=0.2, alpha=0.2)
            normals, albedo = normals_albedo(f, DOMAIN)
            assert _angle_deg(normals, n) == pytest.approx(error_deg, abs=0.01)
            assert albedo / 0.5 == pytest.approx(ratio, abs=1e-3)
            # it tilts too far, towards the mirror direction
            assert math.degrees(math.acos(normals[2])) > tilt

    @pytest.mark.parametrize(
        ("fields", "error"),
        [(np.ones((2, 5)), ShapeError), (np.full((1, DOMAIN.n), np.nan), NonFiniteError),
         (np.array([["a"] * DOMAIN.n]), InvalidInputError)],
    )  # fmt: skip
    def test_bad_fields(self, fields: np.ndarray, error: type[Exception]) -> None:
        with pytest.raises(error):
            normals_albedo(fields, DOMAIN)

    def test_bad_domain_and_moments(self) -> None:
        with pytest.raises(InvalidInputError, match="DirectionSet"):
            normals_albedo(np.ones((1, 3)), np.eye(3))
        with pytest.raises(InvalidInputError, match="DirectionSet"):
            moment_operator("hemisphere")
        with pytest.raises(ShapeError):
            normals_albedo_from_moments(np.ones((4, 2)), DOMAIN)
        with pytest.raises(NonFiniteError):
            normals_albedo_from_moments([[0.0, np.inf, 1.0]], DOMAIN)


class TestWardFit:
    def test_recovers_ward_fields_at_tilted_normals(self) -> None:
        rng = np.random.default_rng(11)
        P = 40
        n = _normals(rng.uniform(0, 40, P), rng.uniform(0, 2 * np.pi, P))
        truth = {
            "rho_d": rng.uniform(0.1, 0.9, P),
            "rho_s": rng.uniform(0.05, 0.5, P),
            "alpha": np.exp(rng.uniform(math.log(0.05), math.log(0.3), P)),
        }
        f = reflectance_field("ward", DOMAIN.vectors, n, **truth)
        fit = ward_fit(f, DOMAIN)
        assert np.max(_angle_deg(fit["normals"], n)) <= WARD_NORMAL_DEG
        for name, value in truth.items():
            assert_allclose(fit[name], value, rtol=WARD_PARAMETER_REL)
        assert np.max(fit["residual"]) < 1e-3
        # where the moment's normal is biased by 5 degrees and more
        moment_normals, _ = normals_albedo(f, DOMAIN)
        assert np.max(_angle_deg(moment_normals, n)) > 5.0

    def test_oblique_camera_and_lambertian_fields(self) -> None:
        camera = np.array([math.sin(0.3), 0.0, math.cos(0.3)])
        n = _normals(np.array([0.0, 25.0]), np.array([0.0, 2.0]))
        f = reflectance_field("ward", DOMAIN.vectors, n, camera, rho_d=0.3, rho_s=0.4, alpha=0.12)
        fit = ward_fit(f, DOMAIN, camera)
        assert np.max(_angle_deg(fit["normals"], n)) <= WARD_NORMAL_DEG
        assert_allclose(fit["alpha"], 0.12, rtol=WARD_PARAMETER_REL)
        lambert = reflectance_field("lambert", DOMAIN.vectors, n, rho_d=0.6)
        fit = ward_fit(lambert, DOMAIN)
        assert_allclose(fit["rho_d"] + fit["rho_s"] * 0.0, 0.6, rtol=WARD_PARAMETER_REL)
        assert np.max(fit["rho_s"]) < 1e-3
        assert np.max(_angle_deg(fit["normals"], n)) <= WARD_NORMAL_DEG

    def test_ward_maps_are_openlime_gloss(self) -> None:
        n = _normals(np.array([5.0, 15.0, 30.0]), np.array([0.0, 1.0, 4.0]))
        alpha = np.array([0.06, 0.15, 0.25])
        f = reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.25, rho_s=0.3, alpha=alpha)
        maps = ward_maps(f.reshape(1, 3, -1), DOMAIN)
        kd, ks, gloss = ward_to_rti(0.25, 0.3, alpha)
        assert set(maps) == {"kd", "ks", "gloss"} and maps["gloss"].shape == (1, 3)
        assert_allclose(maps["kd"][0], kd, rtol=WARD_PARAMETER_REL)
        assert_allclose(maps["ks"][0], ks, rtol=WARD_PARAMETER_REL)
        assert_allclose(maps["gloss"][0], gloss, atol=1e-3)

    def test_zero_fields_and_bad_input(self) -> None:
        fit = ward_fit(np.zeros((2, DOMAIN.n)), DOMAIN)
        assert_allclose(fit["rho_d"], 0.0) and assert_allclose(fit["rho_s"], 0.0)
        assert np.all(fit["residual"] == 0.0)
        with pytest.raises(InvalidInputError, match="camera"):
            ward_fit(np.zeros((1, DOMAIN.n)), DOMAIN, camera=(0.0, 1.0, 0.0))
        with pytest.raises(ShapeError):
            ward_maps(np.zeros((1, 4)), DOMAIN)
        with pytest.raises(NonFiniteError):
            ward_fit(np.full((1, DOMAIN.n), np.nan), DOMAIN)

    def test_alpha_bound_and_starting_normals(self) -> None:
        n = _normals(np.array([10.0, 35.0]), np.array([0.5, 2.5]))
        f = reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.3, rho_s=0.2, alpha=0.4)
        bounded = ward_fit(f, DOMAIN, alpha_max=0.25)
        assert np.all(bounded["alpha"] <= 0.25 * (1 + 1e-12))
        assert np.all(bounded["residual"] > 1e-3)  # the lobe it cannot reach is left over
        started = ward_fit(f, DOMAIN, normals=n)  # from the true normals: the truth
        assert np.max(_angle_deg(started["normals"], n)) <= WARD_NORMAL_DEG
        assert_allclose(started["alpha"], 0.4, rtol=WARD_PARAMETER_REL)
        with pytest.raises(InvalidInputError, match="alpha_max"):
            ward_fit(f, DOMAIN, alpha_max=2.0)
        with pytest.raises(ShapeError, match="starting normals"):
            ward_fit(f, DOMAIN, normals=n[:1])

    def test_weights_stay_in_wards_ranges(self) -> None:
        # a lobe sharper than the domain resolves could take any weight; it is held to 1
        n = _normals(np.array([0.0]), np.array([0.0]))
        f = reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.2, rho_s=1.0, alpha=0.002)
        fit = ward_fit(f, DOMAIN)
        assert 0.0 <= fit["rho_s"][0] <= 1.0 and 0.0 <= fit["rho_d"][0] <= 1.0
