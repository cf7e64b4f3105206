"""Decoding uploaded image stacks, header first.

A stack is the m photographs of one object, one per illumination, in illumination order.
It arrives as several files (one frame each, or several pages each) or as one multi-page
TIFF or one ``.npy``. Every file's header is read and checked against the limits before
any pixel is decoded, so a decompression bomb or an oversized upload is refused before
anything large is allocated; then all frames are decoded, without losing bits, into one
preallocated array.

Offers:

- `ImageLimits`: the size limits a stack is checked against.
- `FrameSource`: one uploaded file (a label for messages and a binary file object).
- `FileHeader`, `StackHeader`: what the headers say (frames, frame shape, dtype, format).
- `sniff_format(head)`: ``"tiff"``, ``"png"``, ``"jpeg"`` or ``"npy"`` from a file's
  first bytes.
- `read_header(source)`: a `FileHeader` from one file, reading only its header.
- `probe_stack(sources, limits)`: the `StackHeader` of several files, checked for one
  shape, one dtype and the limits.
- `decode_stack(sources, header)`: the pixels, ``(frames, H, W, C)`` in the files' dtype.
- `ImageError` and its subclasses `UnsupportedImageError` (415), `CorruptImageError`
  (400), `ImageShapeError` (422) and `ImageTooLargeError` (413, naming the setting of
  its limit, `SETTING_OF_LIMIT`): problems of `service.errors`, so the one problem
  handler renders them wherever they are raised.

Accepted: TIFF (8/16-bit unsigned integer or 32-bit float, grey or RGB, one or many
pages, any compression tifffile decodes; read with tifffile), PNG (8/16-bit grey or RGB;
decoded with imagecodecs, which keeps 16 bits per sample in RGB too), JPEG (8-bit grey or
RGB, one frame per file, used as decoded: `service.images.jpeg`) and NumPy ``.npy``
(uint8, uint16, float32 or float64; ``(H, W)`` one frame, ``(m, H, W)`` or
``(m, H, W, C)``; read with ``allow_pickle=False`` semantics: object arrays are refused).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO

import imagecodecs
import numpy as np
import tifffile

from brdf_client.wire import NPY_MEDIA_TYPE, PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE
from service.arrays import npy_extent_error, read_npy_header
from service.budget import TimeBudgetExceeded, check_time
from service.errors import (
    BadRequest,
    PayloadTooLarge,
    ProblemError,
    Unprocessable,
    UnsupportedMediaType,
)
from service.images.jpeg import JPEG_MAGIC, JpegHeaderError, decode_jpeg, jpeg_frame

__all__ = [
    "ACCEPTED_FORMATS",
    "CorruptImageError",
    "FileHeader",
    "FrameSource",
    "ImageError",
    "ImageLimits",
    "ImageShapeError",
    "ImageTooLargeError",
    "StackHeader",
    "UnsupportedImageError",
    "decode_stack",
    "probe_stack",
    "read_header",
    "sniff_format",
]

ACCEPTED_FORMATS = (
    "TIFF (image/tiff: 8/16-bit unsigned integer or 32-bit float samples, grey or RGB, "
    "one or more pages), PNG (image/png: 8/16-bit, grey or RGB), JPEG (image/jpeg: 8-bit, "
    "grey or RGB, used as decoded) and NumPy .npy "
    "(application/x-npy: uint8, uint16, float32 or float64 of shape (H, W), (m, H, W) or "
    "(m, H, W, C))"
)

_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_NPY_MAGIC = b"\x93NUMPY"
_IMAGE_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))
_NPY_DTYPES = frozenset({"u1", "u2", "f4", "f8"})
_PNG_COLOUR_TYPES = {0: 1, 2: 3}  # grey, RGB -> samples per pixel
_PNG_COLOUR_NAMES = {3: "palette", 4: "grey with alpha", 6: "RGB with alpha"}
_MAX_NPY_CHANNELS = 16
_READ_CHUNK = 1 << 24


class ImageError(ProblemError):
    """An uploaded image that cannot be used; the message says what and what is expected.

    Every image error is a problem of the service (`service.errors`): raised anywhere in
    the image path, the one problem handler renders it with the status of its kind
    (``status``: 400 damaged, 413 too large, 415 format, 422 shapes and values).
    """


class UnsupportedImageError(ImageError, UnsupportedMediaType):
    """A file that is not one of the accepted formats or sample types (415)."""

    def __init__(self, message: str) -> None:
        # the detail describes the formats (ACCEPTED_FORMATS); `accepted` lists media types
        super().__init__(
            message, accepted=[TIFF_MEDIA_TYPE, PNG_MEDIA_TYPE, "image/jpeg", NPY_MEDIA_TYPE]
        )


class CorruptImageError(ImageError, BadRequest):
    """A file of an accepted format that cannot be decoded (truncated, damaged) (400)."""


class ImageShapeError(ImageError, Unprocessable):
    """Images that do not share one frame shape and dtype, or a wrong frame count (422)."""


#: The settings (``BRDF_`` + upper case) behind the limits of `ImageLimits` and the service.
SETTING_OF_LIMIT = {
    "max_frame_pixels": "image_max_frame_pixels",
    "max_stack_bytes": "image_max_stack_bytes",
    "max_output_values": "image_max_output_values",
    "max_frames": "max_illuminations",
    "max_pages": "image_max_pages",
    "max_request_bytes": "image_max_request_bytes",
}


class ImageTooLargeError(ImageError, PayloadTooLarge):
    """Images whose size (from their headers) exceeds a configured limit (413).

    Attributes
    ----------
    limit : int or None
        The limit exceeded.
    limit_name : str or None
        Which limit (a key of `SETTING_OF_LIMIT`, e.g. ``"max_frame_pixels"``); the
        problem names its setting.
    """

    def __init__(
        self, message: str, limit: int | None = None, limit_name: str | None = None
    ) -> None:
        super().__init__(
            message, limit=int(limit or 0), setting=SETTING_OF_LIMIT.get(limit_name or "")
        )
        self.limit = limit
        self.limit_name = limit_name


@dataclass(frozen=True)
class ImageLimits:
    """Size limits checked from headers before decoding.

    Attributes
    ----------
    max_frame_pixels : int
        Largest H * W of one frame.
    max_stack_bytes : int
        Largest decoded size in bytes of all frames of one stack together.
    max_frames : int
        Largest number of frames in one stack.
    max_pages : int
        Largest number of pages (IFDs, previews included) one TIFF may chain.
    max_request_bytes : int
        Memory budget of one request: decoded stacks plus output (checked by the service).
    """

    max_frame_pixels: int = 100_000_000
    max_stack_bytes: int = 4 << 30
    max_frames: int = 1024
    max_pages: int = 2048
    max_request_bytes: int = 1536 << 20


@dataclass(frozen=True)
class FrameSource:
    """One uploaded file.

    Attributes
    ----------
    label : str
        How messages name it, e.g. ``"images[2] ('obj_03.png')"``.
    file : binary file object
        Seekable, positioned anywhere (it is rewound before reading).
    """

    label: str
    file: IO[bytes]


@dataclass(frozen=True)
class FileHeader:
    """What one file's header says.

    Attributes
    ----------
    label : str
        The file's label.
    format : str
        ``"tiff"``, ``"png"``, ``"jpeg"`` or ``"npy"``.
    frames : int
        Number of frames (pages) in the file.
    height, width, channels : int
        Frame shape; ``channels`` is 1 for grey.
    dtype : numpy.dtype
        Sample type as stored.
    channel_axis : bool
        Whether the frames carry an explicit channel axis (RGB images, 4-d .npy).
    """

    label: str
    format: str
    frames: int
    height: int
    width: int
    channels: int
    dtype: np.dtype
    channel_axis: bool

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        """``(H, W, C)`` of one frame."""
        return (self.height, self.width, self.channels)


@dataclass(frozen=True)
class StackHeader:
    """The checked headers of a stack of files.

    Attributes
    ----------
    files : tuple of FileHeader
        One per source, in order.
    frames : int
        Total number of frames over all files.
    height, width, channels : int
        The shared frame shape.
    dtype : numpy.dtype
        The shared sample type (native byte order).
    channel_axis : bool
        Whether the frames carry a channel axis (outputs keep one then).
    """

    files: tuple[FileHeader, ...]
    frames: int
    height: int
    width: int
    channels: int
    dtype: np.dtype
    channel_axis: bool

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(frames, H, W, C)`` of the decoded stack."""
        return (self.frames, self.height, self.width, self.channels)

    @property
    def nbytes(self) -> int:
        """Decoded size in bytes."""
        return math.prod(self.shape) * self.dtype.itemsize


