"""Tests of models.model_fit: model-constrained estimation with the ray-exact model."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import ClassVar

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from models.errors import (
    InvalidInputError,
    NonFiniteError,
    ParameterRangeError,
    ShapeError,
    UnknownNameError,
)
from models.fitting import WEIGHTINGS, fit_reflectance
from models.grid import AngleGrid
from models.lights import DistantSource, MeasuredDistribution, PointSource, SourceArray
from models.model_fit import (
    MODEL_FIT_FAMILIES,
    ModelFitEstimator,
    ModelFitResult,
    ModelSelectionEstimator,
    model_fit_from_stored,
    train_model_fit,
)
from models.model_fit.kernels import _KERNELS, _internal_from_natural
from models.noise import AbsoluteNoise, RelativeNoise
from models.reflectance import COOK_TORRANCE, GGX, WARD, get_family, parameter_combinations
from models.system import simulate_exact

VIEW_DEG = 45.0
VIEW = math.radians(VIEW_DEG)
GRID = AngleGrid.from_range(0, 89, 1)
PATENT_RIG = [SourceArray(centre_deg=c, distance_cm=10.0) for c in (15, 25, 35, 45, 55, 65, 75)]
"""The patent's geometry: 7 illuminations of 5 sources 0.17 cm apart, 10 cm away."""
WIDE_RANGE = {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "alpha": [0.05, 1.0]}
TRAINING = {
    "rho_d": [0.05, 0.35, 0.65, 0.95],
    "rho_s": [0.05, 0.35, 0.65, 0.95],
    "alpha": [0.05, 0.1, 0.2, 0.41],
}

PARAMETER_RTOL = 1e-7
"""Noise-free pixels give back Ward parameters to this relative precision (the fit
converges to round-off; the bound leaves margin for ill-conditioned corners)."""
PARAMETER_ATOL = 1e-9
"""Absolute floor of the parameter check (for true values of 0)."""
BRDF_ATOL = 1e-9
"""A noise-free fit reproduces the BRDF on the grid to this absolute tolerance."""
CT_RTOL = 1e-6
"""Cook-Torrance parameters from noise-free pixels (rho_s and f0 are weakly separated)."""
DERIVATIVE_RTOL = 1e-6
"""Analytic derivatives agree with central differences to this relative tolerance."""
OPTIMUM_RTOL = 1e-7
"""Model fit's weighted cost is at most condition 2's up to this relative slack (the
optimiser tolerance of condition 2's least_squares)."""
ROUNDING = 1e-12
SAME_RUN_RTOL = 1e-9
"""The benchmark and the simulation fit the same pixels with the same settings: their
RMSEs agree to the optimisers' tolerances."""


@pytest.fixture(scope="module")
def ward_wide() -> ModelFitEstimator:
    return train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, parameters=WIDE_RANGE, predict=False)


@pytest.fixture(scope="module")
def ward_noisy() -> ModelFitEstimator:
    return train_model_fit(
        "ward", PATENT_RIG, GRID, VIEW_DEG, parameters=TRAINING, noise=RelativeNoise(0.02)
    )


def _ward_pixels(params: dict, rig: list = PATENT_RIG, **kwargs: object) -> np.ndarray:
    return simulate_exact(WARD, params, rig, VIEW_DEG, **kwargs)


