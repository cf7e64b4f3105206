"""Tests of the wiener_mixture estimator (models.estimators.MixtureEstimator): K = 1 is
wiener_affine, the posterior weights against a closed form and at extreme pixels, the
posterior error standard deviation against Monte Carlo draws from the mixture, the
k-means split, the stored form and input handling."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.special
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from models.errors import IllConditionedError, InvalidInputError, NonFiniteError, ShapeError
from models.estimators import MixtureEstimator, train
from models.grid import AngleGrid
from models.lights import SourceArray
from models.reflectance import sample_brdfs
from models.system import system_matrix

MONTE_CARLO = 0.03  # "within a few per cent": a mean square over 200,000 draws
MONTE_CARLO_HALF = 0.05  # over half of them, where a few mixed pixels weigh much
FLOAT32 = 2e-4  # float32 against float64 results, relative to the result's scale
ROUNDING = 1e-9
# the float32 fast path (float32 products, weights below 1e-7 dropped) against a float64
# evaluation of the definition, relative to the result's scale: float32 GEMMs round to
# about 1e-6, a dropped weight moves the result by less than 1e-7 of the components' spread
FAST_PATH_FLOAT32 = 1e-5

GRID = AngleGrid.from_range(0, 80, 4)
VIEW_DEG = 45.0
RIG = tuple(SourceArray(centre, 10.0) for centre in (10, 25, 40, 55, 70))
H = system_matrix(RIG, GRID)  # (5, 21)
m, n = H.shape


def _ward(rho_d: list[float], rho_s: list[float], alpha: list[float]) -> np.ndarray:
    return sample_brdfs("ward", GRID, VIEW_DEG, {"rho_d": rho_d, "rho_s": rho_s, "alpha": alpha})


# two families the rig tells apart: matte-ish and glossy Ward surfaces
MATTE = _ward(list(np.linspace(0.1, 0.9, 9)), [0.0, 0.02, 0.04], [0.3, 0.4, 0.5])
GLOSSY = _ward([0.05, 0.1, 0.2], list(np.linspace(0.3, 0.9, 7)), list(np.linspace(0.08, 0.2, 6)))
NOISE = {"sigma": 0.01}


@pytest.fixture(scope="module")
def mixture() -> MixtureEstimator:
    estimator = train("wiener_mixture", H, [MATTE, GLOSSY], NOISE, GRID, labels=["matte", "glossy"])
    assert isinstance(estimator, MixtureEstimator)
    return estimator


class TestSingleComponent:
    """K = 1 is wiener_affine exactly (same operator, same GEMM, weight exactly 1)."""

    @pytest.mark.parametrize("dtype", [np.float64, np.float32])
    @pytest.mark.parametrize("noise", [NOISE, {"relative": 0.02}])
    def test_equals_wiener_affine_exactly(self, dtype: type, noise: dict) -> None:
        samples = np.concatenate([MATTE, GLOSSY])
        affine = train("wiener_affine", H, samples, noise, GRID)
        single = train("wiener_mixture", H, [samples], noise, GRID)
        pooled = train("wiener_mixture", H, samples, noise, GRID)  # one set, components 1
        v = (np.random.default_rng(0).uniform(0.0, 3.0, (3000, m))).astype(dtype)
        expected = affine.estimate(v)
        assert_array_equal(single.estimate(v), expected)
        assert_array_equal(pooled.estimate(v), expected)
        assert_array_equal(single.posterior(v).weights, np.ones((3000, 1), dtype=dtype))
        assert_allclose(single.W[0], affine.W, rtol=0, atol=0)
        assert_allclose(single.E[0], affine.error_covariance, rtol=0, atol=0)


class TestWeights:
    def test_match_the_closed_form(self, mixture: MixtureEstimator) -> None:
        """w_k = pi_k N(v; H mu_k, S_k) / sum, with S_k = H C_k H^t + sigma^2 I, from
        scipy.stats rather than the estimator's own factors."""
        rng = np.random.default_rng(1)
        v = np.concatenate([MATTE[::7], GLOSSY[::9]]) @ H.T
        v = v + 0.01 * rng.standard_normal(v.shape)
        log_p = []
        for k, samples in enumerate((MATTE, GLOSSY)):
            C = np.cov(samples.T, bias=True)
            S = H @ C @ H.T + 0.01**2 * np.eye(m)
            log_p.append(
                np.log(mixture.pi[k])
                + scipy.stats.multivariate_normal(H @ samples.mean(0), S).logpdf(v)
            )
        log_p = np.array(log_p).T
        expected = np.exp(log_p - scipy.special.logsumexp(log_p, axis=1, keepdims=True))
        posterior = mixture.posterior(v)
        assert_allclose(posterior.weights, expected, atol=1e-9)
        components = np.stack([v @ mixture.W[k].T + mixture.b[k] for k in range(2)], axis=1)
        assert_allclose(posterior.brdf, np.einsum("pk,pkn->pn", expected, components), atol=1e-9)
        # the pixels of each family go to its component
        assert np.all(posterior.weights[: len(MATTE[::7]), 0] > 0.99)
        assert np.all(posterior.weights[len(MATTE[::7]) :, 1] > 0.99)

    def test_default_weights_are_proportional_to_counts(self, mixture: MixtureEstimator) -> None:
        counts = np.array([len(MATTE), len(GLOSSY)])
        assert_allclose(mixture.pi, counts / counts.sum(), rtol=ROUNDING)
        given = train("wiener_mixture", H, [MATTE, GLOSSY], NOISE, GRID, weights=[3, 1])
        assert_allclose(given.pi, [0.75, 0.25], rtol=ROUNDING)

    @pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6, 1e150, 1e300])
    @pytest.mark.parametrize("dtype", [np.float64, np.float32])
    def test_finite_for_extreme_pixels(
        self, mixture: MixtureEstimator, scale: float, dtype: type
    ) -> None:
        if dtype is np.float32 and scale > 1e30:
            pytest.skip("beyond float32's range")
        rng = np.random.default_rng(2)
        v = np.concatenate([MATTE[:20] @ H.T, -GLOSSY[:20] @ H.T, rng.uniform(-1, 1, (20, m))])
        posterior = mixture.posterior((v * scale).astype(dtype))
        assert np.all(np.isfinite(posterior.weights))
        assert_allclose(posterior.weights.sum(axis=1), 1.0, rtol=1e-6)
        if scale <= 1e6:
            assert np.all(np.isfinite(posterior.brdf))
            assert np.all(np.isfinite(posterior.error_std))

    def test_far_pixel_goes_to_the_nearest_component(self, mixture: MixtureEstimator) -> None:
        """Far beyond both components the weights are one-hot, on the nearer one in
        whitened distance, also where the squared distances overflow float64."""
        for scale in (1e3, 1e200):
            for samples, k in ((MATTE, 0), (GLOSSY, 1)):
                v = samples.mean(axis=0) @ H.T * scale
                w = mixture.posterior(v).weights
                assert w[k] == 1.0 and w[1 - k] < 1e-300

    @settings(max_examples=60, deadline=None)
    @given(
        st.lists(st.floats(-1e8, 1e8, allow_nan=False), min_size=m, max_size=m),
        st.sampled_from([1e-6, 1.0, 1e6]),
    )
    def test_weights_are_a_distribution(self, values: list[float], scale: float) -> None:
        estimator = _shared_mixture()
        w = estimator.posterior(np.array(values) * scale).weights
        assert np.all(np.isfinite(w)) and np.all(w >= 0.0)
        assert abs(float(w.sum()) - 1.0) < 1e-12


