"""Per-pixel work on decoded image stacks, in tiles.

Photographs become pixel vectors in the rig's units, then one matrix product per tile
turns them into BRDF maps, the compact coefficient stack, or relit images. Only one
tile of float32 temporaries exists at a time, so peak memory stays near the decoded
input plus the output plus a constant.

Normalisation is `models.system.flat_field` (dark, white frames, the rig's white
response and channel gains), one band of rows at a time; the linear map is
`models.estimators.LinearOperator` (with its one overflow rule), applied to each tile in
columns. This module holds the tiling and turns their domain errors into the image
errors that name rows and columns.

Offers:

- `Normalisation`: dark and white frames, the rig's white response and channel gains.
- `linear_map(stack, normalisation, A, c, ...)`: ``A^t v + c`` for every pixel of a
  stack, in tiles, in either output layout.
- `map_tiles(stack, normalisation, function, k, ...)`: any per-pixel function (e.g. a
  model fit) the same way; `TileFunction` is its signature.
- `checked_product(A, c)`: the tile function of `linear_map` with its overflow rule.
- `kept_frames(stack, normalisation, affine)`: integer frames that normalising leaves
  as they are, pixel vectors last, in their own dtype (an object's stored stack).
- `FlatFieldError`, `NonFiniteImageError`: images that cannot be normalised (422).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np

from models import errors as model_errors
from models.estimators import LinearOperator, PixelWindow
from models.system import flat_field
from service.budget import check_time
from service.errors import Unprocessable
from service.images.decode import ImageError
from service.settings import DEFAULT_TILE_PIXELS

__all__ = [
    "FlatFieldError",
    "NonFiniteImageError",
    "Normalisation",
    "TileFunction",
    "checked_product",
    "kept_frames",
    "linear_map",
    "map_tiles",
]


#: ``function(v, out)``: the outputs (k, Q) of Q normalised pixel vectors v (m, Q).
TileFunction = Callable[[np.ndarray, np.ndarray], None]


class FlatFieldError(ImageError, Unprocessable):
    """White frames not brighter than the dark level somewhere: no flat-field possible."""


class NonFiniteImageError(ImageError, Unprocessable):
    """Floating-point images with NaN or inf samples, or results that overflow float32."""


@dataclass(frozen=True)
class Normalisation:
    """How raw frames become pixel vectors in the rig's units.

    Attributes
    ----------
    white_response : (m,) ndarray
        The white target's pixel values in the rig's units
        (`models.system.white_response`), the flat-field scale.
    dark : (1, H, W, C) or (m, H, W, C) ndarray or None
        Dark frame(s) subtracted first (one for all illuminations, or one each).
    white : (m, H, W, C) ndarray or None
        White-target frames, one per illumination, for flat-field normalisation.
    channel_gain : (C,) ndarray or None
        ``s_c / s`` per channel, used only without white frames (None: all 1).
    """

    white_response: np.ndarray
    dark: np.ndarray | None = None
    white: np.ndarray | None = None
    channel_gain: np.ndarray | None = None


def linear_map(
    stack: np.ndarray,
    normalisation: Normalisation,
    A: np.ndarray,
    c: np.ndarray,
    *,
    layout: Literal["last", "first"] = "last",
    out_gain: np.ndarray | None = None,
    tile_pixels: int = DEFAULT_TILE_PIXELS,
) -> np.ndarray:
    """Apply ``y = A^t v + c`` to the normalised pixel vector of every pixel.

    Parameters
    ----------
    stack : (m, H, W, C) ndarray
        Raw frames, any real dtype.
    normalisation : Normalisation
        Dark, white and gains turning raw frames into the rig's pixel units.
    A : (m, k) ndarray
        The linear map, e.g. ``W[sel].T`` (BRDF at selected angles), the identity
        (coefficients) or ``(h_new W)^t`` (relighting).
    c : (k,) ndarray
        The offset, e.g. ``b[sel]`` or ``h_new b``.
    layout : {"last", "first"}
        Output ``(H, W, C, k)`` (maps with the vector last) or ``(k, H, W, C)`` (one
        image per output).
    out_gain : (C,) ndarray, optional
        Factor per channel applied to the result (a camera's channel sensitivity when
        relighting).
    tile_pixels : int
        Pixels per channel processed at once (bounds the temporaries).

    Returns
    -------
    y : (H, W, C, k) or (k, H, W, C) float32 ndarray

    Raises
    ------
    FlatFieldError
        A white frame not brighter than the dark level at some pixel.
    NonFiniteImageError
        NaN or inf in floating-point frames, or inputs whose results would overflow
        float32.
    """
    gain_peak = 1.0 if out_gain is None else float(np.max(np.abs(out_gain)))
    product, k = checked_product(A, c, headroom=max(gain_peak, 1.0))
    return map_tiles(
        stack,
        normalisation,
        product,
        k,
        layout=layout,
        out_gain=out_gain,
        tile_pixels=tile_pixels,
    )


def checked_product(
    A: np.ndarray, c: np.ndarray, *, headroom: float = 1.0
) -> tuple[TileFunction, int]:
    """The tile function ``out = A^t v + c`` of `linear_map`, with its overflow rule.

    Finite pixel values whose results leave the float32 range are a `NonFiniteImageError`
    (422); the rule is `models.estimators.LinearOperator`'s. Object uploads apply the
    estimator's map with it too, so a stack estimation refuses is never stored.

    Parameters
    ----------
    A : (m, k) ndarray
        The linear map.
    c : (k,) ndarray
        The offset.
    headroom : float
        Factor (>= 1) applied to the results afterwards (a channel gain).

    Returns
    -------
    function : TileFunction
        Writes the (k, Q) results of (m, Q) pixel vectors.
    k : int
        Outputs per pixel vector.
    """
    A_t = np.asarray(A, dtype=np.float64).T  # (k, m)
    operator = LinearOperator(A_t, c, np.float32, headroom=headroom)

    def product(v: np.ndarray, out: np.ndarray) -> None:
        try:
            operator.apply(v, out, layout="columns", overflow="raise")
        except model_errors.OverflowRangeError as exc:
            raise NonFiniteImageError(
                f"the normalised pixel values reach magnitude {exc.peak:.3g}, which this map "
                f"(largest absolute row sum {operator.row_norm:.3g}) takes beyond the float32 "
                "range; expected pixel values (and target intensities) on the scale of the rig's"
            ) from None

    return product, operator.k


def map_tiles(
    stack: np.ndarray,
    normalisation: Normalisation,
    function: TileFunction,
    k: int,
    *,
    layout: Literal["last", "first"] = "last",
    out_gain: np.ndarray | None = None,
    tile_pixels: int = DEFAULT_TILE_PIXELS,
    located: Callable[[PixelWindow], TileFunction] | None = None,
) -> np.ndarray:
    """Apply a per-pixel function to the normalised pixel vectors, one tile at a time.

    Parameters
    ----------
    stack : (m, H, W, C) ndarray
        Raw frames, any real dtype.
    normalisation : Normalisation
        Dark, white and gains turning raw frames into the rig's pixel units.
    function : callable ``(v, out) -> None``
        Writes the k outputs of the Q pixel vectors ``v`` (m, Q) float32 into ``out``
        (k, Q) float32: the tile's place in the output, a strided view (write it in place,
        e.g. ``out[...] = ...`` or a ufunc's ``out=``; a reshape of it may be a copy).
    k : int
        Outputs per pixel and channel.
    layout, out_gain, tile_pixels
        As in `linear_map`.
    located : callable, optional
        ``located(window)``: the function of the tile at a
        `models.estimators.PixelWindow` instead of ``function`` (a map that varies
        across the image: `models.estimators.PixelMap.at`).

    Returns
    -------
    y : (H, W, C, k) or (k, H, W, C) float32 ndarray

    Raises
    ------
    FlatFieldError, NonFiniteImageError
        As in `linear_map`; a function's `models.errors.OverflowRangeError` (a linear
        map's results beyond the float32 range) is a `NonFiniteImageError`.
    """
    m, height, width, channels = stack.shape
    shape = (height, width, channels, k) if layout == "last" else (k, height, width, channels)
    out = np.empty(shape, dtype=np.float32)
    flat = out.reshape(-1, k) if layout == "last" else out.reshape(k, -1)
    rows = max(1, min(height, tile_pixels // max(1, width)))
    row_size = width * channels
    gain = None if out_gain is None else np.asarray(out_gain, dtype=np.float32)
    for r0 in range(0, height, rows):
        check_time()  # a request past its budget stops here (service.budget)
        r1 = min(height, r0 + rows)
        v = _normalised_tile(stack, normalisation, r0, r1).reshape(m, -1)
        p0, p1 = r0 * row_size, r1 * row_size
        # The function writes the tile's place in the output itself: a (k, Q) view, its
        # columns contiguous ("last") or its rows ("first"). No tile buffer, no copy after
        # (a product writes the transposed view at BLAS speed; a copy transposing (k, Q)
        # into (Q, k) cost 3-4x the product).
        result = flat[p0:p1].T if layout == "last" else flat[:, p0:p1]
        tile = function
        if located is not None:
            tile = located(PixelWindow((height, width), r0, 0, r1 - r0, width, 1, channels))
        try:
            tile(v, result)
        except model_errors.OverflowRangeError as exc:
            raise NonFiniteImageError(
                f"the normalised pixel values reach magnitude {exc.peak:.3g}, which this "
                "map takes beyond the float32 range; expected pixel values (and target "
                "intensities) on the scale of the rig's"
            ) from None
        if gain is not None:
            by_channel = result.reshape(k, -1, channels)  # splits an axis: a view
            np.multiply(by_channel, gain, out=by_channel)
    return out


def _normalised_tile(
    stack: np.ndarray, normalisation: Normalisation, r0: int, r1: int
) -> np.ndarray:
    """Rows ``r0:r1`` of all frames in the rig's units, ``(m, rows, W, C)`` float32."""
    dark, white = normalisation.dark, normalisation.white
    try:
        return flat_field(
            stack[:, r0:r1],
            normalisation.white_response,
            dark=None if dark is None else dark[:, r0:r1],
            white=None if white is None else white[:, r0:r1],
            channel_gain=normalisation.channel_gain,
        )
    except model_errors.FlatFieldError as exc:
        row, column = exc.position[0], exc.position[1]
        raise FlatFieldError(
            f"white frame {exc.frame + 1} is not brighter than the dark level at "
            f"{exc.count} samples (first at row {r0 + row}, column {column}); "
            "flat-field normalisation needs white > dark everywhere"
        ) from None
    except model_errors.NonFiniteSampleError as exc:
        row, column = exc.position[0], exc.position[1]
        raise NonFiniteImageError(
            f"image {exc.frame + 1} (or its dark frame) has NaN or inf samples (first at row "
            f"{r0 + row}, column {column}); expected finite pixel values"
        ) from None


