"""Tests of models.reflectance: closed forms, geometry, properties and validation."""

from __future__ import annotations

import itertools
import math
from typing import ClassVar

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.errors import (
    InvalidInputError,
    NonFiniteError,
    ParameterRangeError,
    ShapeError,
    UnknownNameError,
)
from models.grid import AngleGrid
from models.reflectance import (
    BLINN_PHONG,
    COOK_TORRANCE,
    FAMILIES,
    GGX,
    LAMBERT,
    OREN_NAYAR,
    WARD,
    Parameter,
    ReflectanceFamily,
    get_family,
    parameter_combinations,
    sample_brdfs,
)

CLOSED_FORM_RTOL = 1e-12  # closed forms evaluated in float64: rounding only
PROPERTY_RTOL = 1e-9  # properties over random inputs (tan, exp of large arguments)
PROPERTY_ATOL = 1e-12  # lobes that underflow towards 0 on one side
MAX_EXAMPLES = 40

VIEW = math.radians(45.0)
ANGLES = np.radians(np.arange(-85.0, 86.0, 5.0))
TYPICAL = {
    "lambert": {"rho_d": 0.6},
    "ward": {"rho_d": 0.3, "rho_s": 0.2, "alpha": 0.15},
    "cook_torrance": {"rho_d": 0.3, "rho_s": 0.5, "m": 0.3, "f0": 0.04},
    "blinn_phong": {"rho_d": 0.3, "rho_s": 0.2, "shininess": 40.0},
    "oren_nayar": {"rho_d": 0.6, "sigma": 0.4},
    "ggx": {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.2, "f0": 0.04},
}

# Incidence and view angles over the whole open interval (-pi/2, pi/2), a hair inside.
angles = st.floats(-math.radians(89.99), math.radians(89.99))


def _in_range(p: Parameter) -> st.SearchStrategy[float]:
    return st.floats(p.low, p.high, exclude_min=p.low_open, exclude_max=p.high_open)


def _family_params(family: ReflectanceFamily) -> st.SearchStrategy[dict[str, float]]:
    return st.fixed_dictionaries({p.name: _in_range(p) for p in family.parameters})


def _family_and_params() -> st.SearchStrategy[tuple[ReflectanceFamily, dict[str, float]]]:
    return st.sampled_from(list(FAMILIES.values())).flatmap(
        lambda f: st.tuples(st.just(f), _family_params(f))
    )


def _unit(angle: float) -> np.ndarray:
    """The in-plane unit vector (x, z) at a signed angle from +z."""
    return np.array([math.sin(angle), math.cos(angle)])


def _vectors(theta: float, view: float) -> tuple[float, float, float, float]:
    """N.L, N.V, N.h, V.h from explicit vectors: light at theta, camera at -view."""
    N = np.array([0.0, 1.0])
    L = _unit(theta)
    V = _unit(-view)
    h = (L + V) / np.linalg.norm(L + V)
    return float(N @ L), float(N @ V), float(N @ h), float(V @ h)


class TestRegistry:
    def test_families_by_name(self) -> None:
        assert list(FAMILIES) == [
            "lambert", "ward", "cook_torrance", "blinn_phong", "oren_nayar", "ggx",
        ]  # fmt: skip
        for name, family in FAMILIES.items():
            assert family.name == name
            assert get_family(name) is family
            assert get_family(family) is family

    def test_parameter_names(self) -> None:
        assert LAMBERT.parameter_names == ("rho_d",)
        assert WARD.parameter_names == ("rho_d", "rho_s", "alpha")
        assert COOK_TORRANCE.parameter_names == ("rho_d", "rho_s", "m", "f0")
        assert BLINN_PHONG.parameter_names == ("rho_d", "rho_s", "shininess")
        assert OREN_NAYAR.parameter_names == ("rho_d", "sigma")
        assert GGX.parameter_names == ("rho_d", "rho_s", "alpha", "f0")

    @pytest.mark.parametrize("name", ["phong", "Ward", "", None, 3])
    def test_unknown_family(self, name: object) -> None:
        with pytest.raises(UnknownNameError, match=r"unknown reflectance family.*expected one of"):
            get_family(name)  # type: ignore[arg-type]

    def test_unknown_parameter_lookup(self) -> None:
        assert WARD.parameter("alpha").name == "alpha"
        with pytest.raises(UnknownNameError, match=r"'m'.*rho_d, rho_s, alpha"):
            WARD.parameter("m")


