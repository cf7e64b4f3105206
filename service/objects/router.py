"""Endpoints of objects: stored captures you can look at (docs/http.md, 'Objects').

Offers ``router`` (mounted under ``/v1``):

- ``POST /objects`` (createObject): multipart like ``estimate/images`` (file parts
  ``images``, optional ``dark`` and ``white``; fields ``estimator_id``, ``label``,
  ``white_reflectance``): 201 + ``Location`` for a new object, 200 for the same upload.
- ``GET /objects`` (listObjects), ``GET /objects/{object_id}`` (getObject),
  ``DELETE /objects/{object_id}`` (deleteObject, 204; its chunks are removed).
- ``GET /objects/{object_id}/tiles/{level}/{col}/{row}.{format}`` (getObjectTile): a
  256 x 256 tile of the deep-zoom pyramid, relit under ``light`` (or another layer),
  8-bit PNG (``bits=16``: 16-bit) or float32 TIFF (``.tif``); ``ETag`` and immutable
  caching, ``If-None-Match`` answers 304.
- ``GET /objects/{object_id}/pixels/{x},{y}`` (getObjectPixel): the BRDF at a pixel.

- ``GET /objects/{object_id}/iiif/{view}`` (303 to its info.json),
  ``.../iiif/{view}/info.json`` (getObjectIiifInfo) and
  ``.../iiif/{view}/{region}/{size}/{rotation}/{quality}.{format}`` (getObjectIiifImage):
  the IIIF Image API 3.0 (level 2) of the object under a view (`service.objects.iiif`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Path, Query, Request
from starlette.concurrency import run_in_threadpool
from starlette.responses import RedirectResponse, Response

from brdf_client.wire import PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE
from service import intake
from service.arrays import OrjsonResponse, request_media_type
from service.budget import time_budget
from service.catalogue import Catalogue
from service.conditional import conditional_response, rendering_etag
from service.deps import (
    CatalogueDep,
    ChunksDep,
    ObjectId,
    ObjectsDep,
    PageDep,
    ReadAuth,
    StoreDep,
    WriteAuth,
)
from service.errors import BadRequest, Unprocessable, problem_responses
from service.families import PIXEL, RENDER
from service.images.encode import HIGHLIGHT_PERCENTILE
from service.images.schemas import multipart_openapi
from service.objects import iiif, service
from service.objects.schemas import (
    LABEL_MAX,
    CreateObjectOptions,
    IIIFInfo,
    ObjectOut,
    ObjectPage,
    PixelOut,
)
from service.openapi_parts import binary_content, header_refs, json_content
from service.rti import importer
from service.settings import Settings

__all__ = ["IMMUTABLE", "LightQuery", "exposure", "light_of", "loaded_object", "router"]

router = APIRouter(tags=["objects"])

_PROBLEMS = {
    400: "A malformed multipart body, image or light (not JSON, two ways at once).",
    401: "Missing or wrong API key.",
    404: "No such object, level, tile or pixel.",
    409: "Conflict.",
    413: "An upload over a limit, or work past its time budget (the problem names it).",
    415: "Not multipart/form-data (nor an RTI file's type), or an image format not accepted.",
    422: (
        "Invalid content: unknown estimator, image shapes, light, layer or options; an RTI "
        "file that is damaged, truncated or of an unsupported type."
    ),
    503: "Every image slot of the worker stayed busy (Retry-After says when to retry).",
}
#: Cache-Control of renderings: an object id and a query always give the same bytes.
IMMUTABLE = "public, max-age=31536000, immutable"
_TILE = "A relit tile: 8- or 16-bit PNG, or a float32 TIFF (format tif, tiff)."
_TILE_HEADERS = header_refs("ETag", "Cache-Control")


class LightQuery:
    """The query parameters that give the light of a rendering (one way at a time)."""

    def __init__(
        self,
        light: Annotated[
            str | None,
            Query(
                max_length=100_000,
                description=(
                    "One illumination in the rig's JSON forms, e.g. "
                    '{"source_array": {"centre_deg": 30, "distance_cm": 10}}, '
                    '{"point_sources": [{"x_cm": 2, "z_cm": 9}]}, {"distant": {"theta_deg": 20}}'
                    ' or {"measured": [...]}. Default: the rig\'s first illumination.'
                ),
            ),
        ] = None,
        illumination: Annotated[
            int | None,
            Query(ge=0, le=1_000_000, description="Use the rig's illumination of this index."),
        ] = None,
        centre_deg: Annotated[
            float | None, Query(gt=-90, lt=90, description="Source array: centre angle (deg).")
        ] = None,
        distance_cm: Annotated[
            float | None, Query(gt=0, le=1e6, description="Source array: distance (cm).")
        ] = None,
        count: Annotated[
            int | None, Query(ge=1, le=10_000, description="Source array: number of sources.")
        ] = None,
        spacing_cm: Annotated[
            float | None, Query(ge=0, le=1e6, description="Source array: spacing (cm).")
        ] = None,
        x_cm: Annotated[
            float | None, Query(ge=-1e6, le=1e6, description="Point source: x (cm).")
        ] = None,
        z_cm: Annotated[
            float | None, Query(gt=0, le=1e6, description="Point source: z (cm).")
        ] = None,
        theta_deg: Annotated[
            float | None, Query(gt=-90, lt=90, description="Distant light: direction (deg).")
        ] = None,
        intensity: Annotated[
            float | None, Query(ge=0, le=1e12, description="Intensity of the sources.")
        ] = None,
        anisotropy: Annotated[
            float | None, Query(ge=0, le=1e3, description="Anisotropy mu of the sources.")
        ] = None,
        irradiance: Annotated[
            float | None, Query(ge=0, le=1e12, description="Distant light: irradiance.")
        ] = None,
        azimuth_deg: Annotated[
            float | None,
            Query(
                ge=-360,
                le=360,
                description=(
                    "Hemisphere rigs: a directional light of intensity 1, its azimuth from +x "
                    "towards +y (deg; with elevation_deg)."
                ),
            ),
        ] = None,
        elevation_deg: Annotated[
            float | None,
            Query(ge=0, le=90, description="Its elevation above the z = 0 plane (deg)."),
        ] = None,
    ) -> None:
        self.light = light
        self.illumination = illumination
        shorthand = {
            "centre_deg": centre_deg,
            "distance_cm": distance_cm,
            "count": count,
            "spacing_cm": spacing_cm,
            "x_cm": x_cm,
            "z_cm": z_cm,
            "theta_deg": theta_deg,
            "intensity": intensity,
            "anisotropy": anisotropy,
            "irradiance": irradiance,
            "azimuth_deg": azimuth_deg,
            "elevation_deg": elevation_deg,
        }
        self.shorthand = {k: str(v) for k, v in shorthand.items() if v is not None}


def light_of(query: LightQuery, loaded: service.LoadedObject, settings: Settings) -> service.Light:
    """The light a query names, resolved against the object's rig."""
    light = service.parse_light(query.light, query.shorthand, query.illumination, settings)
    return service.resolve_light(loaded, light)


