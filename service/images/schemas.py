"""Request options of the image endpoints (the text fields of their multipart bodies).

The fields are text, as multipart carries them; those that hold JSON (``targets``, and
``angles_deg`` in its JSON form) are parsed by pydantic's own JSON parser, whose nesting
bound makes a hostile document a 422 like any other invalid field, never a crash.

Offers:

- `EstimateImagesOptions`: ``format``, ``angles_deg`` (a strictly increasing list),
  ``white_reflectance``.
- `RelightOptions`: ``targets`` (validated illuminations), ``format``, ``scale``,
  ``white_reflectance``.
- `MAX_TARGETS`: most targets of one relight request.
- `multipart_openapi(options, description)`: the OpenAPI request body of an endpoint that
  takes the file parts ``images``, ``dark`` and ``white`` plus the options' fields.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal

import pydantic_core
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema

from brdf_client.wire import ESTIMATE_FORMATS, RELIGHT_FORMATS
from service.rigs.schemas import Illumination
from service.schemas import MAX_ANGLES

__all__ = ["MAX_TARGETS", "EstimateImagesOptions", "RelightOptions", "multipart_openapi"]

#: Most target illuminations of one relight request.
MAX_TARGETS = 256
#: Longest text of the angles_deg field (MAX_ANGLES numbers of up to 31 characters).
_MAX_ANGLES_CHARS = 32 * MAX_ANGLES


def _json_text(value: Any) -> Any:
    """A text field that holds JSON -> the decoded value (bounded nesting: a ValueError)."""
    return pydantic_core.from_json(value) if isinstance(value, str | bytes) else value


def _angle_text(value: Any) -> Any:
    """``angles_deg`` as text: a JSON list ``[0, 30, 45]`` or numbers ``0,30,45``."""
    if not isinstance(value, str):
        return value
    text = value.strip()
    if not text:
        return None
    if text.startswith("["):
        return _json_text(text)
    return [part.strip() for part in text.split(",")]


def _strictly_increasing(angles: list[float] | None) -> list[float] | None:
    for index in range(1, len(angles or ())):
        if angles[index] <= angles[index - 1]:  # type: ignore[index]
            raise ValueError(
                f"angles_deg must be strictly increasing grid angles; angle {index + 1} "
                f"({angles[index]:g}) does not exceed angle {index} ({angles[index - 1]:g})"  # type: ignore[index]
            )
    return angles


def _one_or_many(value: Any) -> Any:
    value = _json_text(value)
    return [value] if isinstance(value, dict) else value


AngleSubset = Annotated[
    Annotated[list[float], Field(min_length=1, max_length=MAX_ANGLES)] | None,
    BeforeValidator(_angle_text),
    AfterValidator(_strictly_increasing),
    WithJsonSchema({"type": "string", "maxLength": _MAX_ANGLES_CHARS}),
]
Targets = Annotated[
    Annotated[list[Illumination], Field(min_length=1, max_length=MAX_TARGETS)],
    BeforeValidator(_one_or_many),
    WithJsonSchema({"type": "string", "minLength": 2, "contentMediaType": "application/json"}),
]

_WHITE_REFLECTANCE = Field(
    default=1.0,
    gt=0.0,
    le=100.0,
    description=(
        "Luminance factor of the white target in the `white` frames (1 for a perfect "
        "diffuser); the flat-field multiplies by it."
    ),
)
#: The output formats as types (the lists are `brdf_client.wire`'s).
EstimateFormat = Literal[tuple(ESTIMATE_FORMATS)]  # type: ignore[valid-type]
RelightFormat = Literal[tuple(RELIGHT_FORMATS)]  # type: ignore[valid-type]


class EstimateImagesOptions(BaseModel):
    """Options of ``POST /v1/estimators/{estimator_id}/estimate/images``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    format: EstimateFormat = Field(
        default="npy",
        description=(
            "`npy`: (H, W, [C,] k) float32 BRDF maps; `tiff`: multi-page float32 TIFF, one "
            "page per angle, each page's ImageDescription a JSON object with `angle_deg`; "
            "`npz`: arrays `brdf` and `angles_deg`; `coefficients` (linear estimators): npz "
            "of the normalised m-channel stack `v` (H, W, [C,] m) with `W`, `b`, `H` and "
            "`angles_deg` (the BRDF at any angle is W v + b per pixel); `parameters` "
            "(model-fit estimators): npz of the fitted parameter maps by name, `residual`, "
            "`converged` and `family`. wiener_mixture estimators also give `class` (the "
            "component of largest posterior weight per pixel, an 8-bit PNG of its index; "
            "`class_npy` the same as uint8 .npy), `weights` ((H, W, [C,] K) float32 .npy of "
            "the posterior weights) and `uncertainty` ((H, W, [C]) float32 .npy, the mean "
            "over angles of the posterior error std); the header X-Components lists the "
            "components' labels."
        ),
    )
    angles_deg: AngleSubset = Field(
        default=None,
        description=(
            "Subset of the estimator's grid angles, degrees, strictly increasing: a JSON "
            f"list ([0, 30, 45]) or comma-separated numbers (0,30,45), at most {MAX_ANGLES}. "
            "All angles when omitted."
        ),
    )
    output: Literal["normals", "albedo", "kd", "ks", "gloss"] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs: a map of the estimated reflectance fields instead of the "
            "fields, as float32 .npy (format=npy): `normals` (H, W, 3) unit normals, "
            "`albedo` (H, W[, C]), `kd`, `ks`, `gloss` (H, W[, C]) of isotropic Ward in "
            "OpenLIME's convention."
        ),
    )
    white_reflectance: float = _WHITE_REFLECTANCE


