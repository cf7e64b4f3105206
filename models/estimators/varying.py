"""Estimators that vary across the image under near LEDs: anchors, interpolated.

With ``camera.pixel_size_cm`` every pixel is its own point x on z = 0 (docs/method.md,
'Hemisphere rigs'), lit by each LED from its own direction and distance, so its own
estimator is W(x), b(x) (`models.near_field.NearFieldEstimator.estimators_at`). This kind
trains W(x) D(x) and b(x) at a grid of anchor points over the image, D(x) = diag(H(x) 1)
each illumination's irradiance (factored out exactly: it changes 1.2-3.3x across a 13 cm
object under LEDs 30-40 cm away), and interpolates them bilinearly, so a pixel's estimate
is f = sum_c w_c(x) (W D)_c D(x)^-1 v + b_c: per cell of anchors one product of the
pixel batch with the cell's four corners, then the blend.

The density is chosen from an error bound measured after training: anchors per side
double (3, 5, 9, 17, ...) until the interpolated estimate of a probe field (the prior's
leading component) at the centres of the cells, where bilinear interpolation is worst,
is within a quarter of the tolerance of each point's own estimator. The estimate moves with the rays
across the domain's directions (their splitting kinks where a ray crosses a triangle's
edge), so the density needed grows with the domain's resolution: when the anchors would
be as dense as the pixels, or exceed ``max_anchor_bytes``, the pixels are their own
anchors (each pixel's own estimator, exact, at the cost of one m x m solve per pixel).

Offers
------
- `VaryingEstimator`: a `models.estimators.BrdfEstimator` kind (``near_field``). Without
  a position (the pixel-vector estimate, `relighting(...).rows`) it is the estimator of
  the principal point (the origin of the object's frame); its maps located on an image
  (`models.estimators.maps.PixelMap.at` with a `PixelWindow`) are each pixel's.
- `vary_across_image(base, near, pixel_size_cm, principal_point_px)`: the kind from the
  principal point's estimator and the per-pixel factor (`models.near_field`).
- `AnchorGrid`, `anchor_grid(near, shape, pixel_size_cm, principal_point_px)`: the anchors
  of one image shape, with their measured error.

Reference: the patent's eq. 22 at each anchor; bilinear interpolation of the estimator
between them.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from threading import Lock
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import positive
from models.errors import InvalidInputError
from models.estimators.kinds import Estimation, estimator_from_stored, register_kind
from models.estimators.linear import Estimator
from models.estimators.maps import (
    PixelMap,
    PixelWindow,
    relighting_targets,
    unknown_map,
)
from models.near_field import NearFieldEstimator, pixel_points

__all__ = ["AnchorGrid", "VaryingEstimator", "anchor_grid", "vary_across_image"]

Array = NDArray[np.float64]

TOLERANCE = 0.01
"""The relative deviation |f - f_x| / |f_x| allowed from each pixel's own estimate."""

MAX_ANCHOR_BYTES = 256 * 2**20
"""The anchors' W D (float32) of one image shape; denser grids use the pixels' own."""

_SAFETY = 4.0
"""The probe's deviation accepted: a quarter of the tolerance (in the tests the prior's
fields deviated up to 3.2 times more than its leading component)."""
_CHECKS = 64
_SHAPES = 4


@dataclass(frozen=True)
class AnchorGrid:
    """Anchors over one image: W(a) D(a) and b(a) on a grid of points a.

    Attributes
    ----------
    xs, ys : (gx,), (gy,) ndarray
        The anchors' coordinates in cm (x to the right, y up).
    WD : (gy gx, n, m) float32 ndarray
        W(a) diag(H(a) 1), anchors row-major from the first of ``ys``.
    b : (gy gx, n) ndarray
        b(a).
    deviation : float
        The worst measured |f - f_x| / |f_x| at the cells' centres (0 for pixel anchors).
    exact : bool
        The pixels are their own anchors: each pixel's own estimator, no grid.

    Examples
    --------
    >>> grid = AnchorGrid(np.zeros(2), np.zeros(3), np.zeros((6, 1, 1), np.float32),
    ...                   np.zeros((6, 1)), 0.0)
    >>> grid.count, grid.exact
    (6, False)
    """

    xs: Array
    ys: Array
    WD: NDArray[np.float32]
    b: Array
    deviation: float
    exact: bool = False

    @property
    def count(self) -> int:
        """The number of anchors."""
        return int(self.xs.size * self.ys.size)


