"""The stored form of a model fit: the one home of its arrays' and metadata's layout.

A fit is stored as arrays and JSON-able metadata (`models.estimators.estimator_from_stored`
rebuilds it). Both fit kinds (`ModelFitEstimator` in the incidence plane,
`HemisphereFitEstimator` on a dome) and model selection (`ModelSelectionEstimator`,
one entry per family under ``components``) share the layout written here:

- arrays: the rig's own (``ray_theta`` or ``camera``/``ray_w``) and ``A``, then
  ``table_<name>`` for every shape parameter of the seeding table;
- metadata: ``kind`` ("model_fit"), ``method``, ``model``, the rig's part (``where``:
  ``angles_deg`` and ``view_deg``, or ``domain`` "hemisphere", ``directions`` and the
  direction indices), ``sensitivity``, ``illumination_count``, ``bounds``, ``noise``,
  the fit's settings, ``predicted_rmse`` and ``summary``.

`stored_parts` writes it, `stored_fields` reads the shared part back (checking what is
required), so that a new field is one line in each; `same_stored` is the fits' equality
(equal stored forms).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from models.errors import InvalidInputError
from models.model_fit.kernels import _kernel_for
from models.noise import NoiseModel, noise_from_spec

__all__ = ["same_stored", "stored_fields", "stored_parts"]

DEFAULT_RESIDUAL_TOLERANCE = 0.02
"""Relative RMS residual allowed when no noise model is given (model mismatch, rounding)."""
DEFAULT_MAX_ITERATIONS = 200
"""Levenberg-Marquardt iteration limit of a fit stored without one."""


def noise_spec(noise: NoiseModel | None) -> dict[str, Any] | None:
    """The JSON-able spec of a noise model (None without one)."""
    if noise is None:
        return None
    spec = noise.to_spec()
    return None if spec is None else dict(spec)


def stored_parts(
    fit: Any,
    arrays: Mapping[str, np.ndarray],
    where: Mapping[str, Any],
    settings: Mapping[str, Any] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and metadata of one family's fit.

    Parameters
    ----------
    fit : ModelFitEstimator or HemisphereFitEstimator
        The fit (its ``family``, ``table``, ``bounds``, settings and summary).
    arrays : mapping of str to ndarray
        The rig's own arrays (copied), before the table's.
    where : mapping
        The rig's part of the metadata, after ``model``.
    settings : mapping, optional
        The kind's own fit settings, after ``max_iterations``.

    Returns
    -------
    arrays : dict of str to ndarray
    metadata : dict

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.model_fit import train_model_fit
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
    ...                       predict=False)
    >>> arrays, metadata = stored_parts(fit, {'A': fit.A}, {'view_deg': 45.0})
    >>> sorted(arrays), metadata['model'], metadata['view_deg']
    (['A', 'table_alpha'], 'ward', 45.0)
    """
    out = {key: np.array(value, copy=True) for key, value in arrays.items()}
    for name, values in fit.table.items():
        out[f"table_{name}"] = values.copy()
    metadata = {
        "kind": "model_fit",
        "method": fit.method,
        "model": fit.family,
        **where,
        "sensitivity": fit.sensitivity,
        "illumination_count": fit.illumination_count,
        "bounds": {name: [low, high] for name, (low, high) in fit.bounds.items()},
        "noise": noise_spec(fit.noise),
        "weighting": fit.weighting,
        "residual_tolerance": fit.residual_tolerance,
        "absolute_tolerance": fit.absolute_tolerance,
        "max_iterations": fit.max_iterations,
        **(settings or {}),
        "predicted_rmse": fit.predicted_rmse,
        "summary": dict(fit.summary),
    }
    return out, metadata


def stored_fields(
    arrays: Mapping[str, np.ndarray],
    metadata: Mapping[str, Any],
    *,
    what: str,
    metadata_keys: Sequence[str],
    array_keys: Sequence[str],
) -> dict[str, Any]:
    """The constructor fields both fit kinds share, read from a stored form.

    Parameters
    ----------
    arrays, metadata
        What `stored_parts` wrote.
    what : str
        The estimator's name in errors ("model_fit", "hemisphere model_fit").
    metadata_keys, array_keys : sequence of str
        Besides ``model``, ``sensitivity`` and ``bounds``: the keys the kind needs.

    Returns
    -------
    dict
        ``family``, ``sensitivity``, ``bounds``, ``table``, ``noise``, ``weighting``,
        the tolerances, ``max_iterations``, ``predicted_rmse`` and ``summary``.

    Raises
    ------
    InvalidInputError
        If the metadata is not of a model_fit or a part is missing.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.model_fit import train_model_fit
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
    ...                       predict=False)
    >>> fields = stored_fields(*fit.to_stored(), what="model_fit", metadata_keys=(),
    ...                        array_keys=("A",))
    >>> fields['family'], sorted(fields['table'])
    ('ward', ['alpha'])
    >>> try:
    ...     stored_fields({}, {"kind": "model_fit"}, what="model_fit", metadata_keys=(),
    ...                   array_keys=("A",))
    ... except InvalidInputError as error:
    ...     print(error)
    stored model_fit estimator lacks ['model', 'sensitivity', 'bounds', 'A']
    """
    if metadata.get("kind") != "model_fit":
        raise InvalidInputError(f"metadata kind must be 'model_fit', got {metadata.get('kind')!r}")
    required = ("model", *metadata_keys, "sensitivity", "bounds")
    missing = [key for key in required if key not in metadata]
    missing += [key for key in array_keys if key not in arrays]
    if missing:
        raise InvalidInputError(f"stored {what} estimator lacks {missing}")
    _, kernel = _kernel_for(str(metadata["model"]))
    table = {}
    for shape in kernel.shapes:
        key = f"table_{shape.name}"
        if key not in arrays:
            raise InvalidInputError(f"stored model_fit estimator lacks array {key!r}")
        table[shape.name] = arrays[key]
    spec = metadata.get("noise")
    predicted = metadata.get("predicted_rmse")
    return {
        "family": str(metadata["model"]),
        "sensitivity": float(metadata["sensitivity"]),
        "bounds": {name: tuple(pair) for name, pair in metadata["bounds"].items()},
        "table": table,
        "noise": None if spec is None else noise_from_spec(spec),
        "weighting": str(metadata.get("weighting", "relative")),
        "residual_tolerance": float(metadata.get("residual_tolerance", DEFAULT_RESIDUAL_TOLERANCE)),
        "absolute_tolerance": float(metadata.get("absolute_tolerance", 0.0)),
        "max_iterations": int(metadata.get("max_iterations", DEFAULT_MAX_ITERATIONS)),
        "predicted_rmse": None if predicted is None else float(predicted),
        "summary": dict(metadata.get("summary", {})),
    }


def same_stored(fit: Any, other: Any) -> bool:
    """Whether two fits have equal stored forms (their metadata and every array).

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.model_fit import train_model_fit
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> fit = train_model_fit('ward', rig, grid, 45.0, predict=False)
    >>> same_stored(fit, train_model_fit('ward', rig, grid, 45.0, predict=False))
    True
    >>> same_stored(fit, train_model_fit('ward', rig, grid, 40.0, predict=False))
    False
    """
    (mine, meta), (theirs, their_meta) = fit.to_stored(), other.to_stored()
    return (
        meta == their_meta
        and mine.keys() == theirs.keys()
        and all(np.array_equal(mine[key], theirs[key]) for key in mine)
    )