def sniff_format(head: bytes) -> str:
    """Name the format of a file from its first bytes.

    Parameters
    ----------
    head : bytes
        At least the first 8 bytes of the file.

    Returns
    -------
    str
        ``"tiff"``, ``"png"``, ``"jpeg"`` or ``"npy"``.

    Raises
    ------
    UnsupportedImageError
        For anything else; the message lists the accepted formats.
    """
    if head[:4] in _TIFF_MAGICS:
        return "tiff"
    if head[:8] == _PNG_MAGIC:
        return "png"
    if head[:6] == _NPY_MAGIC:
        return "npy"
    if head[:3] == JPEG_MAGIC:
        return "jpeg"
    raise UnsupportedImageError(f"unsupported file format; accepted are {ACCEPTED_FORMATS}")


def read_header(source: FrameSource, limits: ImageLimits | None = None) -> FileHeader:
    """Read one file's header (never its pixels).

    Parameters
    ----------
    source : FrameSource
        The file.
    limits : ImageLimits, optional
        ``max_pages`` bounds a TIFF's page chain (defaults of `ImageLimits`).

    Returns
    -------
    FileHeader

    Raises
    ------
    UnsupportedImageError, CorruptImageError
    """
    source.file.seek(0)
    head = source.file.read(64)
    try:
        fmt = sniff_format(head)
    except UnsupportedImageError as exc:
        raise UnsupportedImageError(f"{source.label}: {exc}") from None
    if fmt == "tiff":
        return _tiff_header(source, (limits or ImageLimits()).max_pages)
    reader = {"png": _png_header, "jpeg": _jpeg_header, "npy": _npy_header}[fmt]
    return reader(source)


