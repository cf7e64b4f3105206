"""Normals and albedo maps of a stack, fast: one small GEMM and a compiled per-pixel kernel.

`models.field_refine.refine_normals_at_lights` refines normals by Lambertian least
squares on what each of a rig's m lights sees of a pixel's field, started from the
field's first moment (`models.field_maps.normals_albedo_from_moments`). Both inputs are
linear in the field, so for a linear estimator ``f = W v + b`` they are linear in the
pixel's m values: with ``R = [A; average]`` ((3 + m, n): the moment operator
`models.field_maps.moment_operator` over the lights' `LightView.average`),

    [M; g] = (R W) v + R b,

one (3 + m) x m product per pixel, and the field (n values) is never formed. The
nonlinear rest (the moment's clipped-cosine correction, then the masked 3 x 3 least
squares, repeated until the mask stops changing) is O(m) per pixel and runs in a kernel
compiled by numba, in float32, one pixel at a time (the sums made once at the start
normal, then updated by the lights whose mask entry changed).

Offers
------
- `LightNormals(view, domain, ...)`: the kernel prepared for a rig (its lights, domain,
  camera and the refinement's parameters); ``operator`` is R, ``from_values(values)``
  answers normals and albedo of rows ``[M; g]`` (an estimator's ``relighting(R)``), and
  ``of_pixels(v, W, b)`` those of pixel values through a linear estimator, in
  cache-sized blocks (the GEMM by BLAS, the kernel on every core).

The answers are `refine_normals_at_lights`' (started from the moment's normals) within
float32 rounding; a pixel whose mask sits on a boundary (a light's cosine within rounding
of ``shadow_cos`` or of the mirror cone) may take the other side
(tests/models/test_light_normals.py compares both paths on synthetic stacks).
`python -m benchmarks.bench_fieldmaps` prints this path's Mpx/s beside the NumPy one's:
on a 49-light dome (3-degree domain, two cores at load 15) 1.0 Mpx per CPU s (0.3 Mpx/s
wall) where the service's path (`refine_normals` on the 101 seen directions) took 0.14
and `refine_normals_at_lights` 0.30, in the same process; its normals within 0.034 degree
of the latter's (float32 solves there, float64 here). On DiLiGenT's ball
(benchmarks/bench_realdata.py) 2.40 degrees, as `refine_normals_at_lights`. The goal of
10 Mpx/s is not reached: the kernel takes about 1 CPU microsecond per pixel.

Reference: as `models.field_refine` (R. J. Woodham, Optical Engineering 19(1), 1980).
"""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._jit import cached_njit
from models.directions import DirectionSet
from models.errors import InvalidInputError, ShapeError
from models.estimators.operator import default_workers, run_in_shares
from models.field_maps import _TABLE_SIZE, _tilt_table, moment_operator
from models.field_refine import (
    _MIN_DIRECTIONS,
    _RCOND,
    LightView,
    _camera,
    _parameters,
    _values,
)

__all__ = ["LightNormals"]

_BLOCK_ROWS = 4096
"""Pixels per block of `LightNormals.of_pixels` (its (3 + m) values per pixel, 850 kB for
49 lights, stay in a core's L2 between the products and the kernel); each core takes a
share of the blocks."""

_BLAS_ONE_THREAD = 1 << 18
"""OpenBLAS runs a GEMM of at most this many multiply-adds on the calling thread: the
blocks' products go in chunks of that size (threaded 4096-row products took 1.6 CPU s
per Mpx for 49 lights at load 9, against 0.12 in 100-row chunks)."""

_PARALLEL_ROWS = 4096
"""From this many rows on the kernel is split over the cores (threads: it releases the
GIL)."""

_TINY32 = float(np.finfo(np.float32).tiny)

_LIGHT_PAD = 32
"""The kernel's lights are padded to a multiple of this (LLVM vectorises the light loop
8 float32 wide, 4 interleaved)."""


@cached_njit(nogil=True, fastmath=True, inline="always")
def _start_normal(M, table, inv_step):  # type: ignore[no-untyped-def]
    """The moment's unit normal (`normals_albedo_from_moments`' correction) of one
    moment M (3,), in float64."""
    x, y, z = np.float64(M[0]), np.float64(M[1]), np.float64(M[2])
    last = table.shape[0] - 1
    planar = math.sqrt(x * x + y * y)
    length = math.sqrt(planar * planar + z * z)
    position = min(planar / max(length + z, 1e-300) * inv_step, last)
    index = int(position)
    frac = position - index
    after = min(index + 1, last)
    cos_t = table[index, 0] + frac * (table[after, 0] - table[index, 0])
    ratio = table[index, 1] + frac * (table[after, 1] - table[index, 1])
    scale = 0.0
    if planar == 0.0:
        cos_t = 1.0
    else:
        scale = ratio / length
    inverse = 1.0 / math.sqrt((planar * scale) ** 2 + cos_t * cos_t)
    return x * scale * inverse, y * scale * inverse, cos_t * inverse


