"""Normals and albedo of reflectance fields refined by Lambertian least squares.

`models.field_maps.normals_albedo` takes the normal from the field's first moment, which
a specular lobe pulls towards the mirror direction ``r = 2 (n . c) n - c`` (module
docstring of `models.field_maps`, `SPECULAR_BIAS`). Here the moment's normal is only the
start: the field is fitted, per pixel, by the Lambertian model ``f(w) = b . w``
(``b = a n``) in weighted least squares (weights the directions' solid angles) on the
directions that

- the rig's lights reach (``seen``: a direction no light reaches holds only the
  prior's guess, e.g. ``H.sum(axis=0) > 0``),
- are lit for the current normal (``n . w > shadow_cos``: the clipped part of the
  cosine is not linear in w), and
- lie outside a cone of ``mirror_deg`` about the current mirror direction (the lobe);

then the normal is ``b / |b|`` and the step repeats (the mask follows the normal). The
albedo is the Lambertian factor on the final normal and mask,
``a = sum Omega f (n . w) / sum Omega (n . w)^2``. A pixel left with fewer than 6 such
directions, or with an ill-conditioned 3 x 3 system, keeps its normal.

Measured on DiLiGenT's ball (benchmarks/bench_realdata.py): mean normal error 6.99
degrees by the moment, 2.39 refined (40-degree cone, 6 iterations). On Ward fields with
a specular lobe at tilted normals (tests/models/test_field_refine.py) the refined normal
is within a degree where the moment is off by up to 15 degrees; Lambertian fields come
out as the moment gives them (within rounding).

Offers `refine_normals(fields, domain, normals=None, *, seen=None, ...)`, and the same
least squares on what each of a rig's m lights sees of the field (`light_view(H, domain)`,
`refine_normals_at_lights(values, view, normals=None, ...)`): m values per pixel, which an
estimator gives in one m x m product, instead of the field on the ~3 m seen directions.

Speed: the steps run batched in the rows' dtype (float32 stays float32), the 3 x 3
systems solved in closed form (the adjugate), each row leaving the loop once its mask
stops changing (the least squares depends on the mask only, so that normal is the fixed
point). `python -m benchmarks.bench_fieldmaps --before 2fe128f` on 50,000 pixels of a
49-light dome (3-degree domain, 101 seen directions, two cores at load 14): 30 s per Mpx
wall where the per-block float64 masks and LAPACK solves took 332 on the same fields; at
the lights 6.1 CPU s per Mpx in all (the m x m values, the start and the steps). On
DiLiGenT's ball, at the lights 2.40 degrees, on the seen directions 2.39.

Reference: Lambertian photometric stereo as least squares, R. J. Woodham, "Photometric
method for determining surface orientation from multiple images", Optical Engineering
19(1), 1980; leaving out shadowed and highlight directions as in e.g. F. Solomon and
K. Ikeuchi, "Extracting the shape and roughness of specular lobe objects using four
light photometric stereo", IEEE PAMI 18(4), 1996.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.directions import DirectionSet
from models.errors import InvalidInputError, ShapeError
from models.estimators.operator import run_in_shares
from models.field_maps import normals_albedo

__all__ = ["LightView", "light_view", "refine_normals", "refine_normals_at_lights"]

Array = NDArray[np.float64]

_BLOCK_VALUES = 1 << 20
"""Eight times a block's values (`_block_rows`)."""

_MIN_DIRECTIONS = 6
"""Fewest directions a pixel's least squares uses (else it keeps its normal)."""

_RCOND = 1e-9
"""det(G) / trace(G)^3 below which a pixel's 3 x 3 system counts as singular."""