def probe_stack(
    sources: Sequence[FrameSource],
    limits: ImageLimits,
    *,
    role: str = "images",
) -> StackHeader:
    """Check the headers of a stack of files against each other and the limits.

    Parameters
    ----------
    sources : sequence of FrameSource
        The files in order; their frames are concatenated.
    limits : ImageLimits
        Limits on frame pixels, decoded bytes and frame count.
    role : str
        What the stack is (``"images"``, ``"dark"``, ``"white"``) for messages.

    Returns
    -------
    StackHeader

    Raises
    ------
    ImageShapeError
        No files, or a file whose frame shape or dtype differs from the first one (the
        message names it).
    ImageTooLargeError
        A frame over ``max_frame_pixels``, too many frames, or a decoded size over
        ``max_stack_bytes``.
    UnsupportedImageError, CorruptImageError
        From the individual headers.
    """
    if not sources:
        raise ImageShapeError(f"no {role} were uploaded; expected at least one file")
    headers: list[FileHeader] = []
    frames = 0
    for source in sources:
        header = read_header(source, limits)
        pixels = header.height * header.width
        if pixels > limits.max_frame_pixels:
            raise ImageTooLargeError(
                f"{header.label}: a frame of {header.height} x {header.width} = {pixels} "
                f"pixels exceeds the limit of {limits.max_frame_pixels} pixels per image",
                limits.max_frame_pixels,
                "max_frame_pixels",
            )
        if headers:
            _check_same_frame(headers[0], header)
        headers.append(header)
        frames += header.frames
        if frames > limits.max_frames:
            raise ImageTooLargeError(
                f"{role}: {frames} frames or more exceed the limit of {limits.max_frames}",
                limits.max_frames,
                "max_frames",
            )
    first = headers[0]
    stack = StackHeader(
        files=tuple(headers),
        frames=frames,
        height=first.height,
        width=first.width,
        channels=first.channels,
        dtype=first.dtype.newbyteorder("="),
        channel_axis=first.channel_axis,
    )
    if stack.nbytes > limits.max_stack_bytes:
        raise ImageTooLargeError(
            f"{role}: {frames} frames of {first.height} x {first.width} x {first.channels} "
            f"{first.dtype.name} samples decode to {stack.nbytes} bytes, over the limit of "
            f"{limits.max_stack_bytes} bytes per stack",
            limits.max_stack_bytes,
            "max_stack_bytes",
        )
    return stack


