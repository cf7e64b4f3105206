"""Sample BRDFs of a family: every combination of parameter values
(`parameter_combinations`) evaluated on a grid (`sample_brdfs`), the training sets of
the estimators.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from models._validation import angle_grid, real_array
from models.errors import InvalidInputError, NonFiniteError, ShapeError

if TYPE_CHECKING:
    from models.grid import AngleGrid

from models.reflectance.families import get_family
from models.reflectance.family import Array, ReflectanceFamily, _check_parameter

__all__ = ["parameter_combinations", "sample_brdfs"]


def parameter_combinations(
    family: str | ReflectanceFamily,
    values: Mapping[str, Sequence[float] | ArrayLike],
    *,
    max_count: int | None = None,
) -> dict[str, Array]:
    """All combinations of per-parameter value lists (a cartesian product).

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    values : mapping of str to sequence of float
        A non-empty 1-D list of values (or one number) for every parameter of the family.
    max_count : int, optional
        Refuse (`InvalidInputError`) a product of more than this many combinations.

    Returns
    -------
    combinations : dict of str to (N,) ndarray
        ``N`` = the product of the lists' lengths. The parameters vary in the family's
        canonical order with the first slowest (row-major, like nested loops with the
        first parameter outermost).

    Raises
    ------
    UnknownNameError, ParameterRangeError, NonFiniteError
        As `ReflectanceFamily.validate`.
    ShapeError
        A list is empty or not one-dimensional.

    Examples
    --------
    >>> values = {'rho_d': [0.1, 0.5], 'rho_s': 0.2, 'alpha': [0.1, 0.2, 0.3]}
    >>> combos = parameter_combinations('ward', values)
    >>> combos['rho_d'].tolist(), combos['alpha'].tolist()
    ([0.1, 0.1, 0.1, 0.5, 0.5, 0.5], [0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    """
    fam = get_family(family)
    if not isinstance(values, Mapping):
        raise InvalidInputError(
            f"{fam.name} parameter values must be a mapping of name to a list of values, got "
            f"{type(values).__name__}"
        )
    fam.check_names(values)
    axes = []
    for p in fam.parameters:
        arr = np.atleast_1d(_check_parameter(fam.name, p, values[p.name]))
        if arr.ndim != 1 or arr.size == 0:
            raise ShapeError(
                f"{fam.name} parameter {p.name!r}: expected a non-empty list of values, got an "
                f"array of shape {arr.shape}"
            )
        axes.append(arr)
    count = math.prod(a.size for a in axes)
    if max_count is not None and count > max_count:
        raise InvalidInputError(
            f"{fam.name}: the parameter lists make {count} combinations, more than the "
            f"limit of {max_count}"
        )
    grids = np.meshgrid(*axes, indexing="ij")
    return {p.name: g.ravel() for p, g in zip(fam.parameters, grids, strict=True)}


def sample_brdfs(
    family: str | ReflectanceFamily,
    grid: AngleGrid,
    view_deg: float,
    values: Mapping[str, Sequence[float] | ArrayLike],
    *,
    max_count: int | None = None,
) -> Array:
    """Sample BRDFs on a grid: all combinations of the parameter lists, evaluated.

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family (or its name).
    grid : AngleGrid
        The incidence angles (its ``.radians``, shape (n,)).
    view_deg : float
        The camera angle in degrees, inside (-90, 90).
    values : mapping of str to sequence of float
        As `parameter_combinations`.
    max_count : int, optional
        As `parameter_combinations`.

    Returns
    -------
    rho : (N, n) ndarray
        One luminance-factor BRDF per row, rows in `parameter_combinations` order.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> values = {'rho_d': [0.1, 0.5], 'rho_s': [0.3], 'alpha': [0.1, 0.2], 'f0': 0.04}
    >>> rho = sample_brdfs('ggx', AngleGrid.from_range(0, 89, 1), 45.0, values)
    >>> rho.shape
    (4, 90)
    """
    fam = get_family(family)
    grid = angle_grid(grid)
    view = real_array(view_deg, "view_deg")
    if view.ndim != 0:
        raise ShapeError(f"view_deg must be one number, got an array of shape {view.shape}")
    if not math.isfinite(float(view)):
        raise NonFiniteError(f"view_deg must be finite, got {float(view)!r}")
    if not abs(float(view)) < 90.0:
        raise InvalidInputError(
            f"view_deg must be a finite angle inside (-90, 90) degrees, got {float(view)!r}"
        )
    combos = parameter_combinations(fam, values, max_count=max_count)
    return fam.evaluate(grid.radians, math.radians(float(view)), **combos)