class TestNoiseFreeRecovery:
    # the whole range: black to white diffuse, faint to strong lobes, from sharp
    # (alpha 0.05) to near-Lambertian (alpha 1, or rho_s 0.01)
    VALUES: ClassVar[dict[str, list[float]]] = {
        "rho_d": [0.0, 0.02, 0.3, 0.95],
        "rho_s": [0.01, 0.2, 0.9],
        "alpha": [0.05, 0.07, 0.12, 0.3, 0.6, 1.0],
    }

    def test_ward_parameters_come_back(self, ward_wide: ModelFitEstimator) -> None:
        truth = parameter_combinations(WARD, self.VALUES)
        result = ward_wide.estimate(_ward_pixels(truth))
        assert result.converged.all()
        for name, values in truth.items():
            assert_allclose(
                result.parameters[name], values, rtol=PARAMETER_RTOL, atol=PARAMETER_ATOL
            )
        assert_allclose(
            result.brdf, WARD.evaluate(GRID.radians, VIEW, **truth), rtol=0, atol=BRDF_ATOL
        )
        assert np.all(result.residual <= ROUNDING)

    def test_sharp_lobe_between_illuminations(self, ward_wide: ModelFitEstimator) -> None:
        # a lobe of alpha 0.05 whose peak is seen by one illumination only
        truth = {"rho_d": np.array([0.2]), "rho_s": np.array([0.6]), "alpha": np.array([0.05])}
        result = ward_wide.estimate(_ward_pixels(truth))
        for name, values in truth.items():
            assert_allclose(result.parameters[name], values, rtol=PARAMETER_RTOL)

    def test_pure_diffuser(self, ward_wide: ModelFitEstimator) -> None:
        # rho_s = 0 lies on the bound: the lobe width is then undetermined but the BRDF
        # is exact and rho_s stays on its bound
        truth = {"rho_d": 0.4, "rho_s": 0.0, "alpha": 0.2}
        result = ward_wide.estimate(_ward_pixels(truth))
        assert result.converged
        assert_allclose(result.parameters["rho_d"], 0.4, rtol=PARAMETER_RTOL)
        assert result.parameters["rho_s"] == 0.0
        assert_allclose(result.brdf, np.full(GRID.n, 0.4), atol=BRDF_ATOL)

    @settings(max_examples=40, deadline=None)
    @given(
        rho_d=st.floats(0.0, 1.0),
        rho_s=st.floats(0.01, 1.0),
        alpha=st.floats(0.05, 1.0),
    )
    def test_any_ward_brdf(
        self, ward_wide: ModelFitEstimator, rho_d: float, rho_s: float, alpha: float
    ) -> None:
        estimator = ward_wide
        truth = {"rho_d": rho_d, "rho_s": rho_s, "alpha": alpha}
        result = estimator.estimate(_ward_pixels(truth))
        assert result.converged
        for name, value in truth.items():
            assert_allclose(
                result.parameters[name], value, rtol=PARAMETER_RTOL, atol=PARAMETER_ATOL
            )

    def test_cook_torrance_parameters_come_back(self) -> None:
        estimator = train_model_fit("cook_torrance", PATENT_RIG, GRID, VIEW_DEG, predict=False)
        truth = parameter_combinations(
            COOK_TORRANCE,
            {"rho_d": [0.05, 0.5], "rho_s": [0.1, 0.8], "m": [0.05, 0.15, 0.4], "f0": [0.04, 0.95]},
        )
        pixels = simulate_exact(COOK_TORRANCE, truth, PATENT_RIG, VIEW_DEG)
        result = estimator.estimate(pixels)
        assert result.converged.all()
        for name, values in truth.items():
            assert_allclose(result.parameters[name], values, rtol=CT_RTOL)
        assert_allclose(
            result.brdf, COOK_TORRANCE.evaluate(GRID.radians, VIEW, **truth), atol=BRDF_ATOL
        )

    def test_ggx_parameters_come_back(self) -> None:
        estimator = train_model_fit("ggx", PATENT_RIG, GRID, VIEW_DEG, predict=False)
        truth = parameter_combinations(
            GGX,
            {"rho_d": [0.05, 0.5], "rho_s": [0.1, 0.8], "alpha": [0.05, 0.15, 0.4],
             "f0": [0.04, 0.95]},
        )  # fmt: skip
        pixels = simulate_exact(GGX, truth, PATENT_RIG, VIEW_DEG)
        result = estimator.estimate(pixels)
        assert result.converged.all()
        for name, values in truth.items():
            assert_allclose(result.parameters[name], values, rtol=CT_RTOL)
        assert_allclose(result.brdf, GGX.evaluate(GRID.radians, VIEW, **truth), atol=BRDF_ATOL)

    def test_other_illuminations_and_sensitivity(self) -> None:
        grid = AngleGrid.from_range(-10, 89, 1)
        measured = np.zeros(grid.n)
        measured[[50, 51, 52]] = [0.2, 0.5, 0.3]  # rays at 40, 41, 42 degrees
        rig = [
            DistantSource(5.0),
            PointSource(x_cm=3.0, z_cm=9.0, anisotropy=1.0),
            MeasuredDistribution(tuple(measured)),
            SourceArray(centre_deg=48.0, distance_cm=8.0),
            SourceArray(centre_deg=60.0, distance_cm=12.0, count=3),
            DistantSource(75.0, irradiance=2.0),
        ]
        estimator = train_model_fit(
            "ward", rig, grid, VIEW_DEG, sensitivity=3.5, parameters=WIDE_RANGE, predict=False
        )
        truth = {"rho_d": np.array([0.3, 0.7]), "rho_s": np.array([0.5, 0.2]),
                 "alpha": np.array([0.1, 0.3])}  # fmt: skip
        pixels = simulate_exact(WARD, truth, rig, VIEW_DEG, sensitivity=3.5, grid=grid)
        result = estimator.estimate(pixels)
        assert result.converged.all()
        for name, values in truth.items():
            assert_allclose(result.parameters[name], values, rtol=PARAMETER_RTOL)


class TestAgainstConditionTwo:
    def test_same_or_better_optimum_and_rmse(self, ward_noisy: ModelFitEstimator) -> None:
        truth = parameter_combinations(
            WARD, {"rho_d": [0.1, 0.5], "rho_s": [0.1, 0.5, 0.9], "alpha": [0.1, 0.25]}
        )
        clean = _ward_pixels(truth)
        pixels = RelativeNoise(0.02).sample(clean, np.random.default_rng(7))
        bounds = {name: (min(values), max(values)) for name, values in TRAINING.items()}
        condition_2 = fit_reflectance(pixels, PATENT_RIG, GRID, VIEW_DEG, bounds=bounds)
        result = ward_noisy.estimate(pixels)
        assert result.converged.all()
        # the same objective (relative weights, ray-exact model): model fit's optimum is
        # at least as good for every pattern
        predicted = _ward_pixels(result.parameters)
        weighted = (pixels - predicted) * WEIGHTINGS["relative"](pixels)
        cost = 0.5 * np.sum(weighted**2, axis=-1)
        assert np.all(cost <= condition_2.cost * (1 + OPTIMUM_RTOL) + ROUNDING)
        brdf_truth = WARD.evaluate(GRID.radians, VIEW, **truth)
        rmse = np.sqrt(np.mean((result.brdf - brdf_truth) ** 2))
        rmse_2 = np.sqrt(np.mean((condition_2.brdf - brdf_truth) ** 2))
        assert rmse <= rmse_2 * (1 + 1e-6)

    def test_predicted_rmse_is_measured(self, ward_noisy: ModelFitEstimator) -> None:
        assert ward_noisy.predicted_rmse is not None
        assert 0.0 < ward_noisy.predicted_rmse < 0.5
        assert ward_noisy.summary["predicted_rmse_samples"] == 4**3


