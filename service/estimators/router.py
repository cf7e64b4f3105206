"""Endpoints of estimators: train, list, read, delete, matrix, estimate (docs/http.md).

Offers two routers (mounted under ``/v1``):

``rig_estimators_router``:

- ``POST /rigs/{rig_id}/estimators`` (trainEstimator): 201 + ``Location`` for a new
  estimator, 200 for a stored one. The body is JSON (`TrainRequest`); for compatibility
  it may also be the sample BRDFs as ``application/x-npy`` with the query parameters of
  trainEstimatorNpy (not in the document: they apply to .npy bodies only).
- ``POST /rigs/{rig_id}/estimators.npy`` (trainEstimatorNpy): the sample BRDFs as
  ``application/x-npy`` (N, n) with ``?method=`` and optionally ``?noise_relative=`` or
  ``?noise_sigma=``.
- ``GET /rigs/{rig_id}/estimators`` (listEstimators): pages with ``total``.

``estimator_router``:

- ``GET /estimators/{estimator_id}`` (getEstimator): with the predicted error
  (``error_std`` per angle, ``predicted_rmse``) and the training summary.
- ``DELETE /estimators/{estimator_id}`` (deleteEstimator): 204.
- ``GET /estimators/{estimator_id}/matrix`` (getEstimatorMatrix): W as JSON or ``.npy``;
  ``GET /estimators/{estimator_id}/matrix.npy`` (getEstimatorMatrixNpy): always ``.npy``.
- ``POST /estimators/{estimator_id}/estimate`` (estimate): pixels as JSON
  ``{"pixels": [[...]]}`` or ``.npy`` (P, m); BRDFs back as JSON or ``.npy`` (P, n) by
  ``Accept``. model_fit estimators add ``parameters``, ``residual`` and ``converged`` (JSON).
  ``POST /estimators/{estimator_id}/estimate.npy`` (estimateNpy): ``.npy`` both ways;
  ``POST /estimators/{estimator_id}/estimate.npz`` (estimateNpz): every array as ``.npz``.

The ``.npy`` paths are the binary forms of the negotiated operations, as separate
operations so that a client generated from the OpenAPI document types both forms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, Query, Request
from starlette.responses import Response

from brdf_client.wire import JSON_MEDIA_TYPE, NPY_MEDIA_TYPE, NPZ_MEDIA_TYPE
from models.noise import NoiseModel
from service.arrays import (
    OrjsonResponse,
    body_openapi,
    immutable_response,
    is_json_media_type,
    load_json,
    negotiate,
    npy_response,
    npz_chunks,
    numeric_matrix,
    parse_json,
    parse_npy,
    read_body,
    request_media_type,
    written_as_float32,
)
from service.deps import (
    CacheDep,
    ConditionalGet,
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
from service.direct_route import estimate_route
from service.errors import Unprocessable, UnsupportedMediaType, problem_responses
from service.estimators import service
from service.estimators.fields import FIELD_INCLUDES, estimate_field
from service.estimators.schemas import (
    ESTIMATE_NPY_DESCRIPTION,
    TRAIN_NPY_DESCRIPTION,
    EstimateOut,
    EstimateRequest,
    EstimatorMatrixOut,
    EstimatorOut,
    EstimatorPage,
    LinearMethod,
    TrainRequest,
)
from service.families import ESTIMATE, TRAIN
from service.openapi_parts import binary_content, header_refs
from service.rigs.service import load_rig
from service.schemas import MAX_NOISE, MAX_RELATIVE_NOISE, NoiseSpec

__all__ = ["estimator_router", "rig_estimators_router"]

rig_estimators_router = APIRouter(tags=["estimators"])
estimator_router = APIRouter(tags=["estimators"])

Body = Annotated[bytes, Depends(read_body)]
ChannelQuery = Annotated[
    int | None,
    Query(
        ge=0,
        le=15,
        description=(
            "Hemisphere rigs whose lights have per-channel intensities ([r, g, b]): the "
            "colour channel of the pixel values (0-based); each value is divided by its "
            "light's gain of that channel before estimating. Refused on other rigs."
        ),
    ),
]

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


_W_NPY = "W, shape (n, m), float64, as an .npy file (numpy.load reads it)."
_BRDF_NPY = (
    "The estimated BRDFs (hemisphere rigs: reflectance fields), shape (P, n) ((n,) for one "
    "pixel vector given as (m,)), float32 for float32 pixels, else float64, as an .npy file."
)
_ESTIMATE_NPZ = (
    "Every array of the estimate as one .npz: brdf (P, n) and angles_deg (hemisphere rigs: "
    "field (P, n), normals (P, 3), albedo, kd, ks, gloss (P,)), with weights (P, K) and "
    "error_std (P, n) for wiener_mixture, residual, converged and parameter_NAME (P,) for "
    "model_fit."
)
_IMMUTABLE = header_refs("ETag", "Vary")
_NOT_MODIFIED = {
    304: {"description": "Not modified: If-None-Match names the ETag.", "headers": _IMMUTABLE}
}
_STORED = {
    201: {"description": "Trained: the new estimator.", "headers": header_refs("Location")},
    200: {
        "description": "Already stored: the stored estimator.",
        "model": EstimatorOut,
        "headers": header_refs("Location"),
    },
}
_NPY_BODY = "For an .npy body"

# The query parameters of an .npy training body (hidden on trainEstimator, whose documented
# body is JSON; declared on trainEstimatorNpy).


def _method_query(include: bool) -> Any:
    return Query(
        description=(
            "The training method of the .npy sample BRDFs (a linear method; model_fit takes "
            "a JSON parameter grid)."
        ),
        include_in_schema=include,
    )


def _relative_query(include: bool) -> Any:
    return Query(
        ge=0.0,
        le=MAX_RELATIVE_NOISE,
        description="Relative camera noise r (give at most one of noise_relative, noise_sigma).",
        include_in_schema=include,
    )


def _sigma_query(include: bool) -> Any:
    return Query(
        ge=0.0,
        le=MAX_NOISE,
        description="Absolute camera noise sigma (at most one of noise_relative, noise_sigma).",
        include_in_schema=include,
    )


def _npy_noise(relative: float | None, sigma: float | None) -> NoiseModel:
    if relative is not None and sigma is not None:
        raise Unprocessable("give at most one of noise_relative and noise_sigma")
    return NoiseSpec(relative=relative, sigma=sigma).to_noise()


def _agree(
    train: TrainRequest, method: str | None, relative: float | None, sigma: float | None
) -> TrainRequest:
    """A JSON body with the query parameters too: they must say what the body says.

    A query noise fills a body that has none; a query that contradicts the body is a 422.
    """
    if method is not None and method != train.method:
        raise Unprocessable(
            f"the query says method={method} but the body says {train.method!r}; give the "
            "method once (a JSON body carries it itself)"
        )
    query_noise = _npy_noise(relative, sigma).to_spec()
    if query_noise is None:
        return train
    body_noise = train.noise.to_noise().to_spec() if train.noise is not None else None
    if body_noise is None:
        return train.model_copy(update={"noise": NoiseSpec(**query_noise)})
    if body_noise != query_noise:
        raise Unprocessable(
            f"the query's noise {query_noise} differs from the body's {body_noise}; give the "
            "noise once (a JSON body carries it itself)"
        )
    return train


@rig_estimators_router.post(
    "/rigs/{rig_id}/estimators",
    operation_id="trainEstimator",
    summary="Train an estimator",
    status_code=201,
    response_model=EstimatorOut,
    responses={**_STORED, **problem_responses(_PROBLEMS, 400, 401, 404, 413, 415, 422)},
    dependencies=TRAIN,
    openapi_extra=body_openapi(TrainRequest),
)
def train_estimator(
    rig_id: RigId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    method: Annotated[str | None, _method_query(False)] = None,
    noise_relative: Annotated[float | None, _relative_query(False)] = None,
    noise_sigma: Annotated[float | None, _sigma_query(False)] = None,
) -> Response:
    """Train an estimator for the rig; its id is the hash of the rig id and the request.

    The body: ``{"method": "wiener", "samples": {...}, "noise": {...}}`` (see
    `TrainRequest`; ``model_fit`` adds ``"model": "ward"``). Sample BRDFs too large for
    JSON go as ``.npy`` to trainEstimatorNpy (``POST /v1/rigs/{id}/estimators.npy``; this
    path also still reads them, with the same query parameters). The same request again
    returns the stored estimator with 200.
    """
    media = request_media_type(request)
    if media == NPY_MEDIA_TYPE:
        job = service.job_from_npy(
            parse_npy(body, "sample BRDFs (N, n)"),
            method,
            _npy_noise(noise_relative, noise_sigma),
        )
    elif is_json_media_type(media):
        train = _agree(parse_json(body, TrainRequest), method, noise_relative, noise_sigma)
        job = service.job_from_json(train)
    else:
        raise UnsupportedMediaType(
            f"the request has Content-Type {media!r}; this endpoint reads application/json "
            f"(a TrainRequest) or {NPY_MEDIA_TYPE} (sample BRDFs, better sent to POST "
            f"{request.url.path}.npy)"
        )
    return _train(store, cache, rigs, settings, rig_id, job)


@rig_estimators_router.post(
    "/rigs/{rig_id}/estimators.npy",
    operation_id="trainEstimatorNpy",
    summary="Train an estimator from .npy sample BRDFs",
    status_code=201,
    response_model=EstimatorOut,
    responses={**_STORED, **problem_responses(_PROBLEMS, 400, 401, 404, 413, 415, 422)},
    dependencies=TRAIN,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": binary_content(NPY_MEDIA_TYPE, description=TRAIN_NPY_DESCRIPTION),
        }
    },
)
def train_estimator_npy(
    rig_id: RigId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    method: Annotated[LinearMethod, _method_query(True)],
    noise_relative: Annotated[float | None, _relative_query(True)] = None,
    noise_sigma: Annotated[float | None, _sigma_query(True)] = None,
) -> Response:
    """Train a linear estimator from sample BRDFs sent as ``.npy`` (N, n) on the rig's grid.

    E.g. ``POST /v1/rigs/{id}/estimators.npy?method=wiener&noise_relative=0.02`` with
    ``Content-Type: application/x-npy``. The estimator is the one the JSON request
    ``{"method": ..., "samples": {"brdfs": ...}, "noise": ...}`` trains (the same id).
    """
    media = request_media_type(request)
    if media != NPY_MEDIA_TYPE:
        raise UnsupportedMediaType(
            f"the request has Content-Type {media!r}; this endpoint reads {NPY_MEDIA_TYPE} "
            "(sample BRDFs (N, n)); a JSON TrainRequest goes to POST /v1/rigs/{rig_id}/estimators",
            accepted=[NPY_MEDIA_TYPE],
        )
    job = service.job_from_npy(
        parse_npy(body, "sample BRDFs (N, n)"), method, _npy_noise(noise_relative, noise_sigma)
    )
    return _train(store, cache, rigs, settings, rig_id, job)


def _train(
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    rig_id: str,
    job: Any,
) -> Response:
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
        200: {
            "description": "W and b as JSON, or W as (n, m) float64 .npy (getEstimatorMatrixNpy).",
            "content": binary_content(NPY_MEDIA_TYPE, description=_W_NPY),
            "headers": _IMMUTABLE,
        },
        **_NOT_MODIFIED,
        **problem_responses(_PROBLEMS, 401, 404, 406, 409, 422),
    },
    dependencies=[ReadAuth, ConditionalGet],
)
def get_estimator_matrix(
    estimator_id: EstimatorId, request: Request, store: StoreDep, cache: CacheDep
) -> Response:
    """W (n x m) and b as JSON, or W as ``.npy`` with ``Accept: application/x-npy``.

    W never changes for an estimator id: the ``ETag`` answers ``If-None-Match`` with 304.
    """
    return _estimator_matrix(estimator_id, request, store, cache, negotiate(request))


@estimator_router.get(
    "/estimators/{estimator_id}/matrix.npy",
    operation_id="getEstimatorMatrixNpy",
    summary="The estimator matrix W as .npy",
    response_class=Response,
    responses={
        200: {
            "description": "W as an (n, m) float64 .npy file.",
            "content": binary_content(NPY_MEDIA_TYPE, description=_W_NPY),
            "headers": _IMMUTABLE,
        },
        **_NOT_MODIFIED,
        **problem_responses(_PROBLEMS, 401, 404, 406, 409, 422),
    },
    dependencies=[ReadAuth, ConditionalGet],
)
def get_estimator_matrix_npy(
    estimator_id: EstimatorId, request: Request, store: StoreDep, cache: CacheDep
) -> Response:
    """W (n x m) as ``.npy``, whatever ``Accept`` prefers (406 if it excludes .npy)."""
    media = negotiate(request, (NPY_MEDIA_TYPE,))
    return _estimator_matrix(estimator_id, request, store, cache, media)


def _estimator_matrix(
    estimator_id: str, request: Request, store: StoreDep, cache: CacheDep, media: str
) -> Response:
    estimator = service.load_estimator(store, cache, estimator_id).estimator
    body = service.matrix_out(estimator_id, estimator)

    def build() -> Response:
        if media == NPY_MEDIA_TYPE:
            return npy_response(body.W)
        return OrjsonResponse(body)

    return immutable_response(request, estimator_id, media, build)


def _json_pixels(body: bytes) -> np.ndarray:
    """``{"pixels": [[...], ...]}`` -> (P, m) float64, or float32 when written as float32.

    No strings, no booleans. Numbers that are all float32 in shortest form
    (`service.arrays.written_as_float32`) are read as float32, so the answer is float32
    numbers, as for a float32 ``.npy`` body.
    """
    document = load_json(body, 'an object {"pixels": [[v_1, ..., v_m], ...]}')
    if isinstance(document, dict) and set(document) == {"pixels"}:
        pixels = numeric_matrix(document["pixels"], "pixels", "pixel vectors")
    else:
        # not the expected members: the schema says what is missing or extra (422)
        request = parse_json(body, EstimateRequest)
        pixels = numeric_matrix(request.pixels, "pixels", "pixel vectors")
    return pixels.astype(np.float32) if written_as_float32(pixels) else pixels


@estimate_route(
    estimator_router,
    "/estimators/{estimator_id}/estimate",
    operation_id="estimate",
    summary="Estimate BRDFs from pixel vectors",
    response_model=EstimateOut,
    responses={
        200: {
            "description": (
                "BRDFs; .npy holds brdf (P, n) (see estimateNpy); .npz holds brdf and, for "
                "wiener_mixture, weights (P, K) and error_std (P, n) (model_fit: its "
                "parameters, residual and converged)."
            ),
            "content": {
                **binary_content(NPY_MEDIA_TYPE, description=_BRDF_NPY),
                **binary_content(NPZ_MEDIA_TYPE, description=_ESTIMATE_NPZ),
            },
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=ESTIMATE,
    openapi_extra=body_openapi(EstimateRequest, ESTIMATE_NPY_DESCRIPTION),
)
def estimate(
    estimator_id: EstimatorId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    saturation: Annotated[
        float | None,
        Query(gt=0.0, description="model_fit only: flag pixels with a value at or above it."),
    ] = None,
    include: Annotated[
        str | None,
        Query(
            max_length=64,
            pattern=r"^[a-z_]+(,[a-z_]+)*$",
            description=(
                "Comma-separated extras of the JSON response: for wiener_mixture weights "
                "(posterior weights P x K, with the components' labels) and/or error_std "
                "(posterior error std P x n); on hemisphere rigs kd, ks and/or gloss (the "
                "isotropic Ward maps). An application/x-npz response holds them all."
            ),
        ),
    ] = None,
    channel: ChannelQuery = None,
) -> Response:
    """BRDFs on the estimator's grid for every pixel vector.

    JSON ``{"pixels": [[v_1 .. v_m], ...]}`` gives ``{"estimator_id", "angles_deg",
    "brdf"}`` (float32 numbers, in shortest form, when every pixel value is a float32
    written in shortest form, as NumPy and orjson write float32; else float64); an
    ``.npy`` body (P, m) float32/float64 is read as is, and with ``Accept:
    application/x-npy`` the BRDFs come back as ``.npy`` (P, n), float32 for float32
    input. model_fit estimators add ``parameters``, ``residual`` and
    ``converged`` to the JSON response (the ``.npy`` response holds the BRDFs).
    wiener_mixture estimators add ``weights`` and ``error_std`` with ``?include=``;
    ``Accept: application/x-npz`` gives every array of the answer (for a mixture:
    ``brdf``, ``weights``, ``error_std``; for model_fit also its parameters, ``residual``
    and ``converged``) as one ``.npz``.
    """
    accept = negotiate(request, (JSON_MEDIA_TYPE, NPY_MEDIA_TYPE, NPZ_MEDIA_TYPE))
    pixels = _pixels(request, body)
    where = _Where(store, cache, rigs, settings, metrics)
    return _estimate(estimator_id, pixels, accept, where, saturation, include, channel)


@estimate_route(
    estimator_router,
    "/estimators/{estimator_id}/estimate.npz",
    operation_id="estimateNpz",
    summary="Estimate BRDFs, every array of the answer as one .npz",
    response_class=Response,
    responses={
        200: {
            "description": "Every array of the estimate as one .npz (numpy.load reads it).",
            "content": binary_content(NPZ_MEDIA_TYPE, description=_ESTIMATE_NPZ),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=ESTIMATE,
    openapi_extra=body_openapi(EstimateRequest, ESTIMATE_NPY_DESCRIPTION),
)
def estimate_npz(
    estimator_id: EstimatorId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    saturation: Annotated[
        float | None,
        Query(gt=0.0, description="model_fit only: flag pixels with a value at or above it."),
    ] = None,
    channel: ChannelQuery = None,
) -> Response:
    """The answer of estimate with ``Accept: application/x-npz``, whatever ``Accept`` says.

    Pixels as JSON or ``.npy``; the ``.npz`` holds ``brdf`` and ``angles_deg``, for
    wiener_mixture also ``weights`` and ``error_std``, for model_fit its parameters,
    ``residual`` and ``converged``.
    """
    accept = negotiate(request, (NPZ_MEDIA_TYPE,))
    pixels = _pixels(request, body)
    where = _Where(store, cache, rigs, settings, metrics)
    return _estimate(estimator_id, pixels, accept, where, saturation, channel=channel)


def _pixels(request: Request, body: bytes) -> np.ndarray:
    """The pixel vectors of a JSON or ``.npy`` body (415 for any other)."""
    media = request_media_type(request)
    if media == NPY_MEDIA_TYPE:
        return _npy_pixels(body)
    if is_json_media_type(media):
        return _json_pixels(body)
    raise UnsupportedMediaType(
        f"the request has Content-Type {media!r}; this endpoint reads application/json "
        f'({{"pixels": [[...]]}}) or {NPY_MEDIA_TYPE} (P, m)'
    )


@estimate_route(
    estimator_router,
    "/estimators/{estimator_id}/estimate.npy",
    operation_id="estimateNpy",
    summary="Estimate BRDFs from .npy pixel vectors, as .npy",
    response_class=Response,
    responses={
        200: {
            "description": "The BRDFs as an .npy file (P, n).",
            "content": binary_content(NPY_MEDIA_TYPE, description=_BRDF_NPY),
        },
        **problem_responses(_PROBLEMS, 400, 401, 404, 406, 413, 415, 422),
    },
    dependencies=ESTIMATE,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": binary_content(NPY_MEDIA_TYPE, description=ESTIMATE_NPY_DESCRIPTION),
        }
    },
)
def estimate_npy(
    estimator_id: EstimatorId,
    request: Request,
    body: Body,
    store: StoreDep,
    cache: CacheDep,
    rigs: RigsDep,
    settings: SettingsDep,
    metrics: MetricsDep,
    saturation: Annotated[
        float | None,
        Query(gt=0.0, description="model_fit only: flag pixels with a value at or above it."),
    ] = None,
    channel: ChannelQuery = None,
) -> Response:
    """BRDFs (P, n) as ``.npy`` for pixel vectors (P, m) sent as ``.npy``.

    The batch form of estimate: float32 pixels give float32 BRDFs. model_fit estimators
    answer their BRDFs only (their parameters come from estimate's JSON answer).
    """
    accept = negotiate(request, (NPY_MEDIA_TYPE,))
    media = request_media_type(request)
    if media != NPY_MEDIA_TYPE:
        raise UnsupportedMediaType(
            f"the request has Content-Type {media!r}; this endpoint reads {NPY_MEDIA_TYPE} "
            "(pixel vectors (P, m)); JSON pixels go to POST "
            "/v1/estimators/{estimator_id}/estimate",
            accepted=[NPY_MEDIA_TYPE],
        )
    pixels = _npy_pixels(body)
    where = _Where(store, cache, rigs, settings, metrics)
    return _estimate(estimator_id, pixels, accept, where, saturation, channel=channel)


def _npy_pixels(body: bytes) -> np.ndarray:
    pixels = parse_npy(body, "pixel vectors (P, m)")
    if pixels.ndim not in (1, 2) or pixels.shape[0] == 0:
        raise Unprocessable(
            f"the .npy pixels have shape {pixels.shape}; expected (P, m) with P >= 1, or (m,)"
        )
    return pixels


@dataclass(frozen=True)
class _Where:
    """The dependencies every estimate route passes on."""

    store: Any
    cache: Any
    rigs: Any
    settings: Any
    metrics: Any


def _estimate(
    estimator_id: str,
    pixels: np.ndarray,
    accept: str,
    where: _Where,
    saturation: float | None,
    include: str | None = None,
    channel: int | None = None,
) -> Response:
    loaded = service.load_estimator(where.store, where.cache, estimator_id)
    estimator = loaded.estimator
    includes = frozenset(include.split(",")) if include else frozenset()
    offered = frozenset(service.INCLUDES) & frozenset(estimator.outputs)
    if loaded.hemisphere:
        offered |= frozenset(FIELD_INCLUDES)
    if accept == NPZ_MEDIA_TYPE and offered:  # an .npz carries every extra offered
        includes = offered
    json_answer = accept not in (NPY_MEDIA_TYPE, NPZ_MEDIA_TYPE)
    if loaded.hemisphere:
        rig = load_rig(where.store, where.rigs, loaded.rig_id)
        result = estimate_field(estimator_id, estimator, rig, pixels, where.settings, includes,
                                channel=channel, json_answer=json_answer,
                                field_only=accept == NPY_MEDIA_TYPE,
                                saturation=saturation)  # fmt: skip
    else:
        if channel is not None:
            raise Unprocessable(
                "channel applies to hemisphere rigs whose lights have per-channel intensities"
            )
        result = service.estimate(
            estimator_id,
            estimator,
            pixels,
            where.settings,
            saturation,
            includes,
            json_answer=json_answer,
        )
    where.metrics.count_pixels(estimator.method, 1 if pixels.ndim == 1 else int(pixels.shape[0]))
    if accept == NPY_MEDIA_TYPE:
        return npy_response(result.field if loaded.hemisphere else result.brdf)
    if accept == NPZ_MEDIA_TYPE:
        return Response(b"".join(npz_chunks(service.estimate_arrays(result))),
                        media_type=NPZ_MEDIA_TYPE)  # fmt: skip
    return OrjsonResponse(result)