_SHARED: list[MixtureEstimator] = []


def _shared_mixture() -> MixtureEstimator:
    if not _SHARED:
        estimator = train("wiener_mixture", H, [MATTE, GLOSSY], NOISE, GRID)
        assert isinstance(estimator, MixtureEstimator)
        _SHARED.append(estimator)
    return _SHARED[0]


class TestPosteriorError:
    """The posterior error std against Monte Carlo draws from the mixture itself."""

    DRAWS = 200_000

    def _draws(self, estimator: MixtureEstimator, rng: np.random.Generator) -> tuple:
        """rho from the mixture prior (pi_k, mu_k, C_k), v = H rho + N(0, sigma^2 I)."""
        C = [np.cov(s.T, bias=True) for s in (MATTE, GLOSSY)]
        label = rng.choice(2, size=self.DRAWS, p=estimator.pi)
        rho = np.empty((self.DRAWS, n))
        for k in range(2):
            chosen = label == k
            rho[chosen] = rng.multivariate_normal(
                estimator.mu[k], C[k], size=int(chosen.sum()), method="eigh"
            )
        v = rho @ H.T + 0.01 * rng.standard_normal((self.DRAWS, m))
        return rho, v

    def test_mean_square_error_matches_the_predicted_variance(
        self, mixture: MixtureEstimator
    ) -> None:
        """E[(rho - rho_hat)^2] = E[Var(rho | v)] per angle (the law of total variance),
        overall and within the halves of low and high predicted uncertainty, so the
        per-pixel figure is tested and not only its mean."""
        rho, v = self._draws(mixture, np.random.default_rng(3))
        posterior = mixture.posterior(v)
        squared = (rho - posterior.brdf) ** 2
        predicted = posterior.error_std**2
        assert_allclose(squared.mean(axis=0), predicted.mean(axis=0), rtol=MONTE_CARLO)
        uncertainty = posterior.error_std.mean(axis=1)
        low = uncertainty <= np.median(uncertainty)
        for half in (low, ~low):
            assert_allclose(squared[half].mean(), predicted[half].mean(), rtol=MONTE_CARLO_HALF)
        # the estimate is unbiased given v: errors average to zero (in units of the std)
        bias = (rho - posterior.brdf).mean(axis=0) / np.sqrt(predicted.mean(axis=0))
        assert np.all(np.abs(bias) < 5.0 / np.sqrt(self.DRAWS) * 3)

    def test_mixed_pixels_have_the_spread_of_the_components(
        self, mixture: MixtureEstimator
    ) -> None:
        """Where both components share the weight, the std exceeds both components' own."""
        v = (MATTE.mean(0) + GLOSSY.mean(0)) / 2 @ H.T
        scan = np.linspace(0, 1, 201)[:, None] * v[None, :]
        posterior = mixture.posterior(scan)
        mixed = np.argmin(np.abs(posterior.weights[:, 0] - 0.5))
        own = np.sqrt(np.diagonal(mixture.E, axis1=1, axis2=2)).max(axis=0)
        assert 0.2 < posterior.weights[mixed, 0] < 0.8
        assert posterior.error_std[mixed].max() > own.max()


