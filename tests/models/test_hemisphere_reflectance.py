"""Tests of the reflectance families on 3-D rays, reflectance fields, normals and Ward's
RTI maps (models.reflectance.geometry, models.reflectance.hemisphere, models.normals)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from models.errors import InvalidInputError, NonFiniteError, ShapeError
from models.normals import cap_normals, materials_times_normals, normal_distribution
from models.reflectance import (
    BLINN_PHONG,
    FAMILIES,
    GGX,
    LAMBERT,
    OPENLIME_ALPHA_LIMITS,
    OREN_NAYAR,
    WARD,
    Parameter,
    ReflectanceFamily,
    hemisphere_directions,
    reflectance_field,
    sample_fields,
    unit_vectors,
    ward_from_rti,
    ward_to_rti,
)
from models.reflectance.geometry import GRAZING

EPS = float(np.finfo(np.float64).eps)
ROUNDING_RTOL = 16 * EPS
"""Two float64 evaluations of one formula from differently rounded angles agree to a few
eps of the values' scale, times the lobe's condition number (`_condition`)."""
CLOSED_FORM_RTOL = 1e-12
QUADRATURE_RTOL = 2e-3  # midpoint rule on a 400 x 400 (cos, azimuth) grid
MAX_EXAMPLES = 60

PLUS_Z = np.array([0.0, 0.0, 1.0])


def _in_range(p: Parameter) -> st.SearchStrategy[float]:
    return st.floats(p.low, p.high, exclude_min=p.low_open, exclude_max=p.high_open)


@st.composite
def family_params(draw: st.DrawFn) -> tuple[ReflectanceFamily, dict[str, float]]:
    family = draw(st.sampled_from(list(FAMILIES.values())))
    return family, {p.name: draw(_in_range(p)) for p in family.parameters}


@st.composite
def unit(draw: st.DrawFn) -> np.ndarray:
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    norm = float(np.linalg.norm(v))
    if norm < 0.1:
        v, norm = np.array([0.3, -0.2, 0.9]), float(np.linalg.norm([0.3, -0.2, 0.9]))
    return v / norm


def _condition(params: dict[str, float]) -> float:
    """How much a lobe amplifies a relative rounding of its angles: a Gaussian or GGX lobe
    of width ``a`` has ``d log g / d delta ~ 1 / a`` on its flank, and ``cos^n`` turns a
    rounding of ``cos delta`` by ``eps`` into ``n eps``."""
    widths = [params[k] for k in ("alpha", "m") if k in params]
    return 1.0 + max([1.0 / w for w in widths] + [params.get("shininess", 0.0)])


def _tolerance(values: np.ndarray, params: dict[str, float]) -> dict[str, float]:
    """`assert_allclose` tolerances: rounding of the values' scale times the condition.

    The scale is at least 1, a white diffuser's luminance factor: a lobe that Schlick's
    ``(1 - cos beta)^5`` with ``f0 = 0`` shrinks to 1e-9 is known to either evaluation
    only to eps of the luminance factors around it, not to eps of itself."""
    rtol = ROUNDING_RTOL * _condition(params)
    return {"rtol": rtol, "atol": rtol * max(float(np.abs(values).max()), 1.0)}


def _in_plane(angle: np.ndarray) -> np.ndarray:
    """The direction at a signed in-plane angle as a 3-D vector (the signs of
    docs/method.md, 'Incidence plane and signs')."""
    return np.stack([np.sin(angle), np.zeros_like(angle), np.cos(angle)], axis=-1)


class TestInPlaneEquivalence:
    """For n = +z and rays in the x-z plane the 3-D evaluation is the in-plane one."""

    @settings(max_examples=4 * MAX_EXAMPLES, deadline=None)
    @given(
        family_params(),
        st.floats(-math.radians(89.0), math.radians(89.0)),
        st.lists(st.floats(-math.radians(89.0), math.radians(89.0)), min_size=1, max_size=8),
    )
    def test_every_family_over_its_ranges(
        self, fp: tuple[ReflectanceFamily, dict[str, float]], view: float, thetas: list[float]
    ) -> None:
        family, params = fp
        theta = np.array(thetas)
        expected = family.evaluate(theta, view, **params)
        camera = _in_plane(np.array(-view))
        got = family.evaluate_directions(_in_plane(theta), PLUS_Z, camera, **params)
        assert_allclose(got, expected, **_tolerance(expected, params))

    def test_every_family_has_a_3d_form(self) -> None:
        missing = [name for name, f in FAMILIES.items() if f.directional_kernel is None]
        assert not missing

    def test_ward_on_a_dense_grid_near_the_peak(self) -> None:
        # the sharpest lobe, where tan^2 of the half angle is most sensitive
        view = math.radians(45.0)
        theta = np.radians(np.linspace(44.0, 46.0, 401))
        params = {"rho_d": 0.0, "rho_s": 1.0, "alpha": 1e-3}
        expected = WARD.evaluate(theta, view, **params)
        got = WARD.evaluate_directions(_in_plane(theta), PLUS_Z, _in_plane(-view), **params)
        assert_allclose(got, expected, **_tolerance(expected, params))


class TestProperties:
    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(family_params(), unit(), unit(), unit())
    def test_reciprocity(
        self,
        fp: tuple[ReflectanceFamily, dict[str, float]],
        n: np.ndarray,
        w: np.ndarray,
        c: np.ndarray,
    ) -> None:
        family, params = fp
        forward = family.evaluate_directions(w[None], n, c, **params)
        backward = family.evaluate_directions(c[None], n, w, **params)
        assert_allclose(backward, forward, **_tolerance(forward, params))

    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(family_params(), unit(), st.lists(unit(), min_size=1, max_size=6), unit())
    def test_non_negative_and_finite(
        self, fp: tuple[ReflectanceFamily, dict[str, float]], n: np.ndarray, ws: list, c: np.ndarray
    ) -> None:
        family, params = fp
        rho = family.evaluate_directions(np.array(ws), n, c, **params)
        assert np.isfinite(rho).all()
        assert (rho >= 0.0).all()

    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(
        family_params(),
        unit(),
        st.lists(unit(), min_size=1, max_size=6),
        unit(),
        st.integers(0, 2**32 - 1),
    )
    def test_rotation_invariance(
        self,
        fp: tuple[ReflectanceFamily, dict[str, float]],
        n: np.ndarray,
        ws: list,
        c: np.ndarray,
        seed: int,
    ) -> None:
        family, params = fp
        w = np.array(ws)
        R = Rotation.random(random_state=seed).as_matrix()
        rho = family.evaluate_directions(w, n, c, **params)
        rotated = family.evaluate_directions(w @ R.T, R @ n, R @ c, **params)
        # rotating rounds the cosines by ~eps, a relative 1 / cos near the tangent plane
        # (Ward's 1 / sqrt(cos), GGX's tan^2); rays that close to it may switch sides
        clear = np.minimum(np.abs(w @ n), abs(float(n @ c))) > 1e-3
        if not clear.any():
            return
        grazing = 1.0 / float(np.minimum(np.abs(w @ n), abs(float(n @ c)))[clear].min())
        tol = _tolerance(rho[clear], params)
        assert_allclose(
            rotated[clear], rho[clear], rtol=tol["rtol"] * grazing, atol=tol["atol"] * grazing
        )

    def test_zero_below_the_tangent_plane(self) -> None:
        n = np.array([0.6, 0.0, 0.8])
        w = np.array([[-0.8, 0.0, 0.6], [-0.6, 0.0, -0.8], [0.0, 0.0, 1.0]])  # on, below, above
        for family in FAMILIES.values():
            params = {p.name: 0.5 * (p.low + min(p.high, 1.0)) for p in family.parameters}
            rho = family.evaluate_directions(w, n, **params)
            assert rho[0] == 0.0 and rho[1] == 0.0 and rho[2] > 0.0, family.name
        # the camera below the tangent plane of a steep normal: nothing is seen
        rho = WARD.evaluate_directions(w, [1.0, 0.0, 0.0], rho_d=0.5, rho_s=0.5, alpha=0.2)
        assert (rho == 0.0).all()


def _hemisphere_quadrature(n: np.ndarray, k: int = 400) -> tuple[np.ndarray, float]:
    """Directions on the hemisphere about ``n`` (midpoint rule in cos and azimuth) and
    the solid angle of each."""
    mu = (np.arange(k) + 0.5) / k
    phi = 2.0 * math.pi * (np.arange(k) + 0.5) / k
    mu, phi = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1.0 - mu**2)
    local = np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=-1).reshape(-1, 3)
    R = Rotation.align_vectors(n[None], PLUS_Z[None])[0].as_matrix()
    return local @ R.T, 2.0 * math.pi / (k * k)


class TestClosedForms:
    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(st.floats(0.0, 1.0), unit(), st.lists(unit(), min_size=1, max_size=6))
    def test_lambert_field(self, rho_d: float, n: np.ndarray, ws: list) -> None:
        w = np.array(ws)
        if not n[2] > GRAZING:  # the camera (+z) must see the surface
            return
        f = reflectance_field(LAMBERT, w, n, rho_d=rho_d)
        # rays within GRAZING of the tangent plane count as unseen: f = 0 there
        want = rho_d * np.maximum(0.0, w @ n)
        assert_allclose(f, want, rtol=CLOSED_FORM_RTOL, atol=GRAZING)

    def test_mirror_peaks(self) -> None:
        z = PLUS_Z[None]
        rho = WARD.evaluate_directions(z, rho_d=0.2, rho_s=0.3, alpha=0.1)
        assert_allclose(rho, 0.2 + 0.3 / (4 * 0.01), rtol=CLOSED_FORM_RTOL)
        rho = BLINN_PHONG.evaluate_directions(z, rho_d=0.2, rho_s=0.3, shininess=50.0)
        assert_allclose(rho, 0.2 + 0.3 * 58.0 / 8.0, rtol=CLOSED_FORM_RTOL)
        # GGX at the mirror of a tilted view, out of the x-z plane
        v = math.radians(40.0)
        c = np.array([0.0, -math.sin(v), math.cos(v)])
        w = np.array([[0.0, math.sin(v), math.cos(v)]])
        a, f0 = 0.2, 0.04
        peak = f0 / (4 * a * a * math.cos(v) ** 2 * math.sqrt(1 + a * a * math.tan(v) ** 2))
        rho = GGX.evaluate_directions(w, PLUS_Z, c, rho_d=0.0, rho_s=1.0, alpha=a, f0=f0)
        # Schlick at beta = v: F = f0 + (1 - f0)(1 - cos v)^5
        fresnel = f0 + (1 - f0) * (1 - math.cos(v)) ** 5
        assert_allclose(rho, peak * fresnel / f0, rtol=CLOSED_FORM_RTOL)

    def test_oren_nayar_azimuths(self) -> None:
        t = math.radians(50.0)
        sigma = 0.4
        A = 1 - 0.5 * sigma**2 / (sigma**2 + 0.33)
        B = 0.45 * sigma**2 / (sigma**2 + 0.09)
        w = np.array([math.sin(t), 0.0, math.cos(t)])
        back = OREN_NAYAR.evaluate_directions(w[None], PLUS_Z, w, rho_d=1.0, sigma=sigma)
        assert_allclose(back, A + B * math.sin(t) * math.tan(t), rtol=CLOSED_FORM_RTOL)
        c = np.array([0.0, math.sin(t), math.cos(t)])  # 90 degrees of azimuth apart
        across = OREN_NAYAR.evaluate_directions(w[None], PLUS_Z, c, rho_d=1.0, sigma=sigma)
        assert_allclose(across, A, rtol=CLOSED_FORM_RTOL)


class TestEnergy:
    @pytest.mark.parametrize("tilt_deg", [0.0, 35.0])
    def test_lambert_directional_albedo_is_rho_d(self, tilt_deg: float) -> None:
        t = math.radians(tilt_deg)
        n = np.array([math.sin(t), 0.0, math.cos(t)])
        w, d_omega = _hemisphere_quadrature(n)
        f = reflectance_field(LAMBERT, w, n, rho_d=0.7)
        assert_allclose(f.sum() * d_omega / math.pi, 0.7, rtol=QUADRATURE_RTOL)

    @pytest.mark.parametrize("view_deg", [0.0, 30.0, 60.0, 80.0])
    def test_ward_albedo_is_bounded_and_falls_as_cos_view(self, view_deg: float) -> None:
        # Ward's normalisation keeps the lobe's directional albedo at or below rho_s; for
        # a narrow lobe it is cos(view) to O(alpha^2) (the 1 / sqrt(cos theta cos view)
        # factor against the half-vector Jacobian 4 cos beta): Ward loses energy at
        # grazing views, it never creates it
        v = math.radians(view_deg)
        c = np.array([-math.sin(v), 0.0, math.cos(v)])
        w, d_omega = _hemisphere_quadrature(PLUS_Z, k=800)
        albedo = {}
        for alpha in (0.05, 0.2, 0.5, 1.0):
            f = reflectance_field(WARD, w, PLUS_Z, c, rho_d=0.0, rho_s=1.0, alpha=alpha)
            albedo[alpha] = f.sum() * d_omega / math.pi
        assert max(albedo.values()) <= 1.0, albedo
        assert min(albedo.values()) > 0.0, albedo
        assert_allclose(albedo[0.05], math.cos(v), rtol=0.02)


class TestValidation:
    def test_zero_and_non_unit_normals(self) -> None:
        w = PLUS_Z[None]
        with pytest.raises(InvalidInputError, match="unit vectors"):
            WARD.evaluate_directions(w, [0.0, 0.0, 0.0], rho_d=0.1, rho_s=0.1, alpha=0.1)
        with pytest.raises(InvalidInputError, match="unit vectors"):
            WARD.evaluate_directions(w, [0.0, 0.0, 2.0], rho_d=0.1, rho_s=0.1, alpha=0.1)

    def test_nan_and_shapes(self) -> None:
        with pytest.raises(NonFiniteError):
            LAMBERT.evaluate_directions([[np.nan, 0.0, 1.0]], rho_d=0.5)
        with pytest.raises(ShapeError):
            LAMBERT.evaluate_directions([[0.0, 1.0]], rho_d=0.5)
        with pytest.raises(ShapeError):
            LAMBERT.evaluate_directions([0.0, 0.0, 1.0], rho_d=0.5)  # one vector, not (n, 3)
        with pytest.raises(ShapeError):
            LAMBERT.evaluate_directions(
                np.tile(PLUS_Z, (4, 1)), np.tile(PLUS_Z, (3, 1)), rho_d=[0.1, 0.2]
            )

    def test_unit_vectors_normalises_within_tolerance(self) -> None:
        v = unit_vectors([0.0, 0.6, 0.8 * (1 + 1e-8)], "v")
        assert_allclose(np.linalg.norm(v), 1.0, rtol=4 * EPS)

    def test_hemisphere_directions(self) -> None:
        with pytest.raises(InvalidInputError, match="upper hemisphere"):
            hemisphere_directions([[0.0, 0.0, 1.0], [0.0, 0.6, -0.8]])
        with pytest.raises(ShapeError):
            hemisphere_directions(np.zeros((0, 3)))

    def test_parameters_are_validated(self) -> None:
        from models.errors import ParameterRangeError

        with pytest.raises(ParameterRangeError):
            WARD.evaluate_directions(PLUS_Z[None], rho_d=0.1, rho_s=0.1, alpha=0.0)


class TestFields:
    def test_shapes_and_broadcasting(self) -> None:
        w = cap_normals(80.0, 7, seed=3)  # any upper-hemisphere directions
        n = cap_normals(30.0, 5, seed=4)
        f = reflectance_field(GGX, w, n, rho_d=0.3, rho_s=0.5, alpha=0.2, f0=0.04)
        assert f.shape == (5, 7)
        for k in range(5):
            one = reflectance_field(GGX, w, n[k], rho_d=0.3, rho_s=0.5, alpha=0.2, f0=0.04)
            assert_allclose(f[k], one, rtol=CLOSED_FORM_RTOL)

    def test_sample_fields_are_materials_times_normals(self) -> None:
        w = cap_normals(85.0, 9, seed=1)
        normals = cap_normals(40.0, 3, seed=2)
        params = {"rho_d": [0.1, 0.5], "rho_s": [0.2, 0.4], "alpha": [0.05, 0.3]}
        f = sample_fields(WARD, w, params, normals)
        assert f.shape == (6, 9)
        for i in range(2):
            for k in range(3):
                one = reflectance_field(WARD, w, normals[k], **{p: v[i] for p, v in params.items()})
                assert_allclose(f[i * 3 + k], one, rtol=CLOSED_FORM_RTOL)

    def test_white_diffuser_facing_the_camera(self) -> None:
        w = cap_normals(89.0, 20, seed=5)
        f = sample_fields(LAMBERT, w, {"rho_d": [1.0]})
        assert_allclose(f[0], w[:, 2], rtol=CLOSED_FORM_RTOL)


class TestNormals:
    def test_deterministic_and_inside_the_cap(self) -> None:
        a = cap_normals(25.0, 200, seed=11)
        assert_allclose(a, cap_normals(25.0, 200, seed=11), rtol=0, atol=0)
        assert not np.allclose(a, cap_normals(25.0, 200, seed=12))
        assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=4 * EPS)
        assert (a[:, 2] >= math.cos(math.radians(25.0)) - 4 * EPS).all()

    def test_uniform_by_solid_angle(self) -> None:
        # the mean cosine over a cap of half angle T is (1 + cos T) / 2; 10,000 draws
        # give it to 4 standard errors (sd of cos ~ (1 - cos T) / sqrt(12))
        T = math.radians(60.0)
        z = cap_normals(60.0, 10_000, seed=0)[:, 2]
        sd = (1 - math.cos(T)) / math.sqrt(12) / math.sqrt(z.size)
        assert abs(z.mean() - (1 + math.cos(T)) / 2) < 4 * sd

    def test_specs(self) -> None:
        assert normal_distribution({"max_tilt_deg": 10.0}).shape == (16, 3)
        for bad in (
            {"max_tilt_deg": 90.0},
            {"max_tilt_deg": -1.0},
            {"tilt": 10.0},
            {"max_tilt_deg": 10.0, "count": 0},
            {"max_tilt_deg": 10.0, "seed": -1},
            [[0.0, 0.6, -0.8]],
            [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
        ):
            with pytest.raises(InvalidInputError):
                normal_distribution(bad)
        # explicit normals are normalised, as light directions are
        assert_allclose(normal_distribution([[0.0, 0.0, 0.5], [3.0, 0.0, 4.0]]),
                        [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]], rtol=0, atol=4 * EPS)  # fmt: skip

    def test_materials_times_normals(self) -> None:
        p, n = materials_times_normals({"a": [1.0, 2.0, 3.0]}, cap_normals(10.0, 2, seed=0))
        assert p["a"].tolist() == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
        assert n.shape == (6, 3)
        assert_allclose(n[0], n[2], rtol=0, atol=0)


def _openlime_ward(kd, ks, gloss, n, light, limits=OPENLIME_ALPHA_LIMITS):
    """OpenLIME's ShaderBRDF 'ward' mode, linear colour, without its ambient term,
    written from the shader's formulas (camera at +z)."""
    min_gloss = 1.0 - limits[1] ** 0.25
    max_gloss = 1.0 - limits[0] ** 0.25
    alpha = (1.0 - gloss * (max_gloss - min_gloss) - min_gloss) ** 4
    v = PLUS_Z
    h = (light + v) / np.linalg.norm(light + v, axis=-1, keepdims=True)
    cos_h = h @ n
    spec = np.exp(-(np.tan(np.arccos(cos_h)) ** 2) / alpha**2) / (
        4 * math.pi * alpha**2 * np.sqrt((light @ n) * (v @ n))
    )
    return (kd / math.pi + ks * spec) * np.maximum(light @ n, 0.0)


