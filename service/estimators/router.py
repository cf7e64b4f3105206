"""Endpoints of estimators: train, list, read, delete, matrix, estimate (DESIGN section 4).

Offers two routers (mounted under ``/v1``):

``rig_estimators_router``:

- ``POST /rigs/{rig_id}/estimators`` (trainEstimator): 201 + ``Location`` for a new
  estimator, 200 for a stored one. The body is JSON (`TrainRequest`) or the sample BRDFs
  as ``application/x-npy`` (N, n) with ``?method=`` and optionally ``?noise_relative=``
  or ``?noise_sigma=``.
- ``GET /rigs/{rig_id}/estimators`` (listEstimators): pages with ``total``.

``estimator_router``:

- ``GET /estimators/{estimator_id}`` (getEstimator): with the predicted error
  (``error_std`` per angle, ``predicted_rmse``) and the training summary.
- ``DELETE /estimators/{estimator_id}`` (deleteEstimator): 204.
- ``GET /estimators/{estimator_id}/matrix`` (getEstimatorMatrix): W as JSON or ``.npy``.
- ``POST /estimators/{estimator_id}/estimate`` (estimate): pixels as JSON
  ``{"pixels": [[...]]}`` or ``.npy`` (P, m); BRDFs back as JSON or ``.npy`` (P, n) by
  ``Accept``. model_fit estimators add ``parameters``, ``residual`` and ``converged`` (JSON).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends, Query, Request
from starlette.responses import Response

from brdf_client.wire import NPY_MEDIA_TYPE
from models.noise import NoiseModel
from service.arrays import (
    NPY_CONTENT,
    OrjsonResponse,
    body_openapi,
    immutable_response,
    is_json_media_type,
    load_json,
    negotiate,
    npy_response,
    numeric_matrix,
    parse_json,
    parse_npy,
    read_body,
    request_media_type,
)
from service.deps import (
    CacheDep,
    EstimatorId,
    MetricsDep,
    PageDep,
    ReadAuth,
    RigId,
    RigsDep,
    SettingsDep,
    StoreDep,
    WriteAuth,
)
from service.errors import BadRequest, Unprocessable, UnsupportedMediaType, problem_responses
from service.estimators import service
from service.estimators.schemas import (
    ESTIMATE_NPY_DESCRIPTION,
    TRAIN_NPY_DESCRIPTION,
    EstimateOut,
    EstimateRequest,
    EstimatorMatrixOut,
    EstimatorOut,
    EstimatorPage,
    TrainRequest,
)
from service.schemas import MAX_NOISE, MAX_RELATIVE_NOISE, NoiseSpec

__all__ = ["estimator_router", "rig_estimators_router"]

rig_estimators_router = APIRouter(tags=["estimators"])
estimator_router = APIRouter(tags=["estimators"])

Body = Annotated[bytes, Depends(read_body)]

_PROBLEMS = {
    400: "Malformed JSON or .npy body.",
    401: "Missing or wrong API key.",
    404: "No such rig or estimator.",
    406: "Accept names neither JSON nor .npy.",
    409: "A model_fit estimator has no matrix.",
    413: "Over a configured size limit (the problem names it).",
    415: "Body neither JSON nor .npy.",
    422: "Invalid content (see detail).",
}


def _npy_noise(relative: float | None, sigma: float | None) -> NoiseModel:
    if relative is not None and sigma is not None:
        raise Unprocessable("give at most one of noise_relative and noise_sigma")
    return NoiseSpec(relative=relative, sigma=sigma).to_noise()


@rig_estimators_router.post(
    "/rigs/{rig_id}/estimators",
    operation_id="trainEstimator",
    summary="Train an estimator",
    status_code=201,
    response_model=EstimatorOut,
    responses={
        200: {"description": "Already stored.", "model": EstimatorOut},
        **problem_responses(_PROBLEMS, 400, 401, 404, 413, 415, 422),
    },
    dependencies=[WriteAuth],
    openapi_extra=body_openapi(TrainRequest, TRAIN_NPY_DESCRIPTION),
)
def train_estimator(
    rig_id: RigId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    method: Annotated[
        str | None,
        Query(
            description="For an .npy body: the method (inverse, pseudo_inverse, wiener, "
            "wiener_affine).",
            max_length=32,
        ),
    ] = None,
    noise_relative: Annotated[
        float | None,
        Query(ge=0.0, le=MAX_RELATIVE_NOISE, description="For an .npy body: relative noise r."),
    ] = None,
    noise_sigma: Annotated[
        float | None,
        Query(ge=0.0, le=MAX_NOISE, description="For an .npy body: absolute noise sigma."),
    ] = None,
) -> Response:
    """Train an estimator for the rig; its id is the hash of the rig id and the request.

    JSON body: ``{"method": "wiener", "samples": {...}, "noise": {...}}`` (see
    `TrainRequest`; ``model_fit`` adds ``"model": "ward"``). ``.npy`` body
    (``Content-Type: application/x-npy``): the sample BRDFs (N, n), with the method and
    noise as query parameters, e.g.
    ``POST /v1/rigs/{id}/estimators?method=wiener&noise_relative=0.02``.
    The same request again returns the stored estimator with 200.
    """
    media = request_media_type(request)
    if media == NPY_MEDIA_TYPE:
        job = service.job_from_npy(
            parse_npy(body, "sample BRDFs (N, n)"),
            method,
            _npy_noise(noise_relative, noise_sigma),
        )
    elif is_json_media_type(media):
        if method is not None or noise_relative is not None or noise_sigma is not None:
            raise BadRequest(
                "the query parameters method, noise_relative and noise_sigma apply to .npy "
                "bodies; a JSON body carries them itself"
            )
        job = service.job_from_json(parse_json(body, TrainRequest))
    else:
        raise UnsupportedMediaType(
            f"the request has Content-Type {media!r}; this endpoint reads application/json "
            f"(a TrainRequest) or {NPY_MEDIA_TYPE} (sample BRDFs)"
        )
    stored, created = service.train_estimator(store, cache, rigs, settings, rig_id, job)
    estimator = service.cached_estimator(cache, stored).estimator
    return OrjsonResponse(
        service.estimator_out(stored, estimator),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/estimators/{stored.id}"},
    )


@rig_estimators_router.get(
    "/rigs/{rig_id}/estimators",
    operation_id="listEstimators",
    summary="List a rig's estimators",
    response_model=EstimatorPage,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[ReadAuth],
)
def list_estimators(rig_id: RigId, store: StoreDep, page: PageDep) -> Response:
    """One page of the rig's estimators, oldest first, and their total."""
    items, total = service.list_estimators(store, rig_id, page.limit, page.offset)
    return OrjsonResponse(
        EstimatorPage(
            items=[service.estimator_out(item) for item in items],
            total=total,
            limit=page.limit,
            offset=page.offset,
        )
    )


