"""Tests of what every kind computes per pixel of an image (models.estimators.maps): its
BRDF map, its other maps and layers, and its relighting, in rows and in tile columns."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.errors import InvalidInputError, OverflowRangeError, ShapeError
from models.estimators import PixelMap
from models.relighting import relight_brdf
from tests.models.test_kinds import ESTIMATORS, GRID, SAMPLES, H

V32 = np.ascontiguousarray(SAMPLES[:7] @ H.T, dtype=np.float32)
#: float32 rounding of products of m = 7 terms of order 1, relative to their scale
FLOAT32 = 64 * float(np.finfo(np.float32).eps)
H_NEW = H[[0, 3]] * 0.5 + H[[1, 4]] * 0.5  # two new illuminations on the grid


def _scale(values: np.ndarray) -> float:
    return float(np.nanmax(np.abs(values))) or 1.0


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_the_brdf_map_is_the_estimate_at_the_chosen_angles(name: str) -> None:
    estimator = ESTIMATORS[name]
    rows = np.array([0, 5, GRID.n - 1])
    pixel_map = estimator.pixel_map("brdf", rows)
    assert isinstance(pixel_map, PixelMap) and pixel_map.k == 3
    expected = np.asarray(estimator.estimation(V32.astype(np.float64)).brdf)[:, rows]
    got = pixel_map.rows(V32)
    assert got.dtype == np.float32 and got.shape == (7, 3)
    assert_allclose(got, expected, atol=FLOAT32 * _scale(expected), equal_nan=True)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_columns_are_the_rows_transposed(name: str) -> None:
    estimator = ESTIMATORS[name]
    for map_name in estimator.maps:
        pixel_map = estimator.pixel_map(map_name)
        out = np.empty((pixel_map.k, V32.shape[0]), dtype=np.float32)
        pixel_map.columns(np.ascontiguousarray(V32.T), out)
        rows = pixel_map.rows(V32)
        assert_allclose(out.T, rows, atol=FLOAT32 * _scale(rows), equal_nan=True)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_relighting_is_the_new_system_rows_times_the_estimate(name: str) -> None:
    estimator = ESTIMATORS[name]
    brdf = np.asarray(estimator.estimation(V32.astype(np.float64)).brdf)
    expected = relight_brdf(brdf, H_NEW)
    relit = estimator.relighting(H_NEW).rows(V32)
    assert relit.shape == (7, 2)
    assert_allclose(relit, expected, atol=FLOAT32 * _scale(expected), equal_nan=True)
    with pytest.raises(ShapeError, match="one column per grid angle"):
        estimator.relighting(H_NEW[:, :-1])


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_every_layer_is_one_number_per_pixel(name: str) -> None:
    estimator = ESTIMATORS[name]
    for layer in estimator.layers:
        pixel_map = estimator.pixel_map(layer)
        assert pixel_map.names == (layer,)
        assert pixel_map.rows(V32).shape == (7, 1)
        assert pixel_map.full_scale is None or pixel_map.full_scale > 0


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_a_map_the_kind_does_not_give_is_refused(name: str) -> None:
    with pytest.raises(InvalidInputError, match="is not given by"):
        ESTIMATORS[name].pixel_map("no such map")


def test_the_maps_of_each_kind() -> None:
    linear, mixture = ESTIMATORS["wiener"], ESTIMATORS["wiener_mixture"]
    coefficients = linear.pixel_map("coefficients", [1, 2])
    assert_allclose(coefficients.rows(V32), V32)
    assert_allclose(coefficients.metadata["W"], linear.W[[1, 2]])
    assert linear.pixel_map("brdf").linear and not mixture.pixel_map("brdf").linear
    weights = mixture.pixel_map("weights").rows(V32)
    assert_allclose(weights.sum(axis=1), 1.0, rtol=FLOAT32)
    classes = mixture.pixel_map("class").rows(V32).ravel()
    assert_allclose(classes, np.argmax(weights, axis=1))
    fit = ESTIMATORS["auto"].pixel_map("parameters")
    assert fit.names[-3:] == ("family_index", "residual", "converged")
    assert fit.metadata["families"] == ("ward",)


def test_a_linear_relighting_refuses_results_beyond_float32_in_tiles() -> None:
    relighting = ESTIMATORS["wiener"].relighting(H_NEW)
    v = np.full((H.shape[0], 1), 3e38, dtype=np.float32)  # finite; W v is not
    with pytest.raises(OverflowRangeError):
        relighting.columns(v, np.empty((2, 1), dtype=np.float32))
