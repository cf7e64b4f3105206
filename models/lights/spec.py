"""The rig JSON form of an illumination (docs/http.md, 'Rigs'): `illumination_from_spec` and
`illumination_to_spec`, exact inverses of each other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from models.errors import InvalidInputError, UnknownNameError
from models.lights.hemisphere import (
    HEMISPHERE_LIGHT_TYPES,
    DirectionalLight,
    HemisphereLight,
    PointLight,
    PointLights,
)
from models.lights.rays import _check_illumination
from models.lights.sources import (
    DistantSource,
    Illumination,
    MeasuredDistribution,
    PointSource,
    PointSources,
    SourceArray,
)

__all__ = ["illumination_from_spec", "illumination_to_spec"]


# --- the rig JSON form (docs/http.md, 'Rigs') -----------------------------------------

_POINT_SOURCE_KEYS = {"x_cm", "z_cm", "intensity", "anisotropy", "axis"}
_SOURCE_ARRAY_KEYS = {f.name for f in dataclasses.fields(SourceArray)}
_DISTANT_KEYS = {f.name for f in dataclasses.fields(DistantSource)}
_DIRECTIONAL_KEYS = {f.name for f in dataclasses.fields(DirectionalLight)}
_POINT_KEYS = {f.name for f in dataclasses.fields(PointLight)}
_SPEC_KINDS = (
    "measured",
    "point_sources",
    "source_array",
    "distant",
    "directional",
    "point",
    "points",
)


def _build(cls: type, spec: object, keys: set[str], required: set[str], what: str) -> Any:
    if not isinstance(spec, Mapping):
        raise InvalidInputError(f"{what} must be an object, got {spec!r}")
    extra = sorted(str(k) for k in set(spec) - keys)
    missing = sorted(required - set(spec))
    if extra or missing:
        raise InvalidInputError(
            f"{what}: "
            + "; ".join(
                ([f"missing {missing}"] if missing else [])
                + ([f"unexpected {extra}"] if extra else [])
            )
            + f"; expected keys {sorted(keys)}"
        )
    kwargs = dict(spec)
    if cls is PointSource and kwargs.get("axis") is not None:
        axis = kwargs["axis"]
        if not isinstance(axis, Sequence) or isinstance(axis, str | bytes):
            raise InvalidInputError(f"{what}: axis must be a pair [ax, az], got {axis!r}")
        kwargs["axis"] = tuple(axis)
    return cls(**kwargs)


def illumination_from_spec(spec: Mapping[str, Any]) -> Illumination | HemisphereLight:
    """Build an illumination from its rig JSON form.

    Parameters
    ----------
    spec : mapping
        Exactly one of ``{"measured": [l_1, ..., l_n]}`` (on the rig's grid or domain);
        in the incidence plane
        ``{"point_sources": [{"x_cm", "z_cm", "intensity"?, "anisotropy"?, "axis"?}, ...]}``,
        ``{"source_array": {"centre_deg", "distance_cm", "count"?, "spacing_cm"?,
        "intensity"?, "anisotropy"?}}`` or ``{"distant": {"theta_deg", "irradiance"?}}``;
        on the hemisphere (docs/method.md, Hemisphere rigs; `models.lights.hemisphere`)
        ``{"directional": {"direction": [x, y, z], "intensity"?: I or [r, g, b]}}``,
        ``{"point": {"position_cm": [x, y, z], "axis"?, "mu"?, "intensity"?}}`` or
        ``{"points": [point, ...]}``.

    Returns
    -------
    Illumination or HemisphereLight

    Raises
    ------
    UnknownNameError
        If the kind is not one of the seven.
    InvalidInputError
        If the form or a value is invalid.

    Examples
    --------
    >>> from models.lights import DistantSource
    >>> illumination_from_spec({'distant': {'theta_deg': 30}})
    DistantSource(theta_deg=30.0, irradiance=1.0)
    >>> illumination_from_spec({'source_array': {'centre_deg': 15, 'distance_cm': 10}}).count
    5
    >>> illumination_from_spec({'directional': {'direction': [0, 0, 1], 'intensity': 2}})
    DirectionalLight(direction=(0.0, 0.0, 1.0), intensity=2.0)
    >>> len(illumination_from_spec({'points': [{'position_cm': [1, 0, 9]},
    ...                                        {'position_cm': [-1, 0, 9], 'mu': 1}]}).points)
    2
    """
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise InvalidInputError(
            f"an illumination must be an object with exactly one of the keys {list(_SPEC_KINDS)}"
        )
    ((kind, body),) = spec.items()
    if kind == "measured":
        if not isinstance(body, Sequence) or isinstance(body, str | bytes):
            raise InvalidInputError("measured must be a list of numbers, one per grid angle")
        return MeasuredDistribution(tuple(body))
    if kind == "point_sources":
        if not isinstance(body, Sequence) or isinstance(body, str | bytes):
            raise InvalidInputError("point_sources must be a list of point-source objects")
        return PointSources(
            tuple(
                _build(PointSource, item, _POINT_SOURCE_KEYS, {"x_cm", "z_cm"}, f"point source {i}")
                for i, item in enumerate(body)
            )
        )
    if kind == "source_array":
        return _build(
            SourceArray, body, _SOURCE_ARRAY_KEYS, {"centre_deg", "distance_cm"}, "source_array"
        )
    if kind == "distant":
        return _build(DistantSource, body, _DISTANT_KEYS, {"theta_deg"}, "distant")
    if kind == "directional":
        return _build(DirectionalLight, body, _DIRECTIONAL_KEYS, {"direction"}, "directional")
    if kind == "point":
        return _build(PointLight, body, _POINT_KEYS, {"position_cm"}, "point")
    if kind == "points":
        if not isinstance(body, Sequence) or isinstance(body, str | bytes):
            raise InvalidInputError("points must be a list of point-light objects")
        points = []
        for i, item in enumerate(body):
            try:
                points.append(_build(PointLight, item, _POINT_KEYS, {"position_cm"}, "point"))
            except InvalidInputError as exc:
                raise type(exc)(f"points[{i}]: {exc}") from None
        return PointLights(tuple(points))
    raise UnknownNameError(
        f"unknown illumination kind {kind!r}; expected one of {list(_SPEC_KINDS)}"
    )


def illumination_to_spec(illumination: Illumination | HemisphereLight) -> dict[str, Any]:
    """Return the rig JSON form of an illumination (inverse of `illumination_from_spec`).

    Parameters
    ----------
    illumination : Illumination
        The illumination.

    Returns
    -------
    dict
        One key (``measured``, ``point_sources``, ``source_array`` or ``distant``) with
        its JSON-able body. A single `PointSource` is written as ``point_sources`` with
        one entry.

    Examples
    --------
    >>> from models.lights import DistantSource
    >>> illumination_to_spec(DistantSource(30.0))
    {'distant': {'theta_deg': 30.0, 'irradiance': 1.0}}
    >>> from models.lights import PointLight
    >>> illumination_to_spec(PointLight((0, 0, 10), mu=1, intensity=(1, 0.5, 0.5)))
    {'point': {'position_cm': [0.0, 0.0, 10.0], 'mu': 1.0, 'intensity': [1.0, 0.5, 0.5]}}
    """
    if isinstance(illumination, HEMISPHERE_LIGHT_TYPES):
        return _hemisphere_spec(illumination)
    _check_illumination(illumination)
    if isinstance(illumination, MeasuredDistribution):
        return {"measured": list(illumination.values)}
    if isinstance(illumination, PointSource | PointSources):
        sources = (illumination,) if isinstance(illumination, PointSource) else illumination.sources
        entries = []
        for source in sources:
            entry: dict[str, Any] = dataclasses.asdict(source)
            if source.axis is None:
                del entry["axis"]
            else:
                entry["axis"] = list(source.axis)
            entries.append(entry)
        return {"point_sources": entries}
    kind = "source_array" if isinstance(illumination, SourceArray) else "distant"
    return {kind: dataclasses.asdict(illumination)}


def _intensity_spec(intensity: float | tuple[float, ...]) -> float | list[float]:
    return list(intensity) if isinstance(intensity, tuple) else intensity


def _point_spec(point: PointLight) -> dict[str, Any]:
    entry: dict[str, Any] = {"position_cm": list(point.position_cm)}
    if point.axis is not None:
        entry["axis"] = list(point.axis)
    entry["mu"] = point.mu
    entry["intensity"] = _intensity_spec(point.intensity)
    return entry


def _hemisphere_spec(light: HemisphereLight) -> dict[str, Any]:
    if isinstance(light, DirectionalLight):
        return {
            "directional": {
                "direction": list(light.direction),
                "intensity": _intensity_spec(light.intensity),
            }
        }
    if isinstance(light, PointLight):
        return {"point": _point_spec(light)}
    return {"points": [_point_spec(p) for p in light.points]}