def exposure(scale: str) -> float | None:
    """``scale``: ``auto`` (None) or a positive number."""
    if scale == "auto":
        return None
    try:
        value = float(scale)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < 1e12):
        raise BadRequest(f"scale={scale!r} is neither 'auto' nor a positive number")
    return value


def loaded_object(catalogue: Catalogue, object_id: str) -> service.LoadedObject:
    """The object ready to render, through the catalogue's caches."""
    return service.load_object(
        catalogue.store,
        catalogue.chunks,
        catalogue.objects,
        catalogue.estimators,
        catalogue.rigs,
        object_id,
    )


def _within_budget(settings: Settings, work: Any, *args: Any, **kwargs: Any) -> Any:
    """``work(*args, **kwargs)`` under the image time budget (from after the upload)."""
    with time_budget(settings.image_request_timeout_s, "image_request_timeout_s"):
        return work(*args, **kwargs)


def _rendering(
    request: Request,
    tag: str,
    build: Callable[[], tuple[bytes, str]],
    extra: dict[str, str] | None = None,
) -> Response:
    """The conditional answer of a rendering ``build()`` gives as (content, media type)."""

    def response() -> Response:
        content, media_type = build()
        return Response(content, media_type=media_type)

    headers = {"Cache-Control": IMMUTABLE, **(extra or {})}
    return conditional_response(request, tag, headers, response)


def _create_body() -> dict[str, Any]:
    """The request body of createObject: a multipart stack, or an RTI file to import."""
    extra = multipart_openapi(
        CreateObjectOptions,
        "The object's photographs (as for estimate/images), the estimator and a label; or "
        "an RTI file to import: a relight zip (application/zip), a PTM_1.2 .ptm "
        "(application/x-ptm) or an HSH .rti (application/x-rti).",
    )
    extra["requestBody"]["content"].update(
        binary_content(*importer.IMPORT_MEDIA_TYPES, description="An RTI file to import.")
    )
    return extra


