"""Each plane image of an object's RTI export as an IIIF Image API 3.0 image service.

OpenLIME's RTI layer reads its planes through a layout; its IIIF layout takes one
info.json per raster. Here every export plane image (three coefficient planes in R, G, B,
the 8-bit codes of `service.rti.export.export_planes`) has its own image service:

- ``/v1/objects/{id}/rti/{export}/info.json``: the export's relight ``info.json``
  (``export`` is ``ptm``, ``hsh``, ``hsh4`` or ``bln``, with the export's defaults);
- ``/v1/objects/{id}/rti/{export}/plane_{j}/info.json`` and
  ``.../plane_{j}/{region}/{size}/{rotation}/{quality}.{format}``: plane image j, regions
  and sizes as the objects' IIIF (`service.objects.iiif`'s parsers and limits),
  ``default``/``color`` (the codes) or ``gray``, ``png`` (the codes exactly at full size)
  or ``jpg``. Resampled sizes interpolate the codes bilinearly.

The planes of one export are computed once per object and kept in a bounded cache
(`PlaneCache`): an export reads every pixel of the object.

Offers `EXPORTS`, `PlaneCache`, `plane_image`, `plane_info`, `render_plane`.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from threading import Lock
from typing import Any

import imagecodecs
import numpy as np

from models.luma import luma
from service.errors import NotFound
from service.objects.iiif import (
    CONTEXT,
    IIIFError,
    SizeLimits,
    parse_region,
    parse_rotation,
    parse_size,
)
from service.objects.schemas import TILE_SIZE, IIIFInfo
from service.rti.export import ExportOptions

__all__ = ["EXPORTS", "PLANE_FORMATS", "PlaneCache", "plane_image", "plane_info", "render_plane"]

EXPORTS = {
    "ptm": ExportOptions("ptm", format="png"),
    "hsh": ExportOptions("hsh", format="png"),
    "hsh4": ExportOptions("hsh", format="png", terms=4),
    "bln": ExportOptions("bln", format="png"),
}
PLANE_FORMATS = {"png": "image/png", "jpg": "image/jpeg"}
_QUALITIES = ("default", "color", "gray")
#: At most this many exports, and this many bytes of plane codes, are kept.
_CACHE_ENTRIES = 8
_CACHE_BYTES = 1 << 29
_JPEG_QUALITY = 95


class PlaneCache:
    """Exports (info.json, codes) by (object id, export name), bounded by count and bytes."""

    def __init__(self) -> None:
        self._entries: OrderedDict[tuple[str, str], tuple[dict[str, Any], np.ndarray]] = (
            OrderedDict()
        )
        self._lock = Lock()

    def get(
        self, key: tuple[str, str], build: Callable[[], tuple[dict[str, Any], np.ndarray]]
    ) -> tuple[dict[str, Any], np.ndarray]:
        """The cached export, or ``build()``'s (objects are immutable: no invalidation)."""
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                self._entries.move_to_end(key)
                return hit
        value = build()
        with self._lock:
            self._entries[key] = value
            while len(self._entries) > _CACHE_ENTRIES or (
                len(self._entries) > 1
                and sum(c.nbytes for _, c in self._entries.values()) > _CACHE_BYTES
            ):
                self._entries.popitem(last=False)
        return value


def plane_image(codes: np.ndarray, plane: str) -> np.ndarray:
    """The image (H, W, 3) uint8 ``plane_{j}`` of codes (H, W, nplanes); `NotFound` else."""
    count = -(-codes.shape[-1] // 3)
    j = plane.removeprefix("plane_")
    if not (plane.startswith("plane_") and j.isdigit() and int(j) < count):
        raise NotFound(
            f"{plane!r} is not a plane image of this export (plane_0 to plane_{count - 1})"
        )
    image = np.zeros((*codes.shape[:2], 3), dtype=np.uint8)
    part = codes[..., 3 * int(j) : 3 * int(j) + 3]
    image[..., : part.shape[-1]] = part
    return image


def plane_info(width: int, height: int, base_uri: str, limits: SizeLimits) -> dict[str, Any]:
    """The IIIF info.json of one plane image."""
    levels = max(0, math.ceil(math.log2(max(width, height, 1))))
    document = {
        "@context": CONTEXT,
        "id": base_uri,
        "type": "ImageService3",
        "protocol": "http://iiif.io/api/image",
        "profile": "level2",
        "width": width,
        "height": height,
        "maxArea": limits.max_area,
        "maxWidth": limits.max_width,
        "maxHeight": limits.max_height,
        "sizes": [],
        "tiles": [
            {
                "width": TILE_SIZE,
                "height": TILE_SIZE,
                "scaleFactors": [2**k for k in range(levels + 1)],
            }
        ],
        "extraQualities": ["color", "gray"],
        "extraFormats": [],
        "extraFeatures": ["mirroring", "sizeUpscaling"],
    }
    return IIIFInfo.model_validate(document).model_dump(by_alias=True)


def _resample(image: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """Bilinear samples (out_h, out_w, 3) float32 of an image at pixel centres."""
    h, w = image.shape[:2]
    if (h, w) == (out_h, out_w):
        return image.astype(np.float32)
    cols = np.clip((np.arange(out_w) + 0.5) * (w / out_w) - 0.5, 0, w - 1)
    rows = np.clip((np.arange(out_h) + 0.5) * (h / out_h) - 0.5, 0, h - 1)
    c0, r0 = np.floor(cols).astype(int), np.floor(rows).astype(int)
    c1, r1 = np.minimum(c0 + 1, w - 1), np.minimum(r0 + 1, h - 1)
    fc = (cols - c0).astype(np.float32)[None, :, None]
    fr = (rows - r0).astype(np.float32)[:, None, None]
    f = image.astype(np.float32)
    top = f[r0][:, c0] * (1 - fc) + f[r0][:, c1] * fc
    bottom = f[r1][:, c0] * (1 - fc) + f[r1][:, c1] * fc
    return top * (1 - fr) + bottom * fr


def render_plane(
    image: np.ndarray,
    region: str,
    size: str,
    rotation: str,
    quality: str,
    output_format: str,
    limits: SizeLimits,
) -> tuple[bytes, str]:
    """One IIIF image request of a plane image: (bytes, media type)."""
    if quality not in _QUALITIES:
        raise IIIFError(f"quality {quality!r} is not one of {list(_QUALITIES)}")
    if output_format not in PLANE_FORMATS:
        raise IIIFError(f"format {output_format!r} is not one of {list(PLANE_FORMATS)}")
    height, width = image.shape[:2]
    x, y, w, h = parse_region(region, width, height)
    out_w, out_h = parse_size(size, w, h, limits)
    mirror, turns = parse_rotation(rotation)
    values = _resample(image[y : y + h, x : x + w], out_h, out_w)
    if quality == "gray":
        values = luma(values)
    if mirror:
        values = values[:, ::-1]
    if turns:
        values = np.rot90(values, k=-turns, axes=(0, 1))
    pixels = np.clip(np.rint(values), 0, 255).astype(np.uint8)
    pixels = np.ascontiguousarray(pixels[..., 0] if pixels.shape[-1] == 1 else pixels)
    if output_format == "png":
        return bytes(imagecodecs.png_encode(pixels, level=1)), PLANE_FORMATS["png"]
    encoded = imagecodecs.jpeg8_encode(pixels, level=_JPEG_QUALITY, subsampling="444")
    return bytes(encoded), PLANE_FORMATS["jpg"]
