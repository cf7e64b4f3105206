"""Conditional GET: strong ETags and ``If-None-Match`` (RFC 9110 sections 8.8.3, 13.1.2).

Every representation the service answers with an ``ETag`` is immutable (its URL names
content-addressed ids), so a matching ``If-None-Match`` is answered ``304 Not Modified``
without building the body, with the headers the full answer would carry.

- `rendering_etag(parts)`: the strong ETag of a rendering described by ``parts`` (an
  object's tiles and IIIF images).
- `none_match(request, etag)`: whether the request's ``If-None-Match`` names ``etag``
  (weak comparison, as RFC 9110 requires for it) or is ``*``.
- `conditional_response(request, etag, headers, build)`: the one answer of a conditional
  GET, used by the arrays of rigs and estimators (`service.arrays.immutable_response`) and
  by the renderings of objects.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from typing import Any

from fastapi import Request
from starlette.responses import Response

from service.identity import canonical_json

__all__ = ["conditional_response", "none_match", "rendering_etag"]


def rendering_etag(parts: Mapping[str, Any]) -> str:
    """A strong ETag of a rendering: SHA-256 of its canonical description.

    Parameters
    ----------
    parts : mapping
        Everything the rendering's bytes depend on (object id, region, light, format...).

    Returns
    -------
    str
        The quoted entity tag (32 hex digits).
    """
    return '"' + hashlib.sha256(canonical_json(dict(parts))).hexdigest()[:32] + '"'


def none_match(request: Request, etag: str) -> bool:
    """Whether ``If-None-Match`` names ``etag`` (``W/`` prefixes ignored) or is ``*``."""
    given = request.headers.get("if-none-match", "")
    candidates = {item.strip().removeprefix("W/") for item in given.split(",")}
    return etag in candidates or "*" in candidates


def conditional_response(
    request: Request, etag: str, headers: Mapping[str, str], build: Callable[[], Response]
) -> Response:
    """Answer a GET of an immutable representation: 304 when the client holds it.

    Parameters
    ----------
    request : Request
        The request (its ``If-None-Match`` header).
    etag : str
        The representation's strong, quoted entity tag.
    headers : mapping of str to str
        Headers of the answer besides ``ETag`` (``Vary``, ``Cache-Control``, CORS), on the
        304 as on the full answer.
    build : callable
        Builds the full response; called only when it is needed.

    Returns
    -------
    Response
    """
    headers = {"ETag": etag, **headers}
    if none_match(request, etag):
        return Response(status_code=304, headers=headers)
    response = build()
    response.headers.update(headers)
    return response