@router.post(
    "/objects",
    operation_id="createObject",
    summary="Store an object (an image stack)",
    status_code=201,
    response_model=ObjectOut,
    responses={
        201: {"description": "Stored: the new object.", "headers": header_refs("Location")},
        200: {
            "description": "The same upload was stored before.",
            "model": ObjectOut,
            "headers": header_refs("Location"),
        },
        **problem_responses(_PROBLEMS, 400, 401, 413, 415, 422, 503),
    },
    dependencies=[WriteAuth],
    openapi_extra=_create_body(),
)
async def create_object(
    request: Request,
    catalogue: CatalogueDep,
    label: Annotated[
        str | None,
        Query(
            max_length=LABEL_MAX,
            description="The label of an imported RTI file (a multipart upload has its field).",
        ),
    ] = None,
) -> Response:
    """Normalise a stack (dark, flat-field) and store it as an object to look at.

    The stored stack is the one ``estimate/images`` estimates from, in the rig's pixel
    units, kept as float32 (or float16 with ``BRDF_OBJECT_DTYPE=float16``; 8- and 16-bit
    frames without dark or white frames at full resolution as they came, the same values)
    in a pyramid of 256 x 256 chunks. The id is a content hash: the same upload again
    answers 200.

    An RTI file as the body imports it (`service.rti.importer`): ``application/zip`` (a
    relight zip: info.json and planes), ``application/x-ptm`` (a PTM_1.2 .ptm) or
    ``application/x-rti`` (an HSH .rti); query ``label``.
    """
    if request_media_type(request) in importer.IMPORT_MEDIA_TYPES:
        content = await request.body()
        stored, created = await run_in_threadpool(
            _within_budget, catalogue.settings, importer.import_rti, catalogue, content, label
        )
        return _created(stored, created)
    async with intake.frames(request, catalogue.settings) as frames:
        options = intake.parse_options(CreateObjectOptions, frames.fields, frames.location)
        stored, created = await run_in_threadpool(
            _within_budget,
            catalogue.settings,
            service.create_object,
            catalogue,
            options.estimator_id,
            frames.uploads,
            label=options.label,
            white_reflectance=options.white_reflectance,
        )
    return _created(stored, created)


def _created(stored: Any, created: bool) -> Response:
    return OrjsonResponse(
        service.object_out(stored),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/objects/{stored.id}"},
    )


@router.get(
    "/objects",
    operation_id="listObjects",
    summary="List objects",
    response_model=ObjectPage,
    responses=problem_responses(_PROBLEMS, 401, 422),
    dependencies=[ReadAuth],
)
def list_objects(store: StoreDep, page: PageDep) -> Response:
    """One page of the stored objects, oldest first, and their total."""
    items, total = service.list_objects(store, page.limit, page.offset)
    return OrjsonResponse(
        ObjectPage(
            items=[service.object_out(item) for item in items],
            total=total,
            limit=page.limit,
            offset=page.offset,
        )
    )


@router.get(
    "/objects/{object_id}",
    operation_id="getObject",
    summary="Read an object",
    response_model=ObjectOut,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[ReadAuth],
)
def get_object(object_id: ObjectId, store: StoreDep) -> Response:
    """The object's metadata: size, m, channels, estimator, rig, created, pyramid, layers."""
    return OrjsonResponse(service.object_out(service.get_object(store, object_id)))


@router.delete(
    "/objects/{object_id}",
    operation_id="deleteObject",
    summary="Delete an object",
    status_code=204,
    response_class=Response,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[WriteAuth],
)
def delete_object(
    object_id: ObjectId, store: StoreDep, chunks: ChunksDep, objects: ObjectsDep
) -> Response:
    """Delete the object and its chunks."""
    service.delete_object(store, chunks, objects, object_id)
    return Response(status_code=204)


