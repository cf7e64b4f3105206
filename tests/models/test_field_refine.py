"""Tests of models.field_refine: normals and albedo refined by Lambertian least squares,
against closed forms (Lambertian and Ward fields at tilted normals)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.directions import distribution, hemisphere
from models.errors import InvalidInputError, NonFiniteError, ShapeError
from models.field_maps import normals_albedo
from models.field_refine import light_view, refine_normals, refine_normals_at_lights
from models.reflectance import reflectance_field

DOMAIN = hemisphere(3)

ROUNDING_NORMAL = 1e-9
"""Lambertian fields: the least squares is exact on the lit directions, so the refined
normal is the truth to float64 rounding of sums over ~2,000 directions (measured ~1e-15)."""

ROUNDING_ALBEDO_REL = 1e-9

WARD_REFINED_DEG = 1.0
"""Ward fields (lobe alpha 0.2) at tilts 10-50 degrees: the refined normal's bound
(measured at most 0.36 degree, where the moment errs by 1.1-14.4 degrees)."""

DOME_WARD_DEG = 0.3
"""Ward fields (rho_s 0.05, alpha 0.2) at tilts 10-50 degrees seen by a 49-light dome:
the refined normal's bound (measured at most 0.23 degree; the moment 1.1-4.0)."""

DOME_AGREE_DEG = 0.1
"""The same on the lights and on the seen directions (measured at most 0.08 degree)."""

WARD_ALBEDO_REL = 0.03
"""Ward fields: the refined albedo against rho_d (the lobe's tails outside the 40-degree
cone add a little; measured within 1.8 %)."""


def _normal(tilt_deg: float, azimuth: float = 0.7) -> np.ndarray:
    t = np.radians(tilt_deg)
    return np.array([np.sin(t) * np.cos(azimuth), np.sin(t) * np.sin(azimuth), np.cos(t)])


def _error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


class TestRefineNormals:
    def test_lambertian_fields_unchanged(self) -> None:
        tilts = [0.0, 20.0, 45.0, 70.0, 85.0]
        normals = np.array([_normal(t, 0.3 * i) for i, t in enumerate(tilts)])
        albedo = np.array([0.2, 0.5, 0.9, 1.0, 0.7])
        f = reflectance_field("lambert", DOMAIN.vectors, normals, rho_d=albedo)
        refined, a = refine_normals(f, DOMAIN)
        assert_allclose(refined, normals, atol=ROUNDING_NORMAL)
        assert_allclose(a, albedo, rtol=ROUNDING_ALBEDO_REL)

    @pytest.mark.parametrize("rho_s", [0.05, 0.2])
    def test_ward_lobe_much_closer_than_moment(self, rho_s: float) -> None:
        tilts = [10.0, 20.0, 30.0, 40.0, 50.0]
        normals = np.array([_normal(t) for t in tilts])
        f = np.stack(
            [
                reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.6, rho_s=rho_s, alpha=0.2)
                for n in normals
            ]
        )
        moment, _ = normals_albedo(f, DOMAIN)
        refined, albedo = refine_normals(f, DOMAIN)
        before, after = _error_deg(moment, normals), _error_deg(refined, normals)
        assert np.all(after < WARD_REFINED_DEG), after
        assert np.all(after < before / 3), (before, after)
        assert_allclose(albedo, 0.6, rtol=WARD_ALBEDO_REL)

    def test_seen_directions_only(self) -> None:
        # a field that is the truth where the lights reach and garbage elsewhere
        n = _normal(30.0)
        f = reflectance_field("lambert", DOMAIN.vectors, n, rho_d=0.8)
        seen = DOMAIN.vectors[:, 2] > np.cos(np.radians(60.0))
        f = np.where(seen, f, 5.0)
        refined, albedo = refine_normals(f, DOMAIN, seen=seen)
        assert_allclose(refined, n, atol=ROUNDING_NORMAL)
        assert_allclose(albedo, 0.8, rtol=ROUNDING_ALBEDO_REL)
        only_seen = refine_normals(f[seen], DOMAIN, _normal(33.0), seen=seen)
        assert_allclose(only_seen[0], n, atol=ROUNDING_NORMAL)  # the seen values alone
        assert_allclose(only_seen[1], 0.8, rtol=ROUNDING_ALBEDO_REL)
        with pytest.raises(ShapeError):  # the seen values alone need a start
            refine_normals(f[seen], DOMAIN, seen=seen)
        unmasked, _ = refine_normals(f, DOMAIN, normals=n)
        assert _error_deg(unmasked, n) > 1.0

    def test_batch_shape_and_float32(self) -> None:
        normals = np.array([[_normal(10.0), _normal(40.0)], [_normal(0.0), _normal(60.0)]])
        f = reflectance_field("lambert", DOMAIN.vectors, normals.reshape(-1, 3), rho_d=0.5)
        f = f.reshape(2, 2, DOMAIN.n).astype(np.float32)
        refined, albedo = refine_normals(f, DOMAIN)
        assert refined.shape == (2, 2, 3) and albedo.shape == (2, 2)
        assert refined.dtype == np.float32 and albedo.dtype == np.float32
        assert_allclose(refined, normals, atol=1e-5)  # float32 fields
        assert_allclose(albedo, 0.5, rtol=1e-5)

    def test_zero_iterations_keep_the_start(self) -> None:
        n = _normal(25.0)
        f = reflectance_field("lambert", DOMAIN.vectors, n, rho_d=0.4)
        start = _normal(27.0)
        refined, albedo = refine_normals(f, DOMAIN, start, iterations=0)
        assert_allclose(refined, start, atol=1e-15)
        # the projection on a normal 2 degrees off: near 0.4, not it
        assert 0.0 < abs(float(albedo) - 0.4) < 0.02
        _, albedo = refine_normals(f, DOMAIN, start, iterations=1)
        assert_allclose(albedo, 0.4, rtol=ROUNDING_ALBEDO_REL)

    def test_too_few_directions_keep_the_normal(self) -> None:
        n = _normal(20.0)
        f = reflectance_field("lambert", DOMAIN.vectors, n, rho_d=0.4)
        seen = np.zeros(DOMAIN.n, dtype=bool)
        seen[:3] = True
        start = _normal(22.0)
        refined, _ = refine_normals(f, DOMAIN, start, seen=seen)
        assert_allclose(refined, start, atol=1e-15)

    def test_bad_input(self) -> None:
        f = reflectance_field("lambert", DOMAIN.vectors, _normal(10.0), rho_d=0.4)
        with pytest.raises(InvalidInputError):
            refine_normals(f, np.eye(3))
        with pytest.raises(ShapeError):
            refine_normals(f[:-1], DOMAIN)
        with pytest.raises(ShapeError):
            refine_normals(f, DOMAIN, np.zeros((2, 3)))
        with pytest.raises(NonFiniteError):
            refine_normals(np.where(np.arange(DOMAIN.n) == 5, np.nan, f), DOMAIN)
        with pytest.raises(InvalidInputError, match="seen"):
            refine_normals(f, DOMAIN, seen=np.ones(DOMAIN.n))
        with pytest.raises(InvalidInputError, match="mirror_deg"):
            refine_normals(f, DOMAIN, mirror_deg=90.0)
        with pytest.raises(InvalidInputError, match="shadow_cos"):
            refine_normals(f, DOMAIN, shadow_cos=-0.1)
        with pytest.raises(InvalidInputError, match="iterations"):
            refine_normals(f, DOMAIN, iterations=-1)
        with pytest.raises(InvalidInputError, match="camera"):
            refine_normals(f, DOMAIN, camera=(0.0, 0.0, 0.0))


