"""Tests of models.relighting: s l_new^t rho, and its linear form for stored stacks."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.errors import ShapeError
from models.estimators import train
from models.grid import AngleGrid
from models.lights import DistantSource, SourceArray
from models.reflectance import sample_brdfs
from models.relighting import relight_brdf, relight_pixels, relighting_operator
from models.system import system_matrix

GRID = AngleGrid.from_range(0, 80, 2)
RIG = [SourceArray(centre_deg=c, distance_cm=10.0) for c in (15, 30, 45, 60, 75)]
SAMPLES = sample_brdfs(
    "ward", GRID, 45.0, {"rho_d": [0.1, 0.5, 0.9], "rho_s": [0.1, 0.5], "alpha": [0.1, 0.3]}
)


def test_a_rig_illumination_relights_to_its_own_pixel_value() -> None:
    # relighting a BRDF under illumination i of the rig is the forward model's v_i
    H = system_matrix(RIG, GRID, 2.5)
    assert_allclose(relight_brdf(SAMPLES, H[2:3])[:, 0], SAMPLES @ H[2], rtol=1e-12)


def test_a_distant_light_relights_as_s_rho_cos() -> None:
    H_new = system_matrix([DistantSource(30.0)], GRID, 2.0)
    relit = relight_brdf(np.ones(GRID.n), H_new)  # a perfect diffuser
    assert_allclose(relit, [2.0 * np.cos(np.radians(30.0))], rtol=1e-12)


def test_the_linear_form_equals_relighting_the_estimate() -> None:
    H = system_matrix(RIG, GRID)
    estimator = train("wiener_affine", H, SAMPLES, {"relative": 0.02}, angles_deg=GRID)
    H_new = system_matrix([DistantSource(20.0), SourceArray(centre_deg=50, distance_cm=8)], GRID)
    A, c = relighting_operator(H_new, estimator.W, estimator.b)
    assert A.shape == (2, 5) and c.shape == (2,)
    v = np.random.default_rng(0).uniform(0.01, 0.3, size=(3, 4, 5))
    expected = relight_brdf(estimator.estimate(v), H_new)
    assert_allclose(relight_pixels(v, A, c), expected, rtol=1e-10)
    v32 = v.astype(np.float32)
    assert relight_pixels(v32, A, c).dtype == np.float32


def test_shapes_that_do_not_chain() -> None:
    with pytest.raises(ShapeError):
        relighting_operator(np.ones((2, 7)), np.ones((6, 5)))
    with pytest.raises(ShapeError):
        relight_pixels(np.ones((3, 4)), np.ones((2, 5)), np.zeros(2))
    with pytest.raises(ShapeError):
        relight_brdf(np.ones(4), np.ones((2, 5)))
