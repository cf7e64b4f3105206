"""Tests of models.lights.hemisphere: directional lights and point LEDs in 3-D, their
rays at a surface point, and their rig JSON form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.errors import InvalidInputError, NonFiniteError, RayOffGridError, ShapeError
from models.lights import (
    DirectionalLight,
    DistantSource,
    PointLight,
    PointLights,
    directional_from_angles,
    hemisphere_rays,
    illumination_from_spec,
    illumination_to_spec,
)

ROUNDING = 1e-13
"""Relative rounding of a few float64 products, square roots and powers of O(1) values."""


class TestDirectionalLight:
    def test_one_ray_of_its_intensity_everywhere(self) -> None:
        light = DirectionalLight((1.0, 2.0, 2.0), 3.0)
        rays = hemisphere_rays(light, [[0.0, 0.0, 0.0], [5.0, -3.0, 0.0]])
        assert rays.w.shape == (2, 1, 3) and rays.E.shape == (2, 1)
        assert_allclose(rays.w[:, 0], [[1 / 3, 2 / 3, 2 / 3]] * 2, rtol=ROUNDING)
        assert_allclose(rays.E, 3.0)  # no cosine on hemisphere rigs

    def test_unit_direction_kept_bit_for_bit(self) -> None:
        w = (0.6, 0.0, 0.8)
        assert DirectionalLight(w).direction == w

    def test_horizon_is_allowed_and_rounding_snapped(self) -> None:
        assert DirectionalLight((1.0, 0.0, -1e-17)).direction == (1.0, 0.0, 0.0)

    @pytest.mark.parametrize(
        ("kwargs", "error", "text"),
        [
            ({"direction": (0, 0, 0)}, InvalidInputError, "zero vector"),
            ({"direction": (0, 1, -0.1)}, InvalidInputError, "below the horizon"),
            ({"direction": (0, 1)}, ShapeError, "3 numbers"),
            ({"direction": (0, math.nan, 1)}, NonFiniteError, "finite"),
            ({"direction": "up"}, InvalidInputError, "must be"),
            ({"direction": (0, 0, 1), "intensity": -1.0}, InvalidInputError, ">= 0"),
            ({"direction": (0, 0, 1), "intensity": (1.0, -0.1, 1.0)}, InvalidInputError, ">= 0"),
            ({"direction": (0, 0, 1), "intensity": (0.0, 0.0, 0.0)}, InvalidInputError, "zero"),
            ({"direction": (0, 0, 1), "intensity": ()}, InvalidInputError, "per channel"),
            ({"direction": (0, 0, 1), "intensity": True}, InvalidInputError, "number"),
        ],
    )
    def test_bad_input_is_a_domain_error(self, kwargs: dict, error: type, text: str) -> None:
        with pytest.raises(error, match=text):
            DirectionalLight(**kwargs)


class TestDirectionalFromAngles:
    @pytest.mark.parametrize(("azimuth", "elevation"), [(0, 0), (90, 45), (-30, 10), (400, 89)])
    def test_frame(self, azimuth: float, elevation: float) -> None:
        # the azimuth from +x towards +y, the elevation above z = 0
        w = np.array(directional_from_angles(azimuth, elevation, 2.0).direction)
        assert_allclose(np.degrees(np.arcsin(w[2])), elevation, atol=1e-12)
        assert_allclose(np.degrees(np.arctan2(w[1], w[0])) % 360, azimuth % 360, atol=1e-12)
        assert directional_from_angles(azimuth, elevation, 2.0).intensity == 2.0

    @pytest.mark.parametrize(("azimuth", "elevation"), [(0, -1), (0, 91), (math.nan, 10)])
    def test_bad_angles(self, azimuth: float, elevation: float) -> None:
        with pytest.raises(InvalidInputError):
            directional_from_angles(azimuth, elevation)


class TestPointLight:
    @pytest.mark.parametrize("mu", [0.0, 1.0, 3.5])
    @pytest.mark.parametrize("r", [0.5, 10.0, 35.0])
    def test_on_axis_irradiance_is_inverse_square(self, mu: float, r: float) -> None:
        # the pixel at x = (2, -1, 0) with the LED at r along a tilted unit direction
        x = np.array([2.0, -1.0, 0.0])
        u = np.array([0.3, -0.4, math.sqrt(0.75)])
        led = PointLight(tuple(x + r * u), axis=tuple(-u), mu=mu, intensity=7.0)
        rays = hemisphere_rays(led, x)
        assert_allclose(rays.E, [7.0 / r**2], rtol=ROUNDING)
        assert_allclose(rays.w, [u], rtol=ROUNDING, atol=ROUNDING)

    def test_default_axis_points_at_the_origin(self) -> None:
        led = PointLight((3.0, 4.0, 12.0), mu=2.0, intensity=13.0**2)
        assert_allclose(led.resolved_axis(), np.array([-3.0, -4.0, -12.0]) / 13.0, rtol=ROUNDING)
        assert_allclose(hemisphere_rays(led).E, [1.0], rtol=ROUNDING)

    @pytest.mark.parametrize("mu", [0.5, 1.0, 2.0, 6.0])
    def test_off_axis_irradiance_falls_as_cos_psi_to_the_mu(self, mu: float) -> None:
        S = np.array([1.0, 2.0, 30.0])
        points = np.array([[0.0, 0.0, 0.0], [6.5, 0.0, 0.0], [-6.5, 6.5, 0.0], [4.0, -3.0, 0.0]])
        down = (0.0, 0.0, -1.0)
        E_mu = hemisphere_rays(PointLight(tuple(S), axis=down, mu=mu), points).E[:, 0]
        E_0 = hemisphere_rays(PointLight(tuple(S), axis=down, mu=0.0), points).E[:, 0]
        d = points - S
        cos_psi = -d[:, 2] / np.linalg.norm(d, axis=1)
        assert_allclose(E_0, 1.0 / np.sum(d * d, axis=1), rtol=ROUNDING)
        assert_allclose(E_mu / E_0, cos_psi**mu, rtol=ROUNDING)

    def test_behind_an_anisotropic_led_there_is_no_light(self) -> None:
        up = PointLight((0.0, 0.0, 5.0), axis=(0.0, 0.0, 1.0), mu=1.0)
        assert hemisphere_rays(up).E.tolist() == [0.0]
        iso = PointLight((0.0, 0.0, 5.0), axis=(0.0, 0.0, 1.0), mu=0.0)
        assert_allclose(hemisphere_rays(iso).E, [1.0 / 25.0], rtol=ROUNDING)

    def test_points_broadcast_over_leading_axes(self) -> None:
        led = PointLights((PointLight((0, 0, 10)), PointLight((1, 0, 10))))
        grid = np.zeros((4, 5, 3))
        grid[..., 0] = np.arange(5)
        rays = hemisphere_rays(led, grid)
        assert rays.w.shape == (4, 5, 2, 3) and rays.E.shape == (4, 5, 2)
        assert_allclose(rays.E[0, 1], [1 / 101, 1 / 100], rtol=ROUNDING)

    def test_led_not_above_the_point_is_a_ray_off_the_domain(self) -> None:
        led = PointLight((0.0, 0.0, 1.0))
        with pytest.raises(RayOffGridError, match="not above the point"):
            hemisphere_rays(led, [0.0, 0.0, 1.0])
        with pytest.raises(RayOffGridError, match="not above the point"):
            hemisphere_rays(led, [[0.0, 0.0, 0.0], [3.0, 0.0, 2.0]])

    @pytest.mark.parametrize(
        ("kwargs", "error", "text"),
        [
            ({"position_cm": (0, 0, 0)}, InvalidInputError, "on or below the surface"),
            ({"position_cm": (0, 0, -3)}, InvalidInputError, "on or below the surface"),
            ({"position_cm": (0, 0, 3), "axis": (0, 0, 0)}, InvalidInputError, "zero vector"),
            ({"position_cm": (0, 0, 3), "mu": -1.0}, InvalidInputError, "mu must be >= 0"),
            ({"position_cm": (0, 0, 3), "intensity": -2.0}, InvalidInputError, ">= 0"),
            ({"position_cm": (0, 0, math.inf)}, NonFiniteError, "finite"),
            ({"position_cm": (0, 0, 3, 1)}, ShapeError, "3 numbers"),
        ],
    )
    def test_bad_input_is_a_domain_error(self, kwargs: dict, error: type, text: str) -> None:
        with pytest.raises(error, match=text):
            PointLight(**kwargs)

    def test_bad_points(self) -> None:
        with pytest.raises(InvalidInputError, match="at least one"):
            PointLights(())
        with pytest.raises(InvalidInputError, match="PointLight"):
            PointLights((PointLight((0, 0, 1)), DirectionalLight((0, 0, 1))))
        with pytest.raises(InvalidInputError, match="channel counts"):
            rgb, two = (1, 1, 1), (1, 1)
            PointLights(
                (PointLight((0, 0, 1), intensity=rgb), PointLight((1, 0, 1), intensity=two))
            )
        with pytest.raises(ShapeError, match="point_cm"):
            hemisphere_rays(PointLight((0, 0, 1)), [0.0, 0.0])

    @settings(max_examples=50, deadline=None)
    @given(
        st.floats(-20, 20),
        st.floats(-20, 20),
        st.floats(0.5, 40),
        st.floats(0, 4),
        st.floats(0, 10),
    )
    def test_irradiance_is_the_led_model(
        self, sx: float, sy: float, sz: float, mu: float, intensity: float
    ) -> None:
        # E = I max(0, a . (x - S)/|x - S|)^mu / |x - S|^2, a towards the origin
        x = np.array([1.5, -2.0, 0.0])
        S = np.array([sx, sy, sz])
        E = hemisphere_rays(PointLight((sx, sy, sz), mu=mu, intensity=intensity), x).E[0]
        a = -S / np.linalg.norm(S)
        d = x - S
        r = np.linalg.norm(d)
        expected = intensity * max(0.0, float(a @ d) / r) ** mu / r**2
        assert E >= 0.0
        assert_allclose(E, expected, rtol=1e-12, atol=1e-300)


class TestSpec:
    @pytest.mark.parametrize(
        "spec",
        [
            {"directional": {"direction": [0.0, 0.6, 0.8], "intensity": 2.0}},
            {"directional": {"direction": [0.0, 0.0, 1.0], "intensity": [1.0, 0.5, 0.25]}},
            {"point": {"position_cm": [1.0, 2.0, 30.0], "mu": 1.0, "intensity": 100.0}},
            {
                "point": {
                    "position_cm": [1.0, 2.0, 30.0],
                    "axis": [0.0, 0.0, -1.0],
                    "mu": 0.5,
                    "intensity": [1.0, 2.0, 3.0],
                }
            },
            {
                "points": [
                    {"position_cm": [0.17, 0.0, 10.0], "mu": 1.0, "intensity": 1.0},
                    {"position_cm": [-0.17, 0.0, 10.0], "mu": 1.0, "intensity": 1.0},
                ]
            },
        ],
    )
    def test_round_trip(self, spec: dict) -> None:
        light = illumination_from_spec(spec)
        assert illumination_to_spec(light) == spec
        assert illumination_from_spec(illumination_to_spec(light)) == light

    def test_defaults(self) -> None:
        assert illumination_from_spec({"directional": {"direction": [0, 0, 3]}}) == (
            DirectionalLight((0.0, 0.0, 1.0), 1.0)
        )
        led = illumination_from_spec({"point": {"position_cm": [0, 0, 3]}})
        assert led == PointLight((0.0, 0.0, 3.0), None, 0.0, 1.0)

    def test_in_plane_kinds_unchanged(self) -> None:
        spec = {"distant": {"theta_deg": 30.0, "irradiance": 1.0}}
        assert illumination_from_spec(spec) == DistantSource(30.0)
        assert illumination_to_spec(DistantSource(30.0)) == spec

    @pytest.mark.parametrize(
        ("spec", "text"),
        [
            ({"directional": {}}, "missing \\['direction'\\]"),
            ({"directional": {"direction": [0, 0, 1], "theta": 3}}, "unexpected \\['theta'\\]"),
            ({"point": {"position_cm": [0, 0, 1], "anisotropy": 1}}, "unexpected"),
            ({"point": [0, 0, 1]}, "must be an object"),
            ({"points": {"position_cm": [0, 0, 1]}}, "list of point-light objects"),
            ({"points": []}, "at least one"),
            ({"points": [{"position_cm": [0, 0, 1]}, {"position_cm": [0, 0, -1]}]}, r"points\[1\]"),
            ({"point": {"position_cm": [0, 0, 1], "axis": 3}}, "axis must be \\[x, y, z\\]"),
        ],
    )
    def test_bad_spec_is_a_domain_error(self, spec: dict, text: str) -> None:
        with pytest.raises(InvalidInputError, match=text):
            illumination_from_spec(spec)