def _reference_posterior_mean(estimator: MixtureEstimator, v: np.ndarray) -> np.ndarray:
    """rho_hat(v) = sum_k w_k (W_k v + b_k) from the definition, in float64, every
    component kept: log w_k = log pi_k - log det L_k - |L_k^-1 (v - H mu_k)|^2 / 2 by a
    triangular solve per component, normalised with logsumexp."""
    v = np.asarray(v, dtype=np.float64)
    log_w = np.stack(
        [
            np.log(pi) - np.log(np.diag(L)).sum()
            - 0.5 * (scipy.linalg.solve_triangular(L, (v - H_mu).T, lower=True) ** 2).sum(0)
            for pi, L, H_mu in zip(estimator.pi, estimator.L, estimator.H_mu, strict=True)
        ],
        axis=1,
    )  # fmt: skip
    w = np.exp(log_w - scipy.special.logsumexp(log_w, axis=1, keepdims=True))
    rho_k = np.einsum("knm,pm->pkn", estimator.W, v) + estimator.b  # (P, K, n)
    return np.einsum("pk,pkn->pn", w, rho_k)


@pytest.fixture(scope="module")
def four() -> MixtureEstimator:
    """The two families split into four components by k-means."""
    samples = np.concatenate([MATTE, GLOSSY])
    estimator = train("wiener_mixture", H, samples, NOISE, GRID, components=4)
    assert isinstance(estimator, MixtureEstimator) and estimator.K == 4
    return estimator


