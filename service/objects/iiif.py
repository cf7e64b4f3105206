"""The IIIF Image API 3.0 of stored objects: relit objects for the viewers archives run.

Each object under each view has its own image service, base URI
``/v1/objects/{object_id}/iiif/{view}``:

- ``view`` is ``default`` (the rig's first illumination, ``scale=auto``),
  ``illumination-{k}`` (the rig's illumination k, from 0), or the base64url encoding
  (padding optional) of a JSON object with any of ``light`` (one illumination in the
  rig's forms), ``illumination`` (an index), ``scale`` (a number: exposure factor; the
  default is auto), ``layer`` and ``angle_deg`` (as for tiles).
- ``{base}/info.json``: the image information (level 2: regions by pixels, percent and
  square; sizes ``max``, ``w,``, ``,h``, ``pct:n``, ``w,h``, ``!w,h`` with ``^``
  upscaling; rotations by 90 degrees and mirroring; qualities default, color, gray,
  bitonal; formats jpg and png, and tif (float32 values) as an extra format).
- ``{base}/{region}/{size}/{rotation}/{quality}.{format}``: the image.

Offers:

- `IIIFError`: a request the Image API calls an error (400, rendered as a problem).
- `View`, `parse_view(segment)`: the view segment.
- `info(loaded, base_uri, settings)`: the info.json document.
- `parse_region`, `parse_size`, `parse_rotation`: the URI parts, validated against the
  image by the rules of the specification.
- `render(loaded, view_light, view, region, size, rotation, quality, format)`: the
  encoded image.

Reference: IIIF Image API 3.0, https://iiif.io/api/image/3.0/ (sections 4.1-4.5, 5).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import imagecodecs
import numpy as np

from service.errors import BadRequest
from service.objects.schemas import TILE_SIZE, IIIFInfo
from service.objects.service import (
    Light,
    LoadedObject,
    encode_image,
    level_shape,
    render_region,
)

__all__ = [
    "CONTEXT",
    "FORMATS",
    "QUALITIES",
    "IIIFError",
    "View",
    "info",
    "parse_region",
    "parse_rotation",
    "parse_size",
    "parse_view",
    "render",
]

CONTEXT = "http://iiif.io/api/image/3/context.json"
QUALITIES = ("default", "color", "gray", "bitonal")
FORMATS = {"jpg": "image/jpeg", "png": "image/png", "tif": "image/tiff"}
_NUMBER = r"\d+(?:\.\d*)?|\.\d+"
_PIXELS = re.compile(r"^(\d+),(\d+),(\d+),(\d+)$")
_PERCENT = re.compile(rf"^pct:({_NUMBER}),({_NUMBER}),({_NUMBER}),({_NUMBER})$")
_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)  # Rec. 709
_JPEG_QUALITY = 90
_VIEW_KEYS = frozenset({"light", "illumination", "scale", "layer", "angle_deg"})


class IIIFError(BadRequest):
    """A request the IIIF Image API answers with 400 Bad Request."""

    slug = "iiif-bad-request"
    title = "Bad IIIF image request"


@dataclass(frozen=True)
class View:
    """What an image service shows: a light (or index), an exposure, a layer."""

    light: str | None = None
    illumination: int | None = None
    scale: float | None = None
    layer: str = "relit"
    angle_deg: float | None = None


def parse_view(segment: str) -> View:
    """Parse the view segment of a base URI (see the module docstring).

    Raises
    ------
    IIIFError
        Not ``default``, ``illumination-{k}`` or base64url JSON of a view.
    """
    if segment == "default":
        return View()
    match = re.fullmatch(r"illumination-(\d{1,7})", segment)
    if match:
        return View(illumination=int(match.group(1)))
    try:
        text = base64.urlsafe_b64decode(segment + "=" * (-len(segment) % 4)).decode("utf-8")
        body = json.loads(text)
    except (binascii.Error, UnicodeDecodeError, ValueError):
        body = None
    if not isinstance(body, dict) or not set(body) <= _VIEW_KEYS:
        raise IIIFError(
            f"the view {segment[:80]!r} is not 'default', 'illumination-K' or the base64url "
            "encoding of a JSON object with some of light, illumination, scale, layer, "
            'angle_deg (e.g. base64url of {"light": {"distant": {"theta_deg": 20}}})'
        )
    scale = body.get("scale")
    if scale is not None and not (isinstance(scale, int | float) and 0 < scale < 1e12):
        raise IIIFError(f"the view's scale {scale!r} is not a positive number")
    index = body.get("illumination")
    if index is not None and not (isinstance(index, int) and index >= 0):
        raise IIIFError(f"the view's illumination {index!r} is not an index >= 0")
    light = body.get("light")
    angle = body.get("angle_deg")
    if angle is not None and not isinstance(angle, int | float):
        raise IIIFError(f"the view's angle_deg {angle!r} is not a number")
    return View(
        light=None if light is None else json.dumps(light),
        illumination=index,
        scale=None if scale is None else float(scale),
        layer=str(body.get("layer", "relit")),
        angle_deg=None if angle is None else float(angle),
    )


def _scale_factors(loaded: LoadedObject) -> list[int]:
    return [2**k for k in range(loaded.max_level + 1)]


def info(loaded: LoadedObject, base_uri: str, max_area: int) -> dict[str, Any]:
    """The image information document (info.json) of one image service.

    Parameters
    ----------
    loaded : LoadedObject
    base_uri : str
        The absolute base URI (its ``id``).
    max_area : int
        Most pixels of one answer (``maxArea``).

    Returns
    -------
    dict
    """
    width, height = loaded.width, loaded.height
    sizes = []
    for level in range(loaded.max_level + 1):
        w, h = level_shape(width, height, level)
        if w * h <= max_area and max(w, h) <= 4096:
            sizes.append({"width": w, "height": h})
    document = {
        "@context": CONTEXT,
        "id": base_uri,
        "type": "ImageService3",
        "protocol": "http://iiif.io/api/image",
        "profile": "level2",
        "width": width,
        "height": height,
        "maxArea": max_area,
        "sizes": sizes,
        "tiles": [
            {"width": TILE_SIZE, "height": TILE_SIZE, "scaleFactors": _scale_factors(loaded)}
        ],
        "extraQualities": ["color", "gray", "bitonal"],
        "extraFormats": ["tif"],
        "extraFeatures": ["mirroring", "sizeUpscaling"],
    }
    return IIIFInfo.model_validate(document).model_dump(by_alias=True)


def parse_region(text: str, width: int, height: int) -> tuple[float, float, float, float]:
    """The region ``(x, y, w, h)`` in full-resolution pixels, cropped to the image.

    Raises
    ------
    IIIFError
        Bad syntax, a zero width or height, or a region entirely outside the image.
    """
    if text == "full":
        return 0.0, 0.0, float(width), float(height)
    if text == "square":
        side = min(width, height)
        return (width - side) / 2.0, (height - side) / 2.0, float(side), float(side)
    match = _PIXELS.match(text)
    if match:
        x, y, w, h = (float(g) for g in match.groups())
    else:
        match = _PERCENT.match(text)
        if not match:
            raise IIIFError(f"region {text!r} is not full, square, x,y,w,h (pixels) or pct:x,y,w,h")
        px, py, pw, ph = (float(g) for g in match.groups())
        x, y, w, h = px * width / 100, py * height / 100, pw * width / 100, ph * height / 100
    if w <= 0 or h <= 0:
        raise IIIFError(f"region {text!r} has a zero width or height")
    if x >= width or y >= height:
        raise IIIFError(f"region {text!r} lies outside the {width} x {height} image")
    return x, y, min(w, width - x), min(h, height - y)


def parse_size(text: str, region_w: float, region_h: float, max_area: int) -> tuple[int, int]:
    """The size ``(w, h)`` of the answer, by the rules of section 4.2.

    Raises
    ------
    IIIFError
        Bad syntax, a zero size, a size larger than the region without ``^``, or a size
        over ``maxArea``.
    """
    upscale = text.startswith("^")
    body = text[1:] if upscale else text
    rw, rh = region_w, region_h
    if body == "max":
        w, h = rw, rh
        area = w * h
        if upscale or area > max_area:
            factor = math.sqrt(max_area / area)
            if not upscale:
                factor = min(factor, 1.0)
            w, h = w * factor, h * factor
        width, height = max(1, math.floor(w)), max(1, math.floor(h))
        return width, height
    if body.startswith("pct:"):
        try:
            percent = float(body[4:])
        except ValueError:
            raise IIIFError(f"size {text!r} is not pct:n with a number n") from None
        if not (percent > 0 and math.isfinite(percent)):
            raise IIIFError(f"size {text!r} must be a percentage > 0")
        w, h = rw * percent / 100, rh * percent / 100
    elif body.startswith("!"):
        match = re.fullmatch(r"!(\d+),(\d+)", body)
        if not match:
            raise IIIFError(f"size {text!r} is not !w,h")
        bw, bh = (int(g) for g in match.groups())
        factor = min(bw / rw, bh / rh)
        if not upscale:
            factor = min(factor, 1.0)
        w, h = rw * factor, rh * factor
    else:
        match = re.fullmatch(r"(\d*),(\d*)", body)
        if not match or not (match.group(1) or match.group(2)):
            raise IIIFError(
                f"size {text!r} is not max, w,, ,h, pct:n, w,h or !w,h (each optionally "
                "prefixed with ^ to allow upscaling)"
            )
        given_w = int(match.group(1)) if match.group(1) else None
        given_h = int(match.group(2)) if match.group(2) else None
        w = float(given_w) if given_w is not None else rw * given_h / rh  # type: ignore[operator]
        h = float(given_h) if given_h is not None else rh * given_w / rw  # type: ignore[operator]
    width, height = round(w), round(h)
    if width < 1 or height < 1:
        raise IIIFError(f"size {text!r} gives an image of zero width or height")
    if not upscale and (width > math.ceil(rw) or height > math.ceil(rh)):
        raise IIIFError(
            f"size {text!r} ({width} x {height}) is larger than the region "
            f"({rw:g} x {rh:g}); prefix it with ^ to ask for upscaling"
        )
    if width * height > max_area:
        raise IIIFError(
            f"size {text!r} ({width} x {height}) exceeds the maxArea of {max_area} pixels"
        )
    return width, height


def parse_rotation(text: str) -> tuple[bool, int]:
    """``(mirror, quarter turns clockwise)``; only multiples of 90 degrees are served.

    Raises
    ------
    IIIFError
        Bad syntax, outside 0..360, or not a multiple of 90.
    """
    mirror = text.startswith("!")
    body = text[1:] if mirror else text
    if not re.fullmatch(_NUMBER, body):
        raise IIIFError(f"rotation {text!r} is not a number of degrees (optionally after !)")
    degrees = float(body)
    if not 0 <= degrees <= 360:
        raise IIIFError(f"rotation {text!r} must lie between 0 and 360 degrees")
    if degrees % 90:
        raise IIIFError(
            f"rotation {text!r} is not served: this service rotates by multiples of 90 degrees"
        )
    return mirror, int(degrees // 90) % 4


def _resample(
    values: np.ndarray, box: tuple[float, float, float, float], shape: tuple[int, int]
) -> np.ndarray:
    """Bilinear samples of ``values`` (h, w, C) over ``box`` (x, y, w, h in its pixels)."""
    x, y, w, h = box
    out_h, out_w = shape
    if values.shape[:2] == (out_h, out_w) and x == int(x) and y == int(y):
        return values
    src_h, src_w = values.shape[:2]
    cols = x + (np.arange(out_w) + 0.5) * (w / out_w) - 0.5
    rows = y + (np.arange(out_h) + 0.5) * (h / out_h) - 0.5
    cols = np.clip(cols, 0, src_w - 1)
    rows = np.clip(rows, 0, src_h - 1)
    c0 = np.floor(cols).astype(int)
    r0 = np.floor(rows).astype(int)
    c1 = np.minimum(c0 + 1, src_w - 1)
    r1 = np.minimum(r0 + 1, src_h - 1)
    fc = (cols - c0).astype(np.float32)[None, :, None]
    fr = (rows - r0).astype(np.float32)[:, None, None]
    top = values[r0][:, c0] * (1 - fc) + values[r0][:, c1] * fc
    bottom = values[r1][:, c0] * (1 - fc) + values[r1][:, c1] * fc
    return top * (1 - fr) + bottom * fr


def render(
    loaded: LoadedObject,
    light: Light,
    view: View,
    region: tuple[float, float, float, float],
    size: tuple[int, int],
    rotation: tuple[bool, int],
    quality: str,
    output_format: str,
) -> tuple[bytes, str]:
    """The encoded image of one request.

    The pyramid level read is the smallest whose resolution is still at least the
    answer's; the region is relit there and resampled bilinearly to the size asked
    (not at all when it already has it, as for the tiles info.json announces).

    Returns
    -------
    (bytes, media type)
    """
    if quality not in QUALITIES:
        raise IIIFError(f"quality {quality!r} is not one of {list(QUALITIES)}")
    if output_format not in FORMATS:
        raise IIIFError(f"format {output_format!r} is not one of {list(FORMATS)}")
    x, y, w, h = region
    out_w, out_h = size
    ratio = min(w / out_w, h / out_h)
    k = max(0, min(loaded.max_level, math.floor(math.log2(ratio)) if ratio >= 1 else 0))
    level = loaded.max_level - k
    factor = 2**k
    level_w, level_h = level_shape(loaded.width, loaded.height, level)
    lx, ly, lw, lh = x / factor, y / factor, w / factor, h / factor
    x0, y0 = math.floor(lx), math.floor(ly)
    x1 = min(level_w, math.ceil(lx + lw))
    y1 = min(level_h, math.ceil(ly + lh))
    values, reference = render_region(
        loaded, level, (x0, y0, x1, y1), light, view.layer, view.angle_deg
    )
    image = _resample(values, (lx - x0, ly - y0, lw, lh), (out_h, out_w))
    if quality in ("gray", "bitonal") and image.shape[-1] == 3:
        image = (image @ _LUMA)[..., None]
    mirror, turns = rotation
    if mirror:
        image = image[:, ::-1]
    if turns:
        image = np.rot90(image, k=-turns, axes=(0, 1))  # IIIF rotates clockwise
    image = np.ascontiguousarray(image, dtype=np.float32)
    if output_format == "tif":
        return encode_image(image, "tiff", view.scale, reference)
    if quality == "bitonal":
        scale = view.scale if view.scale is not None else 1.0 / reference
        image = np.where(image * scale >= 0.5, 1.0, 0.0).astype(np.float32)
        return _encode8(image, output_format, 255.0)
    if output_format == "png":
        return encode_image(image, "png8", view.scale, reference)
    full = 255.0 / reference if view.scale is None and reference > 0 else (view.scale or 1.0)
    return _encode8(image, "jpg", full)


def _encode8(image: np.ndarray, output_format: str, factor: float) -> tuple[bytes, str]:
    scaled = np.nan_to_num(image * np.float32(factor), nan=0.0, posinf=255.0, neginf=0.0)
    pixels = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    pixels = np.ascontiguousarray(pixels[..., 0] if pixels.shape[-1] == 1 else pixels)
    if output_format == "png":
        return bytes(imagecodecs.png_encode(pixels, level=1)), "image/png"
    return bytes(imagecodecs.jpeg8_encode(pixels, level=_JPEG_QUALITY)), "image/jpeg"
