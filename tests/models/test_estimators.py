"""Tests of models.estimators: closed forms, the ensemble formula, the predicted error
against Monte Carlo, linearity, input handling and the stored form."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.errors import (
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    ShapeError,
    UnknownNameError,
)
from models.estimators import (
    MAX_CONDITION_INVERSE,
    METHODS,
    Estimator,
    train,
)
from models.grid import AngleGrid
from models.lights import SourceArray
from models.noise import AbsoluteNoise, CovarianceNoise, NoNoise, RelativeNoise
from models.reflectance import sample_brdfs
from models.system import system_matrix
from tests.rounding import assert_same_product

ROUNDING = 1e-9  # float64 round-off through a solve of a moderately conditioned system
FLOAT32 = 1e-5  # float32 round-off relative to the scale of the result
MONTE_CARLO = 0.03  # predicted vs measured RMSE: "within a few per cent"
DRAWS = 20_000  # Monte Carlo BRDFs; the RMSE's sampling error is below 1 %

GRID = AngleGrid.from_range(0, 80, 2)
VIEW_DEG = 45.0
RIG = tuple(SourceArray(centre, 10.0) for centre in (5, 15, 25, 35, 50, 62, 74))
H_RIG = system_matrix(RIG, GRID)
# 72 Ward BRDFs: with 8 lobe widths the pixel vectors span all 7 illuminations, so the
# noise-free ensemble formula is defined (its <v v^t> has a condition number of about 2e4)
SAMPLES = sample_brdfs(
    "ward",
    GRID,
    VIEW_DEG,
    {"rho_d": [0.05, 0.3, 0.6], "rho_s": [0.0, 0.2, 0.5], "alpha": np.geomspace(0.05, 0.6, 8)},
)


def _well_conditioned(seed: int, n: int, condition: float = 10.0) -> np.ndarray:
    """A random (n, n) matrix with singular values from 1 to 1/condition."""
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (U * np.geomspace(1.0, 1.0 / condition, n)) @ V.T


def _gaussian_brdfs(samples: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw BRDFs from the Gaussian with the samples' mean and covariance."""
    mu = samples.mean(axis=0)
    C = np.cov(samples.T, bias=True)
    w, V = np.linalg.eigh(C)
    factor = V * np.sqrt(np.clip(w, 0.0, None))
    return mu + rng.standard_normal((count, samples.shape[1])) @ factor.T


@pytest.fixture(scope="module")
def wiener() -> Estimator:
    return train("wiener", H_RIG, SAMPLES, {"relative": 0.02}, GRID)


