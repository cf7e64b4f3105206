"""The IIIF Image API 3.0 of stored objects: relit objects for the viewers archives run.

Each object under each view has its own image service, base URI
``/v1/objects/{object_id}/iiif/{view}``:

- ``view`` is ``default`` (the rig's first illumination), ``illumination-{k}`` (the rig's
  illumination k, from 0), or the base64url encoding (padding optional) of a JSON object
  with any of ``light`` (one illumination in the rig's forms), ``illumination`` (an
  index), ``scale`` (the exposure: a factor on the object's values, or ``"auto"``),
  ``layer`` and ``angle_deg`` (as for tiles). A segment that is none of these names no
  image service (404, as the Image API answers an unknown identifier).
- Exposure: a view shows the capture at its own exposure unless it says otherwise: scale
  1 on the object's values, which are the camera's own units for an object without white
  frames (a frame relit under its own illumination comes back as it was captured). An
  object flat-fielded with white frames holds luminance factors times the rig's white
  response instead; its own exposure puts the white target (a perfect diffuser under the
  light) at full scale. Layers other than ``relit`` keep their fixed ranges (a luminance
  factor of 1 at full scale, ...). No statistics of the image are involved: ``"auto"``
  (the object's highlights at full scale) is the viewer's choice, never the default. A
  TIFF holds the values as they are unless the view gives a factor.
- ``{base}/info.json``: the image information (level 2: regions by pixels, percent and
  square; sizes ``max``, ``w,``, ``,h``, ``pct:n``, ``w,h``, ``!w,h`` with ``^``
  upscaling; rotations by 90 degrees and mirroring; qualities default, color, gray,
  bitonal; formats jpg and png, and tif (float32 values) as an extra format), with the
  limits ``maxArea``, ``maxWidth`` and ``maxHeight`` that every size keeps to.
- ``{base}/{region}/{size}/{rotation}/{quality}.{format}``: the image.

Every parameter is validated (syntax, ranges, finiteness) before any arithmetic is done
with it; what does not pass is a 400 problem. Regions are whole pixels of the full image
(a percent region is rounded to them); sizes are whole pixels within the limits: ``max``
and ``^max`` are clamped to them, any other size over them is a 400.

Offers:

- `IIIFError`: a request the Image API calls an error (400, rendered as a problem).
- `IIIFNotFound`: a view segment that names no image service (404).
- `SizeLimits`: ``maxArea``, ``maxWidth``, ``maxHeight`` of the answers
  (`SizeLimits.from_settings`: those of the settings, for objects and RTI planes alike).
- `View`, `parse_view(segment)`: the view segment.
- `info(loaded, base_uri, limits)`: the info.json document.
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
from typing import TYPE_CHECKING, Any

import imagecodecs
import numpy as np
import pydantic_core

from models.luma import luma
from service.budget import check_time
from service.errors import BadRequest, NotFound
from service.objects.schemas import TILE_SIZE, IIIFInfo
from service.objects.service import (
    Light,
    LoadedObject,
    encode_image,
    level_shape,
    render_region,
)

if TYPE_CHECKING:
    from service.settings import Settings

__all__ = [
    "CONTEXT",
    "FORMATS",
    "QUALITIES",
    "IIIFError",
    "IIIFNotFound",
    "SizeLimits",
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
_JPEG_QUALITY = 90
_VIEW_KEYS = frozenset({"light", "illumination", "scale", "layer", "angle_deg"})


class IIIFError(BadRequest):
    """A request the IIIF Image API answers with 400 Bad Request."""

    slug = "iiif-bad-request"
    title = "Bad IIIF image request"


class IIIFNotFound(NotFound):
    """A view segment that names no image service of the object (404)."""

    slug = "iiif-not-found"
    title = "No such IIIF image service"


@dataclass(frozen=True)
class SizeLimits:
    """The most pixels of one answer (``maxArea``) and of each side (``maxWidth/Height``)."""

    max_area: int
    max_width: int
    max_height: int

    @classmethod
    def from_settings(cls, settings: Settings) -> SizeLimits:
        """The limits the settings give every image service (objects' and RTI planes')."""
        side = settings.object_max_region_side
        return cls(settings.object_max_region_pixels, side, side)


#: A view's exposure: a factor on the object's values, ``auto``, or the capture's own.
AUTO, CAPTURE = "auto", "capture"


@dataclass(frozen=True)
class View:
    """What an image service shows: a light (or index), an exposure, a layer.

    ``scale`` is a factor on the object's values, `AUTO`, or `CAPTURE` (the default: the
    capture at its own exposure, see the module docstring).
    """

    light: str | None = None
    illumination: int | None = None
    scale: float | str = CAPTURE
    layer: str = "relit"
    angle_deg: float | None = None

    def factor8(self, loaded: LoadedObject, light: Light, reference: float) -> float:
        """The factor that takes the rendered values to 8-bit samples.

        ``reference`` is the value ``auto`` maps to full scale (`render_region`'s).
        """
        if self.scale == AUTO or (self.scale == CAPTURE and self.layer != "relit"):
            # other layers have their own fixed ranges (a luminance factor of 1, ...)
            return 255.0 / reference if reference > 0 else 1.0
        if self.scale == CAPTURE:
            if not loaded.stored.metadata.get("white"):
                return 1.0  # the camera's own units
            white = loaded.diffuser_value(light)  # the white target at full scale
            return 255.0 / white if white > 0 else 1.0
        return float(self.scale)

    def tiff_factor(self) -> float | None:
        """The factor on a TIFF's float values (None: the values as they are)."""
        return float(self.scale) if isinstance(self.scale, int | float) else None


_NOT_A_VIEW = (
    "names no image service of this object: a view is 'default', 'illumination-K' or the "
    "base64url encoding of a JSON object with some of light, illumination, scale, layer, "
    'angle_deg (e.g. base64url of {"light": {"distant": {"theta_deg": 20}}})'
)


def _finite(value: Any, where: str) -> None:
    """Refuse non-finite numbers anywhere in decoded JSON (``1e999`` decodes as inf)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise IIIFError(f"the view's {where} holds a non-finite number; expected finite numbers")
    if isinstance(value, dict):
        for key, item in value.items():
            _finite(item, f"{where}.{key}")
    elif isinstance(value, list):
        for item in value:
            _finite(item, where)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def parse_view(segment: str) -> View:
    """Parse the view segment of a base URI (see the module docstring).

    Raises
    ------
    IIIFNotFound
        Not ``default``, ``illumination-{k}`` or base64url JSON of an object.
    IIIFError
        A JSON view with unknown members or invalid values (non-finite numbers included).
    """
    if segment == "default":
        return View()
    match = re.fullmatch(r"illumination-(\d{1,7})", segment)
    if match:
        return View(illumination=int(match.group(1)))
    try:
        text = base64.urlsafe_b64decode(segment + "=" * (-len(segment) % 4)).decode("utf-8")
        # nesting is bounded (a ValueError, not a crash); non-finite numbers are refused
        # below, as a bad view rather than as no view
        body = pydantic_core.from_json(text)
    except (binascii.Error, UnicodeDecodeError, ValueError):
        body = None
    if not isinstance(body, dict):
        raise IIIFNotFound(f"the view {segment[:80]!r} {_NOT_A_VIEW}")
    unknown = sorted(set(body) - _VIEW_KEYS)
    if unknown:
        raise IIIFError(
            f"the view has the unknown members {unknown[:5]}; expected some of {sorted(_VIEW_KEYS)}"
        )
    _finite(body, "JSON")
    scale = body.get("scale", CAPTURE)
    if scale not in (AUTO, CAPTURE) and not (_number(scale) and 0 < scale < 1e12):
        raise IIIFError(
            f"the view's scale {str(scale)[:40]!r} is neither 'auto' nor a number > 0 and < 1e12"
        )
    index = body.get("illumination")
    if index is not None and not (isinstance(index, int) and not isinstance(index, bool)):
        raise IIIFError(f"the view's illumination {str(index)[:40]!r} is not an index >= 0")
    if index is not None and not 0 <= index <= 1_000_000:
        raise IIIFError(f"the view's illumination {index} is not an index from 0 to 1000000")
    layer = body.get("layer", "relit")
    if not (isinstance(layer, str) and 0 < len(layer) <= 64):
        raise IIIFError(f"the view's layer {str(layer)[:40]!r} is not a layer name")
    angle = body.get("angle_deg")
    if angle is not None and not (_number(angle) and -90 < angle < 90):
        raise IIIFError(
            f"the view's angle_deg {str(angle)[:40]!r} is not a number of degrees in (-90, 90)"
        )
    light = body.get("light")
    return View(
        light=None if light is None else json.dumps(light),
        illumination=index,
        scale=scale if isinstance(scale, str) else float(scale),
        layer=layer,
        angle_deg=None if angle is None else float(angle),
    )


def _scale_factors(loaded: LoadedObject) -> list[int]:
    return [2**k for k in range(loaded.max_level + 1)]


def info(loaded: LoadedObject, base_uri: str, limits: SizeLimits) -> dict[str, Any]:
    """The image information document (info.json) of one image service.

    Parameters
    ----------
    loaded : LoadedObject
    base_uri : str
        The absolute base URI (its ``id``).
    limits : SizeLimits
        ``maxArea``, ``maxWidth`` and ``maxHeight`` of the answers.

    Returns
    -------
    dict
    """
    width, height = loaded.width, loaded.height
    sizes = []
    for level in range(loaded.max_level + 1):
        w, h = level_shape(width, height, level)
        if _within(w, h, limits):
            sizes.append({"width": w, "height": h})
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
        "sizes": sizes,
        "tiles": [
            {"width": TILE_SIZE, "height": TILE_SIZE, "scaleFactors": _scale_factors(loaded)}
        ],
        "extraQualities": ["color", "gray", "bitonal"],
        "extraFormats": ["tif"],
        "extraFeatures": ["mirroring", "sizeUpscaling"],
    }
    return IIIFInfo.model_validate(document).model_dump(by_alias=True)


def _within(width: int, height: int, limits: SizeLimits) -> bool:
    return (
        width <= limits.max_width
        and height <= limits.max_height
        and width * height <= limits.max_area
    )


def _percent(text: str, what: str) -> float:
    """A percentage of the region or size syntax (digits and a point: always finite)."""
    if not re.fullmatch(_NUMBER, text):
        raise IIIFError(f"{what} {text!r} is not a number")
    return float(text)


def _edge(percent: float, extent: int) -> int:
    """The pixel edge nearest ``percent`` of ``extent`` (percent already clamped to 0..100)."""
    return math.floor(percent * extent / 100 + 0.5)


def parse_region(text: str, width: int, height: int) -> tuple[int, int, int, int]:
    """The region ``(x, y, w, h)`` in whole full-resolution pixels, cropped to the image.

    A percent region is rounded to the nearest pixel edges.

    Raises
    ------
    IIIFError
        Bad syntax, a zero width or height (also after rounding), or a region entirely
        outside the image.
    """
    if text == "full":
        return 0, 0, width, height
    if text == "square":
        side = min(width, height)
        return (width - side) // 2, (height - side) // 2, side, side
    match = _PIXELS.fullmatch(text)
    if match:
        x, y, w, h = (int(g) for g in match.groups())  # exact, however many digits
        if w == 0 or h == 0:
            raise IIIFError(f"region {text!r} has a zero width or height")
        if x >= width or y >= height:
            raise IIIFError(f"region {text!r} lies outside the {width} x {height} image")
        return x, y, min(w, width - x), min(h, height - y)
    match = _PERCENT.fullmatch(text)
    if not match:
        raise IIIFError(f"region {text!r} is not full, square, x,y,w,h (pixels) or pct:x,y,w,h")
    px, py, pw, ph = (_percent(g, "region") for g in match.groups())
    if pw == 0 or ph == 0:
        raise IIIFError(f"region {text!r} has a zero width or height")
    if px >= 100 or py >= 100:
        raise IIIFError(f"region {text!r} lies outside the {width} x {height} image")
    # beyond 100 % the region is cropped to the image anyway: clamp before multiplying
    x0, y0 = _edge(px, width), _edge(py, height)
    x1, y1 = _edge(min(100.0, px + pw), width), _edge(min(100.0, py + ph), height)
    if x0 >= width or y0 >= height:
        raise IIIFError(f"region {text!r} lies outside the {width} x {height} image")
    if x1 <= x0 or y1 <= y0:
        raise IIIFError(
            f"region {text!r} is less than one pixel wide or high on the {width} x {height} image"
        )
    return x0, y0, x1 - x0, y1 - y0


def _fit(region_w: int, region_h: int, limits: SizeLimits, upscale: bool) -> tuple[int, int]:
    """``max`` and ``^max``: the region's aspect ratio at the largest size within the limits.

    Without ``^`` never larger than the region. A side that would be under one pixel is one
    pixel (the other side keeps to its limit).
    """
    factor = min(
        math.sqrt(limits.max_area / region_w / region_h),
        limits.max_width / region_w,
        limits.max_height / region_h,
    )
    if not upscale:
        factor = min(factor, 1.0)
    width = min(limits.max_width, max(1, math.floor(region_w * factor)))
    height = min(limits.max_height, max(1, math.floor(region_h * factor)))
    while width * height > limits.max_area:  # a side held at one pixel: trim the other
        if width >= height:
            width = max(1, limits.max_area // height)
        else:
            height = max(1, limits.max_area // width)
    return width, height


def parse_size(
    text: str,
    region_w: int,
    region_h: int,
    limits: SizeLimits | int,
) -> tuple[int, int]:
    """The size ``(w, h)`` of the answer, by the rules of section 4.2.

    Parameters
    ----------
    text : str
        The size segment.
    region_w, region_h : int
        The region's size in full-resolution pixels (`parse_region`).
    limits : SizeLimits or int
        The limits (an int: ``maxArea`` alone).

    Raises
    ------
    IIIFError
        Bad syntax, a zero size, a size larger than the region without ``^``, or a size
        over ``maxArea``, ``maxWidth`` or ``maxHeight`` (``max`` and ``^max`` are clamped
        to them instead).
    """
    if isinstance(limits, int):
        limits = SizeLimits(limits, limits, limits)
    rw, rh = int(region_w), int(region_h)
    if rw < 1 or rh < 1:
        raise IIIFError(f"the region of {region_w} x {region_h} pixels is empty")
    upscale = text.startswith("^")
    body = text[1:] if upscale else text
    if body == "max":
        return _fit(rw, rh, limits, upscale)
    if body.startswith("pct:"):
        percent = _percent(body[4:], "size")
        if percent <= 0:
            raise IIIFError(f"size {text!r} must be a percentage > 0")
        if not upscale and percent > 100:
            raise IIIFError(
                f"size {text!r} is larger than the region ({rw} x {rh}); prefix it with ^ "
                "to ask for upscaling"
            )
        # a percentage beyond every limit fails below; clamp it so the products stay small
        bound = 100.0 * max(limits.max_width, limits.max_height) + 100.0
        w, h = rw * min(percent, bound) / 100, rh * min(percent, bound) / 100
    elif body.startswith("!"):
        match = re.fullmatch(r"!(\d+),(\d+)", body)
        if not match:
            raise IIIFError(f"size {text!r} is not !w,h")
        bw, bh = (int(g) for g in match.groups())
        if bw == 0 or bh == 0:
            raise IIIFError(f"size {text!r} gives an image of zero width or height")
        # the larger factor that fits both sides, compared exactly (integers)
        if bw * rh <= bh * rw:
            w, h = float(min(bw, 1 << 62)), rh * min(bw, 1 << 62) / rw
        else:
            w, h = rw * min(bh, 1 << 62) / rh, float(min(bh, 1 << 62))
        if not upscale and (w > rw or h > rh):
            w, h = float(rw), float(rh)  # the best fit never exceeds the region
    else:
        match = re.fullmatch(r"(\d*),(\d*)", body)
        if not match or not (match.group(1) or match.group(2)):
            raise IIIFError(
                f"size {text!r} is not max, w,, ,h, pct:n, w,h or !w,h (each optionally "
                "prefixed with ^ to allow upscaling)"
            )
        given_w = min(int(match.group(1)), 1 << 62) if match.group(1) else None
        given_h = min(int(match.group(2)), 1 << 62) if match.group(2) else None
        w = float(given_w) if given_w is not None else rw * given_h / rh  # type: ignore[operator]
        h = float(given_h) if given_h is not None else rh * given_w / rw  # type: ignore[operator]
    width, height = round(w), round(h)
    if width < 1 or height < 1:
        raise IIIFError(f"size {text!r} gives an image of zero width or height")
    if not upscale and (width > rw or height > rh):
        raise IIIFError(
            f"size {text!r} ({width} x {height}) is larger than the region "
            f"({rw} x {rh}); prefix it with ^ to ask for upscaling"
        )
    if not _within(width, height, limits):
        raise IIIFError(
            f"size {text!r} ({width} x {height}) exceeds the limits of this service: "
            f"maxWidth {limits.max_width}, maxHeight {limits.max_height}, maxArea "
            f"{limits.max_area} pixels"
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
    region: tuple[int, int, int, int],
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
    check_time()
    image = _resample(values, (lx - x0, ly - y0, lw, lh), (out_h, out_w))
    if quality in ("gray", "bitonal") and image.shape[-1] == 3:
        image = luma(image)
    mirror, turns = rotation
    if mirror:
        image = image[:, ::-1]
    if turns:
        image = np.rot90(image, k=-turns, axes=(0, 1))  # IIIF rotates clockwise
    image = np.ascontiguousarray(image, dtype=np.float32)
    check_time()
    if output_format == "tif":
        return encode_image(image, "tiff", view.tiff_factor(), reference)
    factor = view.factor8(loaded, light, reference)
    if quality == "bitonal":  # black or white at half of full scale
        image = np.where(image * np.float32(factor) >= 127.5, 1.0, 0.0).astype(np.float32)
        return _encode8(image, output_format, 255.0)
    if output_format == "png":
        return encode_image(image, "png8", factor, reference)
    return _encode8(image, "jpg", factor)


def _encode8(image: np.ndarray, output_format: str, factor: float) -> tuple[bytes, str]:
    scaled = np.nan_to_num(image * np.float32(factor), nan=0.0, posinf=255.0, neginf=0.0)
    pixels = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    pixels = np.ascontiguousarray(pixels[..., 0] if pixels.shape[-1] == 1 else pixels)
    if output_format == "png":
        return bytes(imagecodecs.png_encode(pixels, level=1)), "image/png"
    return bytes(imagecodecs.jpeg8_encode(pixels, level=_JPEG_QUALITY)), "image/jpeg"
