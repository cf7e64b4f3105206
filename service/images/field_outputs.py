"""The maps of a hemisphere capture's reflectance fields: ``?output=`` of estimate/images.

On a hemisphere rig an estimator estimates per pixel the reflectance field f on the rig's
directions (`models.domain`); RTI viewers and photometric stereo want maps of it
(`models.field_maps`):

- ``normals`` ((H, W, 3) unit) and ``albedo`` ((H, W[, C])): from the field's first
  moment ``M = A f`` (`models.field_maps.moment_operator`), which is a linear map of the
  field, so the estimator's operator for it gives it straight from the m pixel values
  (for a linear estimator ``(A W) v + A b``, three dot products per pixel, the way a
  relit value is one: `models.estimators.BrdfEstimator.relighting`); the normal of a
  colour pixel is that of its channels' mean moment, its albedo one per channel;
- ``kd``, ``ks``, ``gloss`` ((H, W[, C])): isotropic Ward fitted to each pixel's field
  (`models.field_maps.ward_maps`, OpenLIME's convention), in tiles of rows.

`OUTPUTS` names them; `check_output(...)` refuses what cannot be answered (422);
`field_map_tiles(...)` computes one from a prepared stack; `normals_albedo_of(...)` the
normal and albedo of stored pixel vectors (object tiles and pixels).
"""

from __future__ import annotations

import numpy as np

from models.field_maps import moment_operator, normals_albedo_from_moments, ward_maps
from service.images.pipeline import Normalisation, map_tiles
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
    """Numbers per pixel vector that the computation of ``output`` holds (3 moments or 1)."""
    return 3 if output in MOMENT_OUTPUTS else 1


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
        Pixels per tile of the moments (the Ward fit's tiles are smaller, by n).

    Returns
    -------
    ndarray
        ``(H, W, 3)`` normals, else ``(H, W[, C])``.
    """
    estimator, domain = context.estimator, context.domain  # type: ignore[attr-defined]
    if output in MOMENT_OUTPUTS:
        moments = estimator.relighting(moment_operator(domain))
        M = map_tiles(stack, normalisation, moments.columns, 3, tile_pixels=tile_pixels)
        if output == "normals":
            normals, _ = normals_albedo_from_moments(M.mean(axis=2, dtype=np.float64), domain)
            return np.asarray(normals, dtype=np.float32)
        _, albedo = normals_albedo_from_moments(M.astype(np.float64), domain)
        return _channels(np.asarray(albedo, dtype=np.float32), channel_axis)
    field = estimator.pixel_map("brdf")
    camera = context.camera  # type: ignore[attr-defined]

    def ward(v: np.ndarray, out: np.ndarray) -> None:
        out[0] = ward_maps(field.rows(v.T), domain, camera)[output]

    rows = max(1, _WARD_TILE_VALUES // max(1, field.k))
    values = map_tiles(stack, normalisation, ward, 1, tile_pixels=min(tile_pixels, rows))
    return _channels(values[..., 0], channel_axis)


def normals_albedo_of(context: object, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals (..., 3) and albedo (..., C) of pixel vectors ``v`` (..., C, m) float32.

    The normal is that of the channels' mean moment (as ``output=normals``), the albedo
    one per channel.
    """
    estimator, domain = context.estimator, context.domain  # type: ignore[attr-defined]
    moments = estimator.relighting(moment_operator(domain))
    flat = np.ascontiguousarray(v, dtype=np.float32).reshape(-1, v.shape[-1])
    M = moments.rows(flat).astype(np.float64).reshape(*v.shape[:-1], 3)
    normals, _ = normals_albedo_from_moments(M.mean(axis=-2), domain)
    _, albedo = normals_albedo_from_moments(M, domain)
    return np.asarray(normals, dtype=np.float32), np.asarray(albedo, dtype=np.float32)


def _channels(values: np.ndarray, channel_axis: bool) -> np.ndarray:
    """(H, W, C) maps as (H, W) for grey images."""
    return values if channel_axis else values[..., 0]