@router.get(
    "/objects/{object_id}/tiles/{level}/{col}/{row}.{format}",
    operation_id="getObjectTile",
    summary="A relit tile of the deep-zoom pyramid",
    response_class=Response,
    responses={
        200: {
            "description": "The tile (edge tiles are smaller than 256 x 256).",
            "content": binary_content(PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE, description=_TILE),
            "headers": _TILE_HEADERS,
        },
        304: {
            "description": "Not modified (If-None-Match names the ETag).",
            "headers": _TILE_HEADERS,
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 413, 422, 503),
    },
    dependencies=RENDER,
)
def get_tile(
    object_id: ObjectId,
    level: Annotated[int, Path(ge=0, le=64, description="Deep-zoom level (max_level: full).")],
    col: Annotated[int, Path(ge=0, le=1 << 24, description="Tile column, from the left.")],
    row: Annotated[int, Path(ge=0, le=1 << 24, description="Tile row, from the top.")],
    format: Annotated[
        Literal["png", "tif", "tiff"], Path(description="png (8 or 16 bits) or tif (float32).")
    ],
    request: Request,
    catalogue: CatalogueDep,
    light: Annotated[LightQuery, Depends()],
    layer: Annotated[
        str,
        Query(max_length=64, description="relit (default), brdf (with angle_deg), ..."),
    ] = "relit",
    angle_deg: Annotated[
        float | None, Query(gt=-90, lt=90, description="Grid angle of layer=brdf.")
    ] = None,
    scale: Annotated[
        str,
        Query(
            max_length=32,
            description=(
                "Exposure: a factor on the values before quantising, or auto (default): the "
                "object's 99.5th percentile of relit values under the light (the whole "
                "object's, so every tile agrees) maps to full scale: highlights stay in "
                "range, never a black image."
            ),
        ),
    ] = "auto",
    bits: Annotated[
        int, Query(description="PNG bit depth: 8 or 16.", json_schema_extra={"enum": [8, 16]})
    ] = 8,
    gain: Annotated[
        float,
        Query(
            gt=0,
            le=1e6,
            description=(
                "Exposure correction on top of scale (auto or a factor): the values are "
                "multiplied by gain, so 2 is one stop brighter than auto (the viewer's "
                "exposure control)."
            ),
        ),
    ] = 1.0,
) -> Response:
    """A 256 x 256 tile (Deep Zoom levels, no overlap) relit under a light.

    The relit value of a pixel is the camera's under the light, ``s l^t rho_hat`` (for a
    linear estimator ``(s l^t W) v``, one dot product per pixel of the stored stack).
    """
    if bits not in (8, 16):
        raise Unprocessable(f"bits={bits} is not offered; expected 8 or 16")
    loaded = loaded_object(catalogue, object_id)
    lit = light_of(light, loaded, catalogue.settings)
    factor = exposure(scale)
    box = service.tile_region(loaded, level, col, row)
    output = "tiff" if format in ("tif", "tiff") else f"png{bits}"
    tag = rendering_etag(
        {
            "object": object_id,
            "tile": [level, col, row],
            "light": lit.key,
            "layer": layer,
            "angle": angle_deg,
            "scale": factor,
            "gain": gain,
            "output": output,
            "auto": HIGHLIGHT_PERCENTILE,  # the rule of scale=auto (it changed: issue 16)
        }
    )

    def build() -> tuple[bytes, str]:
        values, reference = service.render_region(loaded, level, box, lit, layer, angle_deg)
        if factor is not None:
            return service.encode_image(values, output, factor * gain, reference)
        if output == "tiff" and gain != 1.0:  # auto leaves a TIFF's values as they are
            return service.encode_image(values, output, gain, reference)
        return service.encode_image(values, output, None, reference / gain)

    return _rendering(request, tag, build)


@router.get(
    "/objects/{object_id}/pixels/{x},{y}",
    operation_id="getObjectPixel",
    summary="The BRDF at one pixel",
    response_model=PixelOut,
    responses=problem_responses(_PROBLEMS, 401, 404, 413, 422, 503),
    dependencies=PIXEL,
)
def get_pixel(
    object_id: ObjectId,
    x: Annotated[int, Path(ge=0, le=1 << 31, description="Column, from the left.")],
    y: Annotated[int, Path(ge=0, le=1 << 31, description="Row, from the top.")],
    catalogue: CatalogueDep,
) -> Response:
    """The estimated BRDF at column x, row y (full resolution) with its predicted error."""
    loaded = loaded_object(catalogue, object_id)
    return OrjsonResponse(service.pixel(loaded, x, y))


# -- IIIF Image API 3.0 ---------------------------------------------------------------------

_IIIF_MEDIA = 'application/ld+json;profile="http://iiif.io/api/image/3/context.json"'
_VIEW = Annotated[
    str,
    Path(
        min_length=1,
        max_length=20_000,
        description=(
            "default, illumination-K (the rig's illumination K), or base64url of a JSON "
            "object with light, illumination, scale, layer, angle_deg."
        ),
    ),
]


def _iiif_light(view: iiif.View, loaded: service.LoadedObject, settings: Settings) -> service.Light:
    light = service.parse_light(view.light, {}, view.illumination, settings)
    return service.resolve_light(loaded, light)


