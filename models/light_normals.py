"""Normals and albedo maps of a stack, fast: small GEMMs fused with a compiled kernel.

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
normal, then updated by the lights whose mask entry changed; a step is first checked
for a change of the mask alone, which every pixel's last step is not).

Colour pixels (C vectors each): one normal per pixel, that of the channels' mean row
(the rows are linear in the field: the mean field's); one albedo per channel, the
Lambertian factor of that channel's row on that normal and its mask (docs/method.md,
Hemisphere rigs).

Offers
------
- `LightNormals(view, domain, ...)`: the kernel prepared for a rig (its lights, domain,
  camera and the refinement's parameters); ``operator`` is R;
  ``from_values(values)`` answers normals and albedo of rows ``[M; g]``;
  ``of_map(values_map, v, channels=C)`` those of pixel vectors through any estimator's
  map of R (``estimator.relighting(R)``: a linear one's product is fused with the
  kernel, 64 rows at a time so that BLAS runs on the calling thread and the rows stay in
  L1, the blocks shared by the cores); ``of_pixels(v, W, b)`` the same for a bare
  linear map; ``of_fields(fields)`` those of fields already estimated.
- `light_normals(H, domain, camera)`: the `LightNormals` of a rig's system matrix.

The answers are `refine_normals_at_lights`' (started from the moment's normals) within
float32 rounding; a pixel whose mask sits on a boundary (a light's cosine within rounding
of ``shadow_cos`` or of the mirror cone) may take the other side
(tests/models/test_light_normals.py compares both paths on synthetic stacks, colour
ones too). `python -m benchmarks.bench_fieldmaps` prints this path's Mpx/s beside the
NumPy one's. On DiLiGenT's ball (benchmarks/bench_realdata.py) 2.40 degrees, as
`refine_normals_at_lights`. The goal of 10 Mpx/s (49 lights, two cores) is not reached:
the GEMM alone takes about 0.14 CPU microseconds per pixel at the load measured, and the
kernel (2.6 mask passes per pixel on average over 64 padded lights) as much again or
more.

Reference: as `models.field_refine` (R. J. Woodham, Optical Engineering 19(1), 1980).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._jit import cached_njit
from models.directions import DirectionSet
from models.errors import InvalidInputError, ShapeError
from models.estimators.maps import PixelMap
from models.estimators.operator import run_in_shares
from models.field_maps import _TABLE_SIZE, _tilt_table, moment_operator
from models.field_refine import (
    _MIN_DIRECTIONS,
    _RCOND,
    LightView,
    _camera,
    _parameters,
    _values,
    light_view,
)

__all__ = ["LightNormals", "light_normals"]

_BLOCK_ROWS = 4096
"""Pixels per block of `LightNormals.of_pixels` (its (3 + m) values per pixel, 850 kB for
49 lights, stay in a core's L2 between the products and the kernel); each core takes a
share of the blocks."""

_BLAS_ONE_THREAD = 1 << 18
"""OpenBLAS runs a GEMM of at most this many multiply-adds on the calling thread: the
kernel's products go in chunks of that size or less (threaded 4096-row products took
0.69 CPU s per Mpx for 49 lights at load 8, against 0.14 in 32-64-row chunks)."""

_CHUNK_ROWS = 64
"""Most rows per chunk of the fused kernel (`_fused`): the chunk's (3 + m) values per
row stay in L1 between their GEMM and the kernel (32-96 rows measured alike)."""

_PARALLEL_ROWS = 4096
"""From this many pixels on the kernel is split over the cores (threads: it releases
the GIL)."""

_TINY32 = float(np.finfo(np.float32).tiny)

_LIGHT_PAD = 32
"""The kernel's lights are padded to a multiple of this (LLVM vectorises the light loop
8 float32 wide, 4 interleaved)."""


@cached_njit(nogil=True, fastmath=True, inline="always")
def _start_normal(Mx, My, Mz, table, inv_step):  # type: ignore[no-untyped-def]
    """The moment's unit normal (`normals_albedo_from_moments`' correction) of one
    moment (Mx, My, Mz), in float64."""
    x, y, z = np.float64(Mx), np.float64(My), np.float64(Mz)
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


@cached_njit(nogil=True, fastmath=True, inline="always")
def _flips(nx, ny, nz, c, lights, shadow_cos, cos_mirror, keep):  # type: ignore[no-untyped-def]
    """How many lights' mask entries at normal n differ from ``keep``: the mask alone
    (4 of `_update`'s 16 loads per light), so that a step that changes no entry (every
    pixel's last) costs a fraction of an update."""
    a = np.float32(2.0 * (nx * c[0] + ny * c[1] + nz * c[2]))
    fx, fy, fz = np.float32(nx), np.float32(ny), np.float32(nz)
    ux, uy, uz, uc = lights[0], lights[1], lights[2], lights[3]
    changed = np.float32(0.0)
    for i in range(keep.shape[0]):
        d = fx * ux[i] + fy * uy[i] + fz * uz[i]
        kept = (d > shadow_cos) & (a * d - uc[i] < cos_mirror)
        changed += abs((np.float32(1.0) if kept else np.float32(0.0)) - keep[i])
    return changed


@cached_njit(nogil=True, fastmath=True, inline="always")
def _pixel(
    values, first, channels, lights, outer, c, table, inv_step, cos_mirror, shadow_cos,
    iterations, min_count, rcond, g, keep, sums, normals, albedo, p,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """Normal ``normals[p]`` and per-channel albedo ``albedo[p]`` of one pixel: the rows
    ``values[first : first + channels]`` (3 + m each: M, then what the lights see).

    The normal is that of the channels' mean row (the rows are linear in the field, so
    that of the mean field); each channel's albedo is the Lambertian factor on that
    normal over its mask, ``sum_i keep_i q_i g_ci (n . L_i) / n^t G n``. ``g``, ``keep``
    (padded lights) and ``sums`` (10,) are the caller's scratch."""
    m = values.shape[1] - 3
    weight = np.float32(1.0 / channels)
    M0 = M1 = M2 = np.float32(0.0)
    for ch in range(channels):
        M0 += values[first + ch, 0]
        M1 += values[first + ch, 1]
        M2 += values[first + ch, 2]
    if channels == 1:
        for i in range(m):
            g[i] = values[first, 3 + i]
    else:
        for i in range(m):
            total = np.float32(0.0)
            for ch in range(channels):
                total += values[first + ch, 3 + i]
            g[i] = total * weight
    nx, ny, nz = _start_normal(M0 * weight, M1 * weight, M2 * weight, table, inv_step)
    if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz)):
        normals[p, 0], normals[p, 1], normals[p, 2] = 0.0, 0.0, 1.0
        for ch in range(channels):
            albedo[p, ch] = 0.0
        return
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
        if _flips(nx, ny, nz, c, lights, shadow_cos, cos_mirror, keep) == 0:
            break  # the same mask: this normal is the fixed point
        _update(nx, ny, nz, c, lights, outer, shadow_cos, cos_mirror, g, keep, sums)
    G0, G1, G2, G3, G4, G5 = sums[0], sums[1], sums[2], sums[3], sums[4], sums[5]
    den = (
        nx * (G0 * nx + 2.0 * (G1 * ny + G2 * nz)) + ny * (G3 * ny + 2.0 * G4 * nz)
        + G5 * nz * nz
    )  # fmt: skip
    normals[p, 0] = nx
    normals[p, 1] = ny
    normals[p, 2] = nz
    if channels == 1:
        num = nx * sums[7] + ny * sums[8] + nz * sums[9]
        albedo[p, 0] = num / den if den > 0.0 else num
        return
    fx, fy, fz = np.float32(nx), np.float32(ny), np.float32(nz)
    qx, qy, qz = lights[4], lights[5], lights[6]
    for ch in range(channels):
        num = np.float32(0.0)
        for i in range(m):
            num += keep[i] * values[first + ch, 3 + i] * (fx * qx[i] + fy * qy[i] + fz * qz[i])
        albedo[p, ch] = num / den if den > 0.0 else num


