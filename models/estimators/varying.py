"""Estimators that vary across the image under near LEDs: each pixel's own, exactly.

With ``camera.pixel_size_cm`` every pixel is its own point x on z = 0 (docs/method.md,
'Hemisphere rigs'), lit by each LED from its own direction and distance, so its own
estimator is W(x) = S H(x)^t (H(x) S H(x)^t + R_nn(x))^-1, b(x)
(`models.near_field.NearFieldEstimator`). This kind applies it at every pixel without
forming W(x): f = S H(x)^t y + b, y = (H(x) S H(x)^t + R_nn(x))^-1 v, one m x m solve a
pixel (factored once for its colour channels), through
`models.near_field.NearFieldEstimator.estimate_image` on tiles of the window: an LED
whose ray stays in one triangle of the domain over a tile has a row of H(x) affine in x
times its irradiance, so H S H^t and S H^t y are products with the tile's constant
matrices, and only the few rays that cross a triangle's edge are split per pixel. The
estimate is each pixel's own, to the rounding of the solve.

Interpolating estimators between anchor points instead does not reach 1 %: the
per-pixel system is ill-conditioned (~1e6) and the estimate moves ~1 % per 0.03-0.3 cm
as the rays cross the domain's triangle edges, so W(x) D(x) trained at anchors and
interpolated bilinearly (each LED's irradiance D(x) factored out exactly) was 2.6-33 %
off at 9-65 anchors a side on a 15-degree domain (49 LEDs 30-40 cm from a 13 cm object),
and an anchor's factorization as the preconditioner of the pixel's solve does not
converge (the spectral radius of I - G(a)^-1 G(x) exceeds 2 within 0.1 cm).
``python -m benchmarks.bench_near_field`` prints this path's time beside the general
per-pixel path's and the deviation of both from estimators trained at each pixel.

Offers
------
- `VaryingEstimator`: a `models.estimators.BrdfEstimator` kind (``near_field``). Without
  a position (the pixel-vector estimate, `relighting(...).rows`) it is the estimator of
  the principal point (the origin of the object's frame); its maps located on an image
  (`models.estimators.maps.PixelMap.at` with a `PixelWindow`) are each pixel's. Its one
  extra output, ``error_std`` (also a map), is the posterior error std per direction:
  the principal point's without a position, each pixel's own at a window
  (`models.near_field_error`: ~m^2 n multiply-adds a pixel, so it is computed where asked
  for, e.g. `models.estimators.estimation_at` of a pixel).
- `vary_across_image(base, near, pixel_size_cm, principal_point_px)`: the kind from the
  principal point's estimator and the per-pixel factor (`models.near_field`).

Reference: the patent's eq. 22 at each pixel's own H(x).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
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
    function_map,
    relighting_targets,
    unknown_map,
)
from models.near_field import NearFieldEstimator
from models.near_field_error import near_field_error_std

__all__ = ["VaryingEstimator", "vary_across_image"]

Array = NDArray[np.float64]

TOLERANCE = 0.01
"""The relative deviation |f - f_x| / |f_x| allowed from each pixel's own estimate."""

_BLOCK = (16, 256)
"""Rows and columns of a window estimated at once (their fields bound the work memory)."""


