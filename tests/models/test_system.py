"""Tests of models.system: H = s L, the forward models and calibration of s."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from models.errors import (
    FlatFieldError,
    InvalidInputError,
    NonFiniteError,
    NonFiniteSampleError,
    ParameterRangeError,
    RayOffGridError,
    ShapeError,
)
from models.grid import AngleGrid
from models.lights import (
    DistantSource,
    MeasuredDistribution,
    PointSource,
    SourceArray,
    light_matrix,
    rays,
)
from models.noise import RelativeNoise
from models.reflectance import LAMBERT, WARD
from models.system import (
    calibrate_sensitivity,
    condition_number,
    flat_field,
    forward,
    simulate,
    simulate_exact,
    singular_value_ratio,
    system_matrix,
    white_response,
)

ROUNDING = 1e-12
GRID = AngleGrid.from_range(-60, 85, 1)
VIEW_DEG = 45.0
RIG = (
    SourceArray(-30.0, 10.0),
    SourceArray(10.0, 10.0, anisotropy=1.0),
    SourceArray(45.0, 10.0, count=3, spacing_cm=1.0),
    PointSource(5.0, 6.0, intensity=2.0),
    DistantSource(70.0),
)


class TestSystemMatrix:
    def test_is_s_times_L(self) -> None:
        L = light_matrix(RIG, GRID)
        assert_allclose(system_matrix(RIG, GRID, sensitivity=2.5), 2.5 * L, rtol=0.0)

    def test_perfect_diffuser_gives_s_sum_l(self) -> None:
        s = 3.0
        H = system_matrix(RIG, GRID, sensitivity=s)
        L = light_matrix(RIG, GRID)
        assert_allclose(forward(H, np.ones(GRID.n)), s * L.sum(axis=1), rtol=ROUNDING)
        # and the sum of l_i is the total irradiance of the rays
        totals = [rays(illumination).E.sum() for illumination in RIG]
        assert_allclose(forward(H, np.ones(GRID.n)), s * np.array(totals), rtol=ROUNDING)

    @pytest.mark.parametrize("s", [0.0, -1.0, float("nan"), "1"])
    def test_invalid_sensitivity(self, s: object) -> None:
        with pytest.raises(InvalidInputError, match="sensitivity"):
            system_matrix(RIG, GRID, sensitivity=s)  # type: ignore[arg-type]

    def test_ray_off_grid(self) -> None:
        with pytest.raises(RayOffGridError, match="illumination 0"):
            system_matrix([DistantSource(-70.0)], GRID)


class TestForward:
    def test_nd_inputs(self) -> None:
        H = system_matrix(RIG, GRID)
        rho = np.random.default_rng(0).uniform(0, 1, (2, 3, GRID.n))
        v = forward(H, rho)
        assert v.shape == (2, 3, len(RIG))
        assert_allclose(v[1, 2], H @ rho[1, 2], rtol=ROUNDING)

    @settings(max_examples=25, deadline=None)
    @given(
        a=st.floats(-10, 10),
        b=st.floats(-10, 10),
        seed=st.integers(0, 2**32 - 1),
    )
    def test_linearity(self, a: float, b: float, seed: int) -> None:
        rng = np.random.default_rng(seed)
        H = rng.uniform(0, 1, (4, 7))
        x, y = rng.uniform(-1, 1, (2, 7))
        assert_allclose(
            forward(H, a * x + b * y),
            a * forward(H, x) + b * forward(H, y),
            rtol=1e-9,
            atol=1e-9 * (abs(a) + abs(b) + 1),
        )

    def test_errors(self) -> None:
        H = np.ones((2, 3))
        with pytest.raises(ShapeError, match="3 values on the last axis"):
            forward(H, np.ones(4))
        with pytest.raises(NonFiniteError):
            forward(H, np.array([1.0, np.inf, 0.0]))
        with pytest.raises(NonFiniteError):
            forward(np.full((2, 3), np.nan), np.ones(3))
        with pytest.raises(ShapeError, match="\\(m, n\\) matrix"):
            forward(np.ones(3), np.ones(3))

    def test_simulate_adds_seeded_noise(self) -> None:
        H = system_matrix(RIG, GRID)
        rho = np.full((1000, GRID.n), 0.5)
        a = simulate(H, rho, noise={"relative": 0.02}, seed=4)
        b = simulate(H, rho, noise=RelativeNoise(0.02), seed=np.random.default_rng(4))
        assert_allclose(a, b, rtol=0.0)
        clean = forward(H, rho)
        relative = (a - clean) / clean
        assert_allclose(relative.std(), 0.02, rtol=0.05)
        assert_allclose(simulate(H, rho), clean, rtol=0.0)


class TestSimulateExact:
    def test_lambert_is_s_rho_d_sum_E(self) -> None:
        v = simulate_exact(LAMBERT, {"rho_d": 0.4}, RIG, VIEW_DEG, sensitivity=2.0)
        totals = np.array([rays(illumination).E.sum() for illumination in RIG])
        assert_allclose(v, 2.0 * 0.4 * totals, rtol=ROUNDING)
        H = system_matrix(RIG, GRID, sensitivity=2.0)
        assert_allclose(v, forward(H, np.full(GRID.n, 0.4)), rtol=ROUNDING)

    def test_on_grid_rays_match_the_system_matrix(self) -> None:
        # distant sources on grid angles and a measured distribution: the grid is exact
        rig = [DistantSource(30.0), DistantSource(44.0), MeasuredDistribution((0.1,) * GRID.n)]
        params = {"rho_d": 0.2, "rho_s": 0.5, "alpha": 0.1}
        v = simulate_exact(WARD, params, rig, VIEW_DEG, grid=GRID)
        rho = WARD.evaluate(GRID.radians, math.radians(VIEW_DEG), **params)
        assert_allclose(v, forward(system_matrix(rig, GRID), rho), rtol=ROUNDING)

    def test_point_source_closed_form(self) -> None:
        source = PointSource(3.0, 4.0, intensity=5.0)
        params = {"rho_d": 0.1, "rho_s": 0.3, "alpha": 0.2}
        v = simulate_exact("ward", params, [source], VIEW_DEG, sensitivity=1.5)
        theta = math.atan2(3.0, 4.0)
        rho = WARD.evaluate(np.array([theta]), math.radians(VIEW_DEG), **params)[0]
        assert_allclose(v, [1.5 * rho * 5.0 * math.cos(theta) / 25.0], rtol=ROUNDING)

    def test_batches_broadcast(self) -> None:
        params = {
            "rho_d": np.array([[0.1], [0.2]]),
            "rho_s": np.array([0.0, 0.3, 0.6]),
            "alpha": 0.2,
        }
        v = simulate_exact(WARD, params, RIG, VIEW_DEG)
        assert v.shape == (2, 3, len(RIG))
        one = simulate_exact(WARD, {"rho_d": 0.2, "rho_s": 0.6, "alpha": 0.2}, RIG, VIEW_DEG)
        assert_allclose(v[1, 2], one, rtol=ROUNDING)

    def test_noise_is_seeded(self) -> None:
        params = {"rho_d": 0.5}
        a = simulate_exact(LAMBERT, params, RIG, VIEW_DEG, noise={"sigma": 0.01}, seed=1)
        b = simulate_exact(LAMBERT, params, RIG, VIEW_DEG, noise={"sigma": 0.01}, seed=1)
        assert_allclose(a, b, rtol=0.0)
        assert not np.allclose(a, simulate_exact(LAMBERT, params, RIG, VIEW_DEG), rtol=1e-6)

    def test_errors(self) -> None:
        with pytest.raises(ParameterRangeError):
            simulate_exact(LAMBERT, {"rho_d": 2.0}, RIG, VIEW_DEG)
        with pytest.raises(InvalidInputError, match=r"illumination 0: .*give the grid"):
            simulate_exact(LAMBERT, {"rho_d": 0.5}, [MeasuredDistribution((1.0,))], VIEW_DEG)
        with pytest.raises(InvalidInputError, match="at least one"):
            simulate_exact(LAMBERT, {"rho_d": 0.5}, [], VIEW_DEG)
        with pytest.raises(ShapeError, match="view_deg"):
            simulate_exact(LAMBERT, {"rho_d": 0.5}, RIG, [1.0, 2.0])  # type: ignore[arg-type]


class TestCalibrateSensitivity:
    def test_recovers_s_exactly(self) -> None:
        s = 0.37
        L = light_matrix(RIG, GRID)
        white = forward(s * L, np.ones(GRID.n))
        assert_allclose(calibrate_sensitivity(white, L), s, rtol=ROUNDING)

    def test_recovers_s_from_noisy_pixels_of_a_grey_reference(self) -> None:
        s, rho_white, P = 12.0, 0.9, 20_000
        L = light_matrix(RIG, GRID)
        white = simulate(s * L, np.full((P, GRID.n), rho_white), {"relative": 0.02}, seed=3)
        # least squares over P pixels: the error of s is about 0.02 / sqrt(P * m) = 7e-5
        assert_allclose(calibrate_sensitivity(white, L, rho_white=rho_white), s, rtol=1e-3)

    def test_spectral_white_reference(self) -> None:
        L = light_matrix(RIG, GRID)
        rho_white = np.linspace(0.8, 1.0, GRID.n)
        white = forward(2.0 * L, rho_white)
        assert_allclose(calibrate_sensitivity(white, L, rho_white), 2.0, rtol=ROUNDING)

    def test_errors(self) -> None:
        L = light_matrix(RIG, GRID)
        with pytest.raises(ShapeError, match="5 illuminations"):
            calibrate_sensitivity(np.ones(4), L)
        with pytest.raises(NonFiniteError):
            calibrate_sensitivity(np.full(5, np.nan), L)
        with pytest.raises(InvalidInputError, match="no light"):
            calibrate_sensitivity(np.ones(2), np.zeros((2, 3)))
        with pytest.raises(InvalidInputError, match="expected > 0"):
            calibrate_sensitivity(-np.ones(5), L)
        with pytest.raises(InvalidInputError, match="rho_white"):
            calibrate_sensitivity(np.ones(5), L, rho_white=0.0)


class TestWhiteResponse:
    def test_a_grey_diffuser_gives_rho_s_sum_l(self) -> None:
        s, rho_white = 2.5, 0.9
        H = system_matrix(RIG, GRID, sensitivity=s)
        L = light_matrix(RIG, GRID)
        assert_allclose(white_response(H, rho_white), rho_white * s * L.sum(axis=1), rtol=ROUNDING)
        assert_allclose(white_response(H), forward(H, np.ones(GRID.n)), rtol=ROUNDING)

    def test_calibration_inverts_it(self) -> None:
        L = light_matrix(RIG, GRID)
        rho_white = np.linspace(0.8, 1.0, GRID.n)
        white = white_response(0.37 * L, rho_white)
        assert_allclose(calibrate_sensitivity(white, L, rho_white), 0.37, rtol=ROUNDING)

    def test_errors(self) -> None:
        H = system_matrix(RIG, GRID)
        with pytest.raises(InvalidInputError, match="rho_white must be > 0"):
            white_response(H, 0.0)
        with pytest.raises(ShapeError, match=f"\\({GRID.n},\\)"):
            white_response(H, np.ones(3))
        with pytest.raises(NonFiniteError):
            white_response(H, np.nan)


class TestFlatField:
    """Photographs to pixel values in the rig's units: the one normalisation."""

    def test_with_dark_and_white_frames(self) -> None:
        rng = np.random.default_rng(0)
        m, shape = 3, (4, 5, 2)
        raw = rng.integers(100, 4000, size=(m, *shape)).astype(np.uint16)
        dark = rng.integers(0, 50, size=(1, *shape)).astype(np.uint16)
        white = rng.integers(5000, 9000, size=(m, *shape)).astype(np.uint16)
        response = np.array([0.5, 2.0, 4.0])
        v = flat_field(raw, response, dark=dark, white=white)
        expected = (raw - dark.astype(float)) / (white - dark.astype(float))
        expected *= response[:, None, None, None]
        assert v.dtype == np.float32 and v.shape == raw.shape
        assert_allclose(v, expected, rtol=1e-6)

    def test_without_white_the_channel_gain_divides(self) -> None:
        raw = np.full((2, 3, 4, 3), 12.0, dtype=np.float32)
        dark = np.full((2, 3, 4, 3), 2.0, dtype=np.float32)
        v = flat_field(raw, [9.0, 9.0], dark=dark, channel_gain=[1.0, 2.0, 4.0])
        assert_allclose(v[..., 0], 10.0)
        assert_allclose(v[..., 2], 2.5)
        assert_allclose(flat_field(raw, [9.0, 9.0]), raw)  # nothing given: the raw values

    def test_white_not_above_dark_names_the_place(self) -> None:
        raw = np.ones((3, 6, 8, 1))
        white = np.full((3, 6, 8, 1), 5.0)
        white[2, 4, 7, 0] = 1.0  # equal to the dark level
        white[2, 5, 1, 0] = 0.5
        with pytest.raises(FlatFieldError, match=r"white frame 3 .* at 2 samples") as info:
            flat_field(raw, np.ones(3), dark=np.ones((1, 6, 8, 1)), white=white)
        assert (info.value.frame, info.value.position, info.value.count) == (2, (4, 7, 0), 2)

    @pytest.mark.parametrize("bad", [np.nan, np.inf])
    def test_non_finite_samples_name_the_place(self, bad: float) -> None:
        raw = np.ones((3, 6, 8, 1), dtype=np.float32)
        raw[1, 2, 3, 0] = bad
        with pytest.raises(NonFiniteSampleError, match="image 2") as info:
            flat_field(raw, np.ones(3))
        assert (info.value.frame, info.value.position) == (1, (2, 3, 0))

    @pytest.mark.parametrize("dark", [None, np.full((1, 2, 3, 2), 7, np.uint16)])
    def test_integer_frames_skip_no_check_a_gain_needs(self, dark: np.ndarray | None) -> None:
        # integer frames are finite whatever their values (the per-value check is skipped),
        # but a channel gain of 0 (or near it) still makes inf and is still refused
        raw = np.full((2, 2, 3, 2), 65535, dtype=np.uint16)
        v = flat_field(raw, [1.0, 1.0], dark=dark, channel_gain=[1.0, 2.0])
        assert_allclose(v[..., 1], (65535.0 - (0 if dark is None else 7)) / 2.0)
        for gain in ([1.0, 0.0], [1.0, 1e-40], [1.0, np.nan]):
            with pytest.raises(NonFiniteSampleError, match="image 1"):
                flat_field(raw, [1.0, 1.0], dark=dark, channel_gain=gain)


class TestConditionNumber:
    @settings(max_examples=20, deadline=None)
    @given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2**31))
    def test_is_numpys(self, m: int, n: int, seed: int) -> None:
        H = np.random.default_rng(seed).normal(size=(m, n))
        assert_allclose(condition_number(H), np.linalg.cond(H), rtol=1e-10)

    def test_singular_is_inf(self) -> None:
        assert condition_number(np.diag([1.0, 0.0])) == math.inf
        assert singular_value_ratio([]) == math.inf
        assert singular_value_ratio([3.0, 1.5]) == 2.0