class TestBounds:
    def test_fits_stay_inside_the_range(self) -> None:
        narrow = {"rho_d": [0.2, 0.6], "rho_s": [0.1, 0.4], "alpha": [0.08, 0.3]}
        estimator = train_model_fit(
            "ward", PATENT_RIG, GRID, VIEW_DEG, parameters=narrow, noise=RelativeNoise(0.02)
        )
        # truths far outside the range, plus noise
        truth = parameter_combinations(
            WARD, {"rho_d": [0.01, 0.4, 1.0], "rho_s": [0.0, 0.9], "alpha": [0.05, 0.15, 0.9]}
        )
        pixels = RelativeNoise(0.05).sample(_ward_pixels(truth), np.random.default_rng(3))
        result = estimator.estimate(pixels)
        for name, values in narrow.items():
            fitted = result.parameters[name]
            assert np.all(np.isfinite(fitted))
            assert np.all(fitted >= min(values)) and np.all(fitted <= max(values))

    def test_the_range_comes_from_the_lists(self, ward_noisy: ModelFitEstimator) -> None:
        assert ward_noisy.bounds == {"rho_d": (0.05, 0.95), "rho_s": (0.05, 0.95),
                                     "alpha": (0.05, 0.41)}  # fmt: skip
        table = ward_noisy.table["alpha"]
        assert table.min() == 0.05 and table.max() == 0.41
        assert set(TRAINING["alpha"]) <= set(table.tolist())

    def test_a_fixed_parameter(self) -> None:
        estimator = train_model_fit(
            "ward", PATENT_RIG, GRID, VIEW_DEG, predict=False,
            parameters={"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "alpha": [0.2]},
        )  # fmt: skip
        truth = {"rho_d": 0.3, "rho_s": 0.4, "alpha": 0.2}
        result = estimator.estimate(_ward_pixels(truth))
        assert result.parameters["alpha"] == 0.2
        assert_allclose(result.parameters["rho_s"], 0.4, rtol=PARAMETER_RTOL)


class TestUnfittablePixels:
    def test_flags(self, ward_noisy: ModelFitEstimator) -> None:
        good = _ward_pixels({"rho_d": 0.5, "rho_s": 0.5, "alpha": 0.1})
        saturated = np.full(good.shape, good.max())  # every value clipped at the top
        clipped = np.minimum(good, np.median(good))  # the bright values clipped
        one_light = np.zeros(good.shape)
        one_light[0] = 0.1
        pixels = np.stack([good, np.zeros_like(good), saturated, clipped, one_light, -good])
        result = ward_noisy.estimate(pixels)
        assert_array_equal(result.converged, [True, False, False, False, False, False])
        # no signal at all: nothing to fit, NaN rather than a made-up value
        for row in (1, 5):
            assert all(np.isnan(result.parameters[name][row]) for name in WARD.parameter_names)
            assert np.all(np.isnan(result.brdf[row])) and np.isnan(result.residual[row])
        # inconsistent vectors keep their (bounded) best fit, flagged, with a large residual
        assert np.all(np.isfinite(result.brdf[2:5]))
        assert np.all(result.residual[2:5] > 0.1 * np.sqrt(np.mean(pixels[2:5] ** 2, axis=1)))

    def test_saturation_level(self, ward_noisy: ModelFitEstimator) -> None:
        good = _ward_pixels({"rho_d": 0.5, "rho_s": 0.5, "alpha": 0.1})
        result = ward_noisy.estimate(np.stack([good, good]), saturation=good.max())
        assert_array_equal(result.converged, [False, False])
        assert ward_noisy.estimate(good, saturation=2 * good.max()).converged

    def test_iteration_limit_flags(self) -> None:
        estimator = train_model_fit(
            "cook_torrance", PATENT_RIG, GRID, VIEW_DEG, predict=False, max_iterations=1
        )
        truth = {"rho_d": 0.05, "rho_s": 0.1, "m": 0.05, "f0": 0.95}
        result = estimator.estimate(simulate_exact(COOK_TORRANCE, truth, PATENT_RIG, VIEW_DEG))
        assert not result.converged

    def test_nan_and_inf_are_refused(self, ward_noisy: ModelFitEstimator) -> None:
        for bad in (np.nan, np.inf):
            pixels = np.ones((2, 7))
            pixels[1, 3] = bad
            with pytest.raises(NonFiniteError, match="NaN or inf"):
                ward_noisy.estimate(pixels)

    def test_wrong_length(self, ward_noisy: ModelFitEstimator) -> None:
        with pytest.raises(ShapeError, match="m = 7"):
            ward_noisy.estimate(np.ones((3, 6)))
        with pytest.raises(InvalidInputError):
            ward_noisy.estimate(np.array(["a"] * 7))


class TestShapes:
    def test_n_dimensional_input(self, ward_noisy: ModelFitEstimator) -> None:
        truth = parameter_combinations(
            WARD, {"rho_d": [0.1, 0.6], "rho_s": [0.2, 0.7, 0.9], "alpha": [0.1]}
        )
        pixels = RelativeNoise(0.02).sample(_ward_pixels(truth), np.random.default_rng(1))
        flat = ward_noisy.estimate(pixels)
        cube = ward_noisy.estimate(pixels.reshape(2, 3, 7))
        assert cube.brdf.shape == (2, 3, GRID.n)
        assert cube.residual.shape == cube.converged.shape == (2, 3)
        for name in WARD.parameter_names:
            assert cube.parameters[name].shape == (2, 3)
            assert_array_equal(cube.parameters[name].reshape(-1), flat.parameters[name])
        assert_array_equal(cube.brdf.reshape(6, -1), flat.brdf)

    def test_single_vector_and_empty_batch(self, ward_noisy: ModelFitEstimator) -> None:
        one = ward_noisy.estimate(_ward_pixels({"rho_d": 0.3, "rho_s": 0.3, "alpha": 0.2}))
        assert isinstance(one, ModelFitResult)
        assert one.brdf.shape == (GRID.n,) and one.parameters["alpha"].shape == ()
        empty = ward_noisy.estimate(np.empty((0, 7)))
        assert empty.brdf.shape == (0, GRID.n) and empty.converged.shape == (0,)

    def test_float32_in_float32_out(self, ward_noisy: ModelFitEstimator) -> None:
        pixels = _ward_pixels({"rho_d": [0.3, 0.5], "rho_s": 0.3, "alpha": 0.2})
        result32 = ward_noisy.estimate(pixels.astype(np.float32))
        result64 = ward_noisy.estimate(pixels)
        assert result32.brdf.dtype == np.float32 and result64.brdf.dtype == np.float64
        assert_allclose(result32.brdf, result64.brdf, atol=1e-5)

    def test_brdf_is_the_family_at_the_parameters(self, ward_noisy: ModelFitEstimator) -> None:
        pixels = RelativeNoise(0.02).sample(
            _ward_pixels({"rho_d": [0.2, 0.8], "rho_s": [0.6, 0.1], "alpha": [0.07, 0.3]}),
            np.random.default_rng(2),
        )
        result = ward_noisy.estimate(pixels)
        expected = WARD.evaluate(GRID.radians, VIEW, **result.parameters)
        assert_allclose(result.brdf, expected, rtol=ROUNDING, atol=ROUNDING)
        residual = np.sqrt(np.mean((pixels - _ward_pixels(result.parameters)) ** 2, axis=-1))
        assert_allclose(result.residual, residual, rtol=1e-9)


class TestStored:
    @pytest.mark.parametrize("noise", [None, RelativeNoise(0.02), AbsoluteNoise(0.01)])
    def test_roundtrip(self, noise: object) -> None:
        estimator = train_model_fit(
            "ward", PATENT_RIG, GRID, VIEW_DEG, parameters=TRAINING, noise=noise
        )
        arrays, metadata = estimator.to_stored()
        assert metadata["kind"] == "model_fit" and metadata["method"] == "model_fit"
        assert metadata["model"] == "ward" and metadata["illumination_count"] == 7
        assert arrays["A"].shape == (7, arrays["ray_theta"].size)
        assert_array_equal(metadata["angles_deg"], GRID.degrees)
        assert all(isinstance(array, np.ndarray) for array in arrays.values())
        rebuilt = ModelFitEstimator.from_stored(arrays, json.loads(json.dumps(metadata)))
        assert rebuilt == estimator
        assert rebuilt.method == "model_fit" and rebuilt.family == "ward"
        assert rebuilt.predicted_rmse == estimator.predicted_rmse
        pixels = _ward_pixels({"rho_d": [0.2, 0.5], "rho_s": 0.4, "alpha": [0.1, 0.2]})
        assert_array_equal(rebuilt.estimate(pixels).brdf, estimator.estimate(pixels).brdf)

    def test_cook_torrance_roundtrip(self) -> None:
        estimator = train_model_fit("cook_torrance", PATENT_RIG, GRID, VIEW_DEG, predict=False)
        arrays, metadata = estimator.to_stored()
        assert {"table_m", "table_f0"} <= set(arrays)
        assert ModelFitEstimator.from_stored(arrays, metadata) == estimator

    def test_inequality(self, ward_noisy: ModelFitEstimator) -> None:
        other = train_model_fit("ward", PATENT_RIG[:6], GRID, VIEW_DEG, parameters=TRAINING)
        assert other != ward_noisy

    def test_bad_stored_parts(self, ward_noisy: ModelFitEstimator) -> None:
        arrays, metadata = ward_noisy.to_stored()
        with pytest.raises(InvalidInputError, match="kind"):
            ModelFitEstimator.from_stored(arrays, {**metadata, "kind": "linear"})
        with pytest.raises(InvalidInputError, match="ray_theta"):
            ModelFitEstimator.from_stored(
                {k: v for k, v in arrays.items() if k != "ray_theta"}, metadata
            )
        with pytest.raises(InvalidInputError, match="table_alpha"):
            ModelFitEstimator.from_stored(
                {k: v for k, v in arrays.items() if k != "table_alpha"}, metadata
            )
        with pytest.raises(ParameterRangeError):
            ModelFitEstimator.from_stored(
                arrays, {**metadata, "bounds": {**metadata["bounds"], "alpha": [0.5, 0.1]}}
            )
        bad_metadata = [
            (InvalidInputError, "max_iterations", {"max_iterations": 0}),
            (InvalidInputError, "residual_tolerance", {"residual_tolerance": 0.0}),
            (InvalidInputError, "absolute_tolerance", {"absolute_tolerance": -1.0}),
            (UnknownNameError, "weighting", {"weighting": "squared"}),
            (UnknownNameError, "alpha", {"bounds": {"rho_d": [0, 1], "rho_s": [0, 1]}}),
        ]
        for error, match, change in bad_metadata:
            with pytest.raises(error, match=match):
                ModelFitEstimator.from_stored(arrays, {**metadata, **change})
        with pytest.raises(InvalidInputError, match="'A'"):
            ModelFitEstimator.from_stored({k: v for k, v in arrays.items() if k != "A"}, metadata)
        with pytest.raises(ShapeError, match="one column per ray"):
            ModelFitEstimator.from_stored({**arrays, "A": arrays["A"][:, :-1]}, metadata)
        with pytest.raises(InvalidInputError, match=">= 0"):
            ModelFitEstimator.from_stored({**arrays, "A": -arrays["A"]}, metadata)
        with pytest.raises(NonFiniteError):
            ModelFitEstimator.from_stored(
                {**arrays, "ray_theta": arrays["ray_theta"] * np.nan}, metadata
            )


class TestTrainingValidation:
    def test_families(self) -> None:
        assert set(MODEL_FIT_FAMILIES) == {"ward", "cook_torrance", "ggx"}
        with pytest.raises(UnknownNameError, match="cannot fit"):
            train_model_fit("lambert", PATENT_RIG, GRID, VIEW_DEG)
        with pytest.raises(UnknownNameError):
            train_model_fit("nonsense", PATENT_RIG, GRID, VIEW_DEG)

    def test_parameters(self) -> None:
        with pytest.raises(UnknownNameError, match="beta"):
            train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, parameters={"beta": [1.0]})
        with pytest.raises(ParameterRangeError):
            train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, parameters={"rho_d": [0.1, 1.5]})
        with pytest.raises(NonFiniteError):
            train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, parameters={"alpha": [np.nan]})
        with pytest.raises(InvalidInputError, match="empty"):
            train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, parameters={"alpha": []})

    @pytest.mark.parametrize(
        "kwargs",
        [
            {"view_deg": 90.0},
            {"view_deg": math.nan},
            {"sensitivity": 0.0},
            {"max_iterations": 0},
            {"residual_tolerance": -1.0},
            {"weighting": "squared"},
            {"noise": 0.02},
            {"noise": {"relative": -1.0}},
        ],
    )
    def test_settings(self, kwargs: dict) -> None:
        arguments = {"view_deg": VIEW_DEG, **kwargs}
        with pytest.raises(InvalidInputError):
            train_model_fit("ward", PATENT_RIG, GRID, predict=False, **arguments)

    def test_no_illuminations(self) -> None:
        with pytest.raises(InvalidInputError, match="at least one illumination"):
            train_model_fit("ward", [], GRID, VIEW_DEG)

    def test_grid_spec_and_default_weighting(self) -> None:
        estimator = train_model_fit(
            "ward", PATENT_RIG, {"start": 0, "stop": 89, "step": 1}, VIEW_DEG,
            noise={"sigma": 0.001}, predict=False,
        )  # fmt: skip
        assert_array_equal(estimator.angles_deg, GRID.degrees)
        assert estimator.weighting == "absolute"
        assert estimator.absolute_tolerance > 0


