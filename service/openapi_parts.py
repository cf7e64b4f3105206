"""The parts of the OpenAPI document that FastAPI does not derive from the routes.

Client generators (openapi-python-client, openapi-generator) type only what the document
declares: binary bodies, response headers, problems, security. This module holds those
declarations in one place, and `complete_openapi` adds them to the generated document.

Offers:

- `SECURITY_SCHEME`, `SECURITY_SCHEMES`, `SERVERS`: the bearer scheme (API keys of
  ``BRDF_API_KEYS``) and the relative server (wherever the document was loaded from).
- `LICENSE`: the ``info.license`` of the document.
- `HEADERS`, `header_refs(*names)`: the response headers the service sends, as
  ``components.headers`` and references to them for a response's ``headers``.
- `binary_schema(media_type, description)`, `binary_content(*media_types, description=)`:
  a binary body (``{type: string, format: binary, contentMediaType: ...}``), so
  generators give and take bytes.
- `json_content(model)`: a JSON body or answer by ``$ref`` to a registered model.
- `PROBLEM_MEDIA_TYPE`, `problem_response_object(status, description)`: an error
  response (``application/problem+json``, ``$ref Problem``, the status's headers).
- `register_openapi_schema(model)`, `extra_openapi_schemas()`: models that appear in the
  document although no route declares them as its body (bodies that endpoints parse
  themselves, the `Problem` of every error).
- `COMPONENT_MARK`: marks the schema of a type that is no model (a named enum or union,
  `service.schemas.named_enum`, `kinded_union`); `complete_openapi` makes it a component.
- `complete_openapi(schema, routes, write_auth=)`: add the components, the
  ``security`` of each operation (from its auth dependencies), ``X-Request-ID`` on every
  response, and the ``servers``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from fastapi import routing
from fastapi.dependencies.models import Dependant
from pydantic import BaseModel

__all__ = [
    "COMPONENT_MARK",
    "HEADERS",
    "LICENSE",
    "PROBLEM_MEDIA_TYPE",
    "REF_TEMPLATE",
    "SECURITY_SCHEME",
    "SECURITY_SCHEMES",
    "SERVERS",
    "binary_content",
    "binary_schema",
    "complete_openapi",
    "extra_openapi_schemas",
    "header_refs",
    "json_content",
    "problem_response_object",
    "register_openapi_schema",
]

M = TypeVar("M", bound=BaseModel)

#: Where component schemas live (pydantic's ``ref_template``).
REF_TEMPLATE = "#/components/schemas/{model}"

#: Name of the bearer scheme in ``components.securitySchemes``.
SECURITY_SCHEME = "bearerAuth"
SECURITY_SCHEMES: dict[str, Any] = {
    SECURITY_SCHEME: {
        "type": "http",
        "scheme": "bearer",
        "description": (
            "One of the server's API keys (BRDF_API_KEYS) as 'Authorization: Bearer <key>'. "
            "With keys configured every operation that changes state needs one (the "
            "operations that declare this scheme); with BRDF_AUTH_READS reads and "
            "estimation need one too. Without configured keys nothing is checked."
        ),
    }
}

#: The server a fresh clone starts (``scripts/serve``, ``python -m service``).
#: Relative: /docs ("Try it out") and generated clients talk to the server the document
#: was loaded from, whatever its host, port or proxy prefix (OpenAPI 3.1 section 4.8.5).
SERVERS: list[dict[str, Any]] = [
    {"url": "/", "description": "The server this document was loaded from."},
]

#: The project publishes no open licence (package.json: UNLICENSED); say so in ``info``.
LICENSE: dict[str, Any] = {
    "name": "Proprietary: all rights reserved",
    "identifier": "LicenseRef-Proprietary",
}

_TOKEN = {"type": "string", "maxLength": 200}

#: Every response header the service sends, by name (``components.headers``).
HEADERS: dict[str, dict[str, Any]] = {
    "X-Request-ID": {
        "description": (
            "Id of this request (the client's own X-Request-ID when it is a sane token, else "
            "a new one); also in the access log and as request_id of a problem."
        ),
        "schema": {"type": "string", "maxLength": 128},
    },
    "ETag": {
        "description": (
            "Strong entity tag of this representation; the object is immutable, so send it "
            "back as If-None-Match to get a 304 without a body."
        ),
        "schema": _TOKEN,
    },
    "Vary": {
        "description": "Accept: the representation depends on the Accept header.",
        "schema": _TOKEN,
    },
    "Cache-Control": {
        "description": "How long the answer may be cached (immutable answers: a year).",
        "schema": {"type": "string", "maxLength": 200},
    },
    "Location": {
        "description": "Path of the stored resource (its id is in the body too).",
        "schema": {"type": "string", "maxLength": 300},
    },
    "Retry-After": {
        "description": "Seconds to wait before retrying.",
        "schema": {"type": "integer", "minimum": 0},
    },
    "WWW-Authenticate": {
        "description": "The bearer challenge (RFC 6750), with an error code for a bad key.",
        "schema": _TOKEN,
    },
    "Content-Disposition": {
        "description": 'attachment; filename="...": a file name for the answer.',
        "schema": {"type": "string", "maxLength": 300},
    },
    "X-Parameters": {
        "description": "Names of the fitted parameter maps, comma-separated (format=parameters).",
        "schema": {"type": "string", "maxLength": 1000},
    },
    "X-Components": {
        "description": (
            "wiener_mixture image answers: the labels of the mixture's components, "
            "comma-separated, in the order of the class indices and weights."
        ),
        "schema": {"type": "string", "maxLength": 10000},
    },
    "X-BRDF-Warning": {
        "description": (
            "Present when the estimated BRDFs lie far outside a physical range (a stack "
            "without white frames whose values are raw camera counts); says what to do."
        ),
        "schema": {"type": "string", "maxLength": 1000},
    },
    "X-Targets": {
        "description": "Number of target illuminations in the answer.",
        "schema": {"type": "integer", "minimum": 1},
    },
}


def header_refs(*names: str) -> dict[str, Any]:
    """References to `HEADERS`, for the ``headers`` of a response.

    Parameters
    ----------
    *names : str
        Header names, keys of `HEADERS`.

    Returns
    -------
    dict
        ``{name: {"$ref": "#/components/headers/<name>"}}``.
    """
    unknown = [name for name in names if name not in HEADERS]
    if unknown:
        raise KeyError(f"headers {unknown} are not declared in service.openapi_parts.HEADERS")
    return {name: {"$ref": f"#/components/headers/{name}"} for name in names}


def binary_schema(media_type: str, description: str | None = None) -> dict[str, Any]:
    """The schema of a binary body of one media type.

    ``format: binary`` is what generators turn into bytes or a file; ``contentMediaType``
    says the same in OpenAPI 3.1's own terms.

    Parameters
    ----------
    media_type : str
        E.g. ``application/x-npy``.
    description : str, optional
        What the bytes hold (shape, dtype).

    Returns
    -------
    dict
    """
    schema: dict[str, Any] = {
        "type": "string",
        "format": "binary",
        "contentMediaType": media_type,
    }
    if description:
        schema["description"] = description
    return schema


def binary_content(*media_types: str, description: str | None = None) -> dict[str, Any]:
    """The ``content`` of a binary body or answer that may take any of ``media_types``.

    Parameters
    ----------
    *media_types : str
        The media types (``application/x-npy``, ``image/png``, ...).
    description : str, optional
        What the bytes hold, the same for each.

    Returns
    -------
    dict
        ``{media_type: {"schema": binary_schema(media_type, description)}}``.
    """
    return {media: {"schema": binary_schema(media, description)} for media in media_types}


#: Media type of every error answer (RFC 9457).
PROBLEM_MEDIA_TYPE = "application/problem+json"
_PROBLEM_HEADERS = {401: ("WWW-Authenticate",), 503: ("Retry-After",)}


def problem_response_object(status: int | str, description: str) -> dict[str, Any]:
    """The OpenAPI response of one problem status: ``$ref Problem`` and its headers.

    Parameters
    ----------
    status : int or "default"
        The status (401 adds ``WWW-Authenticate``, 503 ``Retry-After``).
    description : str
        What the status means for the operation.

    Returns
    -------
    dict
    """
    response: dict[str, Any] = {
        "description": description,
        "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": REF_TEMPLATE.format(model="Problem")}}},
    }
    if status in _PROBLEM_HEADERS:
        response["headers"] = header_refs(*_PROBLEM_HEADERS[status])
    return response


_EXTRA_SCHEMAS: dict[str, type[BaseModel]] = {}

#: Marks a schema (made by pydantic for a type that is no model: a named enum or union)
#: that `complete_openapi` moves to ``components.schemas`` under the mark's value.
COMPONENT_MARK = "x-brdf-component"


def _hoist_components(node: Any, schemas: dict[str, Any]) -> None:
    """Move every marked schema into ``schemas``, leaving a ``$ref`` (in place)."""
    if isinstance(node, list):
        for item in node:
            _hoist_components(item, schemas)
        return
    if not isinstance(node, dict):
        return
    for value in list(node.values()):
        _hoist_components(value, schemas)
    if COMPONENT_MARK in node:
        name = node.pop(COMPONENT_MARK)
        schemas[name] = dict(node)
        node.clear()
        node["$ref"] = REF_TEMPLATE.format(model=name)
    wrapped = node.get("allOf")
    if isinstance(wrapped, list) and len(wrapped) == 1 and set(node) == {"allOf"}:
        # nothing beside the reference: the reference itself
        only = wrapped[0]
        if set(only) == {"$ref"}:
            node.clear()
            node["$ref"] = only["$ref"]


def register_openapi_schema(model: type[M]) -> type[M]:
    """Add ``model`` (and the models it uses) to the OpenAPI components; returns it."""
    _EXTRA_SCHEMAS[model.__name__] = model
    return model


def json_content(model: type[BaseModel]) -> dict[str, Any]:
    """The ``content`` of a JSON body or answer of ``model`` (registered as a component)."""
    register_openapi_schema(model)
    return {"application/json": {"schema": {"$ref": REF_TEMPLATE.format(model=model.__name__)}}}


def extra_openapi_schemas() -> dict[str, Any]:
    """Return the JSON schemas of the registered models, keyed by component name."""
    schemas: dict[str, Any] = {}
    for name, model in _EXTRA_SCHEMAS.items():
        schema = model.model_json_schema(ref_template=REF_TEMPLATE, mode="validation")
        for def_name, definition in schema.pop("$defs", {}).items():
            schemas.setdefault(def_name, definition)
        schemas[name] = schema
    return schemas


_UNAVAILABLE = (
    "The store cannot serve requests right now (starting, stopping, or unreachable); retry "
    "after Retry-After seconds."
)
_DEFAULT = "Any other error status (e.g. 500, a fault of the server), as a problem."
#: What every request may get before any route sees it (`service.http_protocol`).
_BEFORE_ROUTING = {
    414: "The request target (path and query) is over 8 KiB (uri-too-long).",
    431: "The request's header fields are over 16 KiB in all (request-header-fields-too-large).",
}


def _dependency_calls(dependant: Dependant) -> Iterator[Callable[..., Any]]:
    for dependency in dependant.dependencies:
        if dependency.call is not None:
            yield dependency.call
        yield from _dependency_calls(dependency)


def _route_dependencies(routes: Iterable[Any]) -> Iterator[tuple[str, set[Callable[..., Any]]]]:
    """``(operationId, every dependency it calls)`` of each API route."""
    # FastAPI >= 0.16x keeps included routers nested; iter_route_contexts flattens them.
    iterate = getattr(routing, "iter_route_contexts", None)
    for route in iterate(list(routes)) if iterate is not None else routes:
        operation_id = getattr(route, "operation_id", None)
        dependant = getattr(route, "dependant", None)
        if operation_id and dependant is not None:
            yield operation_id, set(_dependency_calls(dependant))


_BOUNDS = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf")


def _integer_bounds(node: Any) -> None:
    """Write the bounds of integer schemas as integers (in place).

    FastAPI's document model holds bounds as floats (``0.0``, ``9.223372036854776e+18``);
    a generator or fuzzer then reads an integer's range from a float. Integral bounds of
    ``type: integer`` schemas are turned back into integers.
    """
    if isinstance(node, list):
        for item in node:
            _integer_bounds(item)
        return
    if not isinstance(node, dict):
        return
    if node.get("type") == "integer":
        for key in _BOUNDS:
            value = node.get(key)
            if isinstance(value, float) and value.is_integer():
                node[key] = int(value)
    for value in node.values():
        _integer_bounds(value)


def _require_discriminators(schemas: dict[str, Any]) -> None:
    """Make each discriminator's property required in the schemas it maps to.

    A discriminator can only tell members apart by a property every value carries (OpenAPI
    3.1 section 4.8.25); generators that follow it (openapi-generator's typed clients)
    always send it. The service itself stays tolerant: a request that omits ``kind`` is
    still told apart by its one member (`service.schemas.kinded_union`).
    """
    prefix = "#/components/schemas/"
    for definition in list(schemas.values()):
        discriminator = definition.get("discriminator")
        if not isinstance(discriminator, dict):
            continue
        name = discriminator["propertyName"]
        for ref in discriminator.get("mapping", {}).values():
            member = schemas.get(ref.removeprefix(prefix))
            if member is None or name not in member.get("properties", {}):
                continue
            required = member.setdefault("required", [])
            if name not in required:
                required.insert(0, name)


def complete_openapi(
    schema: dict[str, Any],
    routes: Iterable[Any],
    *,
    write_auth: Callable[..., Any],
    store: Callable[..., Any],
    read_auth: Callable[..., Any] | None = None,
) -> dict[str, Any]:
    """Add what FastAPI does not derive to a generated document (in place).

    - the registered schemas (`register_openapi_schema`), the marked ones
      (`COMPONENT_MARK`) and `HEADERS` as components, `SECURITY_SCHEMES`, and `SERVERS`;
    - ``security: [{bearerAuth: []}]`` on every operation whose route depends on
      ``write_auth`` (a key is needed whenever keys are configured, the default); reads
      and estimation (``read_auth``) need one only with ``BRDF_AUTH_READS``, so they
      declare the bearer as optional (``[{bearerAuth: []}, {}]``: a generated client
      calls them with or without a key); the others ``security: []`` (never a key);
    - a 503 problem (with ``Retry-After``) on every operation that uses the store, the
      414 and 431 problems of over-long URLs and headers (answered before routing,
      `service.http_protocol`) and a ``default`` problem (any other error status, e.g. a
      500) on every operation;
    - the ``X-Request-ID`` header on every response of every operation.

    Parameters
    ----------
    schema : dict
        The document from `fastapi.openapi.utils.get_openapi`.
    routes : iterable
        The application's routes.
    write_auth : callable
        The dependency that enforces the key on writes.
    store : callable
        The dependency that gives the store (503 while it cannot serve).
    read_auth : callable, optional
        The dependency that asks for a key on reads under ``BRDF_AUTH_READS``.

    Returns
    -------
    dict
        ``schema``.
    """
    components = schema.setdefault("components", {})
    schemas = components.setdefault("schemas", {})
    for name, definition in extra_openapi_schemas().items():
        schemas.setdefault(name, definition)
    _hoist_components(schema, schemas)
    _require_discriminators(schemas)
    _integer_bounds(schema)
    components["headers"] = {**components.get("headers", {}), **HEADERS}
    components["securitySchemes"] = {**components.get("securitySchemes", {}), **SECURITY_SCHEMES}
    schema["servers"] = SERVERS
    schema.setdefault("info", {})["license"] = LICENSE
    paths = schema.get("paths", {})
    operations = {
        operation["operationId"]: operation
        for item in paths.values()
        for operation in item.values()
        if isinstance(operation, dict) and "operationId" in operation
    }
    for operation_id, calls in _route_dependencies(routes):
        operation = operations.get(operation_id)
        if operation is None:
            continue
        if write_auth in calls:
            operation["security"] = [{SECURITY_SCHEME: []}]
        elif read_auth is not None and read_auth in calls:
            # a key only under BRDF_AUTH_READS: the bearer, or none (`{}`)
            operation["security"] = [{SECURITY_SCHEME: []}, {}]
        else:
            operation["security"] = []  # never a key (liveness, readiness)
        responses = operation.setdefault("responses", {})
        if store in calls:
            responses.setdefault("503", problem_response_object(503, _UNAVAILABLE))
        for status, description in _BEFORE_ROUTING.items():
            responses.setdefault(str(status), problem_response_object(status, description))
        responses.setdefault("default", problem_response_object("default", _DEFAULT))
    for item in paths.values():
        for operation in item.values():
            if not isinstance(operation, dict):
                continue
            for response in operation.get("responses", {}).values():
                response.setdefault("headers", {}).update(header_refs("X-Request-ID"))
    return schema
