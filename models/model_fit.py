"""Model-constrained estimation: fitting-grade accuracy at Wiener speed.

Table 6 (docs/method.md, 'Simulation and Table 6') trades accuracy for speed: fitting the Ward
model with the light distribution modelled (condition 2) is accurate but slow, Wiener
estimation is fast but a linear estimator cannot follow the curved family of real
BRDFs. This module fits every pixel's reflectance-model parameters to its pixel vector
with the full ray-exact physics of condition 2, for all pixels at once.

The forward model of illumination i with rays k (angles theta_ik, irradiances E_ik) is

    v_i = s * sum_k rho(theta_ik; p) E_ik.

Every supported family has the form rho(theta) = c_d + c_s * g(theta; q): two amplitudes
(c_d, c_s), linear in v, and one or more shape parameters q. Training precomputes per rig

- the exact rays of every illumination as the rig's ray matrix A (m, K) of
  `models.lights.ray_matrix` (A[i, k] = E_k for the rays k of illumination i), and the
  diffuse response a = s A 1;
- a table over the shape parameters q_j (the range of the parameter grid, densely and
  log-spaced for scale parameters) of the unit-lobe pixel vectors b_j = s A g(theta; q_j).

Estimation then, per block of pixels (memory stays bounded, work arrays stay in cache):

1. Seeds by variable projection over the table: for every table entry the two amplitudes
   are solved in closed form under their bounds, and each pixel starts from the entry of
   least residual, with its amplitudes solved exactly for that entry (and, with one
   shape parameter, refined to the minimum of the parabola through its neighbours). This
   is a global search over the shape parameters, so multi-modal residual landscapes
   (sharp lobes between illuminations) do not trap the fit; a pixel whose residual has a
   second valley of similar depth is also fitted from there and the better fit wins.
2. Batched damped Newton (`models.least_squares.damped_newton`: Levenberg-Marquardt with
   the exact Hessian) on all parameters jointly, with the analytic first and second
   derivatives of the ray-exact forward model, built from the family's lobe and its
   derivatives (`models.reflectance.Lobe`, the formula the family evaluates with).
   Scale parameters (Ward's alpha, Cook-Torrance's m, GGX's alpha) are fitted in log
   coordinates; bounds are held by an active set and projection. There is no Python
   loop per pixel; the few pixels that need many iterations are finished together
   after a first, blocked pass.

The residual is weighted like condition 2's (`models.fitting`): relative residuals
(maximum likelihood under the patent's relative camera noise) by default, plain ones
under additive noise. A pixel is flagged (``converged`` False) when the fit does not
converge, when its residual is inconsistent with the model at the noise level (for
example a saturated, clipped vector), or when it reaches a given saturation level; a
pixel without signal (every value <= 0) cannot be fitted and gets NaN parameters and
BRDF. NaN or inf input is refused with `NonFiniteError`, like the linear estimators.

Offers
------
- `train_model_fit`: build a `ModelFitEstimator` for a rig and a family.
- `ModelFitEstimator`: the trained estimator as a value (``estimate``, ``to_stored``,
  ``from_stored``).
- `ModelFitResult`: per pixel parameters, BRDF on the grid, RMS residual, converged flag.
- `MODEL_FIT_FAMILIES`: the families that can be fitted ("ward", "cook_torrance", "ggx").
- `train_model_selection` (``train_model_fit("auto", ...)``) and
  `ModelSelectionEstimator`: every listed family fitted per pixel, the one of lowest
  BIC-like criterion kept, the chosen family returned per pixel.
- `model_fit_from_stored`: rebuild either kind of model_fit estimator.

Conventions: docs/method.md, 'Conventions' (angles from the normal, camera at -view, luminance
factors). References: G. J. Ward, "Measuring and modeling anisotropic reflection",
SIGGRAPH 1992; R. L. Cook and K. E. Torrance, "A reflectance model for computer
graphics", ACM TOG 1982; G. H. Golub and V. Pereyra, "Separable nonlinear least squares:
the variable projection method", Inverse Problems 2003; K. Madsen, H. B. Nielsen and
O. Tingleff, "Methods for non-linear least squares problems", DTU 2004 (damping updates).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import (
    finite_array,
    matrix,
    non_negative,
    number,
    pixel_vectors,
    positive,
    positive_int,
)
from models.errors import (
    InvalidInputError,
    ParameterRangeError,
    ShapeError,
    UnknownNameError,
)
from models.fitting import WEIGHTINGS
from models.grid import AngleGrid
from models.least_squares import box_least_squares, damped_newton, quadratic
from models.lights import ray_matrix
from models.noise import NoiseModel, noise_from_spec
from models.reflectance import Lobe, ReflectanceFamily, get_family, parameter_combinations

__all__ = [
    "AUTO",
    "MODEL_FIT_FAMILIES",
    "ModelFitEstimator",
    "ModelFitResult",
    "ModelSelectionEstimator",
    "model_fit_from_stored",
    "train_model_fit",
    "train_model_selection",
]

FloatArray = NDArray[np.float64]

_CHUNK = 65536
"""Pixels fitted together: large enough that the per-iteration overhead of the few slow
pixels of a chunk is shared, small enough that the (chunk, rays) work arrays stay small."""
_BLOCK = 1024
"""Pixels seeded and first fitted together: keeps the (block, table) and (block, rays)
work arrays in cache."""
_SECOND_START_RATIO = 3.0
"""A pixel is also fitted from its table residual's second valley when that valley's
residual is within this factor of the deepest one's."""
_FIRST_PASS_ITERATIONS = 8
"""Iterations of the first, blocked pass; the pixels it leaves unconverged are fitted
together afterwards."""

_MAX_ITERATIONS = 200
_MAX_TABLE_ENTRIES = 1024
_PREDICTION_SAMPLES = 2000
_PREDICTION_SEED = 20240613
_NOISE_TOLERANCE_FACTOR = 4.0
"""A pixel whose RMS residual exceeds this many times its noise standard deviation is
inconsistent with the model (for example a saturated vector) and is flagged."""
_DEFAULT_RELATIVE_TOLERANCE = 0.02
"""Relative RMS residual allowed when no noise model is given (model mismatch, rounding)."""


# --------------------------------------------------------------------------------------
# Family kernels: the family's lobe g(theta; q) and its analytic derivatives with respect
# to the lobe coordinates (`models.reflectance.Lobe`, one formula per family), with the
# fitting settings of each shape parameter. Geometry per ray is precomputed once per rig.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Shape:
    """A nonlinear (shape) parameter: its name, whether it is fitted in log coordinates,
    the table spacing in those coordinates, the largest table size along it, and the low
    end of its default fitting range when that differs from the family's valid range."""

    name: str
    log: bool
    step: float
    max_count: int
    default_low: float | None = None


