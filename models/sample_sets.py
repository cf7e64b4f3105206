"""Sample sets: the training BRDFs of an estimator, defined by value or by a recipe.

An estimator's prior is a set of sample BRDFs. Besides the explicit BRDFs and the
all-combinations grid of `models.reflectance.sample_brdfs`, a set can be drawn at random
over parameter ranges, be a layered material (the sum of a diffuse term and one or two
specular lobes), or be a named prior of `models.priors`. Every form has a JSON spec
(docs/http.md, 'Sample sets'), parsed by `sample_set`:

- ``{"brdfs": [[...n values...], ...]}``: explicit BRDFs on the grid (`BrdfSet`);
- ``{"model": NAME, "parameters": {p: [values]}}``: all combinations (`GridSet`);
- ``{"model": NAME, "ranges": {p: [low, high], value or {"log": [low, high]}}, "count": N,
  "seed": s, "sampler": "sobol" | "lhs"}``: N quasi-random draws, uniform over the box of
  ranges (a ``log`` range uniformly in the logarithm, `models._ranges`), from
  `scipy.stats.qmc` (scrambled Sobol by default, or a Latin hypercube); the same spec gives
  the same draws (`RandomSet`);
- ``{"lobes": [{"model": NAME, "ranges": {...}}, ...], "count": N, "seed": s}``: a
  layered material, the sum of its lobes' luminance factors, all lobes' parameters drawn
  jointly as for a random set (`LayeredSet`). At most one lobe is a diffuse family
  (one without ``rho_s``: lambert, oren_nayar) and one or two are specular families
  (with ``rho_s``); a specular lobe's ``rho_d`` is 0 unless its ranges give it, so a
  coat adds its lobe only;
- ``{"prior": NAME}``: the named prior's components pooled into one set (`PriorSet`).
- any of the forms but ``brdfs`` with a ``"normals"`` member (``{"max_tilt_deg": t,
  "count": K, "seed": s}`` or explicit unit normals, `models.normals`): its materials
  times those normals, for hemisphere rigs only (`NormalsSet`).

Every set except `BrdfSet` is a function of angle, so it can be evaluated at any angles
(the grid, or the exact rays of a rig for a ray-exact simulation), and on 3-D rays: its
reflectance fields ``f(w) = rho(w; c, n) max(0, n . w)`` on a set of hemisphere directions,
materials times normals (`SampleSet.fields`, `models.normals`; issue 18).

Offers
------
- `SampleSet`: base class (`count`, `evaluate`, `brdfs`, `evaluate_directions`,
  `fields`, `to_spec`).
- `BrdfSet`, `GridSet`, `RandomSet`, `LayeredSet`, `PriorSet`, `NormalsSet`: the forms
  above.
- `Lobe`: one lobe of a layered set.
- `sample_set(spec)`: parse and validate a JSON spec.
- `SAMPLERS`, `MAX_COUNT`.

Reference: I. M. Sobol', "On the distribution of points in a cube and the approximate
evaluation of integrals", USSR Comput. Math. Math. Phys. 7(4), 86-112, 1967; M. D. McKay,
R. J. Beckman and W. J. Conover, "A comparison of three methods for selecting values of
input variables in the analysis of output from a computer code", Technometrics 21(2),
239-245, 1979 (Latin hypercube); both as implemented by `scipy.stats.qmc`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._ranges import (
    MAX_COUNT,
    SAMPLERS,
    count_of,
    free_count,
    parse_ranges,
    sampler_of,
    scaled,
    seed_of,
    spec_ranges,
    unit_draws,
)
from models._validation import angle_grid, finite_array, real_array
from models.errors import InvalidInputError, ShapeError
from models.grid import AngleGrid
from models.normals import normal_distribution
from models.reflectance import (
    ReflectanceFamily,
    get_family,
    hemisphere_directions,
    parameter_combinations,
    unit_vectors,
)
from models.reflectance.hemisphere import NormalRays, Term, add_terms

__all__ = [
    "MAX_COUNT",
    "SAMPLERS",
    "BrdfSet",
    "GridSet",
    "LayeredSet",
    "Lobe",
    "NormalsSet",
    "PriorSet",
    "RandomSet",
    "SampleSet",
    "sample_set",
]

Array = NDArray[np.float64]


MAX_LOBES = 3
"""A layered set has at most one diffuse and two specular lobes."""


def _view_rad(view_deg: float) -> float:
    view = real_array(view_deg, "view_deg")
    if view.ndim != 0 or not math.isfinite(float(view)) or not abs(float(view)) < 90.0:
        raise InvalidInputError(f"view_deg must be one finite angle inside (-90, 90), got {view}")
    return math.radians(float(view))


class SampleSet:
    """Base class of sample sets: a recipe for (N, n) training BRDFs.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> s = sample_set({"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 4})
    >>> isinstance(s, SampleSet), s.count, s.brdfs(AngleGrid.from_range(0, 80, 10), 45.0).shape
    (True, 4, (4, 9))
    """

    __slots__ = ()

    @property
    def count(self) -> int:
        """int: the number of BRDFs N in the set."""
        raise NotImplementedError

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        """The set's BRDFs at arbitrary incidence angles.

        Parameters
        ----------
        theta : (t,) array_like
            Incidence angles in radians, inside (-pi/2, pi/2).
        view : float
            The camera angle in radians.

        Returns
        -------
        rho : (N, t) ndarray
            One BRDF (luminance factors) per row.
        """
        raise InvalidInputError(
            f"a {type(self).__name__} is given on its grid only and cannot be evaluated at "
            "other angles"
        )

    def brdfs(self, grid: AngleGrid, view_deg: float) -> Array:
        """The set's BRDFs on a grid.

        Parameters
        ----------
        grid : AngleGrid
            The incidence angles (n of them).
        view_deg : float
            The camera angle in degrees.

        Returns
        -------
        rho : (N, n) ndarray
        """
        grid = angle_grid(grid)
        return self.evaluate(grid.radians, _view_rad(view_deg))

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        """The set's BRDFs on 3-D rays, every BRDF under every normal.

        Parameters
        ----------
        light : (n, 3) ndarray
            Unit directions towards the light (validated).
        normals : (K, 3) ndarray
            Unit normals (validated).
        camera : (3,) ndarray
            The unit direction towards the camera (validated).

        Returns
        -------
        rho : (N K, n) ndarray
            Luminance factors, material-major (row ``i K + k``: BRDF ``i``, normal ``k``).
        """
        raise InvalidInputError(
            f"a {type(self).__name__} is given on its grid only and cannot be evaluated on "
            "hemisphere directions"
        )

    def fields(
        self,
        directions: ArrayLike,
        normals: Mapping[str, Any] | ArrayLike | None = None,
        camera: ArrayLike = (0.0, 0.0, 1.0),
    ) -> Array:
        """The set's reflectance fields on hemisphere directions: materials times normals.

        Parameters
        ----------
        directions : (n, 3) array_like
            Unit incidence directions with z >= 0 (the domain).
        normals : mapping or (K, 3) array_like, optional
            A ``"normals"`` member (`models.normals.normal_distribution`:
            ``{"max_tilt_deg": t, ...}`` or explicit normals); default +z only.
        camera : (3,) array_like, optional
            The unit direction towards the camera (default +z).

        Returns
        -------
        f : (N K, n) ndarray
            ``rho(w; c, n) max(0, n . w)``, row ``i K + k`` BRDF ``i`` under normal ``k``.

        Examples
        --------
        >>> s = sample_set({"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 4})
        >>> w = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]
        >>> s.fields(w, {"max_tilt_deg": 20.0, "count": 3}).shape
        (12, 2)
        """
        w = hemisphere_directions(directions)
        n = np.array([[0.0, 0.0, 1.0]]) if normals is None else normal_distribution(normals)
        c = unit_vectors(camera, "the camera direction")
        if c.shape != (3,):
            raise ShapeError(f"the camera direction must be one (3,) vector, got shape {c.shape}")
        rays = NormalRays(w, n, c)
        out = np.zeros((self.count, n.shape[0], w.shape[0]))
        add_terms(out, self._terms(), rays, rays.cosine)
        return out.reshape(-1, w.shape[0])

    def _terms(self) -> list[Term]:
        """The set's materials as `Term` values (the families evaluated on 3-D rays)."""
        raise InvalidInputError(
            f"a {type(self).__name__} is given on its grid only and cannot be evaluated on "
            "hemisphere directions"
        )

    def _directions_by_rows(self, light: Array, normals: Array, camera: Array) -> Array:
        """`evaluate_directions` through `_terms` (the rays' ``visible`` as the scale)."""
        rays = NormalRays(light, normals, camera)
        out = np.zeros((self.count, normals.shape[0], light.shape[0]))
        add_terms(out, self._terms(), rays, rays.visible)
        return out.reshape(-1, light.shape[0])

    def to_spec(self) -> dict[str, Any]:
        """The canonical JSON form; `sample_set` inverts it."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class BrdfSet(SampleSet):
    """Explicit BRDFs on the grid.

    Parameters
    ----------
    values : (N, n) array_like
        One BRDF per row, finite.

    Examples
    --------
    >>> BrdfSet([[0.5, 0.5, 0.5], [0.1, 0.2, 0.3]]).count
    2
    """

    values: Array

    def __post_init__(self) -> None:
        values = finite_array(self.values, "sample BRDFs")
        if values.ndim != 2 or 0 in values.shape:
            raise ShapeError(
                f"sample BRDFs must be an (N, n) array with N, n >= 1, got shape {values.shape}"
            )
        values = np.array(values, dtype=np.float64, order="C")
        values.flags.writeable = False
        object.__setattr__(self, "values", values)

    @property
    def count(self) -> int:
        return int(self.values.shape[0])

    def brdfs(self, grid: AngleGrid, view_deg: float) -> Array:
        grid = angle_grid(grid)
        if self.values.shape[1] != grid.n:
            raise ShapeError(
                f"the sample BRDFs have {self.values.shape[1]} values each but the grid has "
                f"n = {grid.n} angles; expected one value per grid angle"
            )
        return self.values.copy()

    def to_spec(self) -> dict[str, Any]:
        return {"brdfs": self.values.tolist()}


@dataclass(frozen=True, eq=False)
class GridSet(SampleSet):
    """All combinations of a family's parameter lists (`parameter_combinations`).

    Parameters
    ----------
    family : str or ReflectanceFamily
    parameters : mapping of str to sequence of float
        One non-empty list (or one number) per parameter.

    Examples
    --------
    >>> GridSet("ward", {"rho_d": [0.1, 0.5], "rho_s": [0.2], "alpha": [0.1, 0.2, 0.3]}).count
    6
    """

    family: ReflectanceFamily
    parameters: Mapping[str, tuple[float, ...]]

    def __post_init__(self) -> None:
        family = get_family(self.family)
        if not isinstance(self.parameters, Mapping):
            raise InvalidInputError(
                f"{family.name} parameters must be a mapping of name to a list of values"
            )
        combos = parameter_combinations(family, self.parameters, max_count=MAX_COUNT)
        lists = {
            p: tuple(float(x) for x in np.atleast_1d(np.asarray(self.parameters[p], float)))
            for p in family.parameter_names
        }
        object.__setattr__(self, "family", family)
        object.__setattr__(self, "parameters", lists)
        object.__setattr__(self, "_combos", combos)

    @property
    def count(self) -> int:
        return math.prod(len(v) for v in self.parameters.values())

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        return self.family.evaluate(theta, view, **self._combos)  # type: ignore[attr-defined]

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        return self._directions_by_rows(light, normals, camera)

    def _terms(self) -> list[Term]:
        return [_term(0, self.count, self.family, self._combos)]  # type: ignore[attr-defined]

    def to_spec(self) -> dict[str, Any]:
        return {
            "model": self.family.name,
            "parameters": {k: list(v) for k, v in self.parameters.items()},
        }


@dataclass(frozen=True, eq=False)
class RandomSet(SampleSet):
    """`count` quasi-random draws of a family's parameters, uniform over a box.

    Parameters
    ----------
    family : str or ReflectanceFamily
    ranges : mapping of str to (low, high), float or {"log": (low, high)}
        Every parameter's range (inside its valid range), one value to hold it fixed, or a
        range drawn uniformly in the logarithm (0 < low; e.g. roughness down to 0.01).
    count : int
        Number of draws, 1 .. `MAX_COUNT`.
    seed : int
        Seed of the scrambling (Sobol) or permutation (LHS): the same seed, the same set.
    sampler : {"sobol", "lhs"}

    Examples
    --------
    >>> s = RandomSet("ggx", {"rho_d": [0, 0.5], "rho_s": [0.1, 0.9], "alpha": [0.05, 0.5],
    ...                       "f0": 0.04}, 8, seed=1)
    >>> p = s.parameters()
    >>> bool(p["alpha"].min() >= 0.05 and p["alpha"].max() <= 0.5), float(p["f0"][0])
    (True, 0.04)
    >>> bool((s.parameters()["alpha"] == p["alpha"]).all())  # the same seed, the same draws
    True
    >>> sharp = RandomSet("ggx", {"rho_d": 0, "rho_s": 1, "alpha": {"log": [0.01, 1.0]},
    ...                           "f0": 1}, 64)
    >>> int((sharp.parameters()["alpha"] < 0.1).sum())  # half the draws below sqrt(0.01)
    32
    >>> sharp.to_spec()["ranges"]["alpha"]
    {'log': [0.01, 1.0]}
    """

    family: ReflectanceFamily
    ranges: Mapping[str, tuple[float, float]]
    count_: int
    seed: int = 0
    sampler: str = "sobol"
    log: frozenset[str] = field(init=False, default=frozenset(), repr=False)
    """The parameters drawn uniformly in the logarithm."""

    def __post_init__(self) -> None:
        family = get_family(self.family)
        ranges, log = parse_ranges(family, self.ranges)
        object.__setattr__(self, "family", family)
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "log", log)
        object.__setattr__(self, "count_", count_of(self.count_))
        object.__setattr__(self, "seed", seed_of(self.seed))
        object.__setattr__(self, "sampler", sampler_of(self.sampler))

    @property
    def count(self) -> int:
        return self.count_

    def parameters(self) -> dict[str, Array]:
        """The drawn parameters: one (count,) array per parameter, canonical order."""
        u = unit_draws(free_count(self.ranges), self.count_, self.seed, self.sampler)
        return scaled(self.ranges, u, self.count_, self.log)

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        return self.family.evaluate(theta, view, **self.parameters())

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        return self._directions_by_rows(light, normals, camera)

    def _terms(self) -> list[Term]:
        return [_term(0, self.count_, self.family, self.parameters())]

    def to_spec(self) -> dict[str, Any]:
        return {
            "model": self.family.name,
            "ranges": spec_ranges(self.ranges, self.log),
            "count": self.count_,
            "seed": self.seed,
            "sampler": self.sampler,
        }


@dataclass(frozen=True, eq=False)
class Lobe:
    """One lobe of a layered set: a family and its parameter ranges.

    A specular family's (one with ``rho_s``) ``rho_d`` is 0 unless `ranges` gives it.

    Examples
    --------
    >>> lobe = Lobe("ward", {"rho_s": [0.1, 0.4], "alpha": 0.2})
    >>> lobe.specular, lobe.ranges["rho_d"]
    (True, (0.0, 0.0))
    """

    family: ReflectanceFamily
    ranges: Mapping[str, tuple[float, float]]
    log: frozenset[str] = field(init=False, default=frozenset(), repr=False)
    """The parameters drawn uniformly in the logarithm (``{"log": [low, high]}``)."""

    def __post_init__(self) -> None:
        family = get_family(self.family)
        specular = "rho_s" in family.parameter_names
        optional = ("rho_d",) if specular else ()
        ranges, log = parse_ranges(family, self.ranges, optional)
        if specular and "rho_d" not in ranges:
            ranges = {"rho_d": (0.0, 0.0), **ranges}
            ranges = {p: ranges[p] for p in family.parameter_names}
        object.__setattr__(self, "family", family)
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "log", log)

    @property
    def specular(self) -> bool:
        """bool: whether the lobe's family has a specular albedo ``rho_s``."""
        return "rho_s" in self.family.parameter_names

    def to_spec(self) -> dict[str, Any]:
        ranges = dict(self.ranges)
        if self.specular and ranges.get("rho_d") == (0.0, 0.0):
            del ranges["rho_d"]
        return {"model": self.family.name, "ranges": spec_ranges(ranges, self.log)}


@dataclass(frozen=True, eq=False)
class LayeredSet(SampleSet):
    """A layered material: the sum of a diffuse lobe and one or two specular lobes.

    Parameters
    ----------
    lobes : sequence of Lobe or mapping
        1 to 3 lobes (``{"model", "ranges"}``): at most one diffuse family, one or two
        specular families.
    count, seed, sampler
        As `RandomSet`; all lobes' free parameters are one joint draw.

    Examples
    --------
    >>> import math
    >>> coat = LayeredSet([{"model": "lambert", "ranges": {"rho_d": 0.3}},
    ...                    {"model": "ward", "ranges": {"rho_s": 0.2, "alpha": 0.1}}], 1)
    >>> rho = coat.evaluate([math.radians(45.0)], math.radians(45.0))  # at the mirror angle
    >>> round(float(rho[0, 0]), 3)  # 0.3 + 0.2 / (4 * 0.1^2 * cos 45)
    7.371
    """

    lobes: tuple[Lobe, ...]
    count_: int
    seed: int = 0
    sampler: str = "sobol"

    def __post_init__(self) -> None:
        if isinstance(self.lobes, Mapping | str) or not isinstance(self.lobes, Sequence):
            raise InvalidInputError("lobes must be a list of {model, ranges} lobes")
        lobes = tuple(
            lobe if isinstance(lobe, Lobe) else _lobe_from_spec(lobe, i)
            for i, lobe in enumerate(self.lobes)
        )
        specular = sum(lobe.specular for lobe in lobes)
        diffuse = len(lobes) - specular
        if not 1 <= specular <= 2 or diffuse > 1:
            raise InvalidInputError(
                "a layered set is at most one diffuse lobe (lambert, oren_nayar) plus one or two "
                f"specular lobes (ward, cook_torrance, ...); got {diffuse} diffuse and "
                f"{specular} specular"
            )
        object.__setattr__(self, "lobes", lobes)
        object.__setattr__(self, "count_", count_of(self.count_))
        object.__setattr__(self, "seed", seed_of(self.seed))
        object.__setattr__(self, "sampler", sampler_of(self.sampler))

    @property
    def count(self) -> int:
        return self.count_

    def parameters(self) -> list[dict[str, Array]]:
        """The drawn parameters of each lobe, in order."""
        u = unit_draws(sum(free_count(lobe.ranges) for lobe in self.lobes), self.count_,
                       self.seed, self.sampler)  # fmt: skip
        out, column = [], 0
        for lobe in self.lobes:
            free = free_count(lobe.ranges)
            out.append(scaled(lobe.ranges, u[:, column : column + free], self.count_, lobe.log))
            column += free
        return out

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        total: Array | None = None
        for lobe, values in zip(self.lobes, self.parameters(), strict=True):
            rho = lobe.family.evaluate(theta, view, **values)
            total = rho if total is None else total + rho
        assert total is not None
        return total

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        return self._directions_by_rows(light, normals, camera)

    def _terms(self) -> list[Term]:
        return [_term(0, self.count_, lobe.family, values)
                for lobe, values in zip(self.lobes, self.parameters(), strict=True)]  # fmt: skip

    def to_spec(self) -> dict[str, Any]:
        return {
            "lobes": [lobe.to_spec() for lobe in self.lobes],
            "count": self.count_,
            "seed": self.seed,
            "sampler": self.sampler,
        }


@dataclass(frozen=True, eq=False)
class PriorSet(SampleSet):
    """A named prior of `models.priors`, its components pooled into one set.

    Examples
    --------
    >>> s = PriorSet("matte")
    >>> [label for label, _ in s.components], s.count
    (['lambert', 'rough-diffuse'], 1280)
    """

    name: str

    def __post_init__(self) -> None:
        from models.priors import get_prior  # the priors are sample sets themselves

        object.__setattr__(self, "_prior", get_prior(self.name))

    @property
    def components(self) -> tuple[tuple[str, SampleSet], ...]:
        """tuple of (label, SampleSet): the prior's components."""
        return self._prior.components  # type: ignore[attr-defined]

    @property
    def count(self) -> int:
        return sum(s.count for _, s in self.components)

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        return np.concatenate([s.evaluate(theta, view) for _, s in self.components])

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        return self._directions_by_rows(light, normals, camera)

    def _terms(self) -> list[Term]:
        terms, start = [], 0
        for _, s in self.components:
            terms += [(start + first, count, family, params)
                      for first, count, family, params in s._terms()]  # fmt: skip
            start += s.count
        return terms

    def brdfs(self, grid: AngleGrid, view_deg: float) -> Array:
        return np.concatenate([s.brdfs(grid, view_deg) for _, s in self.components])

    def to_spec(self) -> dict[str, Any]:
        return {"prior": self.name}


@dataclass(frozen=True, eq=False)
class NormalsSet(SampleSet):
    """A sample set seen through a distribution of normals: materials times normals.

    For hemisphere rigs (issue 18): its fields are the base set's under each
    normal (`SampleSet.fields`, rows material-major); in the plane the normal is +z, so
    `evaluate` refuses.

    Parameters
    ----------
    base : SampleSet or mapping
        The materials: any set but a `BrdfSet` (given on a grid only) or a `NormalsSet`.
    normals : mapping or (K, 3) array_like
        ``{"max_tilt_deg": t, "count": K, "seed": s}`` or explicit unit normals
        (`models.normals.normal_distribution`).

    Examples
    --------
    >>> s = sample_set({"prior": "metals", "normals": {"max_tilt_deg": 30.0, "count": 8}})
    >>> s.count == 8 * sample_set({"prior": "metals"}).count
    True
    >>> s.fields([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]).shape[1]
    2
    """

    base: SampleSet
    normals: Any

    def __post_init__(self) -> None:
        base = sample_set(self.base)
        if isinstance(base, BrdfSet | NormalsSet):
            raise InvalidInputError(
                f"a {type(base).__name__} cannot take normals: explicit BRDFs are given on the "
                "grid only, and a set takes one normals member"
            )
        array = normal_distribution(self.normals)
        spec = dict(self.normals) if isinstance(self.normals, Mapping) else array.tolist()
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "normals", spec)
        object.__setattr__(self, "_normals", array)

    @property
    def count(self) -> int:
        return self.base.count * self._normals.shape[0]  # type: ignore[attr-defined]

    def evaluate(self, theta: ArrayLike, view: float) -> Array:
        raise InvalidInputError(
            "a sample set with normals is for hemisphere rigs; in the incidence plane the "
            "normal is +z"
        )

    def evaluate_directions(self, light: Array, normals: Array, camera: Array) -> Array:
        raise InvalidInputError("a sample set with normals has its own: use fields")

    def _terms(self) -> list[Term]:
        raise InvalidInputError("a sample set with normals has its own: use fields")

    def fields(
        self,
        directions: ArrayLike,
        normals: Mapping[str, Any] | ArrayLike | None = None,
        camera: ArrayLike = (0.0, 0.0, 1.0),
    ) -> Array:
        if normals is not None:
            raise InvalidInputError("this sample set has its normals member; pass no others")
        return self.base.fields(directions, self._normals, camera)  # type: ignore[attr-defined]

    def to_spec(self) -> dict[str, Any]:
        return {**self.base.to_spec(), "normals": self.normals}


def _term(first: int, count: int, family: ReflectanceFamily, params: Mapping[str, Any]) -> Term:
    values = {k: np.broadcast_to(np.asarray(v, np.float64), (count,)) for k, v in params.items()}
    return (first, count, family, values)


def _lobe_from_spec(spec: object, index: int) -> Lobe:
    if isinstance(spec, Lobe):
        return spec
    if not isinstance(spec, Mapping) or set(spec) != {"model", "ranges"}:
        raise InvalidInputError(
            f"lobe {index} must be {{'model': NAME, 'ranges': {{...}}}}, got {spec!r}"[:300]
        )
    return Lobe(spec["model"], spec["ranges"])


def _keys(spec: Mapping[str, Any], required: set[str], allowed: set[str], form: str) -> None:
    keys = set(spec)
    missing = sorted(required - keys)
    extra = sorted(keys - allowed)
    if missing or extra:
        parts = ([f"lacks {missing}"] if missing else []) + (
            [f"has unknown {extra}"] if extra else []
        )
        raise InvalidInputError(f"a {form} sample set {' and '.join(parts)}")


def sample_set(spec: Mapping[str, Any] | SampleSet) -> SampleSet:
    """Parse a sample set's JSON spec (see the module docstring).

    Parameters
    ----------
    spec : mapping or SampleSet
        The JSON form; a `SampleSet` is returned as it is.

    Returns
    -------
    SampleSet

    Raises
    ------
    InvalidInputError, UnknownNameError, ParameterRangeError
        For a spec of no known form, unknown families, parameters, priors or samplers, and
        ranges outside a parameter's valid range.

    Examples
    --------
    >>> type(sample_set({"prior": "metals"})).__name__
    'PriorSet'
    >>> spec = {"model": "ward", "ranges": {"rho_d": [0.1, 0.7], "rho_s": [0.1, 0.9],
    ...         "alpha": [0.1, 0.35]}, "count": 256, "seed": 101}
    >>> sample_set(spec).to_spec()["sampler"]
    'sobol'
    """
    if isinstance(spec, SampleSet):
        return spec
    if not isinstance(spec, Mapping):
        raise InvalidInputError(f"a sample set must be an object, got {type(spec).__name__}")
    if "normals" in spec:
        return NormalsSet({k: v for k, v in spec.items() if k != "normals"}, spec["normals"])
    if "brdfs" in spec:
        _keys(spec, {"brdfs"}, {"brdfs"}, "brdfs")
        return BrdfSet(spec["brdfs"])
    if "prior" in spec:
        _keys(spec, {"prior"}, {"prior"}, "prior")
        return PriorSet(spec["prior"])
    if "lobes" in spec:
        _keys(spec, {"lobes", "count"}, {"lobes", "count", "seed", "sampler"}, "layered")
        return LayeredSet(
            spec["lobes"], spec["count"], spec.get("seed", 0), spec.get("sampler", "sobol")
        )
    if "ranges" in spec:
        _keys(spec, {"model", "ranges", "count"}, {"model", "ranges", "count", "seed", "sampler"},
              "random")  # fmt: skip
        return RandomSet(
            spec["model"],
            spec["ranges"],
            spec["count"],
            spec.get("seed", 0),
            spec.get("sampler", "sobol"),
        )
    if "parameters" in spec:
        _keys(spec, {"model", "parameters"}, {"model", "parameters"}, "grid")
        return GridSet(spec["model"], spec["parameters"])
    raise InvalidInputError(
        'a sample set must be {"brdfs": ...}, {"model", "parameters"}, {"model", "ranges", '
        f'"count", "seed"}}, {{"lobes": [...], "count"}} or {{"prior": NAME}}; got keys '
        f"{sorted(map(str, spec))}"
    )
