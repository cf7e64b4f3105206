"""The service's error hierarchy and its one renderer: RFC 9457 ``application/problem+json``.

Endpoints raise a `ProblemError` subclass (never a bare ``HTTPException``); the handlers
installed by `install_error_handlers` turn it, request validation errors, the domain
errors of `models` and the storage errors into one envelope::

    {"type": "https://brdf.example/problems/rig-not-found", "title": "Rig not found",
     "status": 404, "detail": "no rig with id 'ab12...' is stored", "instance": "/v1/...",
     "request_id": "..."}

Offers:

- `ProblemError`: base class (``status``, ``type``, ``title``, ``detail``, extra members).
- `BadRequest` (400), `Unauthorized` (401, with ``WWW-Authenticate``), `NotFound` (404),
  `RigNotFound`, `EstimatorNotFound`, `ObjectNotFound`, `NotAcceptable` (406), `Conflict` (409),
  `PayloadTooLarge` (413, names the limit), `UnsupportedMediaType` (415),
  `Unprocessable` (422), `ValidationFailed` (422), `ServiceUnavailable` (503),
  `InternalError` (500).
- `Problem`, `ValidationIssue`: the body of every error answer as a schema (the
  ``Problem`` component that every error response of the OpenAPI document references).
- `render_problem(error, scope)`: the one rendering of a `ProblemError`, used by the
  handlers here and by the middleware (`service.limits`, `service.observability`).
- `problem_response(...)`: the response of a problem from its members.
- `problem_responses({status: description}, *statuses)`: the OpenAPI ``responses`` of an
  endpoint's problems (each ``application/problem+json`` with ``$ref Problem``, and the
  headers of the status: ``WWW-Authenticate`` on 401, ``Retry-After`` on 503).
- `install_error_handlers(app)`: register the handlers on a FastAPI app.

Mapping of errors that are not `ProblemError`:

- `fastapi.exceptions.RequestValidationError` -> 422, ``detail`` lists each field location
  and message, ``errors`` holds them as a list.
- `models.errors.BRDFModelError` -> 422 with its message (``IllConditionedError`` adds
  ``condition_number``).
- `MemoryError` (an allocation that failed inside the limits) -> 503 with ``Retry-After``.
- `service.storage.NotFoundError` -> 404, `HasEstimatorsError` and `HasObjectsError` -> 409,
  `StorageUnavailableError` -> 503, `IntegrityError` and any other `StorageError` -> 500
  (the server's fault: logged with traceback).
- Starlette's HTTP exceptions (unknown path 404, wrong method 405) -> same envelope.
- Anything else is a 500, logged with its traceback by `service.observability`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import orjson
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.routing import iter_route_contexts
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response
from starlette.routing import compile_path

from models.errors import BRDFModelError, IllConditionedError
from service.openapi_parts import (
    PROBLEM_MEDIA_TYPE,
    problem_response_object,
    register_openapi_schema,
)
from service.schemas import TAG_PREFIX
from service.storage.base import (
    HasEstimatorsError,
    HasObjectsError,
    NotFoundError,
    StorageError,
    StorageUnavailableError,
)

__all__ = [
    "PROBLEM_BASE",
    "PROBLEM_MEDIA_TYPE",
    "BadRequest",
    "Conflict",
    "EstimatorNotFound",
    "InternalError",
    "NotAcceptable",
    "NotFound",
    "ObjectNotFound",
    "PayloadTooLarge",
    "Problem",
    "ProblemError",
    "RequestTimeout",
    "RigNotFound",
    "ServiceUnavailable",
    "Unauthorized",
    "Unprocessable",
    "UnsupportedMediaType",
    "ValidationFailed",
    "ValidationIssue",
    "install_error_handlers",
    "problem_response",
    "problem_responses",
    "render_problem",
]

logger = logging.getLogger("service.errors")

#: Base URI of the problem ``type`` members; each problem appends its slug.
PROBLEM_BASE = "https://brdf.example/problems/"

# Members of the envelope that subclasses may not overwrite with extras.
_RESERVED = frozenset({"type", "title", "status", "detail", "instance"})


class ValidationIssue(BaseModel):
    """One way in which a request does not match its schema."""

    loc: list[str | int] = Field(
        description=(
            'Where: the JSON path of the member, e.g. ["body", "illuminations", 0, "x_cm"] '
            '(or ["query", "limit"]).'
        ),
        max_length=100,
    )
    msg: str = Field(description="What is wrong there and what was expected.")
    type: str = Field(description="Machine-readable kind of the error (pydantic's type).")


@register_openapi_schema
class Problem(BaseModel):
    """An error answer (RFC 9457 ``application/problem+json``) with this service's members.

    The five RFC members are always present except ``instance``; the others appear where
    they apply. Members not listed here may be added (``additionalProperties``).
    """

    model_config = ConfigDict(extra="allow")

    type: str = Field(
        description=(
            "URI of the problem kind, https://brdf.example/problems/<slug> (e.g. "
            "rig-not-found, validation-error, payload-too-large)."
        ),
        json_schema_extra={"format": "uri"},
    )
    title: str = Field(description="Short, fixed summary of the problem kind.")
    status: int = Field(ge=100, le=599, description="The HTTP status code of the answer.")
    detail: str = Field(description="What was wrong and what was expected, for a person.")
    instance: str | None = Field(default=None, description="The path of the request.")
    request_id: str | None = Field(
        default=None, description="The request's id (also the X-Request-ID header)."
    )
    errors: list[ValidationIssue] | None = Field(
        default=None, description="Validation failures (422 validation-error): each issue."
    )
    error: str | None = Field(
        default=None,
        description=(
            "Class of the domain error of the numerical core behind a 422 (e.g. "
            "IllConditionedError, ShapeError)."
        ),
    )
    condition_number: float | None = Field(
        default=None,
        description="For IllConditionedError: the condition number that was too large.",
    )
    limit: int | None = Field(
        default=None, description="For a limit that was exceeded (413, or limit in 422)."
    )
    setting: str | None = Field(
        default=None, description="For a 413: the setting that configures the limit."
    )
    accepted: list[str] | None = Field(
        default=None, description="For a 415: the media types or formats that are accepted."
    )
    rig_id: str | None = Field(default=None, description="The rig the problem is about.")
    estimator_id: str | None = Field(
        default=None, description="The estimator the problem is about."
    )
    estimator_count: int | None = Field(
        default=None, description="For a 409 on deleting a rig: its number of estimators."
    )
    kind: str | None = Field(default=None, description="For a 404: the kind of object missing.")
    id: str | None = Field(default=None, description="For a 404: the id that was not found.")


class ProblemError(Exception):
    """An error the service reports to its client as an RFC 9457 problem.

    Parameters
    ----------
    detail : str
        What was wrong and what was expected, for a human reader.
    headers : mapping, optional
        Extra response headers.
    **extensions
        Extra JSON members of the problem (must be JSON-able, e.g. ``limit=1000``).

    Attributes
    ----------
    status : int
        HTTP status code (class attribute).
    slug : str
        Last part of the problem ``type`` URI (class attribute).
    title : str
        Short, fixed summary of the problem kind (class attribute).
    """

    status: ClassVar[int] = 500
    slug: ClassVar[str] = "internal-error"
    title: ClassVar[str] = "Internal server error"

    def __init__(
        self, detail: str, *, headers: Mapping[str, str] | None = None, **extensions: Any
    ) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = dict(headers or {})
        clash = _RESERVED.intersection(extensions)
        if clash:
            raise TypeError(f"problem extensions may not use reserved members {sorted(clash)}")
        self.extensions = extensions

    @property
    def type(self) -> str:
        """The problem type URI."""
        return PROBLEM_BASE + self.slug


class BadRequest(ProblemError):  # noqa: N818 - HTTP status names
    """The request could not be read (malformed JSON or .npy, bad header)."""

    status = 400
    slug = "bad-request"
    title = "Bad request"


class Unauthorized(ProblemError):  # noqa: N818 - HTTP status names
    """A missing or wrong API key (adds ``WWW-Authenticate: Bearer``)."""

    status = 401
    slug = "unauthorized"
    title = "Unauthorized"

    def __init__(
        self, detail: str, *, error: str | None = "invalid_token", **extensions: Any
    ) -> None:
        # RFC 6750 section 3: no error code when the request carried no credentials at all
        challenge = 'Bearer realm="brdf"' + (f', error="{error}"' if error else "")
        super().__init__(detail, headers={"WWW-Authenticate": challenge}, **extensions)


class NotFound(ProblemError):  # noqa: N818 - HTTP status names
    """No such resource."""

    status = 404
    slug = "not-found"
    title = "Not found"


class RigNotFound(NotFound):
    """No rig with this id is stored."""

    slug = "rig-not-found"
    title = "Rig not found"

    def __init__(self, rig_id: str) -> None:
        super().__init__(
            f"no rig with id {rig_id!r} is stored; register it with POST /v1/rigs "
            "(GET /v1/rigs lists the stored rigs)",
            rig_id=rig_id,
        )


class EstimatorNotFound(NotFound):
    """No estimator with this id is stored."""

    slug = "estimator-not-found"
    title = "Estimator not found"

    def __init__(self, estimator_id: str) -> None:
        super().__init__(
            f"no estimator with id {estimator_id!r} is stored; train one with "
            "POST /v1/rigs/{rig_id}/estimators",
            estimator_id=estimator_id,
        )


class ObjectNotFound(NotFound):
    """No object with this id is stored."""

    slug = "object-not-found"
    title = "Object not found"

    def __init__(self, object_id: str) -> None:
        super().__init__(
            f"no object with id {object_id!r} is stored; upload one with POST /v1/objects "
            "(GET /v1/objects lists the stored objects)",
            object_id=object_id,
        )


class NotAcceptable(ProblemError):  # noqa: N818 - HTTP status names
    """The ``Accept`` header asks for a representation the endpoint cannot produce."""

    status = 406
    slug = "not-acceptable"
    title = "Not acceptable"


class RequestTimeout(ProblemError):  # noqa: N818 - HTTP status names
    """The request body did not arrive in time (408); the connection is closed after it."""

    status = 408
    slug = "request-timeout"
    title = "Request timeout"

    def __init__(self, detail: str, **extensions: Any) -> None:
        super().__init__(detail, headers={"Connection": "close"}, **extensions)


class Conflict(ProblemError):  # noqa: N818 - HTTP status names
    """The request conflicts with the stored state (e.g. a rig that has estimators)."""

    status = 409
    slug = "conflict"
    title = "Conflict"


class PayloadTooLarge(ProblemError):  # noqa: N818 - HTTP status names
    """A body, a pixel count or a matrix size over a configured limit.

    Parameters
    ----------
    detail : str
        What was too large, its size, and the limit.
    limit : int
        The limit that was exceeded.
    setting : str, optional
        The setting (environment variable) that configures the limit.
    """

    status = 413
    slug = "payload-too-large"
    title = "Payload too large"

    def __init__(self, detail: str, *, limit: int, setting: str | None = None) -> None:
        extensions: dict[str, Any] = {"limit": limit}
        if setting is not None:
            extensions["setting"] = setting
        super().__init__(detail, **extensions)


class UnsupportedMediaType(ProblemError):  # noqa: N818 - HTTP status names
    """The request body's ``Content-Type`` is not one the endpoint reads."""

    status = 415
    slug = "unsupported-media-type"
    title = "Unsupported media type"