_DEFAULT_LOBE_WIDTH = 0.02
"""Low end of the default range of a lobe width (Ward's alpha, Cook-Torrance's m, GGX's
alpha): the families allow 1e-3, but a lobe that narrow is far sharper than the ray
spread of a rig resolves (about a degree), and a log-spaced table down to it would need
many more entries."""


@dataclass(frozen=True)
class _Kernel:
    """rho(theta) = c_d + c_s g(theta; q) for one family, with analytic derivatives.

    The parameters are the family's (`models.reflectance`), in its order: the amplitudes
    c_d, c_s first, then the shape parameters q, whose names ``shapes`` repeats (checked
    against the family's `Lobe`). ``geometry(theta, view)`` precomputes per-angle
    constants (a tuple of (K,) arrays); ``lobe(geometry, q)`` with q (Q_s, P) internal
    coordinates returns g (P, K); ``lobe_derivatives(geometry, q)`` returns g (P, K),
    dg/dq (Q_s, P, K) and d2g/dq2 (Q_s, Q_s, P, K). All three are the family's `Lobe`.
    """

    family: str
    shapes: tuple[_Shape, ...]
    max_iterations: int

    def __post_init__(self) -> None:
        lobe = get_family(self.family).lobe
        if lobe is None or lobe.shapes != tuple(s.name for s in self.shapes):
            raise InvalidInputError(f"{self.family}: the kernel's shapes are not its lobe's")
        if lobe.log != tuple(s.log for s in self.shapes):
            raise InvalidInputError(f"{self.family}: the kernel's coordinates are not its lobe's")

    @property
    def names(self) -> tuple[str, ...]:
        """Internal parameter order, the family's: amplitudes first, then the shapes."""
        return get_family(self.family).parameter_names

    def geometry(self, theta: FloatArray, view: float) -> tuple[FloatArray, ...]:
        """Per-ray constants of the family's lobe (K,)."""
        return self._lobe.geometry(theta, view)

    def lobe(self, geometry: tuple[FloatArray, ...], q: FloatArray) -> FloatArray:
        """g (P, K) at internal shape coordinates q (Q_s, P)."""
        return self._lobe.value(geometry, q[:, :, None])

    def lobe_derivatives(
        self, geometry: tuple[FloatArray, ...], q: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """g (P, K), dg/dq (Q_s, P, K), d2g/dq2 (Q_s, Q_s, P, K) at q (Q_s, P)."""
        return self._lobe.derivatives(geometry, q[:, :, None])

    @property
    def _lobe(self) -> Lobe:
        lobe = get_family(self.family).lobe
        assert lobe is not None  # checked at construction
        return lobe


_WARD = _Kernel(
    family="ward",
    shapes=(_Shape("alpha", log=True, step=0.1, max_count=64, default_low=_DEFAULT_LOBE_WIDTH),),
    # a sharp lobe that falls between sparse illuminations leaves rho_s and alpha in a
    # weakly determined valley that takes many steps; the patent's rig needs about 10
    max_iterations=200,
)

_COOK_TORRANCE = _Kernel(
    family="cook_torrance",
    shapes=(
        _Shape("m", log=True, step=0.08, max_count=48, default_low=_DEFAULT_LOBE_WIDTH),
        _Shape("f0", log=False, step=0.1, max_count=11),
    ),
    # rho_s and f0 enter as rho_s F(f0): a curved, weakly determined valley (the Fresnel
    # term varies little across the rays that see the lobe) that damped Newton follows in
    # many short steps when the pixel is noise-free
    max_iterations=300,
)

_GGX = _Kernel(
    family="ggx",
    shapes=(
        _Shape("alpha", log=True, step=0.08, max_count=48, default_low=_DEFAULT_LOBE_WIDTH),
        _Shape("f0", log=False, step=0.1, max_count=11),
    ),
    # the same rho_s F(f0) valley as Cook-Torrance's
    max_iterations=300,
)

_KERNELS: dict[str, _Kernel] = {"ward": _WARD, "cook_torrance": _COOK_TORRANCE, "ggx": _GGX}

MODEL_FIT_FAMILIES: tuple[str, ...] = tuple(_KERNELS)
"""Names of the reflectance families `train_model_fit` can fit."""


def _kernel_for(family: str | ReflectanceFamily) -> tuple[ReflectanceFamily, _Kernel]:
    if isinstance(family, str):
        resolved = get_family(family)
    elif isinstance(family, ReflectanceFamily):
        resolved = family
    else:
        raise InvalidInputError(
            f"family must be a family name or a ReflectanceFamily, got {type(family).__name__}"
        )
    kernel = _KERNELS.get(resolved.name)
    if kernel is None:
        raise UnknownNameError(
            f"model_fit cannot fit the reflectance family {resolved.name!r}; "
            f"expected one of {sorted(_KERNELS)}"
        )
    return resolved, kernel


# --------------------------------------------------------------------------------------
# Results and the estimator value
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelFitResult:
    """Per-pixel outcome of `ModelFitEstimator.estimate`.

    Attributes
    ----------
    parameters : dict of str to (...,) ndarray
        Fitted parameters by name (float64), inside the estimator's bounds. NaN for pixels
        that carry no signal (every value <= 0), which cannot be fitted at all.
    brdf : (..., n) ndarray
        The fitted model's luminance factor on the estimator's grid (float32 when the
        pixels were float32, else float64); NaN where the parameters are.
    residual : (...,) ndarray
        RMS over the m illuminations of the pixel residual v - v_model (float64).
    converged : (...,) ndarray of bool
        False for a pixel that did not converge within the iteration limit, whose
        residual is inconsistent with the model and the noise level (for example a
        saturated vector), that reached the ``saturation`` level, or that has no signal.
    family : (...,) ndarray of str or None
        With model selection (`ModelSelectionEstimator`, ``"auto"``): the family chosen
        for each pixel ("" for a pixel without signal); ``parameters`` then holds every
        parameter name of the listed families, NaN where the chosen family has no such
        parameter. None for a one-family estimator.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit('ward', rig, {'start': 0, 'stop': 89, 'step': 1}, 45.0,
    ...                       predict=False)
    >>> result = fit.estimate(np.zeros((2, 7)))  # no signal: nothing to fit
    >>> result.converged.tolist(), bool(np.isnan(result.brdf).all()), result.family
    ([False, False], True, None)
    """

    parameters: dict[str, np.ndarray]
    brdf: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    family: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class ModelFitEstimator:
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
        arrays = {
            "ray_theta": self.ray_theta.copy(),
            "A": self.A.copy(),
        }
        for name, values in self.table.items():
            arrays[f"table_{name}"] = values.copy()
        metadata = {
            "kind": "model_fit",
            "method": self.method,
            "model": self.family,
            "angles_deg": [float(angle) for angle in self.angles_deg],
            "view_deg": self.view_deg,
            "sensitivity": self.sensitivity,
            "illumination_count": self.illumination_count,
            "bounds": {name: [low, high] for name, (low, high) in self.bounds.items()},
            "noise": _noise_spec(self.noise),
            "weighting": self.weighting,
            "residual_tolerance": self.residual_tolerance,
            "absolute_tolerance": self.absolute_tolerance,
            "max_iterations": self.max_iterations,
            "predicted_rmse": self.predicted_rmse,
            "summary": dict(self.summary),
        }
        return arrays, metadata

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
        if metadata.get("kind") != "model_fit":
            raise InvalidInputError(
                f"metadata kind must be 'model_fit', got {metadata.get('kind')!r}"
            )
        required = ("model", "angles_deg", "view_deg", "sensitivity", "bounds")
        missing = [key for key in required if key not in metadata]
        missing += [key for key in ("ray_theta", "A") if key not in arrays]
        if missing:
            raise InvalidInputError(f"stored model_fit estimator lacks {missing}")
        _, kernel = _kernel_for(str(metadata["model"]))
        table = {}
        for shape in kernel.shapes:
            key = f"table_{shape.name}"
            if key not in arrays:
                raise InvalidInputError(f"stored model_fit estimator lacks array {key!r}")
            table[shape.name] = arrays[key]
        spec = metadata.get("noise")
        predicted = metadata.get("predicted_rmse")
        return cls(
            family=str(metadata["model"]),
            angles_deg=np.asarray(metadata["angles_deg"], dtype=np.float64),
            view_deg=float(metadata["view_deg"]),
            sensitivity=float(metadata["sensitivity"]),
            ray_theta=arrays["ray_theta"],
            A=arrays["A"],
            bounds={name: tuple(pair) for name, pair in metadata["bounds"].items()},
            table=table,
            noise=None if spec is None else noise_from_spec(spec),
            weighting=str(metadata.get("weighting", "relative")),
            residual_tolerance=float(
                metadata.get("residual_tolerance", _DEFAULT_RELATIVE_TOLERANCE)
            ),
            absolute_tolerance=float(metadata.get("absolute_tolerance", 0.0)),
            max_iterations=int(metadata.get("max_iterations", _MAX_ITERATIONS)),
            predicted_rmse=None if predicted is None else float(predicted),
            summary=dict(metadata.get("summary", {})),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelFitEstimator):
            return NotImplemented
        mine, theirs = self.to_stored(), other.to_stored()
        return (
            mine[1] == theirs[1]
            and mine[0].keys() == theirs[0].keys()
            and all(np.array_equal(mine[0][key], theirs[0][key]) for key in mine[0])
        )

    __hash__ = None  # type: ignore[assignment]


# --------------------------------------------------------------------------------------
# The fitter: precomputed tables and the batched solver
# --------------------------------------------------------------------------------------


class _Fitter:
    """Precomputed arrays of a `ModelFitEstimator` and the batched fitting code."""

    def __init__(self, owner: ModelFitEstimator, kernel: _Kernel) -> None:
        self.kernel = kernel
        self.m = owner.illumination_count
        self.n = owner.angles_deg.size
        view = math.radians(owner.view_deg)
        if np.any(np.abs(owner.ray_theta) >= 0.5 * math.pi):
            raise InvalidInputError("every ray must arrive inside (-90, 90) degrees")
        sA = owner.sensitivity * owner.A  # v = s A rho(theta) (m, K)
        self.A_t = np.ascontiguousarray(sA.T)  # (K, m)
        self.a = sA.sum(axis=1)  # diffuse response (m,)
        if not np.any(self.a > 0):
            raise InvalidInputError("the rig gives no light: every pixel would be zero")
        self.ray_geometry = kernel.geometry(owner.ray_theta, view)
        self.family = get_family(kernel.family)
        self.grid_theta, self.view = np.deg2rad(owner.angles_deg), view
        names = kernel.names
        low = np.array([owner.bounds[name][0] for name in names])
        high = np.array([owner.bounds[name][1] for name in names])
        for position, shape in enumerate(kernel.shapes, start=2):
            if shape.log:
                if low[position] <= 0:
                    raise ParameterRangeError(
                        f"the fitting range of {shape.name!r} must be positive, "
                        f"got [{low[position]}, {high[position]}]"
                    )
                low[position], high[position] = math.log(low[position]), math.log(high[position])
        self.low, self.high = low, high
        self.bounds = dict(owner.bounds)
        self.fixed = low == high
        # seeding table of unit-lobe pixel vectors b_j = A g(q_j)
        q_table = np.stack(
            [_to_internal(owner.table[shape.name], shape) for shape in kernel.shapes]
        )  # (Q_s, J)
        q_table = np.clip(q_table, low[2:, None], high[2:, None])
        B = kernel.lobe(self.ray_geometry, q_table) @ self.A_t  # (J, m)
        keep = np.linalg.norm(B, axis=1) > 1e-12 * np.linalg.norm(self.a)
        if not np.any(keep):
            raise InvalidInputError(
                "no table entry of the shape parameters lights any ray: the specular lobe "
                "never reaches the rig's illuminations within the fitting range"
            )
        self.q_table, self.B_t = q_table[:, keep], np.ascontiguousarray(B[keep].T)  # (m, J)
        self.B2_t = self.B_t**2
        if owner.weighting not in WEIGHTINGS:
            raise UnknownNameError(
                f"unknown weighting {owner.weighting!r}; expected one of {list(WEIGHTINGS)}"
            )
        self.weights = WEIGHTINGS[owner.weighting]
        self.relative_test = owner.weighting == "relative"
        self.residual_tolerance = owner.residual_tolerance
        self.absolute_tolerance = owner.absolute_tolerance
        self.max_iterations = owner.max_iterations

    # -- forward model -----------------------------------------------------------------

    def model(self, x: FloatArray) -> FloatArray:
        """Pixel vectors (P, m) of internal parameters x (Q, P)."""
        b = self.kernel.lobe(self.ray_geometry, x[2:]) @ self.A_t
        return x[0][:, None] * self.a + x[1][:, None] * b

    def model_and_jacobian(
        self, x: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Pixel vectors and their first and second derivatives at internal parameters x.

        The model is v = c_d a + c_s A g(q) with x = (c_d, c_s, q) (Q, P).

        Returns
        -------
        model : (P, m) ndarray
        J : (Q, P, m) ndarray
            dv/dx: the columns a, A g and c_s A dg/dq.
        db : (Q_s, P, m) ndarray
            A dg/dq = d2v / dc_s dq (the other second derivatives in c are zero).
        d2b : (Q_s, Q_s, P, m) ndarray
            A d2g/dq2, so that d2v/dq2 = c_s d2b.
        """
        g, dg, d2g = self.kernel.lobe_derivatives(self.ray_geometry, x[2:])
        b = g @ self.A_t
        db = dg @ self.A_t
        J = np.empty((x.shape[0], x.shape[1], self.m))
        J[0] = self.a
        J[1] = b
        np.multiply(db, x[1][None, :, None], out=J[2:])
        return x[0][:, None] * self.a + x[1][:, None] * b, J, db, d2g @ self.A_t

    def brdf(self, params: Mapping[str, FloatArray], out: np.ndarray | None = None) -> np.ndarray:
        """Luminance factor (P, n) on the grid of natural parameters (P,) by name.

        The family's own evaluator (`models.reflectance.ReflectanceFamily.kernel`, on
        parameters the bounds have validated), so the BRDF returned is the family's by
        definition; computed in cache-sized blocks into ``out`` (float32 or float64).
        """
        P = next(iter(params.values())).shape[0]
        if out is None:
            out = np.empty((P, self.n))
        for start in range(0, P, _BLOCK):
            block = slice(start, start + _BLOCK)
            out[block] = self.family.kernel(
                self.grid_theta, self.view, **{k: v[block, None] for k, v in params.items()}
            )
        return out

    # -- estimation --------------------------------------------------------------------

    def estimate(self, v: ArrayLike, saturation: float | None) -> ModelFitResult:
        """`ModelFitEstimator.estimate`: v (..., m) -> parameters, BRDF (..., n), flags."""
        pixels, saturation = self.check_pixels(v, saturation)
        flat = pixels.reshape(-1, self.m)
        x, residual, converged, _ = self.fit_pixels(flat, saturation)
        return self.result(pixels, x, residual, converged)

    def check_pixels(
        self, v: ArrayLike, saturation: float | None
    ) -> tuple[np.ndarray, float | None]:
        """Pixel vectors (..., m) as an array (its dtype kept) and the saturation level,
        checked: real, finite, m values on the last axis."""
        pixels = pixel_vectors(v, self.m)  # float32 in, float32 out
        if saturation is not None:
            saturation = number(saturation, "saturation")
        return pixels, saturation

    def fit_pixels(
        self, flat: np.ndarray, saturation: float | None
    ) -> tuple[FloatArray, FloatArray, np.ndarray, FloatArray]:
        """Fit checked pixel vectors (P, m) chunk by chunk: internal parameters x (Q, P),
        RMS residual (P,), converged (P,) and the weighted squared residual (P,)."""
        count = flat.shape[0]
        x = np.empty((len(self.kernel.names), count))
        residual = np.empty(count)
        converged = np.empty(count, dtype=bool)
        cost = np.empty(count)
        for start in range(0, count, _CHUNK):
            stop = min(start + _CHUNK, count)
            chunk = np.asarray(flat[start:stop], dtype=np.float64)
            x[:, start:stop], residual[start:stop], converged[start:stop], cost[start:stop] = (
                self._fit(chunk)
            )
            if saturation is not None:
                converged[start:stop] &= ~np.any(chunk >= saturation, axis=1)
        return x, residual, converged, cost

    def result(
        self, pixels: np.ndarray, x: FloatArray, residual: FloatArray, converged: np.ndarray
    ) -> ModelFitResult:
        """The `ModelFitResult` of fitted pixels (..., m): natural parameters, the BRDF on
        the grid, and NaN (not converged) for pixels without signal."""
        out_dtype = np.float32 if pixels.dtype == np.float32 else np.float64
        batch = pixels.shape[:-1]
        flat = pixels.reshape(-1, self.m)
        count = flat.shape[0]
        parameters = self._to_natural(x)
        brdf = self.brdf(parameters, out=np.empty((count, self.n), dtype=out_dtype))
        no_signal = ~np.any(flat > 0, axis=1)
        if np.any(no_signal):
            for values in parameters.values():
                values[no_signal] = np.nan
            brdf[no_signal] = np.nan
            residual[no_signal] = np.nan
            converged[no_signal] = False
        return ModelFitResult(
            parameters={name: values.reshape(batch) for name, values in parameters.items()},
            brdf=brdf.reshape((*batch, self.n)),
            residual=residual.reshape(batch),
            converged=converged.reshape(batch),
        )

    def _to_natural(self, x: FloatArray) -> dict[str, FloatArray]:
        """Natural parameters (P,) by name from internal ones x (Q, P), inside the bounds."""
        natural = {}
        for position, name in enumerate(self.kernel.names):
            values = x[position]
            if position >= 2 and self.kernel.shapes[position - 2].log:
                values = np.exp(values)
            # exp(log(bound)) may miss the bound by an ulp: clip to the bounds themselves
            low, high = self.bounds[name]
            natural[name] = np.clip(values, low, high)
        return natural

    def _fit(self, v: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray, FloatArray]:
        """Fit one chunk: v (P, m) -> x (Q, P), RMS residual (P,), converged (P,) and the
        weighted squared residual (P,)."""
        w = self.weights(v)
        Q, P = len(self.kernel.names), v.shape[0]
        x = np.empty((Q, P))
        weighted_cost = np.empty(P)
        converged = np.empty(P, dtype=bool)
        first = min(_FIRST_PASS_ITERATIONS, self.max_iterations)
        # most pixels converge in a few iterations: fit them in cache-sized blocks, then
        # the few slow ones of the whole chunk together (the per-iteration overhead of a
        # block is then not paid again and again for a handful of pixels)
        second_pixels, second_seeds = [], []
        for start in range(0, P, _BLOCK):
            block = slice(start, start + _BLOCK)
            wb = w[block]
            seeds, alternative, x_alternative = self._seed_block(v[block], wb * wb)
            x[:, block], weighted_cost[block], converged[block] = self._levenberg_marquardt(
                v[block], wb, seeds, first
            )
            second_pixels.append(alternative + start)
            second_seeds.append(x_alternative)
        slow = np.flatnonzero(~converged)
        if slow.size and self.max_iterations > first:
            x[:, slow], weighted_cost[slow], converged[slow] = self._levenberg_marquardt(
                v[slow], w[slow], x[:, slow], self.max_iterations - first
            )
        others = np.concatenate(second_pixels)
        if others.size:
            x_other, cost_other, converged_other = self._levenberg_marquardt(
                v[others], w[others], np.concatenate(second_seeds, axis=1), self.max_iterations
            )
            better = cost_other < weighted_cost[others]
            won = others[better]
            x[:, won] = x_other[:, better]
            weighted_cost[won] = cost_other[better]
            converged[won] = converged_other[better]
        r = v - self.model(x)
        residual = np.sqrt(np.einsum("pm,pm->p", r, r) / self.m)
        if self.relative_test:
            # the weighted residual is relative: compare it with the relative noise
            consistent = np.sqrt(weighted_cost / self.m) <= self.residual_tolerance
        else:
            rms_v = np.sqrt(np.einsum("pm,pm->p", v, v) / self.m)
            consistent = residual <= self.residual_tolerance * rms_v + self.absolute_tolerance
        return x, residual, converged & consistent, weighted_cost

    def _seed_block(
        self, v: FloatArray, w2: FloatArray
    ) -> tuple[FloatArray, np.ndarray, FloatArray]:
        """Seeds (Q, P) for pixels v (P, m) with squared weights w2 (P, m), and the second
        seeds (Q, S) of the S pixels (indices (S,)) that `_second_start` picks.

        Variable projection over the table: for every pixel and table entry j the
        amplitudes (c_d, c_s) minimising |W (v - c_d a - c_s b_j)|^2 in closed form (the
        interior minimum made feasible by two projected coordinate steps: exact when the
        minimum is interior, close to it when a bound is active) give the entry's
        residual; the best entry wins, and its amplitudes are then solved exactly under
        the bounds. With one shape parameter the minimum of the parabola through the best
        entry and its neighbours refines the seed when that lowers the residual.
        """
        a = self.a
        wa = w2 * a  # (P, m)
        G11 = np.einsum("pm,m->p", wa, a)  # (P,)
        G12 = wa @ self.B_t  # (P, J)
        G22 = w2 @ self.B2_t  # (P, J)
        h1 = np.einsum("pm,pm->p", wa, v)
        wv = w2 * v
        h2 = wv @ self.B_t
        lo1, lo2 = self.low[0], self.low[1]
        hi1, hi2 = self.high[0], self.high[1]
        G11c, h1c = G11[:, None], h1[:, None]
        det = G11c * G22 - G12 * G12
        safe_det = np.where(det > 1e-12 * G11c * G22, det, np.inf)
        c2 = np.clip((G11c * h2 - G12 * h1c) / safe_det, lo2, hi2)
        c1 = np.clip((h1c - G12 * c2) / np.maximum(G11c, 1e-300), lo1, hi1)
        c2 = np.clip((h2 - G12 * c1) / np.maximum(G22, 1e-300), lo2, hi2)
        best = quadratic(c1, c2, G11c, G12, G22, h1c, h2)  # |W(v - model)|^2 - |W v|^2
        j = np.argmin(best, axis=1)
        rows = np.arange(v.shape[0])
        x = np.empty((len(self.kernel.names), v.shape[0]))
        x[0], x[1] = box_least_squares(
            G11, G12[rows, j], G22[rows, j], h1, h2[rows, j], self.low, self.high
        )
        x[2:] = self.q_table[:, j]
        J = self.q_table.shape[1]
        if self.q_table.shape[0] != 1 or J < 3 or v.shape[0] == 0:
            return x, np.empty(0, dtype=np.intp), np.empty((x.shape[0], 0))
        alternative, x_alternative = self._second_start(best, j, G11, G12, G22, h1, h2, w2 * v * v)
        # parabolic refinement along the (sorted) one-dimensional table
        q = self.q_table[0]
        middle = np.clip(j, 1, J - 2)
        q0, q1, q2 = q[middle - 1], q[middle], q[middle + 1]
        f0, f1, f2 = best[rows, middle - 1], best[rows, middle], best[rows, middle + 1]
        slope01 = (f1 - f0) / (q1 - q0)
        curvature = ((f2 - f1) / (q2 - q1) - slope01) / (q2 - q0)
        convex = curvature > 0
        vertex = 0.5 * (q0 + q1) - slope01 / (2.0 * np.where(convex, curvature, 1.0))
        refined = np.where(convex, np.clip(vertex, q0, q2), x[2])
        b = self.kernel.lobe(self.ray_geometry, refined[None]) @ self.A_t  # (P, m)
        G12_r = np.einsum("pm,pm->p", wa, b)
        G22_r = np.einsum("pm,pm->p", w2 * b, b)
        h2_r = np.einsum("pm,pm->p", wv, b)
        c1_r, c2_r = box_least_squares(G11, G12_r, G22_r, h1, h2_r, self.low, self.high)
        before = quadratic(x[0], x[1], G11, G12[rows, j], G22[rows, j], h1, h2[rows, j])
        better = quadratic(c1_r, c2_r, G11, G12_r, G22_r, h1, h2_r) < before
        x[0] = np.where(better, c1_r, x[0])
        x[1] = np.where(better, c2_r, x[1])
        x[2] = np.where(better, refined, x[2])
        return x, alternative, x_alternative

    def _second_start(
        self,
        best: FloatArray,
        j: np.ndarray,
        G11: FloatArray,
        G12: FloatArray,
        G22: FloatArray,
        h1: FloatArray,
        h2: FloatArray,
        wvv: FloatArray,
    ) -> tuple[np.ndarray, FloatArray]:
        """Second seeds for pixels whose table residual has another local minimum.

        When a sharp lobe falls between illuminations, the residual over the lobe width
        can have two valleys of similar depth; a pixel whose second-deepest local minimum
        along the one-dimensional table is within `_SECOND_START_RATIO` of its deepest is
        also fitted from there (the better fit wins). Returns the pixel indices and their
        seeds (Q, count).
        """
        rows = np.arange(best.shape[0])
        cost = best + wvv.sum(axis=1)[:, None]  # the weighted squared residual itself
        minimum = np.ones(cost.shape, dtype=bool)
        minimum[:, 1:] &= cost[:, 1:] <= cost[:, :-1]
        minimum[:, :-1] &= cost[:, :-1] <= cost[:, 1:]
        minimum[rows, j] = False
        # the neighbours of the deepest minimum belong to its valley
        minimum[rows, np.maximum(j - 1, 0)] = False
        minimum[rows, np.minimum(j + 1, cost.shape[1] - 1)] = False
        other = np.where(minimum, cost, np.inf)
        k = np.argmin(other, axis=1)
        pick = np.flatnonzero(other[rows, k] <= _SECOND_START_RATIO * cost[rows, j])
        x = np.empty((len(self.kernel.names), pick.size))
        kp = k[pick]
        x[0], x[1] = box_least_squares(
            G11[pick], G12[pick, kp], G22[pick, kp], h1[pick], h2[pick, kp], self.low, self.high
        )
        x[2:] = self.q_table[:, kp]
        return pick, x

    def _weighted(
        self, x: FloatArray, v: FloatArray, w: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The weighted least-squares problem at internal parameters x (Q, P).

        Returns the residual r = W (v - model) (P, m), its model Jacobian W dv/dx
        (Q, P, m), the cost |r|^2 (P,) and the second-order term of the Hessian
        S = -sum_i r_i W_i d2v_i/dx2 (Q, Q, P), so that the Hessian of cost / 2 is
        J^t J + S.
        """
        model, J, db, d2b = self.model_and_jacobian(x)
        r = w * (v - model)
        J *= w
        rw = r * w
        Q = x.shape[0]
        S = np.zeros((Q, Q, x.shape[1]))
        for q in range(2, Q):
            S[1, q] = S[q, 1] = -np.einsum("pm,pm->p", db[q - 2], rw)
            for t in range(q, Q):
                S[q, t] = S[t, q] = -x[1] * np.einsum("pm,pm->p", d2b[q - 2, t - 2], rw)
        return r, J, np.einsum("pm,pm->p", r, r), S

    def _levenberg_marquardt(
        self, v: FloatArray, w: FloatArray, x: FloatArray, max_iterations: int
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """`models.least_squares.damped_newton` on r = W (v - model) within the bounds."""
        return damped_newton(
            self._weighted, v, w, x, self.low, self.high, self.fixed, max_iterations
        )


# --------------------------------------------------------------------------------------
# Model selection ("auto"): every listed family fitted, the best per pixel kept
# --------------------------------------------------------------------------------------

AUTO = "auto"
"""The family name that asks `train_model_fit` for model selection over several families."""


def _weighted_noise_variance(estimator: ModelFitEstimator) -> float | None:
    """Variance of one weighted residual under the estimator's noise model, or None.

    With relative weighting the weighted residual is relative, so relative noise r gives
    r^2; with absolute weighting sigma gives sigma^2 and a covariance its mean diagonal.
    Any other pairing (or no noise model) leaves the variance unknown.
    """
    spec = _noise_spec(estimator.noise) or {}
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
class ModelSelectionEstimator:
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

    def __post_init__(self) -> None:
        estimators = tuple(self.estimators)
        if not estimators or not all(isinstance(e, ModelFitEstimator) for e in estimators):
            raise InvalidInputError("model selection needs at least one ModelFitEstimator")
        families = [e.family for e in estimators]
        if len(set(families)) != len(families):
            raise InvalidInputError(f"model selection needs distinct families, got {families}")
        first = estimators[0]
        for other in estimators[1:]:
            same = (
                np.array_equal(other.angles_deg, first.angles_deg)
                and other.view_deg == first.view_deg
                and other.sensitivity == first.sensitivity
                and np.array_equal(other.A, first.A)
                and np.array_equal(other.ray_theta, first.ray_theta)
            )
            if not same:
                raise InvalidInputError(
                    f"the {other.family} and {first.family} estimators are for different rigs "
                    "or grids; model selection needs one rig"
                )
        object.__setattr__(self, "estimators", estimators)
        object.__setattr__(self, "summary", dict(self.summary))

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
        families = np.array(self.families)
        for row, (fitter, (x, rms, ok, _)) in enumerate(zip(fitters, fits, strict=True)):
            chosen = np.flatnonzero(choice == row)
            if chosen.size == 0:
                continue
            natural = fitter._to_natural(x[:, chosen])
            for name, values in natural.items():
                parameters[name][chosen] = values
            brdf[chosen] = fitter.brdf(natural, out=np.empty((chosen.size, fitter.n), out_dtype))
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
        return ModelFitResult(
            parameters={name: values.reshape(batch) for name, values in parameters.items()},
            brdf=brdf.reshape((*batch, fitters[0].n)),
            residual=residual.reshape(batch),
            converged=converged.reshape(batch),
            family=family.reshape(batch),
        )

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
        metadata = {
            "kind": "model_fit",
            "method": self.method,
            "model": AUTO,
            "families": list(self.families),
            "angles_deg": [float(angle) for angle in self.angles_deg],
            "view_deg": self.view_deg,
            "illumination_count": self.illumination_count,
            "noise": _noise_spec(self.noise),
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
            estimators.append(ModelFitEstimator.from_stored(parts, components[family]))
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
) -> ModelFitEstimator | ModelSelectionEstimator:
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
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> auto = train_model_fit('auto', rig, grid, 45.0, families=['ward'], predict=False)
    >>> type(model_fit_from_stored(*auto.to_stored())).__name__
    'ModelSelectionEstimator'
    """
    if metadata.get("model") == AUTO:
        return ModelSelectionEstimator.from_stored(arrays, metadata)
    return ModelFitEstimator.from_stored(arrays, metadata)


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------


def train_model_fit(
    family: str | ReflectanceFamily,
    illuminations: Sequence[Any],
    grid: AngleGrid | Mapping[str, float] | Sequence[float],
    view_deg: float,
    sensitivity: float = 1.0,
    parameters: Mapping[str, Sequence[float]] | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    *,
    weighting: str | None = None,
    residual_tolerance: float | None = None,
    max_iterations: int | None = None,
    predict: bool = True,
    families: Sequence[str] | None = None,
) -> ModelFitEstimator | ModelSelectionEstimator:
    """Train a model-constrained estimator for a rig and a reflectance family.

    Parameters
    ----------
    family : str or ReflectanceFamily
        The family to fit, one of `MODEL_FIT_FAMILIES`; or ``"auto"``: model selection
        per pixel over `families` (`train_model_selection`, whose parameters then apply).
    illuminations : sequence of illuminations
        The rig's m illuminations (`models.lights` values); their exact rays
        (`models.lights.ray_matrix`) are the forward model.
    grid : AngleGrid or grid spec
        The grid of the returned BRDFs (and of measured distributions).
    view_deg : float
        Camera angle in degrees, inside (-90, 90).
    sensitivity : float, optional
        Camera total sensitivity s (> 0).
    parameters : mapping of str to sequence of float, optional
        Parameter values like docs/http.md, 'Sample sets' (``{"rho_d": [...], ...}``): the range
        (min..max) of each list bounds the fit, and the shape parameters' values join the
        seeding table. A parameter left out is fitted over the family's valid range
        (`models.reflectance`), except that a lobe width (Ward's alpha, Cook-Torrance's
        m) starts at 0.02 rather than 1e-3: Ward's rho_d and rho_s in [0, 1], alpha in
        [0.02, 1].
    noise : NoiseModel or noise spec, optional
        The camera noise; it calibrates the residual test that flags pixels inconsistent
        with the model, and the simulated pixels of the predicted RMSE.
    weighting : {"relative", "absolute"}, optional
        Residual weighting (see `ModelFitEstimator`). Default: "absolute" for absolute or
        covariance noise, "relative" otherwise (relative noise, or none given).
    residual_tolerance : float, optional
        Relative RMS residual above which a pixel is flagged as inconsistent with the
        model. Default: 4 times the relative noise, or 2 % with no noise model; with
        absolute weighting 0.5 % of rms(v) plus 4 noise standard deviations.
    max_iterations : int, optional
        Iteration limit of the fit; default 200 for Ward, 300 for Cook-Torrance.
    predict : bool, optional
        Measure ``predicted_rmse`` by fitting simulated noisy pixels of (at most 2000 of)
        the training parameter combinations with a fixed seed.

    families : sequence of str, optional
        With ``family="auto"`` only: the families to select from (default: all of
        `MODEL_FIT_FAMILIES`).

    Returns
    -------
    ModelFitEstimator
        Or a `ModelSelectionEstimator` for ``"auto"``.

    Raises
    ------
    UnknownNameError
        For a family that cannot be fitted or an unknown parameter name.
    ParameterRangeError
        For parameter values outside the family's valid range.
    InvalidInputError
        For an empty rig, a bad view angle or sensitivity, or bad tolerances.

    Examples
    --------
    Fit Ward's model to the pixel vector of a Ward surface under the patent's rig:

    >>> from models.lights import SourceArray
    >>> from models.system import simulate_exact
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> fit = train_model_fit("ward", rig, {"start": 0, "stop": 89, "step": 1}, 45.0,
    ...                       predict=False)
    >>> v = simulate_exact("ward", {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.15}, rig, 45.0)
    >>> result = fit.estimate(v)
    >>> {k: round(float(x), 6) for k, x in result.parameters.items()}
    {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.15}
    >>> result.brdf.shape, bool(result.converged)
    ((90,), True)
    """
    if isinstance(family, str) and family == AUTO:
        return train_model_selection(
            illuminations, grid, view_deg, sensitivity, parameters, noise,  # type: ignore[arg-type]
            families=families, weighting=weighting, residual_tolerance=residual_tolerance,
            max_iterations=max_iterations, predict=predict,
        )  # fmt: skip
    if families is not None:
        raise InvalidInputError(
            f'families applies to model selection (family "auto") only, not to {family!r}'
        )
    resolved, kernel = _kernel_for(family)
    angle_grid = grid if isinstance(grid, AngleGrid) else AngleGrid.from_spec(grid)
    if isinstance(noise, Mapping):
        noise = noise_from_spec(noise)
    elif noise is not None and not isinstance(noise, NoiseModel):
        raise InvalidInputError(
            f"noise must be a NoiseModel, a noise spec mapping or None, got {type(noise).__name__}"
        )
    noise_model = noise
    values = _parameter_values(resolved, kernel, parameters)
    bounds = {name: (float(np.min(vals)), float(np.max(vals))) for name, vals in values.items()}
    theta, A = ray_matrix(illuminations, angle_grid)
    m = A.shape[0]

    spec = _noise_spec(noise_model)
    if weighting is None:
        weighting = "absolute" if spec and ("sigma" in spec or "covariance" in spec) else "relative"
    relative, absolute = _tolerances(spec, m, weighting)
    # the estimator's constructor checks the weighting, the tolerances and the limit

    table = _shape_table(kernel, values, bounds)
    summary = {
        "model": resolved.name,
        "illumination_count": m,
        "ray_count": int(theta.size),
        "table_size": int(next(iter(table.values())).size),
        "bounds": {name: [low, high] for name, (low, high) in bounds.items()},
        "seeding": "variable projection over the shape-parameter table",
        "solver": "batched bounded damped Newton (Levenberg-Marquardt) with analytic "
        "derivatives of the ray-exact model",
        "weighting": weighting,
    }
    estimator = ModelFitEstimator(
        family=resolved.name,
        angles_deg=angle_grid.degrees,
        view_deg=view_deg,
        sensitivity=sensitivity,
        ray_theta=theta,
        A=A,
        bounds=bounds,
        table=table,
        noise=noise_model,
        weighting=weighting,
        residual_tolerance=relative if residual_tolerance is None else residual_tolerance,
        absolute_tolerance=absolute,
        max_iterations=kernel.max_iterations if max_iterations is None else max_iterations,
        summary=summary,
    )
    if not predict:
        return estimator
    predicted, checked = _measure_rmse(estimator, resolved, values, noise_model)
    return dataclasses.replace(
        estimator,
        predicted_rmse=predicted,
        summary={**summary, "predicted_rmse_samples": checked},
    )


def train_model_selection(
    illuminations: Sequence[Any],
    grid: AngleGrid | Mapping[str, float] | Sequence[float],
    view_deg: float,
    sensitivity: float = 1.0,
    parameters: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    *,
    families: Sequence[str] | None = None,
    weighting: str | None = None,
    residual_tolerance: float | None = None,
    max_iterations: int | None = None,
    predict: bool = True,
) -> ModelSelectionEstimator:
    """Train model selection per pixel (``model: "auto"``) over several families.

    Each family gets a `ModelFitEstimator` trained as `train_model_fit` trains it; see
    `ModelSelectionEstimator` for the criterion that picks a family per pixel.

    Parameters
    ----------
    illuminations, grid, view_deg, sensitivity, noise
        As `train_model_fit`.
    parameters : mapping of str to mapping, optional
        Per family (by name) its parameter values as `train_model_fit` takes them; a
        family left out is fitted over its default range.
    families : sequence of str, optional
        The families, distinct, each in `MODEL_FIT_FAMILIES`; default: all of them.
    weighting, residual_tolerance, max_iterations
        As `train_model_fit`, for every family (the iteration limit defaults per family).
    predict : bool, optional
        Measure ``predicted_rmse`` on simulated noisy pixels of every family's training
        combinations (at most 2000 in all, split between the families), fitted by
        selection; the summary also gives how often the pixels' own family was chosen.

    Returns
    -------
    ModelSelectionEstimator

    Raises
    ------
    UnknownNameError
        For a family that cannot be fitted, or parameters for a family not listed.
    InvalidInputError
        For an empty or repeated list of families; as `train_model_fit` otherwise.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> from models.system import simulate_exact
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10.0) for c in range(15, 80, 10)]
    >>> grid = {'start': 0, 'stop': 89, 'step': 1}
    >>> auto = train_model_selection(rig, grid, 45.0, noise={'relative': 0.01}, predict=False)
    >>> auto.families
    ('ward', 'cook_torrance', 'ggx')
    >>> v = simulate_exact('ggx', {'rho_d': 0.3, 'rho_s': 0.5, 'alpha': 0.2, 'f0': 0.3}, rig, 45.0)
    >>> result = auto.estimate(v)
    >>> str(result.family), round(float(result.parameters['alpha']), 6)
    ('ggx', 0.2)
    >>> bool(np.isnan(result.parameters['m']))  # not a GGX parameter
    True
    """
    names = MODEL_FIT_FAMILIES if families is None else tuple(families)
    if isinstance(families, str) or not names:
        raise InvalidInputError(
            f"families must be a non-empty list of family names (some of "
            f"{', '.join(MODEL_FIT_FAMILIES)}), got {families!r}"
        )
    for name in names:
        _kernel_for(name)
    if len(set(names)) != len(names):
        raise InvalidInputError(f"families must be distinct, got {list(names)}")
    given = dict(parameters or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise UnknownNameError(
            f"parameters for {unknown}, which are not among the families {list(names)}"
        )
    if isinstance(noise, Mapping):
        noise = noise_from_spec(noise)
    components = tuple(
        train_model_fit(
            name,
            illuminations,
            grid,
            view_deg,
            sensitivity,
            given.get(name),
            noise,
            weighting=weighting,
            residual_tolerance=residual_tolerance,
            max_iterations=max_iterations,
            predict=False,
        )
        for name in names
    )
    summary = {
        "model": AUTO,
        "families": list(names),
        "criterion": "BIC-like: C / sigma^2 + k ln m with the noise model's residual "
        "variance, else m ln(C / m) + k ln m (C the weighted squared residual, k the "
        "family's parameter count, m the illuminations)",
        "components": {e.family: dict(e.summary) for e in components},  # type: ignore[union-attr]
    }
    estimator = ModelSelectionEstimator(components, summary=summary)  # type: ignore[arg-type]
    if not predict:
        return estimator
    predicted, checked, own = _measure_selection_rmse(estimator, given)
    return dataclasses.replace(
        estimator,
        predicted_rmse=predicted,
        summary={**summary, "predicted_rmse_samples": checked, "own_family_chosen": own},
    )


def _measure_selection_rmse(
    estimator: ModelSelectionEstimator, given: Mapping[str, Mapping[str, Sequence[float]]]
) -> tuple[float, int, float]:
    """RMSE of selected BRDFs on simulated noisy pixels of every family's training
    combinations, their count, and the fraction fitted with their own family."""
    rng = np.random.default_rng(_PREDICTION_SEED)
    per_family = max(_PREDICTION_SAMPLES // len(estimator.estimators), 1)
    pixels, truths, labels = [], [], []
    for component in estimator.estimators:
        fitter = component._fitter
        family = get_family(component.family)
        values = _parameter_values(family, fitter.kernel, given.get(component.family))
        combos = parameter_combinations(family, {k: list(v) for k, v in values.items()})
        count = next(iter(combos.values())).size
        if count > per_family:
            pick = np.sort(rng.choice(count, per_family, replace=False))
            combos = {name: vals[pick] for name, vals in combos.items()}
        v = fitter.model(_internal_from_natural(fitter.kernel, combos))
        if component.noise is not None:
            v = component.noise.sample(v, rng)
        pixels.append(v)
        truths.append(
            family.evaluate(
                np.deg2rad(component.angles_deg), math.radians(component.view_deg), **combos
            )
        )
        labels += [component.family] * v.shape[0]
    result = estimator.estimate(np.concatenate(pixels))
    truth = np.concatenate(truths)
    valid = np.all(np.isfinite(result.brdf), axis=1)
    own = float(np.mean(result.family == np.array(labels)))
    if not np.any(valid):
        return float("nan"), truth.shape[0], own
    rmse = float(np.sqrt(np.mean((result.brdf[valid] - truth[valid]) ** 2)))
    return rmse, truth.shape[0], own


def _parameter_values(
    family: ReflectanceFamily,
    kernel: _Kernel,
    parameters: Mapping[str, Sequence[float]] | None,
) -> dict[str, FloatArray]:
    """Per-parameter value lists (N_p,): the given ones (validated) or the default range.

    The default range is the family's valid range (`models.reflectance.Parameter`), with
    the low end of a shape parameter raised to its ``default_low`` where it has one.
    """
    names = [parameter.name for parameter in family.parameters]
    given = dict(parameters or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise UnknownNameError(
            f"unknown parameters {unknown} for {family.name!r}; expected some of {names}"
        )
    default_low = {shape.name: shape.default_low for shape in kernel.shapes}
    values = {}
    for parameter in family.parameters:
        name = parameter.name
        if name in given:
            array = finite_array(given[name], f"the values of {name!r}").reshape(-1)
            if array.size == 0:
                raise InvalidInputError(f"the values of {name!r} must not be empty")
        else:
            low = default_low.get(name)
            array = np.array([parameter.low if low is None else low, parameter.high])
        values[name] = array
    # the family checks its own valid ranges (and names) on the extremes
    family.validate({name: np.array([array.min(), array.max()]) for name, array in values.items()})
    return values


def _shape_table(
    kernel: _Kernel, values: Mapping[str, FloatArray], bounds: Mapping[str, tuple[float, float]]
) -> dict[str, FloatArray]:
    """All combinations of dense per-shape-parameter grids (plus the given values)."""
    axes = []
    for shape in kernel.shapes:
        low, high = bounds[shape.name]
        if shape.log:
            span = math.log(high / low)
            count = min(max(math.ceil(span / shape.step) + 1, 2), shape.max_count)
            dense = np.exp(np.linspace(math.log(low), math.log(high), count))
        else:
            count = min(max(math.ceil((high - low) / shape.step) + 1, 2), shape.max_count)
            dense = np.linspace(low, high, count)
        dense[0], dense[-1] = low, high  # exactly the bounds, not exp(log(bound))
        merged = np.unique(np.concatenate([dense, values[shape.name]]))
        # values a rounding apart are one entry (equal entries would make the seeding's
        # parabola degenerate)
        distinct = np.diff(merged) > 1e-9 * np.maximum(np.abs(merged[1:]), 1e-300)
        axes.append(merged[np.concatenate([[True], distinct])])
    mesh = np.meshgrid(*axes, indexing="ij")
    size = mesh[0].size
    if size > _MAX_TABLE_ENTRIES:
        raise InvalidInputError(
            f"the shape-parameter table would have {size} entries; at most "
            f"{_MAX_TABLE_ENTRIES} are supported (give fewer shape-parameter values)"
        )
    return {shape.name: axis.reshape(-1) for shape, axis in zip(kernel.shapes, mesh, strict=True)}


def _measure_rmse(
    estimator: ModelFitEstimator,
    family: ReflectanceFamily,
    values: Mapping[str, FloatArray],
    noise: NoiseModel | None,
) -> tuple[float, int]:
    """RMSE of fitted BRDFs on simulated (noisy) pixels of the training combinations."""
    combos = parameter_combinations(family, {name: list(vals) for name, vals in values.items()})
    count = next(iter(combos.values())).size
    rng = np.random.default_rng(_PREDICTION_SEED)
    if count > _PREDICTION_SAMPLES:
        pick = np.sort(rng.choice(count, _PREDICTION_SAMPLES, replace=False))
        combos = {name: vals[pick] for name, vals in combos.items()}
        count = _PREDICTION_SAMPLES
    fitter = estimator._fitter
    x = _internal_from_natural(fitter.kernel, combos)
    v = fitter.model(x)
    if noise is not None:
        v = noise.sample(v, rng)
    truth = family.evaluate(
        np.deg2rad(estimator.angles_deg), math.radians(estimator.view_deg), **combos
    )
    fitted = estimator.estimate(v).brdf
    valid = np.all(np.isfinite(fitted), axis=1)
    if not np.any(valid):
        return float("nan"), count
    return float(np.sqrt(np.mean((fitted[valid] - truth[valid]) ** 2))), count


# --------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------


def _to_internal(values: ArrayLike, shape: _Shape) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    return np.log(array) if shape.log else array


def _internal_from_natural(kernel: _Kernel, params: Mapping[str, ArrayLike]) -> FloatArray:
    """Internal parameter matrix (Q, P) from natural parameter arrays (P,)."""
    rows = [np.asarray(params[name]) for name in kernel.names[:2]]
    rows += [_to_internal(params[shape.name], shape) for shape in kernel.shapes]
    return np.stack([np.asarray(row, dtype=np.float64).reshape(-1) for row in rows])


def _noise_spec(noise: NoiseModel | None) -> dict[str, Any] | None:
    if noise is None:
        return None
    spec = noise.to_spec()
    return None if spec is None else dict(spec)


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