@cached_njit(nogil=True, fastmath=True, inline="always")
def _update(nx, ny, nz, c, lights, outer, shadow_cos, cos_mirror, g, keep, sums):  # type: ignore[no-untyped-def]
    """The mask at normal n into ``keep`` (m,) and the least squares' sums updated by the
    entries that changed; answers how many changed.

    Light i is kept where lit (``n . u_i > shadow_cos``) and outside the mirror cone
    (``r . u_i < cos_mirror``, ``r . u = 2 (n . c) (n . u) - c . u``). ``sums`` (10,):
    ``G``'s entries xx, xy, xz, yy, yz, zz and the count (``outer`` (7, m)), then
    ``y = sum q_i g_i L_i`` (``lights`` rows 4-6: ``q_i L_i``). One branch-free pass over
    the lights (it vectorises)."""
    a = np.float32(2.0 * (nx * c[0] + ny * c[1] + nz * c[2]))
    fx, fy, fz = np.float32(nx), np.float32(ny), np.float32(nz)
    ux, uy, uz, uc = lights[0], lights[1], lights[2], lights[3]
    qx, qy, qz = lights[4], lights[5], lights[6]
    o0, o1, o2, o3, o4, o5, o6 = (
        outer[0],
        outer[1],
        outer[2],
        outer[3],
        outer[4],
        outer[5],
        outer[6],
    )
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = changed = np.float32(0.0)
    for i in range(keep.shape[0]):
        d = fx * ux[i] + fy * uy[i] + fz * uz[i]
        kept = (d > shadow_cos) & (a * d - uc[i] < cos_mirror)
        delta = (np.float32(1.0) if kept else np.float32(0.0)) - keep[i]
        keep[i] += delta
        changed += abs(delta)
        s0 += delta * o0[i]
        s1 += delta * o1[i]
        s2 += delta * o2[i]
        s3 += delta * o3[i]
        s4 += delta * o4[i]
        s5 += delta * o5[i]
        s6 += delta * o6[i]
        dg = delta * g[i]
        s7 += dg * qx[i]
        s8 += dg * qy[i]
        s9 += dg * qz[i]
    sums[0] += s0
    sums[1] += s1
    sums[2] += s2
    sums[3] += s3
    sums[4] += s4
    sums[5] += s5
    sums[6] += s6
    sums[7] += s7
    sums[8] += s8
    sums[9] += s9
    return changed