def _dome() -> np.ndarray:
    """49 directional lights on rings 15-60 degrees from the camera and the zenith."""
    out = [[0.0, 0.0, 1.0]]
    for tilt, count in [(15.0, 6), (30.0, 12), (45.0, 14), (60.0, 16)]:
        for k in range(count):
            out.append(_normal(tilt, 2 * np.pi * (k + 0.5 * (count % 2)) / count))
    return np.array(out)


DOME = light_view(np.stack([distribution(DOMAIN, [d], [1.0]) for d in _dome()]), DOMAIN)


def _reference(g: np.ndarray, view, start: np.ndarray, iterations: int = 6):  # type: ignore[no-untyped-def]
    """The Lambertian steps of `refine_normals_at_lights` written per pixel, plainly."""
    L, q = view.directions, view.weights
    u = L / np.linalg.norm(L, axis=1, keepdims=True)
    c, cos_mirror = np.array([0.0, 0.0, 1.0]), np.cos(np.radians(40.0))
    normals, albedo = [], []
    for values, n in zip(g, start, strict=True):
        n = n / np.linalg.norm(n)
        for _ in range(iterations + 1):
            keep = (u @ n > 0.1) & (u @ (2 * (n @ c) * n - c) < cos_mirror)
            G = (q[keep, None] * L[keep]).T @ L[keep]
            y = (q[keep] * values[keep]) @ L[keep]
            if _ == iterations or keep.sum() < 6:
                break
            b = np.linalg.solve(G, y)
            n = b / np.linalg.norm(b)
        normals.append(n)
        albedo.append(n @ y / (n @ G @ n))
    return np.array(normals), np.array(albedo)


