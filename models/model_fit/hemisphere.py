"""The model fit on hemisphere rigs: a family's parameters and the normal, per pixel.

On a hemisphere rig (docs/method.md, Hemisphere rigs) a pixel sees the reflectance field
``f(w) = rho(w; c, n) max(0, n . w)`` through its rig's exact rays
(`models.domain.ray_matrix`: directions w_k, irradiances A (m, K)):

    v_i = s sum_k A_ik (c_d + c_s g(w_k; n, c, q)) max(0, n . w_k),

with the family's lobe g (`models.reflectance.Lobe`, evaluated on 3-D rays through its
``directional_geometry``). The unknowns per pixel are the in-plane fit's (c_d, c_s, q)
plus the normal, in the coordinates ``(n_x / n_z, n_y / n_z)`` (smooth everywhere above
the horizon; each bounded by tan(max_tilt_deg)). The fit is the in-plane one
(`models.model_fit.fitter`): the same block loop, damped Newton and residual test; what
differs is the forward model (per-pixel geometry, the normal's two Jacobian columns by
forward differences, Gauss-Newton in them) and the seeds: variable projection over the
shape table at two candidate normals per pixel (Lambertian photometric stereo on the
mean directions of the lights that light the pixel, and the half vector of the light
that lights it most relative to its irradiance, as `models.field_maps.ward_fit`
starts), the better kept (the other a second start where it is close).

Outputs: the fitted field on the rig's directions, the normal, ``albedo`` (the diffuse
``rho_d``: the lobe's energy is not counted, unlike the moment's albedo of
`models.field_maps.normals_albedo`) and, asked for, OpenLIME's ``kd, ks, gloss``
(`models.reflectance.hemisphere.ward_to_rti` of Ward's own parameters; for the other
families `models.field_maps.ward_maps` of the fitted field).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix, non_negative, positive, positive_int
from models.directions import DirectionSet
from models.errors import InvalidInputError, ParameterRangeError, ShapeError
from models.estimators.kinds import Estimation
from models.least_squares import box_least_squares, quadratic
from models.model_fit.fitter import (
    _BLOCK,
    _SECOND_START_RATIO,
    ModelFitResult,
    _Fitter,
    table_costs,
)
from models.model_fit.kernels import FloatArray, _Kernel, _kernel_for
from models.model_fit.memo import FitMemo
from models.model_fit.pixel_maps import FitPixelMaps
from models.model_fit.rays import _Rays
from models.model_fit.stored import same_stored, stored_fields, stored_parts
from models.noise import NoiseModel
from models.reflectance import get_family
from models.reflectance.geometry import unit_vectors
from models.reflectance.hemisphere import OPENLIME_ALPHA_LIMITS, ward_to_rti

__all__ = ["WARD_MAPS", "HemisphereFitEstimator"]

WARD_MAPS = ("kd", "ks", "gloss")
"""The OpenLIME Ward maps a hemisphere fit gives when asked (``include``)."""

DEFAULT_MAX_TILT_DEG = 80.0
"""Default bound of the normal's tilt: each tangent coordinate within tan(80 deg)."""

_NORMAL_STEP = 1e-5
"""Central-difference step of the normal's two coordinates (tangents of tilt)."""

_LIT_FRACTION = 0.02
"""The seed's photometric stereo takes the lights whose value is above this fraction of
the pixel's brightest."""

_SEED_VALUES = 1 << 21
"""Table entries times pixels times rays per seeding sub-block (~16 MB per array)."""


def _normals(gx: FloatArray, gy: FloatArray) -> FloatArray:
    """Unit normals (P, 3) of the coordinates (n_x / n_z, n_y / n_z)."""
    n = np.stack([gx, gy, np.ones_like(gx)], axis=-1)
    n /= np.sqrt(1.0 + gx * gx + gy * gy)[:, None]
    return n