class TestFastPath:
    """The tiled estimate (stacked whitening GEMM, active-set groups, dropped weights)
    against a float64 evaluation of the definition, on pixels that mix up to four
    components and take several tiles."""

    @staticmethod
    def _pixels(rng: np.random.Generator, count: int) -> np.ndarray:
        # blends of two materials, so that many pixels lie between components
        samples = np.concatenate([MATTE, GLOSSY])
        a, b = samples[rng.integers(0, len(samples), (2, count))]
        t = rng.uniform(0.0, 1.0, (count, 1))
        return (t * a + (1 - t) * b) @ H.T + 0.01 * rng.standard_normal((count, m))

    def test_float64_matches_the_definition(self, four: MixtureEstimator) -> None:
        v = self._pixels(np.random.default_rng(5), 30_000)
        expected = _reference_posterior_mean(four, v)
        weights = four.posterior(v, error_std=False).weights
        assert weights is not None
        assert ((weights > 1e-3).sum(axis=1) >= 2).mean() > 0.05  # mixed pixels are tested
        assert_allclose(four.estimate(v), expected, rtol=0, atol=ROUNDING * np.abs(expected).max())

    def test_float32_matches_the_definition(self, four: MixtureEstimator) -> None:
        v = self._pixels(np.random.default_rng(6), 30_000).astype(np.float32)
        expected = _reference_posterior_mean(four, v)  # of the same float32 pixels
        got = four.estimate(v, workers=1)
        assert got.dtype == np.float32
        tolerance = FAST_PATH_FLOAT32 * np.abs(expected).max()
        assert_allclose(got, expected, rtol=0, atol=tolerance)

    @pytest.mark.parametrize("dtype", [np.float32, np.float64])
    def test_tiles_match_the_definition_to_the_dtypes_rounding(self, four, dtype) -> None:
        """Each result within the rounding of its sum: (K (m + 1) + 32) eps times
        sum_k w_k (|W_k| |v| + |b_k|), the GEMM's K (m + 1)-term accumulation and 32 eps for
        the weights (a float32 exp of a log-weight down to log 1e-7 = -16, the softmax),
        plus 1e-7 (2^-80 for float64) of sum_k |rho_k| per dropped weight. Several tiles
        of mixed pixels, so the one-GEMM path over a tile's active components runs."""
        v = self._pixels(np.random.default_rng(7), 60_000).astype(dtype)
        v64 = v.astype(np.float64)
        K = four.K
        log_w = np.stack(
            [
                np.log(pi) - np.log(np.diag(L)).sum()
                - 0.5 * (scipy.linalg.solve_triangular(L, (v64 - H_mu).T, lower=True) ** 2).sum(0)
                for pi, L, H_mu in zip(four.pi, four.L, four.H_mu, strict=True)
            ],
            axis=1,
        )  # fmt: skip
        w = np.exp(log_w - scipy.special.logsumexp(log_w, axis=1, keepdims=True))
        assert ((w > 1e-3).sum(axis=1) >= 2).mean() > 0.05  # mixed pixels are tested
        rho_k = np.einsum("knm,pm->pkn", four.W, v64) + four.b  # (P, K, n)
        scale = np.einsum("knm,pm->pkn", np.abs(four.W), np.abs(v64)) + np.abs(four.b)
        eps = np.finfo(dtype).eps
        dropped = {np.float32: 1e-7, np.float64: 2.0**-80}[dtype]
        tolerance = (K * (m + 1) + 32) * eps * np.einsum("pk,pkn->pn", w, scale)
        tolerance += dropped * np.abs(rho_k).sum(axis=1)
        got = four.estimate(v, workers=1)
        assert got.dtype == dtype
        error = np.abs(got.astype(np.float64) - np.einsum("pk,pkn->pn", w, rho_k))
        assert np.all(error <= tolerance), float((error / tolerance).max())