class TestOneDefinitionOfEachModel:
    """model_fit fits with the family's own lobe (`models.reflectance.Lobe`: precomputed
    geometry, analytic derivatives); its parameters, ranges and values are the family's."""

    EXPONENT_CAP_ATOL = 1e-250
    """model_fit caps the lobe exponent at 600 (exp(-600) ~ 1e-261, times the lobe's
    1 / (4 alpha^2) <= 2.5e5): where the family's value underflows to 0, model fit's is
    below this."""

    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_parameters_are_the_familys(self, family: str) -> None:
        kernel = _KERNELS[family]
        reflectance = get_family(family)
        assert kernel.names == reflectance.parameter_names
        assert tuple(shape.name for shape in kernel.shapes) == reflectance.parameter_names[2:]

    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_default_range_is_the_familys(self, family: str) -> None:
        estimator = train_model_fit(family, PATENT_RIG, GRID, VIEW_DEG, predict=False)
        for parameter in get_family(family).parameters:
            low = 0.02 if parameter.name in ("alpha", "m") else parameter.low  # lobe widths
            assert estimator.bounds[parameter.name] == (low, parameter.high)

    @pytest.mark.parametrize("view_deg", [-60.0, 0.0, 45.0, 80.0])
    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_forward_value_is_the_familys_over_the_whole_range(
        self, family: str, view_deg: float
    ) -> None:
        # every parameter from its family's low to its high bound, on a grid across the
        # whole open interval (-90, 90), for cameras on either side and at the normal
        reflectance = get_family(family)
        values = {
            p.name: np.geomspace(p.low, p.high, 7) if p.low > 0 else np.linspace(p.low, p.high, 5)
            for p in reflectance.parameters
        }
        full_range = {p.name: [p.low, p.high] for p in reflectance.parameters}
        grid = AngleGrid.from_range(-89.5, 89.5, 0.5)
        estimator = train_model_fit(
            family, PATENT_RIG, grid, view_deg, parameters=full_range, predict=False
        )
        truth = parameter_combinations(reflectance, values)
        x = _internal_from_natural(_KERNELS[family], truth)
        fitter = estimator._fitter
        expected = reflectance.evaluate(grid.radians, math.radians(view_deg), **truth)
        # model fit's own lobe code, as the fit evaluates it on the rays, and the BRDF
        # it returns (the family's evaluator, in blocks)
        kernel = _KERNELS[family]
        g = kernel.lobe(kernel.geometry(grid.radians, math.radians(view_deg)), x[2:])
        own = x[0][:, None] + x[1][:, None] * g
        assert_allclose(own, expected, rtol=ROUNDING, atol=self.EXPONENT_CAP_ATOL)
        assert_array_equal(fitter.brdf(truth), expected)
        pixels = simulate_exact(reflectance, truth, PATENT_RIG, view_deg)
        assert_allclose(fitter.model(x), pixels, rtol=ROUNDING, atol=self.EXPONENT_CAP_ATOL)