def refine_normals(
    fields: ArrayLike,
    domain: DirectionSet,
    normals: ArrayLike | None = None,
    *,
    seen: ArrayLike | None = None,
    mirror_deg: float = 40.0,
    shadow_cos: float = 0.1,
    iterations: int = 6,
    camera: ArrayLike = (0.0, 0.0, 1.0),
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Unit normals and albedo of fields, refined by Lambertian least squares.

    Parameters
    ----------
    fields : (..., n) or (..., k) array_like
        Reflectance fields ``f(w) = rho max(0, n . w)`` on the domain, or (with
        ``normals`` and ``seen`` given) on its k seen directions only (the rest is not
        used: a service computes only those); float32 answers float32 (the sums run in
        float64 per block).
    domain : DirectionSet
        The incidence domain (n directions).
    normals : (..., 3) array_like, optional
        Start normals (unit); default the moment's (`models.field_maps.normals_albedo`).
    seen : (n,) array_like of bool, optional
        The directions the rig's lights reach, e.g. ``H.sum(axis=0) > 0``; default all.
    mirror_deg : float
        Half-angle of the cone about the mirror direction left out, degrees in [0, 90).
    shadow_cos : float
        Directions with ``n . w`` at or below it are left out; in [0, 1).
    iterations : int
        Least-squares steps (0: the start normals, with their albedo).
    camera : (3,) array_like
        The direction towards the camera (normalised here).

    Returns
    -------
    normals : (..., 3) ndarray
        Unit normals.
    albedo : (...) ndarray
        The Lambertian factor a on them (1 for a white diffuser).

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        Fields not (..., n) or normals not (..., 3) of the same batch, NaN or inf, a
        domain that is not a `DirectionSet`, ``seen`` not n booleans, a parameter out
        of its range or a zero camera.

    Examples
    --------
    A Ward field (diffuse 0.6, a lobe of 0.05 at alpha 0.2) at a normal tilted 30
    degrees: the moment is pulled several degrees towards the mirror direction, the
    refined normal is within a degree.

    >>> from models.directions import hemisphere
    >>> from models.field_maps import normals_albedo
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> n = np.array([0.5, 0.0, np.sqrt(0.75)])
    >>> f = reflectance_field("ward", domain.vectors, n, rho_d=0.6, rho_s=0.05, alpha=0.2)
    >>> def error_deg(m):
    ...     return np.degrees(np.arccos(np.clip(m @ n, -1.0, 1.0)))
    >>> moment, _ = normals_albedo(f, domain)
    >>> refined, albedo = refine_normals(f, domain)
    >>> bool(error_deg(moment) > 3.0), bool(error_deg(refined) < 1.0), round(float(albedo), 2)
    (True, True, 0.6)
    """
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            f"a field's domain must be a DirectionSet (models.directions), got "
            f"{type(domain).__name__}: normals exist on hemisphere rigs only"
        )
    dom = domain
    keep_seen = _seen(seen, dom.n)
    k = int(keep_seen.sum())
    f = _values(fields, dom.n if normals is None or seen is None else (dom.n, k), "fields")
    batch = f.shape[:-1]
    c = _camera(camera)
    cos_mirror = _parameters(mirror_deg, shadow_cos, iterations)
    if normals is None:
        start, _ = normals_albedo(f, dom)
    else:
        start = _values(normals, 3, "normals")
        if start.shape[:-1] != batch:
            raise ShapeError(
                f"normals of shape {start.shape} do not match fields of shape {f.shape}"
            )
    w = dom.vectors[keep_seen]
    omega = dom.solid_angles[keep_seen]
    rows = f.reshape(-1, f.shape[-1])
    if rows.shape[1] != k:  # the whole field: its seen directions
        rows = rows[:, keep_seen]
    n0 = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    out_n, out_a = _refine_rows(rows, w, w, omega, n0, c, cos_mirror, shadow_cos, iterations)
    return out_n.reshape(*batch, 3), out_a.reshape(batch)


class LightView(NamedTuple):
    """What each of a rig's m lights sees of a field on the domain (`light_view`).

    Examples
    --------
    A light split over three directions sees their weighted mean:

    >>> from models.directions import distribution, hemisphere
    >>> domain = hemisphere(10)
    >>> view = light_view(distribution(domain, [[0.36, 0.48, 0.8]], [1.0])[None], domain)
    >>> int(np.count_nonzero(view.average)), view.directions.round(2).tolist()
    (3, [[0.36, 0.48, 0.8]])
    """

    average: Array
    """(m, n): each light's distribution over the domain, its row summing to 1 (a
    light's values ``average @ f`` are the field averaged over the directions it
    reaches; an estimator gives them in one m x m product, ``relighting(average)``)."""
    directions: Array
    """(m, 3): ``L_i = average_i @ w``, so that a Lambertian field ``b . w`` averages to
    ``b . L_i`` (unclipped; unit to the domain's weights, within 6.4e-4 on 3 degrees)."""
    weights: Array
    """(m,): ``average_i @ Omega``, each light's solid angle in the least squares."""


def light_view(H: ArrayLike, domain: DirectionSet) -> LightView:
    """The `LightView` of a rig's system matrix H (m, n) on its domain.

    Raises
    ------
    ShapeError, InvalidInputError
        H not (m, n) finite and non-negative, a light reaching no direction, or a
        domain that is not a `DirectionSet`.

    Examples
    --------
    >>> from models.directions import distribution, hemisphere
    >>> domain = hemisphere(3)
    >>> H = np.stack([distribution(domain, [d], [2.0]) for d in [[0, 0, 1], [0.6, 0, 0.8]]])
    >>> view = light_view(H, domain)
    >>> view.average.sum(axis=1).tolist(), view.directions.round(3).tolist()
    ([1.0, 1.0], [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    """
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            f"a rig's lights need a DirectionSet domain, got {type(domain).__name__}"
        )
    dom = domain
    H = np.asarray(H, dtype=np.float64)
    if H.ndim != 2 or H.shape[1] != dom.n:
        raise ShapeError(f"H must be (m, {dom.n}), got shape {H.shape}")
    if not np.all(np.isfinite(H)) or np.any(H < 0):
        raise InvalidInputError("H must hold finite, non-negative light distributions")
    total = H.sum(axis=1)
    if np.any(total <= 0):
        raise InvalidInputError(
            f"lights {np.flatnonzero(total <= 0).tolist()} reach no direction of the domain"
        )
    average = H / total[:, None]
    return LightView(average, average @ dom.vectors, average @ dom.solid_angles)


