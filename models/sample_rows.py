"""Sample sets' training vectors on a rig's domain, made when asked: `SampleRows`.

A dome's prior (100,000 fields of materials times normals on the 2353 directions of a
3-degree domain) is 1.9 GB of float64; the Wiener methods need only sums over it
(`models.estimators.moments`), so its rows are made block by block where they are
summed, on every core, and never held at once. `SampleRows.array` makes all of them in
one array for the methods that need every sample (``wiener_mixture``, near lights,
small domains), each set written in its place (no concatenation).

On a hemisphere domain a set's rows are its materials times its normals
(`models.sample_sets.NormalsSet`, +z without), made from the set's terms on its normals'
rays prepared once (`models.reflectance.hemisphere.NormalRays`, `add_terms`): a block of
materials is exactly the same numbers as the same rows of `SampleSet.fields`. On an
angle grid, and for explicit vectors, a set is made whole
(`models.domain.training_samples`).

Offers `SampleRows(sets, domain, *, view_deg=None, camera=(0, 0, 1), limit=None)`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.directions import DirectionSet
from models.errors import InvalidInputError, ShapeError
from models.reflectance import hemisphere_directions, unit_vectors
from models.reflectance.hemisphere import NormalRays, Term, add_terms
from models.sample_sets import BrdfSet, NormalsSet, SampleSet, sample_set

__all__ = ["SampleRows"]

Array = NDArray[np.float64]

_BLOCK_ROWS = 512
"""Rows per block of `SampleRows.blocks` by default: 9.6 MB of a 3-degree dome's fields,
which the summing products (`models.estimators.moments`) read while they are in cache."""


@dataclass(frozen=True, eq=False)
class _Part:
    """One set's rows: from row `first`, `units` units of `unit` rows each (a material
    times its K normals, or the whole set when `terms` is None)."""

    first: int
    units: int
    unit: int
    source: SampleSet
    terms: list[Term] | None = None
    rays: NormalRays | None = None

    @property
    def stop(self) -> int:
        return self.first + self.units * self.unit


class SampleRows:
    """The training vectors of sample sets on a domain, pooled in order, made when asked.

    Parameters
    ----------
    sets : sequence of SampleSet or mapping
        The sets (`models.sample_sets.sample_set` specs or values), in pooled order.
    domain : AngleGrid or DirectionSet
        The rig's domain: BRDFs on an angle grid, reflectance fields on directions
        (`models.domain.training_samples`).
    view_deg : float, optional
        An in-plane rig's camera angle (required there).
    camera : (3,) array_like, optional
        A hemisphere rig's unit direction towards the camera (default +z).
    limit : float, optional
        The largest magnitude a value may have (default: the float64 range); every
        block made is checked, NaN included.

    Attributes
    ----------
    count : int
        N, the rows of every set.
    n : int
        The domain's size.

    Raises
    ------
    InvalidInputError
        No set, or a set the domain cannot evaluate; from `fill`, a value beyond `limit`.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> spec = {"prior": "matte", "normals": {"max_tilt_deg": 30.0, "count": 3}}
    >>> rows = SampleRows([spec], hemisphere(30))
    >>> rows.count, rows.n, rows.blocks(1000)[:2]
    (3840, 29, [(0, 999), (999, 1998)])
    >>> block = np.empty((999, 29))
    >>> rows.fill(block, 999, 1998)
    >>> bool(np.array_equal(block, sample_set(spec).fields(hemisphere(30).vectors)[999:1998]))
    True
    """

    def __init__(
        self,
        sets: Iterable[SampleSet | Any],
        domain: Any,
        *,
        view_deg: float | None = None,
        camera: ArrayLike = (0.0, 0.0, 1.0),
        limit: float | None = None,
    ) -> None:
        self.sets = tuple(sample_set(s) for s in sets)
        if not self.sets:
            raise InvalidInputError("training rows need at least one sample set")
        self.domain, self.view_deg, self.camera = domain, view_deg, camera
        self.limit = float(np.finfo(np.float64).max if limit is None else limit)
        self.n = int(domain.n)
        self._parts: list[_Part] = []
        first = 0
        for s in self.sets:
            part = self._part(s, first)
            self._parts.append(part)
            first = part.stop
        self.count = first

    @classmethod
    def pooled(cls, parts: Sequence[SampleRows]) -> SampleRows:
        """The rows of several `SampleRows` on one domain, in order (nothing is made).

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> domain = hemisphere(30)
        >>> spec = {"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 4}
        >>> SampleRows.pooled([SampleRows([spec], domain), SampleRows([spec], domain)]).count
        8
        """
        first = parts[0]
        for part in parts[1:]:
            if part.n != first.n or part.view_deg != first.view_deg:
                raise InvalidInputError("training rows pool only on one domain and camera")
        return cls([s for part in parts for s in part.sets], first.domain,
                   view_deg=first.view_deg, camera=first.camera,
                   limit=min(part.limit for part in parts))  # fmt: skip

    def _part(self, s: SampleSet, first: int) -> _Part:
        if not isinstance(self.domain, DirectionSet) or isinstance(s, BrdfSet):
            return _Part(first, 1, s.count, s)  # made whole
        w = hemisphere_directions(self.domain.vectors)
        c = unit_vectors(self.camera, "the camera direction")
        if c.shape != (3,):
            raise ShapeError(f"the camera direction must be one (3,) vector, got shape {c.shape}")
        base, normals = s, np.array([[0.0, 0.0, 1.0]])
        if isinstance(s, NormalsSet):
            base, normals = s.base, s._normals  # type: ignore[attr-defined]
        rays = NormalRays(w, normals, c)
        return _Part(first, base.count, normals.shape[0], base, base._terms(), rays)

    def blocks(self, rows: int | None = None) -> list[tuple[int, int]]:
        """Row ranges (start, stop) of about `rows` rows (default 512) that `fill` makes:
        whole materials of one set each (at least one material), in order, covering
        every row.

        Examples
        --------
        >>> from models.grid import AngleGrid
        >>> rows = SampleRows([{"brdfs": [[0.1, 0.2]] * 3}, {"brdfs": [[0.3, 0.4]]}],
        ...                   AngleGrid.from_range(0, 10, 10), view_deg=0.0)
        >>> rows.blocks(2)  # a set on a grid is made whole
        [(0, 3), (3, 4)]
        """
        rows = _BLOCK_ROWS if rows is None else rows
        out = []
        for part in self._parts:
            step = max(1, rows // part.unit) * part.unit
            out += [(lo, min(lo + step, part.stop)) for lo in range(part.first, part.stop, step)]
        return out

    def fill(self, out: Array, start: int, stop: int) -> None:
        """Write rows ``start .. stop`` (a range on whole materials, e.g. of `blocks`)
        into `out`.

        Parameters
        ----------
        out : (stop - start, n) ndarray
            C-contiguous float64, overwritten.
        start, stop : int
            The rows.

        Raises
        ------
        ValueError
            A range that splits a material (or a set made whole), or a wrong `out`.
        InvalidInputError
            A value beyond `limit` (or NaN).
        """
        if (
            out.shape != (stop - start, self.n)
            or out.dtype != np.float64
            or not (out.flags.c_contiguous)
        ):
            raise ValueError(f"out must be a C-contiguous ({stop - start}, {self.n}) float64 array")
        for part in self._parts:
            lo, hi = max(part.first, start), min(part.stop, stop)
            if lo >= hi:
                continue
            if (lo - part.first) % part.unit or (hi - part.first) % part.unit:
                raise ValueError(f"rows {start} .. {stop} split a material of {part.unit} rows")
            piece = out[lo - start : hi - start]
            if part.terms is None:
                piece[...] = self._whole(part.source)
            else:
                assert part.rays is not None
                piece[...] = 0.0
                materials = piece.reshape(-1, part.unit, self.n)
                add_terms(materials, part.terms, part.rays, part.rays.cosine,
                          (lo - part.first) // part.unit)  # fmt: skip
        self._check(out)

    def _check(self, values: Array) -> None:
        # max and min propagate NaN (the comparison fails on it) and need no temporary
        if values.size and not max(float(np.max(values)), -float(np.min(values))) <= self.limit:
            raise InvalidInputError(
                f"a sample set evaluates to BRDF values beyond +-{self.limit:g} on this rig's "
                "domain (e.g. a very sharp lobe at grazing angles); narrow its ranges"
            )

    def _whole(self, s: SampleSet) -> Array:
        from models.domain import training_samples  # models.domain imports sample sets

        return training_samples(s, self.domain, view_deg=self.view_deg, camera=self.camera)

    def array(self) -> Array:
        """Every row in one (N, n) array, the blocks made side by side on every core.

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> spec = {"model": "lambert", "ranges": {"rho_d": [0.2, 0.8]}, "count": 4}
        >>> SampleRows([spec, spec], hemisphere(30)).array().shape
        (8, 29)
        """
        from models.estimators.operator import run_in_shares  # it imports this module's users

        if len(self._parts) == 1 and self._parts[0].terms is None:
            values = self._whole(self.sets[0])  # no copy of one set made whole
            self._check(values)
            return values
        out = np.empty((self.count, self.n))
        blocks = self.blocks()

        def run(share: Sequence[int]) -> None:
            for i in share:
                lo, hi = blocks[i]
                self.fill(out[lo:hi], lo, hi)

        run_in_shares(run, range(len(blocks)))
        return out