class Unprocessable(ProblemError):  # noqa: N818 - HTTP status names
    """A well-formed request whose content is not acceptable (shapes, values, physics)."""

    status = 422
    slug = "unprocessable"
    title = "Unprocessable content"


class ValidationFailed(Unprocessable):
    """The request does not match the schema (rendered from FastAPI's validation errors)."""

    slug = "validation-error"
    title = "Request validation failed"


class InternalError(ProblemError):
    """A fault of the server (never the client's input); logged with its traceback."""

    status = 500
    slug = "internal-error"
    title = "Internal server error"


class ServiceUnavailable(ProblemError):  # noqa: N818 - HTTP status names
    """The store cannot serve requests right now; retry later (``Retry-After`` seconds)."""

    status = 503
    slug = "service-unavailable"
    title = "Service unavailable"

    def __init__(self, detail: str, *, retry_after_s: int = 1, **extensions: Any) -> None:
        super().__init__(detail, headers={"Retry-After": str(retry_after_s)}, **extensions)


# -- rendering ----------------------------------------------------------------------------


def _json_safe(value: Any) -> Any:
    """Replace non-finite floats (not representable in JSON) by None, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def problem_responses(
    descriptions: Mapping[int, str], *statuses: int
) -> dict[int | str, dict[str, Any]]:
    """Return the OpenAPI ``responses`` of an endpoint's problem statuses.

    Parameters
    ----------
    descriptions : mapping of int to str
        What each status means (for a router's endpoints).
    *statuses : int
        The statuses this endpoint answers with (all of ``descriptions`` when none).

    Returns
    -------
    dict
        ``{status: {"description": ..., "content": {"application/problem+json":
        {"schema": {"$ref": "#/components/schemas/Problem"}}}}}``, with the headers of
        401 (``WWW-Authenticate``) and 503 (``Retry-After``).
    """
    return {
        status: problem_response_object(status, descriptions[status])
        for status in statuses or descriptions
    }


def problem_response(
    *,
    status: int,
    title: str,
    detail: str,
    type_: str,
    instance: str | None = None,
    request_id: str | None = None,
    headers: Mapping[str, str] | None = None,
    extensions: Mapping[str, Any] | None = None,
) -> Response:
    """Return the ``application/problem+json`` response of one problem.

    Parameters
    ----------
    status, title, detail, type_ : int, str, str, str
        The RFC 9457 members.
    instance : str, optional
        The request path.
    request_id : str, optional
        The request id (also in the ``X-Request-ID`` header).
    headers : mapping, optional
        Extra headers (e.g. ``WWW-Authenticate``).
    extensions : mapping, optional
        Extra members.

    Returns
    -------
    starlette.responses.Response
    """
    body: dict[str, Any] = {"type": type_, "title": title, "status": status, "detail": detail}
    if instance is not None:
        body["instance"] = instance
    if request_id is not None:
        body["request_id"] = request_id
    for key, value in (extensions or {}).items():
        if key not in _RESERVED:
            body[key] = value
    content = orjson.dumps(_json_safe(body), option=orjson.OPT_SERIALIZE_NUMPY)
    return Response(
        content=content,
        status_code=status,
        media_type=PROBLEM_MEDIA_TYPE,
        headers=dict(headers or {}),
    )


def _request_id(request: Request) -> str | None:
    return getattr(request.state, "request_id", None)


def render_problem(error: ProblemError, scope: Mapping[str, Any]) -> Response:
    """The one rendering of a `ProblemError` (handlers and middleware alike).

    Parameters
    ----------
    error : ProblemError
        The problem.
    scope : mapping
        The ASGI scope of the request (its path is the ``instance``, its state holds the
        request id).

    Returns
    -------
    starlette.responses.Response
    """
    return problem_response(
        status=error.status,
        title=error.title,
        detail=error.detail,
        type_=error.type,
        instance=scope.get("path"),
        request_id=(scope.get("state") or {}).get("request_id"),
        headers=error.headers,
        extensions=error.extensions,
    )


def _render(request: Request, error: ProblemError) -> Response:
    return render_problem(error, request.scope)


def _location(loc: Sequence[Any]) -> str:
    """``("body", "illuminations", 0, "x_cm")`` -> ``body.illuminations[0].x_cm``."""
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + str(part)
    return text or "request"


# errors of a fixed vocabulary: the message lists the accepted values, not the one given
_NAMES_EXPECTED = frozenset({"literal_error", "enum"})
_SHOWN_INPUT_CHARS = 60


def _message(item: Mapping[str, Any]) -> str:
    """The message of one validation error; a wrong name of a vocabulary is quoted in it."""
    message = str(item.get("msg", ""))
    given = item.get("input")
    if item.get("type") in _NAMES_EXPECTED and isinstance(given, str | int | float):
        shown = repr(given)
        if len(shown) > _SHOWN_INPUT_CHARS:
            shown = shown[: _SHOWN_INPUT_CHARS - 3] + "..."
        message += f", got {shown}"
    return message


def _validation_problem(error: RequestValidationError) -> ValidationFailed:
    items = []
    for item in error.errors():
        items.append(
            {
                "loc": [
                    p if isinstance(p, int | str) else str(p)
                    for p in item.get("loc", ())
                    if not (isinstance(p, str) and p.startswith(TAG_PREFIX))
                ],
                "msg": _message(item),
                "type": str(item.get("type", "")),
            }
        )
    shown = "; ".join(f"{_location(i['loc'])}: {i['msg']}" for i in items[:10])
    more = f" (and {len(items) - 10} more)" if len(items) > 10 else ""
    return ValidationFailed(
        f"the request does not match the expected schema: {shown}{more}", errors=items
    )


async def _handle_problem(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ProblemError)
    if exc.status >= 500:
        logger.error("server error: %s", exc.detail, exc_info=exc)
    return _render(request, exc)


def _malformed_json(error: RequestValidationError) -> BadRequest | None:
    """FastAPI reports an undecodable JSON body as a validation error; it is a 400."""
    for item in error.errors():
        loc = tuple(item.get("loc", ()))
        # ("body", position) is the whole body; a form field holding JSON is a field error
        whole_body = len(loc) == 2 and loc[0] == "body" and isinstance(loc[1], int)
        if item.get("type") == "json_invalid" and whole_body:
            reason = (item.get("ctx") or {}).get("error", item.get("msg", ""))
            position = item.get("loc", ("body", "?"))[-1]
            return BadRequest(
                f"the request body is not valid JSON ({reason} at character {position}); "
                "expected a JSON document"
            )
    return None


async def _handle_validation(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    problem: ProblemError = _malformed_json(exc) or _validation_problem(exc)
    return _render(request, problem)


async def _handle_model_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, BRDFModelError)
    extensions: dict[str, Any] = {"error": type(exc).__name__}
    if isinstance(exc, IllConditionedError) and exc.condition_number is not None:
        extensions["condition_number"] = float(exc.condition_number)
    return _render(request, Unprocessable(str(exc), **extensions))


async def _handle_storage_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StorageError)
    if isinstance(exc, NotFoundError):
        problem: ProblemError = NotFound(str(exc), kind=exc.kind, id=exc.id)
    elif isinstance(exc, HasEstimatorsError):
        problem = Conflict(
            f"{exc}: DELETE /v1/rigs/{exc.rig_id}?cascade=true deletes them too",
            rig_id=exc.rig_id,
            estimator_count=exc.count,
        )
    elif isinstance(exc, HasObjectsError):
        problem = Conflict(str(exc), **{f"{exc.kind}_id": exc.id, "object_count": exc.count})
    elif isinstance(exc, StorageUnavailableError):
        logger.warning("storage unavailable: %s", exc)
        problem = ServiceUnavailable(f"the store cannot serve requests right now: {exc}")
    else:
        # IntegrityError and every other storage failure: our fault, never the client's.
        logger.error("storage error: %s", exc, exc_info=exc)
        problem = InternalError(f"the store failed: {exc}")
    return _render(request, problem)


_HTTP_TITLES = {400: "Bad request", 404: "Not found", 405: "Method not allowed"}
_HTTP_SLUGS = {400: "bad-request", 404: "not-found"}


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route of the application serves at this path (for ``Allow``).

    Starlette's 405 names only the methods of the first route whose path matched, but a
    path is often served by several routes (``GET`` and ``POST /v1/rigs``).
    """
    state = request.app.state
    table = getattr(state, "route_methods", None)
    if table is None:
        table = state.route_methods = [
            (compile_path(context.path_format)[0], frozenset(context.methods or ()))
            for context in iter_route_contexts(request.app.routes)
        ]
    path = request.url.path
    return sorted({m for pattern, methods in table if pattern.match(path) for m in methods})


async def _handle_http_exception(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    status = exc.status_code
    headers = getattr(exc, "headers", None)
    if status == 404:
        detail = f"no endpoint at {request.url.path}; the API lives under /v1 (see /docs)"
    elif status == 405:
        allowed = _allowed_methods(request)
        headers = {**(getattr(exc, "headers", None) or {}), "Allow": ", ".join(allowed)}
        detail = (
            f"method {request.method} is not allowed on {request.url.path}; "
            f"allowed: {', '.join(allowed)}"
        )
    elif status == 400:
        # FastAPI's own body parser (e.g. JSON nested too deeply for the decoder)
        detail = (
            f"the request body could not be read ({exc.detail}); expected a well-formed "
            "JSON document (nested at most a few hundred levels)"
        )
    else:
        detail = str(exc.detail)
    return problem_response(
        status=status,
        title=_HTTP_TITLES.get(status, "HTTP error"),
        detail=detail,
        type_=PROBLEM_BASE + _HTTP_SLUGS.get(status, f"http-{status}"),
        instance=request.url.path,
        request_id=_request_id(request),
        headers=headers,
    )


async def _handle_memory_error(request: Request, exc: Exception) -> Response:
    # The request was within the limits but the machine had no memory for it right now
    # (other requests hold it): the server's condition, not the client's input.
    logger.error("out of memory in %s %s", request.method, request.url.path)
    problem = ServiceUnavailable(
        "the server has no memory for this request right now; retry later, or split it "
        "into smaller requests",
        retry_after_s=5,
    )
    return _render(request, problem)


def install_error_handlers(app: FastAPI) -> None:
    """Register the problem+json handlers on ``app``.

    Parameters
    ----------
    app : FastAPI
        The application. Unexpected exceptions are handled by the request middleware of
        `service.observability` (500, logged with traceback).
    """
    app.add_exception_handler(ProblemError, _handle_problem)
    app.add_exception_handler(RequestValidationError, _handle_validation)
    app.add_exception_handler(BRDFModelError, _handle_model_error)
    app.add_exception_handler(StorageError, _handle_storage_error)
    app.add_exception_handler(StarletteHTTPException, _handle_http_exception)
    app.add_exception_handler(MemoryError, _handle_memory_error)
