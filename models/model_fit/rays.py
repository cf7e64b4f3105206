"""A hemisphere rig's exact rays, precomputed once per rig for the model fit.

The fit on a hemisphere rig (`models.model_fit.hemisphere`) evaluates a family's lobe on
every (pixel, ray) for the normals of each Newton step, and sums the rays into pixel
values ``v = s A f(w)``. Both have parts that depend on the rig only:

- the geometry (`models.reflectance.geometry.direction_geometry`): the half vector's
  direction ``s = w + c``, ``|s|``, ``w . c`` are the rays' and the camera's; per normal
  n only the dot products ``n . w``, ``n . s`` and ``n . c`` remain (one small matrix
  product each), and ``|n x s|^2 = |n|^2 |s|^2 - (n . s)^2``;
- the sum over rays: every ray belongs to one illumination (`models.domain.ray_matrix`),
  so ``f @ (s A)^t`` is a weighted sum over each illumination's run of rays (a product
  by the irradiances when each illumination has one ray, as with directional lights)
  rather than an (m, K) matrix product.

Reference: docs/method.md, Hemisphere rigs.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from models.model_fit.kernels import FloatArray
from models.reflectance.geometry import GRAZING

__all__: list[str] = []


class _Rays:
    """The rays (K, 3) of a rig with their irradiances ``sA`` (m, K), for one camera.

    ``geometry(normals)`` is `direction_geometry` of the rays for unit normals (P, 3)
    (arrays (P, K)); ``sum(f)`` is ``f @ sA.T`` for ray values f (..., K) (``sA`` None:
    directions without irradiances, the geometry only).
    """

    def __init__(self, ray_w: FloatArray, sA: FloatArray | None, camera: FloatArray) -> None:
        self.w_t = np.ascontiguousarray(ray_w.T)  # (3, K)
        s = ray_w + camera  # along the half vector, |s| = 2 cos_b
        self.s_t = np.ascontiguousarray(s.T)
        self.s2 = np.einsum("kd,kd->k", s, s)
        self.s_len = np.sqrt(self.s2)
        self.cos_b = 0.5 * self.s_len
        self.w_c = ray_w @ camera
        self.camera = camera
        self.kind = "none"  # no irradiances: the geometry only
        if sA is None:
            return
        self.A_t = np.ascontiguousarray(sA.T)  # (K, m): the general sum
        self.m, K = sA.shape
        owner = np.argmax(sA > 0, axis=0)  # the illumination of each ray
        mine = sA[owner, np.arange(K)]
        single = np.count_nonzero(sA, axis=0) <= 1
        runs = np.all(np.diff(owner) >= 0) and np.unique(owner).size == self.m
        self.kind = "matrix"
        if bool(np.all(single)) and runs and K > 0:
            self.E = mine  # (K,) each ray's irradiance, times s
            if sA.shape[1] == self.m:
                self.kind = "diagonal"
            else:
                self.kind = "runs"
                self.starts = np.flatnonzero(np.r_[True, np.diff(owner) > 0])

    def sum(self, f: FloatArray) -> FloatArray:
        """Pixel values ``f @ sA.T`` (..., m) of ray values f (..., K)."""
        if self.kind == "diagonal":
            return f * self.E
        if self.kind == "runs":
            return np.add.reduceat(f * self.E, self.starts, axis=-1)
        return f @ self.A_t

    def geometry(self, normals: FloatArray) -> _RayGeometry:
        """`direction_geometry` of every (pixel, ray) for unit normals (P, 3), computed
        lazily: a lobe reads only the angles it needs (Ward two of the eight)."""
        return _RayGeometry(self, normals)


class _RayGeometry:
    """The attributes of `DirectionGeometry` (P, K) for fixed rays and unit normals,
    each computed when first read; normal-incidence values where a ray is not visible."""

    def __init__(self, rays: _Rays, normals: FloatArray) -> None:
        self._rays = rays
        self._raw_cos_i = normals @ rays.w_t  # (P, K)
        self._raw_cos_o = (normals @ rays.camera)[:, None]  # (P, 1)
        self._normals = normals
        self.visible = (self._raw_cos_i > GRAZING) & (self._raw_cos_o > GRAZING)
        self._everywhere = bool(self.visible.all())

    def _seen(self, values: FloatArray, hidden: float) -> FloatArray:
        values = np.broadcast_to(values, self.visible.shape)
        return values if self._everywhere else np.where(self.visible, values, hidden)

    @cached_property
    def _n_s(self) -> FloatArray:
        return self._normals @ self._rays.s_t

    @cached_property
    def cos_i(self) -> FloatArray:
        return self._seen(self._raw_cos_i, 1.0)

    @cached_property
    def cos_o(self) -> FloatArray:
        return self._seen(self._raw_cos_o, 1.0)

    @cached_property
    def cos_h(self) -> FloatArray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return self._seen(self._n_s / self._rays.s_len, 1.0)

    @cached_property
    def tan2_h(self) -> FloatArray:
        n_s = self._n_s
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # |n x s|^2 by Lagrange's identity (|n| = 1): its rounding, |s|^2 eps, is far
            # below the lobes' widths squared; clipped at 0
            return self._seen(np.maximum(self._rays.s2 - n_s * n_s, 0.0) / (n_s * n_s), 0.0)

    @cached_property
    def cos_b(self) -> FloatArray:
        return self._seen(self._rays.cos_b, 1.0)

    @cached_property
    def tan2_i(self) -> FloatArray:
        cos_i = self._raw_cos_i
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._seen(1.0 / (cos_i * cos_i) - 1.0, 0.0)

    @cached_property
    def tan2_o(self) -> FloatArray:
        cos_o = self._raw_cos_o
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._seen(np.maximum(1.0 - cos_o * cos_o, 0.0) / (cos_o * cos_o), 0.0)

    @cached_property
    def tangent_dot(self) -> FloatArray:
        return self._seen(self._rays.w_c - self._raw_cos_i * self._raw_cos_o, 0.0)
