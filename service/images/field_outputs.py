"""The maps of a hemisphere capture's reflectance fields: ``?output=`` of estimate/images.

On a hemisphere rig an estimator estimates per pixel the reflectance field f on the rig's
directions (`models.domain`); RTI viewers and photometric stereo want maps of it
(`models.field_maps`):

- ``normals`` ((H, W, 3) unit) and ``albedo`` ((H, W[, C])): Lambertian least squares
  of each pixel's field on the directions the rig's lights reach (``H.sum(axis=0) > 0``),
  shadowed directions and a cone about the mirror direction left out, started from the
  field's first moment (`models.field_refine.refine_normals`; the moment alone is pulled
  by specular lobes); the field is computed per tile, on the seen directions only; the normal of
  a colour pixel is that of its channels' mean field, its albedo one per channel (the
  Lambertian factor on that normal);
- ``kd``, ``ks``, ``gloss`` ((H, W[, C])): isotropic Ward fitted to each pixel's field
  (`models.field_maps.ward_maps`, OpenLIME's convention), in tiles of rows.

A model fit (`models.model_fit.hemisphere`) has its own fitted normal, albedo (its
``rho_d``) and Ward maps per pixel: those are the maps (a colour pixel's normal the unit
mean of its channels' normals).

`OUTPUTS` names them; `check_output(...)` refuses what cannot be answered (422);
`field_map_tiles(...)` computes one from a prepared stack; `normals_albedo_of(...)` the
normal and albedo of stored pixel vectors (object tiles and pixels).
"""

from __future__ import annotations

import numpy as np

from models.estimators import PixelWindow
from models.field_maps import moment_operator, normals_albedo_from_moments, ward_maps
from models.field_refine import refine_normals
from models.reflectance.geometry import unit_or_zenith
from service.images.pipeline import Normalisation, TileFunction, map_tiles
from service.images.results import ImageRequestError

__all__ = [
    "MOMENT_OUTPUTS",
    "OUTPUTS",
    "WARD_OUTPUTS",
    "check_output",
    "field_map_tiles",
    "normals_albedo_of",
    "values_per_pixel",
]

MOMENT_OUTPUTS = ("normals", "albedo")
WARD_OUTPUTS = ("kd", "ks", "gloss")
OUTPUTS = (*MOMENT_OUTPUTS, *WARD_OUTPUTS)
#: Field values of one tile of the Ward fit (its temporaries are (Q, n) float64).
_WARD_TILE_VALUES = 1 << 21
#: Field values of one tile of the normals and albedo (float32 fields, float64 blocks).
_REFINE_TILE_VALUES = 1 << 22


def check_output(output: str, output_format: str, hemisphere: bool, estimator_id: str) -> None:
    """Refuse (`ImageRequestError`, 422) an output that is unknown, not asked for as
    ``.npy``, or of an in-plane rig (no fields over the hemisphere)."""
    if output not in OUTPUTS:
        raise ImageRequestError(
            f"output {output!r} is not offered; expected one of {list(OUTPUTS)}"
        )
    if output_format != "npy":
        raise ImageRequestError(
            f"output={output} answers a float32 .npy; ask for format=npy, not {output_format}"
        )
    if not hemisphere:
        raise ImageRequestError(
            f"output={output} needs a hemisphere rig (its reflectance fields over lights "
            f"from all around); {estimator_id} is for an in-plane rig: ask for the BRDF "
            "maps (no output)"
        )


def values_per_pixel(output: str) -> int:
    """Numbers per pixel vector that the computation of ``output`` holds (the normal and
    the albedo, 4, or 1)."""
    return 4 if output in MOMENT_OUTPUTS else 1