@router.get(
    "/objects/{object_id}/iiif/{view}",
    operation_id="getObjectIiifBase",
    summary="IIIF image service base URI (redirects to info.json)",
    status_code=303,
    response_class=Response,
    responses={
        303: {"description": "See info.json."},
        **problem_responses(_PROBLEMS, 400, 401, 404, 422),
    },
    dependencies=[ReadAuth],
)
def iiif_base(object_id: ObjectId, view: _VIEW, request: Request) -> Response:
    """Redirect to the image information document, as the Image API asks of a base URI."""
    iiif.parse_view(view)  # a segment that is no view is a 404 here too
    return RedirectResponse(f"{request.url.path}/info.json", status_code=303)


@router.get(
    "/objects/{object_id}/iiif/{view}/info.json",
    operation_id="getObjectIiifInfo",
    summary="IIIF image information (info.json)",
    response_class=Response,
    responses={
        200: {
            "description": "The IIIF Image API 3.0 image information document.",
            "content": {
                **json_content(IIIFInfo),
                "application/ld+json": json_content(IIIFInfo)["application/json"],
            },
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 422),
    },
    dependencies=[ReadAuth],
)
def iiif_info(
    object_id: ObjectId,
    view: _VIEW,
    request: Request,
    catalogue: CatalogueDep,
) -> Response:
    """The info.json of the object's image service under ``view`` (level 2, tiled)."""
    settings = catalogue.settings
    loaded = loaded_object(catalogue, object_id)
    _iiif_light(iiif.parse_view(view), loaded, settings)  # a bad view fails here, not later
    base = str(request.url.replace(query=None)).removesuffix("/info.json")
    document = iiif.info(loaded, base, iiif.SizeLimits.from_settings(settings))
    accept = request.headers.get("accept", "")
    media = _IIIF_MEDIA if "application/ld+json" in accept else "application/json"
    return OrjsonResponse(document, media_type=media)


@router.get(
    "/objects/{object_id}/iiif/{view}/{region}/{size}/{rotation}/{quality}.{format}",
    operation_id="getObjectIiifImage",
    summary="IIIF image request",
    response_class=Response,
    responses={
        200: {
            "description": "The image (jpg, png, or tif holding float32 values).",
            "content": binary_content(
                "image/jpeg", PNG_MEDIA_TYPE, TIFF_MEDIA_TYPE, description="The image."
            ),
            "headers": _TILE_HEADERS,
        },
        304: {
            "description": "Not modified (If-None-Match names the ETag).",
            "headers": _TILE_HEADERS,
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 413, 422, 503),
    },
    dependencies=RENDER,
)
def iiif_image(
    object_id: ObjectId,
    view: _VIEW,
    region: Annotated[str, Path(max_length=200, description="full, square, x,y,w,h, pct:...")],
    size: Annotated[str, Path(max_length=100, description="max, w,, ,h, pct:n, w,h, !w,h, ^...")],
    rotation: Annotated[str, Path(max_length=32, description="0, 90, 180, 270, !n (mirror).")],
    quality: Annotated[str, Path(max_length=32, description="default, color, gray, bitonal.")],
    format: Annotated[str, Path(max_length=8, description="jpg, png or tif (float32).")],
    request: Request,
    catalogue: CatalogueDep,
) -> Response:
    """A region of the relit object, scaled, rotated and encoded (Image API section 4)."""
    settings = catalogue.settings
    loaded = loaded_object(catalogue, object_id)
    parsed = iiif.parse_view(view)
    light = _iiif_light(parsed, loaded, settings)
    box = iiif.parse_region(region, loaded.width, loaded.height)
    shape = iiif.parse_size(size, box[2], box[3], iiif.SizeLimits.from_settings(settings))
    turn = iiif.parse_rotation(rotation)
    if quality not in iiif.QUALITIES:
        raise iiif.IIIFError(f"quality {quality!r} is not one of {list(iiif.QUALITIES)}")
    if format not in iiif.FORMATS:
        raise iiif.IIIFError(f"format {format!r} is not one of {list(iiif.FORMATS)}")
    tag = rendering_etag(
        {
            "object": object_id,
            "light": light.key,
            "view": [parsed.scale, parsed.layer, parsed.angle_deg],
            "iiif": [list(box), list(shape), list(turn), quality, format],
        }
    )

    def build() -> tuple[bytes, str]:
        return iiif.render(loaded, light, parsed, box, shape, turn, quality, format)

    return _rendering(request, tag, build)