def decode_stack(sources: Sequence[FrameSource], header: StackHeader) -> np.ndarray:
    """Decode the pixels of a probed stack into one array.

    Parameters
    ----------
    sources : sequence of FrameSource
        The same files `probe_stack` was given, in the same order.
    header : StackHeader
        Their checked headers.

    Returns
    -------
    stack : (frames, H, W, C) ndarray
        In the files' sample type; every frame decoded straight into its slice (one
        ``.npy`` in a file: the file memory-mapped read-only).

    Raises
    ------
    CorruptImageError
        A file that fails to decode (truncated, damaged compressed data).
    """
    if len(sources) == 1 and header.files[0].format == "npy":
        mapped = _mapped_npy(sources[0].file, header)  # a body in a file: no copy
        if mapped is not None:
            return mapped
    stack = np.empty(header.shape, dtype=header.dtype)
    start = 0
    for source, file_header in zip(sources, header.files, strict=True):
        check_time()  # a request past its budget stops here (service.budget)
        out = stack[start : start + file_header.frames]
        decoder = {
            "tiff": _decode_tiff,
            "png": _decode_png,
            "jpeg": _decode_jpeg,
            "npy": _decode_npy,
        }
        try:
            decoder[file_header.format](source, file_header, out)
        except (ImageError, MemoryError, TimeBudgetExceeded):
            raise
        except Exception as exc:
            # A damaged file makes tifffile and imagecodecs raise almost anything (ValueError,
            # struct.error, TypeError, AttributeError, ... found by tests/service/
            # test_fuzz_decoders.py); whatever it is, the file is the cause.
            raise CorruptImageError(
                f"{source.label}: the {file_header.format.upper()} data cannot be decoded "
                f"({exc}); expected a complete, undamaged file"
            ) from None
        start += file_header.frames
    return stack


def _check_same_frame(first: FileHeader, other: FileHeader) -> None:
    if other.frame_shape != first.frame_shape or other.channel_axis != first.channel_axis:
        raise ImageShapeError(
            f"{other.label} has frames of {_describe_shape(other)} but {first.label} has "
            f"{_describe_shape(first)}; all images of a stack must share one shape"
        )
    if other.dtype.newbyteorder("=") != first.dtype.newbyteorder("="):
        raise ImageShapeError(
            f"{other.label} has {other.dtype.name} samples but {first.label} has "
            f"{first.dtype.name}; all images of a stack must share one sample type"
        )


def _describe_shape(header: FileHeader) -> str:
    kind = f"{header.channels} channels" if header.channel_axis else "grey"
    return f"{header.height} x {header.width} ({kind})"


def _file_size(file: IO[bytes]) -> int:
    position = file.tell()
    size = file.seek(0, 2)
    file.seek(position)
    return size


# --- TIFF ------------------------------------------------------------------------------


def _tiff_pages(tif: tifffile.TiffFile, count: int) -> list[tifffile.TiffPage]:
    """The frames among the first ``count`` pages (`_tiff_page_offsets` counted them).

    Pages are taken by index, never by iterating ``tif.pages``: tifffile's iterator does
    not stop at a page chain that loops back on itself.
    """
    # Reduced-resolution pages are previews (thumbnails) of another page, not frames.
    pages = []
    for index in range(count):
        check_time()
        page = tif.pages[index]
        if not isinstance(page, tifffile.TiffPage):
            page = page.aspage()
        if page.is_reduced:
            continue
        pages.append(page)
    return pages


