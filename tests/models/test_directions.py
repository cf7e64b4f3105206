"""Tests of models.directions: hemisphere domains, solid angles, ray weights."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose, assert_array_equal

from models.directions import DirectionSet, direction_weights, distribution, hemisphere
from models.errors import (
    GridError,
    InvalidInputError,
    NonFiniteError,
    RayOffGridError,
    ShapeError,
)
from models.grid import MAX_GRID_SIZE

ROUNDING = 1e-12
"""Sums and solves of O(1) float64 values over a few thousand terms."""

OCTAHEDRON_TOP = [[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _random_upper(rng: np.random.Generator, count: int, min_z: float = 0.0) -> np.ndarray:
    # uniform on the spherical cap z >= min_z: z uniform in [min_z, 1]
    z = rng.uniform(min_z, 1.0, count)
    phi = rng.uniform(0.0, 2.0 * np.pi, count)
    s = np.sqrt(1.0 - z * z)
    return np.stack((s * np.cos(phi), s * np.sin(phi), z), axis=1)


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


class TestHemisphere:
    @pytest.mark.parametrize("resolution", [90, 30, 10, 5, 3, 2.5, 1])
    def test_unit_upper_and_solid_angles_sum_to_two_pi(self, resolution: float) -> None:
        domain = hemisphere(resolution)
        assert_allclose(np.linalg.norm(domain.vectors, axis=1), 1.0, rtol=ROUNDING)
        assert np.all(domain.vectors[:, 2] >= 0.0)
        assert np.all(domain.solid_angles > 0.0)
        assert_allclose(domain.solid_angles.sum(), 2.0 * np.pi, rtol=ROUNDING)

    def test_count_at_three_degrees_is_two_pi_over_delta_squared(self) -> None:
        # cells of about delta^2 sr: 2 pi / (3 deg)^2 = 2,292 on the hemisphere (the full
        # sphere would hold twice as many); the horizon ring's half-cells add ~60
        domain = hemisphere(3)
        expected = 2.0 * np.pi / math.radians(3.0) ** 2
        assert 0.98 * expected <= domain.n <= 1.05 * expected

    @pytest.mark.parametrize("resolution", [15, 5, 3])
    def test_near_uniform(self, resolution: float) -> None:
        # bulk cells of delta^2, the zenith cap pi delta^2 / 4, horizon cells delta^2 / 2
        solid = hemisphere(resolution).solid_angles
        assert solid.max() / solid.min() < 2.3
        delta2 = math.radians(resolution) ** 2
        assert_allclose(np.median(solid), delta2, rtol=0.05)

    @pytest.mark.parametrize("resolution", [10, 5, 3])
    def test_resolution_respected(self, resolution: float) -> None:
        domain = hemisphere(resolution)
        # nearest-neighbour spacing: each direction's closest other one is about delta away
        cosines = domain.vectors @ domain.vectors.T
        np.fill_diagonal(cosines, -1.0)
        nearest = np.degrees(np.arccos(np.clip(cosines.max(axis=1), -1, 1)))
        assert nearest.max() <= 1.05 * resolution
        assert nearest.min() >= 0.6 * resolution
        # covering: no direction of the hemisphere is farther than ~delta / sqrt(2) from
        # the domain (the largest hole), sampled at random
        probes = _random_upper(np.random.default_rng(0), 20_000)
        hole = np.degrees(np.arccos(np.clip((probes @ domain.vectors.T).max(axis=1), -1, 1)))
        assert hole.max() <= 0.8 * resolution

    def test_same_resolution_same_set_in_same_order(self) -> None:
        first, second = hemisphere(4), hemisphere(4.0)
        assert_array_equal(first.vectors, second.vectors)
        assert first == second and hash(first) == hash(second)
        assert first != hemisphere(5)

    def test_zenith_first_and_horizon_ring_last(self) -> None:
        domain = hemisphere(10)
        assert_array_equal(domain.vectors[0], [0.0, 0.0, 1.0])
        horizon = domain.vectors[:, 2] == 0.0
        assert horizon.sum() == 36
        assert np.all(horizon[-36:])

    def test_band_solid_angles_agree_with_voronoi_cells(self) -> None:
        # the closed-form band cells against the Voronoi cells of the same directions
        domain = hemisphere(5)
        voronoi = DirectionSet.from_vectors(domain.vectors)
        assert_allclose(voronoi.solid_angles.sum(), 2.0 * np.pi, rtol=ROUNDING)
        assert_allclose(voronoi.solid_angles, domain.solid_angles, rtol=0.25)
        assert_allclose(
            np.sort(voronoi.solid_angles)[len(domain.solid_angles) // 2],
            np.median(domain.solid_angles),
            rtol=0.05,
        )

    @pytest.mark.parametrize("bad", [0, -1, 90.5, float("nan"), float("inf"), "3", True, None])
    def test_bad_resolution(self, bad: object) -> None:
        with pytest.raises(GridError, match="resolution_deg"):
            hemisphere(bad)  # type: ignore[arg-type]

    def test_too_fine(self) -> None:
        with pytest.raises(GridError, match=str(MAX_GRID_SIZE)):
            hemisphere(0.3)

    def test_spec_round_trip_and_pickle(self) -> None:
        domain = DirectionSet.from_spec({"hemisphere": {"resolution_deg": 7.5}})
        assert domain.to_spec() == {"hemisphere": {"resolution_deg": 7.5}}
        assert DirectionSet.from_spec(domain.to_spec()) == domain
        assert pickle.loads(pickle.dumps(domain)) == domain
        assert DirectionSet.from_spec(domain) is domain

    def test_immutable(self) -> None:
        domain = hemisphere(30)
        with pytest.raises(ValueError, match="read-only"):
            domain.vectors[0, 0] = 1.0
        with pytest.raises(ValueError, match="read-only"):
            domain.solid_angles[0] = 1.0
        with pytest.raises(AttributeError, match="immutable"):
            domain.n = 3  # type: ignore[misc]


class TestExplicit:
    def test_octahedron_top_closed_form(self) -> None:
        # with the mirror image (0, 0, -1) these are the octahedron's six vertices, whose
        # Voronoi cells are the cube's six faces: 4 pi / 6 each; a horizon cell straddles
        # the horizon, half of it above
        domain = DirectionSet(OCTAHEDRON_TOP)
        assert_allclose(domain.solid_angles, [4 * np.pi / 6] + [2 * np.pi / 6] * 4, rtol=1e-9)

    def test_normalises(self) -> None:
        domain = DirectionSet.from_vectors([[0, 0, 5], [2, 0, 0], [0, 3, 0], [-1, -1, 1]])
        assert_allclose(np.linalg.norm(domain.vectors, axis=1), 1.0, rtol=ROUNDING)
        assert_allclose(domain.vectors[3], np.array([-1, -1, 1]) / np.sqrt(3), rtol=ROUNDING)

    def test_spec_is_unit_vectors(self) -> None:
        domain = DirectionSet.from_spec([[0, 0, 2], [1, 0, 0], [0, 1, 0], [-1, 0, 0]])
        spec = domain.to_spec()
        assert isinstance(spec, list) and spec[0] == [0.0, 0.0, 1.0]
        assert DirectionSet.from_spec(spec) == domain

    @settings(max_examples=25, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1))
    def test_rebuilt_from_its_spec_bit_for_bit(self, seed: int) -> None:
        raw = _random_upper(np.random.default_rng(seed), 40, min_z=0.1)
        raw *= np.random.default_rng(seed).uniform(0.1, 10.0, (40, 1))
        domain = DirectionSet(raw)
        again = DirectionSet.from_spec(domain.to_spec())
        assert_array_equal(again.vectors, domain.vectors)
        assert_array_equal(pickle.loads(pickle.dumps(domain)).vectors, domain.vectors)

    @settings(max_examples=25, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), count=st.integers(8, 300))
    def test_random_sets_solid_angles_positive_sum_two_pi(self, seed: int, count: int) -> None:
        points = _random_upper(np.random.default_rng(seed), count, min_z=0.05)
        domain = DirectionSet(points)
        assert np.all(domain.solid_angles > 0.0)
        assert_allclose(domain.solid_angles.sum(), 2.0 * np.pi, rtol=ROUNDING)

    @pytest.mark.parametrize(
        ("vectors", "match"),
        [
            ([[0, 0, 1], [1, 0, 0], [0, 1, float("nan")]], "NaN"),
            ([[0, 0, 1], [1, 0, 0], [0, 0, 0]], "zero vector"),
            ([[0, 0, 1], [1, 0, 0], [0, 1, -0.1]], "below the horizon"),
            ([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 3]], "0 and 3 are the same"),
            ([[0, 0, 1], [1, 0, 0]], "at least 3"),
            ([[0, 0, 1, 0]], "shape"),
            ("up", "real number"),
            ([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], "Voronoi"),
        ],
    )
    def test_refused(self, vectors: object, match: str) -> None:
        with pytest.raises(GridError, match=match):
            DirectionSet.from_vectors(vectors)  # type: ignore[arg-type]

    @pytest.mark.parametrize(
        "spec",
        [{"hemisphere": {}}, {"hemisphere": 3}, {"resolution_deg": 3}, {"hemisphere": {"r": 3}}],
    )
    def test_bad_spec(self, spec: object) -> None:
        with pytest.raises(GridError, match="hemisphere"):
            DirectionSet.from_spec(spec)  # type: ignore[arg-type]

    def test_string_spec(self) -> None:
        with pytest.raises(GridError, match="string"):
            DirectionSet.from_spec("hemisphere")  # type: ignore[arg-type]


DOMAINS = {
    "octahedron": DirectionSet(OCTAHEDRON_TOP),
    "hemisphere_10": hemisphere(10),
    "hemisphere_3": hemisphere(3),
}


class TestDirectionWeights:
    @pytest.mark.parametrize("name", DOMAINS)
    def test_exact_on_domain_directions(self, name: str) -> None:
        domain = DOMAINS[name]
        weights = direction_weights(domain, domain.vectors)
        assert weights.shape == (domain.n, domain.n)
        assert weights.nnz == domain.n  # one weight per row, nothing else
        assert_array_equal(weights.toarray(), np.eye(domain.n))

    @pytest.mark.parametrize("name", DOMAINS)
    def test_rows_sum_to_one_non_negative_at_most_three(self, name: str) -> None:
        domain = DOMAINS[name]
        rays = _random_upper(np.random.default_rng(1), 5000)
        weights = direction_weights(domain, rays)
        assert np.all(weights.data >= 0.0)
        assert_allclose(np.asarray(weights.sum(axis=1)), 1.0, rtol=ROUNDING)
        assert np.all(np.diff(weights.indptr) <= 3)

    @pytest.mark.parametrize("name", DOMAINS)
    def test_linear_precision_of_the_crossing_point(self, name: str) -> None:
        # sum_j a_j w_j is the ray's crossing point with its flat triangle: parallel to
        # the ray, of length cos(r) <= t <= 1 (r the triangle's circumradius)
        domain = DOMAINS[name]
        rays = _random_upper(np.random.default_rng(2), 3000)
        crossing = direction_weights(domain, rays) @ domain.vectors
        length = np.linalg.norm(crossing, axis=1)
        assert_allclose(crossing / length[:, None], rays, atol=1e-12)
        assert np.all(length <= 1.0 + ROUNDING)

    @pytest.mark.parametrize(("resolution", "bound"), [(10, 0.01), (3, 1e-3)])
    def test_linear_functions_reproduced_to_order_resolution_squared(
        self, resolution: float, bound: float
    ) -> None:
        # f(w) = g . w: the weighted sum is f(w) / t with 1 - t ~ r^2 / 2 at most
        domain = hemisphere(resolution)
        rng = np.random.default_rng(3)
        rays = _random_upper(rng, 3000)
        g = rng.normal(size=3)
        estimate = direction_weights(domain, rays) @ (domain.vectors @ g)
        assert np.max(np.abs(estimate - rays @ g)) <= bound * np.linalg.norm(g)

    @settings(max_examples=50, deadline=None)
    @given(
        w=arrays(
            np.float64,
            (7, 3),
            elements=st.floats(-1, 1, allow_nan=False, allow_infinity=False, width=64),
        )
    )
    def test_property_rows_sum_to_one_and_point_along_the_ray(self, w: np.ndarray) -> None:
        w = w.copy()
        w[:, 2] = np.abs(w[:, 2])
        w = w[np.linalg.norm(w, axis=1) > 1e-6]
        if not len(w):
            return
        domain = DOMAINS["hemisphere_10"]
        weights = direction_weights(domain, w)
        assert np.all(weights.data >= 0.0)
        assert_allclose(np.asarray(weights.sum(axis=1)), 1.0, rtol=ROUNDING)
        crossing = weights @ domain.vectors
        assert_allclose(_unit(crossing), _unit(w), atol=1e-9)

    @settings(max_examples=25, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), count=st.integers(6, 200))
    def test_property_explicit_domes(self, seed: int, count: int) -> None:
        # a random dome down to 30 degrees elevation with the zenith: rays inside its
        # hull are split along themselves with weights summing to 1; rays below its
        # lowest direction are refused, never dropped
        rng = np.random.default_rng(seed)
        dome = np.vstack(([0.0, 0.0, 1.0], _random_upper(rng, count, min_z=0.5)))
        domain = DirectionSet(dome)
        rays = dome[rng.integers(0, len(dome), 50)] + dome[rng.integers(0, len(dome), 50)]
        rays = rays[np.linalg.norm(rays, axis=1) > 1e-6]
        weights = direction_weights(domain, rays)
        assert_allclose(np.asarray(weights.sum(axis=1)), 1.0, rtol=ROUNDING)
        assert np.all(weights.data >= 0.0)
        assert_allclose(_unit(weights @ domain.vectors), _unit(rays), atol=1e-9)
        low = np.array([[1.0, 0.0, 0.9 * domain.vectors[:, 2].min()]])
        with pytest.raises(RayOffGridError):
            direction_weights(domain, low)

    def test_octahedron_closed_form(self) -> None:
        # the ray (1, 1, 1) crosses the face (z, x, y) at its centroid
        weights = direction_weights(DOMAINS["octahedron"], [[1, 1, 1], [1, 0, 1], [1, -1, 0]])
        assert_allclose(
            weights.toarray(),
            [[1 / 3, 1 / 3, 1 / 3, 0, 0], [0.5, 0.5, 0, 0, 0], [0, 0.5, 0, 0, 0.5]],
            rtol=ROUNDING,
            atol=ROUNDING,
        )

    def test_horizon_rays_are_inside_a_full_hemisphere(self) -> None:
        domain = hemisphere(5)
        phi = np.linspace(0, 2 * np.pi, 1001)
        rays = np.stack((np.cos(phi), np.sin(phi), np.zeros_like(phi)), axis=1)
        weights = direction_weights(domain, rays)
        assert_allclose(np.asarray(weights.sum(axis=1)), 1.0, rtol=ROUNDING)
        # only horizon directions carry a horizon ray
        used = np.unique(weights.indices)
        assert np.all(domain.vectors[used, 2] == 0.0)

    def test_below_the_lowest_ring_is_refused(self) -> None:
        # a dome whose lowest ring is at 20 degrees elevation
        elevation = np.radians([90, 50, 50, 50, 50, 20, 20, 20, 20, 20, 20])
        azimuth = np.radians([0, 0, 90, 180, 270, 0, 60, 120, 180, 240, 300])
        dome = np.stack(
            (
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation),
            ),
            axis=1,
        )
        domain = DirectionSet(dome)
        inside = direction_weights(domain, [[0.1, 0.2, 1.0]])
        assert_allclose(inside.sum(), 1.0, rtol=ROUNDING)
        low = [math.cos(math.radians(5)), 0.0, math.sin(math.radians(5))]
        with pytest.raises(RayOffGridError, match=r"1 ray\(s\).*first ray 1.*elevation 5"):
            direction_weights(domain, [[0.0, 0.0, 1.0], low])
        with pytest.raises(RayOffGridError, match="elevation -30"):
            direction_weights(domain, [[0.0, math.cos(0.5236), -0.5]])

    def test_a_domain_to_one_side(self) -> None:
        # directions only towards +x (a hand-held RTI session from one side): rays
        # between them are split, rays from the other side refused
        rng = np.random.default_rng(5)
        side = _random_upper(rng, 400, min_z=0.2)
        side = side[side[:, 0] > 0.3]
        domain = DirectionSet(side)
        inside = side[:50] + side[50:100]
        assert_allclose(
            np.asarray(direction_weights(domain, inside).sum(axis=1)), 1.0, rtol=ROUNDING
        )
        with pytest.raises(RayOffGridError, match="first ray 0"):
            direction_weights(domain, [[-0.5, 0.0, 0.8]])

    def test_a_ray_on_the_boundary_edge_is_kept(self) -> None:
        # a ray on the geodesic between two neighbours of the lowest ring lies on the
        # domain's edge: it is inside (weights on those two), not dropped
        vectors = np.array(
            [[0, 0, 1], [1, 0, 0.5], [0, 1, 0.5], [-1, 0, 0.5], [0, -1, 0.5]], dtype=float
        )
        domain = DirectionSet(vectors)
        ray = domain.vectors[1] + domain.vectors[2]
        weights = direction_weights(domain, ray).toarray()[0]
        assert_allclose(weights, [0, 0.5, 0.5, 0, 0], atol=ROUNDING)

    def test_single_ray_and_shapes(self) -> None:
        domain = DOMAINS["octahedron"]
        assert direction_weights(domain, [0, 0, 2]).shape == (1, 5)
        with pytest.raises(ShapeError, match=r"\(K, 3\)"):
            direction_weights(domain, [[0, 0, 1, 0]])
        with pytest.raises(NonFiniteError):
            direction_weights(domain, [[0, 0, np.inf]])
        with pytest.raises(InvalidInputError, match="zero vector"):
            direction_weights(domain, [[0, 0, 1], [0, 0, 0]])
        with pytest.raises(InvalidInputError, match="DirectionSet"):
            direction_weights(np.eye(3), [[0, 0, 1]])  # type: ignore[arg-type]


class TestDistribution:
    def test_energy_and_linear_functions(self) -> None:
        domain = hemisphere(3)
        rng = np.random.default_rng(4)
        rays = _random_upper(rng, 49)
        E = rng.uniform(0.5, 2.0, 49)
        l_i = distribution(domain, rays, E)
        assert l_i.shape == (domain.n,)
        assert np.all(l_i >= 0.0)
        assert_allclose(l_i.sum(), E.sum(), rtol=ROUNDING)
        g = rng.normal(size=3)
        # l . f against sum_k E_k f(w_k) for f = g . w, to O(delta^2)
        assert_allclose(l_i @ (domain.vectors @ g), E @ (rays @ g), atol=1e-3 * E.sum())

    def test_exact_on_domain_directions_and_rgb(self) -> None:
        domain = hemisphere(10)
        E = np.array([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5]])
        l_i = distribution(domain, domain.vectors[[4, 9]], E)
        expected = np.zeros((domain.n, 3))
        expected[4], expected[9] = E
        assert_array_equal(l_i, expected)

    def test_same_direction_adds(self) -> None:
        domain = DOMAINS["octahedron"]
        l_i = distribution(domain, [[0, 0, 1], [0, 0, 3]], [1.0, 2.0])
        assert_allclose(l_i, [3.0, 0, 0, 0, 0], rtol=ROUNDING)

    def test_refused(self) -> None:
        domain = DOMAINS["octahedron"]
        with pytest.raises(ShapeError, match="K = 2"):
            distribution(domain, [[0, 0, 1], [1, 0, 1]], [1.0])
        with pytest.raises(InvalidInputError, match="ray 1"):
            distribution(domain, [[0, 0, 1], [1, 0, 1]], [1.0, -1.0])
        with pytest.raises(NonFiniteError):
            distribution(domain, [[0, 0, 1]], [np.nan])
        with pytest.raises(RayOffGridError):
            distribution(domain, [[0, 0, -1]], [1.0])
