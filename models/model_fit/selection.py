"""Model selection (``"auto"``): every listed family fitted per pixel, the best one kept.

The criterion is BIC-like: the weighted residual cost over the noise variance plus a
penalty per parameter; `ModelSelectionEstimator` returns the chosen family per pixel.
`model_fit_from_stored` rebuilds either kind of model_fit estimator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from models.errors import InvalidInputError
from models.estimators.kinds import Estimation, register_kind
from models.model_fit.estimator import ModelFitEstimator
from models.model_fit.fitter import ModelFitResult
from models.model_fit.hemisphere import (
    WARD_MAPS,
    HemisphereFitEstimator,
    fit_estimation,
    memoised_fit,
)
from models.model_fit.kernels import FloatArray
from models.model_fit.memo import FitMemo
from models.model_fit.pixel_maps import FitPixelMaps
from models.model_fit.stored import noise_spec
from models.noise import NoiseModel

__all__ = ["AUTO", "ModelSelectionEstimator", "model_fit_from_stored"]


AUTO = "auto"
"""The family name that asks `train_model_fit` for model selection over several families."""


def _weighted_noise_variance(estimator: ModelFitEstimator) -> float | None:
    """Variance of one weighted residual under the estimator's noise model, or None.

    With relative weighting the weighted residual is relative, so relative noise r gives
    r^2; with absolute weighting sigma gives sigma^2 and a covariance its mean diagonal.
    Any other pairing (or no noise model) leaves the variance unknown.
    """
    spec = noise_spec(estimator.noise) or {}
    if estimator.weighting == "relative" and "relative" in spec:
        return float(spec["relative"]) ** 2 or None
    if estimator.weighting == "absolute" and "sigma" in spec:
        return float(spec["sigma"]) ** 2 or None
    if estimator.weighting == "absolute" and "covariance" in spec:
        covariance = np.asarray(spec["covariance"], dtype=np.float64)
        return float(np.trace(covariance)) / covariance.shape[0] or None
    return None


def _criterion(estimator: ModelFitEstimator, cost: FloatArray, wv2: FloatArray) -> FloatArray:
    """The BIC-like criterion (P,) of one family's fits: lower is better.

    With the residual variance sigma^2 known from the noise model,
    ``C / sigma^2 + k ln m`` (-2 log-likelihood plus Schwarz's penalty); otherwise, with
    sigma^2 estimated from the fit itself, ``m ln(C / m) + k ln m``. ``C`` is the weighted
    squared residual, ``k`` the family's parameter count and ``m`` the number of
    illuminations. ``C`` is floored at 1e-24 |W v|^2 (round-off), so exact fits of several
    families tie on the residual and the penalty decides.
    """
    m = estimator.illumination_count
    k = len(estimator.parameter_names)
    C = np.maximum(cost, 1e-24 * wv2 + 1e-300)
    variance = _weighted_noise_variance(estimator)
    if variance is not None:
        return C / variance + k * math.log(m)
    return m * np.log(C / m) + k * math.log(m)


@dataclass(frozen=True, eq=False)
class ModelSelectionEstimator(FitPixelMaps):
    """Model selection per pixel: several families fitted, the best one kept.

    Every pixel is fitted with each family's `ModelFitEstimator` (the same rig, grid,
    noise model and weighting), and the family of lowest criterion is kept: the weighted
    squared residual penalised for the family's parameter count like the Bayesian
    information criterion (Schwarz 1978), ``C / sigma^2 + k ln m`` when the noise model
    fixes the residual variance sigma^2 (relative noise with relative weighting,
    absolute noise with absolute weighting), else ``m ln(C / m) + k ln m``. Ties go to
    the family listed first.

    Build one with ``train_model_fit("auto", ...)``; rebuild a stored one with
    `from_stored` (or `model_fit_from_stored`).

    Parameters
    ----------
    estimators : sequence of ModelFitEstimator
        One per family, distinct families, all for the same rig and grid.
    predicted_rmse : float or None
        RMSE of the selected BRDFs measured at training on simulated noisy pixels of every
        family's training combinations (None when not measured).
    summary : dict
        JSON-able training summary.

    Examples
    --------
    >>> from models.model_fit import train_model_fit
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> auto = train_model_fit('auto', rig, grid, 45.0, families=['ggx', 'ward'], predict=False)
    >>> auto.family, auto.families, auto.parameter_names
    ('auto', ('ggx', 'ward'), ('rho_d', 'rho_s', 'alpha', 'f0'))
    """

    estimators: tuple[ModelFitEstimator, ...]
    predicted_rmse: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    _memo: FitMemo = field(init=False, repr=False)

    def __post_init__(self) -> None:
        estimators = tuple(self.estimators)
        kinds = (ModelFitEstimator, HemisphereFitEstimator)
        if not estimators or not all(isinstance(e, kinds) for e in estimators):
            raise InvalidInputError(
                "model selection needs at least one ModelFitEstimator (or HemisphereFitEstimator)"
            )
        families = [e.family for e in estimators]
        if len(set(families)) != len(families):
            raise InvalidInputError(f"model selection needs distinct families, got {families}")
        first = estimators[0]
        for other in estimators[1:]:
            if not first.same_rig(other):
                raise InvalidInputError(
                    f"the {other.family} and {first.family} estimators are for different rigs "
                    "or grids; model selection needs one rig"
                )
        object.__setattr__(self, "estimators", estimators)
        object.__setattr__(self, "summary", dict(self.summary))
        object.__setattr__(self, "_memo", FitMemo())

    @property
    def method(self) -> str:
        """Always ``"model_fit"``."""
        return "model_fit"

    @property
    def family(self) -> str:
        """Always ``"auto"``."""
        return AUTO

    @property
    def families(self) -> tuple[str, ...]:
        """The families fitted, in their order of preference on ties."""
        return tuple(e.family for e in self.estimators)

    @property
    def angles_deg(self) -> np.ndarray:
        """The grid (n,) on which `estimate` returns BRDFs, in degrees."""
        return self.estimators[0].angles_deg

    @property
    def view_deg(self) -> float:
        """Camera angle in degrees."""
        return self.estimators[0].view_deg

    @property
    def noise(self) -> NoiseModel | None:
        """The camera noise model."""
        return self.estimators[0].noise

    @property
    def hemisphere(self) -> bool:
        """Whether the families are fitted with the normal on a hemisphere rig."""
        return self.estimators[0].hemisphere

    @property
    def domain(self) -> Any:
        """A hemisphere fit's `DirectionSet` (None in the incidence plane)."""
        return getattr(self.estimators[0], "domain", None)

    @property
    def camera(self) -> Any:
        """A hemisphere fit's camera direction (None in the incidence plane)."""
        return getattr(self.estimators[0], "camera", None)

    @property
    def illumination_count(self) -> int:
        """The number m of illuminations (the length of a pixel vector)."""
        return self.estimators[0].illumination_count

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Every parameter name of the listed families, in order of first appearance."""
        names: dict[str, None] = {}
        for estimator in self.estimators:
            names.update(dict.fromkeys(estimator.parameter_names))
        return tuple(names)

    def estimate(self, v: ArrayLike, *, saturation: float | None = None) -> ModelFitResult:
        """Fit every family to every pixel vector and keep the best fit per pixel.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel vectors, float32 or float64.
        saturation : float, optional
            As `ModelFitEstimator.estimate`.

        Returns
        -------
        ModelFitResult
            With ``family`` (...,): the family chosen per pixel; the parameters of the
            other families' names are NaN there.

        Raises
        ------
        NonFiniteError, ShapeError
            As `ModelFitEstimator.estimate`.
        """
        if self.hemisphere:  # one fit per input for the image maps (read-only arrays)
            return memoised_fit(self._memo, v, saturation, self._estimate)
        return self._estimate(v, saturation)

    def _estimate(self, v: ArrayLike, saturation: float | None) -> ModelFitResult:
        fitters = [e._fitter for e in self.estimators]
        pixels, saturation = fitters[0].check_pixels(v, saturation)
        batch = pixels.shape[:-1]
        flat = pixels.reshape(-1, fitters[0].m)
        count = flat.shape[0]
        fits = [fitter.fit_pixels(flat, saturation) for fitter in fitters]
        flat64 = np.asarray(flat, dtype=np.float64)
        criteria = np.empty((len(fits), count))
        for row, (estimator, fitter, fit) in enumerate(
            zip(self.estimators, fitters, fits, strict=True)
        ):
            wv = fitter.weights(flat64) * flat64 if count else flat64
            wv2 = np.einsum("pm,pm->p", wv, wv)
            criteria[row] = _criterion(estimator, fit[3], wv2)
        choice = np.argmin(criteria, axis=0) if count else np.zeros(0, dtype=np.intp)
        out_dtype = np.float32 if pixels.dtype == np.float32 else np.float64
        brdf = np.empty((count, fitters[0].n), dtype=out_dtype)
        parameters = {name: np.full(count, np.nan) for name in self.parameter_names}
        residual = np.empty(count)
        converged = np.empty(count, dtype=bool)
        normals = np.full((count, 3), np.nan) if self.hemisphere else None
        families = np.array(self.families)
        for row, (fitter, (x, rms, ok, _)) in enumerate(zip(fitters, fits, strict=True)):
            chosen = np.flatnonzero(choice == row)
            if chosen.size == 0:
                continue
            natural, brdf[chosen], fitted_normals = fitter.fitted(x[:, chosen], out_dtype)
            for name, values in natural.items():
                parameters[name][chosen] = values
            if normals is not None:
                normals[chosen] = fitted_normals
            residual[chosen] = rms[chosen]
            converged[chosen] = ok[chosen]
        family = families[choice] if count else np.empty(0, dtype=families.dtype)
        no_signal = ~np.any(flat > 0, axis=1)
        if np.any(no_signal):
            for values in parameters.values():
                values[no_signal] = np.nan
            brdf[no_signal] = np.nan
            residual[no_signal] = np.nan
            converged[no_signal] = False
            family[no_signal] = ""
            if normals is not None:
                normals[no_signal] = np.nan
        return ModelFitResult(
            parameters={name: values.reshape(batch) for name, values in parameters.items()},
            brdf=brdf.reshape((*batch, fitters[0].n)),
            residual=residual.reshape(batch),
            converged=converged.reshape(batch),
            family=family.reshape(batch),
            normals=None if normals is None else normals.reshape((*batch, 3)),
        )

    kind: ClassVar[str] = "model_fit"
    describe: ClassVar[str] = "fits a model per pixel"
    predicted_error_std: ClassVar[None] = None
    """A model fit predicts its RMSE only."""

    @property
    def outputs(self) -> tuple[str, ...]:
        """The extras of `estimation`: ``parameters``, ``residual``, ``converged``,
        ``family``; on a hemisphere rig also ``normals``, ``albedo`` and the Ward maps."""
        base = ("parameters", "residual", "converged", "family")
        return (*base, "normals", "albedo", *WARD_MAPS) if self.hemisphere else base

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`'s answer (in the plane ``include``
        adds nothing; on a hemisphere rig the normal's 3, the albedo and the Ward maps
        asked for come on top).

        The BRDF's n, one per parameter, the residual, the converged flag and the family.

        Examples
        --------
        >>> from models.lights import SourceArray
        >>> from models.model_fit import train_model_fit
        >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
        >>> fit = train_model_fit('auto', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       families=['ward'], predict=False)
        >>> fit.answer_values()  # 90 angles, 3 parameters, residual, converged, family
        96
        """
        count = len(self.angles_deg) + len(self.parameter_names) + 3
        if self.hemisphere:
            count += 4 + len(set(include) & set(WARD_MAPS))
        return count

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """`estimate` as the shared result type (`models.estimators.kinds`).

        Its extras are always all of `outputs`; ``include`` asks for nothing more.

        Examples
        --------
        >>> from models.lights import SourceArray
        >>> from models.model_fit import train_model_fit
        >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
        >>> fit = train_model_fit('auto', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       families=['ward'], predict=False)
        >>> sorted(fit.estimation(np.zeros(7)).extras)
        ['converged', 'family', 'parameters', 'residual']
        """
        if self.hemisphere:
            return fit_estimation(self, v, include, saturation)
        return self.estimate(v, saturation=saturation).estimation()

    def linear_operator(self, dtype: Any = np.float32, rows: Any = None) -> None:
        """None: a model fit is not a linear map.

        Examples
        --------
        >>> from models.lights import SourceArray
        >>> from models.model_fit import train_model_fit
        >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
        >>> fit = train_model_fit('auto', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       families=['ward'], predict=False)
        >>> fit.linear_operator() is None
        True
        """
        return None

    def to_stored(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Split into arrays and JSON-able metadata that `from_stored` rebuilds from.

        Returns
        -------
        arrays : dict of str to ndarray
            Every family's arrays (`ModelFitEstimator.to_stored`), named
            ``"<family>.<name>"``.
        metadata : dict
            ``kind`` ("model_fit"), ``method``, ``model`` ("auto"), ``families``,
            ``angles_deg``, ``illumination_count``, ``components`` (every family's
            metadata), ``predicted_rmse`` and ``summary``.
        """
        arrays: dict[str, np.ndarray] = {}
        components = {}
        for estimator in self.estimators:
            parts, metadata = estimator.to_stored()
            arrays.update({f"{estimator.family}.{key}": value for key, value in parts.items()})
            components[estimator.family] = metadata
        where: dict[str, Any] = {
            "angles_deg": [float(angle) for angle in self.angles_deg],
            "view_deg": self.view_deg,
        }
        if self.hemisphere:  # the field's "angles" are the indices of the directions
            where = {"domain": "hemisphere", "angles_deg": where["angles_deg"]}
        metadata = {
            "kind": "model_fit",
            "method": self.method,
            "model": AUTO,
            "families": list(self.families),
            **where,
            "illumination_count": self.illumination_count,
            "noise": noise_spec(self.noise),
            "components": components,
            "predicted_rmse": self.predicted_rmse,
            "summary": dict(self.summary),
        }
        return arrays, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
    ) -> ModelSelectionEstimator:
        """Rebuild an estimator from the parts `to_stored` returned.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a model-selection estimator or a part is missing.
        """
        if metadata.get("kind") != "model_fit" or metadata.get("model") != AUTO:
            raise InvalidInputError(
                "metadata must be of a model_fit estimator with model 'auto', got kind "
                f"{metadata.get('kind')!r} and model {metadata.get('model')!r}"
            )
        families = metadata.get("families")
        components = metadata.get("components")
        if not isinstance(families, list) or not isinstance(components, Mapping):
            raise InvalidInputError("stored model selection estimator lacks families/components")
        estimators = []
        for family in families:
            if family not in components:
                raise InvalidInputError(f"stored model selection estimator lacks {family!r}")
            prefix = f"{family}."
            parts = {
                key[len(prefix) :]: value for key, value in arrays.items() if key.startswith(prefix)
            }
            estimators.append(_one_family(parts, components[family]))
        predicted = metadata.get("predicted_rmse")
        return cls(
            estimators=tuple(estimators),
            predicted_rmse=None if predicted is None else float(predicted),
            summary=dict(metadata.get("summary", {})),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelSelectionEstimator):
            return NotImplemented
        return self.estimators == other.estimators and self.to_stored()[1] == other.to_stored()[1]

    __hash__ = None  # type: ignore[assignment]


def model_fit_from_stored(
    arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
) -> ModelFitEstimator | HemisphereFitEstimator | ModelSelectionEstimator:
    """Rebuild a stored model_fit estimator, one family or ``"auto"`` (by ``model``).

    Parameters
    ----------
    arrays : mapping of str to ndarray
        The stored arrays.
    metadata : mapping
        The stored metadata (``kind`` "model_fit").

    Returns
    -------
    ModelFitEstimator or ModelSelectionEstimator

    Examples
    --------
    >>> from models.model_fit import train_model_fit
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> auto = train_model_fit('auto', rig, grid, 45.0, families=['ward'], predict=False)
    >>> type(model_fit_from_stored(*auto.to_stored())).__name__
    'ModelSelectionEstimator'
    """
    if metadata.get("model") == AUTO:
        return ModelSelectionEstimator.from_stored(arrays, metadata)
    return _one_family(arrays, metadata)


def _one_family(
    arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
) -> ModelFitEstimator | HemisphereFitEstimator:
    """A stored one-family fit, in the plane or (with ``ray_w``) on the hemisphere."""
    if "ray_w" in arrays:
        return HemisphereFitEstimator.from_stored(arrays, metadata)
    return ModelFitEstimator.from_stored(arrays, metadata)


register_kind("model_fit", model_fit_from_stored)