class TestQuadraticForm:
    """Float32 pixels take their log-weights as one quadratic form of v
    (models.estimators.mixture_weights); where its rounding bound is past
    QUADRATIC_TOLERANCE the pixels are whitened instead, as float64 pixels are."""

    def test_components_far_from_the_centre_keep_their_weights(self) -> None:
        """Two overlapping components 1e6 away from a third: expanded about the centre of
        the three, the form's cancellation moved the weights of their mixed pixels by
        1.5e-4 (measured, without the fallback to whitening); with it, within a few
        float32 roundings of the float64 definition."""
        offset = 1e6
        estimator = train("wiener_mixture", H, [MATTE, MATTE + offset, GLOSSY + offset],
                          NOISE, GRID)  # fmt: skip
        rng = np.random.default_rng(8)
        a = MATTE[rng.integers(0, len(MATTE), 3000)] + offset
        b = GLOSSY[rng.integers(0, len(GLOSSY), 3000)] + offset
        t = rng.uniform(0.0, 1.0, (3000, 1))
        v = (t * a + (1 - t) * b) @ H.T + 0.01 * rng.standard_normal((3000, m))
        v = v.astype(np.float32)
        v64 = v.astype(np.float64)
        log_w = np.stack(
            [
                np.log(pi) - np.log(np.diag(L)).sum()
                - 0.5 * (scipy.linalg.solve_triangular(L, (v64 - H_mu).T, lower=True) ** 2).sum(0)
                for pi, L, H_mu in zip(estimator.pi, estimator.L, estimator.H_mu, strict=True)
            ],
            axis=1,
        )  # fmt: skip
        expected = np.exp(log_w - scipy.special.logsumexp(log_w, axis=1, keepdims=True))
        assert ((expected > 1e-3).sum(axis=1) >= 2).mean() > 0.05  # mixed pixels are tested
        weights = estimator.posterior(v, error_std=False).weights
        assert_allclose(weights, expected, rtol=0, atol=32 * np.finfo(np.float32).eps)

    def test_the_estimate_does_not_depend_on_asking_for_weights(self, four) -> None:
        """One computation of the float32 weights whether or not they are answered (the
        service's .npy and .npz answers hold the same BRDFs); the answered weights have
        the negligible ones zeroed and sum to 1."""
        v = TestFastPath._pixels(np.random.default_rng(10), 20_000).astype(np.float32)
        posterior = four.posterior(v, error_std=False, workers=1)
        assert_array_equal(posterior.brdf, four.estimate(v, workers=1))
        weights = posterior.weights
        assert weights is not None and weights.dtype == np.float32
        assert np.all((weights == 0.0) | (weights >= 1e-7))
        assert np.mean(weights == 0.0) > 0.05  # zeros are answered
        assert_allclose(weights.sum(axis=1), 1.0, rtol=0, atol=4 * four.K * 6e-8)

    def test_within_the_bound_matches_whitening(self, four: MixtureEstimator) -> None:
        """Where the bound holds, the form's log-weights are the whitened ones (float64,
        the same [v; 1]) to QUADRATIC_TOLERANCE plus the whitening's own rounding."""
        from models.estimators.mixture_weights import (
            QUADRATIC_TOLERANCE,
            buffer_rows,
            quadratic_log_weights,
            whitened_log_weights,
        )

        v = TestFastPath._pixels(np.random.default_rng(9), 4000).astype(np.float32)
        columns = np.vstack([v.T, np.ones((1, len(v)), np.float32)])
        rows = buffer_rows(four.K, m) * len(v)
        cache = four._cache
        assert cache["quadratic_limit"] > 0.0
        u = v.astype(np.float64) - cache["centre"]
        assert np.all((u * u).sum(axis=1) <= cache["quadratic_limit"])  # no pixel whitened
        got = quadratic_log_weights(cache, np.empty(rows), columns)
        whitened = whitened_log_weights(cache, np.empty(rows), columns)
        rounding = 64 * np.finfo(np.float64).eps * np.abs(whitened).max()
        assert_allclose(got, whitened, rtol=0, atol=QUADRATIC_TOLERANCE + rounding)

    def test_weights_near_the_bound_are_within_their_relative_error(self, four) -> None:
        """Float32 pixels just inside and just outside the form's bound (|u|^2 = 0.999 and
        1.001 of ``quadratic_limit``, so either side of the whitened fallback) have the
        float64 definition's weights to their bound: each log-weight within
        QUADRATIC_TOLERANCE, its float32 difference to the largest (down to -20) within 10
        float32 roundings, exp, the sum over K, the reciprocal and its product one each;
        plus the negligible weights (< 1e-7 each) zeroed before normalising."""
        from models.estimators.mixture_weights import QUADRATIC_TOLERANCE

        limit = four._cache["quadratic_limit"]
        assert limit > 0.0
        v = TestFastPath._pixels(np.random.default_rng(11), 4000)
        u = v - four._cache["centre"]
        side = np.where(np.arange(len(v)) % 2 == 0, 0.999, 1.001)[:, None]
        v = four._cache["centre"] + u * np.sqrt(side * limit / (u * u).sum(axis=1, keepdims=True))
        v = v.astype(np.float32)
        v64 = v.astype(np.float64)
        outside = ((v64 - four._cache["centre"]) ** 2).sum(axis=1) > limit
        assert 0.3 < outside.mean() < 0.7  # both sides of the bound are tested
        log_w = np.stack(
            [
                np.log(pi) - np.log(np.diag(L)).sum()
                - 0.5 * (scipy.linalg.solve_triangular(L, (v64 - H_mu).T, lower=True) ** 2).sum(0)
                for pi, L, H_mu in zip(four.pi, four.L, four.H_mu, strict=True)
            ],
            axis=1,
        )  # fmt: skip
        expected = np.exp(log_w - scipy.special.logsumexp(log_w, axis=1, keepdims=True))
        assert np.unique(expected.argmax(axis=1)).size == four.K  # every component wins
        weights = four.posterior(v, error_std=False, workers=1).weights
        assert weights is not None and weights.dtype == np.float32
        relative = 2 * QUADRATIC_TOLERANCE + (10 + 1 + four.K + 2) * np.finfo(np.float32).eps
        tolerance = relative * expected + four.K * 1e-7
        error = np.abs(weights - expected)
        assert np.all(error <= tolerance), float((error / tolerance).max())


