"""What an estimator computes per pixel of an image: `PixelMap`, and how kinds build one.

Every kind of estimator (`models.estimators.kinds.BrdfEstimator`) hands out its per-pixel
work as a `PixelMap`: k named numbers per pixel vector, applied to pixel vectors in rows
(``v`` (P, m) -> (P, k)) and to image tiles in columns (``v`` (m, Q) -> ``out`` (k, Q)),
so that an image pipeline, a tile renderer or a pixel probe never asks which kind it
holds:

- ``pixel_map("brdf", rows)``: the BRDF at the grid angles ``rows``;
- ``pixel_map(name)`` for a name of the kind's ``maps`` (``coefficients`` of a linear
  estimator, ``class``/``weights``/``uncertainty`` of a mixture, ``parameters`` of a
  model fit) or of its ``layers`` (one number per pixel, with the value a display maps
  to full scale);
- ``relighting(H_new)``: the relit values ``s l_new^t rho_hat`` under T new illuminations,
  for a linear estimator one dot product with the pixel vector itself,
  ``(H_new W) v + H_new b`` (`models.relighting.relighting_operator`).

Two builders make them: `operator_map` (one `LinearOperator` product, under its overflow
rule) and `function_map` (any function of pixel rows, e.g. a posterior or a fit).

Reference: the patent's eqs. 1-5 (v_i = s rho^t l_i) applied to a new l_i.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import matrix
from models.errors import InvalidInputError, ShapeError
from models.estimators.operator import LinearOperator

__all__ = [
    "PixelMap",
    "PixelWindow",
    "function_map",
    "operator_map",
    "relighting_targets",
    "target_names",
    "unknown_map",
]

RowFunction = Callable[[NDArray[Any]], NDArray[Any]]
"""``function(v)``: the (P, k) outputs of P pixel vectors ``v`` (P, m)."""


@dataclass(frozen=True)
class PixelWindow:
    """Where the pixel vectors a map is applied to lie in their image.

    A window of ``height`` x ``width`` pixels from (``top``, ``left``) of an image (a
    pyramid level whose pixel is ``step`` x ``step`` full-resolution pixels), in rows of
    pixels, each pixel ``channels`` vectors in a row (the layout of image tiles:
    column q of a tile is pixel q // channels). A sample of scattered pixels gives their
    ``centres`` instead (`scattered`).

    Attributes
    ----------
    image_shape : (H, W)
        The full-resolution image.
    top, left, height, width : int
        The window, in pixels of its level.
    step : int
        Full-resolution pixels per pixel of the level, along each axis.
    channels : int
        Vectors per pixel.
    centres : (P, 2) ndarray, optional
        A sample's (col, row) pixel centres at full resolution, in its order (the
        rectangle is then 1 x P, unused).

    Examples
    --------
    >>> PixelWindow((4, 4), 1, 0, 1, 2, step=2).pixel_centres().tolist()
    [[0.5, 2.5], [2.5, 2.5]]
    """

    image_shape: tuple[int, int]
    top: int
    left: int
    height: int
    width: int
    step: int = 1
    channels: int = 1
    centres: NDArray[np.float64] | None = field(default=None, compare=False, repr=False)

    @classmethod
    def scattered(
        cls, image_shape: tuple[int, int], centres: ArrayLike, channels: int = 1
    ) -> PixelWindow:
        """The window of a sample of pixels at (col, row) ``centres`` (P, 2), full resolution.

        Examples
        --------
        >>> PixelWindow.scattered((4, 4), [[3.0, 0.0], [0.5, 2.5]]).pixel_centres().tolist()
        [[3.0, 0.0], [0.5, 2.5]]
        """
        points = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        return cls(image_shape, 0, 0, 1, len(points), 1, channels, points)

    def pixel_centres(self) -> NDArray[np.float64]:
        """(height width, 2) (col, row) of each pixel's centre at full resolution."""
        if self.centres is not None:
            return self.centres
        rows = (self.top + np.arange(self.height) + 0.5) * self.step - 0.5
        cols = (self.left + np.arange(self.width) + 0.5) * self.step - 0.5
        C, R = np.meshgrid(cols, rows)
        return np.column_stack((C.ravel(), R.ravel()))


