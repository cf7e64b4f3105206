"""Schemas of the estimator endpoints (docs/http.md, 'Estimators'; issue 5 for ``model_fit``).

Offers:

- `Method`, `METHODS`: the training methods the API accepts; `LINEAR_METHODS` those of
  `models.estimators.train` (all but ``model_fit``).
- `TrainRequest`: the JSON body of ``POST /v1/rigs/{rig_id}/estimators``.
- `EstimatorOut`, `PredictedError`, `EstimatorPage`, `EstimatorMatrixOut`: responses.
- `EstimateRequest`, `EstimateOut`: ``POST /v1/estimators/{estimator_id}/estimate``.
- `TRAIN_NPY_DESCRIPTION`, `ESTIMATE_NPY_DESCRIPTION`: the ``.npy`` forms of the bodies.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from models.estimators import MAX_COMPONENTS
from models.estimators import METHODS as LINEAR_TRAINERS
from models.estimators.kinds import training_method
from models.model_fit import MODEL_FIT_FAMILIES
from service.schemas import (
    ID_DESCRIPTION,
    ApiModel,
    Matrix,
    MixtureSamples,
    ModelSamples,
    NoiseSpec,
    Page,
    PriorSamples,
    Samples,
    named_enum,
)

__all__ = [
    "ESTIMATE_NPY_DESCRIPTION",
    "LINEAR_METHODS",
    "METHODS",
    "TRAIN_NPY_DESCRIPTION",
    "CanonicalTrainRequest",
    "EstimateOut",
    "EstimateRequest",
    "EstimatorKind",
    "EstimatorMatrixOut",
    "EstimatorOut",
    "EstimatorPage",
    "LinearMethod",
    "Method",
    "ModelFitFamily",
    "ModelFitModel",
    "PredictedError",
    "TrainRequest",
    "TrainingSummary",
]

#: The linear methods are `models.estimators.METHODS` (one list, in the core).
LINEAR_METHODS: tuple[str, ...] = tuple(LINEAR_TRAINERS)
METHODS: tuple[str, ...] = (*LINEAR_METHODS, "wiener_mixture", "model_fit")
Method = named_enum("Method", METHODS, "A training method (see TrainRequest.method).")
#: The methods that train from sample BRDFs alone (trainEstimatorNpy's ``method``).
LinearMethod = named_enum(
    "LinearMethod", LINEAR_METHODS, "A linear training method: rho = W v (+ b)."
)
#: What a model_fit estimator fits: a family, or "auto" (the best of several per pixel).
ModelFitModel = named_enum(
    "ModelFitModel",
    (*MODEL_FIT_FAMILIES, "auto"),
    'A family that model_fit fits per pixel, or "auto" (the best of `families` per pixel).',
)
ModelFitFamily = named_enum(
    "ModelFitFamily", MODEL_FIT_FAMILIES, "A family that model_fit can fit per pixel."
)
EstimatorKind = named_enum(
    "EstimatorKind",
    ("linear", "mixture", "model_fit", "near_field"),
    "linear: rho = W v + b; mixture: a posterior mean over Gaussian components; model_fit: "
    "a per-pixel fit of a reflectance family.",
)

TRAIN_NPY_DESCRIPTION = (
    "Sample BRDFs as an .npy file (numpy.save) of shape (N, n), float32 or float64, on "
    "the rig's grid. The method and noise then come from the query parameters `method`, "
    "`noise_relative` or `noise_sigma` (a linear method; model_fit takes JSON)."
)
ESTIMATE_NPY_DESCRIPTION = (
    "Pixel vectors as an .npy file of shape (P, m) (or (m,) for one), float32 or float64. "
    "With Accept: application/x-npy the BRDFs come back as .npy (P, n) of the same dtype."
)


class TrainRequest(ApiModel):
    """Train an estimator for a rig."""

    method: Method = Field(
        description=(
            "inverse (H^-1, square well-conditioned H), pseudo_inverse, wiener "
            "(W = R H^t (H R H^t + R_nn)^-1), wiener_affine (mean and covariance), "
            "wiener_mixture (Gaussian-mixture prior: one component per sample set, posterior "
            "weights per pixel) or model_fit (per-pixel fit of a reflectance family, issue 5)."
        ),
    )
    samples: Samples | MixtureSamples | None = Field(
        default=None,
        description=(
            'Training BRDFs: {"brdfs": [[...n values...], ...]} on the rig\'s grid, '
            '{"model": "ward", "parameters": {...}} meaning all combinations, {"model", '
            '"ranges", "count", "seed"} random draws, {"lobes": [...], "count"} layered '
            'materials or {"prior": NAME} (GET /v1/priors); for wiener_mixture also '
            '{"mixture": [set_1, ...], "weights": [...]} (one component per set). Required '
            "by the Wiener methods; for inverse and pseudo_inverse they are the prior of the "
            "predicted error; for model_fit the parameter ranges bound the fit."
        ),
    )
    components: int | None = Field(
        default=None,
        ge=1,
        le=MAX_COMPONENTS,
        description=(
            "wiener_mixture with one sample set: split it into this many components "
            "(k-means++ in BRDF space, fixed seed). Default: a prior's own components, or 1."
        ),
    )
    noise: NoiseSpec | None = Field(default=None, description="Camera noise model; absent: none.")
    model: ModelFitModel | None = Field(
        default=None,
        description=(
            "For model_fit: the reflectance family to fit "
            f"({', '.join(MODEL_FIT_FAMILIES[:-1])} or {MODEL_FIT_FAMILIES[-1]}), or "
            '"auto": every family of `families` fitted per pixel, the one of lowest BIC-like '
            "criterion kept (the weighted squared residual over the noise model's variance "
            "plus k ln m for k parameters and m illuminations; without a noise model "
            "m ln(C/m) + k ln m), the chosen family returned per pixel."
        ),
    )
    families: list[ModelFitFamily] | None = Field(
        default=None,
        min_length=1,
        max_length=8,
        description=(
            'For model_fit with model "auto": the families to choose from, distinct '
            f"(default: {', '.join(MODEL_FIT_FAMILIES)}); ties go to the family listed first."
        ),
    )

    @model_validator(mode="after")
    def _consistent(self) -> TrainRequest:
        training = training_method(self.method)
        if self.families is not None and self.model != "auto":
            raise ValueError('"families" applies to method model_fit with model "auto" only')
        if training.fits_family and self.model == "auto" and self.samples is not None:
            raise ValueError(
                'model_fit with model "auto" fits every family over its default range and '
                'takes no "samples"; train one family (e.g. "model": "ward") to bound its '
                "parameters"
            )
        if not training.mixes_sets:
            if isinstance(self.samples, MixtureSamples):
                raise ValueError(
                    f'samples {{"mixture": [...]}} apply to wiener_mixture only, not {self.method}'
                )
            if self.components is not None:
                raise ValueError(f'"components" applies to wiener_mixture only, not {self.method}')
        elif self.samples is None:
            raise ValueError(
                'wiener_mixture needs samples: {"mixture": [set_1, ...]}, {"prior": NAME} or '
                'one set with "components"'
            )
        elif isinstance(self.samples, MixtureSamples) and self.components is not None:
            raise ValueError(
                '"components" splits one sample set; a mixture list is one component per set'
            )
        if training.fits_family:
            if self.model is None:
                raise ValueError('model_fit needs "model", the family to fit (e.g. "ward")')
            if self.samples is not None and not isinstance(
                self.samples, ModelSamples | PriorSamples
            ):
                raise ValueError(
                    'model_fit takes samples as {"model": ..., "parameters": {...}} or '
                    '{"prior": NAME}, whose ranges bound the fit; not brdfs, random draws, '
                    "layered sets or mixtures"
                )
            if isinstance(self.samples, ModelSamples) and self.samples.model != self.model:
                raise ValueError(
                    f"samples.model {self.samples.model!r} differs from model {self.model!r}"
                )
        elif self.model is not None:
            raise ValueError(
                f'"model" applies to method model_fit only; {self.method} takes its BRDF '
                'family in samples ({"model": ..., "parameters": ...})'
            )
        return self


class PredictedError(BaseModel):
    """The estimator's error predicted under its training prior and noise model."""

    error_std: list[float] | None = Field(
        default=None, description="Predicted standard deviation of the error at each angle."
    )
    predicted_rmse: float | None = Field(
        default=None, description="Predicted RMSE of an estimated BRDF over the grid."
    )


