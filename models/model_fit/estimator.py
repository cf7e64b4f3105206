"""`ModelFitEstimator`: a trained model fit for one rig and one family, as a value.

It holds the rig's exact rays (the ray matrix A and its angles), the family, the bounds
and tolerances of the fit; `ModelFitEstimator.estimate` fits every pixel
(`models.model_fit.fitter`); `to_stored` / `from_stored` are its stored form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from models._validation import finite_array, matrix, non_negative, number, positive, positive_int
from models.errors import InvalidInputError, ParameterRangeError, ShapeError
from models.estimators.kinds import Estimation
from models.model_fit.fitter import ModelFitResult, _Fitter
from models.model_fit.kernels import _kernel_for
from models.model_fit.pixel_maps import FitPixelMaps
from models.model_fit.stored import (
    DEFAULT_MAX_ITERATIONS as _MAX_ITERATIONS,
)
from models.model_fit.stored import (
    DEFAULT_RESIDUAL_TOLERANCE as _DEFAULT_RELATIVE_TOLERANCE,
)
from models.model_fit.stored import same_stored, stored_fields, stored_parts
from models.noise import NoiseModel

__all__ = ["ModelFitEstimator"]


_NOISE_TOLERANCE_FACTOR = 4.0
"""A pixel whose RMS residual exceeds this many times its noise standard deviation is
inconsistent with the model (for example a saturated vector) and is flagged."""


@dataclass(frozen=True, eq=False)
class ModelFitEstimator(FitPixelMaps):
    """A trained model-constrained estimator for one rig and one reflectance family.

    Build one with `train_model_fit`, or rebuild a stored one with `from_stored`; the
    plain constructor takes the stored parts and precomputes the fitting tables.

    Parameters
    ----------
    family : str
        Reflectance family name (a key of `MODEL_FIT_FAMILIES`).
    angles_deg : (n,) array_like
        The grid on which `estimate` returns BRDFs, in degrees.
    view_deg : float
        Camera angle in degrees (docs/method.md, 'Incidence plane and signs').
    sensitivity : float
        Camera total sensitivity s.
    ray_theta : (K,) array_like
        Incidence angle of every ray of every illumination, in radians.
    A : (m, K) array_like
        The rig's ray matrix (`models.lights.ray_matrix`): ``A[i, k] = E_k`` when ray k
        belongs to illumination i, else 0, so that the pixel values of a BRDF rho are
        ``v = s A rho(ray_theta)``. m, the length of a pixel vector, is its row count.
    bounds : mapping of str to (low, high)
        Closed fitting range of every parameter of the family.
    table : mapping of str to (J,) array_like
        Shape-parameter values of the seeding table (one entry per row, all shape
        parameters of the family).
    noise : NoiseModel or None
        The camera noise model the residual test is calibrated to.
    weighting : {"relative", "absolute"}
        Residual weighting of the fit: "relative" minimises relative residuals
        (v_i - v_model,i) / max(|v_i|, 1e-3 max|v|) (maximum likelihood under relative
        noise, as condition 2 of `models.fitting`), "absolute" the plain residuals.
    residual_tolerance : float
        A pixel is flagged when its fit is inconsistent with the noise: with relative
        weighting when the RMS relative residual exceeds ``residual_tolerance``, with
        absolute weighting when the RMS residual exceeds
        ``residual_tolerance * rms(v) + absolute_tolerance``.
    absolute_tolerance : float
        See ``residual_tolerance``.
    max_iterations : int
        Levenberg-Marquardt iteration limit.
    predicted_rmse : float or None
        RMSE of the BRDF on the grid measured at training on simulated noisy pixels of the
        training parameter combinations (None when not measured).
    summary : dict
        JSON-able training summary.

    Examples
    --------
    >>> from models.model_fit import train_model_fit
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> fit = train_model_fit('cook_torrance', rig, grid, 45.0, predict=False)
    >>> fit.family, fit.parameter_names, fit.illumination_count
    ('cook_torrance', ('rho_d', 'rho_s', 'm', 'f0'), 7)
    >>> arrays, metadata = fit.to_stored()
    >>> ModelFitEstimator.from_stored(arrays, metadata) == fit
    True
    """

    family: str
    angles_deg: np.ndarray
    view_deg: float
    sensitivity: float
    ray_theta: np.ndarray
    A: np.ndarray
    bounds: Mapping[str, tuple[float, float]]
    table: Mapping[str, np.ndarray]
    noise: NoiseModel | None = None
    weighting: str = "relative"
    residual_tolerance: float = _DEFAULT_RELATIVE_TOLERANCE
    absolute_tolerance: float = 0.0
    max_iterations: int = _MAX_ITERATIONS
    predicted_rmse: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    _fitter: _Fitter = field(init=False, repr=False)

    def __post_init__(self) -> None:
        family, kernel = _kernel_for(self.family)
        family.check_names(self.bounds)  # exactly the family's parameters
        names = family.parameter_names
        shape_names = [shape.name for shape in kernel.shapes]
        if set(self.table) != set(shape_names):
            raise InvalidInputError(
                f"table must name exactly the shape parameters {shape_names}, "
                f"got {sorted(self.table)}"
            )
        bounds = {}
        for name in names:
            low, high = (float(value) for value in self.bounds[name])
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ParameterRangeError(
                    f"bounds of {name!r} must be finite with low <= high, got [{low}, {high}]"
                )
            bounds[name] = (low, high)
        # the family checks the range (raises ParameterRangeError naming the parameter)
        family.validate({name: np.array(pair) for name, pair in bounds.items()})
        angles = _read_only(finite_array(self.angles_deg, "angles_deg").reshape(-1))
        theta = _read_only(finite_array(self.ray_theta, "ray_theta").reshape(-1))
        A = _read_only(matrix(self.A, "the ray matrix A"))
        if A.shape[1] != theta.size:
            raise ShapeError(
                f"the ray matrix A must have one column per ray: ray_theta has {theta.size} "
                f"rays, A has shape {A.shape}"
            )
        if np.any(A < 0.0):
            raise InvalidInputError("the ray matrix A holds irradiances: expected values >= 0")
        table = {
            name: _read_only(finite_array(self.table[name], f"table of {name!r}").reshape(-1))
            for name in shape_names
        }
        if len({values.size for values in table.values()}) != 1:
            raise ShapeError("every shape parameter of the table must have the same length")
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "angles_deg", angles)
        object.__setattr__(self, "ray_theta", theta)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "table", table)
        view_deg = number(self.view_deg, "view_deg")
        if not abs(view_deg) < 90.0:
            raise InvalidInputError(f"view_deg must lie inside (-90, 90) degrees, got {view_deg}")
        object.__setattr__(self, "view_deg", view_deg)
        object.__setattr__(self, "sensitivity", positive(self.sensitivity, "sensitivity s"))
        object.__setattr__(self, "summary", dict(self.summary))
        object.__setattr__(
            self, "residual_tolerance", positive(self.residual_tolerance, "residual_tolerance")
        )
        object.__setattr__(
            self, "absolute_tolerance", non_negative(self.absolute_tolerance, "absolute_tolerance")
        )
        object.__setattr__(
            self, "max_iterations", positive_int(self.max_iterations, "max_iterations")
        )
        object.__setattr__(self, "_fitter", _Fitter(self, kernel))

    @property
    def method(self) -> str:
        """Always ``"model_fit"``."""
        return "model_fit"

    @property
    def illumination_count(self) -> int:
        """The number m of illuminations (the length of a pixel vector)."""
        return int(self.A.shape[0])

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The family's parameter names, in the family's order."""
        return self._fitter.kernel.names

    hemisphere: ClassVar[bool] = False

    def same_rig(self, other: object) -> bool:
        """Whether ``other`` is an in-plane fit for the same rays, grid and view."""
        return (
            isinstance(other, ModelFitEstimator)
            and np.array_equal(other.angles_deg, self.angles_deg)
            and other.view_deg == self.view_deg
            and other.sensitivity == self.sensitivity
            and np.array_equal(other.A, self.A)
            and np.array_equal(other.ray_theta, self.ray_theta)
        )

    def estimate(self, v: ArrayLike, *, saturation: float | None = None) -> ModelFitResult:
        """Fit the model to every pixel vector.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel vectors, float32 or float64; leading axes are any batch shape.
        saturation : float, optional
            Camera saturation level: a pixel with any value at or above it is flagged
            (its fit is still returned).

        Returns
        -------
        ModelFitResult
            Parameters (...,) per name, BRDF (..., n), RMS residual (...,), converged
            (...,).

        Raises
        ------
        NonFiniteError
            If ``v`` contains NaN or inf.
        ShapeError
            If the last axis of ``v`` is not m.
        """
        return self._fitter.estimate(v, saturation)

    kind: ClassVar[str] = "model_fit"
    describe: ClassVar[str] = "fits a model per pixel"
    outputs: ClassVar[tuple[str, ...]] = ("parameters", "residual", "converged")
    predicted_error_std: ClassVar[None] = None
    """A model fit predicts its RMSE only."""

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`'s answer (``include`` adds nothing).

        The BRDF's n, one per parameter, the residual, the converged flag.

        Examples
        --------
        >>> from models.lights import SourceArray
        >>> from models.model_fit import train_model_fit
        >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
        >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       predict=False)
        >>> fit.answer_values()  # 90 angles, 3 parameters, residual, converged
        95
        """
        return len(self.angles_deg) + len(self.parameter_names) + 2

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
        >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       predict=False)
        >>> sorted(fit.estimation(np.zeros(7)).extras)
        ['converged', 'parameters', 'residual']
        """
        return self.estimate(v, saturation=saturation).estimation()

    def linear_operator(self, dtype: Any = np.float32, rows: Any = None) -> None:
        """None: a model fit is not a linear map.

        Examples
        --------
        >>> from models.lights import SourceArray
        >>> from models.model_fit import train_model_fit
        >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
        >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
        ...                       predict=False)
        >>> fit.linear_operator() is None
        True
        """
        return None

    def to_stored(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Split into arrays and JSON-able metadata that `from_stored` rebuilds from.

        Returns
        -------
        arrays : dict of str to ndarray
            ``ray_theta`` (K,), ``A`` (m, K) and ``table_<name>`` (J,) for every shape
            parameter.
        metadata : dict
            ``kind`` ("model_fit"), ``method``, ``model``, ``angles_deg`` and the scalars.
        """
        where = {"angles_deg": [float(angle) for angle in self.angles_deg],
                 "view_deg": self.view_deg}  # fmt: skip
        return stored_parts(self, {"ray_theta": self.ray_theta, "A": self.A}, where)

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
    ) -> ModelFitEstimator:
        """Rebuild an estimator from the parts `to_stored` returned.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a model_fit estimator or a part is missing.
        """
        fields = stored_fields(
            arrays, metadata, what="model_fit", metadata_keys=("angles_deg", "view_deg"),
            array_keys=("ray_theta", "A"),
        )  # fmt: skip
        return cls(
            angles_deg=np.asarray(metadata["angles_deg"], dtype=np.float64),
            view_deg=float(metadata["view_deg"]),
            ray_theta=arrays["ray_theta"],
            A=arrays["A"],
            **fields,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelFitEstimator):
            return NotImplemented
        return same_stored(self, other)

    __hash__ = None  # type: ignore[assignment]


def _tolerances(spec: Mapping[str, Any] | None, m: int, weighting: str) -> tuple[float, float]:
    """Relative and absolute RMS-residual tolerances for a noise spec and a weighting."""
    if not spec:
        return _DEFAULT_RELATIVE_TOLERANCE, 0.0
    if "relative" in spec:
        return max(_NOISE_TOLERANCE_FACTOR * float(spec["relative"]), 1e-6), 0.0
    if weighting == "relative":
        # additive noise under relative weighting: no relative level to compare with
        return _DEFAULT_RELATIVE_TOLERANCE, 0.0
    if "sigma" in spec:
        return 0.005, _NOISE_TOLERANCE_FACTOR * float(spec["sigma"])
    if "covariance" in spec:
        covariance = np.asarray(spec["covariance"], dtype=np.float64)
        sigma = math.sqrt(max(float(np.trace(covariance)) / m, 0.0))
        return 0.005, _NOISE_TOLERANCE_FACTOR * sigma
    return _DEFAULT_RELATIVE_TOLERANCE, 0.0


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.flags.writeable = False
    return array
