"""Tests of the model fit on hemisphere rigs (models.model_fit.hemisphere): a family's
parameters and the normal per pixel from its m values, against closed forms (pixels
simulated from known parameters and normals through the rig's exact rays)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import hemisphere
from models.domain import ray_matrix
from models.errors import InvalidInputError, ShapeError
from models.estimators import estimator_from_stored
from models.lights import DirectionalLight, SourceArray
from models.model_fit import HemisphereFitEstimator, ModelSelectionEstimator, train_model_fit
from models.reflectance import reflectance_field, ward_to_rti

DOMAIN = hemisphere(15)
RIG = [
    DirectionalLight((math.sin(t) * math.cos(p + t), math.sin(t) * math.sin(p + t), math.cos(t)))
    for t in np.radians([15.0, 30.0, 45.0, 60.0, 75.0])
    for p in np.radians(np.arange(0.0, 360.0, 45.0))
]
"""A dome of 40 directional lights: five rings of eight, each ring turned by its tilt."""

RAY_W, RAY_A = ray_matrix(RIG)

NORMAL_DEG = 1e-4
"""Noise-free Ward pixels: normals back to rounding of the fit (measured 1.2e-6 degree,
the arccos of a dot product one ulp from 1)."""

PARAMETER_RTOL = 1e-6
"""Noise-free Ward pixels: rho_d, rho_s, alpha (measured below 1e-13)."""

GGX_NORMAL_DEG = 0.5
"""Noise-free GGX pixels: the normal (measured 0.18 degree at most, 1e-5 median, on these
16 pixels): rho_s and f0 trade along a flat valley the fit stops in (a camera at +z sees
Schlick's Fresnel term as f0 nearly everywhere, so only rho_s f0 is determined)."""

GGX_RESIDUAL = 1e-3
"""Noise-free GGX pixels: the fit's RMS residual relative to the pixels' RMS."""

NOISY_NORMAL_DEG = 1.0
"""Ward pixels under 1 % relative noise: the mean normal error."""


def _normals(count: int, rng: np.random.Generator, top_deg: float = 40.0) -> np.ndarray:
    tilt = rng.uniform(0.0, math.radians(top_deg), count)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, count)
    return np.stack(
        [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=1
    )


def _pixels(family: str, normals: np.ndarray, **params: np.ndarray) -> np.ndarray:
    """The exact pixel values v = A f(w) of fields on the rig's rays (sensitivity 1)."""
    return reflectance_field(family, RAY_W, normals, (0.0, 0.0, 1.0), **params) @ RAY_A.T


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


@pytest.fixture(scope="module")
def ward() -> HemisphereFitEstimator:
    fit = train_model_fit("ward", RIG, DOMAIN, predict=False)
    assert isinstance(fit, HemisphereFitEstimator)
    return fit


def _ward_truth(count: int, seed: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    normals = _normals(count, rng)
    params = {
        "rho_d": rng.uniform(0.1, 0.8, count),
        "rho_s": rng.uniform(0.05, 0.5, count),
        "alpha": rng.uniform(0.1, 0.4, count),  # lobes the 40 lights resolve
    }
    return normals, params


class TestNoiseFreeRecovery:
    def test_ward_parameters_and_normal_come_back(self, ward: HemisphereFitEstimator) -> None:
        normals, params = _ward_truth(48, 1)
        result = ward.estimate(_pixels("ward", normals, **params))
        assert result.converged.all()
        assert result.normals is not None
        assert _angle_deg(result.normals, normals).max() < NORMAL_DEG
        for name, values in params.items():
            assert_allclose(result.parameters[name], values, rtol=PARAMETER_RTOL)
        truth = reflectance_field("ward", DOMAIN.vectors, normals, **params)
        assert_allclose(result.brdf, truth, rtol=1e-6, atol=1e-9)

    def test_ggx_normal_and_field_come_back(self) -> None:
        fit = train_model_fit("ggx", RIG, DOMAIN, predict=False)
        rng = np.random.default_rng(2)
        normals = _normals(16, rng)  # 16 pixels: the valley makes GGX fits slow
        params = {
            "rho_d": rng.uniform(0.1, 0.8, 16),
            "rho_s": rng.uniform(0.05, 0.5, 16),
            "alpha": rng.uniform(0.08, 0.4, 16),
            "f0": rng.uniform(0.02, 0.9, 16),
        }
        v = _pixels("ggx", normals, **params)
        result = fit.estimate(v)
        assert result.normals is not None
        assert _angle_deg(result.normals, normals).max() < GGX_NORMAL_DEG
        # two of the 16 (broad lobes, alpha 0.3-0.4) trade rho_d against the lobe by 0.042
        assert_allclose(result.parameters["rho_d"], params["rho_d"], atol=0.05)
        assert np.median(np.abs(result.parameters["rho_d"] - params["rho_d"])) < 1e-4
        # most pixels are explained (one of 16 stops at 41 % RMS residual, and is flagged)
        relative = result.residual / np.sqrt(np.mean(v**2, axis=1))
        assert np.median(relative) < GGX_RESIDUAL
        assert not result.converged[relative > 0.02].any()

    def test_selection_picks_the_family_and_fits_the_normal(self) -> None:
        auto = train_model_fit("auto", RIG, DOMAIN, families=["ward", "ggx"], predict=False)
        assert isinstance(auto, ModelSelectionEstimator) and auto.hemisphere
        normals, params = _ward_truth(16, 3)
        result = auto.estimate(_pixels("ward", normals, **params))
        assert result.family is not None and (result.family == "ward").all()
        assert result.normals is not None
        assert _angle_deg(result.normals, normals).max() < NORMAL_DEG
        assert_allclose(result.parameters["alpha"], params["alpha"], rtol=PARAMETER_RTOL)
        assert np.isnan(result.parameters["f0"]).all()


class TestNoisy:
    def test_relative_noise(self) -> None:
        fit = train_model_fit("ward", RIG, DOMAIN, noise={"relative": 0.01}, predict=False)
        normals, params = _ward_truth(64, 4)
        clean = _pixels("ward", normals, **params)
        rng = np.random.default_rng(5)
        result = fit.estimate(clean * (1.0 + 0.01 * rng.standard_normal(clean.shape)))
        assert result.normals is not None
        errors = _angle_deg(result.normals, normals)
        assert errors.mean() < NOISY_NORMAL_DEG
        assert result.converged.mean() > 0.9
        # the fit explains the noisy pixels about as well as the truth does
        assert np.median(result.residual / np.sqrt(np.mean(clean**2, axis=1))) < 0.02

    def test_predicted_rmse_is_measured(self) -> None:
        fit = train_model_fit(
            "ward", RIG, DOMAIN, noise={"relative": 0.01},
            parameters={"rho_d": [0.2, 0.6], "rho_s": [0.1, 0.3], "alpha": [0.1, 0.3]},
        )  # fmt: skip
        assert fit.predicted_rmse is not None and 0.0 <= fit.predicted_rmse < 0.05
        assert fit.summary["predicted_rmse_samples"] == 8


class TestInterface:
    def test_estimation_extras(self, ward: HemisphereFitEstimator) -> None:
        normals, params = _ward_truth(5, 6)
        v = _pixels("ward", normals, **params)
        include = frozenset({"kd", "ks", "gloss"})
        estimation = ward.estimation(v, include=include)
        assert estimation.brdf.shape == (5, DOMAIN.n)
        assert set(estimation.extras) == {
            "parameters", "residual", "converged", "normals", "albedo", "kd", "ks", "gloss",
        }  # fmt: skip
        kd, ks, gloss = ward_to_rti(params["rho_d"], params["rho_s"], params["alpha"])
        assert_allclose(estimation["albedo"], params["rho_d"], rtol=PARAMETER_RTOL)
        assert_allclose(estimation["kd"], kd, rtol=PARAMETER_RTOL)
        assert_allclose(estimation["ks"], ks, rtol=PARAMETER_RTOL)
        assert_allclose(estimation["gloss"], gloss, rtol=1e-5)
        assert ward.answer_values(include) == DOMAIN.n + 3 + 2 + 4 + 3

    def test_non_ward_maps_come_from_the_fitted_field(self) -> None:
        fit = train_model_fit("ggx", RIG, DOMAIN, predict=False)
        v = _pixels("ggx", np.array([[0.0, 0.0, 1.0]]), rho_d=0.4, rho_s=0.3, alpha=0.3, f0=0.5)
        estimation = fit.estimation(v, include=frozenset({"kd"}))
        assert 0.3 < float(estimation["kd"][0]) < 0.5  # Ward's diffuse term of the field
        assert "ks" not in estimation

    def test_stored_round_trip(self, ward: HemisphereFitEstimator) -> None:
        arrays, metadata = ward.to_stored()
        assert metadata["domain"] == "hemisphere"
        again = estimator_from_stored(arrays, metadata)
        assert again == ward
        normals, params = _ward_truth(3, 7)
        v = _pixels("ward", normals, **params)
        assert_allclose(again.estimate(v).brdf, ward.estimate(v).brdf, rtol=1e-12, atol=1e-15)

    def test_selection_round_trip(self) -> None:
        auto = train_model_fit("auto", RIG, DOMAIN, families=["ward"], predict=False)
        again = estimator_from_stored(*auto.to_stored())
        assert isinstance(again, ModelSelectionEstimator) and again.hemisphere
        assert again == auto

    def test_one_fit_per_input(self, ward: HemisphereFitEstimator) -> None:
        normals, params = _ward_truth(6, 8)
        v = _pixels("ward", normals, **params)
        first = ward.estimate(v)
        again = ward.estimation(v.copy(), include=frozenset({"kd"}))  # equal bytes, new array
        # every output of the same pixels is read from the first fit, read-only
        assert np.shares_memory(again.brdf, first.brdf)
        assert np.shares_memory(again["normals"], first.normals)
        assert not first.brdf.flags.writeable and not first.normals.flags.writeable
        kd = ward.estimation(v, include=frozenset({"kd", "gloss"}))
        assert np.shares_memory(kd["kd"], again["kd"])
        # other pixels (or another saturation level) are fitted
        other = ward.estimate(v[::-1])
        assert not np.shares_memory(other.brdf, first.brdf)
        assert_allclose(other.normals, first.normals[::-1], rtol=1e-9, atol=1e-12)
        flagged = ward.estimate(v, saturation=float(v.max()))
        assert not np.shares_memory(flagged.brdf, first.brdf) and not flagged.converged.all()

    def test_selection_fits_once_per_input(self) -> None:
        auto = train_model_fit("auto", RIG, DOMAIN, families=["ward"], predict=False)
        normals, params = _ward_truth(4, 9)
        v = _pixels("ward", normals, **params)
        first = auto.estimate(v)
        assert np.shares_memory(auto.estimation(v).brdf, first.brdf)
        assert first.family is not None and (first.family == "ward").all()

    def test_no_signal(self, ward: HemisphereFitEstimator) -> None:
        result = ward.estimate(np.zeros((2, len(RIG))))
        assert not result.converged.any()
        assert result.normals is not None and np.isnan(result.normals).all()
        assert np.isnan(result.brdf).all()


class TestBadInput:
    def test_a_view_angle_on_a_hemisphere(self) -> None:
        with pytest.raises(InvalidInputError, match="no view_deg"):
            train_model_fit("ward", RIG, DOMAIN, 45.0)

    def test_in_plane_lights(self) -> None:
        with pytest.raises(InvalidInputError, match="incidence plane"):
            train_model_fit("ward", [SourceArray(centre_deg=30.0, distance_cm=10.0)], DOMAIN)

    def test_a_bad_tilt_bound(self) -> None:
        with pytest.raises(InvalidInputError, match="max_tilt_deg"):
            train_model_fit("ward", RIG, DOMAIN, max_tilt_deg=95.0, predict=False)

    def test_a_bad_camera(self) -> None:
        with pytest.raises(InvalidInputError, match="camera"):
            train_model_fit("ward", RIG, DOMAIN, camera=(0.0, 0.0, -1.0), predict=False)

    def test_wrong_pixel_length_and_include(self, ward: HemisphereFitEstimator) -> None:
        with pytest.raises(ShapeError):
            ward.estimate(np.ones((2, 3)))
        with pytest.raises(InvalidInputError, match="include"):
            ward.estimation(np.ones(len(RIG)), include=frozenset({"weights"}))
