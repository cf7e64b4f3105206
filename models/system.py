"""The system matrix H, the forward model and calibration of the camera sensitivity s.

With the incidence angle on a grid (docs/method.md, 'The measurement model'), the pixel value under
illumination i is v_i = s rho^t l_i, so v = H rho + n with H = s [l_1 .. l_m]^t (m x n).
A perfect diffuser (rho = 1) therefore gives v_i = s sum_k l_ik, and a white-reference
measurement calibrates s.

Offers
------
- `system_matrix`: H = s L for a rig's illuminations on its domain (an angle grid or
  hemisphere directions; defined in `models.domain`, beside the light matrix).
- `forward`: noise-free pixel values H rho for BRDFs on the grid.
- `simulate`: H rho plus noise drawn from a noise model (seeded).
- `simulate_exact`: the ray-exact forward model from reflectance-model parameters,
  v_i = s sum_k rho(theta_k) E_k over the rays of illumination i (no grid
  discretisation), optionally with noise; on hemisphere rigs
  v_i = s sum_k E_k rho(w_k; c, n) max(0, n . w_k) for a normal n at a surface point.
- `calibrate_sensitivity`: least-squares s from white-reference pixel values.
- `white_response`: the pixel values H rho_white of a diffuse white reference, the
  factor that flat-field normalisation of photographs scales by.
- `flat_field`: photographs (with dark and white frames) to pixel values in the rig's
  units, float32, the one home of that normalisation.
- `condition_number`: the 2-norm condition number of H (inf when singular).

Reference: the patent's eqs. 1-5 (v_i = s rho^t l_i, H = s [l_1 .. l_m]^t).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, matrix, positive, real_array
from models.directions import DirectionSet
from models.domain import Domain, system_matrix
from models.domain import ray_matrix as hemisphere_ray_matrix
from models.errors import (
    FlatFieldError,
    InvalidInputError,
    NonFiniteSampleError,
    ShapeError,
)
from models.lights import HEMISPHERE_LIGHT_TYPES, HemisphereLight, Illumination, ray_matrix
from models.noise import NoiseModel, noise_from_spec
from models.reflectance import ReflectanceFamily, get_family, reflectance_field

__all__ = [
    "calibrate_sensitivity",
    "condition_number",
    "flat_field",
    "forward",
    "simulate",
    "simulate_exact",
    "singular_value_ratio",
    "system_matrix",
    "white_response",
]


def _generator(seed: int | np.random.Generator | None) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def forward(H: ArrayLike, rho: ArrayLike) -> NDArray[np.float64]:
    """Return the noise-free pixel values v = H rho.

    Parameters
    ----------
    H : (m, n) array_like
        The system matrix.
    rho : (..., n) array_like
        BRDFs (luminance factors) on the grid; leading axes broadcast.

    Returns
    -------
    v : (..., m) ndarray

    Raises
    ------
    ShapeError
        If the last axis of `rho` is not n.
    NonFiniteError
        If an input holds NaN or inf.

    Examples
    --------
    >>> H = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5]])
    >>> forward(H, [1.0, 2.0, 3.0])
    array([1.5, 2.5])
    """
    H = matrix(H, "system matrix H")
    rho = finite_array(rho, "BRDFs rho")
    n = H.shape[1]
    if rho.ndim == 0 or rho.shape[-1] != n:
        raise ShapeError(
            f"BRDFs rho must have the grid's {n} values on the last axis, got shape {rho.shape}"
        )
    return rho @ H.T


def simulate(
    H: ArrayLike,
    rho: ArrayLike,
    noise: NoiseModel | Mapping | None = None,
    seed: int | np.random.Generator | None = None,
) -> NDArray[np.float64]:
    """Return simulated pixel values H rho with noise drawn from a noise model.

    Parameters
    ----------
    H : (m, n) array_like
        The system matrix.
    rho : (..., n) array_like
        BRDFs on the grid.
    noise : NoiseModel or mapping or None
        The noise model or its JSON form; None for none.
    seed : int or numpy.random.Generator or None
        Seed of ``np.random.default_rng`` (or a generator) for reproducible noise.

    Returns
    -------
    v : (..., m) ndarray

    Examples
    --------
    >>> H = np.array([[0.5, 0.5], [0.0, 1.0]])
    >>> v = simulate(H, np.ones((4, 2)), {'relative': 0.02}, seed=1)
    >>> v.shape, bool(np.allclose(v, [1.0, 1.0], rtol=0.1))
    ((4, 2), True)
    """
    v = forward(H, rho)
    return noise_from_spec(noise).sample(v, _generator(seed))


def simulate_exact(
    family: str | ReflectanceFamily,
    params: Mapping[str, ArrayLike],
    illuminations: Sequence[Illumination | HemisphereLight],
    view_deg: float | None = None,
    sensitivity: float = 1.0,
    grid: Domain | None = None,
    noise: NoiseModel | Mapping | None = None,
    seed: int | np.random.Generator | None = None,
    *,
    normal: ArrayLike = (0.0, 0.0, 1.0),
    position_cm: ArrayLike | None = None,
    camera: ArrayLike = (0.0, 0.0, 1.0),
) -> NDArray[np.float64]:
    """Return pixel values from the ray-exact forward model.

    In the plane, v_i = s sum_k rho(theta_k) E_k over the rays k of illumination i: the
    reflectance is evaluated at each ray's own angle, with no grid discretisation. On a
    hemisphere rig (its lights `models.lights.hemisphere`, or ``grid`` a `DirectionSet`),
    v_i = s sum_k E_k rho(w_k; c, n) max(0, n . w_k) over the rays of illumination i
    reaching the surface point ``position_cm`` with normal n, each point source along its
    own ray (`models.domain.ray_matrix`).

    Parameters
    ----------
    family : str or ReflectanceFamily
        The reflectance family (or its name, see `models.reflectance.FAMILIES`).
    params : mapping of str to array_like
        The family's parameters, each broadcastable to a batch shape B.
    illuminations : sequence of Illumination or HemisphereLight
        The m illuminations.
    view_deg : float, optional
        The camera angle in degrees (in-plane rigs: required; hemisphere rigs: none).
    sensitivity : float
        The camera sensitivity s, > 0.
    grid : AngleGrid or DirectionSet, optional
        Needed only for measured distributions (their rays are the domain's).
    noise : NoiseModel or mapping or None
        Noise added to the values (None for none).
    seed : int or numpy.random.Generator or None
        Seed for the noise.
    normal : (3,) or (*B, 3) array_like, optional
        Hemisphere rigs: the unit surface normal(s) (default +z).
    position_cm : (3,) array_like, optional
        Hemisphere rigs: the surface point in cm (default the origin).
    camera : (3,) array_like, optional
        Hemisphere rigs: the unit direction towards the camera (default +z).

    Returns
    -------
    v : (*B, m) ndarray

    Raises
    ------
    ParameterRangeError, UnknownNameError, NonFiniteError
        For invalid parameters (see `models.reflectance`).
    InvalidInputError
        For invalid illuminations, sensitivity, view angle, normal or camera, and for
        the arguments of the other kind of rig.

    Examples
    --------
    >>> from models.lights import SourceArray
    >>> rig = [SourceArray(centre_deg=c, distance_cm=10) for c in (15, 45, 75)]
    >>> simulate_exact('lambert', {'rho_d': 0.5}, rig, 45.0).round(6)
    array([0.024127, 0.017662, 0.006465])
    >>> from models.lights import PointLight
    >>> led = [PointLight((0.0, 0.0, 10.0), intensity=100.0)]  # 1 at the origin, from +z
    >>> simulate_exact('lambert', {'rho_d': 0.5}, led, normal=(0.6, 0.0, 0.8)).round(6)
    array([0.4])
    """
    fam = get_family(family)
    s = positive(sensitivity, "sensitivity s")
    hemisphere = isinstance(grid, DirectionSet) or any(
        isinstance(light, HEMISPHERE_LIGHT_TYPES) for light in _sequence(illuminations)
    )
    if hemisphere:
        if view_deg is not None:
            raise InvalidInputError(
                "view_deg is for in-plane rigs; a hemisphere rig's camera is its camera direction"
            )
        w, A = hemisphere_ray_matrix(illuminations, grid, point_cm=position_cm)  # type: ignore[arg-type]
        f = reflectance_field(fam, w, normal, camera, **params)
        v = s * (f @ A.T)
    else:
        _in_plane_only(normal, position_cm, camera)
        theta, A = ray_matrix(illuminations, grid)  # type: ignore[arg-type]
        if view_deg is None:
            raise InvalidInputError("an in-plane rig's exact simulation needs its view_deg")
        view = finite_array(view_deg, "view_deg")
        if view.ndim != 0:
            raise ShapeError(f"view_deg must be one number, got an array of shape {view.shape}")
        rho = fam.evaluate(theta, np.deg2rad(view), **params)
        v = s * (rho @ A.T)
    if noise is None:
        return v
    return noise_from_spec(noise).sample(v, _generator(seed))


def _sequence(illuminations: object) -> Sequence[object]:
    if isinstance(illuminations, Sequence) and not isinstance(illuminations, str | bytes):
        return illuminations
    return ()


def _in_plane_only(normal: ArrayLike, position_cm: ArrayLike | None, camera: ArrayLike) -> None:
    given = [
        name
        for name, value in (("normal", normal), ("camera", camera))
        if not np.array_equal(real_array(value, name), (0.0, 0.0, 1.0))
    ]
    if position_cm is not None:
        given.append("position_cm")
    if given:
        raise InvalidInputError(
            f"{', '.join(given)} apply to hemisphere rigs; an in-plane rig's surface faces +z "
            "and its camera is its view_deg"
        )


def calibrate_sensitivity(
    white_pixels: ArrayLike, L: ArrayLike, rho_white: float | ArrayLike = 1.0
) -> float:
    """Estimate the camera sensitivity s from a white reference.

    A reference of luminance factor rho_white gives v_i = s (L rho_white)_i; s is the
    least-squares fit over the illuminations (and over all pixels given):
    s = sum_p,i v_pi a_i / (P sum_i a_i^2) with a = L rho_white.

    Parameters
    ----------
    white_pixels : (m,) or (P, m) array_like
        Pixel values of the white reference under each illumination.
    L : (m, n) array_like
        The light matrix (rows l_i, see `models.lights.light_matrix`).
    rho_white : float or (n,) array_like
        The reference's luminance factor (1 for a perfect diffuser), > 0.

    Returns
    -------
    float
        The sensitivity s.

    Raises
    ------
    ShapeError
        If the shapes do not match L.
    InvalidInputError
        If the reference receives no light or s comes out <= 0.

    Examples
    --------
    >>> from models.grid import AngleGrid
    >>> from models.lights import DistantSource
    >>> grid = AngleGrid.from_range(0, 40, 10)
    >>> rig = [DistantSource(10.0), DistantSource(30.0)]
    >>> v_white = system_matrix(rig, grid, 3.0).sum(axis=1)
    >>> from models.lights import light_matrix
    >>> round(calibrate_sensitivity(v_white, light_matrix(rig, grid)), 12)
    3.0
    """
    L = matrix(L, "light matrix L")
    m, n = L.shape
    v = finite_array(white_pixels, "white-reference pixel values")
    if v.ndim not in (1, 2) or v.shape[-1] != m:
        raise ShapeError(
            f"white-reference pixel values must have shape ({m},) or (P, {m}) for {m} "
            f"illuminations, got {v.shape}"
        )
    rho = finite_array(rho_white, "rho_white")
    if rho.shape not in ((), (n,)):
        raise ShapeError(f"rho_white must be a number or have shape ({n},), got {rho.shape}")
    if np.any(rho <= 0.0):
        raise InvalidInputError("rho_white must be > 0 (a white reference reflects)")
    a = L @ np.broadcast_to(rho, (n,))
    power = float(a @ a)
    if power == 0.0:
        raise InvalidInputError("the white reference receives no light under any illumination")
    v = v.reshape(-1, m)
    s = float(v.sum(axis=0) @ a) / (v.shape[0] * power)
    if not s > 0.0:
        raise InvalidInputError(
            f"the white-reference pixel values give a sensitivity of {s:.6g}; expected > 0 "
            "(are the values dark-subtracted and in the illuminations' order?)"
        )
    return s


def white_response(
    H: ArrayLike, rho_white: float | ArrayLike = 1.0, *, domain: Domain | None = None
) -> NDArray[np.float64]:
    """Return the pixel values of a diffuse white reference under every illumination.

    A reference of luminance factor rho_white gives v_i = (H rho_white)_i; for a constant
    rho_white that is rho_white * sum_k H_ik = rho_white * s * sum_k l_ik (docs/method.md,
    'White reference and flat-fielding'). Flat-field normalisation of photographs divides
    each frame by the white frame photographed under the same illumination (the lights'
    spatial fall-off and the lens vignetting cancel) and multiplies by this response, which
    puts the result in the rig's pixel units.

    On a hemisphere domain the l_i carry no cosine (docs/method.md, 'Hemisphere rigs'): a
    white reference in the object's plane (normal +z) has the reflectance field
    f(w) = rho_white max(0, w_z), so v_i = (H f)_i.

    Parameters
    ----------
    H : (m, n) array_like
        The system matrix.
    rho_white : float or (n,) array_like
        The reference's luminance factor (1 for a perfect diffuser), > 0.
    domain : AngleGrid or DirectionSet, optional
        H's domain; on a `DirectionSet` the reference's field carries the cosine of each
        direction (default: an angle grid).

    Returns
    -------
    (m,) ndarray
        The reference's pixel value under each illumination.

    Raises
    ------
    ShapeError
        If rho_white is neither a number nor one value per grid angle.
    InvalidInputError
        If rho_white is not > 0.

    Examples
    --------
    >>> white_response(np.array([[0.5, 0.5], [0.2, 0.0]]), 0.9)
    array([0.9 , 0.18])
    >>> dome = DirectionSet.from_vectors([[0, 0, 1], [0.6, 0, 0.8], [0, 0.6, 0.8]])
    >>> white_response(np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 0.5]]), domain=dome)
    array([1. , 0.8])
    """
    H = matrix(H, "system matrix H")
    n = H.shape[1]
    rho = finite_array(rho_white, "rho_white")
    if rho.shape not in ((), (n,)):
        raise ShapeError(f"rho_white must be a number or have shape ({n},), got {rho.shape}")
    if np.any(rho <= 0.0):
        raise InvalidInputError(f"rho_white must be > 0 (a white reference reflects), got {rho}")
    if isinstance(domain, DirectionSet):
        if domain.n != n:
            raise ShapeError(f"H has {n} columns but the domain has n = {domain.n} directions")
        return H @ (np.broadcast_to(rho, (n,)) * np.maximum(domain.vectors[:, 2], 0.0))
    return H @ np.broadcast_to(rho, (n,))


def flat_field(
    raw: ArrayLike,
    white_response: ArrayLike,
    *,
    dark: ArrayLike | None = None,
    white: ArrayLike | None = None,
    channel_gain: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Return photographs as pixel values in the rig's units (flat-field normalisation).

    For frame i, with an optional dark frame d and a white frame w_i of a diffuse target
    photographed under the same illumination:

    - with white frames: ``v_i = (raw_i - d) / (w_i - d) * white_i``, ``white_i`` the
      target's pixel value in the rig's units (`white_response`; the sensitivity and the
      lights' spatial fall-off cancel in the ratio, and the factor puts the result in the
      rig's units, so the rig's estimator applies);
    - without: ``v_i = (raw_i - d) / g_c`` with ``g_c = s_c / s`` the relative sensitivity
      of channel c when the rig gives one per channel (else 1).

    Parameters
    ----------
    raw : (m, ...) array_like
        The m frames (any real dtype), e.g. (m, H, W, C) or a band of rows of them.
    white_response : (m,) array_like
        The white target's pixel value under each illumination (used with `white`).
    dark : (1, ...) or (m, ...) array_like, optional
        Dark frame(s): one for all illuminations, or one each.
    white : (m, ...) array_like, optional
        White-target frames, one per illumination.
    channel_gain : (C,) array_like, optional
        ``s_c / s`` per channel (the last axis), used only without white frames.

    Returns
    -------
    v : (m, ...) float32 ndarray
        The pixel values (a new array).

    Raises
    ------
    FlatFieldError
        A white frame not brighter than the dark level somewhere (its ``frame``,
        ``position`` within the frame and ``count`` say where).
    NonFiniteSampleError
        NaN or inf in the result (from NaN or inf samples; where, likewise).

    Examples
    --------
    >>> raw = np.array([[[10.0]], [[30.0]]])            # 2 frames of one pixel
    >>> white = np.array([[[20.0]], [[40.0]]])
    >>> flat_field(raw, [0.5, 2.0], dark=np.array([[[0.0]]]) + 10.0, white=white).ravel()
    array([0.       , 1.3333334], dtype=float32)
    """
    v = np.asarray(raw).astype(np.float32)
    dark_frames = None if dark is None else np.asarray(dark)  # subtracted in its own dtype
    if dark_frames is not None:
        v -= dark_frames
    if white is not None:
        span = np.asarray(white).astype(np.float32)
        if dark_frames is not None:
            span -= dark_frames
        bad = ~(span > 0)
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            count = int(bad.sum())
            raise FlatFieldError(
                f"white frame {first[0] + 1} is not brighter than the dark level at {count} "
                f"samples (first at index {first[1:]}); flat-field normalisation needs "
                "white > dark everywhere",
                first[0],
                first[1:],
                count,
            )
        scale = np.asarray(white_response, dtype=np.float32)
        v /= span
        v *= scale.reshape(scale.shape + (1,) * (v.ndim - 1))
    elif channel_gain is not None:
        v /= np.asarray(channel_gain, dtype=np.float32)
    if _finite_by_dtype(raw, dark_frames, white, channel_gain):
        return v
    if not np.isfinite(v).all():
        bad = ~np.isfinite(v)
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise NonFiniteSampleError(
            f"image {first[0] + 1} (or its dark frame) has NaN or inf samples (first at index "
            f"{first[1:]}); expected finite pixel values",
            first[0],
            first[1:],
            int(bad.sum()),
        )
    return v