class CanonicalTrainRequest(BaseModel):
    """A training request as it is hashed: defaults filled, explicit BRDFs as their digest."""

    model_config = ConfigDict(extra="allow")

    method: Method = Field(description="The training method.")
    noise: NoiseSpec | None = Field(default=None, description="The noise model; absent: none.")
    samples: dict[str, Any] | None = Field(
        default=None,
        description=(
            'The sample set: {"brdfs": {"sha256": ..., "shape": [N, n]}} for explicit BRDFs '
            "(JSON or .npy: the same digest), else the set as requested."
        ),
    )
    model: ModelFitModel | None = Field(default=None, description="For model_fit: its model.")
    families: list[ModelFitFamily] | None = Field(
        default=None, description='For model "auto": the families given.'
    )


class TrainingSummary(BaseModel):
    """What training found; the members depend on the estimator's kind (others may follow)."""

    model_config = ConfigDict(extra="allow")

    sample_count: int | None = Field(default=None, description="N, the training samples.")
    m: int | None = Field(default=None, description="Illuminations.")
    n: int | None = Field(default=None, description="Grid angles.")
    condition_number_H: float | None = Field(  # noqa: N815 - the symbol H
        default=None, description="2-norm condition number of H (null: rank-deficient)."
    )
    rank_H: int | None = Field(default=None, description="Numerical rank of H.")  # noqa: N815
    condition_number_system: float | None = Field(
        default=None, description="Condition number of the system the method solved."
    )
    max_condition_number: float | None = Field(
        default=None, description="The largest condition number the method accepts."
    )
    prior: str | None = Field(
        default=None, description="samples (the error is predicted over them) or none."
    )
    predicted_rmse: float | None = Field(
        default=None, description="Predicted RMSE over the prior and noise model."
    )
    model: str | None = Field(default=None, description="model_fit: the fitted family.")
    illumination_count: int | None = Field(default=None, description="model_fit: m.")
    ray_count: int | None = Field(default=None, description="model_fit: rays of all lights.")
    table_size: int | None = Field(
        default=None, description="model_fit: entries of the shape-parameter seeding table."
    )
    bounds: dict[str, list[float]] | None = Field(
        default=None, description="model_fit: [low, high] of each fitted parameter."
    )
    seeding: str | None = Field(default=None, description="model_fit: how fits are started.")
    solver: str | None = Field(default=None, description="model_fit: the solver.")
    weighting: str | None = Field(
        default=None, description="model_fit: relative or absolute residual weights."
    )