def field_map_tiles(
    context: object,
    stack: np.ndarray,
    normalisation: Normalisation,
    output: str,
    *,
    channel_axis: bool,
    tile_pixels: int,
) -> np.ndarray:
    """One map of the fields of a decoded stack, float32.

    Parameters
    ----------
    context : service.images.service.ImageContext
        The estimator and its hemisphere rig (``domain`` a `DirectionSet`, ``camera``).
    stack, normalisation
        The decoded frames (m, H, W, C) and how they become pixel vectors.
    output : str
        One of `OUTPUTS`.
    channel_axis : bool
        Whether the images had a channel axis (the maps keep one, but normals).
    tile_pixels : int
        Pixels per tile (the fields' tiles are smaller, by n).

    Returns
    -------
    ndarray
        ``(H, W, 3)`` normals, else ``(H, W[, C])``.
    """
    estimator, domain = context.estimator, context.domain  # type: ignore[attr-defined]
    if output in MOMENT_OUTPUTS:
        return _normals_albedo_map(context, stack, normalisation, output, channel_axis,
                                   tile_pixels)  # fmt: skip
    field = estimator.pixel_map("brdf")
    camera = context.camera  # type: ignore[attr-defined]

    def ward(window: PixelWindow | None) -> TileFunction:
        located = field if window is None else field.at(window)

        def tile(v: np.ndarray, out: np.ndarray) -> None:
            if output in estimator.outputs:  # a model fit's own maps
                own = estimator.estimation(np.ascontiguousarray(v.T), include=frozenset({output}))
                out[0] = np.nan_to_num(own[output])
                return
            out[0] = ward_maps(located.rows(v.T), domain, camera)[output]

        return tile

    rows = max(1, _WARD_TILE_VALUES // max(1, field.k))
    values = map_tiles(stack, normalisation, ward(None), 1,
                       tile_pixels=min(tile_pixels, rows), located=ward)  # fmt: skip
    return _channels(values[..., 0], channel_axis)


def normals_albedo_of(
    context: object, v: np.ndarray, window: PixelWindow | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Normals (..., 3) and albedo (..., C) of pixel vectors ``v`` (..., C, m) float32.

    The normal is that of the channels' mean field (as ``output=normals``), the albedo
    one per channel. ``window``: where the pixels lie in their image (an estimator that
    varies across the image estimates each pixel at its own point).
    """
    flat = np.ascontiguousarray(v, dtype=np.float32).reshape(-1, v.shape[-1])
    normals, albedo = _normals_albedo_of_vectors(context, flat, v.shape[-2], window)
    return (
        np.asarray(normals, dtype=np.float32).reshape(*v.shape[:-2], 3),
        np.asarray(albedo, dtype=np.float32).reshape(v.shape[:-1]),
    )


def _normals_albedo_of_vectors(
    context: object, flat: np.ndarray, channels: int, window: PixelWindow | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Normals (Q, 3) and albedo (Q, C) of pixel vectors ``flat`` (Q C, m), channel last.

    One function of models (`refine_normals`) on the rig's seen directions: the field is
    computed there only (k of n values), started from the composed moment (A W v + A b).
    """
    estimator, domain = context.estimator, context.domain  # type: ignore[attr-defined]
    if "normals" in estimator.outputs:  # a model fit: its own normals and albedo (rho_d)
        return _fitted_normals_albedo(estimator, flat, channels)
    camera = context.camera  # type: ignore[attr-defined]
    seen = np.asarray(context.H).sum(axis=0) > 0  # type: ignore[attr-defined]
    moment = estimator.relighting(moment_operator(domain))
    field = estimator.pixel_map("brdf", np.flatnonzero(seen))
    if window is not None:
        moment, field = moment.at(window), field.at(window)
    M = moment.rows(flat).astype(np.float64)
    start, _ = normals_albedo_from_moments(M.reshape(-1, channels, 3).mean(axis=1), domain)
    f = np.nan_to_num(field.rows(flat)).reshape(-1, channels, field.k)
    normals, albedo = refine_normals(f.mean(axis=1), domain, start, seen=seen, camera=camera)
    if channels == 1:
        return normals, albedo[:, None]
    many = np.broadcast_to(normals[:, None, :], (*f.shape[:-1], 3))
    _, albedo = refine_normals(f, domain, many, seen=seen, camera=camera, iterations=0)
    return normals, albedo


def _fitted_normals_albedo(
    estimator: object, flat: np.ndarray, channels: int
) -> tuple[np.ndarray, np.ndarray]:
    """A model fit's normals (Q, 3) (the channels' mean, unit) and albedo (Q, C); a pixel
    without signal gets +z and 0."""
    result = estimator.estimation(flat)  # type: ignore[attr-defined]
    normals = np.nan_to_num(np.asarray(result["normals"], dtype=np.float64))
    normals = unit_or_zenith(normals.reshape(-1, channels, 3).mean(axis=1))
    albedo = np.nan_to_num(np.asarray(result["albedo"], dtype=np.float64))
    return normals, albedo.reshape(-1, channels)


def _normals_albedo_map(
    context: object,
    stack: np.ndarray,
    normalisation: Normalisation,
    output: str,
    channel_axis: bool,
    tile_pixels: int,
) -> np.ndarray:
    """``output=normals|albedo`` of a decoded stack: the fields per tile, then
    `_normals_albedo_of_vectors` (4 values per pixel and channel: the normal, repeated
    over the channels, and the channel's albedo)."""
    channels = stack.shape[3]

    def maps(window: PixelWindow | None) -> TileFunction:
        def tile(v: np.ndarray, out: np.ndarray) -> None:
            normals, albedo = _normals_albedo_of_vectors(
                context, np.ascontiguousarray(v.T), channels, window
            )
            out[:3] = np.repeat(normals, channels, axis=0).T
            out[3] = albedo.reshape(-1)

        return tile

    seen = int((np.asarray(context.H).sum(axis=0) > 0).sum())  # type: ignore[attr-defined]
    rows = max(1, _REFINE_TILE_VALUES // max(1, seen * channels))
    values = map_tiles(stack, normalisation, maps(None), 4,
                       tile_pixels=min(tile_pixels, rows), located=maps)  # fmt: skip
    if output == "normals":
        return np.ascontiguousarray(values[:, :, 0, :3])
    return _channels(np.ascontiguousarray(values[..., 3]), channel_axis)


def _channels(values: np.ndarray, channel_axis: bool) -> np.ndarray:
    """(H, W, C) maps as (H, W) for grey images."""
    return values if channel_axis else values[..., 0]