def anchor_grid(
    near: NearFieldEstimator,
    shape: tuple[int, int],
    pixel_size_cm: float,
    principal_point_px: tuple[float, float] | None = None,
    *,
    tolerance: float = TOLERANCE,
    max_anchor_bytes: int = MAX_ANCHOR_BYTES,
    seed: int = 0,
) -> AnchorGrid:
    """Train anchors over an image of ``shape`` at the density the error bound needs.

    Parameters
    ----------
    near : NearFieldEstimator
        The per-pixel factor.
    shape : (H, W)
        The image (full resolution).
    pixel_size_cm, principal_point_px
        The camera (`models.near_field.pixel_points`).
    tolerance : float
        The relative deviation allowed; the grid is accepted at a quarter of it.
    max_anchor_bytes : int
        The most memory of the anchors' W D; beyond it the pixels are their own.
    seed : int
        The probe fields' seed.

    Returns
    -------
    AnchorGrid

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import PointLight
    >>> from models.near_field import train_near_field
    >>> rig = [PointLight((10.0 * x, 5.0, 30.0), mu=1.0) for x in (-1, 0, 1)]
    >>> near = train_near_field("wiener", rig, hemisphere(30), np.eye(29) + 0.5,
    ...                         {"sigma": 1e-3})
    >>> grid = anchor_grid(near, (40, 60), 0.05)
    >>> grid.count < 40 * 60, grid.deviation <= 0.005
    (True, True)
    """
    rows, cols = (int(k) for k in shape)
    corners = pixel_points((rows, cols), pixel_size_cm, principal_point_px)
    x0, x1 = corners[0, 0, 0], corners[0, -1, 0]
    y0, y1 = corners[-1, 0, 1], corners[0, 0, 1]
    per_anchor = near.n * near.m * 4
    rng = np.random.default_rng(seed)
    # the probe: the prior's leading component (B's columns are S's eigenvectors,
    # ascending, scaled by the square roots of the eigenvalues), the typical field
    z = np.zeros((near.B.shape[1], 1))
    z[-1] = 1.0
    g = 3
    while True:
        gx, gy = min(g, cols), min(g, rows)
        if (gx == cols and gy == rows) or gx * gy * per_anchor > max_anchor_bytes:
            return _pixel_anchors(near)
        xs, ys = np.linspace(x0, x1, gx), np.linspace(y0, y1, gy)
        grid = _trained(near, xs, ys)
        deviation = _deviation(near, grid, z, rng)
        if deviation <= tolerance / _SAFETY:
            return AnchorGrid(grid.xs, grid.ys, grid.WD, grid.b, deviation)
        g = 2 * g - 1


def _pixel_anchors(near: NearFieldEstimator) -> AnchorGrid:
    empty = np.zeros(0)
    return AnchorGrid(empty, empty, np.zeros((0, near.n, near.m), np.float32), empty, 0.0, True)