class TestParameter:
    def test_closed_range(self) -> None:
        p = Parameter("x", 0.0, 1.0, "test")
        assert p.range_text == "[0, 1]"
        assert p.contains([0.0, 0.5, 1.0]).all()
        assert not p.contains([-1e-12, 1.0 + 1e-12, np.nan]).any()

    def test_open_bounds(self) -> None:
        p = Parameter("x", 0.0, 2.5, "test", low_open=True, high_open=True)
        assert p.range_text == "(0, 2.5)"
        assert_allclose(p.contains([0.0, 1e-300, 2.5]), [False, True, False])

    @pytest.mark.parametrize(("low", "high"), [(1.0, 1.0), (2.0, 1.0), (0.0, math.inf)])
    def test_bad_range(self, low: float, high: float) -> None:
        with pytest.raises(InvalidInputError, match="low < high"):
            Parameter("x", low, high, "test")


class TestLambert:
    def test_constant(self) -> None:
        rho = LAMBERT.evaluate(ANGLES, VIEW, rho_d=0.37)
        assert rho.shape == ANGLES.shape
        assert_allclose(rho, 0.37, rtol=0, atol=0)

    def test_constant_over_views_and_batch(self) -> None:
        rho_d = np.array([0.0, 0.25, 1.0])
        views = np.radians([[-60.0], [0.0], [80.0]])
        rho = LAMBERT.evaluate(ANGLES, views, rho_d=rho_d)
        assert rho.shape == (3, ANGLES.size)
        assert_allclose(rho, np.broadcast_to(rho_d[:, None], rho.shape), rtol=0, atol=0)
        assert rho.flags.writeable


class TestWard:
    @pytest.mark.parametrize("view_deg", [0.0, 30.0, 45.0, 70.0])
    @pytest.mark.parametrize("alpha", [0.01, 0.1, 0.5])
    def test_specular_peak_closed_form(self, view_deg: float, alpha: float) -> None:
        view = math.radians(view_deg)
        rho = WARD.evaluate(np.array([view]), view, rho_d=0.2, rho_s=0.3, alpha=alpha)
        expected = 0.2 + 0.3 / (4 * alpha**2 * math.cos(view))
        assert_allclose(rho, [expected], rtol=CLOSED_FORM_RTOL)

    @pytest.mark.parametrize("theta_deg", [-70.0, -10.0, 0.0, 20.0, 44.0, 60.0, 85.0])
    def test_matches_half_vector_geometry(self, theta_deg: float) -> None:
        """delta (docs/method.md, 'The Ward model') is the half vector's angle, camera at -view."""
        theta = math.radians(theta_deg)
        n_l, n_v, n_h, _ = _vectors(theta, VIEW)
        rho_d, rho_s, alpha = 0.1, 0.4, 0.3
        tan2 = (1 - n_h**2) / n_h**2
        expected = rho_d + rho_s * math.exp(-tan2 / alpha**2) / (
            4 * alpha**2 * math.sqrt(n_l * n_v)
        )
        rho = WARD.evaluate(np.array([theta]), VIEW, rho_d=rho_d, rho_s=rho_s, alpha=alpha)
        assert_allclose(rho, [expected], rtol=CLOSED_FORM_RTOL)

    def test_lobe_is_on_the_mirror_side(self) -> None:
        rho = WARD.evaluate(np.radians([-45.0, 45.0]), VIEW, rho_d=0.0, rho_s=0.5, alpha=0.1)
        assert rho[1] > 1.0
        assert rho[0] < 1e-40  # exp(-tan^2(45 deg) / 0.01) = exp(-100)

    def test_rho_s_zero_is_lambert(self) -> None:
        rho = WARD.evaluate(ANGLES, VIEW, rho_d=0.42, rho_s=0.0, alpha=0.2)
        assert_allclose(rho, 0.42, rtol=0, atol=0)


class TestCookTorrance:
    def test_hand_computed_peak(self) -> None:
        """At theta = view: delta = 0, G = 1, beta = view, so
        rho = rho_d + rho_s F / (4 m^2 cos^2 view), F = f0 + (1 - f0)(1 - cos 45 deg)^5.
        With rho_d = 0.1, rho_s = 0.5, m = 0.5, f0 = 0.04:
        (1 - 0.70710678)^5 = 0.00215549, F = 0.04206927, rho = 0.1 + 0.5 F / 0.5.
        """
        rho = COOK_TORRANCE.evaluate(np.array([VIEW]), VIEW, rho_d=0.1, rho_s=0.5, m=0.5, f0=0.04)
        assert_allclose(rho, [0.14206927312437234], rtol=CLOSED_FORM_RTOL)

    @pytest.mark.parametrize(
        ("theta_deg", "view_deg"), [(85.0, 60.0), (30.0, 45.0), (-20.0, 45.0), (89.0, 89.0)]
    )
    def test_matches_vector_form(self, theta_deg: float, view_deg: float) -> None:
        """Against D, F, G written with the vectors N, L, V, h (G < 1 at the grazing cases)."""
        theta, view = math.radians(theta_deg), math.radians(view_deg)
        n_l, n_v, n_h, v_h = _vectors(theta, view)
        rho_d, rho_s, m, f0 = 0.2, 0.7, 0.4, 0.5
        D = math.exp((n_h**2 - 1) / (n_h**2 * m**2)) / (math.pi * m**2 * n_h**4)
        F = f0 + (1 - f0) * (1 - v_h) ** 5
        G = min(1.0, 2 * n_h * n_v / v_h, 2 * n_h * n_l / v_h)
        expected = rho_d + math.pi * rho_s * D * F * G / (4 * n_l * n_v)
        rho = COOK_TORRANCE.evaluate(np.array([theta]), view, rho_d=rho_d, rho_s=rho_s, m=m, f0=f0)
        assert_allclose(rho, [expected], rtol=1e-10)

    def test_geometric_attenuation_acts_at_grazing_angles(self) -> None:
        _, n_v, n_h, v_h = _vectors(math.radians(85.0), math.radians(60.0))
        n_l = math.cos(math.radians(85.0))
        assert 2 * n_h * n_l / v_h < 1.0  # so the vector-form case above exercises G < 1
        assert n_v > n_l


