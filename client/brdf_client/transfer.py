"""The client side of the image endpoints: multipart parts out, typed results back.

Used by `brdf_client.client.BRDFClient.estimate_images` and `.relight` (and so by
``brdf-ingest``); it imports neither FastAPI nor the server's modules.

Offers:

- `ImageInput`: what may be sent as an image: a path, raw file bytes, or an array
  (sent as ``.npy``); `Part`: one multipart file part.
- `image_parts(**fields)`: a context manager giving the multipart file parts for httpx:
  files on disk are streamed from open file objects (never read whole into memory), which
  httpx rewinds before each send, so a retried request sends the same body again; they
  are closed on exit.
- `StackBody`, `stack_body(images)`: one stack (a multi-page TIFF or an ``.npy`` file,
  its bytes, or an array) as the whole request body instead of a multipart form: the
  server writes it to disk as it arrives (no multipart parsing); files are streamed in
  1 MiB reads, from the start again on every attempt.
- `ImageResult`: an answer (content, media type, file name, angles, the server's
  warnings) with `decode()`; `result_from_response(response)` builds one.
- `WARNING_HEADER`: the header of the server's warnings (``X-BRDF-Warning``).
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, TypeAlias

import numpy as np

from brdf_client.wire import (
    IMAGE_MEDIA_TYPES,
    NPY_MEDIA_TYPE,
    NPZ_MEDIA_TYPE,
    PNG_MEDIA_TYPE,
    TIFF_MEDIA_TYPE,
    ZIP_MEDIA_TYPE,
    decode_npy,
    encode_npy,
    media_type,
)

if TYPE_CHECKING:
    import httpx

__all__ = [
    "WARNING_HEADER",
    "ImageInput",
    "ImageResult",
    "Part",
    "StackBody",
    "image_parts",
    "result_from_response",
    "stack_body",
]

ImageInput: TypeAlias = "str | os.PathLike[str] | bytes | np.ndarray"

#: The server's warning about an answer (e.g. BRDFs out of the physical range because no
#: white frames calibrated the stack): one header line per warning.
WARNING_HEADER = "X-BRDF-Warning"


#: One multipart file part as httpx takes it: (field name, (file name, content, media type)).
Part: TypeAlias = tuple[str, tuple[str, bytes | BinaryIO, str]]


def _part(field_name: str, index: int, item: Any, opened: ExitStack) -> Part:
    if isinstance(item, np.ndarray):
        buffer = io.BytesIO()
        np.save(buffer, item, allow_pickle=False)
        return field_name, (
            f"{field_name}_{index + 1:02d}.npy",
            buffer.getvalue(),
            NPY_MEDIA_TYPE,
        )
    if isinstance(item, bytes | bytearray | memoryview):
        return field_name, (
            f"{field_name}_{index + 1:02d}",
            bytes(item),
            "application/octet-stream",
        )
    path = Path(os.fspath(item))
    media_type = IMAGE_MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream")
    return field_name, (path.name, opened.enter_context(path.open("rb")), media_type)


@contextmanager
def image_parts(**fields: ImageInput | Sequence[ImageInput] | None) -> Iterator[list[Part]]:
    """Multipart file parts, one per item, under each field's name, in the order given.

    Parameters
    ----------
    **fields : ImageInput or sequence of ImageInput or None
        ``images``, ``dark``, ``white``: one item each (a multi-page TIFF, a stack ``.npy``
        or an array ``(m, H, W[, C])``) or several (one frame each, in illumination
        order); None gives no part.

    Yields
    ------
    list of (str, (filename, bytes or file, media type))
        Arrays and bytes as bytes; paths as files opened for reading, streamed by httpx
        (which seeks them to the start before each send) and closed when the block ends.
    """
    with ExitStack() as opened:
        yield [
            _part(field_name, index, item, opened)
            for field_name, items in fields.items()
            for index, item in enumerate(_as_sequence(items))
        ]


_BODY_CHUNK = 1 << 20
_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_NPY_MAGIC = b"\x93NUMPY"


class _FileBody:
    """A file as a request body: 1 MiB reads, from the start at every (re)send."""

    def __init__(self, file: BinaryIO) -> None:
        self._file = file

    def __iter__(self) -> Iterator[bytes]:
        self._file.seek(0)
        while chunk := self._file.read(_BODY_CHUNK):
            yield chunk


@dataclass(frozen=True)
class StackBody:
    """One image stack as a whole request body.

    Attributes
    ----------
    content : bytes or iterable of bytes
        The body (a file is streamed, never read whole).
    media_type : str
        ``image/tiff`` or ``application/x-npy``.
    length : int
        Its size in bytes (sent as ``Content-Length``).
    """

    content: bytes | Iterable[bytes]
    media_type: str
    length: int


def _sniff(head: bytes) -> str | None:
    if head.startswith(_TIFF_MAGICS):
        return TIFF_MEDIA_TYPE
    if head.startswith(_NPY_MAGIC):
        return NPY_MEDIA_TYPE
    return None


@contextmanager
def stack_body(images: ImageInput | Sequence[ImageInput]) -> Iterator[StackBody | None]:
    """The stack as one request body, or None when it cannot go as one.

    Parameters
    ----------
    images : ImageInput or sequence of ImageInput
        One item: a path to a multi-page TIFF or an ``.npy``, its bytes, or an array
        ``(m, H, W[, C])`` (sent as ``.npy``). Anything else (several files, PNG) gives
        None: send it as a multipart form (`image_parts`).

    Yields
    ------
    StackBody or None
        A file is open for the block and closed after.
    """
    items = _as_sequence(images)
    if len(items) != 1:
        yield None
        return
    (item,) = items
    if isinstance(item, np.ndarray):
        content = encode_npy(item) if item.ndim >= 3 else None
        yield None if content is None else StackBody(content, NPY_MEDIA_TYPE, len(content))
        return
    if isinstance(item, bytes | bytearray | memoryview):
        content = bytes(item)
        kind = _sniff(content[:8])
        yield None if kind is None else StackBody(content, kind, len(content))
        return
    with Path(os.fspath(item)).open("rb") as file:
        kind = _sniff(file.read(8))
        size = os.fstat(file.fileno()).st_size
        yield None if kind is None else StackBody(_FileBody(file), kind, size)


def _as_sequence(items: ImageInput | Sequence[ImageInput] | None) -> Sequence[ImageInput]:
    if items is None:
        return []
    if isinstance(items, str | os.PathLike | bytes | bytearray | memoryview | np.ndarray):
        return [items]
    return items


@dataclass(frozen=True)
class ImageResult:
    """The answer of an image endpoint.

    Attributes
    ----------
    content : bytes
        The body as received.
    media_type : str
        ``application/x-npy``, ``application/x-npz``, ``image/tiff``, ``image/png`` or
        ``application/zip``.
    filename : str
        The server's suggested file name.
    angles_deg : list of float
        The angles the request asked for (empty: all of the estimator's grid, or relit
        images).
    warnings : list of str
        The server's warnings about the answer (`WARNING_HEADER`), e.g. BRDFs far above
        the physical range of a stack without white frames; empty when there are none.
    """

    content: bytes = field(repr=False)
    media_type: str
    filename: str
    angles_deg: list[float] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def decode(self) -> Any:
        """Decode the content to arrays.

        Returns
        -------
        ndarray or dict of str to ndarray
            ``.npy``: the array; ``.npz``: its arrays by name; PNG: the image ((H, W) or
            (H, W, 3), uint16 or uint8); TIFF: its pages ((pages, H, W[, C]), or (H, W[, C])
            for one page); zip (PNG per target): each member's image by name. PNG and TIFF
            need imagecodecs and tifffile (``pip install 'brdf-client[images]'``; the
            server's distribution has both).
        """
        if self.media_type == NPY_MEDIA_TYPE:
            return decode_npy(self.content)
        if self.media_type == NPZ_MEDIA_TYPE:
            with np.load(io.BytesIO(self.content), allow_pickle=False) as archive:
                return {name: archive[name] for name in archive.files}
        if self.media_type == ZIP_MEDIA_TYPE:
            with zipfile.ZipFile(io.BytesIO(self.content)) as archive:
                return {
                    name: _decode_image(archive.read(name), name) for name in archive.namelist()
                }
        return _decode_image(self.content, self.filename, self.media_type)


def _decode_image(content: bytes, name: str, media: str | None = None) -> np.ndarray:
    """A PNG or TIFF file's pixels (imagecodecs, tifffile: the client's ``images`` extra)."""
    media = media or (TIFF_MEDIA_TYPE if name.lower().endswith((".tif", ".tiff")) else "")
    media = media or (PNG_MEDIA_TYPE if name.lower().endswith(".png") else "")
    module = {PNG_MEDIA_TYPE: "imagecodecs", TIFF_MEDIA_TYPE: "tifffile"}.get(media)
    if module is None:
        raise ValueError(f"cannot decode {name or 'the answer'} of media type {media!r}")
    try:
        codec = __import__(module)
    except ImportError:
        raise ImportError(
            f"decoding {media} needs {module}: pip install 'brdf-client[images]'"
        ) from None
    if media == PNG_MEDIA_TYPE:
        return np.asarray(codec.png_decode(content))
    return np.asarray(codec.imread(io.BytesIO(content)))


def result_from_response(
    response: httpx.Response, angles_deg: Sequence[float] | None = None
) -> ImageResult:
    """Wrap an httpx response of an image endpoint as an `ImageResult`.

    ``angles_deg`` are the angles the request asked for (the server sends no array in a
    header; npz and TIFF answers carry them in their metadata too).
    """
    disposition = response.headers.get("content-disposition", "")
    filename = disposition.split("filename=")[-1].strip('"') if "filename=" in disposition else ""
    return ImageResult(
        content=response.content,
        media_type=media_type(response.headers.get("content-type")),
        filename=filename,
        angles_deg=[float(a) for a in angles_deg or ()],
        warnings=list(response.headers.get_list(WARNING_HEADER)),
    )