class RelightOptions(BaseModel):
    """Options of ``POST /v1/estimators/{estimator_id}/relight``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    targets: Targets = Field(
        description=(
            f"JSON list (at most {MAX_TARGETS}) of target illuminations in the rig's forms (or "
            "one illumination per repeated targets part, as generated clients send a list; "
            "the form holds at most 16 text fields): "
            '{"source_array": {...}}, {"point_sources": [...]}, {"distant": {"theta_deg": '
            '..., "irradiance": ...}} or {"measured": [...n values...]}.'
        ),
    )
    format: RelightFormat = Field(
        default="png",
        description=(
            "`png`: 16-bit PNG of `scale` times the relit value (a zip of target_01.png, ... "
            "for several targets); `tiff`: float32 TIFF, one page per target; `npy`: "
            "(T, H, W, [C]) float32."
        ),
    )
    scale: Annotated[float, Field(gt=0.0, le=1e12)] | Literal["auto"] = Field(
        default="auto",
        description=(
            "PNG exposure: `auto` (the default, as the objects' tiles) maps each target's "
            "99.5th percentile of the relit values to 65535, so highlights stay in range; a "
            "number multiplies the values before quantising (values clip at 65535)."
        ),
    )
    white_reflectance: float = _WHITE_REFLECTANCE


def _file_parts(description: str) -> dict[str, Any]:
    return {
        "type": "array",
        "items": {"type": "string", "format": "binary"},
        "description": description,
    }


def multipart_openapi(
    options: type[BaseModel],
    description: str,
    json_fields: Mapping[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The ``openapi_extra`` of an endpoint reading the multipart form itself.

    Parameters
    ----------
    options : pydantic model class
        The text fields.
    description : str
        The request body's description.
    json_fields : mapping, optional
        Text fields that hold JSON, with the schema of their value: documented as that
        schema with the part's ``contentType`` ``application/json`` (a generated client
        then fills them with its models; the service reads the part's text as JSON).

    Returns
    -------
    dict
        ``{"requestBody": ...}`` with a ``multipart/form-data`` schema.
    """
    schema = options.model_json_schema()
    properties: dict[str, Any] = {
        "images": {
            **_file_parts(
                "The m images in illumination order (repeated part), or one multi-page TIFF, "
                "or one .npy of shape (m, H, W) or (m, H, W, C). TIFF: 8/16-bit unsigned or "
                "32-bit float, grey or RGB; PNG: 8/16-bit grey or RGB."
            ),
            "minItems": 1,
        },
        "dark": _file_parts("Optional dark frame: one for all illuminations, or m."),
        "white": _file_parts(
            "Optional white-target frames, m, for per-pixel flat-field normalisation."
        ),
        **schema.get("properties", {}),
    }
    encoding: dict[str, Any] = {}
    for name, value_schema in (json_fields or {}).items():
        properties[name] = {**value_schema, "description": properties[name]["description"]}
        encoding[name] = {"contentType": "application/json"}
    media: dict[str, Any] = {
        "schema": {
            "type": "object",
            "required": ["images", *schema.get("required", [])],
            "properties": properties,
        }
    }
    if encoding:
        media["encoding"] = encoding
    return {
        "requestBody": {
            "required": True,
            "description": description,
            "content": {"multipart/form-data": media},
        }
    }