class EstimatorOut(BaseModel):
    """A stored estimator."""

    id: str = Field(description=ID_DESCRIPTION + " (of the rig id and training request)")
    rig_id: str = Field(description="The rig it was trained for.")
    created_at: str = Field(description="Time of training (ISO 8601 UTC).")
    kind: EstimatorKind = Field(
        description="linear (rho = W v + b), mixture, model_fit or near_field (each pixel's "
        "own W under near LEDs)."
    )
    method: Method = Field(description="The training method.")
    model: ModelFitModel | None = Field(
        default=None, description='For model_fit: the fitted family, or "auto" (see summary).'
    )
    domain: Literal["plane", "hemisphere"] = Field(
        default="plane",
        description=(
            "plane: it estimates BRDFs on its rig's angle grid; hemisphere: reflectance "
            "fields on its rig's directions (GET /v1/rigs/{rig_id}/directions)."
        ),
    )
    m: int = Field(description="Pixel-vector length (the rig's illuminations).")
    n: int = Field(description="BRDF (field) length: the rig's grid angles or directions.")
    angles_deg: list[float] | None = Field(
        default=None, description="In-plane rigs: angles of the estimated BRDFs, degrees."
    )
    noise: NoiseSpec | None = Field(default=None, description="The noise model assumed.")
    request: CanonicalTrainRequest = Field(
        description="The canonical training request (as hashed into the id)."
    )
    summary: TrainingSummary = Field(description="Training summary (samples, conditioning, ...).")
    predicted_error: PredictedError = Field(description="Predicted estimation error.")


