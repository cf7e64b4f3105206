"""Hemisphere incidence domains: sets of light directions with their solid angles.

On a hemisphere rig (issue 18) the BRDF's reflectance field f and every light
distribution l_i are vectors over a set of n incidence directions w_1, ..., w_n above the
object, in the hemisphere frame: x to the right of the image, y towards the image's
top row, +z out of the object's mean surface. A ray of irradiance E from a direction w
that is not one of them is split between the domain directions around it, with weights
that sum to 1, so that none of its irradiance is dropped.

Offers
------
- `DirectionSet`: an immutable set of unit vectors (n, 3) with z >= 0 and their solid
  angles (n,) summing to 2 pi, built by `DirectionSet.from_resolution` (alias
  `hemisphere`), `DirectionSet.from_vectors` or `DirectionSet.from_spec` (the rig JSON's
  ``directions``: ``{"hemisphere": {"resolution_deg": r}}`` or a list of vectors).
- `hemisphere(resolution_deg)`: the near-uniform set at a resolution in degrees.
- `direction_weights(domain, w)`: the split of rays w (K, 3) over the domain, a sparse
  (K, n) matrix, barycentric on the spherical Delaunay triangulation of the domain.
- `direction_facets(domain, w)`: the triangle each ray passes through, its vertices and
  the transform to its barycentric coordinates (for callers that move rays smoothly).
- `distribution(domain, directions, irradiance)`: rays' irradiance summed onto the
  domain, a light distribution l_i (n,) or (n, C).

References
----------
The near-uniform set is a zonal (ring) construction in the manner of Leopardi's
recursive zonal equal-area partition (P. Leopardi, "A partition of the unit sphere into
regions of equal area and small diameter", ETNA 25, 2006): rings of equal angular width,
each divided into cells of equal area. Solid angles of explicit sets are the areas of
their spherical Voronoi cells (scipy.spatial.SphericalVoronoi, Caroli et al. 2009),
the triangulation the facets of their convex hull (Qhull, scipy.spatial.ConvexHull).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.sparse
import scipy.spatial
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, number
from models.errors import GridError, InvalidInputError, RayOffGridError, ShapeError
from models.grid import MAX_GRID_SIZE

__all__ = [
    "DirectionSet",
    "direction_facets",
    "direction_weights",
    "distribution",
    "hemisphere",
]

_DUPLICATE_RAD = 1e-6
"""Two directions closer than this angle (radians, about 0.2 arcsec) are duplicates."""

_HORIZON_Z = 1e-12
"""|z| below this is on the horizon (rounding of unit vectors); z below minus it is refused."""

_SNAP = 1e-12
"""Barycentric coordinates below this are rounding, set to 0, so a ray on a domain
direction gets the single weight 1 and a ray on an edge the two of its ends."""

_CHUNK = 64
"""Rays located by the exhaustive search per block (a (block, facets, 3) work array)."""


class DirectionSet:
    """An immutable set of n hemisphere directions with their solid angles.

    Build one with `from_resolution` (or `hemisphere`), `from_vectors` or `from_spec`.

    Parameters
    ----------
    vectors : (n, 3) array_like
        The directions (normalised here), each with z >= 0, no two the same.

    Attributes
    ----------
    vectors : (n, 3) ndarray
        Unit vectors in the hemisphere frame (float64, read-only).
    solid_angles : (n,) ndarray
        The solid angle of each direction's cell in steradians, > 0, summing to 2 pi
        (float64, read-only).
    n : int
        The number of directions.

    Raises
    ------
    GridError
        If the vectors are not (n, 3), not finite, zero, below the horizon, duplicated,
        too many, or too few to triangulate (all on one great circle).

    Examples
    --------
    >>> domain = DirectionSet([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    >>> domain.n, round(float(domain.solid_angles.sum() / np.pi), 12)
    (5, 2.0)
    >>> hemisphere(10).n
    224
    """

    __slots__ = ("_solid_angles", "_spec", "_triangulation", "_vectors")

    def __init__(self, vectors: ArrayLike) -> None:
        unit = _validated_vectors(vectors)
        self._init(unit, _voronoi_solid_angles(unit), [[float(c) for c in v] for v in unit])

    def _init(
        self, vectors: NDArray[np.float64], solid_angles: NDArray[np.float64], spec: Any
    ) -> None:
        vectors.flags.writeable = False
        solid_angles.flags.writeable = False
        object.__setattr__(self, "_vectors", vectors)
        object.__setattr__(self, "_solid_angles", solid_angles)
        object.__setattr__(self, "_spec", spec)
        object.__setattr__(self, "_triangulation", None)

    @classmethod
    def from_resolution(cls, resolution_deg: float) -> DirectionSet:
        """Build the near-uniform set at a resolution of ``resolution_deg`` degrees.

        Rings of polar angle theta_j = j delta, j = 0 (the zenith) to N (the horizon),
        with N = ceil(90 / resolution_deg) and delta = 90 / N <= resolution_deg; ring j
        holds round(2 pi sin(theta_j) / delta) directions spaced evenly in azimuth (odd
        rings offset by half a step). The solid angle of each is its share of its ring's
        band (theta_j - delta/2, theta_j + delta/2), clipped to [0, 90] degrees, so they
        sum to 2 pi exactly. The set depends on the resolution only: the same resolution
        always gives the same directions in the same order.

        Parameters
        ----------
        resolution_deg : float
            The angular spacing in degrees, in (0, 90].

        Returns
        -------
        DirectionSet

        Raises
        ------
        GridError
            If the resolution is not a number in (0, 90] or the set would hold more than
            `models.grid.MAX_GRID_SIZE` directions.

        Examples
        --------
        >>> domain = DirectionSet.from_resolution(30)
        >>> domain.n, domain.vectors[0].tolist()
        (29, [0.0, 0.0, 1.0])
        >>> bool(np.all(domain.vectors[-12:, 2] == 0))  # the horizon ring
        True
        """
        resolution = number(resolution_deg, "hemisphere resolution_deg", GridError)
        if not 0.0 < resolution <= 90.0:
            raise GridError(
                f"hemisphere resolution_deg must lie in (0, 90] degrees, got {resolution!r}"
            )
        rings = math.ceil(90.0 / resolution - 1e-9)
        delta = math.pi / 2.0 / rings
        theta = delta * np.arange(rings + 1)
        counts = np.maximum(1, np.rint(2.0 * np.pi * np.sin(theta) / delta)).astype(np.int64)
        total = int(counts.sum())
        if total > MAX_GRID_SIZE:
            raise GridError(
                f"a hemisphere at {resolution!r} degrees would hold {total} directions; at "
                f"most {MAX_GRID_SIZE} are allowed (resolution_deg >= about 0.5)"
            )
        ring = np.repeat(np.arange(rings + 1), counts)
        start = np.concatenate(([0], np.cumsum(counts)[:-1]))
        k = np.arange(total) - np.repeat(start, counts)
        phi = 2.0 * np.pi * (k + 0.5 * (ring % 2)) / counts[ring]
        sin_t = np.sin(theta)[ring]
        z = np.cos(theta)[ring]
        z[ring == rings] = 0.0  # cos(pi / 2) rounds to 6e-17: the horizon is z = 0
        sin_t[ring == rings] = 1.0
        vectors = np.stack((sin_t * np.cos(phi), sin_t * np.sin(phi), z), axis=1)
        vectors[0] = (0.0, 0.0, 1.0)
        lower = np.clip(theta - delta / 2.0, 0.0, np.pi / 2.0)
        upper = np.clip(theta + delta / 2.0, 0.0, np.pi / 2.0)
        band = 2.0 * np.pi * (np.cos(lower) - np.cos(upper))
        solid_angles = (band / counts)[ring]
        domain = cls.__new__(cls)
        domain._init(vectors, solid_angles, {"hemisphere": {"resolution_deg": resolution}})
        return domain

    @classmethod
    def from_vectors(cls, vectors: ArrayLike) -> DirectionSet:
        """Build a set from explicit directions, with Voronoi solid angles.

        The vectors are normalised; the solid angle of each is the area of its cell in
        the spherical Voronoi tessellation of the hemisphere (the tessellation of the
        directions and their mirror images below the horizon, so a cell on the horizon
        counts with its upper half).

        Parameters
        ----------
        vectors : (n, 3) array_like
            Finite, non-zero vectors with z >= 0, no two in the same direction.

        Returns
        -------
        DirectionSet

        Raises
        ------
        GridError
            As the constructor.

        Examples
        --------
        >>> domain = DirectionSet.from_vectors([[0, 0, 2], [1, 0, 1], [-1, 0, 1],
        ...                                     [0, 1, 1], [0, -1, 1]])
        >>> domain.vectors[1].round(4).tolist()
        [0.7071, 0.0, 0.7071]
        >>> bool(np.isclose(domain.solid_angles.sum(), 2 * np.pi))
        True
        """
        return cls(vectors)

    @classmethod
    def from_spec(
        cls, spec: Mapping[str, Any] | Sequence[Sequence[float]] | DirectionSet
    ) -> DirectionSet:
        """Build a set from the rig JSON's ``directions``.

        Parameters
        ----------
        spec : mapping or sequence or DirectionSet
            ``{"hemisphere": {"resolution_deg": r}}`` (see `from_resolution`) or an
            explicit list of vectors (see `from_vectors`). A `DirectionSet` is returned
            as it is.

        Returns
        -------
        DirectionSet

        Raises
        ------
        GridError
            If the mapping is not of that form or the set is invalid.

        Examples
        --------
        >>> DirectionSet.from_spec({"hemisphere": {"resolution_deg": 15}}).n
        104
        >>> DirectionSet.from_spec([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]).n
        4
        """
        if isinstance(spec, DirectionSet):
            return spec
        if isinstance(spec, Mapping):
            inner = spec.get("hemisphere") if set(spec) == {"hemisphere"} else None
            if not isinstance(inner, Mapping) or set(inner) != {"resolution_deg"}:
                raise GridError(
                    'directions mapping must be {"hemisphere": {"resolution_deg": r}}, got '
                    f"{dict(spec)!r}"
                )
            return cls.from_resolution(inner["resolution_deg"])
        if isinstance(spec, str | bytes):
            raise GridError(
                "directions must be {hemisphere: {resolution_deg}} or a list of vectors, "
                f"got the string {spec!r}"
            )
        return cls.from_vectors(spec)

    @property
    def vectors(self) -> NDArray[np.float64]:
        """(n, 3) ndarray: the unit vectors (read-only)."""
        return self._vectors

    @property
    def solid_angles(self) -> NDArray[np.float64]:
        """(n,) ndarray: the solid angles in steradians, summing to 2 pi (read-only)."""
        return self._solid_angles

    @property
    def n(self) -> int:
        """int: the number of directions."""
        return int(self._vectors.shape[0])

    def to_spec(self) -> dict[str, Any] | list[list[float]]:
        """The rig JSON's ``directions`` that builds this set again.

        Returns
        -------
        dict or list
            ``{"hemisphere": {"resolution_deg": r}}`` for a set built at a resolution,
            else the unit vectors as a list of ``[x, y, z]``.

        Examples
        --------
        >>> hemisphere(30).to_spec()
        {'hemisphere': {'resolution_deg': 30.0}}
        """
        if isinstance(self._spec, dict):
            return {"hemisphere": dict(self._spec["hemisphere"])}
        return [list(v) for v in self._spec]

    def __len__(self) -> int:
        return self.n

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DirectionSet):
            return NotImplemented
        return bool(np.array_equal(self._vectors, other._vectors))

    def __hash__(self) -> int:
        return hash(self._vectors.tobytes())

    def __repr__(self) -> str:
        return f"DirectionSet(n={self.n})"

    def __reduce__(self) -> tuple[Any, tuple[Any]]:
        return (DirectionSet.from_spec, (self.to_spec(),))

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("DirectionSet is immutable")


def hemisphere(resolution_deg: float) -> DirectionSet:
    """The near-uniform hemisphere set at ``resolution_deg`` degrees.

    The same as `DirectionSet.from_resolution`.

    Parameters
    ----------
    resolution_deg : float
        The angular spacing in degrees, in (0, 90].

    Returns
    -------
    DirectionSet

    Examples
    --------
    >>> domain = hemisphere(3)
    >>> domain.n, round(float(domain.solid_angles.sum()), 12) == round(2 * np.pi, 12)
    (2353, True)
    """
    return DirectionSet.from_resolution(resolution_deg)


class _Triangulation:
    """The spherical Delaunay triangles of a domain, for locating rays.

    The facets of the convex hull of the domain's directions and the origin whose plane
    does not pass through the origin: the others are the hull's sides (planes through
    the origin, the great circles that bound the domain) and, when the domain spans the
    horizon, its floor z = 0. The cones from the origin of the kept facets tile the
    domain's spherical convex hull exactly, so a ray lies in one of them (barycentric
    coordinates >= 0) or outside the domain. A ray is looked for first among the facets
    around its nearest domain direction (almost always one of them holds it), then
    among all.
    """

    __slots__ = ("around", "dual", "facets", "tree")

    def __init__(self, vectors: NDArray[np.float64]) -> None:
        points = np.vstack((vectors, np.zeros(3)))
        try:
            hull = scipy.spatial.ConvexHull(points)
        except scipy.spatial.QhullError as exc:
            raise GridError(f"the domain's directions cannot be triangulated: {exc}") from None
        # facets of points on the unit sphere lie at cos(circumradius) from the origin
        kept = -hull.equations[:, 3] > 1e-9
        facets = hull.simplices[kept]
        if not len(facets):
            raise GridError("the domain's directions cannot be triangulated (one great circle)")
        self.facets: NDArray[np.intp] = facets
        # barycentric coordinates by triple products, lam_a = w . (b x c) / det(a, b, c):
        # the point-location transform (as scipy.spatial.Delaunay's), one (3, 3) per facet
        a, b, c = (points[facets[:, i]] for i in range(3))
        dual = np.stack((np.cross(b, c), np.cross(c, a), np.cross(a, b)), axis=1)
        det = np.einsum("fj,fj->f", a, dual[:, 0])
        self.dual: NDArray[np.float64] = dual / det[:, None, None]
        self.tree = scipy.spatial.cKDTree(vectors)
        # the kept facets around each domain direction, padded with -1
        owner = facets.ravel()
        order = np.argsort(owner, kind="stable")
        degree = np.bincount(owner, minlength=len(vectors))
        around = np.full((len(vectors), max(1, int(degree.max()))), -1, dtype=np.intp)
        slot = np.arange(order.size) - np.repeat(np.cumsum(degree) - degree, degree)
        around[owner[order], slot] = order // 3
        self.around: NDArray[np.intp] = around

    def locate(
        self, rays: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]]:
        """Each ray's facet (K,), its barycentric coordinates there (K, 3) and whether it
        lies in the domain (K,)."""
        _, nearest = self.tree.query(rays)
        candidates = self.around[nearest]  # (K, D)
        lam = np.einsum("kdij,kj->kdi", self.dual[np.maximum(candidates, 0)], rays)
        inside = np.where(candidates >= 0, lam.min(axis=2), -np.inf)
        best = np.argmax(inside, axis=1)
        rows = np.arange(len(rays))
        facet = candidates[rows, best]
        coordinates = lam[rows, best]
        found = inside[rows, best] >= -_SNAP
        missed = np.flatnonzero(~found)
        for begin in range(0, missed.size, _CHUNK):
            block = missed[begin : begin + _CHUNK]
            every = np.einsum("fij,kj->kfi", self.dual, rays[block])  # (block, F, 3)
            score = every.min(axis=2)
            best_all = np.argmax(score, axis=1)
            facet[block] = best_all
            coordinates[block] = every[np.arange(block.size), best_all]
            found[block] = score[np.arange(block.size), best_all] >= -_SNAP
        return facet, coordinates, found


def direction_weights(domain: DirectionSet, w: ArrayLike) -> scipy.sparse.csr_array:
    """The weights that split rays from directions w over the domain.

    Each ray is located in the spherical Delaunay triangle (a, b, c) of the domain it
    passes through and gets the barycentric coordinates of the point where it crosses the
    flat triangle: non-negative, summing to 1, a single 1 on a domain direction and two
    weights on an edge. They reproduce linear functions of that crossing point, so that
    for f(w) = g . w the weighted sum is t f(w), t in [cos r, 1] the distance at which the
    ray crosses the triangle (r its circumradius: t = 1 at the corners, 1 - t <= 6.5e-4
    on the 3-degree set); no weights on the sphere both sum to 1 and reproduce linear
    functions exactly.

    Parameters
    ----------
    domain : DirectionSet
        The incidence domain (n directions).
    w : (K, 3) array_like
        Ray directions (normalised here), finite and non-zero; a single (3,) ray is one
        row.

    Returns
    -------
    (K, n) scipy.sparse.csr_array
        At most three weights per row.

    Raises
    ------
    ShapeError
        If w is not (K, 3) or (3,).
    NonFiniteError
        If w holds NaN or inf.
    InvalidInputError
        If a ray is the zero vector.
    RayOffGridError
        If a ray passes outside the domain's triangulation (below its lowest ring, or
        beside it): its irradiance would be dropped.

    Examples
    --------
    >>> domain = DirectionSet([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    >>> direction_weights(domain, [[0, 0, 1], [1, 1, 1]]).toarray().round(4)
    array([[1.    , 0.    , 0.    , 0.    , 0.    ],
           [0.3333, 0.3333, 0.3333, 0.    , 0.    ]])
    """
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            f"domain must be a DirectionSet (models.directions), got {type(domain).__name__}"
        )
    rays = _unit_rays(w)
    triangulation = _triangulation(domain)
    K = rays.shape[0]
    facet, lam, found = triangulation.locate(rays)
    if not found.all():
        off = np.flatnonzero(~found)
        bad = int(off[0])
        raise RayOffGridError(
            f"{off.size} ray(s) pass outside the domain's directions, first ray {bad} "
            f"from {rays[bad].round(6).tolist()} (elevation "
            f"{math.degrees(math.asin(max(-1.0, min(1.0, rays[bad, 2])))):.3g} degrees): "
            "its irradiance would be dropped; use a domain that covers every light"
        )
    lam = np.maximum(lam, 0.0)
    lam[lam < _SNAP * lam.max(axis=1, keepdims=True)] = 0.0
    weights = lam / lam.sum(axis=1, keepdims=True)
    vertex = triangulation.facets[facet]
    matrix = scipy.sparse.csr_array(
        (weights.ravel(), (np.repeat(np.arange(K), 3), vertex.ravel())), shape=(K, domain.n)
    )
    matrix.eliminate_zeros()
    return matrix


def direction_facets(
    domain: DirectionSet, w: ArrayLike
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """The spherical Delaunay triangle of the domain each ray passes through.

    ``T @ u`` for any vector u along the ray (not only the unit one) is proportional to
    the barycentric coordinates `direction_weights` normalises, so a caller that moves a
    ray within one triangle gets its weights as ``T @ u / sum(T @ u)``.

    Parameters
    ----------
    domain : DirectionSet
        The incidence domain.
    w : (K, 3) array_like
        Ray directions, as in `direction_weights`.

    Returns
    -------
    vertices : (K, 3) ndarray of int
        The domain directions at the corners of each ray's triangle.
    T : (K, 3, 3) ndarray
        The triangle's triple-product transform (rows: its corners' dual vectors).

    Raises
    ------
    RayOffGridError
        A ray outside the domain, as `direction_weights`.

    Examples
    --------
    >>> domain = DirectionSet([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    >>> vertices, T = direction_facets(domain, [[1, 1, 1]])
    >>> sorted(vertices[0].tolist()), (T[0] @ [2.0, 2.0, 2.0]).round(4).tolist()
    ([0, 1, 2], [2.0, 2.0, 2.0])
    """
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            f"domain must be a DirectionSet (models.directions), got {type(domain).__name__}"
        )
    rays = _unit_rays(w)
    triangulation = _triangulation(domain)
    facet, _, found = triangulation.locate(rays)
    if not found.all():
        bad = int(np.flatnonzero(~found)[0])
        raise RayOffGridError(
            f"ray {bad} from {rays[bad].round(6).tolist()} passes outside the domain's "
            "directions; use a domain that covers every light"
        )
    return triangulation.facets[facet], triangulation.dual[facet]


def distribution(
    domain: DirectionSet, directions: ArrayLike, irradiance: ArrayLike
) -> NDArray[np.float64]:
    """A light distribution l on the domain: rays' irradiance split and summed.

    l = sum_k E_k a_k, a_k the weights of ray k (`direction_weights`), so that l sums to
    sum_k E_k (per channel) and l . f = sum_k E_k sum_j a_kj f(w_j) approximates
    sum_k E_k f(w_k): exactly for constant f and for rays on the domain's directions, to
    a relative 1 - cos r (r the triangles' circumradius) for f linear in w.

    Parameters
    ----------
    domain : DirectionSet
        The incidence domain (n directions).
    directions : (K, 3) array_like
        The rays' directions (towards the light), as in `direction_weights`.
    irradiance : (K,) or (K, C) array_like
        Each ray's irradiance E_k, >= 0 (C channels, e.g. RGB).

    Returns
    -------
    (n,) or (n, C) ndarray

    Raises
    ------
    ShapeError
        If the irradiance does not hold one value (or row) per ray.
    InvalidInputError
        If an irradiance is negative.
    RayOffGridError
        As `direction_weights`.

    Examples
    --------
    >>> domain = DirectionSet([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
    >>> distribution(domain, [[1, 0, 1], [0, 0, 1]], [2.0, 1.0]).round(3)
    array([2., 1., 0., 0., 0.])
    """
    weights = direction_weights(domain, directions)
    E = finite_array(irradiance, "irradiance")
    if E.ndim not in (1, 2) or E.shape[0] != weights.shape[0]:
        raise ShapeError(
            f"irradiance must be (K,) or (K, C) with K = {weights.shape[0]} rays, got shape "
            f"{E.shape}"
        )
    if np.any(E < 0.0):
        bad = int(np.flatnonzero(np.any(E.reshape(E.shape[0], -1) < 0.0, axis=1))[0])
        raise InvalidInputError(f"irradiance must be >= 0, ray {bad} has {E[bad]!r}")
    return np.asarray(weights.T @ E)


def _triangulation(domain: DirectionSet) -> _Triangulation:
    # built on first use and kept: a domain is immutable
    cached = domain._triangulation
    if cached is None:
        cached = _Triangulation(domain.vectors)
        object.__setattr__(domain, "_triangulation", cached)
    return cached


def _unit_rays(w: ArrayLike) -> NDArray[np.float64]:
    rays = finite_array(w, "ray directions w")
    if rays.ndim == 1:
        rays = rays[None, :]
    if rays.ndim != 2 or rays.shape[1] != 3:
        raise ShapeError(f"ray directions w must be (K, 3) or (3,), got shape {rays.shape}")
    norm = np.linalg.norm(rays, axis=1)
    zero = np.flatnonzero(norm == 0.0)
    if zero.size:
        raise InvalidInputError(f"ray direction {int(zero[0])} is the zero vector")
    return rays / norm[:, None]


def _validated_vectors(vectors: ArrayLike) -> NDArray[np.float64]:
    try:
        values = np.array(finite_array(vectors, "directions"), dtype=np.float64)
    except InvalidInputError as exc:
        raise GridError(f"{exc}; expected a list of [x, y, z] vectors") from None
    if values.ndim != 2 or values.shape[1] != 3:
        raise GridError(f"directions must be a list of [x, y, z] vectors, got shape {values.shape}")
    if values.shape[0] > MAX_GRID_SIZE:
        raise GridError(
            f"directions hold {values.shape[0]} vectors; at most {MAX_GRID_SIZE} are allowed"
        )
    norm = np.linalg.norm(values, axis=1)
    zero = np.flatnonzero(norm == 0.0)
    if zero.size:
        raise GridError(f"direction {int(zero[0])} is the zero vector")
    # unit vectors (to rounding) are kept bit for bit, so building a set again from its
    # spec gives the same vectors (and ids)
    values /= np.where(np.abs(norm - 1.0) <= 4.0 * np.finfo(np.float64).eps, 1.0, norm)[:, None]
    below = np.flatnonzero(values[:, 2] < -_HORIZON_Z)
    if below.size:
        bad = int(below[0])
        raise GridError(
            f"direction {bad} ({values[bad].round(6).tolist()}) points below the horizon "
            "(z < 0); hemisphere directions need z >= 0"
        )
    horizon = np.abs(values[:, 2]) <= _HORIZON_Z
    values[horizon, 2] = 0.0
    values[horizon] /= np.linalg.norm(values[horizon], axis=1)[:, None]
    pairs = scipy.spatial.cKDTree(values).query_pairs(2.0 * math.sin(_DUPLICATE_RAD / 2.0))
    if pairs:
        first, second = sorted(min(pairs))
        raise GridError(
            f"directions {first} and {second} are the same direction "
            f"({values[first].round(6).tolist()}); each may appear once"
        )
    if values.shape[0] < 3:
        raise GridError(f"directions must hold at least 3 vectors, got {values.shape[0]}")
    return values


def _voronoi_solid_angles(vectors: NDArray[np.float64]) -> NDArray[np.float64]:
    # Mirroring the directions above the horizon makes the horizon a boundary of cells:
    # the cell of an upper direction lies above it, a horizon cell straddles it evenly.
    upper = vectors[:, 2] > 0.0
    points = np.vstack((vectors, vectors[upper] * (1.0, 1.0, -1.0)))
    try:
        voronoi = scipy.spatial.SphericalVoronoi(points, radius=1.0, threshold=1e-6)
        areas = voronoi.calculate_areas()
    except (ValueError, scipy.spatial.QhullError) as exc:
        raise GridError(f"the directions' Voronoi cells cannot be computed: {exc}") from None
    solid_angles = np.array(areas[: len(vectors)], dtype=np.float64)
    solid_angles[~upper] /= 2.0
    return solid_angles * (2.0 * np.pi / solid_angles.sum())  # rounding of the cells only
