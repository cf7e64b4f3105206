"""Endpoints of rigs: register, list, read, delete, system matrix, simulate (docs/http.md, 'Rigs').

Offers ``router`` (mounted under ``/v1``):

- ``POST /rigs`` (registerRig): 201 + ``Location`` for a new rig, 200 for a stored one;
  the body is a JSON `RigDefinition` or an RTI ``.lp`` file (``Content-Type: text/x-lp``,
  with ``?label=`` and ``?resolution_deg=``).
- ``GET /rigs`` (listRigs): ``?limit=&offset=`` pages, oldest first, with ``total``.
- ``GET /rigs/{rig_id}`` (getRig), ``DELETE /rigs/{rig_id}`` (deleteRig, 204; 409 while
  the rig has estimators unless ``?cascade=true``).
- ``GET /rigs/{rig_id}/system-matrix`` (getSystemMatrix): H as JSON or, with
  ``Accept: application/x-npy``, as an (m, n) float64 ``.npy``;
  ``GET /rigs/{rig_id}/system-matrix.npy`` (getSystemMatrixNpy): always the ``.npy``.
- ``GET /rigs/{rig_id}/directions`` (getRigDirections): a hemisphere rig's directions and
  solid angles (409 for an in-plane rig).
- ``POST /rigs/{rig_id}/simulate`` (simulate): pixel values as JSON or ``.npy`` (P, m);
  ``POST /rigs/{rig_id}/simulate.npy`` (simulateNpy): always the ``.npy``.

The ``.npy`` paths are the binary forms of the negotiated operations, as separate
operations so that a client generated from the OpenAPI document types both answers.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from starlette.responses import Response

from brdf_client.wire import NPY_MEDIA_TYPE
from service.arrays import (
    OrjsonResponse,
    immutable_response,
    is_json_media_type,
    load_json,
    negotiate,
    npy_response,
    read_body,
    request_media_type,
    validate_document,
)
from service.deps import (
    CacheDep,
    ConditionalGet,
    PageDep,
    ReadAuth,
    RigId,
    RigsDep,
    SettingsDep,
    StoreDep,
    WriteAuth,
)
from service.errors import BadRequest, UnsupportedMediaType, problem_responses
from service.families import REGISTER, SIMULATE
from service.openapi_parts import binary_content, header_refs, json_content
from service.rigs import service
from service.rigs.lp import LP_MEDIA_TYPE, lp_definition
from service.rigs.schemas import (
    DirectionsOut,
    RigDefinition,
    RigOut,
    RigPage,
    SimulateOut,
    SimulateRequest,
    SystemMatrixOut,
)

__all__ = ["router"]

router = APIRouter(tags=["rigs"])

_PROBLEMS = {
    400: "The body is not valid JSON.",
    401: "Missing or wrong API key.",
    404: "No such rig.",
    406: "Accept names neither JSON nor .npy.",
    409: "The rig has estimators (or, for its directions, it is an in-plane rig).",
    413: "Over a configured size limit (the problem names it).",
    415: "The body is neither JSON nor an .lp file.",
    422: "Invalid content (see detail).",
}
_H_NPY = "H, shape (m, n), float64, as an .npy file (numpy.load reads it)."
_PIXELS_NPY = "The simulated pixel values, shape (P, m), float64, as an .npy file."
_IMMUTABLE = header_refs("ETag", "Vary")
_NOT_MODIFIED = {
    304: {"description": "Not modified: If-None-Match names the ETag.", "headers": _IMMUTABLE}
}


_LP_DESCRIPTION = (
    "An RTI .lp light file: the number of lights m on the first line, then m lines "
    "'filename x y z' (file names may contain spaces; the last three fields are the "
    "direction towards the light in the hemisphere frame, normalised, z > 0). It registers "
    "a hemisphere rig of m directional lights of intensity 1 in file order, on the domain "
    '{"hemisphere": {"resolution_deg": resolution_deg}}, labelled `label`.'
)
Body = Annotated[bytes, Depends(read_body)]


@router.post(
    "/rigs",
    operation_id="registerRig",
    summary="Register a rig",
    status_code=201,
    response_model=RigOut,
    responses={
        201: {"description": "Registered: the new rig.", "headers": header_refs("Location")},
        200: {
            "description": "Already stored: the stored rig.",
            "model": RigOut,
            "headers": header_refs("Location"),
        },
        **problem_responses(_PROBLEMS, 400, 401, 413, 415, 422),
    },
    dependencies=REGISTER,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                **json_content(RigDefinition),
                **binary_content(LP_MEDIA_TYPE, description=_LP_DESCRIPTION),
            },
        }
    },
)
def register_rig(
    request: Request,
    body: Body,
    store: StoreDep,
    rigs: RigsDep,
    settings: SettingsDep,
    label: Annotated[
        str | None,
        Query(max_length=200, description="An .lp body's rig label (JSON bodies carry theirs)."),
    ] = None,
    resolution_deg: Annotated[
        float,
        Query(
            gt=0.0,
            le=90.0,
            description="An .lp body's hemisphere resolution in degrees (default 3).",
        ),
    ] = 3.0,
) -> Response:
    """Register a rig; its id is the hash of its canonical definition.

    The same rig posted again (other key order, other label, other spellings of the
    same numbers) returns the stored one with 200; a new rig gets 201 and a ``Location``.
    The body is a JSON rig (in-plane with ``angles_deg``, or hemisphere with
    ``directions``) or, with ``Content-Type: text/x-lp``, an RTI ``.lp`` light file.
    """
    media = request_media_type(request)
    if media == LP_MEDIA_TYPE:
        definition = lp_definition(body, label, resolution_deg, settings.max_illuminations)
        rig_request = validate_document(definition, RigDefinition)
    elif is_json_media_type(media):
        rig_request = validate_document(_json_document(body), RigDefinition)
    else:
        shown = f"Content-Type {media!r}" if media else "no Content-Type"
        raise UnsupportedMediaType(
            f"the request has {shown}; this endpoint reads application/json (a rig "
            f"definition) or {LP_MEDIA_TYPE} (an RTI .lp light file)",
            accepted=["application/json", LP_MEDIA_TYPE],
        )
    rig, created = service.register_rig(store, rigs, settings, rig_request)
    return OrjsonResponse(
        service.rig_out(rig),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/rigs/{rig.id}"},
    )


def _json_document(body: bytes) -> Any:
    """A JSON rig body, read as FastAPI reads the bodies it validates (the standard
    library's decoder): NaN or Infinity reach the schema, whose problem names the member
    that holds them; malformed JSON is a 400 (`service.arrays.load_json` says where)."""
    try:
        return json.loads(body)
    except RecursionError:
        raise BadRequest(
            "the request body could not be read (nested too deeply for the decoder); "
            "expected a well-formed JSON document (nested at most a few hundred levels)"
        ) from None
    except ValueError:
        return load_json(body, "a JSON RigDefinition document")


@router.get(
    "/rigs",
    operation_id="listRigs",
    summary="List rigs",
    response_model=RigPage,
    responses=problem_responses(_PROBLEMS, 401, 422),
    dependencies=[ReadAuth],
)
def list_rigs(store: StoreDep, rigs: RigsDep, page: PageDep) -> Response:
    """One page of the stored rigs, oldest first, and their total."""
    items, total = service.list_rigs(store, rigs, page.limit, page.offset)
    return OrjsonResponse(
        RigPage(
            items=[service.rig_out(item, with_condition=False) for item in items],
            total=total,
            limit=page.limit,
            offset=page.offset,
        )
    )


@router.get(
    "/rigs/{rig_id}",
    operation_id="getRig",
    summary="Read a rig",
    response_model=RigOut,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[ReadAuth],
)
def get_rig(rig_id: RigId, store: StoreDep, rigs: RigsDep) -> Response:
    """The stored rig with its grid, sizes and the condition number of H."""
    return OrjsonResponse(service.rig_out(service.read_rig(store, rigs, rig_id)))


@router.delete(
    "/rigs/{rig_id}",
    operation_id="deleteRig",
    summary="Delete a rig",
    status_code=204,
    response_class=Response,
    responses=problem_responses(_PROBLEMS, 401, 404, 409, 422),
    dependencies=[WriteAuth],
)
def delete_rig(
    rig_id: RigId,
    store: StoreDep,
    rigs: RigsDep,
    cache: CacheDep,
    cascade: Annotated[
        bool, Query(description="Also delete the rig's estimators (else 409 if it has any).")
    ] = False,
) -> Response:
    """Delete a rig; 409 while it has estimators unless ``cascade=true``."""
    service.delete_rig(store, rigs, cache, rig_id, cascade)
    return Response(status_code=204)


@router.get(
    "/rigs/{rig_id}/directions",
    operation_id="getRigDirections",
    summary="A hemisphere rig's directions",
    response_model=DirectionsOut,
    responses={
        200: {
            "description": "The directions and their solid angles.",
            "headers": _IMMUTABLE,
        },
        **_NOT_MODIFIED,
        **problem_responses(_PROBLEMS, 401, 404, 409, 422),
    },
    dependencies=[ReadAuth, ConditionalGet],
)
def get_rig_directions(rig_id: RigId, request: Request, store: StoreDep, rigs: RigsDep) -> Response:
    """The n unit directions of a hemisphere rig (the columns of H) and their solid angles.

    409 for an in-plane rig, whose domain is its ``angles_deg``. The answer never changes
    for a rig id: the ``ETag`` answers ``If-None-Match`` with 304.
    """
    rig = service.read_rig(store, rigs, rig_id)
    body = service.directions_out(rig)
    return immutable_response(
        request, f"{rig.id}.directions", "application/json", lambda: OrjsonResponse(body)
    )


@router.get(
    "/rigs/{rig_id}/system-matrix",
    operation_id="getSystemMatrix",
    summary="The system matrix H",
    response_model=SystemMatrixOut,
    responses={
        200: {
            "description": "H as JSON, or as (m, n) float64 .npy (see getSystemMatrixNpy).",
            "content": binary_content(NPY_MEDIA_TYPE, description=_H_NPY),
            "headers": _IMMUTABLE,
        },
        **_NOT_MODIFIED,
        **problem_responses(_PROBLEMS, 401, 404, 406, 422),
    },
    dependencies=[ReadAuth, ConditionalGet],
)
def get_system_matrix(rig_id: RigId, request: Request, store: StoreDep, rigs: RigsDep) -> Response:
    """H (m x n) as JSON, or as ``.npy`` with ``Accept: application/x-npy``.

    H never changes for a rig id: the ``ETag`` answers ``If-None-Match`` with 304.
    """
    return _system_matrix(rig_id, request, store, rigs, negotiate(request))


@router.get(
    "/rigs/{rig_id}/system-matrix.npy",
    operation_id="getSystemMatrixNpy",
    summary="The system matrix H as .npy",
    response_class=Response,
    responses={
        200: {
            "description": "H as an (m, n) float64 .npy file.",
            "content": binary_content(NPY_MEDIA_TYPE, description=_H_NPY),
            "headers": _IMMUTABLE,
        },
        **_NOT_MODIFIED,
        **problem_responses(_PROBLEMS, 401, 404, 406, 422),
    },
    dependencies=[ReadAuth, ConditionalGet],
)
def get_system_matrix_npy(
    rig_id: RigId, request: Request, store: StoreDep, rigs: RigsDep
) -> Response:
    """H (m x n) as ``.npy``, whatever ``Accept`` prefers (406 if it excludes .npy).

    The same bytes and ``ETag`` as getSystemMatrix with ``Accept: application/x-npy``.
    """
    return _system_matrix(rig_id, request, store, rigs, negotiate(request, (NPY_MEDIA_TYPE,)))


def _system_matrix(
    rig_id: str, request: Request, store: StoreDep, rigs: RigsDep, media: str
) -> Response:
    rig = service.read_rig(store, rigs, rig_id)

    def build() -> Response:
        if media == NPY_MEDIA_TYPE:
            return npy_response(rig.H)
        return OrjsonResponse(service.system_matrix_out(rig))

    return immutable_response(request, rig.id, media, build)


@router.post(
    "/rigs/{rig_id}/simulate",
    operation_id="simulate",
    summary="Simulate pixel values",
    response_model=SimulateOut,
    responses={
        200: {
            "description": "Pixel values; .npy holds pixels (P, m) (see simulateNpy).",
            "content": binary_content(NPY_MEDIA_TYPE, description=_PIXELS_NPY),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=SIMULATE,
)
def simulate(
    rig_id: RigId,
    body: SimulateRequest,
    request: Request,
    store: StoreDep,
    rigs: RigsDep,
    settings: SettingsDep,
) -> Response:
    """Pixel values for posted BRDFs (H rho) or for all combinations of model parameters.

    With ``model`` and ``parameters`` the response also carries the BRDFs on the grid
    and the parameters of every pixel vector; ``exact`` selects the ray-exact forward
    model. ``noise`` adds seeded noise (same ``seed``, same values). With
    ``Accept: application/x-npy`` only the pixels (P, m) are returned.
    """
    return _simulate(rig_id, body, store, rigs, settings, negotiate(request))


@router.post(
    "/rigs/{rig_id}/simulate.npy",
    operation_id="simulateNpy",
    summary="Simulate pixel values as .npy",
    response_class=Response,
    responses={
        200: {
            "description": "The pixel values as a (P, m) float64 .npy file.",
            "content": binary_content(NPY_MEDIA_TYPE, description=_PIXELS_NPY),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=SIMULATE,
)
def simulate_npy(
    rig_id: RigId,
    body: SimulateRequest,
    request: Request,
    store: StoreDep,
    rigs: RigsDep,
    settings: SettingsDep,
) -> Response:
    """The pixel values (P, m) of simulate as ``.npy``, whatever ``Accept`` prefers."""
    return _simulate(rig_id, body, store, rigs, settings, negotiate(request, (NPY_MEDIA_TYPE,)))


def _simulate(
    rig_id: str,
    body: SimulateRequest,
    store: StoreDep,
    rigs: RigsDep,
    settings: SettingsDep,
    media: str,
) -> Response:
    result = service.simulate(service.load_rig(store, rigs, rig_id), body, settings)
    if media == NPY_MEDIA_TYPE:
        return npy_response(result.pixels)
    return OrjsonResponse(result)
