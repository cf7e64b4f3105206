"""Tests of the MMSE estimators of large domains (n > FULL_COVARIANCE_MAX_N): trained
without the n x n prior, they keep the error covariance's diagonal; W, b and the predicted
error are those of the closed forms (eq. 22 and the affine MMSE estimator)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.estimators import Estimator, train
from models.estimators.methods import FULL_COVARIANCE_MAX_N
from models.noise import noise_from_spec

N_LARGE = FULL_COVARIANCE_MAX_N + 76
M = 6
ROUNDING = 1e-9  # float64 round-off through the solve, relative to the values' scale


def _system(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A positive (M, n) system matrix (rows summing to 1) and 300 smooth samples."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 1.0, N_LARGE)
    H = np.exp(-(((x[None] - rng.uniform(0, 1, (M, 1))) / 0.2) ** 2))
    H /= H.sum(axis=1, keepdims=True)
    k = np.arange(1, 9)
    samples = 0.5 + rng.uniform(0.1, 0.5, (300, 1)) * (
        rng.standard_normal((300, k.size)) / k @ np.cos(np.pi * k[:, None] * x[None])
    )
    return H, samples


def _closed_form(H, samples, noise, centred):  # type: ignore[no-untyped-def]
    N = samples.shape[0]
    mu = samples.mean(axis=0)
    R = samples.T @ samples / N
    S = R - np.outer(mu, mu) if centred else R
    R_nn = noise_from_spec(noise).covariance(H, R)
    W = S @ H.T @ np.linalg.inv(H @ S @ H.T + R_nn)
    b = mu - W @ H @ mu if centred else np.zeros(H.shape[1])
    return W, b, np.diag(S - W @ H @ S)


class TestLargeDomainMMSE:
    @pytest.mark.parametrize("method", ["wiener", "wiener_affine"])
    @pytest.mark.parametrize(
        "noise", [None, {"relative": 0.02}, {"sigma": 0.01}, {"covariance": np.diag(
            np.linspace(1e-4, 4e-4, M)).tolist()}]
    )  # fmt: skip
    def test_closed_form_and_diagonal_error(self, method: str, noise: object) -> None:
        H, samples = _system()
        estimator = train(method, H, samples, noise)
        W, b, variance = _closed_form(H, samples, noise, method == "wiener_affine")
        assert_allclose(estimator.W, W, rtol=0.0, atol=ROUNDING * np.abs(W).max())
        assert_allclose(estimator.b, b, rtol=0.0, atol=ROUNDING * np.abs(samples).max())
        assert estimator.error_covariance.shape == (N_LARGE,)
        assert_allclose(estimator.error_covariance, variance, rtol=0.0,
                        atol=ROUNDING * variance.max())  # fmt: skip
        assert_allclose(estimator.predicted_error_std, np.sqrt(np.clip(variance, 0, None)),
                        rtol=1e-6, atol=1e-12)  # fmt: skip
        rmse = np.sqrt(variance.sum() / N_LARGE)
        assert estimator.predicted_rmse == pytest.approx(rmse, rel=1e-6)
        assert estimator.summary["predicted_rmse"] == pytest.approx(rmse, rel=1e-6)
        assert estimator.summary["sample_count"] == samples.shape[0]

    def test_predicted_rmse_matches_the_samples_errors(self) -> None:
        H, samples = _system(1)
        estimator = train("wiener_affine", H, samples, {"sigma": 1e-3})
        noisy = H @ samples.T + 1e-3 * np.random.default_rng(2).standard_normal((M, 300))
        errors = estimator.estimate(noisy.T) - samples
        measured = np.sqrt(np.mean(errors**2))
        # the training samples are the prior itself: within sampling error (300 draws)
        assert estimator.predicted_rmse == pytest.approx(measured, rel=0.1)

    def test_stored_round_trip(self) -> None:
        H, samples = _system()
        estimator = train("wiener", H, samples, {"relative": 0.02})
        arrays, metadata = estimator.to_stored()
        assert arrays["error_covariance"].shape == (N_LARGE,)
        metadata = json.loads(json.dumps(metadata, allow_nan=False))
        rebuilt = Estimator.from_stored({k: np.array(a) for k, a in arrays.items()}, metadata)
        assert rebuilt == estimator
        assert rebuilt.predicted_rmse == estimator.predicted_rmse

    def test_domains_up_to_the_limit_keep_the_full_covariance(self) -> None:
        H, samples = _system()
        n = FULL_COVARIANCE_MAX_N
        estimator = train("wiener", H[:, :n], samples[:, :n], {"relative": 0.02})
        assert estimator.error_covariance.shape == (n, n)


class TestLargeDomainDirect:
    """pseudo_inverse (and inverse) on large domains: the diagonal of their error
    covariance, (I - W H) R (I - W H)^t + W R_nn W^t, without an n x n matrix."""

    @pytest.mark.parametrize("noise", [None, {"relative": 0.02}, {"sigma": 0.01}])
    def test_pseudo_inverse_diagonal_error(self, noise: object) -> None:
        H, samples = _system()
        estimator = train("pseudo_inverse", H, samples, noise)
        W = np.linalg.pinv(H)
        assert_allclose(estimator.W, W, rtol=0.0, atol=ROUNDING * np.abs(W).max())
        R = samples.T @ samples / samples.shape[0]
        R_nn = noise_from_spec(noise).covariance(H, R)
        bias = np.eye(N_LARGE) - W @ H
        full = bias @ R @ bias.T + W @ R_nn @ W.T  # the small-domain definition
        assert estimator.error_covariance.shape == (N_LARGE,)
        assert_allclose(estimator.error_covariance, np.diag(full), rtol=0.0,
                        atol=ROUNDING * np.diag(full).max())  # fmt: skip

    def test_without_samples_the_noise_term(self) -> None:
        H, _ = _system()
        estimator = train("pseudo_inverse", H, None, {"sigma": 0.01})
        W = estimator.W
        assert_allclose(estimator.error_covariance, 1e-4 * np.einsum("im,im->i", W, W),
                        rtol=1e-12)  # fmt: skip

    def test_inverse_of_a_square_large_system(self) -> None:
        rng = np.random.default_rng(3)
        n = FULL_COVARIANCE_MAX_N + 1
        H = np.eye(n) + 0.1 * rng.uniform(0.0, 1.0, (n, n)) / n
        samples = rng.uniform(0.0, 1.0, (20, n))
        estimator = train("inverse", H, samples, {"sigma": 0.01})
        W = np.linalg.inv(H)
        bias = np.eye(n) - W @ H  # ~ 0: the inverse is exact up to rounding
        R = samples.T @ samples / samples.shape[0]
        full = np.diag(bias @ R @ bias.T + 1e-4 * W @ W.T)
        assert estimator.error_covariance.shape == (n,)
        assert_allclose(estimator.error_covariance, full, rtol=1e-8)


def test_large_domain_training_does_not_allocate_n_by_n() -> None:
    """A 3-degree dome (n = 2353) with 49 lights: pseudo_inverse and wiener training peak
    below one n x n float64 matrix (44 MB). Allowed: the samples, W, G (N m) and a block
    of residuals (N n each), a few (n, m) matrices, H's SVD and two output blocks of the
    estimators' product (`models.estimators.operator`, at least 512 rows of n: the
    mixture's predicted error estimates its training samples)."""
    import tracemalloc

    from models.directions import hemisphere
    from models.estimators.operator import _MIN_BLOCK_ROWS
    from models.lights import directional_from_angles
    from models.system import system_matrix

    domain = hemisphere(3.0)
    n = domain.n
    lights = [directional_from_angles((137.508 * i) % 360.0, 15.0 + 70.0 * i / 48) for i in
              range(49)]  # fmt: skip
    H = system_matrix(lights, domain)
    m, count = H.shape[0], 100
    samples = np.random.default_rng(1).uniform(0.0, 1.0, (count, n))
    # bytes: 37.9 MB here, under one n x n matrix (44.3 MB; the full path forms several)
    bound = 8 * (4 * count * n + 12 * n * m + 2 * _MIN_BLOCK_ROWS * n)
    assert bound < 8 * n * n
    for method in ("pseudo_inverse", "wiener", "wiener_mixture"):
        given = [samples[:50], samples[50:]] if method == "wiener_mixture" else samples
        tracemalloc.start()
        try:
            estimator = train(method, H, given, {"relative": 0.01})
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert estimator.error_covariance.shape == (n,)
        assert peak < bound, (method, peak, bound)
        print(f"{method}: training peak {peak / 1e6:.1f} MB (bound {bound / 1e6:.1f} MB)")