def _ggx_vector_form(
    theta: float, view: float, rho_d: float, rho_s: float, alpha: float, f0: float
) -> float:
    """GGX written with the vectors N, L, V, h (Walter et al. 2007; Heitz 2014, eq. 99)."""
    n_l, n_v, n_h, v_h = _vectors(theta, view)
    a2 = alpha**2
    D = a2 / (math.pi * (n_h**2 * (a2 - 1) + 1) ** 2)
    F = f0 + (1 - f0) * (1 - v_h) ** 5

    def smith_lambda(cos: float) -> float:
        return (math.sqrt(1 + a2 * (1 - cos**2) / cos**2) - 1) / 2

    G = 1 / (1 + smith_lambda(n_l) + smith_lambda(n_v))
    return rho_d + math.pi * rho_s * D * F * G / (4 * n_l * n_v)


def _albedo_at_normal_incidence(rho: np.ndarray, theta: np.ndarray) -> float:
    """2 int rho(theta) cos(theta) sin(theta) dtheta over [0, pi/2): the directional
    albedo of a BRDF whose light is at the normal (by isotropy rho does not depend on
    the other direction's azimuth; by reciprocity the camera may be at the normal)."""
    return float(np.trapezoid(2.0 * rho * np.cos(theta) * np.sin(theta), theta))


