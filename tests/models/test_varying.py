"""Tests of models.estimators.varying: each pixel's own estimator, at every pixel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.directions import hemisphere
from models.domain import system_matrix, training_samples
from models.errors import InvalidInputError
from models.estimators import PixelWindow, estimation_at, estimator_from_stored, train
from models.estimators.maps import operator_map
from models.estimators.varying import VaryingEstimator, vary_across_image
from models.lights import PointLight
from models.near_field import pixel_points, train_near_field
from models.sample_sets import sample_set

OBJECT_CM = 13.0
NOISE = {"relative": 0.02}
TOLERANCE = 0.01


def _rig() -> list[PointLight]:
    """A zenith LED at 35 cm and two rings at 30 and 36 cm (issue 18's example)."""
    rig = [PointLight((0.0, 0.0, 35.0), mu=1.0, intensity=1000.0)]
    for ring, (elevation, distance) in enumerate([(30, 30.0), (60, 36.0)]):
        for k in range(6):
            az, el = math.radians(60 * k + 30 * ring), math.radians(elevation)
            S = distance * np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            rig.append(PointLight(tuple(S), mu=1.0, intensity=1000.0))
    return rig


@pytest.fixture(scope="module")
def setting():
    domain = hemisphere(30.0)
    rig = _rig()
    prior = sample_set({"model": "ward", "count": 60, "seed": 0,
                        "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.3],
                                   "alpha": [0.15, 0.4]},
                        "normals": {"max_tilt_deg": 30.0, "count": 4}})  # fmt: skip
    F = training_samples(prior, domain)
    base = train("wiener", system_matrix(rig, domain), F, NOISE)
    near = train_near_field("wiener", rig, domain, F, NOISE)
    return domain, rig, F, base, near