class TestEstimate:
    def test_beats_one_gaussian_on_two_families(self, mixture: MixtureEstimator) -> None:
        pooled = train("wiener", H, np.concatenate([MATTE, GLOSSY]), NOISE, GRID)
        truth = np.concatenate([MATTE, GLOSSY])
        v = truth @ H.T + 0.01 * np.random.default_rng(4).standard_normal((len(truth), m))
        mixture_error = np.sqrt(np.mean((mixture.estimate(v) - truth) ** 2))
        pooled_error = np.sqrt(np.mean((pooled.estimate(v) - truth) ** 2))
        assert mixture_error < 0.85 * pooled_error

    def test_predicted_rmse_matches_fresh_noise(self, mixture: MixtureEstimator) -> None:
        truth = np.concatenate([MATTE, GLOSSY])
        rng = np.random.default_rng(5)
        squared = []
        for _ in range(20):
            v = truth @ H.T + 0.01 * rng.standard_normal((len(truth), m))
            squared.append(np.mean((mixture.estimate(v) - truth) ** 2))
        assert_allclose(np.sqrt(np.mean(squared)), mixture.predicted_rmse, rtol=0.1)
        assert mixture.summary["predicted_rmse"] == pytest.approx(mixture.predicted_rmse)
        assert mixture.summary["predicted_rmse_component_known"] > 0.0

    def test_shapes_dtypes_and_threads(self, mixture: MixtureEstimator) -> None:
        rng = np.random.default_rng(6)
        v = np.concatenate([MATTE, GLOSSY])[rng.integers(0, 100, 40_000)] @ H.T
        v = v + 0.01 * rng.standard_normal(v.shape)
        flat = mixture.estimate(v, workers=1)
        # the same arithmetic in other blocks: BLAS kernels may sum in another order, so
        # the bound is a few hundred float64 roundings of the result's scale, not 1e-12
        rounding = 256 * np.finfo(np.float64).eps * np.abs(flat).max()
        assert_allclose(mixture.estimate(v, workers=2), flat, rtol=0, atol=rounding)
        assert_allclose(
            mixture.estimate(v.reshape(200, 200, m)).reshape(-1, n), flat, rtol=0, atol=rounding
        )
        single = mixture.estimate(v.astype(np.float32))
        assert single.dtype == np.float32
        assert_allclose(single, flat, atol=FLOAT32 * np.abs(flat).max())
        posterior = mixture.posterior(v[:10].reshape(2, 5, m), weights=False)
        assert posterior.weights is None and posterior.error_std.shape == (2, 5, n)
        assert_allclose(posterior.brdf.reshape(10, n), flat[:10], atol=rounding)
        assert mixture.estimate(v[0]).shape == (n,)
        out = np.empty((100, n))
        assert mixture.estimate(v[:100], out=out) is out

    def test_bad_pixels(self, mixture: MixtureEstimator) -> None:
        with pytest.raises(ShapeError, match="m = 5"):
            mixture.estimate(np.ones((3, 4)))
        with pytest.raises(NonFiniteError, match="NaN or inf"):
            mixture.estimate(np.array([1.0, np.nan, 0, 0, 0]))
        with pytest.raises(InvalidInputError, match="real numbers"):
            mixture.estimate(np.array(["a"] * m))
        with pytest.raises(ShapeError, match="out must be"):
            mixture.estimate(np.ones((2, m)), out=np.empty((3, n)))