class TestGGX:
    NORMAL_INCIDENCE = np.linspace(0.0, 0.5 * math.pi - 1e-9, 400_001)
    """Outgoing angles of the albedo integrals (a lobe of alpha 0.05 spans ~400 of them)."""
    QUADRATURE_RTOL = 1e-6
    """Trapezoidal quadrature of the albedo integrals on that grid."""

    @pytest.mark.parametrize("view_deg", [0.0, 30.0, 45.0, 70.0, 89.0])
    @pytest.mark.parametrize("alpha", [0.01, 0.1, 0.5, 1.0])
    def test_specular_peak_closed_form(self, view_deg: float, alpha: float) -> None:
        """At theta = view: delta = 0, pi D = 1 / alpha^2, beta = view and
        1 + 2 Lambda(view) = sqrt(1 + alpha^2 tan^2 view)."""
        view = math.radians(view_deg)
        rho = GGX.evaluate(np.array([view]), view, rho_d=0.2, rho_s=0.3, alpha=alpha, f0=0.04)
        F = 0.04 + 0.96 * (1 - math.cos(view)) ** 5
        G = 1 / math.sqrt(1 + alpha**2 * math.tan(view) ** 2)
        expected = 0.2 + 0.3 * F * G / (4 * alpha**2 * math.cos(view) ** 2)
        assert_allclose(rho, [expected], rtol=CLOSED_FORM_RTOL)

    def test_hand_computed_peak(self) -> None:
        """view 45 deg, alpha 0.5, f0 0.04, rho_d 0.1, rho_s 0.5: F = 0.04206927,
        G = 1 / sqrt(1.25) = 0.89442719, rho = 0.1 + 0.5 F G / (4 * 0.25 * 0.5) = 0.1 + F G."""
        rho = GGX.evaluate(np.array([VIEW]), VIEW, rho_d=0.1, rho_s=0.5, alpha=0.5, f0=0.04)
        assert_allclose(rho, [0.13762790178804063], rtol=CLOSED_FORM_RTOL)

    @pytest.mark.parametrize(
        ("theta_deg", "view_deg"),
        [(85.0, 60.0), (30.0, 45.0), (-20.0, 45.0), (89.0, 89.0), (-60.0, -10.0), (0.0, 0.0)],
    )
    @pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
    def test_matches_vector_form(self, theta_deg: float, view_deg: float, alpha: float) -> None:
        theta, view = math.radians(theta_deg), math.radians(view_deg)
        rho = GGX.evaluate(np.array([theta]), view, rho_d=0.2, rho_s=0.7, alpha=alpha, f0=0.5)
        expected = _ggx_vector_form(theta, view, 0.2, 0.7, alpha, 0.5)
        assert_allclose(rho, [expected], rtol=1e-10)

    @pytest.mark.parametrize("alpha", [0.05, 0.1, 0.3, 0.6])
    def test_distribution_energy_at_normal_incidence(self, alpha: float) -> None:
        """Light at the normal, F = 1 (f0 = 1) and the shadowing divided out: the albedo is
        the GGX facet normals' fraction within 45 degrees of the normal (the outgoing
        hemisphere maps onto them), tan^2(45) / (alpha^2 + tan^2(45)) = 1 / (1 + alpha^2)."""
        theta = self.NORMAL_INCIDENCE
        rho = GGX.evaluate(theta, 0.0, rho_d=0.0, rho_s=1.0, alpha=alpha, f0=1.0)
        G = 1 / (1 + (np.sqrt(1 + alpha**2 * np.tan(theta) ** 2) - 1) / 2)
        albedo = _albedo_at_normal_incidence(rho / G, theta)
        assert_allclose(albedo, 1 / (1 + alpha**2), rtol=self.QUADRATURE_RTOL)

    @pytest.mark.parametrize("alpha", [0.05, 0.1, 0.3, 0.6, 1.0])
    def test_energy_at_normal_incidence(self, alpha: float) -> None:
        """With shadowing and Fresnel the albedo of rho_d + rho_s g stays below
        rho_d + rho_s / (1 + alpha^2) <= 1, and shadowing costs little for narrow lobes."""
        theta = self.NORMAL_INCIDENCE
        specular = _albedo_at_normal_incidence(
            GGX.evaluate(theta, 0.0, rho_d=0.0, rho_s=1.0, alpha=alpha, f0=1.0), theta
        )
        assert specular < 1 / (1 + alpha**2)
        if alpha <= 0.1:
            assert specular > 0.99 / (1 + alpha**2)
        both = _albedo_at_normal_incidence(
            GGX.evaluate(theta, 0.0, rho_d=0.4, rho_s=0.6, alpha=alpha, f0=0.04), theta
        )
        diffuse = _albedo_at_normal_incidence(np.full(theta.shape, 0.4), theta)
        assert_allclose(diffuse, 0.4, rtol=self.QUADRATURE_RTOL)
        assert diffuse < both < 0.4 + 0.6 * specular

    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(
        rho_d=_in_range(GGX.parameter("rho_d")),
        rho_s=_in_range(GGX.parameter("rho_s")),
        alpha=_in_range(GGX.parameter("alpha")),
        f0=_in_range(GGX.parameter("f0")),
        theta=angles,
        view=angles,
    )
    def test_vector_form_everywhere(
        self, rho_d: float, rho_s: float, alpha: float, f0: float, theta: float, view: float
    ) -> None:
        rho = GGX.evaluate(np.array([theta]), view, rho_d=rho_d, rho_s=rho_s, alpha=alpha, f0=f0)
        expected = _ggx_vector_form(theta, view, rho_d, rho_s, alpha, f0)
        assert_allclose(rho, [expected], rtol=1e-8, atol=PROPERTY_ATOL)

    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(alpha=_in_range(GGX.parameter("alpha")), view=angles, f0=st.floats(0.0, 0.99))
    def test_fresnel_raises_the_lobe(self, alpha: float, view: float, f0: float) -> None:
        """F grows with f0 wherever the lobe is not zero; F = 1 at f0 = 1."""
        theta = np.radians(np.arange(-85.0, 86.0, 5.0))
        low = GGX.evaluate(theta, view, rho_d=0.0, rho_s=1.0, alpha=alpha, f0=f0)
        high = GGX.evaluate(theta, view, rho_d=0.0, rho_s=1.0, alpha=alpha, f0=f0 + 0.01)
        assert np.all(high >= low)

    def test_lobe_is_on_the_mirror_side(self) -> None:
        rho = GGX.evaluate(np.radians([-45.0, 45.0]), VIEW, rho_d=0.0, rho_s=0.5, alpha=0.1, f0=0.5)
        assert rho[1] > 100 * rho[0]

    def test_rho_s_zero_is_lambert(self) -> None:
        rho = GGX.evaluate(ANGLES, VIEW, rho_d=0.42, rho_s=0.0, alpha=0.2, f0=0.5)
        assert_allclose(rho, 0.42, rtol=0, atol=0)

    def test_sample_set(self) -> None:
        grid = AngleGrid.from_range(0, 89, 1)
        values = {"rho_d": [0.1, 0.5], "rho_s": [0.2], "alpha": [0.1, 0.3], "f0": [0.04, 0.9]}
        rho = sample_brdfs("ggx", grid, 45.0, values)
        assert rho.shape == (8, grid.n)
        one = {"rho_d": 0.5, "rho_s": 0.2, "alpha": 0.3, "f0": 0.9}  # the last combination
        assert_allclose(rho[-1], GGX.evaluate(grid.radians, VIEW, **one), rtol=1e-15)


