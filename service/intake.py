"""Frame intake: the image stack a request brings, for every route that takes one.

The image endpoints (`service.images.router`: ``estimate/images``, ``relight``) and the
upload of objects (`service.objects.router`: ``POST /v1/objects``) read their stack here,
one way: a ``multipart/form-data`` form (file parts ``images``, optional ``dark`` and
``white``; the options as text fields), or the stack itself as the body (``image/tiff``,
``application/x-npy``; the options in the query), bounded by the same limits and holding
the same slot.

- `Frames`, `frames(request, settings)`: the request's options and frames, holding one of
  ``image_max_concurrent`` image slots while the caller works.
- `image_limits(settings)`: the `service.images.decode.ImageLimits` of the settings.
- `parse_options(model, fields, at)`: validate the options (a 422 located in ``at``).
- `ACCEPTED_BODIES`, `FILE_FIELDS`: the media types of a body and the file parts of a form.
"""

from __future__ import annotations

import tempfile
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import IO, TypeVar

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import FormData, UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from brdf_client.wire import MULTIPART_MEDIA_TYPE, NPY_MEDIA_TYPE, TIFF_MEDIA_TYPE
from service.arrays import request_media_type
from service.errors import BadRequest, Unprocessable, UnsupportedMediaType
from service.images.decode import FrameSource, ImageLimits
from service.images.service import Uploads
from service.settings import Settings
from service.slots import image_slot

__all__ = [
    "ACCEPTED_BODIES",
    "FILE_FIELDS",
    "Frames",
    "frames",
    "image_limits",
    "parse_options",
]

FILE_FIELDS = ("images", "dark", "white")
_MAX_TEXT_FIELDS = 16
#: Text fields that may be repeated, one JSON value per part (`_form_fields`).
_REPEATABLE_JSON_FIELDS = frozenset({"targets"})


Options = TypeVar("Options", bound=BaseModel)


def image_limits(settings: Settings) -> ImageLimits:
    """The limits of an uploaded stack (frames, pages, pixels, bytes) the settings give."""
    return ImageLimits(
        max_frame_pixels=settings.image_max_frame_pixels,
        max_stack_bytes=settings.image_max_stack_bytes,
        max_frames=settings.max_illuminations,
        max_pages=settings.image_max_pages,
        max_request_bytes=settings.image_max_request_bytes,
    )


#: Media types of a request body that is the image stack itself (options in the query).
_BODY_MEDIA_TYPES = (TIFF_MEDIA_TYPE, NPY_MEDIA_TYPE)
ACCEPTED_BODIES = [MULTIPART_MEDIA_TYPE, *_BODY_MEDIA_TYPES]
#: Bytes of request body gathered before one write to the spool file (bounds memory).
_SPOOL_WRITE_BYTES = 8 << 20


@dataclass
class Frames:
    """What an image request brings: the options' fields, where they were, the files."""

    fields: dict[str, str]
    location: str
    uploads: Uploads


@asynccontextmanager
async def frames(request: Request, settings: Settings) -> AsyncIterator[Frames]:
    """The request's options and frames, from a multipart form or from a stack body.

    ``multipart/form-data``: file parts ``images`` (``dark``, ``white``) and text fields.
    ``image/tiff`` (a multi-page TIFF, one page per illumination) or ``application/x-npy``
    (``(m, H, W[, C])``): the body is the image stack, written to a temporary file as it
    arrives (never held in memory whole), and the options are the query parameters.

    Holds one of ``image_max_concurrent`` slots (`service.slots.image_slot`, the slot of
    every image work: tiles, pixels and IIIF images take it too) from before the upload
    is read until the answer is encoded, so the memory of concurrent stacks stays bounded;
    none free within ``image_queue_timeout_s`` is a 503 with ``Retry-After``.
    """
    media_type = request_media_type(request)
    if media_type not in ACCEPTED_BODIES:
        raise UnsupportedMediaType(
            f"the body is {media_type or 'untyped'}; expected {MULTIPART_MEDIA_TYPE} with file "
            "parts images (and optionally dark, white) and the documented text fields, or "
            f"the image stack itself as {TIFF_MEDIA_TYPE} (one page per illumination) or "
            f"{NPY_MEDIA_TYPE} ((m, H, W) or (m, H, W, C)) with the options in the query",
            accepted=ACCEPTED_BODIES,
        )
    async with image_slot(request):
        if media_type == MULTIPART_MEDIA_TYPE:
            async with _form(request, settings) as form:
                yield Frames(_form_fields(form), "body", _uploads(form))
            return
        fields = _query_fields(request)
        with tempfile.TemporaryFile(prefix="brdf-body-") as spool:
            size = await _spool(request, spool)
            if size == 0:
                raise Unprocessable(
                    f"the {media_type} body is empty; expected the m images in illumination "
                    "order as one multi-page TIFF or one .npy stack"
                )
            label = f"the request body ({media_type}, {size} bytes)"
            yield Frames(fields, "query", Uploads(images=[FrameSource(label, spool)]))


