"""Parameter ranges of random and layered sample sets, and their quasi-random draws.

The home of what `models.sample_sets.RandomSet` and `LayeredSet` share: a family's ranges
``{p: [low, high] | value | {"log": [low, high]}}`` validated against its parameters' valid
ranges, the draw counts, seeds and samplers, and the mapping of unit quasi-random points
(`scipy.stats.qmc`) onto the box. A ``{"log": [low, high]}`` range (0 < low) is drawn
uniformly in the logarithm: roughness from 0.01 to 0.5 then puts as many draws between 0.01
and 0.07 as between 0.07 and 0.5, where a uniform range would leave the mirror-like end
almost empty (issue 18, item 5).

Offers ``parse_ranges``, ``spec_ranges``, ``free_count``, ``scaled``, ``unit_draws``,
``count_of``, ``seed_of``, ``sampler_of``, `SAMPLERS` and `MAX_COUNT`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import qmc

from models._validation import finite_array
from models.errors import InvalidInputError, UnknownNameError
from models.reflectance import ReflectanceFamily

__all__ = [
    "MAX_COUNT",
    "SAMPLERS",
    "Bounds",
    "count_of",
    "free_count",
    "parse_ranges",
    "sampler_of",
    "scaled",
    "seed_of",
    "spec_ranges",
    "unit_draws",
]

Array = NDArray[np.float64]
Bounds = dict[str, tuple[float, float]]
"""Parsed ranges: ``(low, high)`` per parameter, in the family's order."""

SAMPLERS = ("sobol", "lhs")
"""Quasi-random samplers of `RandomSet` and `LayeredSet`: scrambled Sobol (the default;
low discrepancy, so a few thousand draws cover a 4-D box evenly) or Latin hypercube."""

MAX_COUNT = 1_000_000
"""Most draws of one random or layered set."""

LOG_KEY = "log"
"""The member of a range drawn uniformly in the logarithm: ``{"log": [low, high]}``."""


def _bounds(value: object, family: ReflectanceFamily, name: str) -> tuple[Array, bool]:
    """A range's ``[low, high]`` as an array, and whether it is a log range."""
    log = isinstance(value, Mapping)
    if log:
        if set(value) != {LOG_KEY}:  # type: ignore[arg-type]
            raise InvalidInputError(
                f"{family.name} range of {name!r} must be [low, high], one value or "
                f'{{"log": [low, high]}}, got {dict(value)!r}'[:300]  # type: ignore[call-overload]
            )
        value = value[LOG_KEY]  # type: ignore[index]
    bounds = finite_array(value, f"{family.name} range of {name!r}")
    if bounds.ndim == 0 and not log:
        bounds = np.array([bounds, bounds])
    if bounds.shape != (2,) or not bounds[0] <= bounds[1]:
        raise InvalidInputError(
            f"{family.name} range of {name!r} must be [low, high] with low <= high or one "
            f"value, got {np.asarray(value).tolist()}"
        )
    if log and not bounds[0] > 0.0:
        raise InvalidInputError(
            f"{family.name} log range of {name!r} must have low > 0, got {bounds.tolist()}"
        )
    return bounds, log