class TestRefineAtLights:
    """`refine_normals_at_lights`: the least squares on what a 49-light dome sees."""

    def test_light_view_of_directional_lights(self) -> None:
        assert_allclose(DOME.average.sum(axis=1), 1.0, rtol=1e-12)
        # weights that sum to 1 keep the direction of the sum, not its length
        length = np.linalg.norm(DOME.directions, axis=1)
        assert np.all((length <= 1 + 1e-12) & (length > 1 - 6.4e-4))
        assert_allclose(DOME.directions / length[:, None], _dome(), atol=1e-9)
        assert np.all((DOME.weights > 0.5 * DOMAIN.solid_angles.min()) &
                      (DOME.weights < 2 * DOMAIN.solid_angles.max()))  # fmt: skip

    def test_lambertian_fields_exact(self) -> None:
        tilts = [0.0, 20.0, 45.0, 60.0, 70.0]
        normals = np.array([_normal(t, 0.3 * i) for i, t in enumerate(tilts)])
        albedo = np.array([0.2, 0.5, 0.9, 1.0, 0.7])
        f = reflectance_field("lambert", DOMAIN.vectors, normals, rho_d=albedo)
        refined, a = refine_normals_at_lights(f @ DOME.average.T, DOME)
        assert_allclose(refined, normals, atol=ROUNDING_NORMAL)
        assert_allclose(a, albedo, rtol=ROUNDING_ALBEDO_REL)

    @pytest.mark.parametrize("rho_s", [0.05, 0.2])
    def test_steps_are_the_plain_least_squares(self, rho_s: float) -> None:
        # Ward fields whose masks change over the steps (the lobe, the shadow's edge):
        # the batched steps, with rows leaving at their fixed point, are the plain ones
        rng = np.random.default_rng(3)
        tilts, azimuths = rng.uniform(0, 70, 40), rng.uniform(0, 6.3, 40)
        normals = np.array([_normal(t, a) for t, a in zip(tilts, azimuths, strict=True)])
        f = np.stack([reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.6, rho_s=rho_s,
                                        alpha=0.2) for n in normals])  # fmt: skip
        g = f @ DOME.average.T
        start, _ = normals_albedo(f, DOMAIN)
        want_n, want_a = _reference(g, DOME, start)
        got_n, got_a = refine_normals_at_lights(g, DOME, start)
        assert_allclose(got_n, want_n, atol=ROUNDING_NORMAL)
        assert_allclose(got_a, want_a, rtol=ROUNDING_ALBEDO_REL)
        assert np.mean(_error_deg(start, normals)) > 1.0  # the start was off: steps ran
        in_32, a_32 = refine_normals_at_lights(g.astype(np.float32), DOME, start)
        assert in_32.dtype == np.float32 and a_32.dtype == np.float32
        # float32 sums over 49 lights (a mask may flip at a boundary, rarely)
        close = np.abs(in_32 - want_n).max(axis=1) < 1e-5
        assert close.mean() >= 0.9, np.abs(in_32 - want_n).max(axis=1)

    def test_ward_lobe_as_the_seen_directions(self) -> None:
        normals = np.array([_normal(t) for t in [10.0, 20.0, 30.0, 40.0, 50.0]])
        f = np.stack([reflectance_field("ward", DOMAIN.vectors, n, rho_d=0.6, rho_s=0.05,
                                        alpha=0.2) for n in normals])  # fmt: skip
        moment, _ = normals_albedo(f, DOMAIN)
        seen = DOME.average.sum(axis=0) > 0
        at_seen, _ = refine_normals(f, DOMAIN, moment, seen=seen)
        refined, albedo = refine_normals_at_lights(f @ DOME.average.T, DOME, moment)
        before, after = _error_deg(moment, normals), _error_deg(refined, normals)
        assert np.all(after < DOME_WARD_DEG), after
        assert np.all(after < before / 3), (before, after)
        assert np.all(_error_deg(refined, at_seen) < DOME_AGREE_DEG)
        assert_allclose(albedo, 0.6, rtol=WARD_ALBEDO_REL)

    def test_default_start_and_shapes(self) -> None:
        n = np.array([[_normal(10.0), _normal(40.0)], [_normal(0.0), _normal(60.0)]])
        f = reflectance_field("lambert", DOMAIN.vectors, n.reshape(-1, 3), rho_d=0.5)
        g = (f @ DOME.average.T).reshape(2, 2, -1)
        refined, albedo = refine_normals_at_lights(g, DOME)  # from Woodham's start
        assert refined.shape == (2, 2, 3) and albedo.shape == (2, 2)
        assert_allclose(refined, n, atol=ROUNDING_NORMAL)
        kept, _ = refine_normals_at_lights(g, DOME, np.broadcast_to(_normal(5.0), (2, 2, 3)),
                                           iterations=0)  # fmt: skip
        assert_allclose(kept, np.broadcast_to(_normal(5.0), (2, 2, 3)), atol=1e-15)

    def test_bad_input(self) -> None:
        g = np.ones((2, 49))
        with pytest.raises(ShapeError):
            refine_normals_at_lights(np.ones((2, 48)), DOME)
        with pytest.raises(ShapeError):
            refine_normals_at_lights(g, DOME, np.zeros((3, 3)))
        with pytest.raises(NonFiniteError):
            refine_normals_at_lights(np.where(np.arange(49) == 3, np.inf, g), DOME)
        with pytest.raises(InvalidInputError, match="mirror_deg"):
            refine_normals_at_lights(g, DOME, mirror_deg=-1.0)
        with pytest.raises(InvalidInputError, match="DirectionSet"):
            light_view(np.ones((2, 3)), np.eye(3))
        with pytest.raises(ShapeError):
            light_view(np.ones((2, 3)), DOMAIN)
        with pytest.raises(InvalidInputError, match="reach no direction"):
            light_view(np.zeros((2, DOMAIN.n)), DOMAIN)
        with pytest.raises(InvalidInputError, match="non-negative"):
            light_view(-np.ones((2, DOMAIN.n)), DOMAIN)