@dataclass(frozen=True)
class PixelMap:
    """k named numbers per pixel vector, applied in rows or in image-tile columns.

    Attributes
    ----------
    names : tuple of str
        The k outputs, in order.
    rows : callable
        ``rows(v)``: ``v`` (P, m) float32 -> (P, k) float32. Results beyond the float
        range are inf (a display clips them).
    columns : callable
        ``columns(v, out)``: ``v`` (m, Q) float32, written into ``out`` (k, Q) float32 (a
        reused tile buffer). A linear map raises `models.errors.OverflowRangeError` for
        finite values whose results leave the float32 range (`LinearOperator`'s rule).
    affine : (A, c) or None
        The map as one affine product ``A v + c`` (A (k, m), c (k,), float64) when it is
        one `LinearOperator` product per pixel (cheap, and bounded by the overflow rule);
        None for a posterior or a fit per pixel. A caller composes it with other linear
        maps (e.g. fits of RTI bases to relit values) instead of applying it.
    metadata : mapping
        What a file of the map's outputs carries besides them (a mixture's component
        ``labels``, a fit's ``parameters``, ``family`` and ``families``, a linear
        estimator's ``W`` and ``b`` for its coefficients).
    full_scale : float or None
        The value a display maps to full scale (1 unless the layer says otherwise);
        None for a layer in the units of the pixel values (a fit's residual).
    located : callable or None
        ``located(window)``: the map of pixels at a `PixelWindow` of an image, for an
        estimator that varies across the image (near lights); None when every pixel
        has the same map. Callers go through `at`, which never asks.

    Examples
    --------
    >>> pm = operator_map(("sum",), np.array([[1.0, 1.0]]))
    >>> pm.k, pm.rows(np.ones((2, 2), np.float32)).tolist(), pm.linear
    (1, [[2.0], [2.0]], True)
    """

    names: tuple[str, ...]
    rows: RowFunction
    columns: Callable[[NDArray[Any], NDArray[Any]], None]
    affine: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    full_scale: float | None = 1.0
    located: Callable[[PixelWindow], PixelMap] | None = None

    def at(self, window: PixelWindow) -> PixelMap:
        """The map of the pixels of ``window`` (itself when it does not vary).

        Examples
        --------
        >>> pm = operator_map(("sum",), np.array([[1.0, 1.0]]))
        >>> pm.at(PixelWindow((2, 2), 0, 0, 2, 2)) is pm
        True
        """
        return self if self.located is None else self.located(window)

    @property
    def k(self) -> int:
        """The number of outputs per pixel vector."""
        return len(self.names)

    @property
    def linear(self) -> bool:
        """Whether the map is one affine product per pixel (`affine` is given)."""
        return self.affine is not None


