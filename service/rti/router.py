"""Endpoints of RTI exports (docs/http.md; mounted under ``/v1`` beside the objects' routes).

- ``GET /objects/{object_id}/export/relight`` (exportRelight): ``application/zip`` in
  relight's layout (`service.rti.export`), ``type`` ``ptm``, ``hsh`` or ``bln``.
- ``GET /objects/{object_id}/export/openlime-brdf`` (exportOpenlimeBrdf): the kd, ks,
  normals and gloss maps of OpenLIME's BRDF layer (`service.rti.brdf`).
- ``GET /objects/{object_id}/rti/{export}/info.json`` (getObjectRtiInfo),
  ``.../rti/{export}/{plane}/info.json`` (getObjectRtiPlaneInfo) and
  ``.../rti/{export}/{plane}/{region}/{size}/{rotation}/{quality}.{format}``
  (getObjectRtiPlaneImage): the export's planes as IIIF image services (`service.rti.iiif`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request
from starlette.responses import Response

from models.domain import domain_of, is_hemisphere
from models.reflectance.hemisphere import OPENLIME_ALPHA_LIMITS
from service.arrays import OrjsonResponse
from service.catalogue import Catalogue
from service.deps import CatalogueDep, ObjectId, SettingsDep
from service.errors import NotFound, Unprocessable, problem_responses
from service.families import EXPORT
from service.objects import service
from service.objects.router import exposure, loaded_object
from service.openapi_parts import binary_content
from service.rigs.service import load_rig
from service.rti import iiif
from service.rti.brdf import fields_of, openlime_brdf_zip
from service.rti.export import ExportOptions, export_planes, export_relight

__all__ = ["ZIP_MEDIA_TYPE", "router"]

ZIP_MEDIA_TYPE = "application/zip"
router = APIRouter(tags=["objects"])

_PROBLEMS = {
    400: "A scale that is neither auto nor a positive number.",
    401: "Missing or wrong API key.",
    404: "No such object.",
    409: "The object's estimator is not linear (no export of its relighting).",
    413: "An object too large to export (as one image, or in deep-zoom tiles), or work past "
    "its time budget.",
    422: "Invalid options (type, terms, planes, resolution, layout, tile size, colour space).",
    503: "Every image slot of the worker stayed busy (Retry-After says when to retry).",
}


@router.get(
    "/objects/{object_id}/export/relight",
    operation_id="exportRelight",
    summary="The object as an RTI in relight's layout (OpenLIME opens it)",
    response_class=Response,
    responses={
        200: {
            "description": "A zip: info.json and plane_0.<format> ... (docs/http.md).",
            "content": binary_content(ZIP_MEDIA_TYPE, description="The export."),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 409, 413, 422, 503),
    },
    dependencies=EXPORT,
)
def export_relight_route(
    object_id: ObjectId,
    catalogue: CatalogueDep,
    type: Annotated[
        Literal["ptm", "hsh", "bln"],
        Query(
            description=(
                "ptm (6 terms) and hsh (4 or 9 terms): least-squares fits of the object's "
                "relighting at lights over the hemisphere; bln: OpenLIME's bilinear light "
                "basis with PCA planes, which shows the object's own relighting."
            )
        ),
    ],
    format: Annotated[
        Literal["jpg", "png"], Query(description="Plane images: jpg (quality) or png.")
    ] = "jpg",
    quality: Annotated[int, Query(ge=1, le=100, description="JPEG quality.")] = 95,
    scale: Annotated[
        str,
        Query(
            max_length=32,
            description=(
                "Exposure as the tiles' scale (code values per unit relit value), or auto: "
                "the object's auto reference under the light from straight above maps to 255."
            ),
        ),
    ] = "auto",
    terms: Annotated[
        int, Query(description="hsh: 4 or 9 terms.", json_schema_extra={"enum": [4, 9]})
    ] = 9,
    planes: Annotated[
        int, Query(ge=3, le=45, description="bln: at most this many PCA planes (3 k).")
    ] = 45,
    resolution: Annotated[
        int, Query(ge=2, le=64, description="bln: light nodes per side of the grid.")
    ] = 24,
    layout: Annotated[
        Literal["image", "deepzoom"],
        Query(
            description=(
                "image: one plane_j.<format> per three planes; deepzoom: OpenLIME's deepzoom "
                "layout, plane_j.dzi and plane_j_files/<level>/<col>_<row>.<format> (level 0 "
                "one tile), for objects too large for one image."
            )
        ),
    ] = "image",
    tile_size: Annotated[
        int,
        Query(ge=16, le=2048, multiple_of=2, description="deepzoom: tile side in pixels."),
    ] = 256,
    colorspace: Annotated[
        Literal["rgb", "lrgb"],
        Query(
            description=(
                "ptm/hsh: rgb (coefficients per channel) or lrgb (one colour times luminance "
                "coefficients, 3 + terms planes); bln is always mrgb."
            )
        ),
    ] = "rgb",
) -> Response:
    """Export the object for OpenLIME's RTI layer (relight's zip layout).

    Unpacked next to an OpenLIME page, its ``info.json`` is the url of a layer of type
    ``rti`` with the layout of ``layout`` (``image`` or ``deepzoom``). ``info.json``'s
    ``exposure.scale`` is the tiles' ``scale`` that shows the same values.
    """
    if terms not in (4, 9):
        raise Unprocessable(f"terms={terms} is not offered; expected 4 or 9")
    if type == "bln" and colorspace != "rgb":
        raise Unprocessable(f"colorspace={colorspace} is for ptm and hsh; bln planes are mrgb")
    if planes % 3:
        raise Unprocessable(f"planes={planes} is not a multiple of 3 (three per image)")
    loaded = loaded_object(catalogue, object_id)
    options = ExportOptions(
        type=type,
        format=format,
        quality=quality,
        scale=exposure(scale),
        terms=terms,
        planes=planes,
        resolution=resolution,
        layout=layout,
        tile_size=tile_size,
        colorspace=colorspace,
    )
    content = export_relight(loaded, options, hemisphere_rig=_hemisphere(catalogue, loaded))
    return Response(
        content,
        media_type=ZIP_MEDIA_TYPE,
        headers={"Content-Disposition": f'attachment; filename="{object_id[:16]}-{type}.zip"'},
    )


@router.get(
    "/objects/{object_id}/export/openlime-brdf",
    operation_id="exportOpenlimeBrdf",
    summary="The object's Ward maps for OpenLIME's BRDF layer (kd, ks, normals, gloss)",
    response_class=Response,
    responses={
        200: {
            "description": "A zip: info.json, kd.png, ks.png, normals.png, gloss.png.",
            "content": binary_content(ZIP_MEDIA_TYPE, description="The export."),
        },
        **problem_responses(_PROBLEMS, 401, 404, 409, 413, 422, 503),
    },
    dependencies=EXPORT,
)
def export_openlime_brdf_route(
    object_id: ObjectId,
    catalogue: CatalogueDep,
    alpha_min: Annotated[
        float, Query(gt=0, lt=10, description="alphaLimits[0]: the sharpest lobe (gloss 1).")
    ] = OPENLIME_ALPHA_LIMITS[0],
    alpha_max: Annotated[
        float, Query(gt=0, lt=10, description="alphaLimits[1]: the roughest lobe (gloss 0).")
    ] = OPENLIME_ALPHA_LIMITS[1],
) -> Response:
    """Isotropic Ward fitted to each pixel's reflectance field, in OpenLIME's conventions.

    Needs an object on a hemisphere rig (fields over its directions) with a linear
    estimator; ``info.json`` names the channels as LayerBRDF takes them and the
    ``alphaLimits`` the gloss map was made with.
    """
    if not alpha_min < alpha_max:
        raise Unprocessable(f"alpha_min ({alpha_min}) must be below alpha_max ({alpha_max})")
    loaded = loaded_object(catalogue, object_id)
    definition = load_rig(catalogue.store, catalogue.rigs, loaded.stored.rig_id).definition
    fields, domain = fields_of(loaded, definition)
    camera = (definition.get("camera") or {}).get("direction", (0.0, 0.0, 1.0))
    content = openlime_brdf_zip(
        fields,
        domain,
        camera=camera,
        alpha_limits=(alpha_min, alpha_max),
        extra={"brdf_object": object_id},
    )
    return Response(
        content,
        media_type=ZIP_MEDIA_TYPE,
        headers={"Content-Disposition": f'attachment; filename="{object_id[:16]}-brdf.zip"'},
    )


_PLANES = iiif.PlaneCache()


def _hemisphere(catalogue: Catalogue, loaded: service.LoadedObject) -> bool:
    """Whether the object's rig is a hemisphere rig (directional lights)."""
    rig = load_rig(catalogue.store, catalogue.rigs, loaded.stored.rig_id)
    return is_hemisphere(domain_of(rig.definition))