class TestWardRti:
    @settings(max_examples=MAX_EXAMPLES, deadline=None)
    @given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.01, 0.5))
    def test_round_trip(self, rho_d: float, rho_s: float, alpha: float) -> None:
        kd, ks, gloss = ward_to_rti(rho_d, rho_s, alpha)
        assert 0.0 <= float(gloss) <= 1.0
        back = ward_from_rti(kd, ks, gloss)
        assert_allclose(back, (rho_d, rho_s, alpha), rtol=1e-12)

    def test_the_viewer_shades_our_ward(self) -> None:
        # radiance / (irradiance of a unit light) = f_r cos = field / pi
        n = np.array([0.2, -0.1, math.sqrt(1 - 0.05)])
        light = cap_normals(70.0, 50, seed=9)
        rho_d, rho_s, alpha = 0.35, 0.25, 0.12
        kd, ks, gloss = ward_to_rti(rho_d, rho_s, alpha)
        ours = reflectance_field(WARD, light, n, rho_d=rho_d, rho_s=rho_s, alpha=alpha)
        assert_allclose(ours / math.pi, _openlime_ward(kd, ks, gloss, n, light), rtol=1e-9)

    def test_clipping_and_errors(self) -> None:
        assert ward_to_rti(0.1, 0.1, 1e-3)[2] == 1.0
        assert ward_to_rti(0.1, 0.1, 0.9)[2] == 0.0
        with pytest.raises(InvalidInputError):
            ward_to_rti(0.1, 0.1, 0.0)
        with pytest.raises(InvalidInputError):
            ward_from_rti(0.1, 0.1, 1.5)
        with pytest.raises(InvalidInputError):
            ward_to_rti(0.1, 0.1, 0.1, alpha_limits=(0.5, 0.1))