def parse_ranges(
    family: ReflectanceFamily, ranges: object, optional: Sequence[str] = ()
) -> tuple[Bounds, frozenset[str]]:
    """Validate ``{p: [low, high], value or {"log": [low, high]}}``.

    Every parameter but `optional` is needed. Returns the bounds in the family's order and
    the names of the parameters drawn uniformly in the logarithm (those whose low and high
    differ).
    """
    if not isinstance(ranges, Mapping):
        raise InvalidInputError(
            f"{family.name} ranges must be a mapping of parameter name to [low, high] or one "
            f"value, got {type(ranges).__name__}"
        )
    unknown = [k for k in ranges if k not in family.parameter_names]
    if unknown:
        raise UnknownNameError(
            f"unknown {family.name} parameter(s) {', '.join(map(repr, unknown))} in ranges; "
            f"expected {', '.join(family.parameter_names)}"
        )
    missing = [p for p in family.parameter_names if p not in ranges and p not in optional]
    if missing:
        raise UnknownNameError(
            f"{family.name} ranges lack {', '.join(map(repr, missing))}; give [low, high] or "
            "one value for every parameter"
        )
    out: Bounds = {}
    log: set[str] = set()
    for name, value in ranges.items():
        bounds, is_log = _bounds(value, family, name)
        parameter = family.parameter(name)
        if not np.all(parameter.contains(bounds)):
            raise InvalidInputError(
                f"{family.name} range of {name!r} [{bounds[0]:g}, {bounds[1]:g}] leaves the "
                f"parameter's valid range {parameter.range_text}"
            )
        out[name] = (float(bounds[0]), float(bounds[1]))
        if is_log and bounds[0] != bounds[1]:
            log.add(name)
    return {p: out[p] for p in family.parameter_names if p in out}, frozenset(log)


def count_of(value: object) -> int:
    """A set's draw count, an integer in 1 .. `MAX_COUNT`."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidInputError(f"count must be an integer, got {value!r}")
    if not 1 <= int(value) <= MAX_COUNT:
        raise InvalidInputError(f"count must lie in [1, {MAX_COUNT}], got {value}")
    return int(value)


def seed_of(value: object) -> int:
    """A set's seed, a non-negative integer."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < 0:
        raise InvalidInputError(f"seed must be a non-negative integer, got {value!r}")
    return int(value)


def sampler_of(value: object) -> str:
    """A set's sampler, one of `SAMPLERS`."""
    if value not in SAMPLERS:
        raise UnknownNameError(f"unknown sampler {value!r}; expected one of {', '.join(SAMPLERS)}")
    return str(value)


def unit_draws(dimensions: int, count: int, seed: int, sampler: str) -> Array:
    """(count, dimensions) quasi-random points in [0, 1), reproducible by seed."""
    if dimensions == 0:
        return np.zeros((count, 0))
    if sampler == "lhs":
        return qmc.LatinHypercube(dimensions, rng=seed).random(count)
    with warnings.catch_warnings():
        # Sobol's balance is exact only for powers of two; the first `count` points of the
        # sequence are still the best prefix it has, so the warning says nothing useful
        warnings.filterwarnings("ignore", message=".*balance properties.*", category=UserWarning)
        return qmc.Sobol(dimensions, scramble=True, rng=seed).random(count)


def scaled(
    ranges: Mapping[str, tuple[float, float]],
    u: Array,
    count: int,
    log: frozenset[str] = frozenset(),
) -> dict[str, Array]:
    """Map the unit draws (one column per non-fixed parameter, in order) onto the ranges,
    uniformly in the logarithm for the parameters named in `log`."""
    values: dict[str, Array] = {}
    column = 0
    for name, (low, high) in ranges.items():
        if low == high:
            values[name] = np.full(count, low)
            continue
        if name in log:
            a, b = math.log(low), math.log(high)
            drawn = np.exp(a + u[:, column] * (b - a))
        else:
            drawn = low + u[:, column] * (high - low)
        values[name] = np.clip(drawn, low, high)
        column += 1
    return values


def free_count(ranges: Mapping[str, tuple[float, float]]) -> int:
    """How many of the ranges are not one fixed value."""
    return sum(1 for low, high in ranges.values() if low != high)


def spec_ranges(
    ranges: Mapping[str, tuple[float, float]], log: frozenset[str] = frozenset()
) -> dict[str, Any]:
    """The canonical JSON of parsed ranges (`parse_ranges` inverts it)."""
    return {
        k: (lo if lo == hi else {LOG_KEY: [lo, hi]} if k in log else [lo, hi])
        for k, (lo, hi) in ranges.items()
    }
