"""Pydantic pieces shared by the resources of the v1 API.

Offers:

- `ApiModel`: base of every request schema: unknown members are refused, NaN and
  infinities are refused (JSON cannot carry them, but lenient parsers accept ``NaN``).
- `NoiseSpec`: a camera noise model, ``{"relative": r}``, ``{"sigma": s}``,
  ``{"covariance": [[...]]}`` or ``{}`` (none).
- `BrdfSamples`, `ModelSamples`, `RandomSamples`, `LayeredSamples` (of `LobeSpec`),
  `PriorSamples`, `Samples`: a set of BRDFs given explicitly on the rig's grid, as all
  combinations of a reflectance family's parameter lists, as quasi-random draws over
  parameter ranges, as layered materials, or as a named prior (`models.sample_sets`).
- `MixtureSamples`: the component sets (and weights) of a wiener_mixture estimator.
- `Matrix`: a list of equally long lists of numbers (a ragged one is a 422);
  `BrdfMatrix`, `CovarianceMatrix`: the same with bounded entries.
- `MAX_*` bounds of physical magnitudes (lengths, intensities, reflectances, noise) that
  keep the numerical core's products inside float64's range; `Reflectance`.
- `Page`: the members every list response has (``total``, ``limit``, ``offset``).
- `ID_DESCRIPTION`: how ids are made.
- `named_enum(name, values, description)`: a fixed vocabulary (plain strings at run
  time) that the OpenAPI document names as an enum component; `ReflectanceFamily`, the
  names of `models.reflectance.FAMILIES`.
- `kinded_union(name, variants, ...)`, `kind_field(kind)`: a union of objects told apart by
  the one member each has (``{"distant": {...}}``) or by an explicit ``kind`` naming it;
  in the OpenAPI document a named ``oneOf`` component with a ``kind`` discriminator.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal, Union, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    GetJsonSchemaHandler,
    PlainValidator,
    Tag,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import PydanticCustomError, core_schema

from models.estimators import MAX_COMPONENTS
from models.noise import AbsoluteNoise, CovarianceNoise, NoiseModel, NoNoise, RelativeNoise
from models.normals import DEFAULT_COUNT as DEFAULT_NORMALS
from models.normals import MAX_COUNT as MAX_NORMALS
from models.priors import PRIORS
from models.reflectance import FAMILIES
from models.sample_sets import MAX_COUNT as MAX_DRAWS
from service.openapi_parts import COMPONENT_MARK

__all__ = [
    "ID_DESCRIPTION",
    "ApiModel",
    "BrdfSamples",
    "LayeredSamples",
    "LobeSpec",
    "LogRange",
    "Matrix",
    "MixtureSamples",
    "ModelSamples",
    "NoiseSpec",
    "Normals",
    "NormalsCap",
    "Page",
    "PriorSamples",
    "RandomSamples",
    "ReflectanceFamily",
    "Samples",
    "holds_bool",
    "kind_field",
    "kinded_union",
    "named_enum",
]

#: Prefix of union tags; `service.errors` drops tagged segments from error locations, so
#: that a location reads as the JSON path of the member (``illuminations[0].distant``).
TAG_PREFIX = "~"

ID_DESCRIPTION = "Content hash (SHA-256, 64 hex digits) of the canonical definition."

# Magnitude bounds of physical inputs. They are far outside any real rig, and keep every
# product the numerical core forms (H R H^t, sums of squares) inside float64's range.
#: Largest length in cm (10 km).
MAX_LENGTH_CM = 1e6
#: Largest intensity, irradiance, measured light value or camera sensitivity.
MAX_INTENSITY = 1e12
#: Smallest camera sensitivity.
MIN_SENSITIVITY = 1e-12
#: Largest magnitude of a BRDF value (luminance factor) in samples and simulations.
MAX_REFLECTANCE = 1e6
#: Largest magnitude of a noise covariance entry or noise sigma.
MAX_NOISE = 1e12
#: Largest relative noise r.
MAX_RELATIVE_NOISE = 10.0

Reflectance = Annotated[float, Field(ge=-MAX_REFLECTANCE, le=MAX_REFLECTANCE)]

# Ceilings of the sizes the service can be configured for. The schemas state them, so that
# the OpenAPI document tells a client the truth; each `Settings` limit defaults to its
# ceiling and may only be lowered (then a request over it is a 413 naming the setting).

#: Most incidence angles n of a grid (and measured values of one illumination).
MAX_ANGLES = 2048
#: Most incidence directions n of a hemisphere rig's domain (and measured values of one of
#: its illuminations): about a 1.1-degree hemisphere.
MAX_DIRECTIONS = 16384
#: Most illuminations m of a rig.
MAX_ILLUMINATIONS = 1024
#: Most point sources of one illumination.
MAX_SOURCES = 10_000
#: Largest page of a list.
MAX_PAGE_SIZE = 500

#: Upper bound of a family name's length (names are like "cook_torrance").
_NAME_MAX = 64
FAMILY_NAMES: tuple[str, ...] = tuple(FAMILIES)


def _rectangular(rows: list[list[float]]) -> list[list[float]]:
    if rows:
        width = len(rows[0])
        if width == 0:
            raise ValueError("rows must not be empty")
        for index, row in enumerate(rows):
            if len(row) != width:
                raise ValueError(
                    f"all rows must have the same length: row 0 has {width} values, row "
                    f"{index} has {len(row)}"
                )
    return rows


Matrix = Annotated[list[Annotated[list[float], Field(min_length=1)]], AfterValidator(_rectangular)]
"""A rectangular list of lists of finite numbers."""

BrdfMatrix = Annotated[
    list[Annotated[list[Reflectance], Field(min_length=1, max_length=MAX_DIRECTIONS)]],
    AfterValidator(_rectangular),
]
"""A rectangular list of BRDFs (or hemisphere reflectance fields), each value within
+-MAX_REFLECTANCE, at most MAX_DIRECTIONS values each (a rig's n bounds them further)."""

CovarianceMatrix = Annotated[
    list[
        Annotated[
            list[Annotated[float, Field(ge=-(MAX_NOISE**2), le=MAX_NOISE**2)]],
            Field(min_length=1, max_length=MAX_ILLUMINATIONS),
        ]
    ],
    AfterValidator(_rectangular),
]
"""A rectangular matrix of covariance entries within +-MAX_NOISE**2."""


def kind_field(kind: str) -> Any:
    """The optional ``kind`` member of one variant of a `kinded_union`.

    It is never serialised (``exclude``): identities and stored forms stay those of the
    member alone, and ``kind`` is only a way for a client (or a generated one) to say
    which variant it means.
    """
    return Field(
        default=kind,
        exclude=True,
        description=(
            f"{kind!r}: the variant of this object, the discriminator of generated clients "
            "(required by this document so that the variants are told apart; the service "
            f"also accepts an object without it, whose member {kind!r} says the same)."
        ),
    )


_UNKNOWN = TAG_PREFIX + "unknown"


class _Component:
    """JSON schema of a type that the OpenAPI document names as a component.

    The type's schema (``schema``, or the one pydantic makes) is marked with
    `service.openapi_parts.COMPONENT_MARK`; `service.openapi_parts.complete_openapi`
    moves it to ``components.schemas`` and leaves a ``$ref`` in its place. It is wrapped in
    ``allOf`` so that a field's own members (its description) stay beside the reference.
    """

    def __init__(
        self,
        name: str,
        schema: dict[str, Any] | None = None,
        finish: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        **members: Any,
    ) -> None:
        self.name = name
        self.schema = schema
        self.finish = finish
        self.members = members

    def __get_pydantic_json_schema__(
        self, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        own = dict(self.schema) if self.schema is not None else dict(handler(schema))
        if self.finish is not None:
            own = self.finish(own)
        return {"allOf": [{**own, **self.members, COMPONENT_MARK: self.name}]}


def named_enum(name: str, values: Sequence[str], description: str) -> Any:
    """A fixed vocabulary: a ``Literal`` of ``values``, named ``name`` in the OpenAPI document.

    Parameters
    ----------
    name : str
        The enum's component name (``ReflectanceFamily``).
    values : sequence of str
        The accepted values, in the order the document lists them.
    description : str
        What the values name.

    Returns
    -------
    typing.Annotated
        Validates like ``Literal[*values]`` (values stay plain strings).
    """
    schema = {"type": "string", "enum": list(values)}
    return Annotated[
        Literal[tuple(values)],  # type: ignore[valid-type]
        _Component(name, schema, title=name, description=description),
    ]


def kinded_union(
    name: str,
    variants: Mapping[str, type[BaseModel]],
    *,
    what: str,
    description: str,
    kind_of_members: Callable[[Mapping[str, Any]], str | None] | None = None,
    forms: str | None = None,
) -> Any:
    """A union of objects told apart by their members, with an optional ``kind`` member.

    Parameters
    ----------
    name : str
        The component's name in the OpenAPI document (``Illumination``).
    variants : mapping of str to model class
        Each kind and its model; each model has a ``kind`` member (`kind_field`).
    what : str
        What one value is, for messages ("an illumination").
    description : str
        The component's description.
    kind_of_members : callable, optional
        The kind of an object without ``kind``, from its members (None: unknown). By
        default the one member of the object that names a kind.
    forms : str, optional
        The forms, for the message of an object of none of them (by default: an object
        with exactly one of the members named by the kinds).

    Returns
    -------
    typing.Annotated
        The validating union. An object is validated as the variant its ``kind`` names or,
        without ``kind``, as the variant its members say; anything else is a validation
        error that names the members it got and the kinds there are.
    """
    kinds = tuple(variants)
    listed = ", ".join(kinds)

    def by_members(value: Mapping[str, Any]) -> str | None:
        present = [kind for kind in kinds if kind in value]
        return present[0] if len(present) == 1 else None

    detect = kind_of_members or by_members
    expected = forms or f"an object with exactly one of the members {listed}"

    def refuse(value: Any) -> Any:
        # the variant of an object that names no kind: a validation error (at the object's
        # own location) that names what it got and what there is
        if isinstance(value, Mapping) and value.get("kind") is not None:
            raise PydanticCustomError(
                f"{name.lower()}_kind",
                "unknown kind '{kind}' of {what}; expected one of {kinds}",
                {"kind": str(value["kind"]), "what": what, "kinds": listed},
            )
        members = ", ".join(map(str, value)) if isinstance(value, Mapping) else "none"
        raise PydanticCustomError(
            f"{name.lower()}_kind",
            "{what} is {forms} (or has a kind naming its form: {kinds}); got the members {members}",
            {"what": what, "forms": expected, "kinds": listed, "members": members or "none"},
        )

    def discriminate(value: Any) -> str:
        if isinstance(value, BaseModel):
            kind = getattr(value, "kind", None)
            return TAG_PREFIX + kind if kind in variants else _UNKNOWN
        if not isinstance(value, Mapping):
            return _UNKNOWN
        given = value.get("kind")
        if given is not None:
            return TAG_PREFIX + given if isinstance(given, str) and given in variants else _UNKNOWN
        kind = detect(value)
        return _UNKNOWN if kind is None else TAG_PREFIX + kind

    def with_discriminator(schema: dict[str, Any]) -> dict[str, Any]:
        # the variants' references, as the generator made them (the refusing branch has none)
        refs = [branch["$ref"] for branch in schema.get("oneOf", []) if "$ref" in branch]
        return {
            "oneOf": [{"$ref": ref} for ref in refs],
            "discriminator": {
                "propertyName": "kind",
                "mapping": dict(zip(kinds, refs, strict=True)),
            },
        }

    members = (
        *(Annotated[model, Tag(TAG_PREFIX + kind)] for kind, model in variants.items()),
        Annotated[Any, PlainValidator(refuse), Tag(_UNKNOWN)],
    )
    return Annotated[
        Union[members],  # noqa: UP007 - a union built from a tuple of types
        Discriminator(discriminate),
        _Component(name, finish=with_discriminator, title=name, description=description),
    ]


ReflectanceFamily = named_enum(
    "ReflectanceFamily",
    FAMILY_NAMES,
    "A reflectance family of models.reflectance (luminance factors in the incidence plane).",
)
"""The name of a reflectance family."""


def _parameters_component() -> dict[str, Any]:
    """The schema of a family's parameter lists: every parameter name of every family."""
    uses: dict[str, list[str]] = {}
    for family in FAMILIES.values():
        for parameter in family.parameters:
            bounds = f"[{parameter.low:g}, {parameter.high:g}]"
            uses.setdefault(parameter.name, []).append(
                f"{family.name}: {parameter.description} {bounds}"
            )
    number = {"type": "number"}
    return {
        "title": "ReflectanceParameters",
        "description": (
            "Values of a family's parameters by name: a list (every value is combined with "
            "every value of the others) or one number. Each family takes its own parameters "
            "(e.g. ward: rho_d, rho_s, alpha); another family's is a 422."
        ),
        "type": "object",
        "additionalProperties": False,
        "properties": {
            name: {
                "anyOf": [{"type": "array", "items": number, "minItems": 1}, number],
                "description": "; ".join(descriptions),
            }
            for name, descriptions in uses.items()
        },
    }


#: A family's parameter lists (a plain dict at run time; named in the document).
ReflectanceParameters = Annotated[
    dict[str, list[float] | float],
    _Component("ReflectanceParameters", _parameters_component()),
]


def _admits_bool(annotation: Any) -> bool:
    """Whether a field's annotation names bool anywhere (``bool``, ``bool | None``, ...)."""
    if annotation is bool:
        return True
    return any(_admits_bool(argument) for argument in get_args(annotation))


def holds_bool(value: Any) -> bool:
    """Whether a value is a boolean or a (nested) list holding one.

    The types of a list's items are collected in C (``set(map(type, ...))``), so a
    10,000-row pixel matrix costs a pass per row, not a Python call per value.
    """
    if isinstance(value, bool):
        return True
    if not isinstance(value, list):
        return False
    types = set(map(type, value))
    if bool in types:
        return True
    return list in types and any(holds_bool(item) for item in value if type(item) is list)


class ApiModel(BaseModel):
    """Base of request schemas: no unknown members, no NaN or infinities, no booleans as numbers.

    pydantic's lax mode reads ``false`` as 0 for a number, which the spec (``type: number``)
    refuses; a strict mode for the whole model would also refuse the numbers that form
    fields carry as text, so booleans alone are refused here, where no bool is declared.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for name, field in cls.model_fields.items():
                value = data.get(field.alias or name)
                if not _admits_bool(field.annotation) and holds_bool(value):
                    raise PydanticCustomError(
                        "bool_type_unexpected",
                        "{name}: a boolean where the schema expects a number or text",
                        {"name": field.alias or name},
                    )
        return data


class NoiseSpec(ApiModel):
    """A camera noise model; at most one member. ``{}`` or absent means no noise."""

    relative: float | None = Field(
        default=None,
        ge=0.0,
        le=MAX_RELATIVE_NOISE,
        description=(
            "Relative noise r: each pixel value v gets noise of standard deviation r * v "
            f"(R_nn = diag(r^2 * mean (H rho)_i^2) in training). 0 <= r <= {MAX_RELATIVE_NOISE:g}."
        ),
    )
    sigma: float | None = Field(
        default=None,
        ge=0.0,
        le=MAX_NOISE,
        description="Absolute noise: standard deviation sigma >= 0 of every pixel value.",
    )
    covariance: CovarianceMatrix | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_ILLUMINATIONS,
        description=(
            "Full m x m noise covariance R_nn (symmetric positive semi-definite), one row "
            "per illumination."
        ),
    )

    @model_validator(mode="after")
    def _at_most_one(self) -> NoiseSpec:
        given = [n for n in ("relative", "sigma", "covariance") if getattr(self, n) is not None]
        if len(given) > 1:
            raise ValueError(
                f"give at most one of relative, sigma, covariance; got {', '.join(given)}"
            )
        if self.covariance is not None and len(self.covariance) != len(self.covariance[0]):
            raise ValueError(
                f"covariance must be square (m x m), got {len(self.covariance)} rows of "
                f"{len(self.covariance[0])} values"
            )
        return self

    def to_noise(self) -> NoiseModel:
        """The noise as its one value, `models.noise.NoiseModel`.

        Its ``to_spec()`` is the one serialised form (in responses, in the canonical
        training request and in stored estimators).

        Raises
        ------
        models.errors.BRDFModelError
            For a covariance that is not symmetric positive semi-definite (422).
        """
        if self.relative is not None:
            return RelativeNoise(self.relative)
        if self.sigma is not None:
            return AbsoluteNoise(self.sigma)
        if self.covariance is not None:
            return CovarianceNoise(self.covariance)
        return NoNoise()


class NormalsCap(ApiModel):
    """Normals drawn uniformly by solid angle within ``max_tilt_deg`` of +z (seeded)."""

    max_tilt_deg: float = Field(
        ge=0.0, lt=90.0, description="Half angle of the cap of normals, degrees, in [0, 90)."
    )
    count: int = Field(
        default=DEFAULT_NORMALS, ge=1, le=MAX_NORMALS, description="Number of normals K."
    )
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed of the draws.")


_NormalComponent = Annotated[float, Field(ge=-1.0, le=1.0)]
#: A ``"normals"`` member: a cap of normals or explicit unit normals (z > 0).
Normals = (
    NormalsCap
    | Annotated[
        list[Annotated[list[_NormalComponent], Field(min_length=3, max_length=3)]],
        Field(min_length=1, max_length=MAX_NORMALS),
    ]
)
_NORMALS_DESCRIPTION = (
    'Hemisphere rigs only: a distribution of surface normals, {"max_tilt_deg": t, "count": '
    'K, "seed": s} or explicit unit normals [[x, y, z], ...] (z > 0); the set is then its '
    "materials times these normals (row i K + k: material i under normal k)."
)


def normals_field() -> Any:
    """The optional ``normals`` member of a sample set or named prior."""
    return Field(default=None, description=_NORMALS_DESCRIPTION)


class BrdfSamples(ApiModel):
    """BRDFs given explicitly, as luminance factors on the rig's grid."""

    kind: Literal["brdfs"] = kind_field("brdfs")

    brdfs: BrdfMatrix = Field(
        min_length=1,
        description=(
            "N BRDFs, each a list of n luminance factors on the rig's angles_deg, each "
            "within +-1e6 (N <= max_samples, N * n <= max_sample_values)."
        ),
    )


class ModelSamples(ApiModel):
    """All combinations of a reflectance family's parameter lists."""

    kind: Literal["grid"] = kind_field("grid")
    model: ReflectanceFamily = Field(
        description=f"Reflectance family: {', '.join(FAMILY_NAMES[:-1])} or {FAMILY_NAMES[-1]}.",
    )
    parameters: ReflectanceParameters = Field(
        description=(
            "One list of values (or one number) per parameter of the family, e.g. "
            '{"rho_d": [0.1, 0.5], "rho_s": [0.05], "alpha": [0.1, 0.3]} for ward; the '
            "set is every combination (first parameter slowest), at most max_samples."
        ),
        max_length=16,
    )
    normals: Normals | None = normals_field()


class LogRange(ApiModel):
    """A parameter range drawn uniformly in the logarithm (e.g. roughness down to 0.01)."""

    log: list[float] = Field(
        min_length=2,
        max_length=2,
        description="[low, high] with 0 < low <= high, inside the parameter's valid range.",
    )


#: A parameter's range in a random or layered sample set: [low, high], one value, or
#: {"log": [low, high]}.
ParameterRange = Annotated[list[float], Field(min_length=2, max_length=2)] | float | LogRange

_RANGES_DESCRIPTION = (
    "One range per parameter of the family: [low, high] (inside the parameter's valid "
    'range), one number to hold it fixed, or {"log": [low, high]} (0 < low) drawn '
    "uniformly in the logarithm."
)
_SAMPLER_DESCRIPTION = (
    "sobol (scrambled Sobol sequence, the default) or lhs (Latin hypercube), from "
    "scipy.stats.qmc; the same seed gives the same draws."
)


Sampler = named_enum("Sampler", ("sobol", "lhs"), "A quasi-random sampler of scipy.stats.qmc.")


def _ranges_component() -> dict[str, Any]:
    """The schema of a family's parameter ranges: every parameter name of every family."""
    names = dict.fromkeys(p.name for family in FAMILIES.values() for p in family.parameters)
    number = {"type": "number"}
    pair = {"type": "array", "items": number, "minItems": 2, "maxItems": 2}
    log = {
        "type": "object",
        "properties": {
            "log": {**pair, "description": "[low, high], 0 < low, drawn log-uniformly."}
        },
        "required": ["log"],
        "additionalProperties": False,
    }
    return {
        "title": "ParameterRanges",
        "description": (
            'A range [low, high], one fixed number or {"log": [low, high]} (drawn uniformly '
            "in the logarithm) per parameter of the family (each family takes its own, see "
            "ReflectanceParameters)."
        ),
        "type": "object",
        "additionalProperties": False,
        "properties": {
            name: {"anyOf": [pair, number, log], "description": f"The range of {name}."}
            for name in names
        },
    }


#: A family's parameter ranges (a plain dict at run time; named in the document).
ParameterRanges = Annotated[
    dict[str, ParameterRange], _Component("ParameterRanges", _ranges_component())
]


class RandomSamples(ApiModel):
    """Quasi-random draws of a reflectance family's parameters, uniform over ranges."""

    kind: Literal["random"] = kind_field("random")
    model: ReflectanceFamily = Field(
        description=f"Reflectance family: {', '.join(FAMILY_NAMES[:-1])} or {FAMILY_NAMES[-1]}.",
    )
    ranges: ParameterRanges = Field(
        max_length=16,
        description=_RANGES_DESCRIPTION + ' E.g. {"rho_d": [0, 0.5], "rho_s": [0.1, 0.9], '
        '"alpha": [0.05, 0.5], "f0": 0.04} for ggx.',
    )
    count: int = Field(ge=1, le=MAX_DRAWS, description="Number of draws N (<= max_samples).")
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed of the draws.")
    sampler: Sampler = Field(default="sobol", description=_SAMPLER_DESCRIPTION)
    normals: Normals | None = normals_field()


class LobeSpec(ApiModel):
    """One lobe of a layered material: a family and its parameter ranges."""

    model: ReflectanceFamily = Field(
        description=(
            "A diffuse family (lambert, oren_nayar) or a specular one (ward, cook_torrance, "
            "ggx, blinn_phong)."
        ),
    )
    ranges: ParameterRanges = Field(
        max_length=16,
        description=_RANGES_DESCRIPTION + " A specular lobe's rho_d is 0 unless given.",
    )


class LayeredSamples(ApiModel):
    """Layered materials: the sum of a diffuse lobe and one or two specular lobes."""

    kind: Literal["lobes"] = kind_field("lobes")

    lobes: list[LobeSpec] = Field(
        min_length=1,
        max_length=3,
        description=(
            "At most one diffuse lobe and one or two specular lobes (e.g. a broad base and a "
            "sharp coat); their parameters are drawn jointly."
        ),
    )
    count: int = Field(ge=1, le=MAX_DRAWS, description="Number of draws N (<= max_samples).")
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed of the draws.")
    sampler: Sampler = Field(default="sobol", description=_SAMPLER_DESCRIPTION)
    normals: Normals | None = normals_field()


PriorName = named_enum("PriorName", tuple(PRIORS), "A named prior (GET /v1/priors).")


class PriorSamples(ApiModel):
    """A named prior (GET /v1/priors lists them)."""

    kind: Literal["prior"] = kind_field("prior")

    prior: PriorName = Field(
        description=(
            "The prior's name. wiener_mixture makes one component of each of its "
            "components; the other methods pool them into one set."
        ),
    )
    normals: Normals | None = normals_field()


def _samples_kind(value: Mapping[str, Any]) -> str | None:
    """The form of a sample set without ``kind``, from its members."""
    for key, kind in (("brdfs", "brdfs"), ("prior", "prior"), ("lobes", "lobes"),
                      ("ranges", "random")):  # fmt: skip
        if key in value:
            return kind
    if "model" in value or "parameters" in value:
        return "grid"
    return None


Samples = kinded_union(
    "SampleSet",
    {
        "brdfs": BrdfSamples,
        "grid": ModelSamples,
        "random": RandomSamples,
        "lobes": LayeredSamples,
        "prior": PriorSamples,
    },
    what="a sample set",
    description=(
        "One sample set: explicit BRDFs, all combinations of a family's parameters (grid), "
        "random draws, layered materials (lobes) or a named prior; told apart by their "
        "members or an optional kind."
    ),
    kind_of_members=_samples_kind,
    forms=(
        '{"brdfs": [[...], ...]}, {"model": NAME, "parameters": {...}}, {"model": NAME, '
        '"ranges": {...}, "count": N, "seed": S}, {"lobes": [...], "count": N} or '
        '{"prior": NAME}'
    ),
)
"""One sample set, told apart by its members."""


class MixtureSamples(ApiModel):
    """The components of a wiener_mixture estimator: one sample set each."""

    mixture: list[Samples] = Field(
        min_length=1,
        max_length=MAX_COMPONENTS,
        description=(
            "One sample set per component (any form; a prior's components are pooled into "
            "one), at most 32."
        ),
    )
    weights: list[Annotated[float, Field(gt=0.0, le=1e12)]] | None = Field(
        default=None,
        description=(
            "Prior weights pi_k, one per component (normalised to sum to 1); default: "
            "proportional to the components' sample counts."
        ),
    )

    @model_validator(mode="after")
    def _one_weight_each(self) -> MixtureSamples:
        if self.weights is not None and len(self.weights) != len(self.mixture):
            raise ValueError(
                f"weights has {len(self.weights)} values for {len(self.mixture)} components; "
                "expected one per component"
            )
        return self


class Page(BaseModel):
    """Members of every list response."""

    total: int = Field(ge=0, description="Number of items in the whole collection.")
    limit: int = Field(
        ge=1,
        le=MAX_PAGE_SIZE,
        description="Most items of this page (the limit asked for, at most max_page_size).",
    )
    offset: int = Field(ge=0, description="Position of this page's first item.")