class TestSampleSetFields:
    W = cap_normals(85.0, 11, seed=21)

    def test_grid_set_is_sample_fields(self) -> None:
        from models.sample_sets import GridSet

        values = {"rho_d": [0.1, 0.5], "rho_s": [0.2], "alpha": [0.05, 0.3]}
        spec = {"max_tilt_deg": 30.0, "count": 4, "seed": 3}
        got = GridSet("ward", values).fields(self.W, spec)
        from models.reflectance import parameter_combinations

        want = sample_fields(
            WARD, self.W, parameter_combinations("ward", values), normal_distribution(spec)
        )
        assert got.shape == (16, 11)
        assert_allclose(got, want, rtol=CLOSED_FORM_RTOL)

    def test_layered_set_sums_its_lobes(self) -> None:
        from models.sample_sets import LayeredSet

        lobes = [
            {"model": "lambert", "ranges": {"rho_d": 0.3}},
            {"model": "ggx", "ranges": {"rho_s": 0.4, "alpha": 0.2, "f0": 0.04}},
        ]
        normals = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
        got = LayeredSet(lobes, 1).fields(self.W, normals)
        for k, n in enumerate(normals):
            diffuse = reflectance_field(LAMBERT, self.W, n, rho_d=0.3)
            coat = reflectance_field(GGX, self.W, n, rho_d=0.0, rho_s=0.4, alpha=0.2, f0=0.04)
            assert_allclose(got[k], diffuse + coat, rtol=CLOSED_FORM_RTOL)

    def test_in_plane_set_agrees_with_its_brdfs(self) -> None:
        # n = +z, camera at -view in the x-z plane: fields are the set's BRDFs times cos
        from models.grid import AngleGrid
        from models.sample_sets import sample_set

        s = sample_set({"prior": "common-materials"})
        grid = AngleGrid.from_range(-80, 80, 10)
        view = math.radians(45.0)
        rho = s.brdfs(grid, 45.0)
        f = s.fields(_in_plane(grid.radians), None, _in_plane(np.array(-view)))
        want = rho * np.cos(grid.radians)
        assert f.shape == want.shape
        # rounding times the lobes' condition (6e-15 relative measured on this prior)
        assert_allclose(f, want, rtol=1e3 * EPS, atol=1e3 * EPS * np.abs(want).max())

    def test_brdf_set_refuses(self) -> None:
        from models.sample_sets import BrdfSet

        with pytest.raises(InvalidInputError, match="hemisphere"):
            BrdfSet([[0.5, 0.5]]).fields(self.W)