#: Integer samples float32 holds exactly (every value up to 2**24).
_EXACT_FRAME_DTYPES = frozenset({np.dtype(np.uint8), np.dtype(np.uint16)})


def kept_frames(
    stack: np.ndarray,
    normalisation: Normalisation,
    affine: tuple[np.ndarray, np.ndarray] | None,
) -> np.ndarray | None:
    """The frames as pixel vectors ``(H, W, C, m)`` in their own dtype, or None.

    For uint8 and uint16 frames without dark or white frames and with channel gains 1,
    the normalised pixel vectors are the samples themselves (`models.system.flat_field`
    converts them to float32 exactly): kept as they are, a stack is half the bytes of its
    float32 values, and reading it as float32 gives those values bit for bit.

    ``affine`` is the estimator's map (`models.estimators.PixelMap.affine`, None: no
    product per pixel): the frames are kept only where its overflow rule
    (`models.estimators.LinearOperator.check_overflow`) cannot fire for any sample of
    the dtype, so no stack is kept that `map_tiles` with `checked_product` refuses.
    None: normalise as `map_tiles` does.
    """
    if stack.dtype not in _EXACT_FRAME_DTYPES or normalisation.dark is not None:
        return None
    gain = normalisation.channel_gain
    if normalisation.white is not None or (gain is not None and np.any(gain != 1.0)):
        return None
    if affine is not None:
        A, c = affine
        row_norm = float(np.max(np.abs(A).sum(axis=1), initial=0.0))
        peak = float(np.iinfo(stack.dtype).max)
        # a quarter of the operator's own bound (half the float32 range): never refused
        if not peak * row_norm + float(np.max(np.abs(c), initial=0.0)) <= _F32_MAX / 4:
            return None
    return _vectors_last(stack)


_F32_MAX = float(np.finfo(np.float32).max)


def _vectors_last(stack: np.ndarray) -> np.ndarray:
    """``(m, H, W, C)`` as a C-contiguous ``(H, W, C, m)`` copy, in bands of rows on
    threads (NumPy's copy releases the GIL)."""
    m, height, width, channels = stack.shape
    out = np.empty((height, width, channels, m), dtype=stack.dtype)
    workers = max(1, min(4, os.cpu_count() or 1))
    rows = max(1, -(-height // (4 * workers)))

    check_time()  # the budget is the request's (its context is not the pool's threads')

    def copy(r0: int) -> None:
        out[r0 : r0 + rows] = np.moveaxis(stack[:, r0 : r0 + rows], 0, -1)

    with ThreadPoolExecutor(workers, thread_name_prefix="frames") as pool:
        list(pool.map(copy, range(0, height, rows)))
    return out
