"""Schemas of the object endpoints (stored captures, docs/http.md, 'Objects').

Offers:

- `CreateObjectOptions`: the text fields of ``POST /v1/objects`` (``estimator_id``,
  ``label``, ``white_reflectance``).
- `ObjectOut`, `ObjectPage`: an object's metadata (size, m, channels, estimator, rig,
  created, the deep-zoom pyramid and the layers its tiles offer).
- `PixelOut`: ``GET /v1/objects/{object_id}/pixels/{x},{y}``.
- `TILE_SIZE`, `LAYERS_*`: the fixed tile size and layer names.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from service.schemas import Page

__all__ = [
    "TILE_SIZE",
    "CreateObjectOptions",
    "IIIFInfo",
    "IIIFSize",
    "IIIFTiles",
    "ObjectOut",
    "ObjectPage",
    "PixelOut",
]

#: Edge of a deep-zoom tile in pixels (edge tiles are smaller; no overlap).
TILE_SIZE = 256
_ID_MAX = 128
LABEL_MAX = 256


class CreateObjectOptions(BaseModel):
    """Text fields of ``POST /v1/objects`` (beside the file parts images, dark, white)."""

    model_config = ConfigDict(extra="forbid")

    estimator_id: str = Field(
        min_length=1,
        max_length=_ID_MAX,
        description="The estimator that looks at the object (its rig defines m and units).",
    )
    label: str | None = Field(
        default=None,
        max_length=LABEL_MAX,
        description="Free label (not part of the identity; the first upload's is kept).",
    )
    white_reflectance: float = Field(
        default=1.0,
        gt=0.0,
        le=100.0,
        description=(
            "Luminance factor of the white target in the `white` frames (1 for a perfect "
            "diffuser); the flat-field multiplies by it."
        ),
    )


class ObjectOut(BaseModel):
    """A stored object: a normalised image stack and the estimator that looks at it."""

    id: str = Field(
        description=(
            "Content hash (SHA-256 hex) of the estimator id and the normalised stack: the "
            "same upload (same images, dark, white and estimator) is the same object."
        )
    )
    label: str | None = Field(description="Label of the first upload.")
    created_at: str = Field(description="Time of the first upload (ISO 8601 UTC).")
    estimator_id: str = Field(description="The estimator used for BRDFs and relighting.")
    rig_id: str = Field(description="The estimator's rig.")
    method: str = Field(description="The estimator's method (wiener, model_fit, ...).")
    width: int = Field(ge=1, description="Image width W in pixels (full resolution).")
    height: int = Field(ge=1, description="Image height H in pixels.")
    channels: int = Field(ge=1, description="Colour channels C (1 grey, 3 RGB).")
    m: int = Field(ge=1, description="Frames per pixel: the rig's illuminations.")
    dtype: str = Field(
        description=(
            "How the normalised stack is stored: float32, or float16 when the setting "
            "object_dtype asks for it and the values fit (half the bytes, ~3 digits)."
        )
    )
    dark: bool = Field(description="Whether dark frames were subtracted.")
    white: bool = Field(
        description=(
            "Whether white frames flat-fielded the stack (then its values are in the rig's "
            "units and BRDFs are luminance factors; without, values are the camera's)."
        )
    )
    tile_size: int = Field(description="Edge of a tile in pixels (256; edge tiles smaller).")
    max_level: int = Field(
        ge=0,
        description=(
            "Deep-zoom level of full resolution, ceil(log2(max(W, H))); level L has "
            "ceil(W / 2^(max_level - L)) x ceil(H / 2^(max_level - L)) pixels (Deep Zoom)."
        ),
    )
    layers: list[str] = Field(
        description=(
            "Layers the tiles offer (query `layer`): `relit` always, `brdf` (at a grid "
            "angle), and for model-fit estimators the parameter maps, `residual` and "
            "`converged`."
        )
    )
    exposure_reference: float = Field(
        description=(
            "Relit value that `scale=auto` maps to full scale, relative to a perfect "
            "diffuser's under the same light: 1 with white frames, else the object's "
            "99th-percentile response relative to white (the median over the rig's illuminations)."
        )
    )
    warnings: list[str] = Field(
        default_factory=list,
        description="What looked wrong in the upload (e.g. BRDFs far outside a physical range).",
    )
    tiles: str = Field(description="URL template of the relit tiles.")
    iiif: str = Field(description="IIIF Image API 3.0 base URI (default light).")
    bytes: int = Field(ge=0, description="Bytes of the stored chunks (all levels).")


class ObjectPage(Page):
    """One page of objects, oldest first."""

    items: list[ObjectOut] = Field(description="The objects of this page.")


class PixelOut(BaseModel):
    """The BRDF at one pixel of an object (full resolution)."""

    object_id: str = Field(description="The object.")
    x: int = Field(ge=0, description="Column, from the left.")
    y: int = Field(ge=0, description="Row, from the top.")
    angles_deg: list[float] = Field(description="The estimator's grid angles in degrees.")
    brdf: list[float] = Field(
        description=(
            "Estimated BRDF (luminance factor) on the grid; the mean over channels for a "
            "colour object (see brdf_channels)."
        )
    )
    brdf_channels: list[list[float]] | None = Field(
        default=None, description="One BRDF per channel (colour objects only)."
    )
    error_std: list[float] | None = Field(
        description=(
            "Predicted standard deviation of the estimation error at each angle (from the "
            "estimator's training prior and noise model; a posterior's at this pixel for "
            "wiener_mixture, and near_field's own estimator of this pixel's point); null if "
            "the estimator has none."
        )
    )
    v: list[list[float]] = Field(
        description="The stored normalised pixel values, one list of m per channel."
    )
    parameters: dict[str, list[float]] | None = Field(
        default=None,
        description="Model-fit estimators: the fitted parameters by name, one per channel.",
    )
    residual: list[float] | None = Field(
        default=None, description="Model-fit estimators: RMS pixel residual per channel."
    )
    converged: list[bool] | None = Field(
        default=None, description="Model-fit estimators: whether each channel's fit converged."
    )
    extra: dict[str, Any] | None = Field(
        default=None, description="Estimator-specific members (e.g. mixture weights)."
    )
    field: list[float] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs: the estimated reflectance field on the rig's directions "
            "(the mean over channels), as brdf."
        ),
    )
    normals: list[float] | None = Field(
        default=None, description="Hemisphere rigs: the unit normal (x, y, z) of the field."
    )
    albedo: list[float] | None = Field(
        default=None, description="Hemisphere rigs: the albedo of the field, per channel."
    )


class IIIFSize(BaseModel):
    """A size the image service offers (one pyramid level)."""

    width: int = Field(ge=1, description="Width in pixels.")
    height: int = Field(ge=1, description="Height in pixels.")


class IIIFTiles(BaseModel):
    """The tiles of the image service."""

    width: int = Field(ge=1, description="Tile width in pixels.")
    height: int = Field(ge=1, description="Tile height in pixels.")
    scaleFactors: list[int] = Field(description="Resolutions served as tiles, 1 = full.")  # noqa: N815


class IIIFInfo(BaseModel):
    """The IIIF Image API 3.0 image information document (info.json)."""

    model_config = ConfigDict(populate_by_name=True)

    context: str = Field(alias="@context", description="http://iiif.io/api/image/3/context.json")
    id: str = Field(description="The base URI of the image service.")
    type: str = Field(description="ImageService3.")
    protocol: str = Field(description="http://iiif.io/api/image.")
    profile: str = Field(description="Compliance level: level2.")
    width: int = Field(ge=1, description="Full-resolution width.")
    height: int = Field(ge=1, description="Full-resolution height.")
    maxArea: int = Field(ge=1, description="Most pixels of one image answer.")  # noqa: N815
    maxWidth: int = Field(ge=1, description="Most pixels of an answer's width.")  # noqa: N815
    maxHeight: int = Field(ge=1, description="Most pixels of an answer's height.")  # noqa: N815
    sizes: list[IIIFSize] = Field(description="Sizes offered whole (pyramid levels).")
    tiles: list[IIIFTiles] = Field(description="Tile sizes and scale factors.")
    extraQualities: list[str] = Field(description="Qualities beyond default.")  # noqa: N815
    extraFormats: list[str] = Field(description="Formats beyond jpg and png.")  # noqa: N815
    extraFeatures: list[str] = Field(description="Features beyond level 2.")  # noqa: N815