def operator_map(
    names: Sequence[str],
    A: ArrayLike,
    c: ArrayLike | None = None,
    *,
    headroom: float = 1.0,
    metadata: Mapping[str, Any] | None = None,
    full_scale: float | None = 1.0,
) -> PixelMap:
    """The `PixelMap` of one affine product ``A v + c``, through a float32 `LinearOperator`.

    Parameters
    ----------
    names : sequence of str
        One name per row of ``A``.
    A : (k, m) array_like
        The map.
    c : (k,) array_like, optional
        The offset (zero when omitted).
    headroom : float
        Factor (>= 1) applied to the results afterwards (a channel gain), for the
        overflow rule (`LinearOperator`).
    metadata, full_scale
        As `PixelMap`.

    Returns
    -------
    PixelMap

    Examples
    --------
    >>> pm = operator_map(("a", "b"), np.array([[2.0, 0.0], [0.0, 1.0]]), np.array([0.0, 1.0]))
    >>> out = np.empty((2, 1), np.float32)
    >>> pm.columns(np.array([[1.0], [3.0]], np.float32), out)
    >>> out.ravel().tolist(), pm.linear
    ([2.0, 4.0], True)
    """
    A = matrix(A, "map A")
    c = np.zeros(A.shape[0]) if c is None else np.asarray(c, dtype=np.float64)
    if len(names) != A.shape[0] or c.shape != (A.shape[0],):
        raise ShapeError(f"{len(names)} names and an offset {c.shape} for a map {A.shape}")
    operator = LinearOperator(A, c, np.float32, headroom=headroom)

    def rows(v: NDArray[Any]) -> NDArray[Any]:
        v = np.ascontiguousarray(v, dtype=operator.dtype)
        out = np.empty((v.shape[0], operator.k), dtype=operator.dtype)
        return operator.apply(v, out)

    def columns(v: NDArray[Any], out: NDArray[Any]) -> None:
        operator.apply(v, out, layout="columns", overflow="raise")

    return PixelMap(tuple(names), rows, columns, (A, c), dict(metadata or {}), full_scale)


def function_map(
    names: Sequence[str],
    function: RowFunction,
    *,
    metadata: Mapping[str, Any] | None = None,
    full_scale: float | None = 1.0,
) -> PixelMap:
    """The `PixelMap` of a function of pixel rows (a posterior, a fit per pixel).

    Parameters
    ----------
    names : sequence of str
        The function's k outputs.
    function : callable
        ``function(v)``: (P, m) -> (P, k).
    metadata, full_scale
        As `PixelMap`.

    Returns
    -------
    PixelMap

    Examples
    --------
    >>> pm = function_map(("peak",), lambda v: v.max(axis=1, keepdims=True))
    >>> out = np.empty((1, 2), np.float32)
    >>> pm.columns(np.array([[1.0, 5.0], [3.0, 2.0]], np.float32), out)
    >>> out.tolist(), pm.linear
    ([[3.0, 5.0]], False)
    """
    k = len(names)

    def rows(v: NDArray[Any]) -> NDArray[Any]:
        return np.asarray(function(v), dtype=np.float32).reshape(-1, k)

    def columns(v: NDArray[Any], out: NDArray[Any]) -> None:
        out[...] = rows(v.T).T

    return PixelMap(tuple(names), rows, columns, None, dict(metadata or {}), full_scale)


def relighting_targets(H_new: ArrayLike, n: int) -> NDArray[np.float64]:
    """Check the system-matrix rows of T new illuminations against a grid of n angles.

    Parameters
    ----------
    H_new : (T, n) array_like
        Rows ``s l_new^t`` on the estimator's grid (`models.system.system_matrix`).
    n : int
        The estimator's grid size.

    Returns
    -------
    (T, n) ndarray

    Examples
    --------
    >>> relighting_targets([[0.0, 1.0]], 2).shape
    (1, 2)
    """
    H_new = matrix(H_new, "new system matrix H_new")
    if H_new.shape[1] != n:
        raise ShapeError(
            f"H_new must have one column per grid angle of the estimator (n = {n}), got "
            f"shape {H_new.shape}"
        )
    return H_new


def unknown_map(name: str, method: str, offered: Sequence[str]) -> InvalidInputError:
    """The error for a map or layer an estimator does not give (raise it).

    Examples
    --------
    >>> str(unknown_map("class", "wiener", ("brdf", "coefficients")))
    "'class' is not given by wiener estimators; they give brdf, coefficients"
    """
    return InvalidInputError(
        f"{name!r} is not given by {method} estimators; they give {', '.join(offered)}"
    )


def target_names(count: int) -> tuple[str, ...]:
    """Names of the outputs of a relighting under ``count`` targets.

    Examples
    --------
    >>> target_names(2)
    ('target 0', 'target 1')
    """
    return tuple(f"target {t}" for t in range(count))