async def _spool(request: Request, spool: IO[bytes]) -> int:
    """Write the request body to ``spool`` as it arrives (in a worker thread, in batches)."""
    pending: list[bytes] = []
    pending_bytes = total = 0
    async for chunk in request.stream():
        pending.append(chunk)
        pending_bytes += len(chunk)
        if pending_bytes >= _SPOOL_WRITE_BYTES:
            await run_in_threadpool(spool.writelines, pending)
            total += pending_bytes
            pending, pending_bytes = [], 0
    if pending:
        await run_in_threadpool(spool.writelines, pending)
        total += pending_bytes
    spool.seek(0)
    return total


@asynccontextmanager
async def _form(request: Request, settings: Settings) -> AsyncIterator[FormData]:
    """The multipart form of the request (uploaded files spool to disk); closed after."""
    max_files = 3 * settings.max_illuminations + 1
    try:
        form = await request.form(max_files=max_files, max_fields=_MAX_TEXT_FIELDS)
    except StarletteHTTPException as exc:  # Starlette's 400 for a malformed form
        raise BadRequest(
            f"the multipart body could not be read ({exc.detail}); expected "
            f"multipart/form-data with at most {max_files} files (images, dark, white) "
            f"and {_MAX_TEXT_FIELDS} text fields"
        ) from None
    try:
        yield form
    finally:
        await form.close()


def _query_fields(request: Request) -> dict[str, str]:
    """The options of a stack body: its query parameters, each at most once."""
    fields: dict[str, str] = {}
    for key, value in request.query_params.multi_items():
        if key in FILE_FIELDS:
            raise Unprocessable(
                f"the query parameter {key!r} names a file part; with an image stack as the "
                "body, the body holds the images and dark or white frames need a multipart "
                "body"
            )
        if key in fields:
            raise Unprocessable(f"the query parameter {key!r} is given more than once")
        fields[key] = value
    return fields


def _form_fields(form: FormData) -> dict[str, str]:
    """The text fields of the form (file parts only under the file fields' names).

    ``targets`` may be repeated, one illumination per part (as a client generated from the
    OpenAPI document sends a list): the parts become one JSON list, in order.
    """
    fields: dict[str, str] = {}
    repeated: dict[str, list[str]] = {}
    for key, value in form.multi_items():
        if key in FILE_FIELDS:
            if not isinstance(value, UploadFile):
                raise Unprocessable(f"the part {key!r} must be a file, not a text field")
            continue
        if isinstance(value, UploadFile):
            raise Unprocessable(
                f"the file part {key!r} is not one this endpoint reads; expected the file "
                f"parts {', '.join(FILE_FIELDS)} (images: the m photographs, e.g. "
                "-F images=@stack.tif) and text fields for the options"
            )
        if key in _REPEATABLE_JSON_FIELDS:
            repeated.setdefault(key, []).append(value)
            continue
        if key in fields:
            raise Unprocessable(f"the field {key!r} is given more than once")
        fields[key] = value
    for key, parts in repeated.items():
        # one part: as given (a list or one object); several: one object each, as a list
        # (joined as text: the JSON is parsed, with its depth bound, by the options' parser)
        fields[key] = parts[0] if len(parts) == 1 else "[" + ",".join(parts) + "]"
    return fields


def parse_options(model: type[Options], fields: dict[str, str], at: str) -> Options:
    """Validate the options (unknown ones are refused); errors located in ``at``."""
    try:
        return model.model_validate(fields)
    except ValidationError as exc:
        raise _invalid(exc, (at,)) from None


def _invalid(error: ValidationError, at: tuple[str, ...]) -> RequestValidationError:
    """The request validation error (422, with JSON paths) of a form field's content."""
    return RequestValidationError(
        [{**e, "loc": (*at, *e["loc"])} for e in error.errors(include_url=False)]
    )


def _uploads(form: FormData) -> Uploads:
    def sources(field: str) -> list[FrameSource]:
        parts = form.getlist(field)
        return [
            FrameSource(f"{field}[{i + 1}] ({part.filename!r})", part.file)
            for i, part in enumerate(parts)
            if isinstance(part, UploadFile)
        ]

    images = sources("images")
    if not images:
        raise Unprocessable(
            "no images part was uploaded; expected the m images in illumination order as "
            "repeated file parts named images (or one multi-page TIFF or one .npy)"
        )
    return Uploads(images=images, dark=sources("dark"), white=sources("white"))
