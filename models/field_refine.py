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

Offers `refine_normals(fields, domain, normals=None, *, seen=None, ...)`.

Reference: Lambertian photometric stereo as least squares, R. J. Woodham, "Photometric
method for determining surface orientation from multiple images", Optical Engineering
19(1), 1980; leaving out shadowed and highlight directions as in e.g. F. Solomon and
K. Ikeuchi, "Extracting the shape and roughness of specular lobe objects using four
light photometric stereo", IEEE PAMI 18(4), 1996.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.directions import DirectionSet
from models.errors import InvalidInputError, ShapeError
from models.field_maps import normals_albedo

__all__ = ["refine_normals"]

Array = NDArray[np.float64]

_BLOCK_VALUES = 1 << 20
"""Pixels times directions per block (a block's masks and weights stay ~ 10-20 MB)."""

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
    out_n = np.empty((rows.shape[0], 3), dtype=f.dtype)
    out_a = np.empty(rows.shape[0], dtype=f.dtype)
    size = max(1, _BLOCK_VALUES // max(1, k))
    for begin in range(0, rows.shape[0], size):
        block = slice(begin, begin + size)
        n, a = _refine_block(
            rows[block].astype(np.float64), w, omega, n0[block], c, cos_mirror, shadow_cos,
            iterations,
        )  # fmt: skip
        out_n[block], out_a[block] = n, a
    return out_n.reshape(*batch, 3), out_a.reshape(batch)


def _refine_block(
    f: Array, w: Array, omega: Array, n: Array, c: Array, cos_mirror: float,
    shadow_cos: float, iterations: int,
) -> tuple[Array, Array]:  # fmt: skip
    """`refine_normals` on a block of rows: f (B, k) on the k seen directions w (k, 3)."""
    outer = (w[:, :, None] * w[:, None, :]).reshape(-1, 9)  # (k, 9): w w^t per direction
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    for _ in range(iterations):
        weight = _weights(n, w, omega, c, cos_mirror, shadow_cos)
        G = (weight @ outer).reshape(-1, 3, 3)
        y = (weight * f) @ w
        scale = np.trace(G, axis1=1, axis2=2)
        solvable = (np.count_nonzero(weight, axis=1) >= _MIN_DIRECTIONS) & (
            np.linalg.det(G) > _RCOND * scale**3
        )
        G[~solvable] = np.eye(3)  # a singular system is not solved: the pixel keeps n
        b = np.linalg.solve(G, y[..., None])[..., 0]
        length = np.linalg.norm(b, axis=1, keepdims=True)
        ok = solvable[:, None] & (length > 0)
        n = np.where(ok, b / np.maximum(length, 1e-300), n)
    weight = _weights(n, w, omega, c, cos_mirror, shadow_cos)
    cosine = n @ w.T
    num = np.einsum("pk,pk,pk->p", weight, f, cosine)
    den = np.einsum("pk,pk,pk->p", weight, cosine, cosine)
    return n, num / np.where(den > 0, den, 1.0)


def _weights(
    n: Array, w: Array, omega: Array, c: Array, cos_mirror: float, shadow_cos: float
) -> Array:
    """(B, k): the solid angles of the directions kept for each row's normal, else 0.

    One product: the mirror direction's cosine is ``r . w = 2 (n . c)(n . w) - c . w``.
    """
    cosine = n @ w.T
    mirror = cosine * (2.0 * (n @ c))[:, None]
    mirror -= w @ c
    keep = cosine > shadow_cos
    keep &= mirror < cos_mirror
    return np.where(keep, omega, 0.0)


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
