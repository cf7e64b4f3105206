"""The trained linear estimator rho_hat = W v + b as a value: `Estimator`.

Its matrix, offset, grid, method, noise model, training summary and predicted error;
applied through `models.estimators.operator.LinearOperator`, stored as arrays and JSON
metadata (`Estimator.to_stored`, `Estimator.from_stored`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, pixel_vectors
from models.errors import InvalidInputError, ShapeError, UnknownNameError
from models.estimators.kinds import Estimation, refuse_options, register_kind
from models.estimators.maps import (
    PixelMap,
    operator_map,
    relighting_targets,
    target_names,
    unknown_map,
)
from models.estimators.operator import LinearOperator, default_workers
from models.estimators.solve import _error_std, _predicted_rmse
from models.grid import AngleGrid
from models.noise import NoiseModel, noise_from_spec
from models.relighting import relighting_operator

__all__ = ["Estimator"]


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    array = np.array(array, dtype=np.float64, copy=True, order="C")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Estimator:
    """A trained linear estimator rho_hat = W v + b.

    Parameters
    ----------
    W : (n, m) array_like
        The estimation matrix.
    b : (n,) array_like
        The offset (zero except for ``wiener_affine``).
    angles_deg : (n,) array_like or AngleGrid
        The incidence angles of the estimated BRDF, in degrees.
    method : str
        The training method, a key of `METHODS`.
    noise : NoiseModel or mapping or None
        The noise model assumed in training (its JSON form is accepted).
    summary : dict
        JSON-able training summary: ``sample_count``, ``condition_number_H``,
        ``condition_number_system``, ``rank_H``, ``max_condition_number``, ``prior``,
        ``m``, ``n``, ``predicted_rmse``.
    error_covariance : (n, n) or (n,) array_like
        The predicted error covariance under the training prior, or only its diagonal
        (the per-angle error variances) for large domains
        (`models.estimators.methods.FULL_COVARIANCE_MAX_N`).

    The arrays are stored as read-only float64 copies. Two estimators are equal when
    all their parts are.

    Examples
    --------
    >>> W = Estimator(np.eye(2), np.zeros(2), [0.0, 10.0], 'inverse', None, {}, np.zeros((2, 2)))
    >>> W.estimate(np.array([[1.0, 2.0]], dtype=np.float32))
    array([[1., 2.]], dtype=float32)
    >>> W.m, W.n, W.predicted_rmse
    (2, 2, 0.0)
    """

    W: NDArray[np.float64]
    b: NDArray[np.float64]
    angles_deg: NDArray[np.float64]
    method: str
    noise: NoiseModel
    summary: dict[str, Any]
    error_covariance: NDArray[np.float64]
    _operator: dict[Any, LinearOperator] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        W = finite_array(self.W, "estimator matrix W")
        if W.ndim != 2 or 0 in W.shape:
            raise ShapeError(f"estimator matrix W must be a non-empty (n, m) matrix, got {W.shape}")
        n = W.shape[0]
        b = finite_array(self.b, "estimator offset b")
        if b.shape != (n,):
            raise ShapeError(
                f"estimator offset b must have shape ({n},) for W {W.shape}, got {b.shape}"
            )
        angles = (
            self.angles_deg.degrees if isinstance(self.angles_deg, AngleGrid) else self.angles_deg
        )
        angles = finite_array(angles, "estimator angles_deg")
        if angles.shape != (n,):
            raise ShapeError(
                f"estimator angles_deg must have shape ({n},) for W {W.shape}, got {angles.shape}"
            )
        E = finite_array(self.error_covariance, "estimator error_covariance")
        if E.shape not in ((n, n), (n,)):
            raise ShapeError(
                f"estimator error_covariance must have shape ({n}, {n}) (or ({n},), its "
                f"diagonal), got {E.shape}"
            )
        from models.estimators.methods import METHODS  # the methods module builds Estimators

        if not isinstance(self.method, str) or self.method not in METHODS:
            raise UnknownNameError(
                f"unknown estimator method {self.method!r}; expected one of {list(METHODS)}"
            )
        if not isinstance(self.summary, Mapping):
            raise InvalidInputError(f"estimator summary must be a mapping, got {self.summary!r}")
        W, b = _read_only(W), _read_only(b)
        set_(self, "W", W)
        set_(self, "b", b)
        set_(self, "angles_deg", _read_only(angles))
        set_(self, "error_covariance", _read_only(E))
        set_(self, "noise", noise_from_spec(self.noise))
        set_(self, "summary", copy.deepcopy(dict(self.summary)))
        # the operands of the product, cast once per dtype
        set_(
            self,
            "_operator",
            {np.dtype(t): LinearOperator(W, b, t) for t in (np.float32, np.float64)},
        )

    @property
    def n(self) -> int:
        """int: the number of angles of the estimated BRDF."""
        return int(self.W.shape[0])

    @property
    def m(self) -> int:
        """int: the number of illuminations (pixel values per estimate)."""
        return int(self.W.shape[1])

    @property
    def error_std(self) -> NDArray[np.float64]:
        """(n,) ndarray: the predicted standard deviation of the error at each angle."""
        return _error_std(self.error_covariance)

    @property
    def predicted_rmse(self) -> float:
        """float: the predicted RMSE over the angles, sqrt(trace(E) / n)."""
        return _predicted_rmse(self.error_covariance)

    def estimate(
        self,
        v: ArrayLike,
        *,
        out: NDArray[Any] | None = None,
        workers: int | None = None,
        overflow: Literal["inf", "raise"] = "inf",
    ) -> NDArray[Any]:
        """Estimate BRDFs from pixel values: rho_hat = W v + b.

        Parameters
        ----------
        v : (..., m) array_like
            Pixel values, one vector of m values per pixel on the last axis. float32 stays
            float32 (computed with a float32 copy of W); other real types give float64.
        out : (..., n) ndarray, optional
            A C-contiguous array of the result's shape and dtype to write into (reusing
            one avoids the page faults of a fresh allocation for large batches).
        workers : int, optional
            Threads to use for large batches (default: the CPUs available). The matrix
            product releases the GIL, so the threads run in parallel.
        overflow : {"inf", "raise"}
            What a product that leaves the floating-point range gives: inf, or an
            `OverflowRangeError` (`LinearOperator.apply`).

        Returns
        -------
        rho_hat : (..., n) ndarray
            The estimated BRDFs on `angles_deg` (inf where finite pixel values are so
            large that the product leaves the floating-point range).

        Raises
        ------
        OverflowRangeError
            With ``overflow="raise"``, if the product leaves the floating-point range.
        ShapeError
            If the last axis of `v` does not hold m values.
        NonFiniteError
            If `v` holds NaN or inf.
        InvalidInputError
            If `v` is not real-valued.
        """
        v = pixel_vectors(v if isinstance(v, np.ndarray) else np.asarray(v), self.m)
        m = self.m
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
        self._operator[v.dtype].apply(
            v.reshape(-1, m),
            out.reshape(-1, self.n),
            workers=default_workers() if workers is None else max(1, int(workers)),
            overflow=overflow,
        )
        return out

    kind: ClassVar[str] = "linear"
    describe: ClassVar[str] = "applies one linear map per pixel"
    outputs: ClassVar[tuple[str, ...]] = ()
    maps: ClassVar[tuple[str, ...]] = ("brdf", "coefficients")
    layers: ClassVar[tuple[str, ...]] = ()

    @property
    def predicted_error_std(self) -> NDArray[np.float64]:
        """The predicted error's per-angle standard deviation (`error_std`)."""
        return self.error_std

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap:
        """Its per-pixel work on images (`models.estimators.maps`).

        ``brdf``: W v + b at the grid rows ``rows`` (all when None); ``coefficients``: the
        pixel vector itself (m values, from which the BRDF at any angle is one dot
        product), with ``W`` and ``b`` (of ``rows``) in its metadata.

        Examples
        --------
        >>> W = Estimator(np.eye(2), np.ones(2), [0, 10], 'inverse', None, {}, np.zeros((2, 2)))
        >>> W.pixel_map("brdf", [1]).rows(np.array([[3.0, 4.0]], np.float32)).tolist()
        [[5.0]]
        >>> W.pixel_map("coefficients").metadata["b"].tolist()
        [1.0, 1.0]
        """
        if name not in self.maps:
            raise unknown_map(name, self.method, self.maps)
        index = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.intp)
        if name == "coefficients":
            metadata = {"W": self.W[index], "b": self.b[index]}
            names = [f"v {i}" for i in range(self.m)]
            return operator_map(names, np.eye(self.m), headroom=headroom, metadata=metadata)
        names = [f"{a:g}" for a in self.angles_deg[index]]
        return operator_map(names, self.W[index], self.b[index], headroom=headroom)

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """Relit values under T new illuminations: ``(H_new W) v + H_new b``, one product.

        ``H_new`` (T, n) holds the system-matrix rows ``s l_new^t`` of the targets on the
        estimator's grid (`models.relighting.relighting_operator`).

        Examples
        --------
        >>> W = Estimator(np.eye(2), np.zeros(2), [0, 10], 'inverse', None, {}, np.zeros((2, 2)))
        >>> W.relighting([[0.5, 0.5]]).rows(np.array([[2.0, 4.0]], np.float32)).tolist()
        [[3.0]]
        """
        A, c = relighting_operator(relighting_targets(H_new, self.n), self.W, self.b)
        return operator_map(target_names(A.shape[0]), A, c, headroom=headroom)

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`'s answer: the BRDF's n.

        Examples
        --------
        >>> W = Estimator(np.eye(2), np.zeros(2), [0, 10], 'inverse', None, {}, np.zeros((2, 2)))
        >>> W.answer_values()
        2
        """
        return self.n

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """The estimate as the shared result type (`models.estimators.kinds`).

        Parameters
        ----------
        v : (..., m) array_like
            Pixel vectors.
        include, saturation
            Not taken by a linear estimator (an `InvalidInputError` when given).

        Returns
        -------
        Estimation
            The BRDFs; no extras. Finite pixels whose estimate leaves the floating-point
            range raise `OverflowRangeError` (the operator's overflow rule).

        Examples
        --------
        >>> W = Estimator(np.eye(2), np.zeros(2), [0, 10], 'inverse', None, {}, np.zeros((2, 2)))
        >>> W.estimation([1.0, 2.0]).brdf.tolist()
        [1.0, 2.0]
        """
        refuse_options(self.method, include, saturation)
        return Estimation(self.estimate(v, overflow="raise"))

    def linear_operator(
        self, dtype: Any = np.float32, rows: NDArray[Any] | None = None, *, headroom: float = 1.0
    ) -> LinearOperator:
        """The estimator's `LinearOperator` W v + b (its grid rows `rows`, default all).

        Examples
        --------
        >>> W = Estimator(np.eye(2), np.ones(2), [0, 10], 'inverse', None, {}, np.zeros((2, 2)))
        >>> op = W.linear_operator(np.float64, np.array([1]))
        >>> op.apply(np.array([[3.0, 4.0]]), np.empty((1, 1))).tolist()
        [[5.0]]
        """
        if rows is None and headroom == 1.0 and np.dtype(dtype) in self._operator:
            return self._operator[np.dtype(dtype)]
        W, b = (self.W, self.b) if rows is None else (self.W[rows], self.b[rows])
        return LinearOperator(W, b, dtype, headroom=headroom)

    def to_stored(self) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        """Return the estimator's arrays and JSON-able metadata.

        Returns
        -------
        arrays : dict of str to ndarray
            ``W`` (n, m), ``b`` (n,) and ``error_covariance`` (n, n), or (n,) when only
            its diagonal is kept.
        metadata : dict
            ``kind`` ("linear"), ``method``, ``angles_deg``, ``noise`` (its JSON form) and
            ``summary``.
        """
        arrays = {"W": self.W, "b": self.b, "error_covariance": self.error_covariance}
        metadata = {
            "kind": "linear",
            "method": self.method,
            "angles_deg": [float(x) for x in self.angles_deg],
            "noise": self.noise.to_spec(),
            "summary": copy.deepcopy(self.summary),
        }
        return arrays, metadata

    @classmethod
    def from_stored(cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]) -> Estimator:
        """Rebuild an estimator from the output of `to_stored`.

        Parameters
        ----------
        arrays : mapping of str to array_like
            ``W`` (n, m), ``b`` (n,) and ``error_covariance`` (n, n), or (n,) when only
            its diagonal is kept.
        metadata : mapping
            ``kind`` (must be ``"linear"``), ``method``, ``angles_deg``, ``summary`` and
            optionally ``noise`` (its JSON form; absent or null for none).

        Returns
        -------
        Estimator
            Equal to the estimator that was stored.

        Raises
        ------
        InvalidInputError
            If the metadata is not of a linear estimator or a part is missing.
        """
        kind = metadata.get("kind") if isinstance(metadata, Mapping) else None
        if kind != "linear":
            raise InvalidInputError(f"stored estimator is of kind {kind!r}, expected 'linear'")
        missing = [k for k in ("W", "b", "error_covariance") if k not in arrays]
        missing += [k for k in ("method", "angles_deg", "summary") if k not in metadata]
        if missing:
            raise InvalidInputError(f"stored linear estimator lacks {missing}")
        return cls(
            W=arrays["W"],
            b=arrays["b"],
            angles_deg=metadata["angles_deg"],
            method=metadata["method"],
            noise=noise_from_spec(metadata.get("noise")),
            summary=metadata["summary"],
            error_covariance=arrays["error_covariance"],
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Estimator):
            return NotImplemented
        return (
            self.method == other.method
            and self.noise == other.noise
            and self.summary == other.summary
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in ("W", "b", "angles_deg", "error_covariance")
            )
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"Estimator(method={self.method!r}, n={self.n}, m={self.m}, "
            f"noise={self.noise.to_spec()!r}, predicted_rmse={self.predicted_rmse:.4g})"
        )


register_kind("linear", Estimator.from_stored)