class TestNormalsSet:
    W = cap_normals(85.0, 7, seed=8)

    def test_spec_round_trip_and_fields(self) -> None:
        from models.sample_sets import NormalsSet, sample_set

        base = {"model": "ward", "ranges": {"rho_d": [0.1, 0.7], "rho_s": [0.1, 0.9],
                "alpha": [0.05, 0.35]}, "count": 16, "seed": 4}  # fmt: skip
        normals = {"max_tilt_deg": 25.0, "count": 5, "seed": 2}
        s = sample_set({**base, "normals": normals})
        assert isinstance(s, NormalsSet) and s.count == 80
        assert s.to_spec() == {**sample_set(base).to_spec(), "normals": normals}
        again = sample_set(s.to_spec())
        assert_allclose(again.fields(self.W), s.fields(self.W), rtol=0, atol=0)
        want = sample_set(base).fields(self.W, normals)
        assert_allclose(s.fields(self.W), want, rtol=0, atol=0)

    def test_explicit_normals(self) -> None:
        from models.sample_sets import sample_set

        s = sample_set({"prior": "metals", "normals": [[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]]})
        assert s.to_spec()["normals"] == [[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]]
        assert s.fields(self.W).shape == (s.count, 7)

    def test_refusals(self) -> None:
        from models.grid import AngleGrid
        from models.sample_sets import sample_set

        s = sample_set({"model": "lambert", "parameters": {"rho_d": [0.5]},
                        "normals": {"max_tilt_deg": 10.0}})  # fmt: skip
        with pytest.raises(InvalidInputError, match="hemisphere rigs"):
            s.brdfs(AngleGrid.from_range(0, 80, 10), 45.0)
        with pytest.raises(InvalidInputError, match="normals member"):
            s.fields(self.W, {"max_tilt_deg": 5.0})
        with pytest.raises(InvalidInputError, match="cannot take normals"):
            sample_set({"brdfs": [[0.5, 0.5]], "normals": {"max_tilt_deg": 10.0}})
        with pytest.raises(InvalidInputError):
            sample_set({"prior": "metals", "normals": {"max_tilt_deg": 95.0}})
