"""JPEG frames of an image stack (most RTI captures are 8-bit JPEG): header, then pixels.

A JPEG frame is used as decoded (8-bit samples, grey or RGB: no gamma is undone; see
docs/http.md, 'Image stacks'), one frame per file, in the order of the rig's
illuminations like every other frame.

- `JPEG_MAGIC`: the first bytes of a JPEG file (SOI and the next marker's 0xFF).
- `jpeg_frame(read)`: ``(height, width, components, precision)`` from the frame header
  (SOF marker), read marker by marker without decoding anything.
- `decode_jpeg(data, out)`: the pixels into a preallocated ``(H, W)`` or
  ``(H, W, 3)`` uint8 array (imagecodecs' libjpeg-turbo).

Reference: ITU-T T.81 (JPEG), annex B.1.1.3 (marker segments) and B.2.2 (frame header).
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import imagecodecs
import numpy as np

__all__ = ["JPEG_MAGIC", "JpegHeaderError", "decode_jpeg", "jpeg_frame"]

JPEG_MAGIC = b"\xff\xd8\xff"
#: Start-of-frame markers (baseline, extended, progressive, lossless; Huffman or
#: arithmetic), not DHT (C4), JPG (C8) or DAC (CC).
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
#: Markers without a length field: TEM, RSTn, SOI, EOI.
_STANDALONE = frozenset({0x01, *range(0xD0, 0xDA)})
_MAX_SEGMENTS = 4096


class JpegHeaderError(ValueError):
    """A JPEG whose header cannot be read (the caller names the file and its status)."""


def jpeg_frame(read: Callable[[int], bytes]) -> tuple[int, int, int, int]:
    """The frame header of a JPEG: ``(height, width, components, precision)``.

    Parameters
    ----------
    read : callable
        ``read(k)``: the next k bytes of the file, positioned after its SOI marker.

    Raises
    ------
    JpegHeaderError
        No frame header before the image data, or a damaged marker chain.
    """
    for _ in range(_MAX_SEGMENTS):
        if read(1) != b"\xff":
            raise JpegHeaderError("a marker segment not followed by a marker")
        byte = read(1)
        while byte == b"\xff":  # fill bytes before a marker
            byte = read(1)
        if not byte:
            break
        marker = byte[0]
        if marker in _STANDALONE:
            continue
        length_bytes = read(2)
        if len(length_bytes) < 2:
            break
        (length,) = struct.unpack(">H", length_bytes)
        if length < 2:
            raise JpegHeaderError(f"a marker segment of length {length}")
        body = read(length - 2)
        if len(body) < length - 2:
            break
        if marker in _SOF:
            if len(body) < 6:
                raise JpegHeaderError("a frame header shorter than 6 bytes")
            precision, height, width, components = struct.unpack(">BHHB", body[:6])
            return height, width, components, precision
        if marker == 0xDA:  # start of scan before any frame header
            break
    raise JpegHeaderError("no frame header (SOF marker) before the image data")


def decode_jpeg(data: bytes, out: np.ndarray) -> None:
    """Decode a JPEG into ``out`` ((H, W) grey or (H, W, 3) RGB, uint8).

    Raises
    ------
    ValueError
        The data decode to another shape than ``out`` (a damaged file); the decoder's own
        errors pass through for the caller to name the file.
    """
    decoded = imagecodecs.jpeg8_decode(data)
    if decoded.shape != out.shape or decoded.dtype != out.dtype:
        raise ValueError(
            f"the JPEG decodes to {decoded.shape} {decoded.dtype}, not the {out.shape} "
            f"{out.dtype} its header announced"
        )
    out[...] = decoded