@cached_njit(nogil=True, fastmath=True)
def _kernel(
    values, channels, lights, outer, c, table, inv_step, cos_mirror, shadow_cos,
    iterations, min_count, rcond, normals, albedo,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """Normals (P, 3) and albedo (P, C) of rows ``values`` (P C, 3 + m), into the outputs.

    ``lights`` (7, padded m): the unit directions' x, y, z, ``c . u_i`` and ``q_i L_i``
    (float32); ``outer`` (7, padded m): ``q_i`` times xx, xy, xz, yy, yz, zz of
    ``L_i L_i^t``, and 1. The sums are made at the start normal, then updated by the
    lights whose mask entry changed (`_update`); a step that changes none ends the
    pixel's loop (the least squares depends on the mask only: that normal is the fixed
    point)."""
    padded = lights.shape[1]
    g = np.zeros(padded, dtype=np.float32)  # contiguous, padded as the lights
    keep = np.empty(padded, dtype=np.float32)
    sums = np.empty(10, dtype=np.float32)
    for p in range(values.shape[0] // channels):
        _pixel(values, p * channels, channels, lights, outer, c, table, inv_step,
               cos_mirror, shadow_cos, iterations, min_count, rcond, g, keep, sums,
               normals, albedo, p)  # fmt: skip


@cached_njit(nogil=True, fastmath=True)
def _fused(
    v, T, bias, chunk, channels, lights, outer, c, table, inv_step, cos_mirror,
    shadow_cos, iterations, min_count, rcond, normals, albedo,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """`_kernel` of the rows ``v @ T + bias`` (v (P C, m), T (m, 3 + m)): ``chunk`` rows
    at a time (a multiple of the channels, few enough that BLAS runs the product on the
    calling thread), each chunk's rows consumed while they are in L1."""
    K = T.shape[1]
    padded = lights.shape[1]
    buffer = np.empty((chunk, K), dtype=np.float32)
    g = np.zeros(padded, dtype=np.float32)
    keep = np.empty(padded, dtype=np.float32)
    sums = np.empty(10, dtype=np.float32)
    for lo in range(0, v.shape[0], chunk):
        hi = min(v.shape[0], lo + chunk)
        rows = buffer[: hi - lo]
        np.dot(v[lo:hi], T, rows)
        for r in range(hi - lo):
            for k in range(K):
                rows[r, k] += bias[k]
        first = lo // channels
        for q in range((hi - lo) // channels):
            _pixel(rows, q * channels, channels, lights, outer, c, table, inv_step,
                   cos_mirror, shadow_cos, iterations, min_count, rcond, g, keep, sums,
                   normals, albedo, first + q)  # fmt: skip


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
        self._operator_t = np.ascontiguousarray(self.operator.T, dtype=np.float32)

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
        normals, albedo = self._of_rows(rows, 1)
        return normals.reshape(*batch, 3), albedo.reshape(batch)

    def of_pixels(
        self, v: ArrayLike, W: ArrayLike, b: ArrayLike | None = None, *,
        channels: int | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:  # fmt: skip
        """Unit normals (P, 3) and albedo (P,) of pixel values through ``f = W v + b``.

        Parameters
        ----------
        v : (P, m) or (P C, m) array_like
            Pixel values (float32 computes in float32, others are converted); with
            ``channels`` C, the C vectors of each pixel in consecutive rows.
        W : (n, m) array_like
            The linear estimator.
        b : (n,) array_like, optional
            Its offset (default 0).
        channels : int, optional
            Vectors per pixel: one normal per pixel (of the channels' mean), an albedo
            per channel (then ``albedo`` is (P, C)).

        Returns
        -------
        normals : (P, 3) ndarray
        albedo : (P,) or (P, C) ndarray

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            v not (P C, m) finite reals or W, b of other shapes.
        """
        W64 = np.asarray(W, dtype=np.float64)
        if W64.shape != (self.operator.shape[1], self.m):
            raise ShapeError(f"W must be {(self.operator.shape[1], self.m)}, got {W64.shape}")
        b64 = np.zeros(W64.shape[0]) if b is None else np.asarray(b, dtype=np.float64)
        if b64.shape != (W64.shape[0],):
            raise ShapeError(f"b must be ({W64.shape[0]},), got {b64.shape}")
        normals, albedo = self._of_product(
            v, self.operator @ W64, self.operator @ b64, 1 if channels is None else channels
        )
        return normals, albedo[:, 0] if channels is None else albedo

    def of_map(
        self, values_map: PixelMap, v: ArrayLike, *, channels: int = 1,
        fields: ArrayLike | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:  # fmt: skip
        """Unit normals (P, 3) and albedo (P, C) of pixel vectors through an estimator's map
        of ``operator``: ``values_map = estimator.relighting(operator)`` (any kind).

        A map that is one affine product (a linear estimator's: ``values_map.affine``)
        goes the fused way, one small GEMM per chunk of rows and the kernel on them;
        another map's rows (a posterior, an estimate that varies across the image) are
        computed first, or taken from ``fields`` (the estimate already made of ``v``:
        ``fields @ operator.T``).

        Parameters
        ----------
        values_map : models.estimators.PixelMap
            ``estimator.relighting(self.operator)`` (located at its window, if any).
        v : (P C, m) array_like
            Pixel vectors, the C channels of each pixel in consecutive rows.
        channels : int
            C: one normal per pixel (of the channels' mean row), one albedo per channel.
        fields : (P C, n) array_like, optional
            The estimate of ``v`` (used instead of the map when it is not one product).

        Returns
        -------
        normals : (P, 3) ndarray
        albedo : (P, C) ndarray

        Raises
        ------
        ShapeError, NonFiniteError, InvalidInputError
            v not (P C, m) finite reals, a map that is not ``operator``'s.

        Examples
        --------
        A linear estimator of a 49-light dome and a Lambertian pixel tilted 30 degrees,
        its three channels of albedo 0.2, 0.4 and 0.6:

        >>> from models.directions import distribution, hemisphere
        >>> from models.estimators import train
        >>> from models.field_refine import light_view
        >>> from models.reflectance import reflectance_field
        >>> domain = hemisphere(10)
        >>> t, phi = np.radians(np.arange(10, 80, 10)), np.radians(np.arange(0, 360, 52))
        >>> d = np.stack([np.outer(np.sin(t), np.cos(phi)), np.outer(np.sin(t), np.sin(phi)),
        ...               np.outer(np.cos(t), np.ones(7))], axis=-1).reshape(-1, 3)
        >>> H = np.stack([distribution(domain, [x], [1.0]) for x in d])
        >>> n = np.array([0.5, 0.0, np.sqrt(0.75)])
        >>> f = np.outer([0.2, 0.4, 0.6], reflectance_field("lambert", domain.vectors, n, rho_d=1))
        >>> estimator = train("pseudo_inverse", H)
        >>> fast = LightNormals(light_view(H, domain), domain)
        >>> normal, albedo = fast.of_map(estimator.relighting(fast.operator), f @ H.T, channels=3)
        >>> bool(normal[0] @ n > np.cos(np.radians(0.5))), albedo.astype(float).round(2).tolist()
        (True, [[0.2, 0.4, 0.6]])
        """
        C = _channels(channels)
        if values_map.affine is not None:
            A, c = values_map.affine
            if A.shape != (3 + self.m, self.m):
                raise ShapeError(f"the map must be ({3 + self.m}, {self.m}), got {A.shape}")
            return self._of_product(v, A, c, C)
        pixels = self._pixels(v, C)
        if fields is not None:
            return self.of_fields(fields, channels=C)
        rows = np.nan_to_num(np.ascontiguousarray(values_map.rows(pixels), dtype=np.float32))
        if rows.shape != (pixels.shape[0], 3 + self.m):
            raise ShapeError(f"the map gives {rows.shape}, not ({pixels.shape[0]}, {3 + self.m})")
        return self._of_rows(rows, C)

    def of_fields(
        self, fields: ArrayLike, *, channels: int = 1
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Unit normals (P, 3) and albedo (P, C) of reflectance fields (P C, n) on the domain:
        the kernel of their rows ``operator @ f`` (float32).

        Parameters
        ----------
        fields : (P C, n) array_like
            Fields, the C channels of each pixel in consecutive rows (non-finite values
            are taken as 0 and the largest float32, as ``numpy.nan_to_num``).
        channels : int
            C, as `of_map`.

        Returns
        -------
        normals : (P, 3) ndarray
        albedo : (P, C) ndarray

        Raises
        ------
        ShapeError, InvalidInputError
            Fields not (P C, n) reals.

        Examples
        --------
        The field of the class example, as an estimate answers it:

        >>> from models.directions import distribution, hemisphere
        >>> from models.field_refine import light_view
        >>> from models.reflectance import reflectance_field
        >>> domain = hemisphere(10)
        >>> H = np.stack([distribution(domain, [x], [1.0]) for x in _example_lights()])
        >>> n = np.array([0.5, 0.0, np.sqrt(0.75)])
        >>> f = reflectance_field("ward", domain.vectors, n, rho_d=0.6, rho_s=0.05, alpha=0.2)
        >>> normal, albedo = LightNormals(light_view(H, domain), domain).of_fields(f[None])
        >>> bool(normal[0] @ n > np.cos(np.radians(1.0))), albedo.astype(float).round(2).tolist()
        (True, [[0.6]])
        """
        C = _channels(channels)
        f = np.asarray(fields)
        if f.dtype.kind not in "iuf":
            raise InvalidInputError(f"fields must be real numbers, got dtype {f.dtype}")
        n = self.operator.shape[1]
        if f.ndim != 2 or f.shape[1] != n or f.shape[0] % C:
            raise ShapeError(f"fields must be (P {C}, {n}), got {f.shape}")
        f32 = np.nan_to_num(np.asarray(f, dtype=np.float32))
        rows = np.empty((f.shape[0], 3 + self.m), dtype=np.float32)
        with np.errstate(over="ignore", invalid="ignore"):
            np.matmul(f32, self._operator_t, out=rows)
        return self._of_rows(np.nan_to_num(rows), C)

    def _pixels(self, v: ArrayLike, channels: int) -> NDArray[np.float32]:
        """v as C-contiguous float32 (P C, m) rows, checked."""
        pixels = _values(v, self.m, "pixel values")
        if pixels.ndim != 2 or pixels.shape[0] % channels:
            raise ShapeError(
                f"pixel values must be (P {channels}, {self.m}) rows, got {pixels.shape}"
            )
        return np.ascontiguousarray(pixels, dtype=np.float32)

    def _of_product(
        self, v: ArrayLike, A: NDArray[np.float64], c: NDArray[np.float64], channels: int
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The kernel of the rows ``A v + c`` (A (3 + m, m)), fused with their GEMM."""
        pixels = self._pixels(v, channels)
        T = np.ascontiguousarray(A.T, dtype=np.float32)  # (m, 3 + m)
        bias = np.asarray(c, dtype=np.float32)
        P = pixels.shape[0] // channels
        normals = np.empty((P, 3), dtype=np.float32)
        albedo = np.empty((P, channels), dtype=np.float32)
        rows = max(1, min(_CHUNK_ROWS, _BLAS_ONE_THREAD // (self.m * T.shape[1])) // channels)
        chunk = rows * channels
        block = max(1, _BLOCK_ROWS // channels)

        def run(part: range) -> None:
            for start in part:
                stop = min(P, start + block)
                _fused(
                    pixels[start * channels : stop * channels], T, bias, chunk, channels,
                    self._lights, self._outer, self._c, self._table, self._inv_step,
                    np.float32(self.cos_mirror), np.float32(self.shadow_cos), self.iterations,
                    np.float32(_MIN_DIRECTIONS), _RCOND, normals[start:stop],
                    albedo[start:stop],
                )  # fmt: skip

        starts = range(0, P, block)
        if P < _PARALLEL_ROWS:
            run(starts)
        else:
            run_in_shares(run, starts)
        return normals, albedo

    def _of_rows(
        self, rows: NDArray[np.float32], channels: int
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The kernel over rows (P C, 3 + m), in shares of the cores (it releases the GIL)."""
        P = rows.shape[0] // channels
        normals = np.empty((P, 3), dtype=np.float32)
        albedo = np.empty((P, channels), dtype=np.float32)

        def run(part: range) -> None:
            for start in part:
                stop = min(P, start + _BLOCK_ROWS)
                _kernel(
                    rows[start * channels : stop * channels], channels, self._lights,
                    self._outer, self._c, self._table, self._inv_step,
                    np.float32(self.cos_mirror), np.float32(self.shadow_cos), self.iterations,
                    np.float32(_MIN_DIRECTIONS), _RCOND, normals[start:stop],
                    albedo[start:stop],
                )  # fmt: skip

        starts = range(0, P, _BLOCK_ROWS)
        if P < _PARALLEL_ROWS:
            run(starts)
        else:
            run_in_shares(run, starts)
        return normals, albedo


def light_normals(
    H: ArrayLike, domain: DirectionSet, camera: ArrayLike = (0.0, 0.0, 1.0)
) -> LightNormals:
    """The `LightNormals` of a rig's system matrix H (m, n) on its domain (default
    parameters).

    Raises
    ------
    ShapeError, InvalidInputError
        As `models.field_refine.light_view` and `LightNormals`.

    Examples
    --------
    >>> from models.directions import distribution, hemisphere
    >>> domain = hemisphere(10)
    >>> H = np.stack([distribution(domain, [x], [2.0]) for x in _example_lights()])
    >>> fast = light_normals(H, domain)
    >>> fast.m, fast.operator.shape == (3 + 49, domain.n)
    (49, True)
    """
    return LightNormals(light_view(H, domain), domain, camera=camera)


def _example_lights() -> NDArray[np.float64]:
    """The examples' 49-light dome: rings 10-70 degrees from +z, 7 lights each."""
    t, phi = np.radians(np.arange(10, 80, 10)), np.radians(np.arange(0, 360, 52))
    return np.stack(
        [np.outer(np.sin(t), np.cos(phi)), np.outer(np.sin(t), np.sin(phi)),
         np.outer(np.cos(t), np.ones(7))], axis=-1,
    ).reshape(-1, 3)  # fmt: skip


def _channels(channels: int) -> int:
    if isinstance(channels, bool) or not isinstance(channels, int) or channels < 1:
        raise InvalidInputError(f"channels must be an integer >= 1, got {channels!r}")
    return channels