class TestClosedForms:
    @settings(max_examples=15, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 8))
    def test_inverse_is_H_inverse(self, seed: int, n: int) -> None:
        H = _well_conditioned(seed, n)
        estimator = train("inverse", H)
        assert_allclose(estimator.W @ H, np.eye(n), atol=ROUNDING)
        assert_allclose(estimator.b, np.zeros(n), rtol=0.0)
        assert_allclose(estimator.error_covariance, np.zeros((n, n)), atol=0.0)
        assert estimator.summary["condition_number_H"] == pytest.approx(10.0, rel=1e-9)

    @settings(max_examples=15, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
    def test_noise_free_wiener_of_square_H_is_H_inverse(self, seed: int, n: int) -> None:
        H = _well_conditioned(seed, n)
        samples = np.random.default_rng(seed).uniform(0.0, 1.0, (5 * n + 5, n))
        for method in ("wiener", "wiener_affine", "pseudo_inverse"):
            estimator = train(method, H, samples)
            assert_allclose(estimator.W, np.linalg.inv(H), atol=1e-7, err_msg=method)
            assert_allclose(estimator.b, np.zeros(n), atol=1e-7, err_msg=method)
            assert estimator.predicted_rmse == pytest.approx(0.0, abs=1e-6)

    def test_noise_free_wiener_is_the_ensemble_formula(self) -> None:
        # patent eq. 15: W = <rho v^t><v v^t>^-1 from the samples themselves
        V = SAMPLES @ H_RIG.T
        N = len(SAMPLES)
        rho_v = SAMPLES.T @ V / N
        v_v = V.T @ V / N
        W_ensemble = np.linalg.solve(v_v, rho_v.T).T
        W = train("wiener", H_RIG, SAMPLES).W
        assert_allclose(W, W_ensemble, rtol=0.0, atol=1e-6 * np.abs(W_ensemble).max())

    def test_wiener_with_noise_is_eq_22(self) -> None:
        R = SAMPLES.T @ SAMPLES / len(SAMPLES)
        R_nn = np.diag(0.02**2 * np.diag(H_RIG @ R @ H_RIG.T))
        W_22 = R @ H_RIG.T @ np.linalg.inv(H_RIG @ R @ H_RIG.T + R_nn)
        estimator = train("wiener", H_RIG, SAMPLES, RelativeNoise(0.02))
        assert_allclose(estimator.W, W_22, rtol=0.0, atol=ROUNDING * np.abs(W_22).max())
        assert_allclose(estimator.error_covariance, R - W_22 @ H_RIG @ R, atol=1e-9)

    def test_pseudo_inverse_is_moore_penrose_also_when_rank_deficient(self) -> None:
        H = np.vstack([H_RIG, H_RIG[2]])  # a repeated illumination: rank 7 of 8 rows
        estimator = train("pseudo_inverse", H, noise={"sigma": 0.01})
        assert estimator.summary["rank_H"] == 7
        assert_allclose(estimator.W, np.linalg.pinv(H), atol=1e-9 * np.abs(estimator.W).max())
        W = estimator.W
        assert_allclose(H @ W @ H, H, atol=1e-9 * np.abs(H).max())
        assert_allclose(W @ H @ W, W, atol=1e-9 * np.abs(W).max())

    def test_affine_offset_is_mu_minus_W_H_mu(self) -> None:
        estimator = train("wiener_affine", H_RIG, SAMPLES, {"sigma": 0.01})
        mu = SAMPLES.mean(axis=0)
        assert_allclose(estimator.b, mu - estimator.W @ H_RIG @ mu, atol=1e-12)
        # the mean pixel vector is estimated as the mean BRDF
        assert_allclose(estimator.estimate(H_RIG @ mu), mu, atol=1e-9)


class TestPredictedError:
    @pytest.mark.parametrize("method", ["wiener", "wiener_affine", "pseudo_inverse"])
    @pytest.mark.parametrize(
        "noise",
        [
            RelativeNoise(0.02),
            AbsoluteNoise(0.002),
            CovarianceNoise(np.diag(np.linspace(1.0, 3.0, 7)) * 1e-6 + 5e-7),
        ],
        ids=["relative", "sigma", "covariance"],
    )
    def test_predicted_rmse_matches_monte_carlo(self, method: str, noise: object) -> None:
        estimator = train(method, H_RIG, SAMPLES, noise, GRID)
        rng = np.random.default_rng(12345)
        rho = _gaussian_brdfs(SAMPLES, DRAWS, rng)
        v = estimator.noise.sample(rho @ H_RIG.T, rng)
        error = estimator.estimate(v) - rho
        measured = float(np.sqrt(np.mean(error**2)))
        assert_allclose(estimator.predicted_rmse, measured, rtol=MONTE_CARLO)
        per_angle = np.sqrt(np.mean(error**2, axis=0))
        assert_allclose(estimator.error_std, per_angle, rtol=0.1, atol=0.02 * measured)

    def test_inverse_error_is_the_propagated_noise(self) -> None:
        H = _well_conditioned(3, 5)
        estimator = train("inverse", H, noise={"sigma": 0.1})
        W = np.linalg.inv(H)
        assert_allclose(estimator.error_covariance, 0.01 * W @ W.T, rtol=1e-9)
        assert estimator.summary["prior"] == "none"
        assert estimator.summary["sample_count"] == 0

    def test_optimality_order(self) -> None:
        noise = {"relative": 0.02}
        rmse = {
            m: train(m, H_RIG, SAMPLES, noise).predicted_rmse for m in METHODS if m != "inverse"
        }
        # the Wiener estimator is the best linear one, the affine form the best affine one
        assert rmse["wiener_affine"] <= rmse["wiener"] * (1 + 1e-12)
        assert rmse["wiener"] < rmse["pseudo_inverse"]

    def test_error_summaries(self, wiener: Estimator) -> None:
        E = wiener.error_covariance
        assert_allclose(E, E.T, rtol=0.0)
        assert np.linalg.eigvalsh(E).min() > -1e-12
        assert_allclose(wiener.error_std, np.sqrt(np.diag(E)), rtol=1e-12)
        assert_allclose(wiener.predicted_rmse, np.sqrt(np.trace(E) / GRID.n), rtol=1e-12)
        assert wiener.summary["predicted_rmse"] == pytest.approx(wiener.predicted_rmse)


class TestEstimate:
    @settings(max_examples=25, deadline=None)
    @given(a=st.floats(-100, 100), c=st.floats(-100, 100), seed=st.integers(0, 2**32 - 1))
    def test_linearity(self, a: float, c: float, seed: int) -> None:
        rng = np.random.default_rng(seed)
        x, y = rng.uniform(0.0, 1.0, (2, 7))
        for method in ("wiener", "wiener_affine"):
            estimator = train(method, H_RIG, SAMPLES, {"sigma": 0.01})
            b = estimator.b
            combined = estimator.estimate(a * x + c * y) - b
            separate = a * (estimator.estimate(x) - b) + c * (estimator.estimate(y) - b)
            scale = (abs(a) + abs(c) + 1.0) * np.abs(estimator.W).sum(axis=1).max()
            assert_allclose(combined, separate, rtol=0.0, atol=1e-12 * scale)

    def test_nd_inputs(self, wiener: Estimator) -> None:
        v = np.random.default_rng(1).uniform(0.0, 1.0, (2, 3, 7))
        rho = wiener.estimate(v)
        assert rho.shape == (2, 3, GRID.n)
        assert_allclose(rho[1, 2], wiener.W @ v[1, 2], rtol=1e-12)
        assert wiener.estimate(v[0, 0]).shape == (GRID.n,)
        assert wiener.estimate(np.zeros((0, 7))).shape == (0, GRID.n)
        assert_allclose(wiener.estimate(v[0].tolist()), rho[0], rtol=1e-12)
        # non-contiguous input
        assert_allclose(wiener.estimate(v[:, ::2]), rho[:, ::2], rtol=1e-12)

    def test_dtypes(self, wiener: Estimator) -> None:
        v = np.random.default_rng(2).uniform(0.0, 1.0, (50, 7))
        reference = wiener.estimate(v)
        single = wiener.estimate(v.astype(np.float32))
        assert single.dtype == np.float32
        assert_allclose(single, reference, rtol=0.0, atol=FLOAT32 * np.abs(reference).max())
        integers = wiener.estimate((v * 1000).astype(np.uint16))
        assert integers.dtype == np.float64
        with pytest.raises(InvalidInputError, match="real numbers"):
            wiener.estimate(v.astype(np.complex128))

    def test_large_batches_use_threads_with_the_same_result(self, wiener: Estimator) -> None:
        v = np.random.default_rng(3).uniform(0.0, 1.0, (70_000, 7)).astype(np.float32)
        affine = train("wiener_affine", H_RIG, SAMPLES, {"sigma": 0.01})
        for estimator in (wiener, affine):
            one = estimator.estimate(v, workers=1)
            # threads split the rows into other blocks, which BLAS may round another way
            W, b = estimator.W.astype(np.float32), estimator.b.astype(np.float32)
            assert_same_product(estimator.estimate(v, workers=2), one, v, W, b)
            assert_allclose(one[-1], estimator.W @ v[-1] + estimator.b, rtol=1e-4, atol=1e-5)

    def test_out(self, wiener: Estimator) -> None:
        v = np.random.default_rng(4).uniform(0.0, 1.0, (10, 7)).astype(np.float32)
        out = np.empty((10, GRID.n), dtype=np.float32)
        result = wiener.estimate(v, out=out)
        assert result is out
        assert_allclose(out, wiener.estimate(v), rtol=0.0)
        with pytest.raises(ShapeError, match="float32 array of shape \\(10, 41\\)"):
            wiener.estimate(v, out=np.empty((10, GRID.n)))
        square = train("inverse", _well_conditioned(0, 7))
        shared = np.ones((3, 7))
        with pytest.raises(InvalidInputError, match="share memory"):
            square.estimate(shared, out=shared)

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    @pytest.mark.parametrize("dtype", [np.float32, np.float64])
    def test_non_finite_rejected(self, wiener: Estimator, bad: float, dtype: type) -> None:
        v = np.ones((4, 3, 7), dtype=dtype)
        v[2, 1, 5] = bad
        with pytest.raises(NonFiniteError, match=r"first at index \(2, 1, 5\)"):
            wiener.estimate(v)

    def test_huge_finite_values_are_not_mistaken_for_inf(self, wiener: Estimator) -> None:
        v = np.full((3, 7), 3e38, dtype=np.float32)  # the sum overflows, the values do not
        with np.errstate(over="ignore"):
            assert wiener.estimate(v).shape == (3, GRID.n)

    @pytest.mark.parametrize("shape", [(6,), (4, 8), ()])
    def test_wrong_m_rejected(self, wiener: Estimator, shape: tuple) -> None:
        with pytest.raises(ShapeError, match="m = 7 values"):
            wiener.estimate(np.ones(shape))


class TestTrainingErrors:
    def test_unknown_method(self) -> None:
        with pytest.raises(UnknownNameError, match=r"'kalman'.*'wiener'"):
            train("kalman", H_RIG, SAMPLES)

    def test_inverse_refuses_non_square_naming_the_shape(self) -> None:
        with pytest.raises(IllConditionedError, match="H is 7 x 41") as info:
            train("inverse", H_RIG)
        assert info.value.condition_number == pytest.approx(np.linalg.cond(H_RIG), rel=1e-9)

    def test_inverse_refuses_singular(self) -> None:
        H = np.array([[1.0, 2.0], [2.0, 4.0]])
        with pytest.raises(IllConditionedError, match="singular or ill-conditioned") as info:
            train("inverse", H)
        assert info.value.condition_number > MAX_CONDITION_INVERSE

    def test_inverse_refuses_ill_conditioned_with_its_condition_number(self) -> None:
        H = _well_conditioned(5, 4, condition=1e9)
        with pytest.raises(IllConditionedError) as info:
            train("inverse", H)
        assert info.value.condition_number == pytest.approx(1e9, rel=1e-3)
        assert train("inverse", _well_conditioned(5, 4, condition=1e7)).n == 4

    def test_pseudo_inverse_refuses_ill_conditioned_and_zero(self) -> None:
        rng = np.random.default_rng(6)
        U, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        V, _ = np.linalg.qr(rng.standard_normal((4, 3)))
        H = (U * [1.0, 1e-5, 1e-10]) @ V.T  # rank 3 numerically, condition number 1e10
        with pytest.raises(IllConditionedError, match="ill-conditioned") as info:
            train("pseudo_inverse", H)
        assert info.value.condition_number > MAX_CONDITION_INVERSE
        with pytest.raises(IllConditionedError, match="H is zero"):
            train("pseudo_inverse", np.zeros((3, 4)))

    @pytest.mark.parametrize("method", ["wiener", "wiener_affine"])
    def test_wiener_needs_samples(self, method: str) -> None:
        with pytest.raises(InvalidInputError, match="learns from training samples"):
            train(method, H_RIG)

    def test_singular_system_refused(self) -> None:
        # two samples cannot excite 7 illuminations without noise
        with pytest.raises(IllConditionedError, match="H R H\\^t \\+ R_nn") as info:
            train("wiener", H_RIG, SAMPLES[:2])
        assert info.value.condition_number > 1e11
        # with noise the same system is regular
        assert train("wiener", H_RIG, SAMPLES[:2], {"sigma": 0.01}).n == GRID.n

    def test_overflowing_system_refused(self) -> None:
        with (
            np.errstate(over="ignore", invalid="ignore"),
            pytest.raises(IllConditionedError, match="overflows"),
        ):
            train("wiener", H_RIG * 1e160, SAMPLES * 1e160, {"sigma": 1.0})

    def test_dark_illumination_named(self) -> None:
        H = H_RIG.copy()
        H[3] = 0.0
        with pytest.raises(IllConditionedError, match="illumination 3 gives no signal"):
            train("wiener", H, SAMPLES)

    def test_constant_samples_named_for_the_affine_form(self) -> None:
        # one BRDF repeated: every pixel value is constant, so C is zero but R is not
        constant = np.repeat(SAMPLES[:1], 4, axis=0)  # 4: the mean is exact
        with pytest.raises(IllConditionedError, match="illumination 0 does not vary") as info:
            train("wiener_affine", H_RIG, constant)
        assert info.value.condition_number == np.inf

    def test_relative_noise_needs_samples(self) -> None:
        with pytest.raises(InvalidInputError, match="needs the training samples"):
            train("inverse", _well_conditioned(1, 3), noise={"relative": 0.02})

    @pytest.mark.parametrize(
        ("kwargs", "error", "match"),
        [
            ({"samples": np.ones((5, 40))}, ShapeError, "\\(N, 41\\)"),
            ({"samples": np.ones((0, 41))}, ShapeError, "N >= 1"),
            ({"samples": np.full((5, 41), np.nan)}, NonFiniteError, "training samples"),
            ({"samples": SAMPLES, "angles_deg": [0.0, 1.0]}, ShapeError, "41 angles"),
            ({"samples": SAMPLES, "noise": {"colour": 1}}, UnknownNameError, "noise model"),
        ],
    )
    def test_invalid_inputs(self, kwargs: dict, error: type, match: str) -> None:
        with pytest.raises(error, match=match):
            train("wiener", H_RIG, **kwargs)

    def test_invalid_H(self) -> None:
        with pytest.raises(NonFiniteError):
            train("wiener", np.full((2, 3), np.inf), np.ones((4, 3)))
        with pytest.raises(ShapeError, match="\\(m, n\\) matrix"):
            train("wiener", np.ones(3), np.ones((4, 3)))
        with pytest.raises(InvalidInputError, match="real numbers"):
            train("pseudo_inverse", [["1", "0"], ["0", "1"]])
        samples = SAMPLES.copy()
        samples[1, 2] = np.nan
        with pytest.raises(NonFiniteError, match=r"training samples .*first at index \(1, 2\)"):
            train("wiener", H_RIG, samples)


class TestValue:
    def test_summary(self, wiener: Estimator) -> None:
        summary = wiener.summary
        assert summary["sample_count"] == len(SAMPLES)
        assert summary["m"] == 7
        assert summary["n"] == GRID.n
        assert summary["condition_number_H"] == pytest.approx(np.linalg.cond(H_RIG), rel=1e-9)
        assert summary["condition_number_system"] >= 1.0
        assert summary["rank_H"] == 7
        json.dumps(summary, allow_nan=False)
        assert_allclose(wiener.angles_deg, GRID.degrees, rtol=0.0)
        assert wiener.method == "wiener"
        assert wiener.noise == RelativeNoise(0.02)

    def test_default_angles_are_indices(self) -> None:
        assert_allclose(train("inverse", np.eye(3)).angles_deg, [0.0, 1.0, 2.0], rtol=0.0)

    @pytest.mark.parametrize("method", list(METHODS))
    def test_stored_round_trip(self, method: str) -> None:
        H = _well_conditioned(2, GRID.n) if method == "inverse" else H_RIG
        estimator = train(method, H, SAMPLES, {"sigma": 0.01}, GRID)
        arrays, metadata = estimator.to_stored()
        assert set(arrays) == {"W", "b", "error_covariance"}
        assert metadata["kind"] == "linear"
        assert metadata["method"] == method
        metadata = json.loads(json.dumps(metadata, allow_nan=False))
        rebuilt = Estimator.from_stored({k: np.array(a) for k, a in arrays.items()}, metadata)
        assert rebuilt == estimator
        v = np.random.default_rng(0).uniform(0.0, 1.0, (5, H.shape[0]))
        assert_allclose(rebuilt.estimate(v), estimator.estimate(v), rtol=0.0)

    def test_from_stored_errors(self, wiener: Estimator) -> None:
        arrays, metadata = wiener.to_stored()
        with pytest.raises(InvalidInputError, match="kind 'model_fit'"):
            Estimator.from_stored(arrays, {**metadata, "kind": "model_fit"})
        with pytest.raises(InvalidInputError, match="lacks \\['b'\\]"):
            Estimator.from_stored({"W": arrays["W"], "error_covariance": arrays["W"]}, metadata)

    def test_constructor_validates(self, wiener: Estimator) -> None:
        parts = {
            "W": wiener.W,
            "b": wiener.b,
            "angles_deg": wiener.angles_deg,
            "method": "wiener",
            "noise": None,
            "summary": {},
            "error_covariance": wiener.error_covariance,
        }
        assert Estimator(**parts).noise == NoNoise()
        with pytest.raises(ShapeError, match="offset b"):
            Estimator(**{**parts, "b": np.zeros(3)})
        with pytest.raises(ShapeError, match="angles_deg"):
            Estimator(**{**parts, "angles_deg": np.zeros(3)})
        with pytest.raises(ShapeError, match="error_covariance"):
            Estimator(**{**parts, "error_covariance": np.zeros((3, 3))})
        with pytest.raises(UnknownNameError, match="'magic'"):
            Estimator(**{**parts, "method": "magic"})
        with pytest.raises(NonFiniteError):
            Estimator(**{**parts, "W": np.full_like(wiener.W, np.nan)})

    def test_read_only_and_equality(self, wiener: Estimator) -> None:
        with pytest.raises(ValueError, match="read-only"):
            wiener.W[0, 0] = 1.0
        other = train("wiener", H_RIG, SAMPLES, {"relative": 0.03}, GRID)
        assert other != wiener
        assert "wiener" in repr(wiener)


def test_pickle_and_deepcopy(wiener: Estimator) -> None:
    import copy
    import pickle

    assert pickle.loads(pickle.dumps(wiener)) == wiener
    again = copy.deepcopy(wiener)
    assert again == wiener
    v = np.ones((2, 7), dtype=np.float32)
    assert_allclose(again.estimate(v), wiener.estimate(v), rtol=0.0)