class TestLobes:
    """The two-term families evaluate through their `Lobe`, whose analytic derivatives
    (in log coordinates for the widths) agree with central differences."""

    TWO_TERM = ("ward", "cook_torrance", "ggx")
    DERIVATIVE_RTOL = 1e-6

    def test_which_families_have_a_lobe(self) -> None:
        assert {name for name, f in FAMILIES.items() if f.lobe is not None} == set(self.TWO_TERM)

    @pytest.mark.parametrize("name", TWO_TERM)
    def test_family_is_its_lobe(self, name: str) -> None:
        family = FAMILIES[name]
        lobe = family.lobe
        assert lobe.shapes == family.parameter_names[2:]
        params = dict(TYPICAL[name])
        g = lobe.value(lobe.geometry(ANGLES, VIEW), lobe.coordinates(params))
        rho = family.evaluate(ANGLES, VIEW, **params)
        assert_allclose(rho, params["rho_d"] + params["rho_s"] * g, rtol=1e-15)

    @pytest.mark.parametrize("name", TWO_TERM)
    def test_derivatives_against_central_differences(self, name: str) -> None:
        lobe = FAMILIES[name].lobe
        theta = np.deg2rad(np.linspace(-80.0, 88.0, 29))
        geometry = lobe.geometry(theta, VIEW)
        rng = np.random.default_rng(3)
        q = np.stack(
            [rng.uniform(math.log(0.05), 0.0, 5) if log else rng.uniform(0.1, 0.9, 5)
             for log in lobe.log]
        )[:, :, None]  # fmt: skip
        g, dg, d2g = lobe.derivatives(geometry, q)
        assert g.shape == (5, theta.size)
        assert dg.shape == (len(lobe.shapes), 5, theta.size)
        assert d2g.shape == (len(lobe.shapes), len(lobe.shapes), 5, theta.size)
        assert_allclose(g, lobe.value(geometry, q), rtol=1e-12)
        step = 1e-5
        for j in range(len(lobe.shapes)):
            up, down = q.copy(), q.copy()
            up[j] += step
            down[j] -= step
            numeric = (lobe.value(geometry, up) - lobe.value(geometry, down)) / (2 * step)
            assert_allclose(dg[j], numeric, atol=self.DERIVATIVE_RTOL * np.abs(dg[j]).max())
            numeric2 = lobe.derivatives(geometry, up)[1] - lobe.derivatives(geometry, down)[1]
            numeric2 /= 2 * step
            for i in range(len(lobe.shapes)):
                scale = max(np.abs(d2g[i, j]).max(), 1e-12)
                assert_allclose(d2g[i, j], numeric2[i], atol=self.DERIVATIVE_RTOL * scale)


class TestBlinnPhong:
    @pytest.mark.parametrize("shininess", [0.0, 1.0, 50.0, 1e4])
    def test_peak_closed_form(self, shininess: float) -> None:
        rho = BLINN_PHONG.evaluate(
            np.array([VIEW]), VIEW, rho_d=0.1, rho_s=0.3, shininess=shininess
        )
        assert_allclose(rho, [0.1 + 0.3 * (shininess + 8) / 8], rtol=CLOSED_FORM_RTOL)

    def test_maximum_at_the_mirror_angle(self) -> None:
        grid = AngleGrid.from_range(-80, 80, 1)
        rho = BLINN_PHONG.evaluate(grid.radians, VIEW, rho_d=0.1, rho_s=0.3, shininess=100.0)
        assert grid.degrees[np.argmax(rho)] == 45.0

    def test_off_peak_value(self) -> None:
        # theta = 15 deg, view = 45 deg: delta = -15 deg.
        rho = BLINN_PHONG.evaluate(np.radians([15.0]), VIEW, rho_d=0.1, rho_s=0.3, shininess=10.0)
        expected = 0.1 + 0.3 * 18 / 8 * math.cos(math.radians(15.0)) ** 10
        assert_allclose(rho, [expected], rtol=CLOSED_FORM_RTOL)


