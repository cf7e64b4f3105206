"""Tests of the model fit's precomputed rays (models.model_fit.rays) against the closed
forms they replace: `direction_geometry` of the rays and the ray matrix's product."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.domain import ray_matrix
from models.lights import DirectionalLight, PointLight, PointLights
from models.model_fit.rays import _Rays
from models.reflectance.geometry import direction_geometry

FIELDS = ("cos_i", "cos_o", "cos_h", "tan2_h", "cos_b", "tan2_i", "tan2_o", "tangent_dot")
GEOMETRY_ATOL = 1e-12
"""Unit vectors' dot products and tangents: float64 rounding of values of order 1
(tan^2 of the half vector's angle by Lagrange's identity: |s|^2 eps absolute)."""


def _directional() -> list[DirectionalLight]:
    return [
        DirectionalLight((math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)))
        for t in np.radians([10.0, 40.0, 70.0, 85.0])
        for p in np.radians([0.0, 100.0, 220.0])
    ]


def _points() -> list[PointLights]:
    return [
        PointLights((PointLight((x, 1.0, 8.0)), PointLight((x, -1.0, 8.0)))) for x in (-3, 0, 3)
    ]


def _normals(count: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    tilt = rng.uniform(0.0, math.radians(85.0), count)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, count)
    return np.stack(
        [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=1
    )


@pytest.mark.parametrize("camera", [(0.0, 0.0, 1.0), (0.3, -0.2, math.sqrt(0.87))])
def test_geometry_is_direction_geometry(camera: tuple[float, float, float]) -> None:
    w, A = ray_matrix(_directional())
    c = np.array(camera)
    normals = _normals(64)  # tilted up to 85 degrees: many rays hidden
    fast = _Rays(w, A, c).geometry(normals)
    exact = direction_geometry(w, normals[:, None, :], c)
    assert (~exact.visible).any() and exact.visible.any()
    assert np.array_equal(fast.visible, exact.visible)
    for name in FIELDS:
        assert_allclose(getattr(fast, name), getattr(exact, name), rtol=1e-10,
                        atol=GEOMETRY_ATOL, err_msg=name)  # fmt: skip


@pytest.mark.parametrize(("rig", "kind"), [(_directional, "diagonal"), (_points, "runs")])
def test_sum_is_the_ray_matrix_product(rig: object, kind: str) -> None:
    w, A = ray_matrix(rig())  # type: ignore[operator]
    rays = _Rays(w, 2.0 * A, np.array([0.0, 0.0, 1.0]))
    assert rays.kind == kind
    f = np.random.default_rng(1).uniform(0.0, 2.0, (3, 5, w.shape[0]))
    assert_allclose(rays.sum(f), f @ (2.0 * A).T, rtol=1e-13)


def test_a_ray_shared_by_two_illuminations_takes_the_matrix() -> None:
    w, A = ray_matrix(_directional()[:3])
    A = np.vstack([A, A[:1]])  # a fourth illumination lit by the first's ray
    rays = _Rays(w, A, np.array([0.0, 0.0, 1.0]))
    assert rays.kind == "matrix"
    f = np.random.default_rng(2).uniform(0.0, 1.0, (4, w.shape[0]))
    assert_allclose(rays.sum(f), f @ A.T, rtol=1e-13)