def _deviations(setting, estimator, shape, pixels) -> tuple[float, float]:
    """The worst |f - f_x| / |f_x| over prior fields at ``pixels`` (row, col) of the kind
    and of the principal point's estimator, f_x the estimate of `models.estimators.train`
    for that pixel's own H(x). Each pixel is estimated in a window of the whole image
    (its values at that pixel, the others' zero), 8 fields a pixel as its channels."""
    domain, rig, F, base, _ = setting
    points = pixel_points(shape, estimator.pixel_size_cm)
    fields = F[np.random.default_rng(5).choice(len(F), 8, replace=False)]
    brdf = estimator.pixel_map("brdf")
    window = PixelWindow(shape, 0, 0, *shape, channels=len(fields))
    v = np.zeros((*shape, len(fields), base.m), np.float32)
    for r, c in pixels:
        v[r, c] = fields @ system_matrix(rig, domain, point_cm=points[r, c]).T
    out = np.empty((domain.n, v.size // base.m), np.float32)
    brdf.at(window).columns(v.reshape(-1, base.m).T, out)
    field = out.reshape(domain.n, *shape, len(fields))
    worst = centre = 0.0
    for r, c in pixels:
        own = train("wiener", system_matrix(rig, domain, point_cm=points[r, c]), F, NOISE)
        f_x = own.estimate(v[r, c].astype(np.float64))
        scale = np.linalg.norm(f_x, axis=1)
        ours = np.linalg.norm(field[:, r, c].T - f_x, axis=1) / scale
        fixed = np.linalg.norm(base.estimate(v[r, c].astype(np.float64)) - f_x, axis=1) / scale
        worst, centre = max(worst, float(ours.max())), max(centre, float(fixed.max()))
    return worst, centre


def _pixels(shape, count=20):
    rows, cols = shape
    rng = np.random.default_rng(1)
    corners = [(0, 0), (0, cols - 1), (rows - 1, 0), (rows - 1, cols - 1)]
    return corners + [tuple(rng.integers(0, (rows, cols))) for _ in range(count)]


class TestAgainstEachPixelsOwnEstimator:
    def test_the_irradiance_changes_as_the_issue_says(self, setting):
        near = setting[4]
        d = near.row_sums(pixel_points((24, 24), OBJECT_CM / 23).reshape(-1, 3))
        ratio = d.max(axis=0) / d.min(axis=0)
        assert ratio.min() > 1.05 and ratio.max() > 2.5

    def test_within_one_percent_where_the_centre_estimator_is_not(self, setting):
        # 40 x 40 px: windows of more than one of the kind's blocks of rows
        shape = (40, 40)
        estimator = vary_across_image(setting[3], setting[4], OBJECT_CM / 39)
        worst, centre = _deviations(setting, estimator, shape, _pixels(shape))
        assert centre > 5 * TOLERANCE  # a fixed estimator is not good enough here
        assert worst <= TOLERANCE

    def test_a_window_of_a_pyramid_level_is_its_pixels_own(self, setting):
        # a level of step 2 from (1, 2): its pixel (i, j) is the full-resolution point
        # between pixels ((1 + i) 2, (2 + j) 2) and the next ones
        _, _, _, base, near = setting
        shape, step = (30, 40), 2
        estimator = vary_across_image(base, near, OBJECT_CM / 39, (17.0, 12.5))
        window = PixelWindow(shape, 1, 2, 5, 7, step=step, channels=2)
        v = np.random.default_rng(3).uniform(0.0, 1e-2, (5 * 7 * 2, base.m)).astype(np.float32)
        field = estimator.pixel_map("brdf").at(window).rows(v)
        centres = np.repeat(window.pixel_centres(), 2, axis=0)  # (col, row)
        p = estimator.pixel_size_cm
        points = np.column_stack(((centres[:, 0] - 17.0) * p, (12.5 - centres[:, 1]) * p))
        expected = near.estimate(v.astype(np.float64), points)
        np.testing.assert_allclose(field, expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())

    def test_a_scattered_sample_is_its_pixels_own(self, setting):
        _, _, _, base, near = setting
        estimator = vary_across_image(base, near, OBJECT_CM / 39)
        centres = np.array([[0.0, 0.0], [39.0, 12.0], [17.5, 30.0]])  # (col, row)
        window = PixelWindow.scattered((40, 40), centres, channels=2)
        v = np.random.default_rng(6).uniform(0.0, 1e-2, (6, base.m)).astype(np.float32)
        field = estimator.pixel_map("brdf").at(window).rows(v)
        p = estimator.pixel_size_cm
        points = np.repeat(np.column_stack(((centres[:, 0] - 19.5) * p,
                                            (19.5 - centres[:, 1]) * p)), 2, axis=0)  # fmt: skip
        expected = near.estimate(v.astype(np.float64), points)
        np.testing.assert_allclose(field, expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())

    def test_a_strided_buffer_is_written(self, setting):
        _, _, _, base, near = setting
        estimator = vary_across_image(base, near, OBJECT_CM / 9)
        window = PixelWindow((10, 10), 3, 4, 2, 3)
        v = np.random.default_rng(4).uniform(0.0, 1e-2, (base.m, 6)).astype(np.float32)
        pm = estimator.pixel_map("brdf").at(window)
        dense = np.zeros((base.n, 6), np.float32)
        pm.columns(v, dense)
        strided = np.zeros((base.n, 12), np.float32)[:, ::2]
        pm.columns(v, strided)
        np.testing.assert_array_equal(strided, dense)
        assert np.abs(dense).max() > 0

    def test_a_fixed_estimator_misses_the_corners(self, setting):
        # the principal point's estimator is not good enough off centre: what this kind is for
        domain, rig, F, base, _ = setting
        corner = pixel_points((24, 24), OBJECT_CM / 23)[0, 0]
        H = system_matrix(rig, domain, point_cm=corner)
        v = F[:8] @ H.T
        own = train("wiener", H, F, NOISE).estimate(v)
        deviation = np.linalg.norm(base.estimate(v) - own, axis=1) / np.linalg.norm(own, axis=1)
        assert deviation.max() > 5 * TOLERANCE


class TestInterface:
    def test_without_a_position_it_is_the_principal_points(self, setting):
        base, near = setting[3], setting[4]
        estimator = vary_across_image(base, near, 0.5)
        v = np.random.default_rng(0).uniform(0.0, 1.0, (3, base.m))
        np.testing.assert_allclose(estimator.estimation(v).brdf, base.estimation(v).brdf)
        assert estimator.kind == "near_field" and estimator.maps == ("brdf", "error_std")

    def test_relighting_at_a_window_is_the_relit_field(self, setting):
        domain, _, _, base, near = setting
        estimator = vary_across_image(base, near, OBJECT_CM / 9)
        shape = (10, 10)
        window = PixelWindow(shape, 2, 0, 3, 10, channels=1)
        v = np.random.default_rng(2).uniform(0.0, 1e-2, (30, base.m)).astype(np.float32)
        H_new = system_matrix([PointLight((0.0, 20.0, 30.0))], domain)
        relit = estimator.relighting(H_new).at(window).rows(v)
        field = estimator.pixel_map("brdf").at(window).rows(v)
        np.testing.assert_allclose(relit[:, 0], field.astype(np.float64) @ H_new[0], rtol=1e-4,
                                   atol=1e-6 * np.abs(relit).max())  # fmt: skip

    def test_maps_that_do_not_vary_are_themselves_at_a_window(self):
        pm = operator_map(("a",), np.ones((1, 2)))
        assert pm.at(PixelWindow((3, 3), 0, 0, 3, 3)) is pm

    def test_stored_round_trip(self, setting):
        estimator = vary_across_image(setting[3], setting[4], 0.25, (3.0, 4.0))
        again = estimator_from_stored(*estimator.to_stored())
        assert isinstance(again, VaryingEstimator)
        assert again.pixel_size_cm == 0.25 and again.principal_point_px == (3.0, 4.0)
        np.testing.assert_array_equal(again.near.B, estimator.near.B)
        np.testing.assert_array_equal(again.W, estimator.W)

    def test_mismatched_parts_are_refused(self, setting):
        domain, rig, F, base, _ = setting
        other = train_near_field("wiener_affine", rig, domain, F, NOISE)
        with pytest.raises(InvalidInputError, match="does not match"):
            vary_across_image(base, other, 0.5)


class TestErrorStd:
    """``error_std``: the principal point's without a position, each pixel's own at a
    window, as `models.estimators.train` at that pixel's H(x) gives it."""

    def test_without_a_position_it_is_the_principal_points(self, setting):
        base, near = setting[3], setting[4]
        estimator = vary_across_image(base, near, 0.5)
        v = np.random.default_rng(0).uniform(0.0, 1.0, (3, base.m))
        result = estimator.estimation(v, include=frozenset({"error_std"}))
        np.testing.assert_allclose(result.brdf, base.estimation(v).brdf)
        np.testing.assert_array_equal(result["error_std"], np.tile(base.error_std, (3, 1)))
        assert estimator.answer_values(frozenset({"error_std"})) == 2 * base.n
        assert "error_std" not in estimator.estimation(v)

    @pytest.mark.parametrize("scattered", [False, True])
    def test_at_a_window_it_is_each_pixels_own(self, setting, scattered):
        domain, rig, F, base, near = setting
        shape = (9, 9)
        estimator = vary_across_image(base, near, OBJECT_CM / (shape[1] - 1))
        points = pixel_points(shape, estimator.pixel_size_cm)
        probes = [(0, 0), (8, 8), (0, 8), (4, 4)]  # (row, col)
        if scattered:
            window = PixelWindow.scattered(shape, [(c, r) for r, c in probes], channels=2)
        else:
            window = PixelWindow(shape, 0, 0, *shape, channels=2)
        count = len(probes) if scattered else shape[0] * shape[1]
        v = np.full((count * 2, base.m), 1e-3, np.float32)
        result = estimation_at(estimator, v, window, include=frozenset({"error_std"}))
        std = np.asarray(result["error_std"]).reshape(-1, 2, domain.n)
        worst = 0.0
        for k, (r, c) in enumerate(probes):
            here = std[k] if scattered else std[r * shape[1] + c]
            own = train("wiener", system_matrix(rig, domain, point_cm=points[r, c]), F, NOISE)
            # float32 answers of a float64 computation
            np.testing.assert_allclose(here, np.tile(own.error_std, (2, 1)), rtol=1e-6,
                                       atol=1e-6 * own.error_std.max())  # fmt: skip
            worst = max(worst, float(np.abs(base.error_std - own.error_std).max()))
        # the principal point's error std is not a corner's
        assert worst > 0.05 * float(base.error_std.max())
