"""HTTP endpoints of image stacks: estimate BRDF maps, relight.

- ``POST /v1/estimators/{estimator_id}/estimate/images`` (``estimateImages``)
- ``POST /v1/estimators/{estimator_id}/relight`` (``relightImages``)

Both take ``multipart/form-data``: file parts ``images`` (repeated, or one multi-page
TIFF, or one ``.npy``), optional ``dark`` and ``white``, and the text fields of
`service.images.schemas`. The endpoints read the form themselves (so a body that is not
multipart is a 415, and the form's part counts are bounded), then hand the work to
`service.images.service` in the thread pool. Image errors become problems: 415 for
formats (listing the accepted ones), 400 for damaged files, 413 for limits (naming the
limit and its setting), 422 for shapes, counts and values.

Offers:

- `router`: the endpoints (mounted under ``/v1`` by `service.app`).

The bodies of these paths are bounded by ``image_max_body_bytes`` instead of
``max_body_bytes`` (`service.app` gives `service.limits.BodyLimitMiddleware` the
override).
"""

from __future__ import annotations

import tempfile
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import IO, Any, TypeVar

import anyio
from fastapi import APIRouter, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import FormData, UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response, StreamingResponse

from brdf_client.wire import (
    MULTIPART_MEDIA_TYPE,
    NPY_MEDIA_TYPE,
    NPZ_MEDIA_TYPE,
    PNG_MEDIA_TYPE,
    TIFF_MEDIA_TYPE,
    ZIP_MEDIA_TYPE,
)
from service.arrays import request_media_type
from service.budget import time_budget
from service.deps import CacheDep, EstimatorId, ReadAuth, RigsDep, SettingsDep, StoreDep
from service.errors import (
    BadRequest,
    Unprocessable,
    UnsupportedMediaType,
    problem_responses,
)
from service.images import service
from service.images.decode import (
    FrameSource,
    ImageLimits,
)
from service.images.schemas import (
    MAX_TARGETS,
    EstimateImagesOptions,
    RelightOptions,
    multipart_openapi,
)
from service.openapi_parts import binary_content, header_refs
from service.settings import Settings
from service.storage.base import Store
from service.storage.cache import ValueCache

__all__ = ["router"]

_FILE_FIELDS = ("images", "dark", "white")
_MAX_TEXT_FIELDS = 16
#: Text fields that may be repeated, one JSON value per part (`_form_fields`).
_REPEATABLE_JSON_FIELDS = frozenset({"targets"})
_ERRORS = problem_responses(
    {
        400: "A damaged or truncated image, or a malformed multipart body.",
        401: "Missing or wrong API key.",
        404: "No such estimator.",
        413: "A body, image, stack or output over a configured limit.",
        415: "Not multipart/form-data, or an image format that is not accepted.",
        422: "Wrong image count or shapes, bad options, or invalid targets.",
    }
)

router = APIRouter(tags=["images"])


