"""Schemas of the rig endpoints (docs/http.md, 'Rigs').

Offers:

- `RigDefinition`: the body of ``POST /v1/rigs``: view, grid, sensitivity (and optional
  per-channel sensitivities for RGB cameras), illuminations.
- The illumination forms: `MeasuredIllumination`, `PointSourcesIllumination`,
  `SourceArrayIllumination`, `DistantIllumination` (`Illumination` is their union, told
  apart by the one member each has or an optional ``kind``), with `PointSourceSpec`,
  `SourceArraySpec`, `DistantSpec` and `AngleRange`.
- Responses: `RigOut` (with `IlluminationGeometry` and `SourcePosition`, what a drawing
  of the rig needs), `RigPage`, `SystemMatrixOut`.
- `SimulateRequest`, `SimulateOut`: ``POST /v1/rigs/{rig_id}/simulate``.

Sizes (illuminations m, angles n, sources) are bounded in the schema by the ceilings of
`service.schemas` (the defaults of their settings); a setting lowered below its ceiling, a
grid range with too many angles, and the work of a request (pixels, values) are refused
with a 413 naming the setting.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, WithJsonSchema, model_validator

from service.openapi_parts import REF_TEMPLATE
from service.schemas import (
    ID_DESCRIPTION,
    MAX_ANGLES,
    MAX_ILLUMINATIONS,
    MAX_INTENSITY,
    MAX_LENGTH_CM,
    MAX_SOURCES,
    MIN_SENSITIVITY,
    ApiModel,
    BrdfMatrix,
    NoiseSpec,
    Page,
    ReflectanceFamily,
    ReflectanceParameters,
    kind_field,
    kinded_union,
)

__all__ = [
    "AngleRange",
    "DistantIllumination",
    "DistantSpec",
    "Illumination",
    "IlluminationGeometry",
    "MeasuredIllumination",
    "PointSourceSpec",
    "PointSourcesIllumination",
    "RigDefinition",
    "RigOut",
    "RigPage",
    "SimulateOut",
    "SimulateRequest",
    "SourceArrayIllumination",
    "SourceArraySpec",
    "SourcePosition",
    "SystemMatrixOut",
]

_ANGLE = {"gt": -90.0, "lt": 90.0}
_LENGTH = {"le": MAX_LENGTH_CM}
_INTENSITY = {"ge": 0.0, "le": MAX_INTENSITY}
_LightValue = Annotated[float, Field(ge=0.0, le=MAX_INTENSITY)]
_AxisComponent = Annotated[float, Field(ge=-MAX_LENGTH_CM, le=MAX_LENGTH_CM)]


class AngleRange(ApiModel):
    """An evenly spaced grid: start, start + step, ... up to stop (inclusive on the grid)."""

    start: float = Field(description="First angle in degrees, in (-90, 90).", **_ANGLE)
    stop: float = Field(description="Last angle in degrees, in (-90, 90), >= start.", **_ANGLE)
    step: float = Field(gt=0.0, lt=180.0, description="Spacing in degrees, > 0.")


class PointSourceSpec(ApiModel):
    """One point source in the incidence plane (the measured point is the origin)."""

    x_cm: float = Field(
        ge=-MAX_LENGTH_CM,
        description="Position along the surface, in cm (+x: away from the camera), |x| <= 1e6.",
        **_LENGTH,
    )
    z_cm: float = Field(
        gt=0.0, description="Height above the surface in cm, in (0, 1e6].", **_LENGTH
    )
    intensity: float = Field(
        default=1.0, description="Intensity along the axis, in [0, 1e12].", **_INTENSITY
    )
    anisotropy: float = Field(
        default=0.0,
        ge=0.0,
        le=1000.0,
        description="Emission exponent mu of I cos(psi)^mu (0 isotropic, 1 Lambertian).",
    )
    axis: list[_AxisComponent] | None = Field(
        default=None,
        min_length=2,
        max_length=2,
        description="Direction [ax, az] the source points along; absent: at the point.",
    )


class SourceArraySpec(ApiModel):
    """The patent's array of evenly spaced sources on a light plane."""

    centre_deg: float = Field(description="Direction of the array's centre, degrees.", **_ANGLE)
    distance_cm: float = Field(
        gt=0.0, description="Distance of the centre from the point, cm, in (0, 1e6].", **_LENGTH
    )
    count: int = Field(
        default=5,
        ge=1,
        le=MAX_SOURCES,
        description=f"Number of sources, 1 to {MAX_SOURCES} (at most max_sources).",
    )
    spacing_cm: float = Field(
        default=0.17,
        ge=0.0,
        description="Distance between neighbouring sources, cm, in [0, 1e6].",
        **_LENGTH,
    )
    intensity: float = Field(
        default=1.0, description="Intensity of each source, in [0, 1e12].", **_INTENSITY
    )
    anisotropy: float = Field(
        default=0.0, ge=0.0, le=1000.0, description="Emission exponent mu of each source."
    )


