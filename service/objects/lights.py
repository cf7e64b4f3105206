"""The light of a rendering (a tile, an IIIF image): `Light`, and how a query gives one.

- `Light`: one illumination in its canonical JSON form (or a rig illumination's index).
- `parse_light(light, shorthand, index, settings)`: the ``light`` JSON, the shorthand
  query parameters of `LIGHT_SHORTHANDS`, or an index, validated as a rig's illumination.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pydantic_core
from pydantic import TypeAdapter, ValidationError

from models.errors import InvalidInputError
from models.lights import illumination_to_spec
from models.lights.hemisphere import directional_from_angles
from service.errors import BadRequest, Unprocessable
from service.identity import canonical_json
from service.rigs.schemas import Illumination
from service.rigs.service import check_illumination_limits
from service.settings import Settings

__all__ = ["LIGHT_SHORTHANDS", "Light", "parse_light"]

_ILLUMINATION: TypeAdapter[Any] = TypeAdapter(Illumination)
#: Query parameters that spell a light without JSON, and the form each builds.
LIGHT_SHORTHANDS = {
    "source_array": ("centre_deg", "distance_cm", "count", "spacing_cm", "intensity", "anisotropy"),
    "point": ("x_cm", "z_cm", "intensity", "anisotropy"),
    "distant": ("theta_deg", "irradiance"),
    "directional": ("azimuth_deg", "elevation_deg"),
}


@dataclass(frozen=True)
class Light:
    """The light of a tile request in its canonical JSON form (an illumination)."""

    spec: dict[str, Any]

    @property
    def key(self) -> str:
        """Canonical JSON text of the light (identity of a rendering)."""
        return canonical_json(self.spec).decode()


def parse_light(
    light: str | None, shorthand: Mapping[str, str], index: int | None, settings: Settings
) -> Light | None:
    """The light of a request: ``light`` JSON, a shorthand, or a rig illumination's index.

    Parameters
    ----------
    light : str or None
        JSON of one illumination in the rig's forms (``{"source_array": {...}}``,
        ``{"point_sources": [...]}``, ``{"distant": {...}}``, ``{"measured": [...]}``).
    shorthand : mapping of str to str
        Query parameters of `LIGHT_SHORTHANDS` (``centre_deg`` and ``distance_cm`` make a
        source array, ``x_cm`` and ``z_cm`` a point source, ``theta_deg`` a distant light).
    index : int or None
        The rig's illumination of this index (from 0).
    settings : Settings
        Source limits.

    Returns
    -------
    Light or None
        None when nothing is given (the caller uses the rig's first illumination).

    Raises
    ------
    BadRequest
        ``light`` is not JSON, or more than one way of giving the light is used.
    Unprocessable
        The light is not a valid illumination.
    """
    given = [
        name
        for name, present in (
            ("light", light is not None),
            ("illumination", index is not None),
            ("shorthand", bool(shorthand)),
        )
        if present
    ]
    if len(given) > 1:
        raise BadRequest(
            f"the light is given in {len(given)} ways ({', '.join(given)}); give one: light= "
            "JSON, illumination= index, or the parameters of one form (centre_deg, "
            "distance_cm, ...; x_cm, z_cm; theta_deg)"
        )
    if index is not None:
        return Light({"index": index})
    if light is not None:
        try:
            spec = pydantic_core.from_json(light)  # bounded nesting: a ValueError, not a crash
        except ValueError as exc:
            raise BadRequest(
                f"light is not valid JSON ({exc}); expected one illumination in the rig's "
                'forms, e.g. {"source_array": {"centre_deg": 30, "distance_cm": 10}}'
            ) from None
    elif shorthand:
        spec = _shorthand_spec(shorthand)
        if "directional" in spec:  # built by models from two checked angles
            return Light(spec)
    else:
        return None
    try:
        validated = _ILLUMINATION.validate_python(spec)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'] if not str(p).startswith('~')) or 'light'}: "
            f"{e['msg']}"
            for e in exc.errors(include_url=False)[:5]
        )
        raise Unprocessable(
            f"light is not a valid illumination: {problems}; expected one of the rig's forms "
            '({"source_array": {...}}, {"point_sources": [...]}, {"distant": {...}}, '
            '{"measured": [...]})'
        ) from None
    check_illumination_limits([validated], settings, "light")
    return Light(validated.model_dump(mode="json", exclude_none=True))


def _shorthand_spec(values: Mapping[str, str]) -> dict[str, Any]:
    forms = [
        form
        for form, names in LIGHT_SHORTHANDS.items()
        if {n for n in names if n not in ("intensity", "anisotropy")} & set(values)
    ]
    if len(forms) != 1:
        raise BadRequest(
            f"the light parameters {sorted(values)} do not name one form; expected "
            "centre_deg and distance_cm (a source array, optionally count, spacing_cm, "
            "intensity, anisotropy), x_cm and z_cm (a point source), theta_deg (distant) or "
            "azimuth_deg and elevation_deg (a directional light of a hemisphere rig)"
        )
    form = forms[0]
    extra = set(values) - set(LIGHT_SHORTHANDS[form])
    if extra:
        raise BadRequest(f"the light parameters {sorted(extra)} do not belong to a {form} light")
    body: dict[str, Any] = {}
    for name, text in values.items():
        try:
            body[name] = int(text) if name == "count" else float(text)
        except ValueError:
            raise BadRequest(f"light parameter {name}={text!r} is not a number") from None
    if form == "point":
        return {"point_sources": [body]}
    if form == "directional":
        return _directional(body)
    return {form: body}


def _directional(angles: Mapping[str, float]) -> dict[str, Any]:
    """The directional light of intensity 1 from ``azimuth_deg`` (from +x towards +y) and
    ``elevation_deg`` (above the z = 0 plane), both needed."""
    missing = {"azimuth_deg", "elevation_deg"} - set(angles)
    if missing:
        raise BadRequest(
            f"a directional light needs azimuth_deg and elevation_deg; {sorted(missing)} missing"
        )
    try:
        light = directional_from_angles(angles["azimuth_deg"], angles["elevation_deg"])
    except InvalidInputError as exc:
        raise Unprocessable(f"light: {exc}") from None
    return illumination_to_spec(light)