class TestTraining:
    def test_k_means_split_is_reproducible(self) -> None:
        pooled = np.concatenate([MATTE, GLOSSY])
        first = train("wiener_mixture", H, pooled, NOISE, GRID, components=3)
        again = train("wiener_mixture", H, pooled, NOISE, GRID, components=3)
        assert first == again
        assert sum(first.summary["component_counts"]) == len(pooled)
        # two well-separated clusters are found as they are
        bright = MATTE + 5.0
        split = train("wiener_mixture", H, np.concatenate([bright, MATTE]), NOISE, GRID,
                      components=2)  # fmt: skip
        assert split.summary["component_counts"] == [len(MATTE)] * 2
        assert_allclose(np.sort(split.mu.mean(axis=1)), [MATTE.mean(), bright.mean()])

    def test_stored_form_round_trips(self, mixture: MixtureEstimator) -> None:
        arrays, metadata = mixture.to_stored()
        assert {"pi", "mu", "W", "b", "L", "E", "H_mu", "error_covariance"} <= set(arrays)
        assert metadata["kind"] == "mixture" and metadata["labels"] == ["matte", "glossy"]
        rebuilt = MixtureEstimator.from_stored(arrays, metadata)
        assert rebuilt == mixture
        v = GLOSSY[:5] @ H.T
        assert_array_equal(rebuilt.estimate(v), mixture.estimate(v))
        with pytest.raises(InvalidInputError, match="kind"):
            MixtureEstimator.from_stored(arrays, {**metadata, "kind": "linear"})
        with pytest.raises(InvalidInputError, match="lacks"):
            MixtureEstimator.from_stored({k: a for k, a in arrays.items() if k != "L"}, metadata)
        with pytest.raises(ShapeError):
            MixtureEstimator.from_stored({**arrays, "b": arrays["b"][:, :3]}, metadata)

    def test_refuses_bad_requests(self) -> None:
        with pytest.raises(InvalidInputError, match="training samples"):
            train("wiener_mixture", H, None, NOISE, GRID)
        with pytest.raises(InvalidInputError, match="2 positive numbers"):
            train("wiener_mixture", H, [MATTE, GLOSSY], NOISE, GRID, weights=[1, 0])
        with pytest.raises(InvalidInputError, match="fewer components"):
            train("wiener_mixture", H, MATTE[:6], NOISE, GRID, components=4)
        with pytest.raises(InvalidInputError, match="at least 2"):
            train("wiener_mixture", H, [MATTE, GLOSSY[:1]], NOISE, GRID)
        with pytest.raises(InvalidInputError, match="wiener_mixture only"):
            train("wiener", H, MATTE, NOISE, GRID, components=2)
        with pytest.raises(InvalidInputError, match="components splits one"):
            train("wiener_mixture", H, [MATTE, GLOSSY], NOISE, GRID, components=2)
        with pytest.raises(ShapeError):
            train("wiener_mixture", H, [MATTE, GLOSSY[:, :5]], NOISE, GRID)
        # a constant component (one BRDF repeated) without noise is singular
        with pytest.raises(IllConditionedError, match="of component"):
            train("wiener_mixture", H, [MATTE, np.repeat(GLOSSY[:1], 5, axis=0)], None, GRID)

    def test_relative_noise_takes_the_pooled_samples(self) -> None:
        """R_nn = diag(r^2 diag(H R H^t)) with R over all samples pooled, for every
        component: the matte component's S_k differs from its own-sample R_nn."""
        estimator = train("wiener_mixture", H, [MATTE, GLOSSY], {"relative": 0.05}, GRID)
        pooled = np.concatenate([MATTE, GLOSSY])
        R = pooled.T @ pooled / len(pooled)
        R_nn = np.diag(0.05**2 * np.diag(H @ R @ H.T))
        S = H @ np.cov(MATTE.T, bias=True) @ H.T + R_nn
        L = estimator.L[0]
        assert_allclose(L @ L.T, S, rtol=1e-9)


