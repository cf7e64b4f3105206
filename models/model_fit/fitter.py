"""The batched fitter of the model fit: seeds by variable projection, then damped Newton.

Per block of pixels (memory stays bounded, work arrays stay in cache):

1. Seeds by variable projection over the table of unit-lobe pixel vectors: for every
   table entry the two amplitudes are solved in closed form under their bounds, and each
   pixel starts from the entry of least residual (with one shape parameter, refined to
   the minimum of the parabola through its neighbours); a pixel whose residual has a
   second valley of similar depth is also fitted from there and the better fit wins.
2. Batched damped Newton (`models.least_squares.damped_newton`) on all parameters
   jointly, with the analytic first and second derivatives of the ray-exact forward
   model; bounds held by an active set and projection. No Python loop per pixel; the
   few pixels that need many iterations are finished together after a first pass.

Reference: G. H. Golub and V. Pereyra, "Separable nonlinear least squares: the variable
projection method", Inverse Problems 2003.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from models._validation import number, pixel_vectors
from models.errors import InvalidInputError, ParameterRangeError, UnknownNameError
from models.estimators.kinds import Estimation
from models.fitting import WEIGHTINGS
from models.least_squares import box_least_squares, damped_newton, quadratic
from models.model_fit.kernels import FloatArray, _Kernel, _to_internal
from models.reflectance import get_family

if TYPE_CHECKING:
    from models.model_fit.estimator import ModelFitEstimator

__all__ = ["ModelFitResult"]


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
    normals : (..., 3) ndarray or None
        On a hemisphere rig (`models.model_fit.hemisphere`): each pixel's fitted unit
        normal (NaN without signal), and ``brdf`` is then the fitted reflectance field
        ``rho max(0, n . w)`` on the rig's directions. None in the incidence plane.

    Examples
    --------
    >>> from models.model_fit import train_model_fit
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
    normals: np.ndarray | None = None

    def estimation(self) -> Estimation:
        """The result as the shared result type (`models.estimators.kinds`): the BRDF
        with ``parameters``, ``residual``, ``converged`` (and ``family`` when chosen).

        Examples
        --------
        >>> result = ModelFitResult({'a': np.zeros(2)}, np.zeros((2, 3)), np.ones(2),
        ...                         np.ones(2, dtype=bool))
        >>> sorted(result.estimation().extras)
        ['converged', 'parameters', 'residual']
        """
        extras: dict[str, Any] = {
            "parameters": self.parameters,
            "residual": self.residual,
            "converged": self.converged,
        }
        if self.family is not None:
            extras["family"] = self.family
        if self.normals is not None:
            extras["normals"] = self.normals
        return Estimation(self.brdf, extras)


def table_costs(
    G11: FloatArray,
    G12: FloatArray,
    G22: FloatArray,
    h1: FloatArray,
    h2: FloatArray,
    low: FloatArray,
    high: FloatArray,
) -> FloatArray:
    """Variable projection's cost (P, J) of every pixel and table entry:
    ``|W (v - c_d a - c_s b_j)|^2 - |W v|^2`` at amplitudes solved in closed form (the
    interior minimum made feasible by two projected coordinate steps), from the Gram
    terms G11 (P,), G12, G22 (P, J) and h1 (P,), h2 (P, J) of a and the b_j."""
    lo1, lo2 = low[0], low[1]
    hi1, hi2 = high[0], high[1]
    G11c, h1c = G11[:, None], h1[:, None]
    det = G11c * G22 - G12 * G12
    safe_det = np.where(det > 1e-12 * G11c * G22, det, np.inf)
    c2 = np.clip((G11c * h2 - G12 * h1c) / safe_det, lo2, hi2)
    c1 = np.clip((h1c - G12 * c2) / np.maximum(G11c, 1e-300), lo1, hi1)
    c2 = np.clip((h2 - G12 * c1) / np.maximum(G22, 1e-300), lo2, hi2)
    return quadratic(c1, c2, G11c, G12, G22, h1c, h2)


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
        self._set_bounds(owner, kernel)
        # seeding table of unit-lobe pixel vectors b_j = A g(q_j)
        q_table = self._internal_table(owner, kernel)
        B = kernel.lobe(self.ray_geometry, q_table) @ self.A_t  # (J, m)
        keep = np.linalg.norm(B, axis=1) > 1e-12 * np.linalg.norm(self.a)
        if not np.any(keep):
            raise InvalidInputError(
                "no table entry of the shape parameters lights any ray: the specular lobe "
                "never reaches the rig's illuminations within the fitting range"
            )
        self.q_table, self.B_t = q_table[:, keep], np.ascontiguousarray(B[keep].T)  # (m, J)
        self.B2_t = self.B_t**2
        self._set_weighting(owner)
        self.parameter_count = len(kernel.names)

    def _set_bounds(self, owner: Any, kernel: _Kernel) -> None:
        """``low``, ``high`` (internal coordinates: logs of scale parameters), ``bounds``
        and ``fixed`` of the family's parameters from the owner's bounds."""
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

    def _internal_table(self, owner: Any, kernel: _Kernel) -> FloatArray:
        """The seeding table (Q_s, J) in internal coordinates, inside the bounds."""
        q_table = np.stack(
            [_to_internal(owner.table[shape.name], shape) for shape in kernel.shapes]
        )  # (Q_s, J)
        return np.clip(q_table, self.low[2:, None], self.high[2:, None])

    def _set_weighting(self, owner: Any) -> None:
        """The residual weights, the tests' tolerances and the iteration limit."""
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
        x = np.empty((self.parameter_count, count))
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
        parameters, brdf, normals = self.fitted(x, out_dtype)
        no_signal = ~np.any(flat > 0, axis=1)
        if np.any(no_signal):
            for values in parameters.values():
                values[no_signal] = np.nan
            brdf[no_signal] = np.nan
            residual[no_signal] = np.nan
            converged[no_signal] = False
            if normals is not None:
                normals[no_signal] = np.nan
        return ModelFitResult(
            parameters={name: values.reshape(batch) for name, values in parameters.items()},
            brdf=brdf.reshape((*batch, self.n)),
            residual=residual.reshape(batch),
            converged=converged.reshape(batch),
            normals=None if normals is None else normals.reshape((*batch, 3)),
        )

    def fitted(
        self, x: FloatArray, out_dtype: Any
    ) -> tuple[dict[str, FloatArray], np.ndarray, FloatArray | None]:
        """What internal parameters x (Q, P) give: the natural parameters (P,) by name,
        the BRDF (P, n) in ``out_dtype`` and the normals (None: the plane's +z)."""
        parameters = self._to_natural(x)
        brdf = self.brdf(parameters, out=np.empty((x.shape[1], self.n), dtype=out_dtype))
        return parameters, brdf, None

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
        Q, P = self.parameter_count, v.shape[0]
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
        best = table_costs(G11, G12, G22, h1, h2, self.low, self.high)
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
        shapes = 2 + db.shape[0]  # Q, or less: parameters past the shapes get no S terms
        for q in range(2, shapes):
            S[1, q] = S[q, 1] = -np.einsum("pm,pm->p", db[q - 2], rw)
            for t in range(q, shapes):
                S[q, t] = S[t, q] = -x[1] * np.einsum("pm,pm->p", d2b[q - 2, t - 2], rw)
        return r, J, np.einsum("pm,pm->p", r, r), S

    def _levenberg_marquardt(
        self, v: FloatArray, w: FloatArray, x: FloatArray, max_iterations: int
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """`models.least_squares.damped_newton` on r = W (v - model) within the bounds."""
        return damped_newton(
            self._weighted, v, w, x, self.low, self.high, self.fixed, max_iterations
        )
