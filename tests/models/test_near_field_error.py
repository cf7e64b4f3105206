"""Tests of models.near_field_error: each point's posterior error, against estimators
trained at that point (`models.estimators.train` on its own H(x))."""

from __future__ import annotations

import numpy as np
import pytest

from models.directions import hemisphere
from models.domain import system_matrix, training_samples
from models.errors import ShapeError
from models.estimators import train
from models.lights import DirectionalLight, PointLights
from models.near_field import train_near_field
from models.near_field_error import near_field_error_std
from models.sample_sets import sample_set
from tests.models.test_varying import _rig

NOISE = {"relative": 0.02}
#: float64 both ways; they differ by the prior factor's truncation (1e-12 of S's top
#: eigenvalue) and the rounding of two different solves of a ~1e6-conditioned system
RTOL = 1e-6
#: Corners of a 13 cm object and a point inside
POINTS = np.array([[-6.5, -6.5, 0.0], [6.5, 6.5, 0.0], [-6.5, 6.5, 0.0], [2.0, -1.0, 0.0]])


@pytest.fixture(scope="module")
def prior():
    domain = hemisphere(30.0)
    samples = sample_set({"model": "ward", "count": 60, "seed": 0,
                          "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.3],
                                     "alpha": [0.15, 0.4]},
                          "normals": {"max_tilt_deg": 30.0, "count": 4}})  # fmt: skip
    return domain, training_samples(samples, domain)


def _trained(method, rig, domain, F, noise, point):
    return train(method, system_matrix(rig, domain, point_cm=point), F, noise).error_std


@pytest.mark.parametrize("method", ["wiener", "wiener_affine"])
@pytest.mark.parametrize("noise", [NOISE, {"sigma": 0.5}])
def test_it_is_the_error_std_of_the_estimator_trained_at_each_point(prior, method, noise):
    domain, F = prior
    rig = _rig()
    near = train_near_field(method, rig, domain, F, noise)
    ours = near_field_error_std(near, POINTS)
    assert ours.shape == (len(POINTS), domain.n)
    for point, std in zip(POINTS, ours, strict=True):
        own = _trained(method, rig, domain, F, noise, point)
        np.testing.assert_allclose(std, own, rtol=RTOL, atol=RTOL * own.max())
    # the principal point's error std is not any corner's: the point matters
    centre = train(method, system_matrix(rig, domain), F, noise).error_std
    np.testing.assert_allclose(near_field_error_std(near, [[0.0, 0.0]])[0], centre, rtol=RTOL,
                               atol=RTOL * centre.max())  # fmt: skip
    assert np.max(np.abs(ours[0] - centre) / centre.max()) > 0.05


def test_several_leds_an_illumination_and_a_directional_light(prior):
    domain, F = prior
    leds = _rig()
    rig = [PointLights(tuple(leds[1:4])), leds[0], DirectionalLight((0.3, 0.1, 0.95)),
           PointLights(tuple(leds[4:7]))]  # fmt: skip
    near = train_near_field("wiener", rig, domain, F, NOISE)
    ours = near_field_error_std(near, POINTS[:2, :2])
    for point, std in zip(POINTS[:2], ours, strict=True):
        own = _trained("wiener", rig, domain, F, NOISE, point)
        np.testing.assert_allclose(std, own, rtol=RTOL, atol=RTOL * own.max())


def test_more_points_than_a_block(prior):
    domain, F = prior
    rig = _rig()
    near = train_near_field("wiener", rig, domain, F, NOISE)
    points = np.random.default_rng(3).uniform(-6.5, 6.5, (70, 2))
    ours = near_field_error_std(near, points)
    own = _trained("wiener", rig, domain, F, NOISE, (*points[-1], 0.0))
    np.testing.assert_allclose(ours[-1], own, rtol=RTOL, atol=RTOL * own.max())
    np.testing.assert_allclose(ours[:33], near_field_error_std(near, points[:33]), rtol=1e-12)


def test_bad_points_are_refused(prior):
    domain, F = prior
    near = train_near_field("wiener", _rig(), domain, F, NOISE)
    with pytest.raises(ShapeError, match="points_cm"):
        near_field_error_std(near, np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"finite|NaN"):
        near_field_error_std(near, [[np.nan, 0.0]])
