"""The mixture-prior estimator ``wiener_mixture``: `MixtureEstimator`, `MixturePosterior`.

K Gaussian components (pi_k, mu_k, C_k), one per sample set or from a k-means split
(`models.estimators.kmeans`), each with its affine W_k, b_k and S_k = H C_k H^t + R_nn;
rho_hat(v) = sum_k w_k(v) (W_k v + b_k) with w_k proportional to pi_k N(v; H mu_k, S_k),
computed in log space; with the posterior weights and the posterior error std per pixel.
It is the one non-linear estimator of the package. Relative noise takes R_nn from the
pooled samples (docs/method.md, 'The mixture prior').

Reference: the MMSE estimator of a Gaussian-mixture prior under a linear Gaussian model
(e.g. C. M. Bishop, Pattern Recognition and Machine Learning, 2006, sections 2.3.3 and
9.2), with the posterior covariance of a mixture (the law of total variance).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, pixel_vectors
from models.errors import (
    InvalidInputError,
    OverflowRangeError,
    ShapeError,
    UnknownNameError,
)
from models.estimators.kinds import Estimation, refuse_options, register_kind
from models.estimators.linear import _read_only
from models.estimators.maps import (
    PixelMap,
    function_map,
    relighting_targets,
    target_names,
    unknown_map,
)
from models.estimators.methods import FULL_COVARIANCE_MAX_N
from models.estimators.mixture_weights import (
    buffer_rows,
    nearest_component,
    quadratic_form,
    quadratic_log_weights,
    whitened_log_weights,
)
from models.estimators.operator import _PARALLEL_MIN_ROWS, LinearOperator, default_workers
from models.estimators.solve import _error_std, _predicted_rmse
from models.grid import AngleGrid
from models.noise import NoiseModel, noise_from_spec

__all__ = ["MAX_COMPONENTS", "MixtureEstimator", "MixturePosterior"]


MAX_COMPONENTS = 32
"""Most components of a `MixtureEstimator` (each costs m + 1 columns of its GEMM)."""


_MIXTURE_BLOCK_BYTES = 1 << 21
"""Output bytes per tile of `MixtureEstimator` (2 MiB)."""

_NEGLIGIBLE = {np.dtype(np.float32): 1e-7, np.dtype(np.float64): 2.0**-80}
"""A posterior weight below this (1e-7 for float32 results, about 1e-24 for float64) is
dropped: its component moves the result by less than the weight times the spread of the
component estimates, which is float32's rounding (6e-8 relative) for float32 results. A
pixel whose other weights are all below it is estimated by its dominant component alone.
Each dropped component saves an (m + 1)-column product per pixel, the main cost of
`MixtureEstimator._tile`."""


@dataclass(frozen=True)
class MixturePosterior:
    """What `MixtureEstimator.posterior` returns for P pixels.

    Attributes
    ----------
    brdf : (..., n) ndarray
        The posterior mean sum_k w_k (W_k v + b_k).
    weights : (..., K) ndarray or None
        The posterior weights w_k(v) of the components (rows sum to 1).
    error_std : (..., n) ndarray or None
        The posterior standard deviation of rho at each angle:
        sqrt(sum_k w_k (diag E_k + (rho_hat_k - rho_hat)^2)).

    Examples
    --------
    >>> from models.estimators import train
    >>> import numpy as np
    >>> H = np.array([[1.0, 0.5], [0.2, 1.0]])
    >>> dark, bright = np.full((20, 2), 0.1), np.full((20, 2), 0.9)
    >>> dark[::2] += 0.02; bright[::2] += 0.05
    >>> mixture = train("wiener_mixture", H, [dark, bright], {"sigma": 0.01})
    >>> post = mixture.posterior(bright[0] @ H.T)
    >>> post.weights.round(3).tolist(), post.brdf.shape, post.error_std.shape
    ([0.0, 1.0], (2,), (2,))
    """

    brdf: NDArray[Any]
    weights: NDArray[Any] | None = None
    error_std: NDArray[Any] | None = None


@dataclass(frozen=True, eq=False)
class MixtureEstimator:
    """The MMSE estimator under a Gaussian-mixture prior (method ``wiener_mixture``).

    The prior is K Gaussians (pi_k, mu_k, C_k), one per component sample set. Per
    component, with S_k = H C_k H^t + R_nn = L_k L_k^t (Cholesky):
    W_k = C_k H^t S_k^-1, b_k = mu_k - W_k H mu_k and E_k = C_k - W_k H C_k. For a pixel v

        log w_k(v) = log pi_k - log det L_k - |L_k^-1 (v - H mu_k)|^2 / 2 + const,

    normalised in log space (so the weights are finite and sum to 1 for any finite v),
    and rho_hat(v) = sum_k w_k(v) (W_k v + b_k). With K = 1 it is ``wiener_affine``.

    Parameters
    ----------
    pi : (K,) array_like
        Prior weights (positive, summing to 1).
    mu : (K, n) array_like
        Component means.
    W : (K, n, m) array_like
        Component estimation matrices.
    b : (K, n) array_like
        Component offsets.
    L : (K, m, m) array_like
        Lower Cholesky factors of S_k.
    E : (K, n, n) array_like
        Component error covariances ((K, n): their diagonals, for n over
        `models.estimators.methods.FULL_COVARIANCE_MAX_N`).
    H_mu : (K, m) array_like
        H mu_k, the components' mean pixel vectors.
    angles_deg : (n,) array_like or AngleGrid
    noise : NoiseModel or mapping or None
    summary : dict
        JSON-able training summary (as `Estimator`, plus ``components``,
        ``component_counts``, ``component_labels`` and ``weights``).
    error_covariance : (n, n) array_like
        The predicted error covariance of rho_hat over the prior (see `train`); (n,) its
        diagonal on large domains.
    labels : sequence of str
        One label per component (e.g. the prior component's name).

    The arrays are stored as read-only float64 copies.

    Examples
    --------
    >>> from models.estimators import train
    >>> import numpy as np
    >>> from models.grid import AngleGrid
    >>> from models.lights import SourceArray
    >>> from models.sample_sets import sample_set
    >>> from models.system import system_matrix
    >>> grid = AngleGrid.from_range(0, 80, 10)
    >>> H = system_matrix([SourceArray(c, 10.0) for c in (12, 27, 41, 56, 69)], grid)
    >>> sets = [sample_set(s).brdfs(grid, 45.0) for s in (
    ...     {"model": "lambert", "ranges": {"rho_d": [0.05, 0.95]}, "count": 64},
    ...     {"model": "ward", "ranges": {"rho_d": [0, 0.3], "rho_s": [0.3, 0.9],
    ...      "alpha": [0.1, 0.3]}, "count": 64})]
    >>> mixture = train("wiener_mixture", H, sets, {"relative": 0.01}, grid,
    ...                 labels=["matte", "glossy"])
    >>> mixture.K, mixture.n, mixture.m
    (2, 9, 5)
    >>> w = mixture.posterior(sets[1][:3] @ H.T, error_std=False).weights
    >>> bool((w[:, 1] > 0.99).all())  # glossy pixels take the glossy component
    True
    >>> MixtureEstimator.from_stored(*mixture.to_stored()) == mixture
    True
    """

    pi: NDArray[np.float64]
    mu: NDArray[np.float64]
    W: NDArray[np.float64]
    b: NDArray[np.float64]
    L: NDArray[np.float64]
    E: NDArray[np.float64]
    H_mu: NDArray[np.float64]
    angles_deg: NDArray[np.float64]
    noise: NoiseModel
    summary: dict[str, Any]
    error_covariance: NDArray[np.float64]
    labels: tuple[str, ...]
    method: str = "wiener_mixture"
    _cache: dict[str, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        W = finite_array(self.W, "mixture matrices W")
        if W.ndim != 3 or 0 in W.shape or W.shape[0] > MAX_COMPONENTS:
            raise ShapeError(
                f"mixture matrices W must have shape (K, n, m) with 1 <= K <= {MAX_COMPONENTS}, "
                f"got {W.shape}"
            )
        K, n, m = W.shape
        # large domains keep the error covariances' diagonals only
        square = (n, n) if n <= FULL_COVARIANCE_MAX_N else (n,)
        expected = {
            "pi": (K,),
            "mu": (K, n),
            "b": (K, n),
            "L": (K, m, m),
            "E": (K, *square),
            "H_mu": (K, m),
            "error_covariance": square,
        }
        for name, shape in expected.items():
            value = finite_array(getattr(self, name), f"mixture {name}")
            if value.shape != shape:
                raise ShapeError(f"mixture {name} must have shape {shape}, got {value.shape}")
            set_(self, name, _read_only(value))
        set_(self, "W", _read_only(W))
        if np.any(self.pi <= 0) or not math.isclose(float(self.pi.sum()), 1.0, rel_tol=1e-9):
            raise InvalidInputError(
                f"mixture weights pi must be positive and sum to 1, got {self.pi.tolist()}"
            )
        diagonal = np.diagonal(self.L, axis1=1, axis2=2)
        if np.any(diagonal <= 0) or np.any(np.triu(self.L, 1)):
            raise InvalidInputError(
                "mixture factors L must be lower triangular with a positive diagonal"
            )
        angles = (
            self.angles_deg.degrees if isinstance(self.angles_deg, AngleGrid) else self.angles_deg
        )
        angles = finite_array(angles, "estimator angles_deg")
        if angles.shape != (n,):
            raise ShapeError(f"estimator angles_deg must have shape ({n},), got {angles.shape}")
        set_(self, "angles_deg", _read_only(angles))
        labels = tuple(str(label) for label in self.labels)
        if len(labels) != K:
            raise ShapeError(f"a mixture of {K} components needs {K} labels, got {len(labels)}")
        set_(self, "labels", labels)
        if self.method != "wiener_mixture":
            raise UnknownNameError(
                f"a mixture estimator's method is wiener_mixture, not {self.method!r}"
            )
        if not isinstance(self.summary, Mapping):
            raise InvalidInputError(f"estimator summary must be a mapping, got {self.summary!r}")
        set_(self, "noise", noise_from_spec(self.noise))
        set_(self, "summary", copy.deepcopy(dict(self.summary)))
        # whitening: z_k = L_k^-1 v - L_k^-1 H mu_k for all k with one GEMM of v against
        # [L_1^-1; ...; L_K^-1]^t (m, K m); a triangular solve against I forms L_k^-1 (as
        # scikit-learn's precision Cholesky factors), and S_k's conditioning was checked
        # in training
        G = np.concatenate(
            [
                scipy.linalg.solve_triangular(Lk, np.eye(m), lower=True, check_finite=False)
                for Lk in self.L
            ]
        )
        offsets = np.einsum("kij,kj->ki", G.reshape(K, m, m), self.H_mu).ravel()
        log_det = np.log(diagonal).sum(axis=1)
        # [W_k^t; b_k^t] stacked over k: (K (m + 1), n), applied to [w_k v, w_k]_k
        operator = np.concatenate(
            [np.vstack([Wk.T, bk]) for Wk, bk in zip(self.W, self.b, strict=True)]
        )
        set_(
            self,
            "_cache",
            {
                "G": np.ascontiguousarray(G),
                "offsets": offsets,
                # scaled by sqrt(1/2): the squares are then the halved distances
                "G_offsets": np.ascontiguousarray(np.hstack([G, -offsets[:, None]]))
                * math.sqrt(0.5),
                "log_prior": np.log(self.pi) - log_det,
                **quadratic_form(G.reshape(K, m, m), self.H_mu, self.pi, np.log(self.pi) - log_det),
                "operator": {
                    np.dtype(t): np.ascontiguousarray(operator, dtype=t)
                    for t in (np.float32, np.float64)
                },
                "E_diag": np.ascontiguousarray(
                    self.E if self.E.ndim == 2 else np.diagonal(self.E, axis1=1, axis2=2)
                ),
                "active": {},
            },
        )

    @property
    def K(self) -> int:  # noqa: N802 (the symbol K of the mixture)
        """int: the number of components."""
        return int(self.W.shape[0])

    @property
    def n(self) -> int:
        """int: the number of angles of the estimated BRDF."""
        return int(self.W.shape[1])

    @property
    def m(self) -> int:
        """int: the number of illuminations."""
        return int(self.W.shape[2])

    @property
    def error_std(self) -> NDArray[np.float64]:
        """(n,) ndarray: the predicted standard deviation of the error over the prior."""
        return _error_std(self.error_covariance)

    @property
    def predicted_rmse(self) -> float:
        """float: the predicted RMSE over the prior, sqrt(trace(E) / n)."""
        return _predicted_rmse(self.error_covariance)

    def _pixels(self, v: ArrayLike) -> NDArray[Any]:
        return pixel_vectors(v if isinstance(v, np.ndarray) else np.asarray(v), self.m)

    def _weights(
        self,
        v: NDArray[Any],
        buffer: NDArray[np.float64] | None = None,
        columns: NDArray[Any] | None = None,
        *,
        exact_zeros: bool = True,
    ) -> NDArray[np.float64]:
        """Posterior weights (K, T) of a tile of pixels (T, m), in float64 (float32 for
        float32 pixels), those below `_NEGLIGIBLE` of the dtype exactly zero.

        Laid out component-major, so every reduction over the K components is an
        element-wise operation over the T pixels. `buffer` (at least `buffer_rows` T)
        holds the work arrays (a fresh large array would cost page faults per tile);
        `columns` (m + 1, T), when given, is [v; 1] already in columns. Float32 pixels
        take the log-weights as one quadratic form (`mixture_weights`), float64 pixels
        by whitening. With ``exact_zeros=False`` (float32
        only) the weights below `_NEGLIGIBLE` are not zeroed but floored at exp(-20)
        times the largest (no denormal reaches a GEMM), for a caller that drops the
        components negligible over a whole tile itself.
        """
        cache = self._cache
        K, m = self.K, self.m
        T = v.shape[0]
        if K == 1:  # one component takes the whole weight, wherever the pixel is
            return np.ones((1, T), dtype=np.float32 if v.dtype == np.float32 else np.float64)
        if buffer is None:
            buffer = np.empty(buffer_rows(K, m) * T)
        if columns is None:
            columns = np.ones((m + 1, T), dtype=v.dtype)
            columns[:m] = v.T
        with np.errstate(over="ignore", invalid="ignore"):
            if v.dtype == np.float32:
                log_w = quadratic_log_weights(cache, buffer, columns)
            else:
                log_w = whitened_log_weights(cache, buffer, columns)
            best = log_w.max(axis=0)
        if not np.all(np.isfinite(best)):
            nearest_component(cache, v, log_w, best)
        if v.dtype == np.float32:
            # float32 weights for float32 results: exp runs on twice the SIMD lanes; the
            # floor keeps exp out of float32's denormals (which a GEMM runs several times
            # slower on), and a weight below it (2e-9) cannot matter
            w = np.subtract(log_w, best, out=np.empty((K, T), dtype=np.float32))
            np.maximum(w, -20.0, out=w)
        else:
            # below -700 exp is a denormal (slow) or zero, and such a weight cannot matter
            w = np.maximum(log_w - best, -700.0)
        np.exp(w, out=w)
        if exact_zeros or v.dtype != np.float32:
            # zero below the negligible weight (before normalising, where the largest is 1,
            # so every dropped weight is below it): a product by the mask (a masked copy
            # was measured 17x slower)
            np.multiply(w, w >= _NEGLIGIBLE[w.dtype], out=w)
        total = w.sum(axis=0)  # a reciprocal per pixel, K products: 2 roundings, not 1
        w *= np.divide(1.0, total, out=total)
        return w

    def _scratch(self, rows: int, dtype: np.dtype[Any]) -> dict[str, NDArray[Any]]:
        """Per-thread work arrays of `_tile` for tiles of up to `rows` pixels."""
        K, m = self.K, self.m
        return {
            "Z": np.empty(buffer_rows(K, m) * rows),
            # [v; 1] in columns (m + 1, T): each feature row w_k [v; 1]_j is then one
            # contiguous product (a broadcast over the strided v^t was measured 6x slower)
            "columns": np.ones((m + 1, rows), dtype=dtype),
            # [v, 1] in rows (T, m + 1): the single-component product, wiener_affine's GEMM
            "rows": np.ones((rows, m + 1), dtype=dtype),
            "features": np.empty(rows * K * (m + 1), dtype=dtype),
        }

    def _active_operator(self, components: NDArray[np.intp], dtype: np.dtype[Any]) -> NDArray[Any]:
        """The stacked [W_k^t; b_k^t] rows of the given components."""
        key = (components.tobytes(), dtype)
        found = self._cache["active"].get(key)
        if found is None:
            m = self.m
            rows = np.concatenate([np.arange(k * (m + 1), (k + 1) * (m + 1)) for k in components])
            found = np.ascontiguousarray(self._cache["operator"][dtype][rows])
            self._cache["active"][key] = found  # a benign race: both threads store the same
        return found

    def _tile(
        self, v: NDArray[Any], out: NDArray[Any], weights_out: NDArray[Any] | None,
        std_out: NDArray[Any] | None, scratch: dict[str, NDArray[Any]],
    ) -> None:  # fmt: skip
        """Estimate one tile: weights, then one GEMM over the stacked [W_k^t; b_k^t].

        A component whose weight is below `_NEGLIGIBLE` of the result's dtype contributes
        less than the result's rounding and is dropped (its weight set to zero). The tile
        takes one GEMM of [w_k v, w_k] over the components active at any of its pixels
        against their [W_k^t; b_k^t] rows: m + 1 columns for a tile wholly of one
        component (as wiener_affine, weight exactly 1), at most K (m + 1). No sort, gather
        or scatter of pixels (the note of issue 20 measured those at most of the time).
        """
        T, m = v.shape
        columns = scratch["columns"][:, :T]
        columns[:m] = v.T
        # float32: the same weights whether or not they are asked for (so is the estimate)
        exact_zeros = v.dtype != np.float32
        w = self._weights(v, scratch["Z"], columns, exact_zeros=exact_zeros)  # (K, T)
        if weights_out is not None and exact_zeros:
            weights_out[...] = w.T
        elif weights_out is not None:  # as answered: the negligible weights zeroed
            kept = np.multiply(w, w >= _NEGLIGIBLE[w.dtype])
            weights_out[...] = (kept / kept.sum(axis=0)).T
        if exact_zeros:
            components = np.flatnonzero(w.any(axis=1))  # the negligible weights are zero
        else:  # the components with a weight above the negligible one somewhere
            components = np.flatnonzero(w.max(axis=1) >= _NEGLIGIBLE[w.dtype])
        operator = self._active_operator(components, v.dtype)
        with np.errstate(over="ignore", invalid="ignore"):
            if components.size == 1:  # its weight is 1 to the result's precision
                rows = scratch["rows"][:T]
                rows[:, :m] = v
                np.matmul(rows, operator, out=out)
            else:
                dense = w if components.size == self.K else w[components]
                features = scratch["features"][: components.size * (m + 1) * T]
                features = features.reshape(components.size, m + 1, T)
                np.multiply(dense[:, None, :], columns[None, :, :], out=features)
                np.matmul(features.reshape(-1, T).T, operator, out=out)
        if std_out is not None:
            self._posterior_std(columns, w, std_out)

    def _posterior_std(self, columns: NDArray[Any], w: NDArray[Any], std_out: NDArray[Any]) -> None:
        """std_out = the posterior error std of a tile ([v; 1] in columns, weights (K, T))."""
        operator = self._cache["operator"][np.dtype(np.float64)].reshape(self.K, self.m + 1, self.n)
        with np.errstate(over="ignore", invalid="ignore"):
            Y = np.einsum("jt,kjn->tkn", columns.astype(np.float64), operator)  # components
            mean = np.einsum("kt,tkn->tn", w, Y)
            spread = np.einsum("kt,tkn->tn", w, (Y - mean[:, None, :]) ** 2)
            variance = w.T @ self._cache["E_diag"] + spread
        np.sqrt(np.clip(variance, 0.0, None), out=std_out)

    def _run(
        self, v: NDArray[Any], out: NDArray[Any], weights: NDArray[Any] | None,
        std: NDArray[Any] | None, workers: int | None,
    ) -> None:  # fmt: skip
        P = v.shape[0]
        # larger tiles than `Estimator.estimate`'s: each group of active components costs
        # Python overhead per tile
        rows = max(64, _MIXTURE_BLOCK_BYTES // (self.n * out.itemsize))
        if std is not None:
            rows = max(16, rows // self.K)

        def run(lo: int, hi: int) -> None:
            scratch = self._scratch(min(rows, max(hi - lo, 1)), v.dtype)
            for start in range(lo, hi, rows):
                stop = min(start + rows, hi)
                self._tile(
                    v[start:stop],
                    out[start:stop],
                    None if weights is None else weights[start:stop],
                    None if std is None else std[start:stop],
                    scratch,
                )

        workers = default_workers() if workers is None else max(1, int(workers))
        if workers <= 1 or P < _PARALLEL_MIN_ROWS:
            run(0, P)
            return
        edges = np.linspace(0, P, workers + 1).astype(np.int64)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run, int(lo), int(hi)) for lo, hi in itertools.pairwise(edges)]
            for future in futures:
                future.result()

    def posterior(
        self,
        v: ArrayLike,
        *,
        weights: bool = True,
        error_std: bool = True,
        workers: int | None = None,
    ) -> MixturePosterior:
        """The posterior mean, and optionally weights and error std, of pixel vectors.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel values; float32 stays float32, other real types give float64.
        weights, error_std : bool
            Whether to compute the posterior weights (..., K) and the posterior standard
            deviation (..., n).
        workers : int, optional
            Threads for large batches (default: the CPUs available).

        Returns
        -------
        MixturePosterior

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            As `Estimator.estimate`.
        """
        v = self._pixels(v)
        lead = v.shape[:-1]
        flat = np.ascontiguousarray(v.reshape(-1, self.m))
        out = np.empty((flat.shape[0], self.n), dtype=v.dtype)
        w = np.empty((flat.shape[0], self.K), dtype=v.dtype) if weights else None
        std = np.empty((flat.shape[0], self.n), dtype=v.dtype) if error_std else None
        self._run(flat, out, w, std, workers)
        return MixturePosterior(
            out.reshape(*lead, self.n),
            None if w is None else w.reshape(*lead, self.K),
            None if std is None else std.reshape(*lead, self.n),
        )

    def estimate(
        self, v: ArrayLike, *, out: NDArray[Any] | None = None, workers: int | None = None
    ) -> NDArray[Any]:
        """The posterior mean rho_hat = sum_k w_k(v) (W_k v + b_k).

        Parameters, returns and errors as `Estimator.estimate`.
        """
        v = self._pixels(v)
        shape = (*v.shape[:-1], self.n)
        if out is None:
            out = np.empty(shape, dtype=v.dtype)
        elif not (
            isinstance(out, np.ndarray)
            and out.shape == shape
            and out.dtype == v.dtype
            and out.flags.c_contiguous
            and out.flags.writeable
        ):
            raise ShapeError(
                f"out must be a writeable C-contiguous {v.dtype} array of shape {shape}, got "
                + (f"{out.dtype} {out.shape}" if isinstance(out, np.ndarray) else repr(out))
            )
        if np.may_share_memory(out, v):
            raise InvalidInputError("out must not share memory with the pixel values v")
        flat = np.ascontiguousarray(v.reshape(-1, self.m))
        self._run(flat, out.reshape(-1, self.n), None, None, workers)
        return out

    _ARRAYS = ("pi", "mu", "W", "b", "L", "E", "H_mu", "error_covariance")

    kind: ClassVar[str] = "mixture"
    describe: ClassVar[str] = "weighs K linear estimators per pixel"
    outputs: ClassVar[tuple[str, ...]] = ("weights", "error_std")
    maps: ClassVar[tuple[str, ...]] = ("brdf", "class", "weights", "uncertainty")
    layers: ClassVar[tuple[str, ...]] = ("class", "uncertainty")

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap:
        """Its per-pixel work on images (`models.estimators.maps`).

        ``brdf``: the posterior mean at the grid rows ``rows`` (all when None);
        ``class``: the component of the largest posterior weight; ``weights``: the K
        posterior weights; ``uncertainty``: the posterior error std, averaged over the
        angles. The component ``labels`` are in the metadata. ``headroom`` is not used
        (no product of one operator to bound).

        Examples
        --------
        >>> from models.estimators import train
        >>> H = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
        >>> sets = [np.array([[0.1, 0.2], [0.2, 0.1], [0.15, 0.1]]),
        ...         np.array([[0.8, 0.9], [0.9, 0.7], [0.7, 0.8]])]
        >>> mix = train('wiener_mixture', H, sets, {'sigma': 0.01})
        >>> v = np.asarray([H @ sets[0][0], H @ sets[1][0]], np.float32)
        >>> mix.pixel_map("class").rows(v).ravel().tolist()
        [0.0, 1.0]
        """
        if name not in self.maps:
            raise unknown_map(name, self.method, self.maps)
        metadata = {"labels": self.labels}
        if name == "class":
            scale = float(max(self.K - 1, 1))
            return function_map(("class",), self._classes, metadata=metadata, full_scale=scale)
        if name == "weights":
            return function_map(self.labels, self._posterior_weights, metadata=metadata)
        if name == "uncertainty":
            return function_map(("uncertainty",), self._uncertainty, metadata=metadata)
        index = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.intp)

        def brdf(v: NDArray[Any]) -> NDArray[Any]:
            return self.estimate(v, workers=1)[:, index]

        return function_map([f"{a:g}" for a in self.angles_deg[index]], brdf, metadata=metadata)

    def _classes(self, v: NDArray[Any]) -> NDArray[Any]:
        weights = self.posterior(v, error_std=False, workers=1).weights
        return np.argmax(weights, axis=1)

    def _posterior_weights(self, v: NDArray[Any]) -> NDArray[Any]:
        return self.posterior(v, error_std=False, workers=1).weights

    def _uncertainty(self, v: NDArray[Any]) -> NDArray[Any]:
        return self.posterior(v, weights=False, workers=1).error_std.mean(axis=1)

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """Relit values under T new illuminations: ``H_new rho_hat(v)`` per pixel.

        ``H_new`` (T, n) holds the system-matrix rows ``s l_new^t`` of the targets; the
        product with the posterior mean goes through a `LinearOperator`.

        Examples
        --------
        >>> from models.estimators import train
        >>> H = np.eye(2)
        >>> sets = [np.array([[0.1, 0.2], [0.2, 0.1]]), np.array([[0.8, 0.9], [0.9, 0.7]])]
        >>> mix = train('wiener_mixture', H, sets, {'sigma': 0.01})
        >>> v = np.array([[0.8, 0.9]], np.float32)
        >>> bool(np.allclose(mix.relighting([[1.0, 1.0]]).rows(v), mix.estimate(v).sum()))
        True
        """
        H_new = relighting_targets(H_new, self.n)
        operator = LinearOperator(H_new, None, np.float32)

        def relit(v: NDArray[Any]) -> NDArray[Any]:
            rho = np.asarray(self.estimate(v, workers=1), dtype=np.float32)
            return operator.apply(rho, np.empty((rho.shape[0], operator.k), np.float32))

        return function_map(target_names(H_new.shape[0]), relit)

    @property
    def predicted_error_std(self) -> NDArray[np.float64]:
        """The predicted error's per-angle standard deviation (`error_std`)."""
        return self.error_std

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`'s answer with ``include``.

        The BRDF's n, K weights and n posterior error stds when asked for.

        Examples
        --------
        >>> from models.estimators import train
        >>> H = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
        >>> sets = [np.array([[0.1, 0.2], [0.2, 0.1], [0.15, 0.1]]),
        ...         np.array([[0.8, 0.9], [0.9, 0.7], [0.7, 0.8]])]
        >>> mix = train('wiener_mixture', H, sets, {'sigma': 0.01})
        >>> mix.answer_values(), mix.answer_values(frozenset({'weights', 'error_std'}))
        (2, 6)
        """
        weights = self.K if "weights" in include else 0
        error_std = self.n if "error_std" in include else 0
        return self.n + weights + error_std

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """The posterior mean as the shared result type (`models.estimators.kinds`).

        Parameters
        ----------
        v : (..., m) array_like
            Pixel vectors.
        include : frozenset of str
            Extra outputs (`outputs`): ``weights`` (..., K) (with ``components``, the
            labels) and ``error_std`` (..., n), the posterior's.
        saturation : None
            Not taken (an `InvalidInputError` when given).

        Returns
        -------
        Estimation
            Finite pixels whose estimate leaves the floating-point range raise
            `OverflowRangeError`.

        Examples
        --------
        >>> from models.estimators import train
        >>> H = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
        >>> sets = [np.array([[0.1, 0.2], [0.2, 0.1], [0.15, 0.1]]),
        ...         np.array([[0.8, 0.9], [0.9, 0.7], [0.7, 0.8]])]
        >>> mix = train('wiener_mixture', H, sets, {'sigma': 0.01})
        >>> e = mix.estimation(H @ sets[1][0], include=frozenset({'weights'}))
        >>> e.brdf.shape, e['components'], np.round(e['weights'], 3).tolist()
        ((2,), ['component 0', 'component 1'], [0.0, 1.0])
        """
        refuse_options(self.method, include, saturation, takes_include=True)
        posterior = self.posterior(
            v, weights="weights" in include, error_std="error_std" in include
        )
        brdf = posterior.brdf
        if not np.all(np.isfinite(brdf)):
            peak = float(np.max(np.abs(np.asarray(v))))
            raise OverflowRangeError(
                f"the pixel values reach magnitude {peak:.3g}, which this estimator takes "
                "beyond the floating-point range (the estimate would overflow); expected "
                "pixel values on the scale of the rig's",
                peak,
            )
        extras: dict[str, Any] = {}
        if posterior.weights is not None:
            extras.update(components=list(self.labels), weights=posterior.weights)
        if posterior.error_std is not None:
            extras["error_std"] = posterior.error_std
        return Estimation(brdf, extras)

    def linear_operator(self, dtype: Any = np.float32, rows: Any = None) -> None:
        """None: the posterior mean is not one linear map.

        Examples
        --------
        >>> from models.estimators import train
        >>> H = np.eye(2)
        >>> sets = [np.array([[0.1, 0.2], [0.2, 0.1]]), np.array([[0.8, 0.9], [0.9, 0.7]])]
        >>> train('wiener_mixture', H, sets, {'sigma': 0.01}).linear_operator() is None
        True
        """
        return None

    def to_stored(self) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        """Return the estimator's arrays and JSON-able metadata.

        Returns
        -------
        arrays : dict of str to ndarray
            ``pi`` (K,), ``mu`` (K, n), ``W`` (K, n, m), ``b`` (K, n), ``L`` (K, m, m),
            ``E`` (K, n, n), ``H_mu`` (K, m) and ``error_covariance`` (n, n).
        metadata : dict
            ``kind`` ("mixture"), ``method``, ``angles_deg``, ``noise``, ``labels`` and
            ``summary``.
        """
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        metadata = {
            "kind": "mixture",
            "method": self.method,
            "angles_deg": [float(x) for x in self.angles_deg],
            "noise": self.noise.to_spec(),
            "labels": list(self.labels),
            "summary": copy.deepcopy(self.summary),
        }
        return arrays, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> MixtureEstimator:
        """Rebuild an estimator from the output of `to_stored`.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a mixture estimator or a part is missing.
        """
        kind = metadata.get("kind") if isinstance(metadata, Mapping) else None
        if kind != "mixture":
            raise InvalidInputError(f"stored estimator is of kind {kind!r}, expected 'mixture'")
        missing = [k for k in cls._ARRAYS if k not in arrays]
        missing += [k for k in ("angles_deg", "labels", "summary") if k not in metadata]
        if missing:
            raise InvalidInputError(f"stored mixture estimator lacks {missing}")
        return cls(
            **{name: arrays[name] for name in cls._ARRAYS},
            angles_deg=metadata["angles_deg"],
            noise=noise_from_spec(metadata.get("noise")),
            summary=metadata["summary"],
            labels=tuple(metadata["labels"]),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MixtureEstimator):
            return NotImplemented
        return (
            self.noise == other.noise
            and self.summary == other.summary
            and self.labels == other.labels
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in (*self._ARRAYS, "angles_deg")
            )
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"MixtureEstimator(K={self.K}, n={self.n}, m={self.m}, "
            f"noise={self.noise.to_spec()!r}, predicted_rmse={self.predicted_rmse:.4g})"
        )


register_kind("mixture", MixtureEstimator.from_stored)