class TestLargeDomainMixture:
    """wiener_mixture on large domains: its components' error covariances and the
    predicted error as diagonals, equal to the full path's diagonals."""

    def test_equals_the_full_paths_diagonals(self, monkeypatch: pytest.MonkeyPatch) -> None:
        import models.estimators.mixture as mixture_module
        import models.estimators.training as training_module

        H, samples = _system(2)
        sets = [samples[:150], samples[150:]]
        noise = {"relative": 0.02}
        large = train("wiener_mixture", H, sets, noise)
        with monkeypatch.context() as patch:  # the small-domain path on the same data
            patch.setattr(training_module, "FULL_COVARIANCE_MAX_N", 10**9)
            patch.setattr(mixture_module, "FULL_COVARIANCE_MAX_N", 10**9)
            full = train("wiener_mixture", H, sets, noise)
        assert large.E.shape == (2, N_LARGE) and large.error_covariance.shape == (N_LARGE,)
        assert full.E.shape == (2, N_LARGE, N_LARGE)
        assert_allclose(large.W, full.W, rtol=0.0, atol=ROUNDING * np.abs(full.W).max())
        assert_allclose(large.b, full.b, rtol=0.0, atol=ROUNDING * np.abs(samples).max())
        E_full = np.diagonal(full.E, axis1=1, axis2=2)
        assert_allclose(large.E, E_full, rtol=0.0, atol=ROUNDING * E_full.max())
        diagonal = np.diag(full.error_covariance)
        assert_allclose(large.error_covariance, diagonal, rtol=0.0,
                        atol=ROUNDING * diagonal.max())  # fmt: skip
        assert_allclose(large.predicted_rmse, full.predicted_rmse, rtol=1e-9)
        v = samples[:5] @ H.T
        a, b = large.posterior(v), full.posterior(v)
        assert_allclose(a.error_std, b.error_std, rtol=1e-7)
        assert type(large).from_stored(*large.to_stored()) == large