class DistantSpec(ApiModel):
    """An ideal distant light: one ray at theta with irradiance E = irradiance cos(theta)."""

    theta_deg: float = Field(description="Incidence angle in degrees, in (-90, 90).", **_ANGLE)
    irradiance: float = Field(
        default=1.0,
        description="Irradiance of a surface facing the light, in [0, 1e12].",
        **_INTENSITY,
    )


class MeasuredIllumination(ApiModel):
    """A light distribution measured on the grid."""

    kind: Literal["measured"] = kind_field("measured")
    measured: list[_LightValue] = Field(
        min_length=1,
        max_length=MAX_ANGLES,
        description="l(theta_1) .. l(theta_n): one value in [0, 1e12] per grid angle.",
    )


class PointSourcesIllumination(ApiModel):
    """One illumination made of several point sources."""

    kind: Literal["point_sources"] = kind_field("point_sources")
    point_sources: list[PointSourceSpec] = Field(
        min_length=1,
        max_length=MAX_SOURCES,
        description="The sources lit together (at most max_sources).",
    )


class SourceArrayIllumination(ApiModel):
    """One illumination by a source array."""

    kind: Literal["source_array"] = kind_field("source_array")
    source_array: SourceArraySpec = Field(description="The array.")


class DistantIllumination(ApiModel):
    """One illumination by an ideal distant light."""

    kind: Literal["distant"] = kind_field("distant")
    distant: DistantSpec = Field(description="The light.")


Illumination = kinded_union(
    "Illumination",
    {
        "measured": MeasuredIllumination,
        "point_sources": PointSourcesIllumination,
        "source_array": SourceArrayIllumination,
        "distant": DistantIllumination,
    },
    what="an illumination",
    description=(
        "One illumination: exactly one of the members measured, point_sources, "
        "source_array or distant (an optional kind member names the same)."
    ),
)
"""One illumination in one of the four forms."""


class RigDefinition(ApiModel):
    """A measurement rig: camera direction, grid, sensitivity and illuminations."""

    label: str | None = Field(
        default=None,
        max_length=200,
        description="Free label (not part of the id; the first registration's is kept).",
    )
    view_deg: float = Field(
        description="Camera angle in degrees (the camera looks from -view_deg).", **_ANGLE
    )
    angles_deg: (
        AngleRange
        | Annotated[
            list[Annotated[float, Field(**_ANGLE)]], Field(min_length=1, max_length=MAX_ANGLES)
        ]
    ) = Field(
        description=(
            "Incidence-angle grid: {start, stop, step} or an increasing list, degrees in "
            "(-90, 90), at most max_angles angles."
        ),
    )
    sensitivity: float = Field(
        default=1.0,
        ge=MIN_SENSITIVITY,
        le=MAX_INTENSITY,
        description="Camera total sensitivity s, in [1e-12, 1e12].",
    )
    channel_sensitivity: list[Annotated[float, Field(gt=0.0, le=MAX_INTENSITY)]] | None = Field(
        default=None,
        min_length=1,
        max_length=16,
        description=(
            "Optional relative sensitivity of each colour channel (e.g. [r, g, b]) for "
            "image stacks; each > 0. H uses `sensitivity`."
        ),
    )
    illuminations: list[Illumination] = Field(
        min_length=1,
        max_length=MAX_ILLUMINATIONS,
        description="The m illuminations, in pixel-vector order (at most max_illuminations).",
    )


class SourcePosition(BaseModel):
    """Where one point source of an illumination is (the measured point is the origin)."""

    x_cm: float = Field(description="Position along the surface, cm (+x: away from the camera).")
    z_cm: float = Field(description="Height above the surface, cm.")
    intensity: float = Field(description="Intensity along the source's axis.")


class IlluminationGeometry(BaseModel):
    """What a drawing of one illumination needs: its sources and its nominal angle."""

    kind: Literal["source_array", "point_sources", "distant", "measured"] = Field(
        description="The illumination's form in the rig definition."
    )
    nominal_deg: float | None = Field(
        description=(
            "The one angle it is idealised to: a source array's centre, a distant light's "
            "angle, else the irradiance-weighted mean angle (null if it gives no light)."
        )
    )
    sources: list[SourcePosition] = Field(
        description="Every point source (a source array's on its light plane); none for "
        "a distant light or a measured distribution."
    )