class TestDerivatives:
    """The analytic first and second derivatives of every family's lobe."""

    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_against_central_differences(self, family: str) -> None:
        kernel = _KERNELS[family]
        theta = np.deg2rad(np.linspace(0.0, 88.0, 23))
        geometry = kernel.geometry(theta, VIEW)
        rng = np.random.default_rng(0)
        count = len(kernel.shapes)
        q = np.stack(
            [
                rng.uniform(math.log(0.05), 0.0, 5) if shape.log else rng.uniform(0.1, 0.9, 5)
                for shape in kernel.shapes
            ]
        )
        g, dg, d2g = kernel.lobe_derivatives(geometry, q)
        assert_allclose(g, kernel.lobe(geometry, q), rtol=ROUNDING)
        step = 1e-5
        for j in range(count):
            up, down = q.copy(), q.copy()
            up[j] += step
            down[j] -= step
            numeric = (kernel.lobe(geometry, up) - kernel.lobe(geometry, down)) / (2 * step)
            scale = np.abs(dg[j]).max()
            assert_allclose(dg[j], numeric, rtol=0, atol=DERIVATIVE_RTOL * scale)
            _, d_up, _ = kernel.lobe_derivatives(geometry, up)
            _, d_down, _ = kernel.lobe_derivatives(geometry, down)
            numeric2 = (d_up - d_down) / (2 * step)  # (Q_s, P, K): row j of the Hessian
            for i in range(count):
                scale = max(np.abs(d2g[i, j]).max(), 1e-12)
                assert_allclose(d2g[i, j], numeric2[i], rtol=0, atol=DERIVATIVE_RTOL * scale)

    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_lobe_is_the_family(self, family: str) -> None:
        kernel = _KERNELS[family]
        theta = np.deg2rad(np.linspace(0.0, 88.0, 23))
        rng = np.random.default_rng(1)
        natural = {shape.name: rng.uniform(0.05, 0.9, 4) for shape in kernel.shapes}
        q = np.stack(
            [
                np.log(natural[shape.name]) if shape.log else natural[shape.name]
                for shape in kernel.shapes
            ]
        )
        lobe = kernel.lobe(kernel.geometry(theta, VIEW), q)
        params = {"rho_d": 0.0, "rho_s": 1.0, **natural}
        family_value = get_family(family).evaluate(
            theta, VIEW, **{k: np.broadcast_to(v, (4,)) for k, v in params.items()}
        )
        assert_allclose(lobe, family_value, rtol=ROUNDING)

    @pytest.mark.parametrize("family", sorted(_KERNELS))
    def test_pixel_model_and_its_derivatives(self, family: str) -> None:
        # the fitter's forward model is the ray-exact one, and its Jacobian and second
        # derivatives (in internal coordinates: log for scale parameters) are exact
        estimator = train_model_fit(family, PATENT_RIG, GRID, VIEW_DEG, predict=False)
        fitter = estimator._fitter
        kernel = _KERNELS[family]
        rng = np.random.default_rng(2)
        natural = {
            "rho_d": rng.uniform(0.1, 0.9, 6),
            "rho_s": rng.uniform(0.1, 0.9, 6),
            **{shape.name: rng.uniform(0.05, 0.9, 6) for shape in kernel.shapes},
        }
        x = np.stack(
            [natural["rho_d"], natural["rho_s"]]
            + [
                np.log(natural[shape.name]) if shape.log else natural[shape.name]
                for shape in kernel.shapes
            ]
        )
        reflectance = get_family(family)
        model, J, db, d2b = fitter.model_and_jacobian(x)
        assert_allclose(
            model, simulate_exact(reflectance, natural, PATENT_RIG, VIEW_DEG), rtol=ROUNDING
        )
        step = 1e-6
        for q in range(x.shape[0]):
            up, down = x.copy(), x.copy()
            up[q] += step
            down[q] -= step
            numeric = (fitter.model(up) - fitter.model(down)) / (2 * step)
            assert_allclose(J[q], numeric, rtol=0, atol=DERIVATIVE_RTOL * np.abs(J[q]).max())
            _, J_up, _, _ = fitter.model_and_jacobian(up)
            _, J_down, _, _ = fitter.model_and_jacobian(down)
            numeric2 = (J_up - J_down) / (2 * step)  # d2v / dx_q dx_t for every t
            for t in range(x.shape[0]):
                if (q < 2 and t < 2) or q == 0 or t == 0:
                    expected = np.zeros_like(model)  # linear in the amplitudes
                elif q == 1 or t == 1:
                    expected = db[max(q, t) - 2]
                else:
                    expected = x[1][:, None] * d2b[q - 2, t - 2]
                scale = max(np.abs(expected).max(), np.abs(numeric2[t]).max(), 1e-12)
                assert_allclose(numeric2[t], expected, rtol=0, atol=DERIVATIVE_RTOL * scale)