def test_bench_accuracy_computes_its_table() -> None:
    """One family, no model_fit and no timing: the table's rows, columns and goals."""
    from benchmarks.bench_accuracy import TEST_FAMILIES, format_table, run_accuracy

    result = run_accuracy(TEST_FAMILIES[-1:], throughput_pixels=0, model_fit=False)
    (row,) = result.rmse.values()
    assert row["wiener, own prior"] < row["wiener, Ward prior"]
    assert row["wiener_mixture"] < row["wiener, pooled"]
    assert row["model_fit ward"] is None
    table = format_table(result)
    assert "| Lambertian |" in table and "goals:" in table
    assert all(met for _, met in result.goals)


def test_bench_mixture_cost_measures_its_figures() -> None:
    """A small run: every figure measured (positive wall and CPU seconds) and the active
    count in [1, K]."""
    from benchmarks.bench_mixture_cost import run_costs

    result = run_costs(pixels=5000, repeat=1)
    names = {
        "wiener",
        "wiener_mixture",
        "mixture weights",
        "dense GEMM, K (m + 1) columns",
        "affine GEMM, m + 1 columns",
        "features and GEMM as estimated",
    }
    assert set(result) == {"wall", "cpu", "active"}
    for clock in ("wall", "cpu"):
        assert set(result[clock]) == names
        assert all(0.0 <= seconds < math.inf for seconds in result[clock].values())
    assert all(seconds > 0.0 for seconds in result["wall"].values())
    assert 1.0 <= result["active"] <= 7.0
