"""Readers of RTI files: relight's zip (info.json and planes), RTIViewer's .ptm and .rti.

Offers
------
- `RTIImage`: a relightable image as coefficient planes and the basis that weighs them.
- `read_rti_file(content)`: any of the three, told apart by their first bytes.
- `read_relight_zip(content)`, `read_ptm(content)`, `read_hsh_rti(content)`.
- `RTIImage.render(directions)`: display values (T, H, W, 3) in [0, 1] (unclipped)
  under unit light directions, by the format's own formula (bases from `models.rti`).

Formats (read from their public descriptions; rows are stored here top row first):

- relight zip: see `service.rti.export`. Types ``ptm``/``hsh`` in colour space ``rgb``
  (plane 3 j + k: coefficient j of colour k) or ``lrgb`` (planes 0-2 the colour, then the
  luminance coefficients), ``bilinear`` in ``mrgb``.
- ``.ptm`` (Malzbender et al., PTM format 1.2): text lines ``PTM_1.2``, the format
  (``PTM_FORMAT_RGB`` or ``PTM_FORMAT_LRGB``), width, height, 6 scales, 6 integer biases,
  then bytes with scan lines from the *bottom*: RGB holds for each colour the 6
  coefficients of every pixel; LRGB the 6 luminance coefficients of every pixel, then
  every pixel's R, G, B. Coefficients a = (byte - bias) scale weigh
  (lu^2, lv^2, lu lv, lu, lv, 1); the value is their sum / 255 (LRGB: times RGB / 255).
- ``.rti`` HSH (RTIViewer's ``#HSH1.2``): ``#`` comment lines, the type 3, ``W H 3``,
  ``terms basis_type element_size``, float32 scales and biases (terms each), then per
  pixel (top row first) per colour the terms' bytes; a coefficient is
  ``byte / 255 * scale + bias`` in relight's HSH (`models.rti.bases.legacy_hsh_basis`).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from typing import Any

import imagecodecs
import numpy as np

from models.rti.decode import decode_planes
from service.errors import Unprocessable

__all__ = ["RTIImage", "read_hsh_rti", "read_ptm", "read_relight_zip", "read_rti_file"]

#: Pixels an RTI file may hold (one plane), and entries of a zip (plane images + info).
MAX_PIXELS = 1 << 26
MAX_ZIP_ENTRIES = 64
#: .ptm coefficient order (lu^2, lv^2, lu lv, lu, lv, 1) -> ptm_basis order (1, lu, lv, ...)
_PTM_ORDER = (5, 3, 4, 0, 2, 1)


@dataclass(frozen=True)
class RTIImage:
    """Coefficient planes and their light basis.

    Attributes
    ----------
    type : {"ptm", "hsh", "legacy-hsh", "bilinear"}
    colorspace : {"rgb", "lrgb", "mrgb"}
    planes : (H, W, k) float32 ndarray
        Dequantised plane values, top row first.
    lights : (N, 3) ndarray or None
        The capture's lights, where the file gives them.
    extra : dict
        ``resolution`` and dequantised ``basis`` (k + 1, R^2, 3) of a bilinear image.
    """

    type: str
    colorspace: str
    planes: np.ndarray
    lights: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def height(self) -> int:
        return int(self.planes.shape[0])

    @property
    def width(self) -> int:
        return int(self.planes.shape[1])

    def render(self, directions: np.ndarray) -> np.ndarray:
        """Display values (T, H, W, 3) under light directions (T, 3)."""
        return decode_planes(self.type, self.colorspace, self.planes, directions, self.extra)


def read_rti_file(content: bytes) -> RTIImage:
    """A relight zip, a ``.ptm`` or a ``.rti`` by its first bytes.

    Raises
    ------
    Unprocessable
        An unknown, unsupported or damaged file (the problem says what is wrong).
    """
    if content[:4] == b"PK\x03\x04":
        return read_relight_zip(content)
    if content[:3] == b"PTM":
        return read_ptm(content)
    if content[:1] == b"#" or content[:7] == b"#HSH1.2":
        return read_hsh_rti(content)
    raise Unprocessable(
        "not an RTI file: expected a relight zip (info.json and planes), a .ptm "
        "(PTM_1.2) or a .rti (#HSH1.2)"
    )


def _header_lines(content: bytes, count_tokens: int, start: int = 0) -> tuple[list[str], int]:
    """Whitespace tokens of text lines from ``start`` until ``count_tokens`` are read."""
    tokens: list[str] = []
    position = start
    while len(tokens) < count_tokens:
        end = content.find(b"\n", position)
        if end < 0 or end - position > 4096:
            raise Unprocessable("the RTI file's header is truncated or not text")
        line = content[position:end].decode("ascii", errors="replace").strip()
        position = end + 1
        if line.startswith("#"):
            continue
        tokens.extend(line.split())
    return tokens, position


def _size(width: int, height: int) -> None:
    if not (width > 0 and height > 0 and width * height <= MAX_PIXELS):
        raise Unprocessable(
            f"the RTI image is {width} x {height} pixels; expected 1 to {MAX_PIXELS} pixels"
        )


def _bytes(content: bytes, start: int, count: int, what: str) -> np.ndarray:
    if len(content) - start < count:
        raise Unprocessable(f"the {what} is truncated: {len(content) - start} of {count} bytes")
    return np.frombuffer(content, dtype=np.uint8, count=count, offset=start)


def read_ptm(content: bytes) -> RTIImage:
    """A ``.ptm`` of version 1.2, formats ``PTM_FORMAT_RGB`` and ``PTM_FORMAT_LRGB``."""
    try:
        tokens, start = _header_lines(content, 16)
        version, form = tokens[0], tokens[1]
        width, height = int(tokens[2]), int(tokens[3])
        scale = np.array([float(x) for x in tokens[4:10]])
        bias = np.array([float(x) for x in tokens[10:16]])
    except (ValueError, IndexError):
        raise Unprocessable(
            "the .ptm header is not version, format, W, H, 6 scales, 6 biases"
        ) from None
    if version != "PTM_1.2" or form not in ("PTM_FORMAT_RGB", "PTM_FORMAT_LRGB"):
        raise Unprocessable(
            f"{version} {form} is not supported; expected PTM_1.2 with PTM_FORMAT_RGB or "
            "PTM_FORMAT_LRGB (uncompressed)"
        )
    _size(width, height)
    P = width * height
    order = list(_PTM_ORDER)
    if form == "PTM_FORMAT_RGB":
        raw = _bytes(content, start, 18 * P, ".ptm").reshape(3, height, width, 6)
        coefficients = (raw.astype(np.float32) - bias) * scale / 255.0  # (3, H, W, 6)
        coefficients = coefficients[..., order][:, ::-1]  # ptm_basis order, top row first
        planes = coefficients.transpose(1, 2, 3, 0).reshape(height, width, 18)
        return RTIImage("ptm", "rgb", np.ascontiguousarray(planes, dtype=np.float32))
    raw = _bytes(content, start, 9 * P, ".ptm")
    luminance = (raw[: 6 * P].reshape(height, width, 6).astype(np.float32) - bias) * scale
    colour = raw[6 * P :].reshape(height, width, 3).astype(np.float32) / 255.0
    planes = np.concatenate([colour, luminance[..., order] / 255.0], axis=-1)[::-1]
    return RTIImage("ptm", "lrgb", np.ascontiguousarray(planes, dtype=np.float32))


def read_hsh_rti(content: bytes) -> RTIImage:
    """An RTIViewer ``.rti`` of type 3 (HSH) with 3 colour components."""
    try:
        tokens, start = _header_lines(content, 7)
        kind, width, height, components = (int(x) for x in tokens[:4])
        terms = int(tokens[4])
    except (ValueError, IndexError):
        raise Unprocessable(
            "the .rti header is not type, W H components, terms type size"
        ) from None
    if kind != 3 or components != 3 or terms not in (4, 9):
        raise Unprocessable(
            f".rti of type {kind} with {components} components and {terms} terms is not "
            "supported; expected type 3 (HSH), 3 components, 4 or 9 terms"
        )
    _size(width, height)
    if len(content) - start < 8 * terms:
        raise Unprocessable("the .rti is truncated in its scales and biases")
    scale = np.frombuffer(content, dtype="<f4", count=terms, offset=start).astype(np.float64)
    bias = np.frombuffer(content, dtype="<f4", count=terms, offset=start + 4 * terms)
    raw = _bytes(content, start + 8 * terms, width * height * 3 * terms, ".rti")
    values = raw.reshape(height, width, 3, terms) / 255.0 * scale + bias
    planes = values.transpose(0, 1, 3, 2).reshape(height, width, 3 * terms)
    return RTIImage("legacy-hsh", "rgb", np.ascontiguousarray(planes, dtype=np.float32))


def _decode_image(data: bytes, name: str) -> np.ndarray:
    try:
        if name.endswith(".png"):
            image = imagecodecs.png_decode(data)
        else:
            image = imagecodecs.jpeg8_decode(data)
    except Exception as exc:
        raise Unprocessable(f"{name} is not a readable image ({exc})") from None
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise Unprocessable(f"{name} is not an 8-bit RGB image ({image.shape}, {image.dtype})")
    return image


def read_relight_zip(content: bytes) -> RTIImage:
    """relight's zip: ``info.json`` and ``plane_<j>.<format>``."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(content))
        names = archive.namelist()
        if len(names) > MAX_ZIP_ENTRIES:
            raise Unprocessable(f"the zip has {len(names)} entries; at most {MAX_ZIP_ENTRIES}")
        info = json.loads(archive.read(_member(names, "info.json")))
    except (zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise Unprocessable(f"not a relight zip with an info.json ({exc})") from None
    kind, colorspace = info.get("type"), info.get("colorspace")
    nplanes, width, height = info.get("nplanes"), info.get("width"), info.get("height")
    supported = {("ptm", "rgb"), ("hsh", "rgb"), ("ptm", "lrgb"), ("bilinear", "mrgb")}
    if (kind, colorspace) not in supported:
        raise Unprocessable(
            f"type {kind!r} in colour space {colorspace!r} is not supported; expected one of "
            f"{sorted(supported)}"
        )
    if not all(isinstance(x, int) and x > 0 for x in (nplanes, width, height)):
        raise Unprocessable("info.json needs positive integers nplanes, width and height")
    _size(width, height)
    material = (info.get("materials") or [{}])[0]
    scale = np.asarray(material.get("scale", []), dtype=np.float64)
    bias = np.asarray(material.get("bias", []), dtype=np.float64)
    if scale.shape != (nplanes,) or bias.shape != (nplanes,):
        raise Unprocessable(f"materials[0] needs {nplanes} scales and biases")
    images = []
    for j in range(-(-nplanes // 3)):
        name = f"plane_{j}.{info.get('format', 'jpg')}"
        image = _decode_image(archive.read(_member(names, name)), name)
        if image.shape[:2] != (height, width):
            raise Unprocessable(
                f"{name} is {image.shape[1]} x {image.shape[0]}, not {width} x {height}"
            )
        images.append(image)
    codes = np.concatenate(images, axis=-1)[..., :nplanes]
    planes = ((codes / 255.0 - bias) * scale).astype(np.float32)
    lights = info.get("lights")
    light_array = None if not lights else np.asarray(lights, dtype=np.float64).reshape(-1, 3)
    extra: dict[str, Any] = {}
    if kind == "bilinear":
        extra = _bilinear_basis(info, material, nplanes)
    return RTIImage(kind, colorspace, planes, light_array, extra)


def _member(names: list[str], name: str) -> str:
    """The archive's entry of a name, at its root or in one folder."""
    for candidate in names:
        if candidate == name or candidate.endswith("/" + name):
            return candidate
    raise Unprocessable(f"the zip has no {name}")


def _bilinear_basis(info: dict[str, Any], material: dict[str, Any], k: int) -> dict[str, Any]:
    R = info.get("resolution")
    ranges = np.asarray(material.get("range", []), dtype=np.float64)
    q = np.asarray(info.get("basis", []), dtype=np.float64)
    if not isinstance(R, int) or not 2 <= R <= 64 or q.size != (k + 1) * R * R * 3:
        raise Unprocessable(
            "a bilinear info.json needs resolution and (nplanes + 1) R^2 3 basis bytes"
        )
    if ranges.shape != (k,) or np.any(ranges == 0):
        raise Unprocessable(f"a bilinear material needs {k} non-zero ranges")
    q = q.reshape(k + 1, R * R, 3)
    basis = np.concatenate([q[:1] / 255.0, (q[1:] - 127.0) / ranges[:, None, None]])
    return {"resolution": R, "basis": basis}