class TestGlobalOptimum:
    """Sharp lobes between sparse illuminations give residuals with two valleys."""

    SPARSE_RIG: ClassVar[list] = [
        SourceArray(centre_deg=c, distance_cm=10.0) for c in (5.0, 30.0, 60.0, 80.0)
    ]

    def test_no_worse_than_a_dense_scan(self) -> None:
        estimator = train_model_fit(
            "ward", self.SPARSE_RIG, GRID, VIEW_DEG, parameters=WIDE_RANGE | {"alpha": [0.02, 1]},
            noise=RelativeNoise(0.05), predict=False,
        )  # fmt: skip
        rng = np.random.default_rng(5)
        count = 300
        truth = {
            "rho_d": rng.uniform(0.0, 1.0, count),
            "rho_s": rng.uniform(0.3, 1.0, count),
            "alpha": np.exp(rng.uniform(math.log(0.02), math.log(0.1), count)),
        }
        pixels = RelativeNoise(0.05).sample(
            _ward_pixels(truth, self.SPARSE_RIG), np.random.default_rng(6)
        )
        result = estimator.estimate(pixels)
        weights = WEIGHTINGS["relative"](pixels)
        fitted = _ward_pixels(result.parameters, self.SPARSE_RIG)
        cost = np.sum(((pixels - fitted) * weights) ** 2, axis=-1)
        # reference: a dense scan over alpha, the amplitudes solved in the box [0, 1]^2
        # by enumerating the interior and edge minima
        alphas = np.exp(np.linspace(math.log(0.02), 0.0, 1500))
        a = _ward_pixels({"rho_d": 1.0, "rho_s": 0.0, "alpha": 0.1}, self.SPARSE_RIG)
        B = _ward_pixels({"rho_d": 0.0, "rho_s": 1.0, "alpha": alphas}, self.SPARSE_RIG)
        w2 = weights**2
        G11 = (w2 * a * a).sum(-1)[:, None]
        G12, G22 = (w2 * a) @ B.T, w2 @ (B * B).T
        h1, h2 = (w2 * pixels * a).sum(-1)[:, None], (w2 * pixels) @ B.T
        det = G11 * G22 - G12**2
        candidates = [
            ((G22 * h1 - G12 * h2) / det, (G11 * h2 - G12 * h1) / det),
            *((np.full_like(h2, e), np.clip((h2 - G12 * e) / G22, 0, 1)) for e in (0.0, 1.0)),
            *((np.clip((h1 - G12 * e) / G11, 0, 1), np.full_like(h2, e)) for e in (0.0, 1.0)),
        ]
        reference = np.full(h2.shape, np.inf)
        for c1, c2 in candidates:
            inside = (c1 >= 0) & (c1 <= 1) & (c2 >= 0) & (c2 <= 1)
            value = c1 * (G11 * c1 + 2 * G12 * c2 - 2 * h1) + c2 * (G22 * c2 - 2 * h2)
            reference = np.where(inside, np.minimum(reference, value), reference)
        reference = reference.min(axis=1) + (w2 * pixels**2).sum(-1)
        assert result.converged.all()
        assert np.all(cost <= reference * (1 + 1e-6) + ROUNDING)