class RigOut(BaseModel):
    """A stored rig."""

    id: str = Field(description=ID_DESCRIPTION)
    label: str | None = Field(description="Label of the first registration.")
    created_at: str = Field(description="Time of the first registration (ISO 8601 UTC).")
    m: int = Field(description="Number of illuminations (length of a pixel vector).")
    n: int = Field(description="Number of grid angles (length of a BRDF).")
    view_deg: float = Field(description="Camera angle in degrees.")
    angles_deg: list[float] = Field(description="The grid's angles in degrees.")
    sensitivity: float = Field(description="Camera total sensitivity s.")
    channel_sensitivity: list[float] | None = Field(
        default=None, description="Per-channel relative sensitivities, if given."
    )
    condition_number: float | None = Field(
        default=None,
        description=(
            "2-norm condition number of H (null if H is rank-deficient; not computed in lists)."
        ),
    )
    geometry: list[IlluminationGeometry] | None = Field(
        default=None,
        description="Per illumination, its sources and nominal angle (not computed in lists).",
    )
    definition: Annotated[
        dict[str, Any],
        WithJsonSchema({"allOf": [{"$ref": REF_TEMPLATE.format(model="RigDefinition")}]}),
    ] = Field(
        description=(
            "The canonical definition: defaults filled, no label, each illumination with its "
            "kind (the id hashes it without the kinds)."
        )
    )


class RigPage(Page):
    """One page of rigs, oldest first."""

    items: list[RigOut] = Field(description="The rigs of this page.")


class SystemMatrixOut(BaseModel):
    """The system matrix H of a rig."""

    rig_id: str = Field(description=ID_DESCRIPTION)
    m: int = Field(description="Rows: illuminations.")
    n: int = Field(description="Columns: grid angles.")
    angles_deg: list[float] = Field(description="The grid's angles in degrees.")
    H: list[list[float]] = Field(description="H (m x n), row i = s * l_i on the grid.")


class SimulateRequest(ApiModel):
    """Pixel values for given BRDFs, or for all combinations of a family's parameters."""

    brdfs: BrdfMatrix | None = Field(
        default=None,
        min_length=1,
        description="P BRDFs on the rig's grid (luminance factors); v = H rho.",
    )
    model: ReflectanceFamily | None = Field(
        default=None,
        description="Reflectance family of `parameters` (ward, lambert, cook_torrance, ...).",
    )
    parameters: ReflectanceParameters | None = Field(
        default=None,
        max_length=16,
        description="Parameter lists of `model`; every combination is one pixel vector.",
    )
    exact: bool = Field(
        default=False,
        description=(
            "For `model`: use the ray-exact forward model (each ray at its own angle) "
            "instead of H rho on the grid."
        ),
    )
    noise: NoiseSpec | None = Field(default=None, description="Noise added to the values.")
    seed: int | None = Field(
        default=None,
        ge=0,
        # lt 2**63, not le 2**63 - 1: the document's bounds pass through floats, and 2**63
        # is one exactly (2**63 - 1 would round up to it and allow 2**63 .. 2**63 + 1023)
        lt=2**63,
        description="Seed of the noise generator (same seed, same noise); absent: random.",
    )

    @model_validator(mode="after")
    def _one_source(self) -> SimulateRequest:
        if self.brdfs is not None and (self.model is not None or self.parameters is not None):
            raise ValueError("give either brdfs or model with parameters, not both")
        if self.brdfs is None and (self.model is None or self.parameters is None):
            raise ValueError('give brdfs, or model and parameters (e.g. "model": "ward")')
        if self.brdfs is not None and self.exact:
            raise ValueError("exact applies to model parameters; brdfs are simulated as H rho")
        return self


class SimulateOut(BaseModel):
    """Simulated pixel values."""

    rig_id: str = Field(description=ID_DESCRIPTION)
    angles_deg: list[float] = Field(description="The grid's angles in degrees.")
    pixels: list[list[float]] = Field(description="P pixel vectors (P x m).")
    brdf: list[list[float]] | None = Field(
        default=None, description="For `model`: the BRDFs on the grid (P x n)."
    )
    parameters: dict[str, list[float]] | None = Field(
        default=None, description="For `model`: the parameters of each pixel vector."
    )
    exact: bool = Field(description="Whether the ray-exact forward model was used.")
    noise: NoiseSpec | None = Field(default=None, description="The noise model applied.")
    seed: int | None = Field(default=None, description="The noise seed used.")
