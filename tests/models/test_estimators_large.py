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
