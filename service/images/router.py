"""HTTP endpoints of image stacks: estimate BRDF maps, relight.

- ``POST /v1/estimators/{estimator_id}/estimate/images`` (``estimateImages``)
- ``POST /v1/estimators/{estimator_id}/relight`` (``relightImages``)

Both take ``multipart/form-data``: file parts ``images`` (repeated, or one multi-page
TIFF, or one ``.npy``), optional ``dark`` and ``white``, and the text fields of
`service.images.schemas`, or the stack itself as the body (`service.intake` reads either:
another body is a 415, and the form's part counts are bounded), then hand the work to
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

from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter, Request
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response, StreamingResponse

from brdf_client.wire import (
    NPY_MEDIA_TYPE,
    NPZ_MEDIA_TYPE,
    PNG_MEDIA_TYPE,
    TIFF_MEDIA_TYPE,
    ZIP_MEDIA_TYPE,
)
from service import intake
from service.budget import time_budget
from service.catalogue import Catalogue
from service.deps import CatalogueDep, EstimatorId, ReadAuth
from service.errors import problem_responses
from service.images import service
from service.images.schemas import (
    MAX_TARGETS,
    EstimateImagesOptions,
    RelightOptions,
    multipart_openapi,
)
from service.openapi_parts import binary_content, header_refs
from service.settings import Settings

__all__ = ["router"]

_ERRORS = problem_responses(
    {
        400: "A damaged or truncated image, or a malformed multipart body.",
        401: "Missing or wrong API key.",
        404: "No such estimator.",
        413: "A body, image, stack or output over a configured limit.",
        415: "Not multipart/form-data, or an image format that is not accepted.",
        422: "Wrong image count or shapes, bad options, or invalid targets.",
        503: "Every image slot of the worker stayed busy (Retry-After says when to retry).",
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
    estimator_id: EstimatorId, request: Request, catalogue: CatalogueDep
) -> Response:
    """Estimate the BRDF of every pixel of a stack of photographs.

    Frames are dark-subtracted, flat-fielded against the white frames when given
    (``(v - dark) / (white - dark) * white_reflectance * sum_k H_ik``, the rig's pixel
    units), and estimated per pixel and channel with the estimator, in tiles.
    """
    settings = catalogue.settings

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
            limits=intake.image_limits(settings),
            max_output_values=settings.image_max_output_values,
            tile_pixels=settings.image_tile_pixels,
            output=options.output,
        )

    return await _image_request(request, estimator_id, catalogue, EstimateImagesOptions, work)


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
async def relight(estimator_id: EstimatorId, request: Request, catalogue: CatalogueDep) -> Response:
    """Render the object as the camera would see it under each target illumination.

    Per pixel ``s l_new^t (W v + b)``: one dot product with ``W^t (s l_new)`` per target.
    """
    settings = catalogue.settings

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
            limits=intake.image_limits(settings),
            max_output_values=settings.image_max_output_values,
            tile_pixels=settings.image_tile_pixels,
        )

    return await _image_request(request, estimator_id, catalogue, RelightOptions, work)


async def _image_request(
    request: Request,
    estimator_id: str,
    catalogue: Catalogue,
    model: type[Options],
    work: Callable[[service.ImageContext, service.Uploads, Options, str], service.EncodedResult],
) -> Response:
    """The one body of both image endpoints: estimator, frames, options, work, answer.

    ``work(context, uploads, options, location)`` runs in the thread pool (``location``:
    where the options came from, ``"body"`` or ``"query"``, for validation errors); image
    errors become problems, and the answer streams out (`EncodedResult` chunks).
    """
    context = await run_in_threadpool(
        service.load_context, catalogue.store, catalogue.estimators, catalogue.rigs, estimator_id
    )
    async with intake.frames(request, catalogue.settings) as frames:
        options = intake.parse_options(model, frames.fields, frames.location)
        return await _run(
            catalogue.settings, work, context, frames.uploads, options, frames.location
        )