@estimator_router.get(
    "/estimators/{estimator_id}",
    operation_id="getEstimator",
    summary="Read an estimator",
    response_model=EstimatorOut,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[ReadAuth],
)
def get_estimator(estimator_id: EstimatorId, store: StoreDep, cache: CacheDep) -> Response:
    """The estimator with its predicted error and training summary."""
    stored, estimator = service.get_estimator(store, cache, estimator_id)
    return OrjsonResponse(service.estimator_out(stored, estimator))


@estimator_router.delete(
    "/estimators/{estimator_id}",
    operation_id="deleteEstimator",
    summary="Delete an estimator",
    status_code=204,
    response_class=Response,
    responses=problem_responses(_PROBLEMS, 401, 404, 422),
    dependencies=[WriteAuth],
)
def delete_estimator(estimator_id: EstimatorId, store: StoreDep, cache: CacheDep) -> Response:
    """Delete the estimator."""
    service.delete_estimator(store, cache, estimator_id)
    return Response(status_code=204)


@estimator_router.get(
    "/estimators/{estimator_id}/matrix",
    operation_id="getEstimatorMatrix",
    summary="The estimator matrix W",
    response_model=EstimatorMatrixOut,
    responses={
        200: {"description": "W as JSON or (n, m) float64 .npy.", "content": NPY_CONTENT},
        304: {"description": "Not modified (If-None-Match names the ETag)."},
        **problem_responses(_PROBLEMS, 401, 404, 406, 409, 422),
    },
    dependencies=[ReadAuth],
)
def get_estimator_matrix(
    estimator_id: EstimatorId, request: Request, store: StoreDep, cache: CacheDep
) -> Response:
    """W (n x m) and b as JSON, or W as ``.npy`` with ``Accept: application/x-npy``.

    W never changes for an estimator id: the ``ETag`` answers ``If-None-Match`` with 304.
    """
    media = negotiate(request)
    estimator = service.load_estimator(store, cache, estimator_id).estimator
    body = service.matrix_out(estimator_id, estimator)

    def build() -> Response:
        if media == NPY_MEDIA_TYPE:
            return npy_response(body.W)
        return OrjsonResponse(body)

    return immutable_response(request, estimator_id, media, build)