def _tiff_page_offsets(file: IO[bytes], size: int, label: str, max_pages: int) -> list[int]:
    """Walk a TIFF's chain of pages (IFDs) from its header, without decoding any.

    Returns the offset of every page, in order. The chain is the file's own linked list:
    a link back to a page already seen (a cycle), beyond the end of the file (truncated),
    or past ``max_pages`` pages is refused here, before tifffile follows it.

    Raises
    ------
    CorruptImageError
        A cycle, a link out of the file, or a page cut off by the end of the file.
    ImageTooLargeError
        More than ``max_pages`` pages (``limit_name`` ``"max_pages"``).
    """
    file.seek(0)
    head = file.read(16)
    order = "<" if head[:2] == b"II" else ">"
    (version,) = struct.unpack(order + "H", head[2:4])
    if version == 43:  # BigTIFF: 8-byte offsets and counts, 20-byte entries
        count_format, entry_size, offset_format, first_at = "Q", 20, "Q", 8
    else:
        count_format, entry_size, offset_format, first_at = "H", 12, "I", 4
    count_size = struct.calcsize(count_format)
    offset_size = struct.calcsize(offset_format)
    link = head[first_at : first_at + offset_size]
    if len(link) < offset_size:
        raise CorruptImageError(f"{label}: the TIFF header is cut off after {len(head)} bytes")
    (offset,) = struct.unpack(order + offset_format, link)
    offsets: list[int] = []
    seen: set[int] = set()
    while offset:
        if offset in seen:
            raise CorruptImageError(
                f"{label}: the TIFF page chain loops: page {len(offsets)} links back to the "
                f"page at byte {offset}; expected a chain that ends (next-page offset 0)"
            )
        if offset + count_size > size:
            page = len(offsets)
            where = f"page {page} links to" if page else "the header points at"
            raise CorruptImageError(
                f"{label}: the TIFF file is truncated: {where} a next page at byte {offset} "
                f"of a {size}-byte file"
            )
        if len(offsets) >= max_pages:
            raise ImageTooLargeError(
                f"{label}: the TIFF file chains more than {max_pages} pages, over the limit "
                f"of {max_pages} pages per file",
                max_pages,
                "max_pages",
            )
        seen.add(offset)
        offsets.append(offset)
        file.seek(offset)
        (entries,) = struct.unpack(order + count_format, file.read(count_size))
        file.seek(offset + count_size + entries * entry_size)
        link = file.read(offset_size)
        if len(link) < offset_size:
            raise CorruptImageError(
                f"{label}: the TIFF file is truncated inside page {len(offsets)} (its "
                f"{entries} entries run past the end of the {size}-byte file)"
            )
        (offset,) = struct.unpack(order + offset_format, link)
    if not offsets:
        raise CorruptImageError(f"{label}: the TIFF file has no image pages")
    return offsets


def _tiff_page_layout(label: str, page: tifffile.TiffPage) -> tuple[int, int, int, bool]:
    dtype = np.dtype(page.dtype) if page.dtype is not None else None
    if dtype is None or dtype.newbyteorder("=") not in _IMAGE_DTYPES:
        name = dtype.name if dtype is not None else "unknown"
        raise UnsupportedImageError(
            f"{label}: TIFF samples of type {name} ({page.bitspersample} bits) are not "
            f"supported; accepted are {ACCEPTED_FORMATS}"
        )
    samples = page.samplesperpixel
    if samples not in (1, 3) or (samples == 3 and page.photometric != tifffile.PHOTOMETRIC.RGB):
        raise UnsupportedImageError(
            f"{label}: TIFF pages with {samples} samples per pixel "
            f"(photometric {getattr(page.photometric, 'name', page.photometric)}) are not "
            "supported; accepted are grey "
            f"(1 sample) and RGB (3 samples) images: {ACCEPTED_FORMATS}"
        )
    if page.imagedepth != 1:
        raise UnsupportedImageError(
            f"{label}: volumetric TIFF pages (depth {page.imagedepth}) are not supported; "
            "expected one 2-d image per page"
        )
    if page.photometric == tifffile.PHOTOMETRIC.MINISWHITE:
        raise UnsupportedImageError(
            f"{label}: inverted (min-is-white) grey TIFF pages are not supported; expected "
            "min-is-black grey or RGB"
        )
    return page.imagelength, page.imagewidth, samples, samples == 3