@cached_njit(nogil=True, fastmath=True)
def _kernel(
    values, lights, outer, c, table, inv_step, cos_mirror, shadow_cos, iterations,
    min_count, rcond, normals, albedo,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """Normals (P, 3) and albedo (P,) of rows ``values`` (P, 3 + m), into the outputs.

    ``lights`` (7, m): the unit directions' x, y, z, ``c . u_i`` and ``q_i L_i``
    (float32); ``outer`` (7, m): ``q_i`` times xx, xy, xz, yy, yz, zz of ``L_i L_i^t``,
    and 1. The sums are made at the start normal, then updated by the lights whose mask
    entry changed (`_update`); a step that changes none ends the pixel's loop (the least
    squares depends on the mask only: that normal is the fixed point)."""
    m = values.shape[1] - 3
    keep = np.empty(lights.shape[1], dtype=np.float32)
    sums = np.empty(10, dtype=np.float32)
    g = np.zeros(lights.shape[1], dtype=np.float32)  # contiguous, padded as the lights
    for p in range(values.shape[0]):
        for i in range(m):
            g[i] = values[p, 3 + i]
        nx, ny, nz = _start_normal(values[p, :3], table, inv_step)
        keep[:] = 0.0
        sums[:] = 0.0
        _update(nx, ny, nz, c, lights, outer, shadow_cos, cos_mirror, g, keep, sums)
        for _ in range(iterations):
            A, B, C = np.float64(sums[0]), np.float64(sums[1]), np.float64(sums[2])
            D, E, F = np.float64(sums[3]), np.float64(sums[4]), np.float64(sums[5])
            A00 = D * F - E * E
            A01 = C * E - B * F
            A02 = B * E - C * D
            A11 = A * F - C * C
            A12 = B * C - A * E
            A22 = A * D - B * B
            det = A * A00 + B * A01 + C * A02
            trace = A + D + F
            if sums[6] < min_count or not det > rcond * trace * trace * trace:
                break  # keeps its normal (the next mask would be the same)
            y0, y1, y2 = np.float64(sums[7]), np.float64(sums[8]), np.float64(sums[9])
            bx = A00 * y0 + A01 * y1 + A02 * y2
            by = A01 * y0 + A11 * y1 + A12 * y2
            bz = A02 * y0 + A12 * y1 + A22 * y2
            size = math.sqrt(bx * bx + by * by + bz * bz)
            if not size > 0.0:
                break
            nx, ny, nz = bx / size, by / size, bz / size
            if _update(nx, ny, nz, c, lights, outer, shadow_cos, cos_mirror, g, keep, sums) == 0:
                break  # the same mask: this normal is the fixed point
        G0, G1, G2, G3, G4, G5 = sums[0], sums[1], sums[2], sums[3], sums[4], sums[5]
        den = (
            nx * (G0 * nx + 2.0 * (G1 * ny + G2 * nz)) + ny * (G3 * ny + 2.0 * G4 * nz)
            + G5 * nz * nz
        )  # fmt: skip
        num = nx * sums[7] + ny * sums[8] + nz * sums[9]
        normals[p, 0] = nx
        normals[p, 1] = ny
        normals[p, 2] = nz
        albedo[p] = num / den if den > 0.0 else num


class LightNormals:
    """Normals and albedo of pixels at a rig's lights, by the compiled kernel.

    Parameters
    ----------
    view : LightView
        The rig's lights on the domain (`models.field_refine.light_view`).
    domain : DirectionSet
        The incidence domain (its moment operator and calibration table).
    camera : (3,) array_like
        The direction towards the camera (normalised here).
    mirror_deg, shadow_cos, iterations
        As `models.field_refine.refine_normals`.

    Attributes
    ----------
    operator : (3 + m, n) ndarray
        ``R = [A; average]``: a field's moment and what each light sees of it; an
        estimator ``f = W v + b`` gives the kernel's rows as ``(R W) v + R b``.

    Raises
    ------
    InvalidInputError
        A domain that is not a `DirectionSet`, a parameter out of its range or a zero
        camera.

    Examples
    --------
    The Ward field of `refine_normals_at_lights`' example (diffuse 0.6, a lobe at a
    normal tilted 30 degrees), seen by a 49-light dome:

    >>> from models.directions import distribution, hemisphere
    >>> from models.field_refine import light_view
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> t, phi = np.radians(np.arange(10, 80, 10)), np.radians(np.arange(0, 360, 52))
    >>> d = np.stack([np.outer(np.sin(t), np.cos(phi)), np.outer(np.sin(t), np.sin(phi)),
    ...               np.outer(np.cos(t), np.ones(7))], axis=-1).reshape(-1, 3)
    >>> view = light_view(np.stack([distribution(domain, [x], [1.0]) for x in d]), domain)
    >>> n = np.array([0.5, 0.0, np.sqrt(0.75)])
    >>> f = reflectance_field("ward", domain.vectors, n, rho_d=0.6, rho_s=0.05, alpha=0.2)
    >>> fast = LightNormals(view, domain)
    >>> normal, albedo = fast.from_values(fast.operator @ f)
    >>> bool(np.degrees(np.arccos(normal @ n)) < 1.0), round(float(albedo), 2)
    (True, 0.6)
    """

    def __init__(
        self,
        view: LightView,
        domain: DirectionSet,
        *,
        camera: ArrayLike = (0.0, 0.0, 1.0),
        mirror_deg: float = 40.0,
        shadow_cos: float = 0.1,
        iterations: int = 6,
    ) -> None:
        if not isinstance(domain, DirectionSet):
            raise InvalidInputError(
                f"normals need a DirectionSet domain, got {type(domain).__name__}"
            )
        c = _camera(camera)
        self.cos_mirror = _parameters(mirror_deg, shadow_cos, iterations)
        self.shadow_cos, self.iterations = float(shadow_cos), int(iterations)
        L, q = view.directions, view.weights
        self.m = int(L.shape[0])
        u = L / np.linalg.norm(L, axis=1, keepdims=True)
        qL = q[:, None] * L
        lights = np.vstack([u.T, u @ c, qL.T]).astype(np.float32)
        pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
        outer = np.stack([*(q * L[:, i] * L[:, j] for i, j in pairs), np.ones_like(q)])
        outer = outer.astype(np.float32)
        outer[np.abs(outer) < _TINY32 * 2**24] = 0  # as field_refine's (no subnormals)
        # padded with lights that are never kept (u = 0 is not lit, and they weigh 0) to
        # a multiple of the vector loop's width: the loop then has no scalar remainder
        # (17 of 49 lights ran scalar, the larger part of a pass)
        padded = -(-self.m // _LIGHT_PAD) * _LIGHT_PAD
        self._lights = np.zeros((7, padded), dtype=np.float32)
        self._outer = np.zeros((7, padded), dtype=np.float32)
        self._lights[:, : self.m], self._outer[:, : self.m] = lights, outer
        self._c = c
        step, table = _tilt_table(domain)
        self._table = np.ascontiguousarray(table[:2].T)  # (_TABLE_SIZE, 2): cos t, ratio
        self._inv_step = 1.0 / step
        assert self._table.shape[0] == _TABLE_SIZE
        self.operator = np.vstack([moment_operator(domain), view.average])
        self.operator.flags.writeable = False

    def from_values(self, values: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Unit normals (..., 3) and albedo (...) of rows ``[M; g]``, float32.

        Parameters
        ----------
        values : (..., 3 + m) array_like
            Per pixel the field's moment M and what the m lights see of it, g
            (``operator @ f``); computed in float32.

        Returns
        -------
        normals : (..., 3) ndarray
        albedo : (...) ndarray

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            Not ``3 + m`` real, finite values on the last axis.
        """
        g = _values(values, 3 + self.m, "moments and light values")
        batch = g.shape[:-1]
        rows = np.ascontiguousarray(g.reshape(-1, 3 + self.m), dtype=np.float32)
        normals = np.empty((rows.shape[0], 3), dtype=np.float32)
        albedo = np.empty(rows.shape[0], dtype=np.float32)
        self._run(rows, normals, albedo, default_workers())
        return normals.reshape(*batch, 3), albedo.reshape(batch)

    def of_pixels(
        self, v: ArrayLike, W: ArrayLike, b: ArrayLike | None = None
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Unit normals (P, 3) and albedo (P,) of pixel values through ``f = W v + b``.

        Parameters
        ----------
        v : (P, m) array_like
            Pixel values (float32 computes in float32, others are converted).
        W : (n, m) array_like
            The linear estimator.
        b : (n,) array_like, optional
            Its offset (default 0).

        Returns
        -------
        normals : (P, 3) ndarray
        albedo : (P,) ndarray

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            v not (P, m) finite reals or W, b of other shapes.
        """
        W64 = np.asarray(W, dtype=np.float64)
        if W64.shape != (self.operator.shape[1], self.m):
            raise ShapeError(f"W must be {(self.operator.shape[1], self.m)}, got {W64.shape}")
        b64 = np.zeros(W64.shape[0]) if b is None else np.asarray(b, dtype=np.float64)
        if b64.shape != (W64.shape[0],):
            raise ShapeError(f"b must be ({W64.shape[0]},), got {b64.shape}")
        pixels = _values(v, self.m, "pixel values")
        if pixels.ndim != 2:
            raise ShapeError(f"pixel values must be (P, {self.m}), got {pixels.shape}")
        # [v, 1] @ [(R W)^t; (R b)^t]: the offset inside the same GEMM
        T = np.vstack([(self.operator @ W64).T, self.operator @ b64]).astype(np.float32)
        P, m = pixels.shape
        normals = np.empty((P, 3), dtype=np.float32)
        albedo = np.empty(P, dtype=np.float32)
        chunk = max(16, _BLAS_ONE_THREAD // ((m + 1) * (m + 3)))

        def run(part: range) -> None:
            augmented = np.ones((_BLOCK_ROWS, m + 1), dtype=np.float32)
            rows = np.empty((_BLOCK_ROWS, m + 3), dtype=np.float32)
            for begin in part:
                stop = min(P, begin + _BLOCK_ROWS)
                size = stop - begin
                augmented[:size, :m] = pixels[begin:stop]
                for lo in range(0, size, chunk):
                    hi = min(size, lo + chunk)
                    np.matmul(augmented[lo:hi], T, out=rows[lo:hi])
                self._kernel(rows[:size], normals[begin:stop], albedo[begin:stop])

        starts = range(0, P, _BLOCK_ROWS)
        run_in_shares(run, starts)
        return normals, albedo

    def _kernel(
        self, rows: NDArray[np.float32], normals: NDArray[np.float32],
        albedo: NDArray[np.float32],
    ) -> None:  # fmt: skip
        _kernel(
            rows, self._lights, self._outer, self._c, self._table, self._inv_step,
            np.float32(self.cos_mirror), np.float32(self.shadow_cos), self.iterations,
            np.float32(_MIN_DIRECTIONS), _RCOND, normals, albedo,
        )  # fmt: skip

    def _run(
        self, rows: NDArray[np.float32], normals: NDArray[np.float32],
        albedo: NDArray[np.float32], workers: int,
    ) -> None:  # fmt: skip
        """The kernel over rows, split over `workers` threads."""

        def run(part: slice) -> None:
            self._kernel(rows[part], normals[part], albedo[part])

        P = rows.shape[0]
        if workers <= 1 or P < _PARALLEL_ROWS:
            run(slice(0, P))
            return
        edges = np.linspace(0, P, workers + 1).astype(np.int64)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, [slice(lo, hi) for lo, hi in itertools.pairwise(edges)]))