def _json_pixels(body: bytes) -> np.ndarray:
    """``{"pixels": [[...], ...]}`` -> (P, m) float64 (no strings, no booleans)."""
    document = load_json(body, 'an object {"pixels": [[v_1, ..., v_m], ...]}')
    if isinstance(document, dict) and set(document) == {"pixels"}:
        return numeric_matrix(document["pixels"], "pixels", "pixel vectors")
    # not the expected members: the schema says what is missing or extra (422)
    request = parse_json(body, EstimateRequest)
    return numeric_matrix(request.pixels, "pixels", "pixel vectors")


@estimator_router.post(
    "/estimators/{estimator_id}/estimate",
    operation_id="estimate",
    summary="Estimate BRDFs from pixel vectors",
    response_model=EstimateOut,
    responses={
        200: {"description": "BRDFs; .npy holds brdf (P, n).", "content": NPY_CONTENT},
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=[ReadAuth],
    openapi_extra=body_openapi(EstimateRequest, ESTIMATE_NPY_DESCRIPTION),
)
def estimate(
    estimator_id: EstimatorId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    saturation: Annotated[
        float | None,
        Query(gt=0.0, description="model_fit only: flag pixels with a value at or above it."),
    ] = None,
) -> Response:
    """BRDFs on the estimator's grid for every pixel vector.

    JSON ``{"pixels": [[v_1 .. v_m], ...]}`` gives ``{"estimator_id", "angles_deg",
    "brdf"}``; an ``.npy`` body (P, m) float32/float64 is read as is, and with
    ``Accept: application/x-npy`` the BRDFs come back as ``.npy`` (P, n), float32 for
    float32 input. model_fit estimators add ``parameters``, ``residual`` and
    ``converged`` to the JSON response (the ``.npy`` response holds the BRDFs).
    """
    accept = negotiate(request)
    media = request_media_type(request)
    if media == NPY_MEDIA_TYPE:
        pixels = parse_npy(body, "pixel vectors (P, m)")
        if pixels.ndim not in (1, 2) or pixels.shape[0] == 0:
            raise Unprocessable(
                f"the .npy pixels have shape {pixels.shape}; expected (P, m) with P >= 1, or (m,)"
            )
    elif is_json_media_type(media):
        pixels = _json_pixels(body)
    else:
        raise UnsupportedMediaType(
            f"the request has Content-Type {media!r}; this endpoint reads application/json "
            f'({{"pixels": [[...]]}}) or {NPY_MEDIA_TYPE} (P, m)'
        )
    estimator = service.load_estimator(store, cache, estimator_id).estimator
    result = service.estimate(estimator_id, estimator, pixels, settings, saturation)
    metrics.count_pixels(estimator.method, 1 if pixels.ndim == 1 else int(pixels.shape[0]))
    if accept == NPY_MEDIA_TYPE:
        return npy_response(result.brdf)
    return OrjsonResponse(result)