#: Gains at least this large keep every integer sample (at most 2**64) finite in float32.
_MIN_EXACT_GAIN = 1e-18


def _finite_by_dtype(
    raw: ArrayLike, dark: np.ndarray | None, white: ArrayLike | None, gain: ArrayLike | None
) -> bool:
    """Whether `flat_field`'s result is finite whatever the samples: integer frames and
    dark frames, no white frames, and channel gains finite and not near 0 (the check of
    every value, a pass as long as the conversion, is then skipped)."""
    integer = np.asarray(raw).dtype.kind in "ui" and (dark is None or dark.dtype.kind in "ui")
    if not integer or white is not None:
        return False
    if gain is None:
        return True
    gains = np.abs(np.asarray(gain, dtype=np.float64))
    return bool(np.all(np.isfinite(gains) & (gains >= _MIN_EXACT_GAIN)))


def condition_number(H: ArrayLike) -> float:
    """Return the 2-norm condition number s_max / s_min of a matrix (inf when singular).

    Parameters
    ----------
    H : (m, n) array_like
        The matrix, e.g. the system matrix; s_min is its min(m, n)-th singular value.

    Returns
    -------
    float
        ``inf`` for a rank-deficient (or overflowing) matrix.

    Examples
    --------
    >>> condition_number([[2.0, 0.0], [0.0, 0.5]])
    4.0
    >>> condition_number([[1.0, 0.0], [0.0, 0.0]])
    inf
    """
    return singular_value_ratio(np.linalg.svd(matrix(H, "matrix H"), compute_uv=False))


def singular_value_ratio(singular_values: ArrayLike) -> float:
    """s_max / s_min of singular values in decreasing order (inf when s_min is 0).

    The one formula of the condition number, for callers that have the singular values.

    Parameters
    ----------
    singular_values : (k,) array_like
        Non-negative, decreasing (as `numpy.linalg.svd` returns them).

    Returns
    -------
    float

    Examples
    --------
    >>> singular_value_ratio([4.0, 2.0, 0.5])
    8.0
    """
    s = np.asarray(singular_values, dtype=np.float64)
    if s.size == 0 or not s[-1] > 0:
        return math.inf
    value = float(s[0] / s[-1])
    return value if math.isfinite(value) else math.inf