def _tiff_header(source: FrameSource, max_pages: int) -> FileHeader:
    size = _file_size(source.file)
    try:
        count = len(_tiff_page_offsets(source.file, size, source.label, max_pages))
        source.file.seek(0)
        with tifffile.TiffFile(source.file, name="upload.tif") as tif:
            pages = _tiff_pages(tif, count)
            if not pages:
                raise CorruptImageError(f"{source.label}: the TIFF file has no image pages")
            layouts = []
            for index, page in enumerate(pages):
                page_label = f"{source.label} page {index + 1}"
                layout = _tiff_page_layout(page_label, page)
                if layouts and layout != layouts[0]:
                    raise ImageShapeError(
                        f"{page_label} is {layout[0]} x {layout[1]} with {layout[2]} "
                        f"samples but page 1 is {layouts[0][0]} x {layouts[0][1]} with "
                        f"{layouts[0][2]}; all pages must share one shape"
                    )
                if np.dtype(page.dtype) != np.dtype(pages[0].dtype):
                    raise ImageShapeError(
                        f"{page_label} has {page.dtype} samples but page 1 has "
                        f"{pages[0].dtype}; all pages must share one sample type"
                    )
                ends = [o + c for o, c in zip(page.dataoffsets, page.databytecounts, strict=True)]
                if not ends or max(ends) > size:
                    raise CorruptImageError(
                        f"{page_label}: the TIFF file is truncated (its pixel data would end "
                        f"at byte {max(ends, default=0)} of a {size}-byte file)"
                    )
                layouts.append(layout)
            height, width, channels, rgb = layouts[0]
            dtype = np.dtype(pages[0].dtype)
    except (ImageError, MemoryError, TimeBudgetExceeded):
        raise
    except Exception as exc:  # a damaged header makes tifffile raise almost anything
        raise CorruptImageError(
            f"{source.label}: the TIFF header cannot be read ({exc}); expected a complete TIFF"
        ) from None
    return FileHeader(source.label, "tiff", len(pages), height, width, channels, dtype, rgb)


def _decode_tiff(source: FrameSource, header: FileHeader, out: np.ndarray) -> None:
    size = _file_size(source.file)
    count = len(_tiff_page_offsets(source.file, size, source.label, 1 << 30))  # checked
    source.file.seek(0)
    with tifffile.TiffFile(source.file, name="upload.tif") as tif:
        for index, page in enumerate(_tiff_pages(tif, count)):
            if page.planarconfig == tifffile.PLANARCONFIG.SEPARATE and header.channels > 1:
                # Planes come as (C, H, W): one frame of temporary memory, then interleave.
                out[index] = np.moveaxis(page.asarray(), 0, -1)
            else:
                page.asarray(out=out[index] if header.channel_axis else out[index, :, :, 0])


# --- PNG -------------------------------------------------------------------------------


def _png_header(source: FrameSource) -> FileHeader:
    source.file.seek(0)
    head = source.file.read(33)
    # 8-byte signature, then the IHDR chunk: length, b"IHDR", width, height, bit depth,
    # colour type, compression, filter, interlace (PNG specification, section 11.2.2).
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise CorruptImageError(f"{source.label}: the PNG file has no IHDR header chunk")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    if width == 0 or height == 0:
        raise CorruptImageError(f"{source.label}: the PNG header says {width} x {height}")
    if colour not in _PNG_COLOUR_TYPES:
        kind = _PNG_COLOUR_NAMES.get(colour, f"colour type {colour}")
        raise UnsupportedImageError(
            f"{source.label}: {kind} PNG images are not supported; accepted are grey and "
            f"RGB PNG without alpha: {ACCEPTED_FORMATS}"
        )
    if depth not in (8, 16):
        raise UnsupportedImageError(
            f"{source.label}: PNG images of {depth} bits per sample are not supported; "
            "accepted are 8 and 16 bits"
        )
    channels = _PNG_COLOUR_TYPES[colour]
    dtype = np.dtype(np.uint8 if depth == 8 else np.uint16)
    return FileHeader(source.label, "png", 1, height, width, channels, dtype, channels > 1)


def _decode_png(source: FrameSource, header: FileHeader, out: np.ndarray) -> None:
    source.file.seek(0)
    data = source.file.read()
    frame = out[0] if header.channel_axis else out[0, :, :, 0]
    decoded = imagecodecs.png_decode(data, out=frame)
    if decoded.shape != frame.shape or decoded.dtype != frame.dtype:
        raise CorruptImageError(
            f"{source.label}: the PNG decodes to {decoded.shape} {decoded.dtype}, not the "
            f"{frame.shape} {frame.dtype} its header announced"
        )


