"""Tests of models.least_squares: the batched bounded damped-Newton solver."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.optimize import least_squares

from models.least_squares import box_least_squares, damped_newton, quadratic

T = np.linspace(0.0, 2.0, 9)
LOW = np.array([0.0, 0.1])
HIGH = np.array([5.0, 2.0])
SOLUTION_RTOL = 1e-6
"""Both solvers stop at their own tolerances; optima agree to this relative precision."""


def _decay(x: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
    """v = a exp(-b t), x = (a, b) (2, P): residuals, Jacobian, cost and S."""
    a, b = x[0][:, None], x[1][:, None]
    e = np.exp(-b * T)
    model = a * e
    r = w * (v - model)
    J = np.stack([e, -a * T * e]) * w
    # second derivatives of the model: d2/da db = -t e, d2/db2 = a t^2 e
    rw = r * w
    S = np.zeros((2, 2, x.shape[1]))
    S[0, 1] = S[1, 0] = -np.einsum("pm,pm->p", -T * e, rw)
    S[1, 1] = -np.einsum("pm,pm->p", a * T * T * e, rw)
    return r, J, np.einsum("pm,pm->p", r, r), S


def _scipy(v: np.ndarray) -> np.ndarray:
    def fun(x: np.ndarray) -> np.ndarray:
        return v - x[0] * np.exp(-x[1] * T)

    return least_squares(fun, [1.0, 1.0], bounds=(LOW, HIGH), xtol=1e-15, ftol=1e-15).x


class TestDampedNewton:
    def test_agrees_with_scipy_inside_and_on_the_bounds(self) -> None:
        rng = np.random.default_rng(0)
        count = 40
        truth = np.stack([rng.uniform(0.5, 4.0, count), rng.uniform(0.0, 3.0, count)])
        clean = truth[0][:, None] * np.exp(-truth[1][:, None] * T)
        v = clean + rng.normal(0.0, 0.01, clean.shape)
        start = np.tile(np.array([[1.0], [1.0]]), (1, count))
        x, cost, converged = damped_newton(
            _decay, v, np.ones_like(v), start, LOW, HIGH, np.zeros(2, dtype=bool), 200
        )
        assert converged.all()
        assert np.all((x >= LOW[:, None]) & (x <= HIGH[:, None]))
        reference = np.stack([_scipy(row) for row in v], axis=1)
        assert_allclose(x, reference, rtol=SOLUTION_RTOL, atol=1e-9)
        # the pixels whose true decay lies well outside [0.1, 2] end on that bound
        outside = (truth[1] < 0.05) | (truth[1] > 2.3)
        assert outside.any()
        assert np.all(np.isin(x[1][outside], LOW[1:].tolist() + HIGH[1:].tolist()))
        assert_allclose(cost, _decay(x, v, np.ones_like(v))[2], rtol=1e-12)

    def test_fixed_parameter_does_not_move(self) -> None:
        v = 2.0 * np.exp(-0.7 * T)[None, :]
        start = np.array([[1.0], [0.5]])
        fixed = np.array([False, True])
        x, _, converged = damped_newton(_decay, v, np.ones_like(v), start, LOW, HIGH, fixed, 100)
        assert converged.all()
        assert x[1, 0] == 0.5
        # the amplitude is then the linear least-squares one for b = 0.5
        e = np.exp(-0.5 * T)
        assert_allclose(x[0, 0], (v[0] @ e) / (e @ e), rtol=1e-9)


class TestBoxLeastSquares:
    def test_against_a_dense_scan(self) -> None:
        rng = np.random.default_rng(1)
        count = 200
        A = rng.normal(size=(count, 2, 2))
        G = np.einsum("pji,pjk->pik", A, A) + 1e-3 * np.eye(2)
        h = rng.normal(size=(count, 2))
        low, high = np.array([0.0, -0.5]), np.array([1.0, 0.5])
        c1, c2 = box_least_squares(G[:, 0, 0], G[:, 0, 1], G[:, 1, 1], h[:, 0], h[:, 1], low, high)
        grid1, grid2 = np.meshgrid(np.linspace(0, 1, 401), np.linspace(-0.5, 0.5, 401))
        for p in range(0, count, 10):
            scan = quadratic(
                grid1, grid2, G[p, 0, 0], G[p, 0, 1], G[p, 1, 1], h[p, 0], h[p, 1]
            ).min()
            found = quadratic(c1[p], c2[p], G[p, 0, 0], G[p, 0, 1], G[p, 1, 1], h[p, 0], h[p, 1])
            assert low[0] <= c1[p] <= high[0] and low[1] <= c2[p] <= high[1]
            assert found <= scan + 1e-12
