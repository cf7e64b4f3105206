"""Encoding BRDF maps, coefficient stacks and relit images for download.

Offers:

- `write_tiff_pages(file, pages, descriptions)`: a multi-page float32 TIFF, one page
  per leading index, each page's ImageDescription a JSON object.
- `encode_png16(image, scale)`: a 16-bit grey or RGB PNG of ``scale * image``, clipped to
  0..65535 and rounded.
- `write_zip(file, members)`: a zip archive of already-encoded files (stored, since PNG
  is compressed already).
- `encode_image(values, output, scale, reference)`: rendered values (a tile, an IIIF
  region) as 8/16-bit PNG or float32 TIFF, exposed by a factor or auto.
- `TIFF_SOFTWARE`: the Software tag written into TIFF files.
- `HIGHLIGHT_PERCENTILE`, `highlight_reference(values)`: auto exposure, the one rule of
  relight and of the objects' tiles: this percentile of the lit values maps to full scale.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from typing import IO, Any

import imagecodecs
import numpy as np
import tifffile

from brdf_client.wire import PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE

__all__ = [
    "HIGHLIGHT_PERCENTILE",
    "TIFF_SOFTWARE",
    "encode_image",
    "encode_png8",
    "encode_png16",
    "write_tiff_pages",
    "write_zip",
]

TIFF_SOFTWARE = "brdf-estimation"
_PNG_LEVEL = 3  # zlib level: 16-bit photographs barely compress more at 9, at many times the cost
_UINT16_MAX = 65535


def write_tiff_pages(
    file: IO[bytes],
    pages: Iterable[np.ndarray],
    descriptions: Sequence[Mapping[str, Any]],
) -> None:
    """Write a multi-page float32 TIFF.

    Parameters
    ----------
    file : binary file object
        Seekable destination.
    pages : iterable of (H, W) or (H, W, 3) ndarray
        One image per page (grey, or RGB when the last axis has 3 channels).
    descriptions : sequence of mapping
        One JSON-able mapping per page, written as the page's ImageDescription.
    """
    with tifffile.TiffWriter(file, bigtiff=None) as writer:
        for page, description in zip(pages, descriptions, strict=True):
            page32 = np.ascontiguousarray(page, dtype=np.float32)
            rgb = page32.ndim == 3 and page32.shape[-1] == 3
            writer.write(
                page32,
                photometric="rgb" if rgb else "minisblack",
                description=json.dumps(dict(description)),
                metadata=None,
                software=TIFF_SOFTWARE,
            )


#: Auto exposure maps this percentile of an image's lit values to full scale: highlights
#: stay in range (at most 0.5 % of the lit pixels clip), where a perfect diffuser's value
#: clipped most of a glossy object's pixels near the mirror angle (issue 16).
HIGHLIGHT_PERCENTILE = 99.5
#: Values a percentile is taken over at most (a strided sample beyond).
_PERCENTILE_VALUES = 1_000_000


def highlight_reference(values: np.ndarray) -> float | None:
    """The value auto exposure maps to full scale: `HIGHLIGHT_PERCENTILE` of the lit values.

    Parameters
    ----------
    values : ndarray
        Relit values, any shape; NaN (pixels a fit could not fit) and values <= 0 (unlit)
        are left out.

    Returns
    -------
    float or None
        The percentile, or None when no value is lit (the caller falls back on a perfect
        diffuser's value).

    Examples
    --------
    >>> highlight_reference(np.arange(1001.0))
    995.0
    >>> highlight_reference(np.zeros(4)) is None
    True
    """
    flat = np.ravel(values)
    flat = flat[:: max(1, flat.size // _PERCENTILE_VALUES)]
    lit = flat[np.isfinite(flat) & (flat > 0)]
    if lit.size == 0:
        return None
    return float(np.percentile(lit, HIGHLIGHT_PERCENTILE))


def encode_png16(image: np.ndarray, scale: float = 1.0) -> bytes:
    """Encode an image as a 16-bit PNG.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        Values in pixel units.
    scale : float
        Factor applied before quantisation.

    Returns
    -------
    bytes
        PNG of ``round(clip(scale * image, 0, 65535))`` as uint16 (NaN as 0).
    """
    scaled = np.multiply(image, np.float32(scale), dtype=np.float32)
    np.nan_to_num(scaled, copy=False, nan=0.0)  # pixels a model fit could not fit
    np.clip(scaled, 0, _UINT16_MAX, out=scaled)
    np.rint(scaled, out=scaled)
    return bytes(imagecodecs.png_encode(scaled.astype(np.uint16), level=_PNG_LEVEL))


def encode_png8(image: np.ndarray) -> bytes:
    """Encode an image of small non-negative integers (e.g. class indices) as an 8-bit PNG.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        Values in 0 .. 255.

    Returns
    -------
    bytes
    """
    return bytes(imagecodecs.png_encode(np.asarray(image, dtype=np.uint8), level=_PNG_LEVEL))


def write_zip(file: IO[bytes], members: Iterable[tuple[str, bytes]]) -> None:
    """Write a zip archive of already-encoded files.

    Parameters
    ----------
    file : binary file object
        Destination.
    members : iterable of (str, bytes)
        Member names and contents.
    """
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, data in members:
            archive.writestr(name, data)


def encode_image(
    values: np.ndarray,
    output: str,
    scale: float | None,
    reference: float,
) -> tuple[bytes, str]:
    """Encode values as 8-bit PNG, 16-bit PNG or float32 TIFF.

    Parameters
    ----------
    values : (h, w, C) ndarray
        Values (grey when C = 1, RGB when C = 3).
    output : {"png8", "png16", "tiff"}
    scale : float or None
        Exposure factor; None is ``auto``: ``reference`` maps to full scale. A TIFF holds
        ``scale * values`` (the values themselves with ``auto``).
    reference : float
        See ``scale``.

    Returns
    -------
    (bytes, media type)
    """
    image = values[..., 0] if values.shape[-1] == 1 else values
    if output == "tiff":
        buffer = io.BytesIO()
        data = image if scale is None else image * np.float32(scale)
        tifffile.imwrite(buffer, np.ascontiguousarray(data, dtype=np.float32))
        return buffer.getvalue(), TIFF_MEDIA_TYPE
    full = 255.0 if output == "png8" else 65535.0
    factor = full / reference if scale is None and reference > 0 else (scale or 1.0)
    scaled = np.multiply(image, np.float32(factor), dtype=np.float32)
    np.nan_to_num(scaled, copy=False, nan=0.0, posinf=full, neginf=0.0)
    np.clip(scaled, 0.0, full, out=scaled)
    np.rint(scaled, out=scaled)
    pixels = scaled.astype(np.uint8 if output == "png8" else np.uint16)
    return bytes(imagecodecs.png_encode(pixels, level=1)), PNG_MEDIA_TYPE