class TestOrenNayar:
    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(rho_d=_in_range(OREN_NAYAR.parameter("rho_d")), theta=angles, view=angles)
    def test_sigma_zero_is_lambert(self, rho_d: float, theta: float, view: float) -> None:
        rho = OREN_NAYAR.evaluate(np.array([theta]), view, rho_d=rho_d, sigma=0.0)
        assert_allclose(rho, LAMBERT.evaluate(np.array([theta]), view, rho_d=rho_d), rtol=1e-15)

    def test_backscatter_closed_form(self) -> None:
        """Light on the camera's side (theta = -30 deg, view = 45 deg): azimuth difference 0.

        sigma = 0.3: A = 1 - 0.5 * 0.09 / 0.42 = 0.89285714, B = 0.45 * 0.09 / 0.18 = 0.225,
        rho = 0.6 (A + B sin 45 tan 30) = 0.59082780.
        """
        rho = OREN_NAYAR.evaluate(np.radians([-30.0]), VIEW, rho_d=0.6, sigma=0.3)
        assert_allclose(rho, [0.5908278049269072], rtol=CLOSED_FORM_RTOL)

    def test_forward_side_is_the_constant_term(self) -> None:
        """Light on the far side: azimuth difference pi, only A remains."""
        theta = np.radians([10.0, 30.0, 60.0, 85.0])
        rho = OREN_NAYAR.evaluate(theta, VIEW, rho_d=0.6, sigma=0.3)
        assert_allclose(rho, 0.6 * (1 - 0.5 * 0.09 / 0.42), rtol=CLOSED_FORM_RTOL)

    def test_backscatter_brighter_than_forward(self) -> None:
        rho = OREN_NAYAR.evaluate(np.radians([-30.0, 30.0]), VIEW, rho_d=0.6, sigma=0.5)
        assert rho[0] > rho[1]


class TestProperties:
    @settings(max_examples=4 * MAX_EXAMPLES, deadline=None)
    @given(fp=_family_and_params(), theta=st.lists(angles, min_size=1, max_size=8), view=angles)
    def test_non_negative_and_finite(
        self, fp: tuple[ReflectanceFamily, dict[str, float]], theta: list[float], view: float
    ) -> None:
        family, params = fp
        rho = family.evaluate(np.array(theta), view, **params)
        assert rho.shape == (len(theta),)
        assert np.isfinite(rho).all()
        assert (rho >= 0).all()

    @pytest.mark.parametrize("name", list(FAMILIES))
    def test_non_negative_at_range_corners(self, name: str) -> None:
        """Every combination of the parameters' bounds, on angles up to 89.99 degrees."""
        family = FAMILIES[name]
        corners = {p.name: [p.low, p.high] for p in family.parameters}
        theta = np.radians(np.concatenate([[-89.99, 89.99], np.arange(-89.0, 90.0, 1.0)]))
        for view_deg in (-89.99, -45.0, 0.0, 45.0, 89.99):
            rho = sample_brdfs(
                family, AngleGrid.from_list(np.degrees(theta[2:])), view_deg, corners
            )
            rho_edge = family.evaluate(
                theta, math.radians(view_deg), **parameter_combinations(family, corners)
            )
            for values in (rho, rho_edge):
                assert np.isfinite(values).all()
                assert (values >= 0).all()

    @settings(max_examples=4 * MAX_EXAMPLES, deadline=None)
    @given(fp=_family_and_params(), theta=angles, view=angles)
    def test_reciprocal(
        self, fp: tuple[ReflectanceFamily, dict[str, float]], theta: float, view: float
    ) -> None:
        """Isotropic and reciprocal, so rho(theta, view) = rho(view, theta) in this plane."""
        family, params = fp
        forward = family.evaluate(np.array([theta]), view, **params)
        swapped = family.evaluate(np.array([view]), theta, **params)
        assert_allclose(forward, swapped, rtol=PROPERTY_RTOL, atol=PROPERTY_ATOL)

    @pytest.mark.parametrize("name", ["ward", "cook_torrance", "blinn_phong", "oren_nayar", "ggx"])
    def test_reciprocity_test_is_not_vacuous(self, name: str) -> None:
        """Mirroring only the light (theta -> -theta) does change the value."""
        family = FAMILIES[name]
        rho = family.evaluate(np.radians([-30.0, 30.0]), VIEW, **TYPICAL[name])
        assert abs(rho[0] - rho[1]) > 1e-3 * rho.max()