class _HemisphereFitter(_Fitter):
    """`_Fitter` with the normal among the unknowns: x = (c_d, c_s, q, g_x, g_y)."""

    def __init__(self, owner: HemisphereFitEstimator, kernel: _Kernel) -> None:
        self.kernel = kernel
        self.m = owner.illumination_count
        self.n = owner.directions.shape[0]
        sA = owner.sensitivity * owner.A  # v = s A f(w) (m, K)
        self.rays = _Rays(owner.ray_w, sA, owner.camera)
        self.domain_rays = _Rays(owner.directions, None, owner.camera)  # the field's
        irradiance = sA.sum(axis=1)
        if not np.any(irradiance > 0):
            raise InvalidInputError("the rig gives no light: every pixel would be zero")
        self.ray_w, self.camera, self.directions = owner.ray_w, owner.camera, owner.directions
        self.family = get_family(kernel.family)
        lobe = self.family.lobe
        assert lobe is not None  # every fitted family has one
        self.lobe = lobe
        self._set_bounds(owner, kernel)
        self.q_table = self._internal_table(owner, kernel)  # before the normal's bounds
        limit = math.tan(math.radians(owner.max_tilt_deg))
        self.low = np.concatenate([self.low, [-limit, -limit]])
        self.high = np.concatenate([self.high, [limit, limit]])
        self.fixed = self.low == self.high
        self._set_weighting(owner)
        self.parameter_count = len(kernel.names) + 2
        # the seeds' light directions: each illumination's irradiance-weighted direction
        light_vectors = sA @ self.ray_w  # (m, 3)
        self.light_vectors = light_vectors
        length = np.linalg.norm(light_vectors, axis=1)
        self.light_directions = light_vectors / np.maximum(length, 1e-300)[:, None]
        self.inverse_irradiance = np.where(irradiance > 0, 1.0 / np.maximum(irradiance, 1e-300), 0)

    # -- forward model -----------------------------------------------------------------

    def _rays(self, normals: FloatArray) -> tuple[tuple[FloatArray, ...], FloatArray]:
        """The lobe's geometry on every (pixel, ray) (P, K) and ``max(0, n . w)`` there
        (0 where the light or the camera is not visible)."""
        geometry = self.rays.geometry(normals)
        cosine = np.where(geometry.visible, geometry.cos_i, 0.0)
        return self.lobe.directional_geometry(geometry), cosine

    def model(self, x: FloatArray) -> FloatArray:
        """Pixel vectors (P, m) of internal parameters x (Q, P)."""
        geometry, cosine = self._rays(_normals(x[-2], x[-1]))
        g = self.lobe.value(geometry, x[2:-2, :, None])
        return self.rays.sum((x[0][:, None] + x[1][:, None] * g) * cosine)

    def model_and_jacobian(
        self, x: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """As `_Fitter.model_and_jacobian`, with the normal's two columns of J (central
        differences, the four shifted models in one evaluation) after the shapes';
        ``db`` and ``d2b`` cover the shapes only."""
        P = x.shape[1]
        geometry, cosine = self._rays(_normals(x[-2], x[-1]))
        g, dg, d2g = self.lobe.derivatives(geometry, x[2:-2, :, None])
        a = self.rays.sum(cosine)
        b = self.rays.sum(g * cosine)
        db = self.rays.sum(dg * cosine)
        model = x[0][:, None] * a + x[1][:, None] * b
        J = np.empty((x.shape[0], P, self.m))
        J[0] = a
        J[1] = b
        np.multiply(db, x[1][None, :, None], out=J[2:-2])
        shifted = np.tile(x, 4)  # (Q, 4P): +gx, -gx, +gy, -gy
        shifted[-2, :P] += _NORMAL_STEP
        shifted[-2, P : 2 * P] -= _NORMAL_STEP
        shifted[-1, 2 * P : 3 * P] += _NORMAL_STEP
        shifted[-1, 3 * P :] -= _NORMAL_STEP
        models = self.model(shifted).reshape(4, P, self.m)
        J[-2] = (models[0] - models[1]) / (2.0 * _NORMAL_STEP)
        J[-1] = (models[2] - models[3]) / (2.0 * _NORMAL_STEP)
        return model, J, db, self.rays.sum(d2g * cosine)

    def fitted(
        self, x: FloatArray, out_dtype: Any
    ) -> tuple[dict[str, FloatArray], np.ndarray, FloatArray | None]:
        """The natural parameters, the fitted field (P, n) on the rig's directions and
        the normals (P, 3) of internal parameters x (Q, P).

        The field is the family's ``rho_d + rho_s g`` (its `Lobe`, the formula
        `ReflectanceFamily.evaluate_directions` evaluates) times ``max(0, n . w)``, on
        the domain's geometry precomputed once (`models.model_fit.rays`)."""
        parameters = self._to_natural(x)
        normals = _normals(x[-2], x[-1])
        names = self.kernel.names
        q = np.stack(self.lobe.coordinates(parameters))  # (Q_s, P), of the answered values
        out = np.empty((x.shape[1], self.n), dtype=out_dtype)
        for start in range(0, x.shape[1], _BLOCK):
            block = slice(start, start + _BLOCK)
            geometry = self.domain_rays.geometry(normals[block])
            g = self.lobe.value(self.lobe.directional_geometry(geometry), q[:, block, None])
            rho = parameters[names[0]][block, None] + parameters[names[1]][block, None] * g
            out[block] = np.where(geometry.visible, rho * geometry.cos_i, 0.0)
        return parameters, out, normals

    # -- seeds -------------------------------------------------------------------------

    def _candidate_normals(self, v: FloatArray) -> list[FloatArray]:
        """Two starting normals (P, 3) per pixel: Lambertian photometric stereo on the
        mean directions of the lights that light it, and the half vector of the light
        brightest relative to its irradiance (where a sharp lobe points)."""
        # least squares on the lights that light the pixel (shadowed ones, at 0, would
        # pull the normal towards +z): per pixel, the 3 x 3 normal equations
        lit = (v > _LIT_FRACTION * np.max(v, axis=1, keepdims=True)).astype(np.float64)
        L = self.light_vectors
        gram = np.einsum("pm,mi,mj->pij", lit, L, L)
        rhs = (lit * v) @ L
        solvable = np.linalg.det(gram) > 1e-12 * np.einsum("pii->p", gram) ** 3
        gram[~solvable] = np.eye(3)
        b = np.where(solvable[:, None], np.linalg.solve(gram, rhs[..., None])[..., 0], rhs)
        length = np.linalg.norm(b, axis=1)
        upward = (b[:, 2] > 0) & (length > 0)
        stereo = np.where(upward[:, None], b / np.maximum(length, 1e-300)[:, None], [0, 0, 1.0])
        peak = self.light_directions[np.argmax(v * self.inverse_irradiance, axis=1)]
        half = peak + self.camera
        half /= np.maximum(np.linalg.norm(half, axis=1), 1e-300)[:, None]
        return [stereo, half]

    def _table_seed(
        self, v: FloatArray, w2: FloatArray, normals: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Variable projection over the shape table at given normals: seeds (Q, P) and
        their weighted cost minus |W v|^2 (P,)."""
        P, K, J = v.shape[0], self.rays.w_t.shape[1], self.q_table.shape[1]
        gx = np.clip(normals[:, 0] / normals[:, 2], self.low[-2], self.high[-2])
        gy = np.clip(normals[:, 1] / normals[:, 2], self.low[-1], self.high[-1])
        x = np.empty((self.parameter_count, P))
        x[-2], x[-1] = gx, gy
        cost = np.empty(P)
        step = max(1, _SEED_VALUES // max(J * K, 1))
        for start in range(0, P, step):
            rows = slice(start, start + step)
            geometry, cosine = self._rays(_normals(gx[rows], gy[rows]))
            a = self.rays.sum(cosine)  # (p, m)
            g = self.lobe.value(geometry, self.q_table[:, :, None, None])  # (J, p, K)
            B = self.rays.sum(g * cosine)  # (J, p, m)
            wa, wv = w2[rows] * a, w2[rows] * v[rows]
            G11 = np.einsum("pm,pm->p", wa, a)
            G12 = np.einsum("pm,jpm->pj", wa, B)
            G22 = np.einsum("pm,jpm->pj", w2[rows], B * B)
            h1 = np.einsum("pm,pm->p", wa, v[rows])
            h2 = np.einsum("pm,jpm->pj", wv, B)
            j = np.argmin(table_costs(G11, G12, G22, h1, h2, self.low, self.high), axis=1)
            pick = np.arange(j.size)
            g12, g22, h2j = G12[pick, j], G22[pick, j], h2[pick, j]
            x[0, rows], x[1, rows] = box_least_squares(G11, g12, g22, h1, h2j, self.low, self.high)
            x[2:-2, rows] = self.q_table[:, j]
            cost[rows] = quadratic(x[0, rows], x[1, rows], G11, g12, g22, h1, h2j)
        return x, cost

    def _seed_block(
        self, v: FloatArray, w2: FloatArray
    ) -> tuple[FloatArray, np.ndarray, FloatArray]:
        """Seeds (Q, P): the table's best at the better of the candidate normals; the
        other candidate is a second start (fitted too, the better fit wins) where its
        table residual is within `_SECOND_START_RATIO` of the better one's."""
        (x1, cost1), (x2, cost2) = (
            self._table_seed(v, w2, normals) for normals in self._candidate_normals(v)
        )
        wvv = np.einsum("pm,pm->p", w2 * v, v)  # the costs are |W(v - model)|^2 - |W v|^2
        first, second = cost1 + wvv, cost2 + wvv
        swap = second < first
        x = np.where(swap, x2, x1)
        other = np.where(swap, x1, x2)
        near = np.flatnonzero(
            np.maximum(first, second) <= _SECOND_START_RATIO * np.minimum(first, second)
        )
        return x, near, other[:, near]


def _ward_outputs(
    result: ModelFitResult,
    family: str,
    domain: DirectionSet,
    camera: NDArray[np.float64],
    alpha_limits: tuple[float, float] = OPENLIME_ALPHA_LIMITS,
) -> dict[str, NDArray[np.float64]]:
    """OpenLIME's ``kd, ks, gloss`` (...) of a hemisphere fit of ``family`` ("auto":
    the result's family per pixel): from Ward's own parameters where Ward was fitted
    (`models.reflectance.hemisphere.ward_to_rti`), else from Ward fitted to the fitted
    field (`models.field_maps.ward_maps`); NaN without signal."""
    from models.field_maps import ward_maps  # field_maps imports the estimators' package

    batch = result.residual.shape
    fields = np.asarray(result.brdf, dtype=np.float64).reshape(-1, domain.n)
    out = {name: np.full(fields.shape[0], np.nan) for name in WARD_MAPS}
    params = {k: np.asarray(v).reshape(-1) for k, v in result.parameters.items()}
    if result.family is not None:
        ward = np.asarray(result.family).reshape(-1) == "ward"
    else:
        ward = np.full(fields.shape[0], family == "ward")
    signal = np.all(np.isfinite(fields), axis=1)
    direct, other = ward & signal, ~ward & signal
    if np.any(direct):
        kd, ks, gloss = ward_to_rti(
            params["rho_d"][direct], params["rho_s"][direct], params["alpha"][direct],
            alpha_limits,
        )  # fmt: skip
        for name, values in zip(WARD_MAPS, (kd, ks, gloss), strict=True):
            out[name][direct] = values
    if np.any(other):
        maps = ward_maps(fields[other], domain, camera, alpha_limits=alpha_limits)
        for name in WARD_MAPS:
            out[name][other] = maps[name]
    return {name: values.reshape(batch) for name, values in out.items()}


def memoised_fit(memo: FitMemo, v: ArrayLike, saturation: float | None, fit: Any) -> ModelFitResult:
    """``fit(pixels, saturation)``'s `ModelFitResult` for pixel vectors ``v``, once per
    input: the same pixels again read the kept result (`models.model_fit.memo`)."""
    pixels = np.asarray(v)

    def parts() -> dict[str, Any]:
        result = fit(pixels, saturation)
        arrays = {f"parameters.{k}": values for k, values in result.parameters.items()}
        arrays.update(brdf=result.brdf, residual=result.residual, converged=result.converged)
        arrays.update(family=result.family, normals=result.normals)
        return arrays

    kept = memo.get(pixels, saturation, "fit", parts)
    prefix = "parameters."
    return ModelFitResult(
        parameters={k[len(prefix) :]: a for k, a in kept.items() if k.startswith(prefix)},
        brdf=kept["brdf"],
        residual=kept["residual"],
        converged=kept["converged"],
        family=kept["family"],
        normals=kept["normals"],
    )


def fit_estimation(
    estimator: Any, v: ArrayLike, include: frozenset[str], saturation: float | None
) -> Estimation:
    """The `Estimation` of a hemisphere fit (one family or selection): the field with
    ``parameters``, ``residual``, ``converged`` (``family``), ``normals``, ``albedo`` and
    the Ward maps ``include`` names. One fit per input: every output of the same pixels
    comes from one `memoised_fit` (the Ward maps too, all three once asked)."""
    unknown = sorted(set(include) - set(estimator.outputs))
    if unknown:
        raise InvalidInputError(
            f"include {unknown} is not among this estimator's outputs {list(estimator.outputs)}"
        )
    result = estimator.estimate(v, saturation=saturation)
    estimation = result.estimation()
    extras = dict(estimation.extras)
    extras["albedo"] = result.parameters["rho_d"]
    maps = include & frozenset(WARD_MAPS)
    if maps:
        ward = estimator._memo.get(
            np.asarray(v), saturation, "ward",
            lambda: _ward_outputs(result, estimator.family, estimator.domain, estimator.camera),
        )  # fmt: skip
        extras.update({name: ward[name] for name in sorted(maps)})
    return Estimation(estimation.brdf, extras)


@dataclass(frozen=True, eq=False)
class HemisphereFitEstimator(FitPixelMaps):
    """A trained model fit on a hemisphere rig: one family and the normal per pixel.

    Build one with `models.model_fit.train_model_fit` on a `DirectionSet`; the plain
    constructor takes the stored parts. Fields as `ModelFitEstimator`'s where they
    share a name; besides:

    Parameters
    ----------
    domain : DirectionSet
        The rig's domain: the directions the fitted field is answered on.
    camera : (3,) array_like
        The unit direction towards the camera (z > 0).
    ray_w : (K, 3) array_like
        The rig's exact rays' unit directions (`models.domain.ray_matrix`).
    A : (m, K) array_like
        Their irradiances: ``v = s A f(ray_w)``.
    max_tilt_deg : float
        Each of the normal's coordinates n_x / n_z and n_y / n_z is fitted within
        tan(max_tilt_deg), in (0, 89].

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import DirectionalLight
    >>> from models.model_fit import train_model_fit
    >>> rig = [DirectionalLight((math.sin(t) * math.cos(p), math.sin(t) * math.sin(p),
    ...                          math.cos(t))) for t in (0.3, 0.7, 1.1) for p in range(6)]
    >>> fit = train_model_fit("ward", rig, hemisphere(15), predict=False)
    >>> fit.family, fit.illumination_count, fit.hemisphere
    ('ward', 18, True)
    >>> HemisphereFitEstimator.from_stored(*fit.to_stored()) == fit
    True
    """

    family: str
    domain: DirectionSet
    camera: np.ndarray
    sensitivity: float
    ray_w: np.ndarray
    A: np.ndarray
    bounds: Mapping[str, tuple[float, float]]
    table: Mapping[str, np.ndarray]
    noise: NoiseModel | None = None
    weighting: str = "relative"
    residual_tolerance: float = 0.02
    absolute_tolerance: float = 0.0
    max_iterations: int = 200
    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG
    predicted_rmse: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    _fitter: _HemisphereFitter = field(init=False, repr=False)
    _memo: FitMemo = field(init=False, repr=False)

    hemisphere: ClassVar[bool] = True
    kind: ClassVar[str] = "model_fit"
    describe: ClassVar[str] = "fits a model and the normal per pixel"
    outputs: ClassVar[tuple[str, ...]] = (
        "parameters", "residual", "converged", "normals", "albedo", *WARD_MAPS,
    )  # fmt: skip
    predicted_error_std: ClassVar[None] = None
    """A model fit predicts its RMSE only."""

    def __post_init__(self) -> None:
        family, kernel = _kernel_for(self.family)
        family.check_names(self.bounds)
        shape_names = [shape.name for shape in kernel.shapes]
        if set(self.table) != set(shape_names):
            raise InvalidInputError(
                f"table must name exactly the shape parameters {shape_names}, "
                f"got {sorted(self.table)}"
            )
        bounds = {}
        for name in family.parameter_names:
            low, high = (float(value) for value in self.bounds[name])
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ParameterRangeError(
                    f"bounds of {name!r} must be finite with low <= high, got [{low}, {high}]"
                )
            bounds[name] = (low, high)
        family.validate({name: np.array(pair) for name, pair in bounds.items()})
        if not isinstance(self.domain, DirectionSet):
            raise InvalidInputError(
                f"a hemisphere fit's domain is a DirectionSet, got {type(self.domain).__name__}"
            )
        camera = unit_vectors(self.camera, "the camera direction")
        if camera.shape != (3,) or camera[2] <= 0.0:
            raise InvalidInputError(
                f"the camera must be one unit vector with z > 0, got {camera.tolist()}"
            )
        ray_w = unit_vectors(self.ray_w, "the rays' directions")
        A = _read_only(matrix(self.A, "the ray matrix A"))
        if ray_w.ndim != 2 or A.shape[1] != ray_w.shape[0]:
            raise ShapeError(
                f"the ray matrix A must have one column per ray: ray_w has shape "
                f"{ray_w.shape}, A has shape {A.shape}"
            )
        if np.any(A < 0.0):
            raise InvalidInputError("the ray matrix A holds irradiances: expected values >= 0")
        tilt = float(self.max_tilt_deg)
        if not 0.0 < tilt <= 89.0:
            raise InvalidInputError(f"max_tilt_deg must lie in (0, 89], got {self.max_tilt_deg}")
        table = {
            name: _read_only(finite_array(self.table[name], f"table of {name!r}").reshape(-1))
            for name in shape_names
        }
        if len({values.size for values in table.values()}) != 1:
            raise ShapeError("every shape parameter of the table must have the same length")
        setattr_ = object.__setattr__
        setattr_(self, "bounds", bounds)
        setattr_(self, "camera", _read_only(camera))
        setattr_(self, "ray_w", _read_only(ray_w))
        setattr_(self, "A", A)
        setattr_(self, "table", table)
        setattr_(self, "max_tilt_deg", tilt)
        setattr_(self, "sensitivity", positive(self.sensitivity, "sensitivity s"))
        setattr_(self, "summary", dict(self.summary))
        setattr_(
            self, "residual_tolerance", positive(self.residual_tolerance, "residual_tolerance")
        )
        setattr_(
            self, "absolute_tolerance", non_negative(self.absolute_tolerance, "absolute_tolerance")
        )
        setattr_(self, "max_iterations", positive_int(self.max_iterations, "max_iterations"))
        setattr_(self, "_fitter", _HemisphereFitter(self, kernel))
        setattr_(self, "_memo", FitMemo())

    @property
    def method(self) -> str:
        """Always ``"model_fit"``."""
        return "model_fit"

    @property
    def directions(self) -> np.ndarray:
        """The domain's unit vectors (n, 3)."""
        return self.domain.vectors

    @property
    def angles_deg(self) -> np.ndarray:
        """The direction indices 0 .. n - 1 (a hemisphere field has no angles)."""
        return np.arange(self.directions.shape[0], dtype=np.float64)

    @property
    def view_deg(self) -> None:
        """None: the camera is a direction (`camera`)."""
        return None

    @property
    def illumination_count(self) -> int:
        """The number m of illuminations (the length of a pixel vector)."""
        return int(self.A.shape[0])

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The family's parameter names, in the family's order."""
        return self._fitter.kernel.names

    def same_rig(self, other: object) -> bool:
        """Whether ``other`` is a hemisphere fit for the same rays, domain and camera."""
        return (
            isinstance(other, HemisphereFitEstimator)
            and other.domain == self.domain
            and np.array_equal(other.camera, self.camera)
            and other.sensitivity == self.sensitivity
            and np.array_equal(other.A, self.A)
            and np.array_equal(other.ray_w, self.ray_w)
        )

    def estimate(self, v: ArrayLike, *, saturation: float | None = None) -> ModelFitResult:
        """Fit the family and the normal to every pixel vector (..., m).

        Returns a `ModelFitResult` whose ``brdf`` is the fitted field (..., n) on the
        rig's directions and whose ``normals`` (..., 3) are the fitted normals. The
        same pixels again read the first call's result (`memoised_fit`): its arrays
        are read-only.
        """
        return memoised_fit(self._memo, v, saturation, self._fitter.estimate)

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`: the field's n, the parameters, the
        residual, the flag, the normal's 3, the albedo and the Ward maps asked for."""
        maps = len(set(include) & set(WARD_MAPS))
        return self.directions.shape[0] + len(self.parameter_names) + 2 + 4 + maps

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """`estimate` as the shared result type: the field, with ``parameters``,
        ``residual``, ``converged``, ``normals``, ``albedo`` (the fitted ``rho_d``) and
        the Ward maps (``kd``, ``ks``, ``gloss``) that ``include`` names."""
        return fit_estimation(self, v, include, saturation)

    def linear_operator(self, dtype: Any = np.float32, rows: Any = None) -> None:
        """None: a model fit is not a linear map."""
        return None

    def to_stored(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays (``camera``, ``ray_w``, ``A``, ``table_<name>``) and JSON-able metadata
        (``kind`` "model_fit", ``domain`` "hemisphere", ``directions`` the domain's spec,
        ...)."""
        where = {
            "domain": "hemisphere",
            "directions": self.domain.to_spec(),
            "angles_deg": [float(index) for index in self.angles_deg],  # the indices
        }
        own = {"camera": self.camera, "ray_w": self.ray_w, "A": self.A}
        return stored_parts(self, own, where, {"max_tilt_deg": self.max_tilt_deg})

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]
    ) -> HemisphereFitEstimator:
        """Rebuild an estimator from the parts `to_stored` returned.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a hemisphere model_fit or a part is missing.
        """
        fields = stored_fields(
            arrays, metadata, what="hemisphere model_fit", metadata_keys=("directions",),
            array_keys=("camera", "ray_w", "A"),
        )  # fmt: skip
        return cls(
            domain=DirectionSet.from_spec(metadata["directions"]),
            camera=arrays["camera"],
            ray_w=arrays["ray_w"],
            A=arrays["A"],
            max_tilt_deg=float(metadata.get("max_tilt_deg", DEFAULT_MAX_TILT_DEG)),
            **fields,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HemisphereFitEstimator):
            return NotImplemented
        return same_stored(self, other)

    __hash__ = None  # type: ignore[assignment]


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64, copy=True)
    array.flags.writeable = False
    return array
