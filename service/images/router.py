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

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any, TypeVar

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
from service.deps import CacheDep, EstimatorId, ReadAuth, RigsDep, SettingsDep, StoreDep
from service.errors import (
    BadRequest,
    PayloadTooLarge,
    ProblemError,
    Unprocessable,
    UnsupportedMediaType,
    problem_responses,
)
from service.images import service
from service.images.decode import (
    FrameSource,
    ImageError,
    ImageLimits,
    ImageTooLargeError,
)
from service.images.schemas import EstimateImagesOptions, RelightOptions, multipart_openapi
from service.openapi_parts import binary_content, header_refs
from service.settings import Settings

__all__ = ["router"]

_FILE_FIELDS = ("images", "dark", "white")
_MAX_TEXT_FIELDS = 16
_SETTING_OF_LIMIT = {
    "max_frame_pixels": "image_max_frame_pixels",
    "max_stack_bytes": "image_max_stack_bytes",
    "max_output_values": "image_max_output_values",
    "max_frames": "max_illuminations",
}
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
Options = TypeVar("Options", bound=BaseModel)


def _problem(error: ImageError) -> ProblemError:
    """The problem of an image error (status from its class)."""
    detail = str(error)
    if isinstance(error, ImageTooLargeError):
        return PayloadTooLarge(
            detail,
            limit=int(error.limit or 0),
            setting=_SETTING_OF_LIMIT.get(error.limit_name or ""),
        )
    if error.status == 415:
        # the detail describes the formats (ACCEPTED_FORMATS); `accepted` lists media types
        return UnsupportedMediaType(
            detail, accepted=[TIFF_MEDIA_TYPE, PNG_MEDIA_TYPE, NPY_MEDIA_TYPE]
        )
    if error.status == 400:
        return BadRequest(detail)
    return Unprocessable(detail)


def _limits(settings: Settings) -> ImageLimits:
    return ImageLimits(
        max_frame_pixels=settings.image_max_frame_pixels,
        max_stack_bytes=settings.image_max_stack_bytes,
        max_frames=settings.max_illuminations,
    )


def _slots(request: Request, settings: Settings) -> anyio.Semaphore:
    """The application's semaphore of concurrent image requests (made on first use)."""
    state = request.app.state
    slots = getattr(state, "image_slots", None)
    if slots is None:
        slots = state.image_slots = anyio.Semaphore(settings.image_max_concurrent)
    return slots


@asynccontextmanager
async def _form(request: Request, settings: Settings) -> AsyncIterator[FormData]:
    """The multipart form of the request (uploaded files spool to disk); closed after.

    Holds one of ``image_max_concurrent`` slots from before the upload is read until the
    answer is encoded, so the memory of concurrent stacks stays bounded.
    """
    media_type = request_media_type(request)
    if media_type != MULTIPART_MEDIA_TYPE:
        raise UnsupportedMediaType(
            f"the body is {media_type or 'untyped'}; expected {MULTIPART_MEDIA_TYPE} with file "
            "parts images (and optionally dark, white) and the documented text fields",
            accepted=[MULTIPART_MEDIA_TYPE],
        )
    max_files = 3 * settings.max_illuminations + 1
    async with _slots(request, settings):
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


def _options(model: type[Options], form: FormData) -> Options:
    """Validate the text fields of the form (unknown fields are refused)."""
    fields: dict[str, str] = {}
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
        if key in fields:
            raise Unprocessable(f"the field {key!r} is given more than once")
        fields[key] = value
    try:
        return model.model_validate(fields)
    except ValidationError as exc:
        raise _invalid(exc, ("body",)) from None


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


async def _run(work: Callable[..., service.EncodedResult], *args: Any, **kwargs: Any) -> Response:
    try:
        result = await run_in_threadpool(work, *args, **kwargs)
    except ImageError as exc:
        raise _problem(exc) from None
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
            "description": "The BRDF maps or coefficients (X-Angles-Deg lists the angles).",
            "content": binary_content(
                NPY_MEDIA_TYPE,
                TIFF_MEDIA_TYPE,
                NPZ_MEDIA_TYPE,
                description=(
                    "format=npy: .npy (H, W, [C,] k) float32; tiff: multi-page float32 TIFF; "
                    "npz, coefficients, parameters: an .npz archive (see the format field)."
                ),
            ),
            "headers": header_refs("Content-Disposition", "X-Angles-Deg", "X-Parameters"),
        },
        **_ERRORS,
    },
    openapi_extra=multipart_openapi(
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
    context = await run_in_threadpool(service.load_context, store, cache, rigs, estimator_id)
    async with _form(request, settings) as form:
        options = _options(EstimateImagesOptions, form)
        uploads = _uploads(form)
        return await _run(
            service.estimate_images,
            context,
            uploads,
            output_format=options.format,
            angles_deg=_parse(service.parse_angles, options.angles_deg),
            white_reflectance=options.white_reflectance,
            limits=_limits(settings),
            max_output_values=settings.image_max_output_values,
            tile_pixels=settings.image_tile_pixels,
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
    openapi_extra=multipart_openapi(
        RelightOptions,
        "The photographs (as for estimate/images) and the target illuminations.",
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
    context = await run_in_threadpool(service.load_context, store, cache, rigs, estimator_id)
    async with _form(request, settings) as form:
        options = _options(RelightOptions, form)
        uploads = _uploads(form)
        try:
            targets = _parse(service.parse_targets, options.targets, settings)
        except ValidationError as exc:
            raise _invalid(exc, ("body", "targets")) from None
        return await _run(
            service.relight_images,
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


def _parse(parser: Callable[..., Any], text: str | None, *args: Any) -> Any:
    try:
        return parser(text, *args)
    except ImageError as exc:
        raise _problem(exc) from None
