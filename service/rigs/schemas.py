"""Schemas of the rig endpoints (docs/http.md, 'Rigs').

Offers:

- `RigDefinition`: the body of ``POST /v1/rigs``: an in-plane rig (view, grid
  ``angles_deg``) or a hemisphere rig (``directions``, ``camera``; issue 18, DESIGN 5),
  sensitivity (and optional per-channel sensitivities for RGB cameras), illuminations.
- The illumination forms of in-plane rigs: `PointSourcesIllumination`,
  `SourceArrayIllumination`, `DistantIllumination`; of hemisphere rigs:
  `DirectionalIllumination`, `PointIllumination`, `PointsIllumination`; of both:
  `MeasuredIllumination` (`Illumination` is their union, told apart by the one member
  each has or an optional ``kind``), with `PointSourceSpec`, `SourceArraySpec`,
  `DistantSpec`, `AngleRange`, `DirectionalSpec`, `LedSpec`.
- `HemisphereSpec`, `CameraSpec`: a hemisphere rig's domain and camera;
  `PLANE_KINDS`, `HEMISPHERE_KINDS`: the illumination kinds of each kind of rig.
- Responses: `RigOut` (with `IlluminationGeometry` and `SourcePosition`, what a drawing
  of the rig needs), `RigPage`, `SystemMatrixOut`, `DirectionsOut` (a hemisphere rig's
  domain).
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
    MAX_DIRECTIONS,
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
    "HEMISPHERE_KINDS",
    "PLANE_KINDS",
    "AngleRange",
    "CameraSpec",
    "DirectionalIllumination",
    "DirectionalSpec",
    "DirectionsOut",
    "DistantIllumination",
    "DistantSpec",
    "HemisphereSpec",
    "Illumination",
    "IlluminationGeometry",
    "LedSpec",
    "MeasuredIllumination",
    "PointIllumination",
    "PointSourceSpec",
    "PointSourcesIllumination",
    "PointsIllumination",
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
    """A light distribution measured on the rig's domain (grid angles or directions)."""

    kind: Literal["measured"] = kind_field("measured")
    measured: list[_LightValue] = Field(
        min_length=1,
        max_length=MAX_DIRECTIONS,
        description=(
            "l_1 .. l_n: one value in [0, 1e12] per grid angle (in-plane rig, at most "
            "max_angles) or per domain direction (hemisphere rig, at most max_directions)."
        ),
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


# --- hemisphere rigs (issue 18, DESIGN 5) ---------------------------------------------

_Coordinate = Annotated[float, Field(ge=-MAX_LENGTH_CM, le=MAX_LENGTH_CM)]
#: A 3-vector in the hemisphere frame (x right in the image, y to its top row, +z out).
_Vector = Annotated[list[_Coordinate], Field(min_length=3, max_length=3)]
#: One intensity, or one per colour channel ([r, g, b]).
_Intensity = (
    Annotated[float, Field(ge=0.0, le=MAX_INTENSITY)]
    | Annotated[list[_LightValue], Field(min_length=1, max_length=16)]
)
_INTENSITY_DESCRIPTION = (
    "Intensity I in [0, 1e12], or one per colour channel ([r, g, b]; H uses their mean "
    "and pixel values of channel c are divided by I_c / mean)."
)


def _nonzero(vector: list[float], what: str) -> list[float]:
    if not any(vector):
        raise ValueError(f"{what} must not be the zero vector")
    return vector


class DirectionalSpec(ApiModel):
    """A distant light: one ray from ``direction`` with irradiance ``intensity``."""

    direction: _Vector = Field(
        description="Direction [x, y, z] towards the light (normalised), above the object: z > 0."
    )
    intensity: _Intensity = Field(default=1.0, description=_INTENSITY_DESCRIPTION)

    @model_validator(mode="after")
    def _above(self) -> DirectionalSpec:
        _nonzero(self.direction, "direction")
        if not self.direction[2] > 0.0:
            raise ValueError(
                f"direction {self.direction} is below or on the horizon (z must be > 0: the "
                "light must be above the object)"
            )
        return self


class LedSpec(ApiModel):
    """A near point light (an LED): I max(0, axis . (x - S)/|x - S|)^mu / |x - S|^2 at x."""

    position_cm: _Vector = Field(
        description="Position S [x, y, z] in cm (the measured point is the origin), z > 0."
    )
    axis: _Vector | None = Field(
        default=None,
        description="Direction [x, y, z] the LED points along; absent: at the origin.",
    )
    mu: float = Field(
        default=0.0,
        ge=0.0,
        le=1000.0,
        description="Anisotropy mu >= 0 of its emission (0 isotropic, 1 Lambertian).",
    )
    intensity: _Intensity = Field(default=1.0, description=_INTENSITY_DESCRIPTION)

    @model_validator(mode="after")
    def _above(self) -> LedSpec:
        if not self.position_cm[2] > 0.0:
            raise ValueError(
                f"position_cm {self.position_cm} is not above the object (z must be > 0)"
            )
        if self.axis is not None:
            _nonzero(self.axis, "axis")
        return self


class DirectionalIllumination(ApiModel):
    """One illumination by a distant light (hemisphere rigs)."""

    kind: Literal["directional"] = kind_field("directional")
    directional: DirectionalSpec = Field(description="The light.")


class PointIllumination(ApiModel):
    """One illumination by one near point light (hemisphere rigs)."""

    kind: Literal["point"] = kind_field("point")
    point: LedSpec = Field(description="The LED.")


class PointsIllumination(ApiModel):
    """One illumination by several near point lights lit together (hemisphere rigs)."""

    kind: Literal["points"] = kind_field("points")
    points: list[LedSpec] = Field(
        min_length=1,
        max_length=MAX_SOURCES,
        description="The LEDs lit together (at most max_sources), e.g. the patent's arrays.",
    )


#: The illumination kinds of each kind of rig (measured is on the rig's own domain).
PLANE_KINDS = ("measured", "point_sources", "source_array", "distant")
HEMISPHERE_KINDS = ("measured", "directional", "point", "points")


class HemisphereSpec(ApiModel):
    """The near-uniform hemisphere at a resolution (the service chooses the directions)."""

    resolution_deg: float = Field(
        gt=0.0,
        le=90.0,
        description=(
            "Angular spacing in degrees, in (0, 90] (3 gives about 2,300 directions; at "
            "most max_directions)."
        ),
    )


class _HemisphereDomain(ApiModel):
    hemisphere: HemisphereSpec = Field(description="The near-uniform set at a resolution.")


class CameraSpec(ApiModel):
    """The camera of a hemisphere rig: orthographic along ``direction``."""

    direction: _Vector = Field(
        default_factory=lambda: [0.0, 0.0, 1.0],
        description="Direction [x, y, z] towards the camera (default +z), z > 0.",
    )
    pixel_size_cm: float | None = Field(
        default=None,
        gt=0.0,
        le=MAX_LENGTH_CM,
        description=(
            "Size of a pixel on the object in cm: pixel (col, row) is the point "
            "((col - cx) p, (cy - row) p, 0), so near lights reach each pixel from its own "
            "direction and distance. Absent: every pixel is the origin."
        ),
    )
    principal_point_px: Annotated[list[float], Field(min_length=2, max_length=2)] | None = Field(
        default=None,
        description=("(cx, cy) in pixels, with pixel_size_cm; default ((W - 1)/2, (H - 1)/2)."),
    )

    @model_validator(mode="after")
    def _consistent(self) -> CameraSpec:
        _nonzero(self.direction, "camera direction")
        if not self.direction[2] > 0.0:
            raise ValueError(
                f"camera direction {self.direction} must look at the object from above (z > 0)"
            )
        if self.principal_point_px is not None and self.pixel_size_cm is None:
            raise ValueError("principal_point_px needs pixel_size_cm")
        for value in self.principal_point_px or ():
            if not abs(value) <= MAX_LENGTH_CM:
                raise ValueError(f"principal_point_px values must lie within +-{MAX_LENGTH_CM:g}")
        return self


Illumination = kinded_union(
    "Illumination",
    {
        "measured": MeasuredIllumination,
        "point_sources": PointSourcesIllumination,
        "source_array": SourceArrayIllumination,
        "distant": DistantIllumination,
        "directional": DirectionalIllumination,
        "point": PointIllumination,
        "points": PointsIllumination,
    },
    what="an illumination",
    description=(
        "One illumination: exactly one of the members measured, point_sources, "
        "source_array or distant (in-plane rigs), directional, point or points (hemisphere "
        "rigs), or measured (both; an optional kind member names the same)."
    ),
)
"""One illumination in one of the seven forms."""


_DIRECTION_LIST = Annotated[list[_Vector], Field(min_length=3, max_length=MAX_DIRECTIONS)]


class RigDefinition(ApiModel):
    """A measurement rig: in the incidence plane (``view_deg``, ``angles_deg``) or on the
    hemisphere (``directions``, ``camera``); sensitivity and illuminations."""

    label: str | None = Field(
        default=None,
        max_length=200,
        description="Free label (not part of the id; the first registration's is kept).",
    )
    view_deg: float | None = Field(
        default=None,
        description=(
            "In-plane rigs (required with angles_deg): camera angle in degrees (the camera "
            "looks from -view_deg)."
        ),
        **_ANGLE,
    )
    angles_deg: (
        AngleRange
        | Annotated[
            list[Annotated[float, Field(**_ANGLE)]], Field(min_length=1, max_length=MAX_ANGLES)
        ]
        | None
    ) = Field(
        default=None,
        description=(
            "In-plane rigs: the incidence-angle grid: {start, stop, step} or an increasing "
            "list, degrees in (-90, 90), at most max_angles angles. Give it or directions."
        ),
    )
    directions: _HemisphereDomain | _DIRECTION_LIST | None = Field(
        default=None,
        description=(
            'Hemisphere rigs: the incidence domain, {"hemisphere": {"resolution_deg": r}} '
            "(a near-uniform set with solid angles, GET /v1/rigs/{rig_id}/directions) or an "
            "explicit list of unit vectors [x, y, z] with z >= 0 (at most max_directions). "
            "Replaces angles_deg (and view_deg)."
        ),
    )
    camera: CameraSpec | None = Field(
        default=None,
        description="Hemisphere rigs: the camera (default: orthographic along +z).",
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
        description=(
            "The m illuminations, in pixel-vector order (at most max_illuminations): "
            f"{', '.join(PLANE_KINDS)} on in-plane rigs, {', '.join(HEMISPHERE_KINDS)} on "
            "hemisphere rigs."
        ),
    )

    @property
    def is_hemisphere(self) -> bool:
        """Whether this is a hemisphere rig (it has ``directions``)."""
        return self.directions is not None

    @model_validator(mode="after")
    def _one_kind_of_rig(self) -> RigDefinition:
        if self.angles_deg is not None and self.directions is not None:
            raise ValueError(
                "give angles_deg (an in-plane rig) or directions (a hemisphere rig), not both"
            )
        if self.directions is None:
            if self.angles_deg is None:
                raise ValueError(
                    "a rig needs angles_deg (in-plane, with view_deg) or directions (hemisphere: "
                    '{"hemisphere": {"resolution_deg": r}} or a list of unit vectors)'
                )
            if self.view_deg is None:
                raise ValueError("an in-plane rig (angles_deg) needs view_deg")
            if self.camera is not None:
                raise ValueError(
                    "camera applies to hemisphere rigs (directions); an in-plane rig has view_deg"
                )
            allowed = PLANE_KINDS
        else:
            if self.view_deg is not None:
                raise ValueError(
                    "a hemisphere rig (directions) has no view_deg; its camera is "
                    "camera.direction (default [0, 0, 1])"
                )
            if self.camera is None:
                self.camera = CameraSpec()
            allowed = HEMISPHERE_KINDS
        for index, illumination in enumerate(self.illuminations):
            if illumination.kind not in allowed:
                rig = "a hemisphere" if self.directions is not None else "an in-plane"
                raise ValueError(
                    f"illumination {index} is {illumination.kind!r}, which {rig} rig does not "
                    f"take; expected one of {', '.join(allowed)}"
                )
        return self


class SourcePosition(BaseModel):
    """Where one point source of an illumination is (the measured point is the origin)."""

    x_cm: float = Field(description="Position along the surface, cm (+x: away from the camera).")
    y_cm: float | None = Field(
        default=None, description="Hemisphere rigs: position towards the image's top row, cm."
    )
    z_cm: float = Field(description="Height above the surface, cm.")
    intensity: float = Field(description="Intensity along the source's axis (mean of channels).")


class IlluminationGeometry(BaseModel):
    """What a drawing of one illumination needs: its sources and its nominal angle."""

    kind: Literal[
        "source_array", "point_sources", "distant", "measured", "directional", "point", "points"
    ] = Field(description="The illumination's form in the rig definition.")
    nominal_deg: float | None = Field(
        description=(
            "In-plane rigs: the one angle it is idealised to: a source array's centre, a "
            "distant light's angle, else the irradiance-weighted mean angle (null if it gives "
            "no light; null on hemisphere rigs)."
        )
    )
    direction: list[float] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs: the unit direction [x, y, z] towards the light from the origin "
            "(a directional light's; the LED's position, or the mean of the LEDs' positions, "
            "normalised); null for a measured distribution."
        ),
    )
    sources: list[SourcePosition] = Field(
        description="Every point source (a source array's on its light plane); none for "
        "a distant or directional light or a measured distribution."
    )