class EstimatorPage(Page):
    """One page of a rig's estimators, oldest first."""

    items: list[EstimatorOut] = Field(description="The estimators of this page.")


class EstimatorMatrixOut(BaseModel):
    """The linear estimator rho = W v + b."""

    estimator_id: str = Field(description="The estimator.")
    m: int = Field(description="Columns of W: illuminations.")
    n: int = Field(description="Rows of W: grid angles.")
    angles_deg: list[float] = Field(description="Angles of the rows of W, degrees.")
    W: list[list[float]] = Field(description="W (n x m).")
    b: list[float] = Field(description="Offset b (n), zero except for wiener_affine.")


class EstimateRequest(ApiModel):
    """Pixel vectors to estimate BRDFs from."""

    pixels: Matrix = Field(
        min_length=1,
        description="P pixel vectors of m values each (P <= max_pixels_per_request).",
    )


class EstimateOut(BaseModel):
    """Estimated BRDFs (and, for model_fit, the fitted parameters); on hemisphere rigs
    reflectance fields with normals and albedo."""

    estimator_id: str = Field(description="The estimator used.")
    angles_deg: list[float] | None = Field(
        default=None, description="In-plane rigs: angles of the BRDF values, degrees."
    )
    brdf: list[list[float | None]] | None = Field(
        default=None,
        description=(
            "In-plane rigs: P BRDFs (P x n) as luminance factors; null only for model_fit "
            "pixels that carry no signal (converged false)."
        ),
    )
    field: list[list[float | None]] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs: P reflectance fields f = rho max(0, n . w) on the rig's "
            "directions (P x n), rho in luminance factors; null only for model_fit pixels "
            "that carry no signal (converged false), as in every per-pixel member below."
        ),
    )
    normals: list[list[float | None]] | None = Field(
        default=None, description="Hemisphere rigs: each pixel's unit normal [x, y, z] (P x 3)."
    )
    albedo: list[float | None] | None = Field(
        default=None, description="Hemisphere rigs: each pixel's albedo (P)."
    )
    kd: list[float | None] | None = Field(
        default=None, description="Hemisphere rigs with include=kd: isotropic Ward's kd (P)."
    )
    ks: list[float | None] | None = Field(
        default=None, description="Hemisphere rigs with include=ks: isotropic Ward's ks (P)."
    )
    gloss: list[float | None] | None = Field(
        default=None,
        description=(
            "Hemisphere rigs with include=gloss: Ward's alpha as OpenLIME's gloss in [0, 1] (P)."
        ),
    )
    parameters: dict[str, list[float | None]] | None = Field(
        default=None,
        description="model_fit: fitted parameters per pixel, by name (null: no signal).",
    )
    residual: list[float | None] | None = Field(
        default=None, description="model_fit: RMS pixel residual of each fit."
    )
    converged: list[bool] | None = Field(
        default=None, description="model_fit: False for pixels whose fit is not trustworthy."
    )
    family: list[str | None] | None = Field(
        default=None,
        description=(
            'model_fit with model "auto": the family chosen for each pixel (null: no '
            "signal); `parameters` then holds every family's names, null where the chosen "
            "family has no such parameter."
        ),
    )
    components: list[str] | None = Field(
        default=None,
        description="wiener_mixture with include=weights: the labels of the weights' columns.",
    )
    weights: list[list[float]] | None = Field(
        default=None,
        description=(
            "wiener_mixture with include=weights: posterior weights of the K components per "
            "pixel (P x K, rows sum to 1)."
        ),
    )
    error_std: list[list[float]] | None = Field(
        default=None,
        description=(
            "wiener_mixture or near_field with include=error_std: posterior standard "
            "deviation of the BRDF per pixel and angle (P x n); near_field: the principal "
            "point's, as the estimate of vectors without a position is."
        ),
    )