class TestBenchmarkPlugin:
    """benchmarks.bench_model_fit is a `benchmarks.bench` plugin whose accuracy figures are the
    issue's requirement on the simulation's test set (its timings are only printed)."""

    def test_figures_on_the_simulations_test_set(self) -> None:
        from benchmarks.bench import BenchConfig
        from benchmarks.bench_model_fit import BENCHMARKS

        figures = {
            f.key: f for f in BENCHMARKS["model_fit"](BenchConfig(repeat=1, pixels=1)) if f.key
        }
        assert figures["threads"].met
        # at most condition 2's RMSE, and no worse an optimum for any of the 120 patterns
        assert figures["rmse_excess"].met
        assert figures["patterns_no_worse"].value == 120
        assert figures["flagged"].value == 0
        # the figures are those of the simulation's own conditions on the same 120 noisy
        # pixels, computed there by another path (models.simulation), so a figure that
        # measured something else, or a goal judged on the wrong numbers, fails here
        from models.simulation import SimulationConfig, run_simulation

        run = run_simulation(SimulationConfig(timing_repeats=1, gap_sweep_spacing_cm=()))
        model_fit, condition_2 = run.condition("model_fit"), run.condition("2")
        assert_allclose(figures["rmse"].value, model_fit.rmse, rtol=SAME_RUN_RTOL)
        assert_allclose(figures["rmse_2"].value, condition_2.rmse, rtol=SAME_RUN_RTOL)
        assert model_fit.rmse <= condition_2.rmse * (1 + 1e-6)
        assert figures["rmse_excess"].value == pytest.approx(
            model_fit.rmse / condition_2.rmse - 1.0, rel=1e-6, abs=1e-9
        )

    def test_import_sets_no_thread_variables(self) -> None:
        # a fresh interpreter: importing the plugin leaves the environment and NumPy's
        # BLAS pool as they were (the benchmark limits the pool only while it times)
        code = (
            "import os\n"
            "import numpy, scipy.optimize\n"  # both load a BLAS
            "from threadpoolctl import threadpool_info\n"
            "def state():\n"
            "    pools = {p['filepath']: p['num_threads'] for p in threadpool_info()}\n"
            "    return dict(os.environ), pools\n"
            "before = state()\n"
            "assert len(before[1]) >= 1\n"
            "import benchmarks.bench_model_fit\n"
            "assert state() == before, (state(), before)\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
        )
        assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def auto() -> ModelSelectionEstimator:
    estimator = train_model_fit(
        "auto", PATENT_RIG, GRID, VIEW_DEG, noise=RelativeNoise(0.01), predict=False
    )
    assert isinstance(estimator, ModelSelectionEstimator)
    return estimator


