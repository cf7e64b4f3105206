"""Tests of models.domain and of models.system.system_matrix on both kinds of domain:
light distributions of 3-D lights against closed forms, channel gains, training samples,
and in-plane rigs unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from models import lights as in_plane
from models.directions import DirectionSet, distribution, hemisphere
from models.domain import (
    channel_gains,
    domain_of,
    is_hemisphere,
    light_matrix,
    training_samples,
)
from models.errors import GridError, InvalidInputError, RayOffGridError, ShapeError
from models.grid import AngleGrid
from models.lights import (
    DirectionalLight,
    DistantSource,
    MeasuredDistribution,
    PointLight,
    PointLights,
    PointSource,
    SourceArray,
    hemisphere_rays,
)
from models.reflectance import reflectance_field
from models.sample_sets import sample_set
from models.system import simulate_exact, system_matrix

ROUNDING = 1e-12
"""Relative rounding of sums of a few thousand O(1) float64 terms."""

WHITE = sample_set({"model": "lambert", "ranges": {"rho_d": 1.0}, "count": 1})
"""A perfect diffuser: rho = 1, so its field on the hemisphere is max(0, n . w)."""


def _direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


class TestDomainOf:
    def test_both_kinds(self) -> None:
        grid = domain_of({"angles_deg": [0, 10, 20], "view_deg": 45})
        assert grid == AngleGrid.from_list([0, 10, 20]) and not is_hemisphere(grid)
        dome = domain_of({"directions": {"hemisphere": {"resolution_deg": 10}}})
        assert dome == hemisphere(10) and is_hemisphere(dome)
        explicit = domain_of({"directions": [[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]})
        assert isinstance(explicit, DirectionSet) and explicit.n == 4

    @pytest.mark.parametrize(
        ("definition", "text"),
        [
            ({}, "needs directions"),
            ({"angles_deg": [0, 1], "directions": [[0, 0, 1]]}, "not both"),
            ([1, 2], "mapping"),
            ({"directions": {"hemisphere": {"resolution_deg": 0}}}, "resolution_deg"),
        ],
    )
    def test_bad_definitions(self, definition: object, text: str) -> None:
        with pytest.raises(GridError, match=text):
            domain_of(definition)  # type: ignore[arg-type]

    def test_is_hemisphere_refuses_other_things(self) -> None:
        with pytest.raises(InvalidInputError, match="AngleGrid or a DirectionSet"):
            is_hemisphere([0, 10])  # type: ignore[arg-type]


class TestInPlaneUnchanged:
    RIG = (
        SourceArray(centre_deg=15, distance_cm=10),
        PointSource(1.7, 9.8, anisotropy=1.0),
        DistantSource(60.0, 2.0),
    )

    def test_light_and_system_matrix_are_the_in_plane_ones(self) -> None:
        # the same arithmetic as before the domain existed (the contract: in-plane answers
        # bit for bit), so equality is exact here
        grid = AngleGrid.from_range(0, 89, 1)
        L = in_plane.light_matrix(list(self.RIG), grid)
        assert_array_equal(light_matrix(self.RIG, grid), L)
        assert_array_equal(system_matrix(self.RIG, grid, 2.5), 2.5 * L)

    def test_kinds_of_the_other_rig_are_refused(self) -> None:
        grid = AngleGrid.from_range(0, 89, 1)
        with pytest.raises(InvalidInputError, match="illumination 1: a DirectionalLight"):
            light_matrix([DistantSource(10.0), DirectionalLight((0, 0, 1))], grid)
        with pytest.raises(InvalidInputError, match="point_cm is for hemisphere rigs"):
            light_matrix(self.RIG, grid, point_cm=(0, 0, 0))
        with pytest.raises(InvalidInputError, match="illumination 0: a DistantSource"):
            light_matrix([DistantSource(10.0)], hemisphere(10))


class TestHemisphereLightMatrix:
    def test_directional_light_on_a_domain_direction_is_one_weight(self) -> None:
        domain = hemisphere(10)
        for j in (0, 7, 100, domain.n - 1):
            L = light_matrix([DirectionalLight(tuple(domain.vectors[j]), 2.5)], domain)
            expected = np.zeros(domain.n)
            expected[j] = 2.5
            assert_allclose(L[0], expected, rtol=ROUNDING, atol=ROUNDING)

    def test_led_on_its_axis_is_inverse_square(self) -> None:
        # an LED straight above the origin at r cm: all of I / r^2 on the zenith
        domain = hemisphere(5)
        for r in (0.3, 10.0, 40.0):
            L = light_matrix([PointLight((0.0, 0.0, r), mu=1.0, intensity=3.0)], domain)
            assert_allclose(L[0, 0], 3.0 / r**2, rtol=ROUNDING)
            assert_allclose(L[0, 1:], 0.0, atol=ROUNDING / r**2)

    def test_points_add_up(self) -> None:
        domain = hemisphere(5)
        a = PointLight((3.0, 1.0, 20.0), mu=1.0)
        b = PointLight((-2.0, 4.0, 15.0), axis=(0, 0, -1), mu=2.0, intensity=2.0)
        L = light_matrix([a, b, PointLights((a, b))], domain, point_cm=(1.0, -1.0, 0.0))
        assert_allclose(L[2], L[0] + L[1], rtol=ROUNDING, atol=1e-18)

    @settings(max_examples=40, deadline=None)
    @given(
        st.lists(
            st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(1, 40), st.floats(0, 3)),
            min_size=1,
            max_size=6,
        ),
        st.floats(-6.5, 6.5),
        st.floats(-6.5, 6.5),
    )
    def test_l_sums_to_the_irradiance_of_the_rays(
        self, leds: list[tuple[float, float, float, float]], px: float, py: float
    ) -> None:
        domain = hemisphere(10)
        light = PointLights(tuple(PointLight((x, y, z), mu=mu) for x, y, z, mu in leds))
        point = (px, py, 0.0)
        l_i = light_matrix([light], domain, point_cm=point)[0]
        E = hemisphere_rays(light, point).E
        assert np.all(l_i >= 0.0)
        assert_allclose(l_i.sum(), E.sum(), rtol=ROUNDING, atol=1e-300)

    @pytest.mark.parametrize("resolution", [3.0, 10.0, 30.0])
    def test_white_diffuser_sees_e_cos_theta_within_the_domains_resolution(
        self, resolution: float
    ) -> None:
        # v = s sum_k l_k max(0, w_k . z) for directional lights of irradiance E at polar
        # angle theta: s E cos(theta) times t in [cos r, 1], r the circumradius of the
        # domain's triangle the ray crosses (models.directions.direction_weights); on the
        # ring domains r <= the resolution
        domain = hemisphere(resolution)
        rng = np.random.default_rng(3)
        elevation = rng.uniform(0.0, 90.0, 200)
        azimuth = rng.uniform(0.0, 360.0, 200)
        E = rng.uniform(0.1, 5.0, 200)
        rig = [
            DirectionalLight(tuple(_direction(e, a)), float(i))
            for e, a, i in zip(elevation, azimuth, E, strict=True)
        ]
        s = 1.7
        f = training_samples(WHITE, domain)[0]
        assert_allclose(f, np.maximum(domain.vectors[:, 2], 0.0), rtol=ROUNDING)
        v = system_matrix(rig, domain, s) @ f
        exact = s * E * np.sin(np.radians(elevation))
        ratio = v / exact
        assert np.all(ratio <= 1.0 + ROUNDING)
        assert np.all(ratio >= math.cos(math.radians(resolution)) - ROUNDING)
        if resolution == 3.0:
            assert np.max(np.abs(v - exact)) <= s * E.max() * 7e-4  # 1 - t <= 6.5e-4 at 3 deg

    def test_measured_on_the_domain(self) -> None:
        domain = hemisphere(30)
        values = np.linspace(0.0, 1.0, domain.n)
        assert_allclose(light_matrix([MeasuredDistribution(tuple(values))], domain)[0], values)
        with pytest.raises(ShapeError, match=r"illumination 0: measured.*29 directions"):
            light_matrix([MeasuredDistribution((1.0, 2.0))], domain)

    def test_ray_outside_the_domain_is_an_error_not_dropped(self) -> None:
        # a domain of the upper cap only: a light at 10 degrees elevation passes outside
        cap = DirectionSet.from_vectors(
            [[0, 0, 1], [0.5, 0, 0.866], [-0.5, 0, 0.866], [0, 0.5, 0.866], [0, -0.5, 0.866]]
        )
        with pytest.raises(RayOffGridError, match=r"illumination 1: .*outside the domain"):
            light_matrix([DirectionalLight((0, 0, 1)), DirectionalLight((1.0, 0, 0.18))], cap)
        with pytest.raises(RayOffGridError, match="illumination 0: point light 0"):
            light_matrix([PointLight((0, 0, 2))], hemisphere(10), point_cm=(1, 1, 3))

    @pytest.mark.parametrize(
        ("kwargs", "error", "text"),
        [
            ({"illuminations": []}, InvalidInputError, "at least one"),
            ({"illuminations": DirectionalLight((0, 0, 1))}, InvalidInputError, "sequence"),
            ({"point_cm": (0.0, 0.0)}, ShapeError, "point_cm"),
            ({"point_cm": [(0.0, 0.0, 0.0)] * 2}, ShapeError, "one point"),
            ({"point_cm": (0.0, math.nan, 0.0)}, InvalidInputError, "NaN"),
        ],
    )
    def test_bad_input(self, kwargs: dict, error: type, text: str) -> None:
        args = {"illuminations": [PointLight((0, 0, 3))], **kwargs}
        with pytest.raises(error, match=text):
            light_matrix(args.pop("illuminations"), hemisphere(30), **args)


class TestChannelGains:
    def test_scalar_rigs_have_none(self) -> None:
        assert channel_gains([DirectionalLight((0, 0, 1)), PointLight((0, 0, 1))]) is None
        assert channel_gains([DistantSource(10.0)]) is None

    def test_one_colour_points_give_exact_per_channel_distributions(self) -> None:
        # l_c = gains_c l: the light matrix with the mean intensity, times the gain
        domain = hemisphere(10)
        colour = (3.0, 1.5, 0.0)
        led = PointLights(
            (
                PointLight((2.0, 0.0, 10.0), mu=1.0, intensity=colour),
                PointLight((-3.0, 1.0, 12.0), mu=1.0, intensity=tuple(2 * c for c in colour)),
            )
        )
        rig = [led, DirectionalLight((0, 1, 1), 2.0)]
        gains = channel_gains(rig)
        assert_allclose(gains, [[2.0, 1.0, 0.0], [1.0, 1.0, 1.0]], rtol=ROUNDING)
        rays = hemisphere_rays(led)
        per_channel = distribution(domain, rays.w, rays.E[:, None] * rays.colour)
        L = light_matrix(rig, domain)
        assert_allclose(per_channel, L[0][:, None] * gains[0], rtol=ROUNDING, atol=1e-18)

    def test_mean_intensity_builds_h(self) -> None:
        domain = hemisphere(30)
        L = light_matrix([DirectionalLight((0, 0, 1), (1.0, 2.0, 6.0))], domain)
        assert_allclose(L[0, 0], 3.0, rtol=ROUNDING)

    def test_channel_counts_that_disagree_are_refused(self) -> None:
        rig = [DirectionalLight((0, 0, 1), (1, 1, 1)), DirectionalLight((1, 0, 1), (1, 1))]
        text = r"3 \(illumination 0\), 2 \(illumination 1\)"
        with pytest.raises(InvalidInputError, match=text):
            channel_gains(rig)


class TestTrainingSamples:
    def test_both_kinds(self) -> None:
        ward = {"rho_d": [0.3], "rho_s": [0.2], "alpha": [0.2]}
        s = sample_set({"model": "ward", "parameters": ward})
        grid = AngleGrid.from_range(0, 80, 10)
        assert_allclose(training_samples(s, grid, view_deg=45.0), s.brdfs(grid, 45.0))
        domain = hemisphere(10)
        camera = (0.0, 0.6, 0.8)
        assert_allclose(
            training_samples(s, domain, camera=camera), s.fields(domain.vectors, None, camera)
        )

    def test_normals_of_the_set_are_used(self) -> None:
        s = sample_set({"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 3,
                        "normals": {"max_tilt_deg": 30.0, "count": 4}})  # fmt: skip
        assert training_samples(s, hemisphere(30)).shape == (12, 29)

    def test_explicit_vectors_are_fields_on_the_domain(self) -> None:
        domain = hemisphere(30)
        values = np.random.default_rng(0).uniform(size=(3, domain.n))
        assert_allclose(training_samples(sample_set({"brdfs": values.tolist()}), domain), values)
        with pytest.raises(ShapeError, match="n = 29 directions"):
            training_samples(sample_set({"brdfs": [[1.0, 2.0]]}), domain)

    def test_misplaced_camera_arguments(self) -> None:
        grid = AngleGrid.from_range(0, 80, 10)
        with pytest.raises(InvalidInputError, match="need its view_deg"):
            training_samples(WHITE, grid)
        with pytest.raises(InvalidInputError, match="camera is for hemisphere rigs"):
            training_samples(WHITE, grid, view_deg=45.0, camera=(0, 0.6, 0.8))
        with pytest.raises(InvalidInputError, match="view_deg is for in-plane rigs"):
            training_samples(WHITE, hemisphere(30), view_deg=45.0)


class TestExactSimulation:
    """models.system.simulate_exact on hemisphere rigs: each source along its own ray."""

    def test_led_against_the_closed_form(self) -> None:
        # v = s rho_d I cos(psi)^mu / r^2 max(0, n . w) for a Lambertian surface
        x = np.array([2.0, -1.0, 0.0])
        S = np.array([5.0, 3.0, 30.0])
        led = PointLight(tuple(S), axis=(0.0, 0.0, -1.0), mu=1.5, intensity=900.0)
        n = np.array([0.3, 0.1, math.sqrt(0.9)])
        v = simulate_exact("lambert", {"rho_d": 0.4}, [led], normal=n, position_cm=x,
                           sensitivity=2.0)  # fmt: skip
        d = S - x
        r = np.linalg.norm(d)
        expected = 2.0 * 0.4 * 900.0 * (d[2] / r) ** 1.5 / r**2 * (n @ d / r)
        assert_allclose(v, [expected], rtol=ROUNDING)

    def test_batches_of_materials_and_normals(self) -> None:
        rig = [DirectionalLight((0, 0, 1), 2.0), DirectionalLight((0.6, 0, 0.8))]
        normals = np.array([[0, 0, 1.0], [0.6, 0, 0.8], [-0.6, 0, 0.8]])
        v = simulate_exact("lambert", {"rho_d": np.array([0.5, 0.2, 1.0])}, rig, normal=normals)
        cosine = np.maximum(normals @ np.array([[0, 0, 1.0], [0.6, 0, 0.8]]).T, 0.0)
        assert_allclose(v, np.array([0.5, 0.2, 1.0])[:, None] * cosine * [2.0, 1.0],
                        rtol=ROUNDING)  # fmt: skip

    def test_points_are_the_sum_of_their_leds(self) -> None:
        a, b = PointLight((3.0, 1.0, 20.0), mu=1.0), PointLight((-2.0, 4.0, 15.0), mu=2.0)
        ward = {"rho_d": 0.3, "rho_s": 0.4, "alpha": 0.2}
        both = simulate_exact("ward", ward, [PointLights((a, b))], position_cm=(1, 1, 0))
        each = simulate_exact("ward", ward, [a, b], position_cm=(1, 1, 0))
        assert_allclose(both, [each.sum()], rtol=ROUNDING)

    def test_rays_on_domain_directions_equal_the_binned_model(self) -> None:
        # a ray on a domain direction gets the single weight 1, so H f is exact there
        domain = hemisphere(10)
        rig = [DirectionalLight(tuple(domain.vectors[j]), 1.5) for j in (0, 9, 40, 150)]
        rig.append(MeasuredDistribution(tuple(np.linspace(0.0, 0.1, domain.n))))
        ward = {"rho_d": 0.3, "rho_s": 0.4, "alpha": 0.2}
        camera = (0.0, 0.6, 0.8)
        exact = simulate_exact("ward", ward, rig, grid=domain, camera=camera, sensitivity=3.0)
        f = reflectance_field("ward", domain.vectors, camera=camera, **ward)
        assert_allclose(exact, system_matrix(rig, domain, 3.0) @ f, rtol=ROUNDING)

    def test_binned_converges_to_exact_with_the_resolution(self) -> None:
        # the split over the domain reproduces the field to second order in the spacing
        led = [PointLight((7.0, -4.0, 25.0), mu=1.0, intensity=625.0)]
        ward = {"rho_d": 0.3, "rho_s": 0.2, "alpha": 0.3}
        exact = simulate_exact("ward", ward, led)
        errors = []
        for resolution in (10.0, 5.0, 2.5):
            domain = hemisphere(resolution)
            f = reflectance_field("ward", domain.vectors, **ward)
            binned = float((system_matrix(led, domain) @ f)[0])
            errors.append(abs(binned - exact[0]) / exact[0])
        assert errors[0] < 0.05 and errors[2] < errors[0] / 4

    @pytest.mark.parametrize(
        ("kwargs", "text"),
        [
            ({"view_deg": 45.0}, "view_deg is for in-plane rigs"),
            ({"illuminations": [MeasuredDistribution((1.0, 2.0, 3.0))], "grid": hemisphere(30)},
             "illumination 0: measured distribution has 3"),
            ({"illuminations": [DirectionalLight((0, 0, 1)), DistantSource(10.0)]},
             "illumination 1: a DistantSource lies in the incidence plane"),
            ({"position_cm": (0.0, 0.0, 20.0)}, "not above the point"),
        ],
    )  # fmt: skip
    def test_bad_hemisphere_input(self, kwargs: dict, text: str) -> None:
        args = {"illuminations": [PointLight((0, 0, 10))], **kwargs}
        with pytest.raises(InvalidInputError, match=text):
            simulate_exact("lambert", {"rho_d": 0.5}, args.pop("illuminations"), **args)

    def test_in_plane_rigs_refuse_hemisphere_arguments(self) -> None:
        rig = [SourceArray(centre_deg=30, distance_cm=10)]
        with pytest.raises(InvalidInputError, match="normal apply to hemisphere rigs"):
            simulate_exact("lambert", {"rho_d": 0.5}, rig, 45.0, normal=(0.6, 0, 0.8))
        with pytest.raises(InvalidInputError, match="position_cm apply to hemisphere rigs"):
            simulate_exact("lambert", {"rho_d": 0.5}, rig, 45.0, position_cm=(0, 0, 0))
        with pytest.raises(InvalidInputError, match="needs its view_deg"):
            simulate_exact("lambert", {"rho_d": 0.5}, rig)
