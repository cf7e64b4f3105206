"""Endpoints of rigs: register, list, read, delete, system matrix, simulate (docs/http.md, 'Rigs').

Offers ``router`` (mounted under ``/v1``):

- ``POST /rigs`` (registerRig): 201 + ``Location`` for a new rig, 200 for a stored one.
- ``GET /rigs`` (listRigs): ``?limit=&offset=`` pages, oldest first, with ``total``.
- ``GET /rigs/{rig_id}`` (getRig), ``DELETE /rigs/{rig_id}`` (deleteRig, 204; 409 while
  the rig has estimators unless ``?cascade=true``).
- ``GET /rigs/{rig_id}/system-matrix`` (getSystemMatrix): H as JSON or, with
  ``Accept: application/x-npy``, as an (m, n) float64 ``.npy``;
  ``GET /rigs/{rig_id}/system-matrix.npy`` (getSystemMatrixNpy): always the ``.npy``.
- ``POST /rigs/{rig_id}/simulate`` (simulate): pixel values as JSON or ``.npy`` (P, m);
  ``POST /rigs/{rig_id}/simulate.npy`` (simulateNpy): always the ``.npy``.

The ``.npy`` paths are the binary forms of the negotiated operations, as separate
operations so that a client generated from the OpenAPI document types both answers.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from starlette.responses import Response

from brdf_client.wire import NPY_MEDIA_TYPE
from service.arrays import (
    OrjsonResponse,
    immutable_response,
    negotiate,
    npy_response,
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
from service.errors import problem_responses
from service.families import REGISTER, SIMULATE
from service.openapi_parts import binary_content, header_refs
from service.rigs import service
from service.rigs.schemas import (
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
    409: "The rig has estimators.",
    413: "Over a configured size limit (the problem names it).",
    415: "The body is not JSON.",
    422: "Invalid content (see detail).",
}
_H_NPY = "H, shape (m, n), float64, as an .npy file (numpy.load reads it)."
_PIXELS_NPY = "The simulated pixel values, shape (P, m), float64, as an .npy file."
_IMMUTABLE = header_refs("ETag", "Vary")
_NOT_MODIFIED = {
    304: {"description": "Not modified: If-None-Match names the ETag.", "headers": _IMMUTABLE}
}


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
)
def register_rig(
    body: RigDefinition, store: StoreDep, rigs: RigsDep, settings: SettingsDep
) -> Response:
    """Register a rig; its id is the hash of its canonical definition.

    The same rig posted again (other key order, other label, other spellings of the
    same numbers) returns the stored one with 200; a new rig gets 201 and a ``Location``.
    """
    rig, created = service.register_rig(store, rigs, settings, body)
    return OrjsonResponse(
        service.rig_out(rig),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/rigs/{rig.id}"},
    )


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
