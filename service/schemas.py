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
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    model_validator,
)

from models.estimators import MAX_COMPONENTS
from models.noise import AbsoluteNoise, CovarianceNoise, NoiseModel, NoNoise, RelativeNoise
from models.priors import PRIORS
from models.reflectance import FAMILIES
from models.sample_sets import MAX_COUNT as MAX_DRAWS

__all__ = [
    "ID_DESCRIPTION",
    "ApiModel",
    "BrdfSamples",
    "LayeredSamples",
    "LobeSpec",
    "Matrix",
    "MixtureSamples",
    "ModelSamples",
    "NoiseSpec",
    "Page",
    "PriorSamples",
    "RandomSamples",
    "Samples",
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


Matrix = Annotated[list[list[float]], AfterValidator(_rectangular)]
"""A rectangular list of lists of finite numbers."""

BrdfMatrix = Annotated[list[list[Reflectance]], AfterValidator(_rectangular)]
"""A rectangular list of BRDFs, each value within +-MAX_REFLECTANCE."""

CovarianceMatrix = Annotated[
    list[list[Annotated[float, Field(ge=-(MAX_NOISE**2), le=MAX_NOISE**2)]]],
    AfterValidator(_rectangular),
]
"""A rectangular matrix of covariance entries within +-MAX_NOISE**2."""


class ApiModel(BaseModel):
    """Base of request schemas: no unknown members, no NaN or infinities."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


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


class BrdfSamples(ApiModel):
    """BRDFs given explicitly, as luminance factors on the rig's grid."""

    brdfs: BrdfMatrix = Field(
        min_length=1,
        description=(
            "N BRDFs, each a list of n luminance factors on the rig's angles_deg, each "
            "within +-1e6 (N <= max_samples, N * n <= max_sample_values)."
        ),
    )


class ModelSamples(ApiModel):
    """All combinations of a reflectance family's parameter lists."""

    model: str = Field(
        min_length=1,
        max_length=_NAME_MAX,
        description=f"Reflectance family: {', '.join(FAMILY_NAMES[:-1])} or {FAMILY_NAMES[-1]}.",
    )
    parameters: dict[str, list[float] | float] = Field(
        description=(
            "One list of values (or one number) per parameter of the family, e.g. "
            '{"rho_d": [0.1, 0.5], "rho_s": [0.05], "alpha": [0.1, 0.3]} for ward; the '
            "set is every combination (first parameter slowest), at most max_samples."
        ),
        max_length=16,
    )


#: A parameter's range in a random or layered sample set: [low, high], or one value.
ParameterRange = Annotated[list[float], Field(min_length=2, max_length=2)] | float

_RANGES_DESCRIPTION = (
    "One range per parameter of the family: [low, high] (inside the parameter's valid "
    "range) or one number to hold it fixed."
)
_SAMPLER_DESCRIPTION = (
    "sobol (scrambled Sobol sequence, the default) or lhs (Latin hypercube), from "
    "scipy.stats.qmc; the same seed gives the same draws."
)


class RandomSamples(ApiModel):
    """Quasi-random draws of a reflectance family's parameters, uniform over ranges."""

    model: str = Field(
        min_length=1,
        max_length=_NAME_MAX,
        description=f"Reflectance family: {', '.join(FAMILY_NAMES[:-1])} or {FAMILY_NAMES[-1]}.",
    )
    ranges: dict[str, ParameterRange] = Field(
        max_length=16,
        description=_RANGES_DESCRIPTION + ' E.g. {"rho_d": [0, 0.5], "rho_s": [0.1, 0.9], '
        '"alpha": [0.05, 0.5], "f0": 0.04} for ggx.',
    )
    count: int = Field(ge=1, le=MAX_DRAWS, description="Number of draws N (<= max_samples).")
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed of the draws.")
    sampler: Literal["sobol", "lhs"] = Field(default="sobol", description=_SAMPLER_DESCRIPTION)


class LobeSpec(ApiModel):
    """One lobe of a layered material: a family and its parameter ranges."""

    model: str = Field(
        min_length=1,
        max_length=_NAME_MAX,
        description=(
            "A diffuse family (lambert, oren_nayar) or a specular one (ward, cook_torrance, "
            "ggx, blinn_phong)."
        ),
    )
    ranges: dict[str, ParameterRange] = Field(
        max_length=16,
        description=_RANGES_DESCRIPTION + " A specular lobe's rho_d is 0 unless given.",
    )


class LayeredSamples(ApiModel):
    """Layered materials: the sum of a diffuse lobe and one or two specular lobes."""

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
    sampler: Literal["sobol", "lhs"] = Field(default="sobol", description=_SAMPLER_DESCRIPTION)


PriorName = Literal[tuple(PRIORS)]  # type: ignore[valid-type]


class PriorSamples(ApiModel):
    """A named prior (GET /v1/priors lists them)."""

    prior: PriorName = Field(
        description=(
            "The prior's name. wiener_mixture makes one component of each of its "
            "components; the other methods pool them into one set."
        ),
    )


def _samples_kind(value: Any) -> str | None:
    if isinstance(value, dict):
        for key, kind in (("brdfs", "brdfs"), ("prior", "prior"), ("lobes", "lobes"),
                          ("ranges", "random")):  # fmt: skip
            if key in value:
                return TAG_PREFIX + kind
        if "model" in value or "parameters" in value:
            return TAG_PREFIX + "model"
        return None
    for schema, kind in _SAMPLE_KINDS.items():
        if isinstance(value, schema):
            return TAG_PREFIX + kind
    return None


_SAMPLE_KINDS: dict[type, str] = {
    BrdfSamples: "brdfs",
    ModelSamples: "model",
    RandomSamples: "random",
    LayeredSamples: "lobes",
    PriorSamples: "prior",
}

Samples = Annotated[
    Annotated[BrdfSamples, Tag(TAG_PREFIX + "brdfs")]
    | Annotated[ModelSamples, Tag(TAG_PREFIX + "model")]
    | Annotated[RandomSamples, Tag(TAG_PREFIX + "random")]
    | Annotated[LayeredSamples, Tag(TAG_PREFIX + "lobes")]
    | Annotated[PriorSamples, Tag(TAG_PREFIX + "prior")],
    Discriminator(
        _samples_kind,
        custom_error_type="samples_kind",
        custom_error_message=(
            'samples must be {"brdfs": [[...], ...]}, {"model": NAME, "parameters": {...}}, '
            '{"model": NAME, "ranges": {...}, "count": N, "seed": S}, {"lobes": [...], '
            '"count": N} or {"prior": NAME}'
        ),
    ),
]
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
    limit: int = Field(ge=1, description="Most items of this page (the limit asked for).")
    offset: int = Field(ge=0, description="Position of this page's first item.")