class RigOut(BaseModel):
    """A stored rig."""

    id: str = Field(description=ID_DESCRIPTION)
    label: str | None = Field(description="Label of the first registration.")
    created_at: str = Field(description="Time of the first registration (ISO 8601 UTC).")
    domain: Literal["plane", "hemisphere"] = Field(
        description="plane: an in-plane rig (angles_deg); hemisphere: lights anywhere above it."
    )
    m: int = Field(description="Number of illuminations (length of a pixel vector).")
    n: int = Field(
        description="Number of grid angles or domain directions (length of a BRDF or field)."
    )
    view_deg: float | None = Field(
        default=None, description="In-plane rigs: camera angle in degrees."
    )
    angles_deg: list[float] | None = Field(
        default=None, description="In-plane rigs: the grid's angles in degrees."
    )
    camera: CameraSpec | None = Field(
        default=None, description="Hemisphere rigs: the camera (directions: GET .../directions)."
    )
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
    n: int = Field(description="Columns: grid angles or domain directions.")
    angles_deg: list[float] | None = Field(
        default=None, description="In-plane rigs: the grid's angles in degrees."
    )
    H: list[list[float]] = Field(
        description="H (m x n), row i = s * l_i on the grid (or the rig's directions)."
    )


class DirectionsOut(BaseModel):
    """A hemisphere rig's incidence domain."""

    rig_id: str = Field(description=ID_DESCRIPTION)
    n: int = Field(description="Number of directions.")
    directions: list[list[float]] = Field(
        description="The n unit vectors [x, y, z] (z >= 0), in the order of H's columns."
    )
    solid_angles_sr: list[float] = Field(
        description="The solid angle of each direction's cell, steradians (summing to 2 pi)."
    )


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
    normal: _Vector | None = Field(
        default=None,
        description=(
            "Hemisphere rigs, with `model`: the surface normal [x, y, z] (z > 0, normalised) "
            "of every simulated pixel; default +z."
        ),
    )
    normals: list[_Vector] | None = Field(
        default=None,
        min_length=1,
        max_length=10_000,
        description=(
            "Hemisphere rigs, with `model`: several normals; every parameter combination "
            "under every normal (row i K + k: combination i, normal k), as a prior's "
            "materials times normals."
        ),
    )
    position_cm: _Vector | None = Field(
        default=None,
        description=(
            "Hemisphere rigs: the point [x, y, z] of the object, cm, that the lights reach "
            "(near lights reach each point from its own direction and distance); default the "
            "origin."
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
        if self.normal is not None and self.normals is not None:
            raise ValueError("give normal or normals, not both")
        if (self.normal is not None or self.normals is not None) and self.brdfs is not None:
            raise ValueError(
                "normal and normals apply to model parameters; brdfs are reflectance fields "
                "that already hold their normal"
            )
        given = self.normals or ([self.normal] if self.normal is not None else [])
        for index, normal in enumerate(given):
            if not normal[2] > 0.0:
                raise ValueError(f"normal {index} {normal} must face the camera's side (z > 0)")
        return self


class SimulateOut(BaseModel):
    """Simulated pixel values."""

    rig_id: str = Field(description=ID_DESCRIPTION)
    angles_deg: list[float] | None = Field(
        default=None, description="In-plane rigs: the grid's angles in degrees."
    )
    pixels: list[list[float]] = Field(description="P pixel vectors (P x m).")
    brdf: list[list[float]] | None = Field(
        default=None, description="In-plane rigs, for `model`: the BRDFs on the grid (P x n)."
    )
    field: list[list[float]] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs, for `model`: the reflectance fields f = rho max(0, n . w) on "
            "the rig's directions (P x n)."
        ),
    )
    normals: list[list[float]] | None = Field(
        default=None, description="Hemisphere rigs, for `model`: each pixel's unit normal."
    )
    parameters: dict[str, list[float]] | None = Field(
        default=None, description="For `model`: the parameters of each pixel vector."
    )
    exact: bool = Field(description="Whether the ray-exact forward model was used.")
    noise: NoiseSpec | None = Field(default=None, description="The noise model applied.")
    seed: int | None = Field(default=None, description="The noise seed used.")