class TestModelSelection:
    """model "auto": every listed family fitted per pixel, the lowest BIC-like criterion
    (the weighted squared residual over the noise variance plus k ln m) kept."""

    NOISE = 0.01  # the `auto` fixture's relative noise
    MATERIALS: ClassVar[dict[str, dict[str, float]]] = {
        "ward": {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.15},
        "ggx": {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.2, "f0": 0.3},
        "cook_torrance": {"rho_d": 0.2, "rho_s": 0.6, "m": 0.3, "f0": 0.5},
    }

    def test_values(self, auto: ModelSelectionEstimator) -> None:
        assert auto.families == MODEL_FIT_FAMILIES
        assert auto.family == "auto" and auto.method == "model_fit"
        assert auto.parameter_names == ("rho_d", "rho_s", "alpha", "m", "f0")
        assert auto.illumination_count == 7
        assert_array_equal(auto.angles_deg, GRID.degrees)

    @pytest.mark.parametrize("family", ["ward", "ggx", "cook_torrance"])
    def test_noise_free_pixel_gets_its_family_back(
        self, auto: ModelSelectionEstimator, family: str
    ) -> None:
        truth = self.MATERIALS[family]
        result = auto.estimate(simulate_exact(family, truth, PATENT_RIG, VIEW_DEG))
        assert result.family == family
        assert result.converged
        for name in auto.parameter_names:
            if name in truth:
                assert_allclose(result.parameters[name], truth[name], rtol=CT_RTOL)
            else:
                assert np.isnan(result.parameters[name])
        expected = get_family(family).evaluate(GRID.radians, VIEW, **truth)
        assert_allclose(result.brdf, expected, atol=BRDF_ATOL)

    def test_noisy_pixels_mostly_get_their_family(self, auto: ModelSelectionEstimator) -> None:
        rng = np.random.default_rng(11)
        for family, truth in self.MATERIALS.items():
            clean = simulate_exact(family, truth, PATENT_RIG, VIEW_DEG)
            pixels = RelativeNoise(self.NOISE).sample(np.tile(clean, (100, 1)), rng)
            chosen = auto.estimate(pixels).family
            assert np.mean(chosen == family) >= 0.9, (family, np.unique(chosen))

    def test_a_diffuser_gets_the_fewest_parameters(self) -> None:
        # rho_s = 0: every family fits exactly, so the penalty decides: Ward's 3
        # parameters against GGX's 4 (listed first, so a tie would go to GGX)
        auto = train_model_fit(
            "auto", PATENT_RIG, GRID, VIEW_DEG, families=["ggx", "ward"], predict=False,
            noise=RelativeNoise(self.NOISE),
        )  # fmt: skip
        pixels = simulate_exact("ward", {"rho_d": 0.4, "rho_s": 0.0, "alpha": 0.2}, PATENT_RIG,
                                VIEW_DEG)  # fmt: skip
        result = auto.estimate(pixels)
        assert result.family == "ward"
        assert_allclose(result.brdf, np.full(GRID.n, 0.4), atol=BRDF_ATOL)

    def test_choice_is_the_documented_criterion(self, auto: ModelSelectionEstimator) -> None:
        """Recompute C / r^2 + k ln m from each family's own fit, by the ray-exact
        forward model and the relative weights, and take its argmin."""
        rng = np.random.default_rng(12)
        families = list(self.MATERIALS)
        pixels = np.concatenate([
            RelativeNoise(0.05).sample(
                np.tile(simulate_exact(f, self.MATERIALS[f], PATENT_RIG, VIEW_DEG), (20, 1)), rng
            )
            for f in families
        ])  # fmt: skip
        weights = WEIGHTINGS["relative"](pixels)
        criteria = []
        for component in auto.estimators:
            fitted = component.estimate(pixels).parameters
            model = simulate_exact(component.family, fitted, PATENT_RIG, VIEW_DEG)
            cost = np.sum(((pixels - model) * weights) ** 2, axis=-1)
            k = len(component.parameter_names)
            criteria.append(cost / self.NOISE**2 + k * math.log(7))
        expected = np.array(auto.families)[np.argmin(criteria, axis=0)]
        # 5 % noise on 1 % calibrated estimators: the families compete on every pixel
        chosen = auto.estimate(pixels).family
        criteria = np.array(criteria)
        ordered = np.sort(criteria, axis=0)
        clear = ordered[1] - ordered[0] > 1e-6 * ordered[0]  # no tie within rounding
        assert clear.sum() >= 50
        assert_array_equal(chosen[clear], expected[clear])

    def test_without_noise_model_the_variance_is_estimated(self) -> None:
        auto = train_model_fit("auto", PATENT_RIG, GRID, VIEW_DEG, predict=False)
        for family, truth in self.MATERIALS.items():
            pixels = simulate_exact(family, truth, PATENT_RIG, VIEW_DEG)
            assert auto.estimate(pixels).family == family

    def test_batches_dtypes_and_pixels_without_signal(self, auto: ModelSelectionEstimator) -> None:
        ward = simulate_exact("ward", self.MATERIALS["ward"], PATENT_RIG, VIEW_DEG)
        ggx = simulate_exact("ggx", self.MATERIALS["ggx"], PATENT_RIG, VIEW_DEG)
        pixels = np.stack([[ward, ggx, np.zeros(7)], [ggx, ward, ward]]).astype(np.float32)
        result = auto.estimate(pixels)
        assert result.brdf.shape == (2, 3, GRID.n) and result.brdf.dtype == np.float32
        assert result.family.shape == (2, 3)
        assert result.family.tolist() == [["ward", "ggx", ""], ["ggx", "ward", "ward"]]
        assert np.isnan(result.brdf[0, 2]).all() and not result.converged[0, 2]
        assert all(np.isnan(values[0, 2]) for values in result.parameters.values())
        empty = auto.estimate(np.empty((0, 7)))
        assert empty.family.shape == (0,) and empty.brdf.shape == (0, GRID.n)

    def test_refuses_bad_pixels(self, auto: ModelSelectionEstimator) -> None:
        with pytest.raises(ShapeError, match="m = 7"):
            auto.estimate(np.ones((2, 3)))
        with pytest.raises(NonFiniteError):
            auto.estimate(np.full(7, np.nan))

    def test_stored_round_trip(self, auto: ModelSelectionEstimator) -> None:
        arrays, metadata = auto.to_stored()
        assert metadata["model"] == "auto" and metadata["families"] == list(MODEL_FIT_FAMILIES)
        json.dumps(metadata)
        rebuilt = model_fit_from_stored(arrays, json.loads(json.dumps(metadata)))
        assert isinstance(rebuilt, ModelSelectionEstimator)
        assert rebuilt == auto
        pixels = simulate_exact("ggx", self.MATERIALS["ggx"], PATENT_RIG, VIEW_DEG)
        assert_array_equal(rebuilt.estimate(pixels).brdf, auto.estimate(pixels).brdf)
        one = train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, predict=False)
        assert isinstance(model_fit_from_stored(*one.to_stored()), ModelFitEstimator)
        with pytest.raises(InvalidInputError, match="lacks"):
            ModelSelectionEstimator.from_stored(arrays, {**metadata, "families": ["ward", "x"]})
        with pytest.raises(InvalidInputError, match="'auto'"):
            ModelSelectionEstimator.from_stored(*one.to_stored())

    def test_listed_families_and_their_ranges(self) -> None:
        auto = train_model_fit(
            "auto", PATENT_RIG, GRID, VIEW_DEG, families=["ggx", "ward"],
            parameters={"ward": {"alpha": [0.1, 0.3]}}, noise={"relative": 0.02},
        )  # fmt: skip
        assert auto.families == ("ggx", "ward")
        assert auto.estimators[1].bounds["alpha"] == (0.1, 0.3)
        assert auto.predicted_rmse is not None and math.isfinite(auto.predicted_rmse)
        assert auto.summary["families"] == ["ggx", "ward"]
        assert 0.0 <= auto.summary["own_family_chosen"] <= 1.0

    @pytest.mark.parametrize(
        ("kwargs", "error", "text"),
        [
            ({"families": ["ward", "ward"]}, InvalidInputError, "distinct"),
            ({"families": []}, InvalidInputError, "non-empty"),
            ({"families": "ward"}, InvalidInputError, "non-empty list"),
            ({"families": ["ward", "lambert"]}, UnknownNameError, "cannot fit"),
            ({"families": ["ward"], "parameters": {"ggx": {}}}, UnknownNameError, "not among"),
        ],
    )
    def test_bad_requests(self, kwargs: dict, error: type[Exception], text: str) -> None:
        with pytest.raises(error, match=text):
            train_model_fit("auto", PATENT_RIG, GRID, VIEW_DEG, predict=False, **kwargs)

    def test_families_only_with_auto(self) -> None:
        with pytest.raises(InvalidInputError, match='"auto"'):
            train_model_fit("ward", PATENT_RIG, GRID, VIEW_DEG, families=["ward"], predict=False)
