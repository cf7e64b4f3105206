"""Request options of the image endpoints (the text fields of their multipart bodies).

Offers:

- `EstimateImagesOptions`: ``format``, ``angles_deg``, ``white_reflectance``.
- `RelightOptions`: ``targets``, ``format``, ``scale``, ``white_reflectance``.
- `multipart_openapi(options, description)`: the OpenAPI request body of an endpoint that
  takes the file parts ``images``, ``dark`` and ``white`` plus the options' fields.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from brdf_client.wire import ESTIMATE_FORMATS, RELIGHT_FORMATS

__all__ = ["EstimateImagesOptions", "RelightOptions", "multipart_openapi"]

_WHITE_REFLECTANCE = Field(
    default=1.0,
    gt=0.0,
    le=100.0,
    description=(
        "Luminance factor of the white target in the `white` frames (1 for a perfect "
        "diffuser); the flat-field multiplies by it."
    ),
)
_MAX_FIELD_CHARS = 1_000_000
#: The output formats as types (the lists are `brdf_client.wire`'s).
EstimateFormat = Literal[tuple(ESTIMATE_FORMATS)]  # type: ignore[valid-type]
RelightFormat = Literal[tuple(RELIGHT_FORMATS)]  # type: ignore[valid-type]


class EstimateImagesOptions(BaseModel):
    """Options of ``POST /v1/estimators/{estimator_id}/estimate/images``."""

    model_config = ConfigDict(extra="forbid")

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
    angles_deg: str | None = Field(
        default=None,
        max_length=_MAX_FIELD_CHARS,
        description=(
            "Subset of the estimator's grid angles, degrees: a JSON list ([0, 30, 45]) or "
            "comma-separated numbers (0,30,45). All angles when omitted."
        ),
    )
    white_reflectance: float = _WHITE_REFLECTANCE


class RelightOptions(BaseModel):
    """Options of ``POST /v1/estimators/{estimator_id}/relight``."""

    model_config = ConfigDict(extra="forbid")

    targets: str = Field(
        min_length=2,
        max_length=_MAX_FIELD_CHARS,
        description=(
            "JSON list (at most 256) of target illuminations in the rig's forms (or one "
            "illumination per repeated targets part, as generated clients send a list; the "
            "form holds at most 16 text fields): "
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
    scale: float = Field(
        default=1.0,
        gt=0.0,
        le=1e12,
        description="Factor applied before quantising to 16-bit PNG (values clip at 65535).",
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
        "images": _file_parts(
            "The m images in illumination order (repeated part), or one multi-page TIFF, or "
            "one .npy of shape (m, H, W) or (m, H, W, C). TIFF: 8/16-bit unsigned or 32-bit "
            "float, grey or RGB; PNG: 8/16-bit grey or RGB."
        ),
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
