"""Tests of models.pixel_solve: the compiled per-pixel Cholesky against NumPy's solve."""

from __future__ import annotations

import numpy as np
import pytest

from models.pixel_solve import cholesky_solve


def _spd(P, m, rng, condition=1e6):
    """P random symmetric positive definite m x m matrices of about this condition."""
    Q, _ = np.linalg.qr(rng.normal(size=(P, m, m)))
    eigenvalues = np.geomspace(1.0, 1.0 / condition, m)
    return (Q * eigenvalues) @ Q.transpose(0, 2, 1)


@pytest.mark.parametrize(("P", "m", "C"), [(1, 1, 1), (37, 49, 3), (70, 5, 2)])
def test_it_is_numpys_solve(P, m, C):
    # P not a multiple of the kernel's 32 lanes: the last group is partial
    rng = np.random.default_rng(P)
    G, rhs = _spd(P, m, rng), rng.normal(size=(P, m, C))
    y, failed = cholesky_solve(G, rhs)
    expected = np.linalg.solve(G, rhs)
    assert not failed.any()
    # both backward stable: their difference is the condition (1e6) times eps, relative
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e6 * 50 * np.finfo(float).eps
                               * np.abs(expected).max())  # fmt: skip
    np.testing.assert_allclose(np.einsum("pij,pjc->pic", G, y), rhs, atol=1e-9)


def test_the_upper_triangle_is_not_read():
    rng = np.random.default_rng(1)
    G, rhs = _spd(4, 6, rng, 10.0), rng.normal(size=(4, 6, 1))
    scrambled = G + np.triu(rng.normal(size=(6, 6)), 1)
    np.testing.assert_allclose(cholesky_solve(scrambled, rhs)[0], np.linalg.solve(G, rhs))


def test_matrices_that_are_not_positive_definite_are_flagged():
    rng = np.random.default_rng(2)
    G = _spd(5, 4, rng, 10.0)
    G[1] = -G[1]  # negative definite
    G[3, 2, 2] = np.nan
    y, failed = cholesky_solve(G, np.ones((5, 4, 1)))
    assert failed.tolist() == [False, True, False, True, False]
    np.testing.assert_allclose(y[[0, 2, 4]], np.linalg.solve(G[[0, 2, 4]], np.ones((3, 4, 1))))