@dataclass(frozen=True, eq=False)
class VaryingEstimator:
    """The estimator of each pixel's own point, applied exactly at every pixel.

    Parameters
    ----------
    base : Estimator
        The principal point's estimator (the origin's): what a pixel vector without a
        position gets, and the source of the kind's description and predicted error.
    near : NearFieldEstimator
        The per-pixel factor: each pixel's own estimator.
    pixel_size_cm : float
        The camera's pixel on the object.
    principal_point_px : (cx, cy) or None
        The camera's principal point (None: the image's centre).
    tolerance : float
        The relative deviation allowed from each pixel's own estimate (kept in the stored
        form; the estimate is each pixel's own to the solve's rounding, far inside it).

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

    kind = "near_field"
    outputs: tuple[str, ...] = ("error_std",)
    maps: tuple[str, ...] = ("brdf", "error_std")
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

    def estimation(
        self,
        v: ArrayLike,
        *,
        include: frozenset[str] = frozenset(),
        saturation: float | None = None,
    ) -> Estimation:
        """The principal point's estimate of pixel vectors without a position; with
        ``include={"error_std"}`` its posterior error std per direction (..., n)."""
        result = self.base.estimation(v, include=include - {"error_std"}, saturation=saturation)
        if "error_std" not in include:
            return result
        std = np.broadcast_to(self.base.predicted_error_std, np.shape(result.brdf))
        return Estimation(result.brdf, {**result.extras, "error_std": std.copy()})

    def answer_values(self, include: frozenset[str] = frozenset()) -> int:
        """Numbers per pixel vector of `estimation`: the field's n (and n error stds)."""
        return self.n * (2 if "error_std" in include else 1)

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
        if name == "error_std":
            return self._error_std_map()
        base = self.base.pixel_map(name, rows, headroom=headroom)
        if rows is None:
            return self._located(base, None)
        return self._located(base, np.eye(self.near.n)[np.asarray(rows, dtype=np.intp)])

    def relighting(self, H_new: ArrayLike, *, headroom: float = 1.0) -> PixelMap:
        """Relit values ``s l_new^t f`` under T new illuminations, each pixel's `at` a
        window."""
        targets = relighting_targets(H_new, self.near.n)
        return self._located(self.base.relighting(targets, headroom=headroom), targets)

    def _error_std_map(self) -> PixelMap:
        """The posterior error std (n per pixel vector): the principal point's, each
        pixel's own `at` a window (`models.near_field_error`)."""
        names = tuple(f"{a:g}" for a in self.angles_deg)
        principal = self.base.predicted_error_std.astype(np.float32)

        def everywhere(v: NDArray[Any]) -> NDArray[Any]:
            return np.broadcast_to(principal, (len(v), self.n))

        def located(window: PixelWindow) -> PixelMap:
            def own(v: NDArray[Any]) -> NDArray[Any]:
                std = near_field_error_std(self.near, self._points(window))
                return np.repeat(std, window.channels, axis=0)

            return function_map(names, own)

        map_ = function_map(names, everywhere)
        return PixelMap(map_.names, map_.rows, map_.columns, located=located)

    def _points(self, window: PixelWindow) -> Array:
        """(P, 2) surface points (cm) of the window's pixel centres."""
        rows, cols = window.image_shape
        cx, cy = (
            ((cols - 1) / 2.0, (rows - 1) / 2.0)
            if self.principal_point_px is None
            else self.principal_point_px
        )
        centres, p = window.pixel_centres(), self.pixel_size_cm
        return np.column_stack(((centres[:, 0] - cx) * p, (cy - centres[:, 1]) * p))

    def _located(self, base: PixelMap, B_out: Array | None) -> PixelMap:
        """``base`` without a position; at a window, B_out f(x) of each pixel's x (B_out
        None: the field f(x) itself)."""
        k = self.near.n if B_out is None else B_out.shape[0]

        def located(window: PixelWindow) -> PixelMap:
            def columns(v: NDArray[Any], out: NDArray[Any]) -> None:
                target = out.reshape(k, window.height, window.width, window.channels)
                if not np.shares_memory(target, out):  # a strided buffer: write it back
                    self._apply(window, B_out, v, target)
                    out[...] = target.reshape(out.shape)
                    return
                self._apply(window, B_out, v, target)

            def rows(v: NDArray[Any]) -> NDArray[Any]:
                out = np.empty((k, v.shape[0]), np.float32)
                columns(np.asarray(v).T, out)
                return out.T

            return PixelMap(base.names, rows, columns, None, dict(base.metadata), base.full_scale)

        return PixelMap(
            base.names, base.rows, base.columns, None, dict(base.metadata), base.full_scale,
            located,
        )  # fmt: skip

    def _apply(
        self, window: PixelWindow, B_out: Array | None, v: NDArray[Any], out: NDArray[Any]
    ) -> None:
        """out (k, h, w, C) = B_out f of the window's columns v (m, h w C), pixel q // C,
        each pixel's own estimate, in blocks of `_BLOCK` pixels."""
        h, w, C = window.height, window.width, window.channels
        values = np.asarray(v).T.reshape(h, w, C, self.near.m)
        rows, cols = window.image_shape
        cx, cy = (
            ((cols - 1) / 2.0, (rows - 1) / 2.0)
            if self.principal_point_px is None
            else self.principal_point_px
        )
        if window.centres is not None:  # a sample of pixels anywhere: each through its rows
            points = np.repeat(self._points(window), C, axis=0)
            f = self.near.estimate(values.reshape(-1, self.near.m), points)
            f = f if B_out is None else f @ B_out.T
            out[...] = f.T.reshape(out.shape)
            return
        s = window.step
        # window pixel (i, j) is at full-resolution ((left + j + 0.5) s - 0.5, ...): a block
        # from (r0, c0) is an image of pixel s p with this principal point
        cx_w, cy_w = (cx + 0.5) / s - 0.5 - window.left, (cy + 0.5) / s - 0.5 - window.top
        for r0 in range(0, h, _BLOCK[0]):
            for c0 in range(0, w, _BLOCK[1]):
                block = (slice(r0, r0 + _BLOCK[0]), slice(c0, c0 + _BLOCK[1]))
                f = self.near.estimate_image(
                    values[block], self.pixel_size_cm * s, (cx_w - c0, cy_w - r0)
                )  # (bh, bw, C, n)
                if B_out is not None:
                    f = f @ B_out.T
                out[(slice(None), *block)] = np.moveaxis(f, -1, 0)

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
