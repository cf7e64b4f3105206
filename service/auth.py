"""API-key authentication: ``Authorization: Bearer <key>`` against ``Settings.api_keys``.

Offers:

- `check_key(settings, authorization)`: raise `Unauthorized` unless the header carries one
  of the configured keys (compared in constant time with `hmac.compare_digest`).
- `require_write`: dependency for every request that changes state; a key is needed
  whenever keys are configured.
- `require_read`: dependency for reads and estimation; a key is needed when keys are
  configured and ``auth_reads`` is set.
- `warn_if_open(settings)`: log the start-up warning that writes are open without keys.
- `AuthMiddleware`: pure ASGI middleware that checks the key of a request from its route
  before anything of its body is read or parsed (a write with a wrong key costs the
  server one header comparison, not a decoded body). It covers what the endpoints'
  dependencies cannot: ``/docs`` and ``/openapi.json`` (with ``auth_reads``) and
  ``/metrics`` (with ``auth_metrics``).
- `check_open_writes(settings)`: the start-up refusal of open writes on a non-loopback
  address (unless ``allow_open_writes``).

Without configured keys nothing is checked (a development setup); the service then logs a
warning at start so that an open production deployment does not go unnoticed.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.routing import iter_route_contexts
from starlette.routing import compile_path
from starlette.types import ASGIApp, Receive, Scope, Send

from service.errors import Unauthorized, render_problem
from service.settings import Settings

__all__ = [
    "AuthMiddleware",
    "OpenWritesError",
    "check_key",
    "check_open_writes",
    "require_read",
    "require_write",
    "warn_if_open",
]

logger = logging.getLogger("service.auth")

_SCHEME = "bearer"


def check_key(settings: Settings, authorization: str | None) -> None:
    """Accept the request if its ``Authorization`` header carries a configured key.

    Parameters
    ----------
    settings : Settings
        Holds the accepted keys.
    authorization : str or None
        The raw ``Authorization`` header.

    Raises
    ------
    Unauthorized
        If the header is missing, not a Bearer token, or the key is not accepted.
    """
    if not authorization:
        raise Unauthorized(
            "this request needs an API key: send the header 'Authorization: Bearer <key>'",
            error=None,
        )
    scheme, _, token = authorization.strip().partition(" ")
    token = token.strip()
    if scheme.lower() != _SCHEME or not token:
        raise Unauthorized(
            "the Authorization header must be 'Bearer <key>'", error="invalid_request"
        )
    given = token.encode("utf-8")
    # Compare against every key (no early exit) so timing does not reveal which matched.
    matched = False
    for key in settings.api_keys:
        matched |= hmac.compare_digest(given, key.get_secret_value().encode("utf-8"))
    if not matched:
        raise Unauthorized("the API key is not accepted")


def _settings(request: Request) -> Settings:
    return request.app.state.settings


async def require_write(request: Request) -> None:
    """Dependency: a configured key must authorise every state-changing request."""
    settings = _settings(request)
    if settings.auth_enabled:
        check_key(settings, request.headers.get("authorization"))


async def require_read(request: Request) -> None:
    """Dependency: reads and estimation need a key when keys are set and ``auth_reads``."""
    settings = _settings(request)
    if settings.auth_enabled and settings.auth_reads:
        check_key(settings, request.headers.get("authorization"))


def warn_if_open(settings: Settings) -> None:
    """Log a warning when no API keys are configured (every write is open)."""
    if not settings.auth_enabled:
        logger.warning(
            "no API keys configured (BRDF_API_KEYS): every write is open to anyone who "
            "can reach %s:%s",
            settings.host,
            settings.port,
        )


class OpenWritesError(RuntimeError):
    """The server would accept writes from anyone on a non-loopback address."""


def _is_loopback(host: str) -> bool:
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a name: it may resolve to anything


def check_open_writes(settings: Settings) -> None:
    """Refuse to serve writes without keys on an address other machines can reach.

    Raises
    ------
    OpenWritesError
        ``host`` is not a loopback address, no API keys are set, and
        ``allow_open_writes`` is false. The message is one line saying what to do.
    """
    if settings.auth_enabled or settings.allow_open_writes or _is_loopback(settings.host):
        return
    raise OpenWritesError(
        f"refusing to serve on {settings.host} with writes open to anyone: set BRDF_API_KEYS, "
        "bind 127.0.0.1, or set BRDF_ALLOW_OPEN_WRITES=1 to accept open writes"
    )


#: What a request needs: a write key, a read key (auth_reads), a metrics key (auth_metrics).
_WRITE, _READ, _METRICS = "write", "read", "metrics"
#: Paths served outside the API routers and what they need.
_DOCUMENT_PATHS = (r"^/openapi\.json$", r"^/docs(/.*)?$", r"^/redoc$")


def _needs(context: Any) -> str | None:
    """``_WRITE``/``_READ`` from the auth dependencies of a route (searched depth-first)."""
    stack = [getattr(getattr(context, "route", None), "dependant", None)]
    while stack:
        dependant = stack.pop()
        if dependant is None:
            continue
        call = getattr(dependant, "call", None)
        if call is require_write:
            return _WRITE
        if call is require_read:
            return _READ
        stack.extend(getattr(dependant, "dependencies", ()))
    return None


class AuthMiddleware:
    """Check the API key of each request before the application reads any of its body.

    Parameters
    ----------
    app : ASGI app
        The wrapped application.
    application : FastAPI
        The application whose routes say what each request needs (their ``WriteAuth`` /
        ``ReadAuth`` dependencies); read on the first request.
    settings : Settings
        The keys and ``auth_reads``, ``auth_metrics``.
    """

    def __init__(self, app: ASGIApp, application: FastAPI, settings: Settings) -> None:
        self.app = app
        self.application = application
        self.settings = settings
        self._table: list[tuple[re.Pattern[str], frozenset[str], str]] | None = None

    def _build(self) -> list[tuple[re.Pattern[str], frozenset[str], str]]:
        table = []
        for context in iter_route_contexts(self.application.routes):
            need = _needs(context)
            if need is not None:
                pattern = compile_path(context.path_format)[0]
                table.append((pattern, frozenset(context.methods or ()), need))
        every = frozenset({"GET", "HEAD"})
        table += [(re.compile(p), every, _READ) for p in _DOCUMENT_PATHS]
        table.append((re.compile(r"^/metrics$"), every, _METRICS))
        return table

    def _need(self, method: str, path: str) -> str | None:
        if self._table is None:
            self._table = self._build()
        for pattern, methods, need in self._table:
            if method in methods and pattern.match(path):
                return need
        return None

    def _required(self, need: str | None) -> bool:
        settings = self.settings
        if need is None or not settings.auth_enabled:
            return False
        return (
            need == _WRITE
            or (need == _READ and settings.auth_reads)
            or (need == _METRICS and settings.auth_metrics)
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not self.settings.auth_enabled:
            await self.app(scope, receive, send)
            return
        if self._required(self._need(scope.get("method", ""), scope.get("path", ""))):
            authorization = None
            for key, value in scope.get("headers", ()):
                if key == b"authorization":
                    authorization = value.decode("latin-1")
                    break
            try:
                check_key(self.settings, authorization)
            except Unauthorized as problem:
                # answered without reading the body; the connection cannot be reused
                problem.headers["Connection"] = "close"
                await render_problem(problem, scope)(scope, receive, send)
                return
        await self.app(scope, receive, send)