def _stack_openapi(
    options: type[BaseModel],
    description: str,
    json_fields: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The request of an image endpoint: the multipart form, or the stack as the body.

    The options of a stack body are query parameters with the form fields' names;
    ``json_fields`` are form fields holding JSON (`multipart_openapi`).
    """
    extra = multipart_openapi(options, description, json_fields)
    content = extra["requestBody"]["content"]
    content |= binary_content(
        TIFF_MEDIA_TYPE, description="The stack as one multi-page TIFF (a page per illumination)."
    )
    content |= binary_content(
        NPY_MEDIA_TYPE, description="The stack as one .npy of shape (m, H, W) or (m, H, W, C)."
    )
    schema = options.model_json_schema()
    extra["parameters"] = [
        {
            "name": name,
            "in": "query",
            "required": False,
            "description": (
                f"With an {TIFF_MEDIA_TYPE} or {NPY_MEDIA_TYPE} body (the stack itself): the "
                f"option {name}{' (required then)' if name in schema.get('required', []) else ''}. "
                f"{field.get('description', '')}"
            ),
            "schema": {key: value for key, value in field.items() if key != "description"},
        }
        for name, field in schema.get("properties", {}).items()
    ]
    return extra


Options = TypeVar("Options", bound=BaseModel)


def _limits(settings: Settings) -> ImageLimits:
    return ImageLimits(
        max_frame_pixels=settings.image_max_frame_pixels,
        max_stack_bytes=settings.image_max_stack_bytes,
        max_frames=settings.max_illuminations,
        max_pages=settings.image_max_pages,
        max_request_bytes=settings.image_max_request_bytes,
    )


def _slots(request: Request, settings: Settings) -> anyio.Semaphore:
    """The application's semaphore of concurrent image requests (made on first use)."""
    state = request.app.state
    slots = getattr(state, "image_slots", None)
    if slots is None:
        slots = state.image_slots = anyio.Semaphore(settings.image_max_concurrent)
    return slots


#: Media types of a request body that is the image stack itself (options in the query).
_BODY_MEDIA_TYPES = (TIFF_MEDIA_TYPE, NPY_MEDIA_TYPE)
_ACCEPTED_BODIES = [MULTIPART_MEDIA_TYPE, *_BODY_MEDIA_TYPES]
#: Bytes of request body gathered before one write to the spool file (bounds memory).
_SPOOL_WRITE_BYTES = 8 << 20


@dataclass
class _Frames:
    """What an image request brings: the options' fields, where they were, the files."""

    fields: dict[str, str]
    location: str
    uploads: service.Uploads


@asynccontextmanager
async def _frames(request: Request, settings: Settings) -> AsyncIterator[_Frames]:
    """The request's options and frames, from a multipart form or from a stack body.

    ``multipart/form-data``: file parts ``images`` (``dark``, ``white``) and text fields.
    ``image/tiff`` (a multi-page TIFF, one page per illumination) or ``application/x-npy``
    (``(m, H, W[, C])``): the body is the image stack, written to a temporary file as it
    arrives (never held in memory whole), and the options are the query parameters.

    Holds one of ``image_max_concurrent`` slots from before the upload is read until the
    answer is encoded, so the memory of concurrent stacks stays bounded.
    """
    media_type = request_media_type(request)
    if media_type not in _ACCEPTED_BODIES:
        raise UnsupportedMediaType(
            f"the body is {media_type or 'untyped'}; expected {MULTIPART_MEDIA_TYPE} with file "
            "parts images (and optionally dark, white) and the documented text fields, or "
            f"the image stack itself as {TIFF_MEDIA_TYPE} (one page per illumination) or "
            f"{NPY_MEDIA_TYPE} ((m, H, W) or (m, H, W, C)) with the options in the query",
            accepted=_ACCEPTED_BODIES,
        )
    async with _slots(request, settings):
        if media_type == MULTIPART_MEDIA_TYPE:
            async with _form(request, settings) as form:
                yield _Frames(_form_fields(form), "body", _uploads(form))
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
            yield _Frames(fields, "query", service.Uploads(images=[FrameSource(label, spool)]))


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
        if key in _FILE_FIELDS:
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
        if key in _FILE_FIELDS:
            if not isinstance(value, UploadFile):
                raise Unprocessable(f"the part {key!r} must be a file, not a text field")
            continue
        if isinstance(value, UploadFile):
            raise Unprocessable(
                f"the file part {key!r} is not one this endpoint reads; expected the file "
                f"parts {', '.join(_FILE_FIELDS)} (images: the m photographs, e.g. "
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


def _options(model: type[Options], fields: dict[str, str], at: str) -> Options:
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


def _uploads(form: FormData) -> service.Uploads:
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
    return service.Uploads(images=images, dark=sources("dark"), white=sources("white"))


def _within_budget(
    seconds: float, work: Callable[..., service.EncodedResult], *args: Any, **kwargs: Any
) -> service.EncodedResult:
    with time_budget(seconds, "image_request_timeout_s"):
        return work(*args, **kwargs)


async def _run(
    settings: Settings, work: Callable[..., service.EncodedResult], *args: Any, **kwargs: Any
) -> Response:
    result = await run_in_threadpool(
        _within_budget, settings.image_request_timeout_s, work, *args, **kwargs
    )
    headers = {"Content-Disposition": f'attachment; filename="{result.filename}"', **result.headers}
    if result.length is not None:
        headers["Content-Length"] = str(result.length)
    return StreamingResponse(result.chunks, media_type=result.media_type, headers=headers)


@router.post(
    "/estimators/{estimator_id}/estimate/images",
    operation_id="estimateImages",
    summary="Estimate BRDF maps from an image stack",
    dependencies=[ReadAuth],
    response_class=Response,
    responses={
        200: {
            "description": (
                "The BRDF maps or coefficients (the angles are in the npz's angles_deg and "
                "the TIFF pages' descriptions; an .npy holds the angles asked for, in order)."
            ),
            "content": binary_content(
                NPY_MEDIA_TYPE,
                TIFF_MEDIA_TYPE,
                NPZ_MEDIA_TYPE,
                description=(
                    "format=npy: .npy (H, W, [C,] k) float32; tiff: multi-page float32 TIFF; "
                    "npz, coefficients, parameters: an .npz archive (see the format field)."
                ),
            ),
            "headers": header_refs(
                "Content-Disposition", "X-Parameters", "X-Components", "X-BRDF-Warning"
            ),
        },
        **_ERRORS,
    },
    openapi_extra=_stack_openapi(
        EstimateImagesOptions,
        "One photograph per illumination, optional dark and white frames, and options.",
    ),
)
async def estimate_images(
    estimator_id: EstimatorId,
    request: Request,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
) -> Response:
    """Estimate the BRDF of every pixel of a stack of photographs.

    Frames are dark-subtracted, flat-fielded against the white frames when given
    (``(v - dark) / (white - dark) * white_reflectance * sum_k H_ik``, the rig's pixel
    units), and estimated per pixel and channel with the estimator, in tiles.
    """

    def work(
        context: service.ImageContext,
        uploads: service.Uploads,
        options: EstimateImagesOptions,
        location: str,
    ) -> service.EncodedResult:
        return service.estimate_images(
            context,
            uploads,
            output_format=options.format,
            angles_deg=options.angles_deg,
            white_reflectance=options.white_reflectance,
            limits=_limits(settings),
            max_output_values=settings.image_max_output_values,
            tile_pixels=settings.image_tile_pixels,
        )

    return await _image_request(
        request, estimator_id, store, cache, rigs, settings, EstimateImagesOptions, work
    )


@router.post(
    "/estimators/{estimator_id}/relight",
    operation_id="relightImages",
    summary="Relight an image stack under new illuminations",
    dependencies=[ReadAuth],
    response_class=Response,
    responses={
        200: {
            "description": "One image per target: PNG (zip of PNGs), TIFF pages or .npy.",
            "content": binary_content(
                PNG_MEDIA_TYPE,
                ZIP_MEDIA_TYPE,
                TIFF_MEDIA_TYPE,
                NPY_MEDIA_TYPE,
                description=(
                    "format=png: one 16-bit PNG, or a zip of target_01.png, ... for several "
                    "targets; tiff: float32 TIFF, one page per target; npy: (T, H, W, [C]) "
                    "float32."
                ),
            ),
            "headers": header_refs("Content-Disposition", "X-Targets"),
        },
        **_ERRORS,
    },
    openapi_extra=_stack_openapi(
        RelightOptions,
        "The photographs (as for estimate/images) and the target illuminations.",
        json_fields={
            "targets": {
                "type": "array",
                "items": {"$ref": "#/components/schemas/Illumination"},
                "minItems": 1,
                "maxItems": MAX_TARGETS,
            }
        },
    ),
)
async def relight(
    estimator_id: EstimatorId,
    request: Request,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
) -> Response:
    """Render the object as the camera would see it under each target illumination.

    Per pixel ``s l_new^t (W v + b)``: one dot product with ``W^t (s l_new)`` per target.
    """

    def work(
        context: service.ImageContext,
        uploads: service.Uploads,
        options: RelightOptions,
        location: str,
    ) -> service.EncodedResult:
        targets = service.check_targets(options.targets, settings)
        return service.relight_images(
            context,
            uploads,
            targets,
            output_format=options.format,
            scale=options.scale,
            white_reflectance=options.white_reflectance,
            limits=_limits(settings),
            max_output_values=settings.image_max_output_values,
            tile_pixels=settings.image_tile_pixels,
        )

    return await _image_request(
        request, estimator_id, store, cache, rigs, settings, RelightOptions, work
    )


async def _image_request(
    request: Request,
    estimator_id: str,
    store: Store,
    cache: ValueCache[Any],
    rigs: ValueCache[Any],
    settings: Settings,
    model: type[Options],
    work: Callable[[service.ImageContext, service.Uploads, Options, str], service.EncodedResult],
) -> Response:
    """The one body of both image endpoints: estimator, frames, options, work, answer.

    ``work(context, uploads, options, location)`` runs in the thread pool (``location``:
    where the options came from, ``"body"`` or ``"query"``, for validation errors); image
    errors become problems, and the answer streams out (`EncodedResult` chunks).
    """
    context = await run_in_threadpool(service.load_context, store, cache, rigs, estimator_id)
    async with _frames(request, settings) as frames:
        options = _options(model, frames.fields, frames.location)
        return await _run(settings, work, context, frames.uploads, options, frames.location)