class TestBatches:
    @pytest.mark.parametrize("name", list(FAMILIES))
    def test_nd_parameter_batch(self, name: str) -> None:
        """Parameters of shapes (2, 1) and (3,) make a (2, 3) batch: result (2, 3, n).

        A one-parameter family gets its parameter as a (2, 3) array instead.
        """
        family = FAMILIES[name]
        params = {}
        for i, p in enumerate(family.parameters):
            lo = p.low + 0.1 * (p.high - p.low)
            hi = p.low + 0.6 * (p.high - p.low)
            shape = (2, 1) if i % 2 == 0 else (3,)
            if len(family.parameters) == 1:
                shape = (2, 3)
            params[p.name] = np.linspace(lo, hi, math.prod(shape)).reshape(shape)
        rho = family.evaluate(ANGLES, VIEW, **params)
        assert rho.shape == (2, 3, ANGLES.size)
        for i, j in itertools.product(range(2), range(3)):
            one = {k: float(np.broadcast_to(v, (2, 3))[i, j]) for k, v in params.items()}
            assert_allclose(rho[i, j], family.evaluate(ANGLES, VIEW, **one), rtol=1e-15)

    def test_angles_with_batch_axes(self) -> None:
        theta = np.radians([[10.0, 20.0, 30.0], [40.0, 45.0, 50.0]])
        rho_d = np.array([0.1, 0.2])
        rho = WARD.evaluate(theta, VIEW, rho_d=rho_d, rho_s=0.3, alpha=0.2)
        assert rho.shape == (2, 3)
        for i in range(2):
            expected = WARD.evaluate(theta[i], VIEW, rho_d=rho_d[i], rho_s=0.3, alpha=0.2)
            assert_allclose(rho[i], expected, rtol=1e-15)

    def test_view_broadcasts(self) -> None:
        views = np.radians([[30.0], [45.0]])
        rho = WARD.evaluate(ANGLES, views, rho_d=0.1, rho_s=0.3, alpha=0.2)
        assert rho.shape == (2, ANGLES.size)
        assert_allclose(rho[1], WARD.evaluate(ANGLES, VIEW, rho_d=0.1, rho_s=0.3, alpha=0.2))

    def test_shapes_that_do_not_broadcast(self) -> None:
        with pytest.raises(ShapeError, match="rho_d: \\(2,\\), rho_s: \\(3,\\)"):
            WARD.evaluate(ANGLES, VIEW, rho_d=[0.1, 0.2], rho_s=[0.1, 0.2, 0.3], alpha=0.2)
        with pytest.raises(ShapeError, match="do not broadcast"):
            WARD.evaluate(np.zeros((4, 5)), VIEW, rho_d=[0.1, 0.2, 0.3], rho_s=0.1, alpha=0.2)


class TestParameterCombinations:
    VALUES: ClassVar[dict[str, list[float]]] = {
        "alpha": [0.05, 0.1, 0.2, 0.4],
        "rho_s": [0.1, 0.2, 0.3],
        "rho_d": [0.0, 0.5],
    }

    def test_count_and_order(self) -> None:
        combos = parameter_combinations(WARD, self.VALUES)
        assert list(combos) == ["rho_d", "rho_s", "alpha"]  # canonical, not the mapping's order
        expected = np.array(
            list(
                itertools.product(self.VALUES["rho_d"], self.VALUES["rho_s"], self.VALUES["alpha"])
            )
        )
        assert expected.shape == (24, 3)
        for k, name in enumerate(combos):
            assert combos[name].shape == (24,)
            assert_allclose(combos[name], expected[:, k], rtol=0, atol=0)

    def test_by_name_and_scalars(self) -> None:
        combos = parameter_combinations("lambert", {"rho_d": 0.5})
        assert_allclose(combos["rho_d"], [0.5])

    def test_max_count(self) -> None:
        with pytest.raises(InvalidInputError, match=r"24 combinations.*limit of 10"):
            parameter_combinations(WARD, self.VALUES, max_count=10)
        assert parameter_combinations(WARD, self.VALUES, max_count=24)["alpha"].size == 24

    @pytest.mark.parametrize("bad", [[], [[0.1, 0.2]]])
    def test_lists_must_be_non_empty_1d(self, bad: object) -> None:
        with pytest.raises(ShapeError, match="'rho_s': expected a non-empty list"):
            parameter_combinations(WARD, {**self.VALUES, "rho_s": bad})

    def test_values_validated(self) -> None:
        with pytest.raises(ParameterRangeError, match="'alpha' is outside its range"):
            parameter_combinations(WARD, {**self.VALUES, "alpha": [0.1, 2.0]})
        with pytest.raises(UnknownNameError, match="missing ward parameter"):
            parameter_combinations(WARD, {"rho_d": [0.1]})
        with pytest.raises(InvalidInputError, match="mapping"):
            parameter_combinations(WARD, [0.1, 0.2])  # type: ignore[arg-type]


class TestSampleBrdfs:
    def test_rows_are_the_combinations(self) -> None:
        grid = AngleGrid.from_range(0, 80, 10)
        values = {"rho_d": [0.1, 0.3], "rho_s": [0.2], "alpha": [0.1, 0.3, 0.5]}
        rho = sample_brdfs("ward", grid, 45.0, values)
        assert rho.shape == (6, grid.n)
        combos = parameter_combinations(WARD, values)
        for row in range(6):
            one = {k: v[row] for k, v in combos.items()}
            assert_allclose(rho[row], WARD.evaluate(grid.radians, VIEW, **one), rtol=1e-15)

    def test_grid_must_be_an_angle_grid(self) -> None:
        with pytest.raises(InvalidInputError, match="grid must be an AngleGrid"):
            sample_brdfs(LAMBERT, [0.0, 10.0], 45.0, {"rho_d": [0.5]})  # type: ignore[arg-type]

    @pytest.mark.parametrize(
        ("view_deg", "error"),
        [(90.0, InvalidInputError), (-95.0, InvalidInputError), (math.nan, NonFiniteError)],
    )
    def test_bad_view(self, view_deg: float, error: type[Exception]) -> None:
        grid = AngleGrid.from_range(0, 80, 10)
        with pytest.raises(error, match="view_deg"):
            sample_brdfs(LAMBERT, grid, view_deg, {"rho_d": [0.5]})