def _trained(near: NearFieldEstimator, xs: Array, ys: Array) -> AnchorGrid:
    """W(a) D(a), b(a) at every anchor of the grid xs by ys."""
    X, Y = np.meshgrid(xs, ys)
    points = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    WD = np.empty((len(points), near.n, near.m), np.float32)
    b = np.empty((len(points), near.n))
    step = max(1, 2_000_000 // (near.n * near.m))
    for start in range(0, len(points), step):
        block = slice(start, start + step)
        W, b[block], d = near.estimators_at(points[block])
        WD[block] = W * d[:, None, :]
    return AnchorGrid(xs, ys, WD, b, np.inf)


def _deviation(near: NearFieldEstimator, grid: AnchorGrid, z: Array, rng: Any) -> float:
    """The worst |f - f_x| / |f_x| of probe fields B z + mu at the cells' centres (a
    sample of them)."""
    cx = (grid.xs[:-1] + grid.xs[1:]) / 2 if grid.xs.size > 1 else grid.xs
    cy = (grid.ys[:-1] + grid.ys[1:]) / 2 if grid.ys.size > 1 else grid.ys
    X, Y = np.meshgrid(cx, cy)
    points = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    if len(points) > _CHECKS:
        points = points[rng.choice(len(points), _CHECKS, replace=False)]
    W, b, d = near.estimators_at(points)
    fields = near.B @ z + near.mu[:, None]  # (n, K)
    worst = 0.0
    for p, x in enumerate(points):
        v = near.system_matrix(x) @ fields  # (m, K)
        exact = W[p] @ v + b[p][:, None]
        ours = _interpolate(grid, np.eye(near.n), x[None, :2], v / d[p][:, None], 1)
        scale = np.maximum(np.linalg.norm(exact, axis=0), np.finfo(float).tiny)
        worst = max(worst, float((np.linalg.norm(ours - exact, axis=0) / scale).max()))
    return worst


def _cells(grid: AnchorGrid, xy: Array) -> tuple[NDArray[np.intp], Array]:
    """Each point's four corner anchors (Q, 4) and bilinear weights (Q, 4)."""
    axes = []
    for coordinate, nodes in ((xy[:, 0], grid.xs), (xy[:, 1], grid.ys)):
        if nodes.size == 1:
            i0 = np.zeros(len(coordinate), np.intp)
            axes.append((i0, i0, np.zeros(len(coordinate))))
            continue
        i0 = np.clip(np.searchsorted(nodes, coordinate) - 1, 0, nodes.size - 2)
        t = np.clip((coordinate - nodes[i0]) / (nodes[i0 + 1] - nodes[i0]), 0.0, 1.0)
        axes.append((i0, i0 + 1, t))
    (i0, i1, tx), (j0, j1, ty) = axes
    gx = grid.xs.size
    corners = np.column_stack((j0 * gx + i0, j0 * gx + i1, j1 * gx + i0, j1 * gx + i1))
    weights = np.column_stack(((1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty))
    return corners, weights


def _interpolate(grid: AnchorGrid, B_out: Array, xy: Array, u: Array, repeat: int) -> Array:
    """sum_c w_c (B_out (W D)_c u + B_out b_c) for columns u (m, Q), Q = P * repeat."""
    corners, weights = _cells(grid, xy)
    cell = corners[:, 0]
    k = B_out.shape[0]
    out = np.empty((k, u.shape[1]))
    order = np.argsort(cell, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(cell[order]) != 0])
    for first, last in zip(starts, np.r_[starts[1:], len(order)], strict=True):
        pixels = order[first:last]
        c = corners[pixels[0]]
        corner_maps = np.einsum("kn,cnm->ckm", B_out, grid.WD[c]).reshape(4 * k, -1)
        offsets = grid.b[c] @ B_out.T  # (4, k)
        columns = (pixels[:, None] * repeat + np.arange(repeat)).ravel()
        w = np.repeat(weights[pixels], repeat, axis=0)  # (q, 4)
        y = (corner_maps @ u[:, columns]).reshape(4, k, -1)
        out[:, columns] = np.einsum("ckq,qc->kq", y, w) + offsets.T @ w.T
    return out


@dataclass(frozen=True, eq=False)
class VaryingEstimator:
    """The estimator of each pixel's own point, from anchors over the image.

    Parameters
    ----------
    base : Estimator
        The principal point's estimator (the origin's): what a pixel vector without a
        position gets, and the source of the kind's description and predicted error.
    near : NearFieldEstimator
        The per-pixel factor the anchors are trained from.
    pixel_size_cm : float
        The camera's pixel on the object.
    principal_point_px : (cx, cy) or None
        The camera's principal point (None: the image's centre).
    tolerance : float
        The relative deviation allowed from each pixel's own estimate.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import PointLight
    >>> from models.near_field import train_near_field
    >>> from models.estimators import train
    >>> from models.domain import system_matrix
    >>> rig = [PointLight((10.0 * x, 5.0, 30.0), mu=1.0) for x in (-1, 0, 1)]
    >>> F = np.eye(29) + 0.5
    >>> base = train("wiener", system_matrix(rig, hemisphere(30)), F, {"sigma": 1e-3})
    >>> near = train_near_field("wiener", rig, hemisphere(30), F, {"sigma": 1e-3})
    >>> est = vary_across_image(base, near, 0.05)
    >>> pm = est.pixel_map("brdf").at(PixelWindow((40, 60), 0, 0, 40, 60))
    >>> pm.rows(np.full((2400, 3), 1e-3, np.float32)).shape
    (2400, 29)
    """

    base: Estimator
    near: NearFieldEstimator
    pixel_size_cm: float
    principal_point_px: tuple[float, float] | None = None
    tolerance: float = TOLERANCE
    _grids: OrderedDict[tuple[int, int], AnchorGrid] = field(
        default_factory=OrderedDict, repr=False
    )
    _lock: Lock = field(default_factory=Lock, repr=False)

    kind = "near_field"
    outputs: tuple[str, ...] = ()
    maps: tuple[str, ...] = ("brdf",)
    layers: tuple[str, ...] = ()

    @property
    def method(self) -> str:  # type: ignore[override]
        """The training method (``wiener`` or ``wiener_affine``)."""
        return self.base.method

    @property
    def m(self) -> int:
        """The number of illuminations."""
        return self.base.m

    @property
    def n(self) -> int:
        """The number of domain directions."""
        return self.base.n

    @property
    def W(self) -> Array:  # noqa: N802 (the paper's symbol)
        """The principal point's W."""
        return self.base.W

    @property
    def b(self) -> Array:
        """The principal point's b."""
        return self.base.b

    @property
    def noise(self) -> Any:
        """The noise model."""
        return self.base.noise

    @property
    def summary(self) -> dict[str, Any]:
        """The principal point's training summary."""
        return self.base.summary

    @property
    def describe(self) -> str:
        """How it estimates, for messages."""
        return "estimates each pixel with the estimator of its own point under near lights"

    @property
    def angles_deg(self) -> Array:
        """The domain's indices (as the base estimator's)."""
        return self.base.angles_deg

    @property
    def predicted_rmse(self) -> float:
        """The principal point's predicted RMSE."""
        return self.base.predicted_rmse

    @property
    def predicted_error_std(self) -> Array:
        """The principal point's predicted error per direction."""
        return self.base.predicted_error_std

    def grid(self, shape: tuple[int, int]) -> AnchorGrid:
        """The anchors of an image shape (trained on first use, then kept)."""
        key = (int(shape[0]), int(shape[1]))
        with self._lock:
            hit = self._grids.get(key)
            if hit is not None:
                self._grids.move_to_end(key)
                return hit
        grid = anchor_grid(
            self.near, key, self.pixel_size_cm, self.principal_point_px, tolerance=self.tolerance
        )
        with self._lock:
            self._grids[key] = grid
            while len(self._grids) > _SHAPES:
                self._grids.popitem(last=False)
        return grid

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """The principal point's estimate of pixel vectors without a position."""
        return self.base.estimation(v, include=include, saturation=saturation)

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`: the field's n."""
        return self.base.answer_values(include)

    def linear_operator(self, dtype: Any = np.float32) -> Any:
        """The principal point's `LinearOperator` (its W is the one ``/matrix`` shows)."""
        return self.base.linear_operator(dtype)

    def pixel_map(
        self, name: str = "brdf", rows: ArrayLike | None = None, *, headroom: float = 1.0
    ) -> PixelMap:
        """The field at the domain's ``rows``: the principal point's, each pixel's `at` a
        window of an image."""
        if name not in self.maps:
            raise unknown_map(name, self.method, self.maps)
        index = np.arange(self.near.n) if rows is None else np.asarray(rows, dtype=np.intp)
        base = self.base.pixel_map(name, rows, headroom=headroom)
        return self._located(base, np.eye(self.near.n)[index])

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """Relit values ``s l_new^t f`` under T new illuminations, each pixel's `at` a
        window."""
        targets = relighting_targets(H_new, self.near.n)
        return self._located(self.base.relighting(targets, headroom=headroom), targets)

    def _located(self, base: PixelMap, B_out: Array) -> PixelMap:
        """``base`` without a position; at a window, B_out f(x) of each pixel's x."""

        def located(window: PixelWindow) -> PixelMap:
            grid = self.grid(window.image_shape)
            centres = window.pixel_centres()  # (P, 2): col, row at full resolution
            points = self._points(window.image_shape, centres)
            C = window.channels

            def columns(v: NDArray[Any], out: NDArray[Any]) -> None:
                out[...] = self._apply(grid, B_out, points, np.asarray(v, np.float64), C)

            def rows(v: NDArray[Any]) -> NDArray[Any]:
                out = np.empty((B_out.shape[0], v.shape[0]), np.float32)
                columns(np.asarray(v).T, out)
                return out.T

            return PixelMap(base.names, rows, columns, None, dict(base.metadata), base.full_scale)

        return PixelMap(
            base.names, base.rows, base.columns, None, dict(base.metadata), base.full_scale,
            located,
        )  # fmt: skip

    def _apply(self, grid: AnchorGrid, B_out: Array, points: Array, v: Array, C: int) -> Array:
        """B_out f of columns v (m, P C), pixel q // C at points[q // C]."""
        if grid.exact:  # each pixel's own estimator, through the per-pixel factor
            out = np.empty((B_out.shape[0], v.shape[1]))
            for c in range(C):
                out[:, c::C] = B_out @ self.near.estimate(v[:, c::C].T, points).T
            return out
        d = self.near.row_sums(points)  # (P, m): D(x) factored out exactly
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(d > 0, 1.0 / d, 0.0)
        return _interpolate(grid, B_out, points[:, :2], v * np.repeat(scale, C, axis=0).T, C)

    def _points(self, shape: tuple[int, int], centres: Array) -> Array:
        rows, cols = shape
        cx, cy = (
            ((cols - 1) / 2.0, (rows - 1) / 2.0)
            if self.principal_point_px is None
            else self.principal_point_px
        )
        p = self.pixel_size_cm
        return np.column_stack(
            ((centres[:, 0] - cx) * p, (cy - centres[:, 1]) * p, np.zeros(len(centres)))
        )

    def to_stored(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """The stored form: the base's arrays and the factor's (``near_B``, ``near_mu``);
        metadata ``kind`` ("near_field"), ``base``, ``near`` and ``camera``."""
        base_arrays, base_metadata = self.base.to_stored()
        near_arrays, near_metadata = self.near.to_stored()
        arrays = {**base_arrays, **{f"near_{k}": a for k, a in near_arrays.items()}}
        camera: dict[str, Any] = {"pixel_size_cm": self.pixel_size_cm}
        if self.principal_point_px is not None:
            camera["principal_point_px"] = list(self.principal_point_px)
        metadata = {
            "kind": self.kind,
            "method": self.method,
            "base": base_metadata,
            "near": near_metadata,
            "camera": camera,
            "tolerance": self.tolerance,
        }
        return arrays, copy.deepcopy(metadata)

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> VaryingEstimator:
        """Rebuild a stored varying estimator (see `to_stored`)."""
        missing = [k for k in ("base", "near", "camera") if k not in metadata]
        if missing or metadata.get("kind") != "near_field":
            raise InvalidInputError(f"not a stored near_field estimator (missing {missing})")
        base = estimator_from_stored(
            {k: a for k, a in arrays.items() if not k.startswith("near_")}, metadata["base"]
        )
        if not isinstance(base, Estimator):
            raise InvalidInputError("a near_field estimator's base must be linear")
        near = NearFieldEstimator.from_stored(
            {k[5:]: a for k, a in arrays.items() if k.startswith("near_")}, metadata["near"]
        )
        camera = metadata["camera"]
        principal = camera.get("principal_point_px")
        return cls(
            base,
            near,
            positive(camera.get("pixel_size_cm"), "pixel_size_cm"),
            None if principal is None else (float(principal[0]), float(principal[1])),
            float(metadata.get("tolerance", TOLERANCE)),
        )


def vary_across_image(
    base: Estimator,
    near: NearFieldEstimator,
    pixel_size_cm: float,
    principal_point_px: tuple[float, float] | None = None,
    *,
    tolerance: float = TOLERANCE,
) -> VaryingEstimator:
    """The varying kind from the principal point's estimator and the per-pixel factor.

    Raises
    ------
    InvalidInputError
        A base of another grid size or method than the factor's.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import PointLight
    >>> from models.near_field import train_near_field
    >>> from models.estimators import train
    >>> from models.domain import system_matrix
    >>> rig, F = [PointLight((0.0, 5.0, 30.0))], np.eye(29) + 0.5
    >>> base = train("wiener", system_matrix(rig, hemisphere(30)), F, {"sigma": 1e-3})
    >>> near = train_near_field("wiener", rig, hemisphere(30), F, {"sigma": 1e-3})
    >>> vary_across_image(base, near, 0.1).kind
    'near_field'
    """
    if base.n != near.n or base.m != near.m or base.method != near.method:
        raise InvalidInputError(
            f"the principal point's estimator ({base.method}, {base.m} x {base.n}) does not "
            f"match the per-pixel factor ({near.method}, {near.m} x {near.n})"
        )
    return VaryingEstimator(
        base, near, positive(pixel_size_cm, "pixel_size_cm"), principal_point_px, tolerance
    )


register_kind("near_field", VaryingEstimator.from_stored)
