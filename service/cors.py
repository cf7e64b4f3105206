"""Reads from other origins: CORS headers, preflights and HEAD on the image services.

Archive viewers (IIIF clients such as OpenSeadragon or Mirador) run on other origins and
read an object's tiles and IIIF images with ``fetch``. Whenever they send a key
(``Authorization``) the browser first asks with a CORS preflight (``OPTIONS``), and
IIIF clients probe images with ``HEAD``. FastAPI's GET routes answer neither.

Offers:

- `CrossOriginReads`: pure ASGI middleware for the paths matching its patterns:

  - every answer (errors included, so a viewer can read a 401 or 404) carries
    ``Access-Control-Allow-Origin: *`` and exposes the ``ETag`` and ``Retry-After``;
  - ``OPTIONS`` is answered 204 at once, before any authentication (a browser never
    sends a key with a preflight): ``Access-Control-Allow-Methods: GET, HEAD, OPTIONS``,
    ``Access-Control-Allow-Headers`` with ``Authorization`` (and the headers the
    preflight asks for), ``Access-Control-Max-Age``, and ``Allow``;
  - ``HEAD`` is served as the GET of the same URL (same status and headers, the
    ``Content-Length`` of the GET's body) without the body (RFC 9110, section 9.3.2).

The origin is ``*``: the keys are bearer tokens a client sends on purpose, never
cookies, so no request carries credentials a page on another origin could abuse.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["CrossOriginReads"]

_METHODS = "GET, HEAD, OPTIONS"
#: Request headers a reader may send (the preflight's own requested headers are added).
_ALLOWED_HEADERS = ("Authorization", "Accept", "If-None-Match")
_EXPOSED_HEADERS = "ETag, Retry-After, Content-Length"
#: Seconds a browser may keep a preflight's answer.
_MAX_AGE_S = 600
_TOKEN = re.compile(r"^[!#$%&'*+.^_`|~0-9A-Za-z-]+$")


class CrossOriginReads:
    """CORS, preflights and HEAD for the paths matching ``patterns`` (``re.search``).

    Parameters
    ----------
    app : ASGI app
        The wrapped application.
    patterns : sequence of str
        Paths readable from any origin.
    """

    def __init__(self, app: ASGIApp, patterns: Sequence[str]) -> None:
        self.app = app
        self.patterns = [re.compile(pattern) for pattern in patterns]

    def _matches(self, scope: Scope) -> bool:
        path = scope.get("path", "")
        return any(pattern.search(path) for pattern in self.patterns)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not self._matches(scope):
            await self.app(scope, receive, send)
            return
        method = scope.get("method", "")
        if method == "OPTIONS":
            await self._preflight(scope, send)
            return
        head = method == "HEAD"
        if head:
            scope = {**scope, "method": "GET"}

        async def cross_origin_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                headers["Access-Control-Allow-Origin"] = "*"
                headers["Access-Control-Expose-Headers"] = _EXPOSED_HEADERS
            elif head and message["type"] == "http.response.body":
                if message.get("more_body", False):
                    return  # the GET's body is not sent; its end is
                message = {"type": "http.response.body", "body": b"", "more_body": False}
            await send(message)

        await self.app(scope, receive, cross_origin_send)

    async def _preflight(self, scope: Scope, send: Send) -> None:
        requested = Headers(scope=scope).get("access-control-request-headers", "")
        allowed = list(_ALLOWED_HEADERS)
        known = {name.lower() for name in allowed}
        for name in (part.strip() for part in requested.split(",")):
            if name and _TOKEN.match(name) and name.lower() not in known:
                allowed.append(name)
                known.add(name.lower())
        headers = [
            (b"access-control-allow-origin", b"*"),
            (b"access-control-allow-methods", _METHODS.encode()),
            (b"access-control-allow-headers", ", ".join(allowed).encode("latin-1")),
            (b"access-control-max-age", str(_MAX_AGE_S).encode()),
            (b"allow", _METHODS.encode()),
            (b"content-length", b"0"),
            (b"vary", b"Access-Control-Request-Headers"),
        ]
        await send({"type": "http.response.start", "status": 204, "headers": headers})
        await send({"type": "http.response.body", "body": b"", "more_body": False})