class TestValidation:
    GOOD: ClassVar[dict[str, float]] = {"rho_d": 0.1, "rho_s": 0.2, "alpha": 0.3}

    def test_returns_float_arrays(self) -> None:
        checked = WARD.validate({"rho_d": 0, "rho_s": [0.2, 1], "alpha": np.float32(0.5)})
        assert all(a.dtype == np.float64 for a in checked.values())
        assert checked["rho_s"].shape == (2,)

    @pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
    def test_non_finite_parameter(self, bad: float) -> None:
        with pytest.raises(NonFiniteError, match="ward parameter 'alpha' must be finite"):
            WARD.evaluate(ANGLES, VIEW, **{**self.GOOD, "alpha": [0.2, bad]})

    @pytest.mark.parametrize(
        ("name", "value", "text"),
        [
            ("rho_d", -0.01, r"'rho_d' is outside its range \[0, 1\]: got the value -0\.01"),
            ("rho_s", 1.5, r"'rho_s' is outside its range \[0, 1\]: got the value 1\.5"),
            ("alpha", 0.0, r"'alpha' is outside its range \[0\.001, 1\]: got the value 0"),
        ],
    )
    def test_out_of_range(self, name: str, value: float, text: str) -> None:
        with pytest.raises(ParameterRangeError, match=text):
            WARD.validate({**self.GOOD, name: value})

    def test_out_of_range_in_an_array_names_the_index(self) -> None:
        with pytest.raises(
            ParameterRangeError, match=r"1 of 4 values, the first 2 at index \(1, 0\)"
        ):
            WARD.validate({**self.GOOD, "rho_s": [[0.1, 0.2], [2.0, 0.3]]})

    @pytest.mark.parametrize("name", list(FAMILIES))
    def test_bounds_are_accepted(self, name: str) -> None:
        family = FAMILIES[name]
        for p in family.parameters:
            low = {q.name: q.low for q in family.parameters}
            high = {q.name: q.high for q in family.parameters}
            assert family.validate(low)[p.name] == p.low
            assert family.validate(high)[p.name] == p.high
            below = np.nextafter(p.low, -math.inf)
            with pytest.raises(ParameterRangeError, match=p.name):
                family.validate({**low, p.name: below})

    def test_missing_and_unknown_names(self) -> None:
        with pytest.raises(UnknownNameError, match=r"missing ward parameter.*'alpha'"):
            WARD.validate({"rho_d": 0.1, "rho_s": 0.2})
        with pytest.raises(UnknownNameError, match=r"unknown ward parameter.*'sigma'"):
            WARD.evaluate(ANGLES, VIEW, **self.GOOD, sigma=0.1)

    @pytest.mark.parametrize("bad", ["0.1", [0.1, "x"], None, True, 1j])
    def test_not_real_numbers(self, bad: object) -> None:
        with pytest.raises(InvalidInputError, match="'rho_d' must be a real number"):
            WARD.validate({**self.GOOD, "rho_d": bad})

    def test_not_a_mapping(self) -> None:
        with pytest.raises(InvalidInputError, match="must be a mapping"):
            WARD.validate([0.1, 0.2, 0.3])  # type: ignore[arg-type]

    @pytest.mark.parametrize(
        ("theta", "error", "text"),
        [
            ([0.1, math.nan], NonFiniteError, "theta must be finite"),
            ([0.1, math.inf], NonFiniteError, "theta must be finite"),
            ([0.1, math.pi / 2], InvalidInputError, r"theta must lie inside.*\(90 degrees\)"),
            ([-1.7, 0.1], InvalidInputError, "theta must lie inside"),
        ],
    )
    def test_bad_theta(self, theta: list[float], error: type[Exception], text: str) -> None:
        with pytest.raises(error, match=text):
            WARD.evaluate(np.array(theta), VIEW, **self.GOOD)

    @pytest.mark.parametrize("view", [math.nan, math.pi / 2, -2.0])
    def test_bad_view(self, view: float) -> None:
        with pytest.raises(InvalidInputError, match="the angle view"):
            LAMBERT.evaluate(ANGLES, view, rho_d=0.5)
