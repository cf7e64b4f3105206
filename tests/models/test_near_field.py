"""Tests of models.near_field: estimators that vary across the image under near LEDs,
against the estimator trained (models.estimators.train) at each pixel's own H(x)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import direction_facets, hemisphere
from models.domain import system_matrix, training_samples
from models.errors import (
    IllConditionedError,
    InvalidInputError,
    RayOffGridError,
    ShapeError,
    UnknownNameError,
)
from models.estimators import train
from models.grid import AngleGrid
from models.lights import DirectionalLight, PointLight, PointLights, hemisphere_rays
from models.near_field import NearFieldEstimator, pixel_points, train_near_field
from models.sample_sets import sample_set

ISSUE_BOUND = 0.01
"""Issue 18 item 3: every pixel's estimate within 1 % of its own trained estimator's."""

OBJECT_CM = 13.0
"""The issue's example: a 13 cm object under LEDs 30-40 cm away."""


def _dome(count: int = 24) -> list:
    """LEDs 30, 35 and 40 cm from the centre on rings at 25, 50 and 75 degrees, mu = 1,
    pointing at the centre; plus one two-LED board and one distant light."""
    rig = []
    for ring, (elevation, distance) in enumerate([(25, 30.0), (50, 35.0), (75, 40.0)]):
        for k in range(count // 3):
            az = math.radians(k * 360.0 / (count // 3) + 22.5 * ring)
            el = math.radians(elevation)
            position = distance * np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            rig.append(PointLight(tuple(position), mu=1.0, intensity=900.0))
    rig.append(PointLights((PointLight((0.5, 3.0, 33.0)), PointLight((-0.5, 3.0, 33.0)))))
    rig.append(DirectionalLight((0.0, -0.6, 0.8), 0.5))
    return rig


@pytest.fixture(scope="module")
def setup() -> tuple:
    domain = hemisphere(10)
    prior = sample_set({"model": "ward", "count": 200, "seed": 2,
                        "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.5],
                                   "alpha": [0.08, 0.4]},
                        "normals": {"max_tilt_deg": 40.0, "count": 6}})  # fmt: skip
    return domain, _dome(), training_samples(prior, domain)


def test_the_rig_is_the_issues_example(setup: tuple) -> None:
    # one LED's irradiance changes by 1.2-3.3x across the image (the issue's figures)
    _, rig, _ = setup
    points = pixel_points((65, 65), OBJECT_CM / 64).reshape(-1, 3)
    ratios = []
    for light in rig[:24]:
        E = hemisphere_rays(light, points).E[:, 0]
        ratios.append(E.max() / E.min())
    assert min(ratios) > 1.15 and max(ratios) < 3.5


@pytest.mark.parametrize(
    ("method", "noise"),
    [("wiener", {"relative": 0.02}), ("wiener_affine", {"relative": 0.02}),
     ("wiener", {"sigma": 1e-4}), ("wiener_affine", {"covariance": np.diag(np.full(26, 1e-8))})],
)  # fmt: skip
def test_every_pixel_within_one_percent_of_its_own_estimator(
    setup: tuple, method: str, noise: dict
) -> None:
    domain, rig, F = setup
    noise = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in noise.items()}
    est = train_near_field(method, rig, domain, F, noise, sensitivity=2.0)
    rng = np.random.default_rng(5)
    image = pixel_points((33, 33), OBJECT_CM / 32)
    corners = image[[0, 0, -1, -1], [0, -1, 0, -1]]
    points = np.vstack((corners, image.reshape(-1, 3)[rng.choice(33 * 33, 8, replace=False)]))
    fields = F[rng.choice(len(F), 12, replace=False)]
    worst = 0.0
    for x in points:
        H = system_matrix(rig, domain, 2.0, point_cm=x)
        v = fields @ H.T
        own = train(method, H, F, noise).estimate(v)
        ours = est.estimate(v, np.tile(x, (len(v), 1)))
        deviation = np.linalg.norm(ours - own, axis=1) / np.linalg.norm(own, axis=1)
        worst = max(worst, float(deviation.max()))
    assert worst <= ISSUE_BOUND


def test_pixels_of_one_call_each_get_their_own_estimator(setup: tuple) -> None:
    # one call over many points gives what one call per point gives
    domain, rig, F = setup
    est = train_near_field("wiener", rig, domain, F, {"relative": 0.02})
    points = pixel_points((4, 5), 3.0).reshape(-1, 3)
    v = np.random.default_rng(0).uniform(0.1, 1.0, (20, len(rig)))
    together = est.estimate(v, points)
    alone = np.vstack([est.estimate(v[i : i + 1], points[i : i + 1]) for i in range(20)])
    assert_allclose(together, alone, rtol=1e-9, atol=1e-12 * np.abs(alone).max())
    assert_allclose(est.estimate(v, points[:, :2]), together, rtol=1e-12)


def test_stored_form_round_trips(setup: tuple) -> None:
    domain, rig, F = setup
    est = train_near_field("wiener_affine", rig, domain, F, {"relative": 0.02}, sensitivity=2.0)
    again = NearFieldEstimator.from_stored(*est.to_stored())
    points = pixel_points((3, 3), 4.0).reshape(-1, 3)
    v = np.random.default_rng(1).uniform(0.1, 1.0, (9, len(rig)))
    assert_allclose(again.estimate(v, points), est.estimate(v, points), rtol=1e-12)
    arrays, metadata = est.to_stored()
    with pytest.raises(InvalidInputError, match="not a stored near-field"):
        NearFieldEstimator.from_stored(arrays, {**metadata, "kind": "linear"})
    with pytest.raises(ShapeError, match="do not fit"):
        NearFieldEstimator.from_stored({"B": arrays["B"][:5], "mu": arrays["mu"]}, metadata)


def test_system_matrix_is_the_pixels(setup: tuple) -> None:
    domain, rig, F = setup
    est = train_near_field("wiener", rig, domain, F, sensitivity=3.0)
    x = (2.0, -5.0, 0.0)
    assert_allclose(est.system_matrix(x), system_matrix(rig, domain, 3.0, point_cm=x))


def test_pixel_points_follow_design_section_5() -> None:
    points = pixel_points((3, 4), 0.25, principal_point_px=(1.0, 2.0))
    assert points.shape == (3, 4, 3)
    assert_allclose(points[0, 0], [-0.25, 0.5, 0.0])  # the top-left pixel: up and left
    assert_allclose(points[2, 3], [0.5, 0.0, 0.0])
    centred = pixel_points((3, 5), 1.0)
    assert_allclose(centred[1, 2], [0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="pixel_size_cm"):
        pixel_points((3, 4), 0.0)
    with pytest.raises(ShapeError, match="H, W >= 1"):
        pixel_points((0, 4), 1.0)


def test_bad_input(setup: tuple) -> None:
    domain, rig, F = setup
    with pytest.raises(UnknownNameError, match="near-field method"):
        train_near_field("inverse", rig, domain, F)
    with pytest.raises(InvalidInputError, match="DirectionSet"):
        train_near_field("wiener", rig, AngleGrid.from_list([0, 10]), F)
    with pytest.raises(ShapeError, match=r"\(N, 224\)"):
        train_near_field("wiener", rig, domain, F[:, :10])
    with pytest.raises(InvalidInputError, match="no signal"):
        train_near_field("wiener", rig, domain, np.zeros((3, domain.n)))
    est = train_near_field("wiener", rig, domain, F, {"relative": 0.02})
    with pytest.raises(ShapeError, match="pixel values"):
        est.estimate(np.ones((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ShapeError, match="points_cm"):
        est.estimate(np.ones((2, len(rig))), np.zeros((3, 3)))
    with pytest.raises(RayOffGridError, match="not above the point"):
        est.estimate(np.ones((1, len(rig))), [[0.0, 0.0, 35.0]])
    with pytest.raises(InvalidInputError, match="NaN"):
        est.estimate(np.full((1, len(rig)), np.nan), [[0.0, 0.0]])


def test_a_pixel_without_independent_signal_is_refused() -> None:
    # two identical lights and no noise: H R H^t is singular everywhere
    domain = hemisphere(30)
    rig = [PointLight((0.0, 0.0, 10.0)), PointLight((0.0, 0.0, 10.0))]
    est = train_near_field("wiener", rig, domain, np.eye(domain.n) + 0.1)
    with pytest.raises(IllConditionedError, match="singular"):
        est.estimate(np.ones((1, 2)), [[0.0, 0.0]])


@pytest.mark.parametrize(
    ("method", "noise"),
    [("wiener", {"relative": 0.02}), ("wiener_affine", {"relative": 0.02}),
     ("wiener_affine", {"sigma": 1e-4})],
)  # fmt: skip
def test_image_tiles_give_the_per_pixel_estimates(setup: tuple, method: str, noise: dict) -> None:
    # single-LED illuminations (and a distant light): most tiles take the planes' path
    domain, rig, F = setup
    rig = rig[:24] + rig[-1:]
    est = train_near_field(method, rig, domain, F, noise, sensitivity=2.0)
    size, p = 20, OBJECT_CM / 19
    points = pixel_points((size, size), p)
    # both branches run: rays that stay in one triangle over a tile, and rays that do not
    corners = points[[0, 0, 4, 4], [0, 4, 0, 4]]
    rays = np.stack([hemisphere_rays(light, corners).w[:, 0] for light in rig[:24]], axis=1)
    vertices = direction_facets(domain, rays.reshape(-1, 3))[0].reshape(4, 24, 3)
    planar = np.all(vertices == vertices[:1], axis=(0, 2))
    assert planar.any() and not planar.all()
    H = system_matrix(rig, domain, 2.0, point_cm=points[7, 3])
    v = np.random.default_rng(3).uniform(0.5, 1.5, (size, size, 1)) * (F[:1] @ H.T)
    image = est.estimate_image(v, p, tile=5)
    pixels = est.estimate(v.reshape(-1, len(rig)), points.reshape(-1, 3))
    scale = np.abs(pixels).max()
    assert_allclose(image.reshape(-1, domain.n), pixels, rtol=1e-7, atol=1e-9 * scale)


def test_image_input_is_checked(setup: tuple) -> None:
    domain, rig, F = setup
    est = train_near_field("wiener", rig, domain, F, {"relative": 0.02})
    with pytest.raises(ShapeError, match="an image must be"):
        est.estimate_image(np.ones((4, len(rig))), 1.0)
    with pytest.raises(InvalidInputError, match="tile"):
        est.estimate_image(np.ones((2, 2, len(rig))), 1.0, tile=1)