_EXPORT = Annotated[
    str, Path(max_length=16, description="ptm, hsh, hsh4 or bln (the export's defaults).")
]
_PLANE = Annotated[str, Path(max_length=16, description="plane_0, plane_1, ...")]


def _export_of(name: str, object_id: str, catalogue: Catalogue) -> tuple[dict[str, Any], Any]:
    if name not in iiif.EXPORTS:
        raise NotFound(f"{name!r} names no export; expected one of {sorted(iiif.EXPORTS)}")
    loaded = loaded_object(catalogue, object_id)
    hemisphere_rig = _hemisphere(catalogue, loaded)
    return _PLANES.get(
        (object_id, name),
        lambda: export_planes(loaded, iiif.EXPORTS[name], hemisphere_rig=hemisphere_rig),
    )


@router.get(
    "/objects/{object_id}/rti/{export}/info.json",
    operation_id="getObjectRtiInfo",
    summary="The relight info.json of an export whose planes IIIF serves",
    response_class=Response,
    responses={
        200: {"description": "relight's info.json (its planes: .../{plane}/info.json)."},
        **problem_responses(_PROBLEMS, 401, 404, 409, 413, 422, 503),
    },
    dependencies=EXPORT,
)
def rti_info(
    object_id: ObjectId,
    export: _EXPORT,
    catalogue: CatalogueDep,
) -> Response:
    """The export's ``info.json``; plane image j is the IIIF service ``.../plane_{j}``."""
    header, _ = _export_of(export, object_id, catalogue)
    return OrjsonResponse(header)