def refine_normals_at_lights(
    values: ArrayLike,
    view: LightView,
    normals: ArrayLike | None = None,
    *,
    mirror_deg: float = 40.0,
    shadow_cos: float = 0.1,
    iterations: int = 6,
    camera: ArrayLike = (0.0, 0.0, 1.0),
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """`refine_normals` on what the lights see: m values per pixel, not the field's n.

    The same Lambertian least squares, on the rig's m lights instead of the field's seen
    directions: light i holds ``g_i = average_i @ f`` (the field averaged over its
    distribution), modelled as ``b . L_i``, weighted ``q_i`` and left out when its
    direction ``L_i / |L_i|`` is shadowed or in the mirror cone for the current normal.
    Each step costs O(m) per pixel, and ``g`` of an estimator is one m x m product per
    pixel (`LightView.average`), where the fields on the seen directions are k x m
    (k about 3 m for directional lights).

    Parameters
    ----------
    values : (..., m) array_like
        What each light sees, ``f @ view.average.T``; float32 answers float32 (and
        computes in it).
    view : LightView
        The rig's lights on the domain (`light_view`).
    normals : (..., 3) array_like, optional
        Start normals; default Woodham's least squares over all lights.
    mirror_deg, shadow_cos, iterations, camera
        As `refine_normals`.

    Returns
    -------
    normals : (..., 3) ndarray
        Unit normals.
    albedo : (...) ndarray
        The Lambertian factor on them.

    Raises
    ------
    ShapeError, NonFiniteError, InvalidInputError
        As `refine_normals`.

    Examples
    --------
    The Ward field of `refine_normals`' example, seen by a 49-light dome:

    >>> from models.directions import distribution, hemisphere
    >>> from models.reflectance import reflectance_field
    >>> domain = hemisphere(3)
    >>> t, phi = np.radians(np.arange(10, 80, 10)), np.radians(np.arange(0, 360, 52))
    >>> d = np.stack([np.outer(np.sin(t), np.cos(phi)), np.outer(np.sin(t), np.sin(phi)),
    ...               np.outer(np.cos(t), np.ones(7))], axis=-1).reshape(-1, 3)
    >>> view = light_view(np.stack([distribution(domain, [x], [1.0]) for x in d]), domain)
    >>> n = np.array([0.5, 0.0, np.sqrt(0.75)])
    >>> f = reflectance_field("ward", domain.vectors, n, rho_d=0.6, rho_s=0.05, alpha=0.2)
    >>> normal, albedo = refine_normals_at_lights(view.average @ f, view)
    >>> bool(np.degrees(np.arccos(normal @ n)) < 1.0), round(float(albedo), 2)
    (True, 0.6)
    """
    m = view.directions.shape[0]
    g = _values(values, m, "light values")
    batch = g.shape[:-1]
    c = _camera(camera)
    cos_mirror = _parameters(mirror_deg, shadow_cos, iterations)
    rows = g.reshape(-1, m)
    L, q = view.directions, view.weights
    if normals is None:
        G = (L * q[:, None]).T @ L
        n0 = np.asarray(rows @ (q[:, None] * L), dtype=np.float64) @ np.linalg.inv(G)
    else:
        start = _values(normals, 3, "normals")
        if start.shape[:-1] != batch:
            raise ShapeError(
                f"normals of shape {start.shape} do not match values of shape {g.shape}"
            )
        n0 = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    u = L / np.linalg.norm(L, axis=1, keepdims=True)
    out_n, out_a = _refine_rows(rows, u, L, q, n0, c, cos_mirror, shadow_cos, iterations)
    return out_n.reshape(*batch, 3), out_a.reshape(batch)


def _refine_rows(
    f: NDArray[np.floating], u: Array, L: Array, q: Array, n0: Array, c: Array,
    cos_mirror: float, shadow_cos: float, iterations: int,
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:  # fmt: skip
    """The Lambertian steps on rows f (P, k) of values at k directions, in f's dtype.

    ``u`` (k, 3) unit directions decide the masks (shadow, mirror cone), ``L`` (k, 3) is
    the model ``f_j = b . L_j`` and ``q`` (k,) the weights. The rows go in blocks
    (`_block_rows`), split over the cores (NumPy's ufuncs and BLAS release the GIL).
    """
    dtype = f.dtype
    model = _Model(u, L, q, c, cos_mirror, shadow_cos, dtype)
    out_n = np.empty((f.shape[0], 3), dtype=dtype)
    out_a = np.empty(f.shape[0], dtype=dtype)
    size = _block_rows(f.shape[1])

    def run(part: range) -> None:
        for begin in part:
            block = slice(begin, begin + size)
            out_n[block], out_a[block] = _refine_block(f[block], n0[block], model, iterations)

    starts = range(0, f.shape[0], size)
    run_in_shares(run, starts)
    return out_n, out_a


def _block_rows(k: int) -> int:
    """Rows per block, about ``2^20 / 8 k`` (2,674 rows of 49 lights): on two loaded
    cores 2^18 took 1.6 times the CPU of 2^20 (NumPy's per-call cost), and 2^21 and up
    2.5 times (OpenBLAS threads on the blocks' (B, k) x (k, 7) products)."""
    return max(64, min(4096, _BLOCK_VALUES // (8 * max(1, k))))


class _Model:
    """The per-direction constants of the steps, in the rows' dtype."""

    def __init__(
        self, u: Array, L: Array, q: Array, c: Array, cos_mirror: float, shadow_cos: float,
        dtype: np.dtype,
    ) -> None:  # fmt: skip
        self.u_t = np.ascontiguousarray(u.T, dtype=dtype)  # (3, k)
        self.qL = np.ascontiguousarray(q[:, None] * L, dtype=dtype)  # (k, 3)
        # (k, 7): q_j times the entries xx, xy, xz, yy, yz, zz of L_j L_j^t, and 1 (the
        # count of kept directions)
        pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
        columns = [q * L[:, i] * L[:, j] for i, j in pairs]
        outer = np.stack([*columns, np.ones_like(q)], axis=1).astype(dtype)
        # products of rounding-level components (a zenith light's x and y) are
        # subnormal in float32, and a GEMM on subnormals runs 4 times slower: they are 0
        outer[np.abs(outer) < np.finfo(dtype).tiny * 2**24] = 0
        self.outer = np.ascontiguousarray(outer)
        self.uc = np.ascontiguousarray(u @ c, dtype=dtype)  # (k,): c . u_j
        self.c = c.astype(dtype)
        self.cos_mirror = dtype.type(cos_mirror)
        self.shadow_cos = dtype.type(shadow_cos)

    def sums(
        self, n: NDArray[np.floating], f: NDArray[np.floating]
    ) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
        """The least squares of rows f at normals n (B, 3): ``G`` (B, 7), the entries of
        ``sum_j q_j L_j L_j^t`` and the count over the kept directions (lit, outside
        the mirror cone), and ``y = sum_j q_j f_j L_j`` (B, 3).

        The mirror direction ``r = 2 (n . c) n - c`` is one (B, 3) array: its cosines
        with the directions are one product, as the normal's.
        """
        keep = n @ self.u_t > self.shadow_cos
        r = n * (2 * (n @ self.c))[:, None]
        r -= self.c
        keep &= r @ self.u_t < self.cos_mirror
        weight = keep.view(np.uint8).astype(f.dtype)
        G = weight @ self.outer
        weight *= f
        return G, weight @ self.qL


def _refine_block(
    f: NDArray[np.floating], n0: Array, model: _Model, iterations: int
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """`_refine_rows` on one block. A row's mask decides its least squares, so a row
    whose sums did not change in a step is at its fixed point and leaves the loop (its
    later steps would repeat the same solve); the albedo is ``n . y / n^t G n`` of the
    sums at the final normal."""
    dtype = f.dtype
    n = n0.astype(dtype)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.finfo(dtype).tiny)
    G_final = np.empty((f.shape[0], 7), dtype=dtype)
    y_final = np.empty((f.shape[0], 3), dtype=dtype)
    active, rows = np.arange(f.shape[0]), f
    previous: NDArray[np.floating] | None = None
    for step in range(iterations + 1):
        G, y = model.sums(n[active], rows)
        if previous is not None:
            moved = np.not_equal(G, previous).any(axis=1)
            still = active[~moved]
            G_final[still], y_final[still] = G[~moved], y[~moved]
            if still.size > active.size // 4:  # else the few repeat their (same) solve
                active, rows, G, y = active[moved], rows[moved], G[moved], y[moved]
        if step == iterations or active.size == 0:
            G_final[active], y_final[active] = G, y
            break
        b, solvable = _solve_symmetric(G, y)
        length = np.linalg.norm(b, axis=1)
        ok = solvable & (length > 0)
        n[active[ok]] = b[ok] / length[ok, None]
        previous = G
    xx, xy, xz, yy, yz, zz = G_final[:, :6].T
    nx, ny, nz = n.T
    den = nx * (xx * nx + 2 * (xy * ny + xz * nz)) + ny * (yy * ny + 2 * yz * nz) + zz * nz * nz
    num = np.einsum("pi,pi->p", n, y_final)
    return n, num / np.where(den > 0, den, 1)


def _solve_symmetric(
    G: NDArray[np.floating], y: NDArray[np.floating]
) -> tuple[NDArray[np.floating], NDArray[np.bool_]]:
    """``adj(G) y`` (a positive multiple of ``G^-1 y`` where solvable) of symmetric 3 x 3
    systems given by their entries xx, xy, xz, yy, yz, zz and the count (B, 7), and
    which rows are solvable: at least `_MIN_DIRECTIONS` directions and
    ``det G > _RCOND trace(G)^3``."""
    a, b, c, d, e, f, count = np.ascontiguousarray(G.T)
    A00 = d * f - e * e
    A01 = c * e - b * f
    A02 = b * e - c * d
    A11 = a * f - c * c
    A12 = b * c - a * e
    A22 = a * d - b * b
    det = a * A00 + b * A01 + c * A02
    trace = a + d + f
    solvable = (count >= _MIN_DIRECTIONS) & (det > _RCOND * trace**3)
    y0, y1, y2 = y.T
    x = np.stack(
        [A00 * y0 + A01 * y1 + A02 * y2, A01 * y0 + A11 * y1 + A12 * y2,
         A02 * y0 + A12 * y1 + A22 * y2], axis=1,
    )  # fmt: skip
    return x, solvable


def _values(values: ArrayLike, last: int | tuple[int, ...], what: str) -> NDArray[np.floating]:
    """`values` finite, float32 or float64 (others as float64), with one of `last`
    values on the last axis (one summed pass, no copy of a float array)."""
    array = values if isinstance(values, np.ndarray) else np.asarray(values)
    if array.dtype != np.float32 and array.dtype != np.float64:
        if array.dtype.kind not in "iuf":
            raise InvalidInputError(f"{what} must be real numbers, got dtype {array.dtype}")
        array = array.astype(np.float64)
    sizes = last if isinstance(last, tuple) else (last,)
    if array.ndim == 0 or array.shape[-1] not in sizes:
        raise ShapeError(
            f"{what} must have {' or '.join(map(str, sizes))} values on the last axis, got "
            f"shape {array.shape}"
        )
    with np.errstate(over="ignore", invalid="ignore"):
        total = array.sum()
    if not np.isfinite(total):
        finite_array(array, what)  # raises, naming the first NaN or inf
    return array


def _seen(seen: ArrayLike | None, n: int) -> NDArray[np.bool_]:
    if seen is None:
        return np.ones(n, dtype=bool)
    mask = np.asarray(seen)
    if mask.dtype != np.bool_ or mask.shape != (n,):
        raise InvalidInputError(
            f"seen must be {n} booleans (one per direction), got {mask.dtype} {mask.shape}"
        )
    return mask


def _camera(camera: ArrayLike) -> Array:
    c = np.asarray(camera, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or not np.any(c):
        raise InvalidInputError(f"camera must be a finite non-zero 3-vector, got {camera!r}")
    return c / np.linalg.norm(c)


def _parameters(mirror_deg: float, shadow_cos: float, iterations: int) -> float:
    """Check the parameters; answer cos(mirror_deg)."""
    if not (math.isfinite(mirror_deg) and 0.0 <= mirror_deg < 90.0):
        raise InvalidInputError(f"mirror_deg must be in [0, 90) degrees, got {mirror_deg}")
    if not (math.isfinite(shadow_cos) and 0.0 <= shadow_cos < 1.0):
        raise InvalidInputError(f"shadow_cos must be in [0, 1), got {shadow_cos}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise InvalidInputError(f"iterations must be an integer >= 0, got {iterations!r}")
    return math.cos(math.radians(mirror_deg))