def _jpeg_header(source: FrameSource) -> FileHeader:
    source.file.seek(2)  # after SOI
    try:
        height, width, components, precision = jpeg_frame(source.file.read)
    except JpegHeaderError as exc:
        raise CorruptImageError(f"{source.label}: the JPEG header cannot be read ({exc})") from None
    if height == 0 or width == 0:
        raise CorruptImageError(f"{source.label}: the JPEG header says {width} x {height}")
    if precision != 8 or components not in (1, 3):
        raise UnsupportedImageError(
            f"{source.label}: JPEG images of {precision} bits and {components} components "
            "are not supported; accepted are 8-bit grey and RGB JPEG"
        )
    return FileHeader(source.label, "jpeg", 1, height, width, components, np.dtype(np.uint8),
                      components > 1)  # fmt: skip


def _decode_jpeg(source: FrameSource, header: FileHeader, out: np.ndarray) -> None:
    source.file.seek(0)
    decode_jpeg(source.file.read(), out[0] if header.channel_axis else out[0, :, :, 0])


# --- NPY -------------------------------------------------------------------------------


def _npy_header(source: FrameSource) -> FileHeader:
    file = source.file
    file.seek(0)
    try:
        shape, _, dtype = read_npy_header(file)
    except ValueError as exc:
        raise CorruptImageError(
            f"{source.label}: the .npy header cannot be read ({exc}); expected a file "
            "written by numpy.save"
        ) from None
    if dtype.hasobject or dtype.fields is not None or dtype.str[1:] not in _NPY_DTYPES:
        raise UnsupportedImageError(
            f"{source.label}: .npy arrays of dtype {dtype} are not supported; accepted are "
            f"uint8, uint16, float32 and float64 (no object or structured arrays)"
        )
    if len(shape) == 2:
        frames, (height, width), channels, channel_axis = 1, shape, 1, False
    elif len(shape) == 3:
        (frames, height, width), channels, channel_axis = shape, 1, False
    elif len(shape) == 4:
        frames, height, width, channels = shape
        channel_axis = True
    else:
        raise ImageShapeError(
            f"{source.label}: a .npy array of shape {shape} is not an image stack; expected "
            "(H, W), (m, H, W) or (m, H, W, C)"
        )
    if min(shape) == 0 or channels > _MAX_NPY_CHANNELS:
        raise ImageShapeError(
            f"{source.label}: a .npy array of shape {shape} is not an image stack; expected "
            f"non-empty axes and at most {_MAX_NPY_CHANNELS} channels"
        )
    wrong = npy_extent_error(shape, dtype, _file_size(file) - file.tell())
    if wrong:
        raise CorruptImageError(f"{source.label}: the .npy arrays {wrong}")
    return FileHeader(source.label, "npy", frames, height, width, channels, dtype, channel_axis)


def _decode_npy(source: FrameSource, header: FileHeader, out: np.ndarray) -> None:
    file = source.file
    file.seek(0)
    shape, fortran_order, dtype = read_npy_header(file)  # checked by _npy_header
    if fortran_order:
        # Stored column-major: read into the reversed shape, then view it transposed.
        buffer = np.empty(shape[::-1], dtype=dtype)
        _read_into(file, buffer, source.label)
        out[...] = buffer.T.reshape(out.shape)
        return
    if dtype == out.dtype and out.flags.c_contiguous:
        _read_into(file, out, source.label)
        return
    # Non-native byte order: read frame by frame and convert (one frame of extra memory).
    frame_shape = out.shape[1:]
    for index in range(out.shape[0]):
        buffer = np.empty(frame_shape, dtype=dtype)
        _read_into(file, buffer, source.label)
        out[index] = buffer


def _mapped_npy(file: IO[bytes], header: StackHeader) -> np.ndarray | None:
    """A C-ordered native ``.npy`` file (checked) mapped as ``header.shape``, or None."""
    file.seek(0)
    _, fortran_order, dtype = read_npy_header(file)
    try:
        file.fileno()
    except (AttributeError, OSError):  # a file in memory
        return None
    if fortran_order or dtype != header.dtype:
        return None
    return np.memmap(file, dtype, "r", offset=file.tell(), shape=header.shape)


def _read_into(file: IO[bytes], array: np.ndarray, label: str) -> None:
    view = memoryview(array.reshape(-1).view(np.uint8))
    filled = 0
    while filled < len(view):
        count = file.readinto(view[filled : filled + _READ_CHUNK])
        if not count:
            raise CorruptImageError(
                f"{label}: the .npy file is truncated after {filled} of {len(view)} data bytes"
            )
        filled += count