@router.get(
    "/objects/{object_id}/rti/{export}/{plane}/info.json",
    operation_id="getObjectRtiPlaneInfo",
    summary="IIIF image information of one export plane image",
    response_class=Response,
    responses={
        200: {"description": "The IIIF Image API 3.0 image information document."},
        **problem_responses(_PROBLEMS, 401, 404, 409, 413, 422, 503),
    },
    dependencies=EXPORT,
)
def rti_plane_info(
    object_id: ObjectId,
    export: _EXPORT,
    plane: _PLANE,
    request: Request,
    catalogue: CatalogueDep,
    settings: SettingsDep,
) -> Response:
    """The info.json of plane image ``plane`` (three coefficient planes in R, G, B)."""
    _, codes = _export_of(export, object_id, catalogue)
    iiif.plane_image(codes, plane)  # an unknown plane is a 404 here
    base = str(request.url.replace(query=None)).removesuffix("/info.json")
    height, width = codes.shape[:2]
    limits = iiif.SizeLimits.from_settings(settings)
    return OrjsonResponse(iiif.plane_info(width, height, base, limits))


@router.get(
    "/objects/{object_id}/rti/{export}/{plane}/{region}/{size}/{rotation}/{quality}.{format}",
    operation_id="getObjectRtiPlaneImage",
    summary="IIIF image request of one export plane image",
    response_class=Response,
    responses={
        200: {
            "description": "The plane image's codes (png exactly; jpg lossy).",
            "content": binary_content("image/png", "image/jpeg", description="The image."),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 409, 413, 422, 503),
    },
    dependencies=EXPORT,
)
def rti_plane_image(
    object_id: ObjectId,
    export: _EXPORT,
    plane: _PLANE,
    region: Annotated[str, Path(max_length=200, description="full, square, x,y,w,h, pct:...")],
    size: Annotated[str, Path(max_length=100, description="max, w,, ,h, pct:n, w,h, !w,h, ^...")],
    rotation: Annotated[str, Path(max_length=32, description="0, 90, 180, 270, !n (mirror).")],
    quality: Annotated[str, Path(max_length=32, description="default, color, gray.")],
    format: Annotated[str, Path(max_length=8, description="png (exact codes) or jpg.")],
    catalogue: CatalogueDep,
    settings: SettingsDep,
) -> Response:
    """A region of a plane image, scaled, rotated and encoded (Image API section 4)."""
    _, codes = _export_of(export, object_id, catalogue)
    image = iiif.plane_image(codes, plane)
    content, media_type = iiif.render_plane(
        image, region, size, rotation, quality, format, iiif.SizeLimits.from_settings(settings)
    )
    return Response(content, media_type=media_type)
