"""uvicorn's HTTP/1.1 protocol with the service's own answers to requests it cannot parse.

uvicorn answers a request its parser refuses (a malformed request line or header, and
with h11 a request line plus headers over 16 KiB) with a ``text/plain`` 400 of its own,
before the application sees it; and httptools (llhttp) sets no bound on the size of the
URL or of the headers at all. These protocols bound both and answer every refusal as an
RFC 9457 problem like every other error of the service:

- a request target over `MAX_URL_BYTES`: 414 ``uri-too-long``;
- a header block (names and values) over `MAX_HEADER_BYTES`: 431
  ``request-header-fields-too-large``;
- anything else the parser refuses: 400 ``malformed-request``.

Offers:

- `MAX_URL_BYTES`, `MAX_HEADER_BYTES`: the bounds.
- `ProblemHttpToolsProtocol`: the httptools protocol (a dependency of the server, so the
  one `service.__main__` runs); `ProblemH11Protocol`: the same answers on h11 (whose own
  16 KiB bound on the request line and headers together is kept).
- `HTTP_PROTOCOL`: the import string of the protocol to give ``uvicorn.run(http=...)``.
"""

from __future__ import annotations

import sys
from http import HTTPStatus
from typing import Any

import orjson
from uvicorn.protocols.http.h11_impl import H11Protocol

from service.errors import PROBLEM_BASE
from service.openapi_parts import PROBLEM_MEDIA_TYPE

__all__ = [
    "HTTP_PROTOCOL",
    "MAX_HEADER_BYTES",
    "MAX_URL_BYTES",
    "ProblemH11Protocol",
    "ProblemHttpToolsProtocol",
    "problem_bytes",
]

#: Longest request target (path and query), bytes: 8 KiB, as most proxies allow.
MAX_URL_BYTES = 8 * 1024
#: Longest header block (names and values), bytes: h11's own bound.
MAX_HEADER_BYTES = 16 * 1024

_PROBLEMS = {
    400: ("malformed-request", "Malformed request"),
    414: ("uri-too-long", "URI too long"),
    431: ("request-header-fields-too-large", "Request header fields too large"),
}


def problem_bytes(status: int, detail: str) -> bytes:
    """A whole HTTP/1.1 answer (status line, headers, problem body) that closes."""
    slug, title = _PROBLEMS[status]
    body = orjson.dumps(
        {"type": PROBLEM_BASE + slug, "title": title, "status": status, "detail": detail}
    )
    head = (
        f"HTTP/1.1 {status} {HTTPStatus(status).phrase}\r\n"
        f"content-type: {PROBLEM_MEDIA_TYPE}\r\n"
        f"content-length: {len(body)}\r\n"
        "connection: close\r\n\r\n"
    )
    return head.encode("ascii") + body


_URL_DETAIL = (
    f"the request target (path and query) is longer than {MAX_URL_BYTES} bytes; send "
    "large inputs in a request body"
)
_HEADER_DETAIL = f"the request's header fields are longer than {MAX_HEADER_BYTES} bytes in all"
_MALFORMED_DETAIL = "the request is not valid HTTP/1.1 (request line or header fields)"


class ProblemH11Protocol(H11Protocol):
    """h11, answering what it refuses as problems (414 or 431 for its size bound)."""

    def send_400_response(self, msg: str) -> None:
        # called while h11's RemoteProtocolError is being handled
        error = sys.exc_info()[1]
        status = getattr(error, "error_status_hint", 400)
        if status == 431:
            received, _ = self.conn.trailing_data
            status = 431 if b"\r\n" in received else 414
        detail = {414: _URL_DETAIL, 431: _HEADER_DETAIL}.get(status, _MALFORMED_DETAIL)
        if status not in _PROBLEMS:
            status = 400
        self.transport.write(problem_bytes(status, detail))
        self.transport.close()


try:
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
except ImportError:  # pragma: no cover - httptools is a dependency of the server
    HTTP_PROTOCOL = "service.http_protocol:ProblemH11Protocol"
else:

    class ProblemHttpToolsProtocol(HttpToolsProtocol):
        """httptools with bounds on the URL and headers, answering refusals as problems."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._refusal: tuple[int, str] | None = None
            self._header_bytes = 0

        def on_message_begin(self) -> None:
            super().on_message_begin()
            self._refusal = None
            self._header_bytes = 0

        def on_url(self, url: bytes) -> None:
            super().on_url(url)
            if len(self.url) > MAX_URL_BYTES:
                self._refusal = (414, _URL_DETAIL)
                raise ValueError("URI too long")  # the parser stops: send_400_response

        def on_header(self, name: bytes, value: bytes) -> None:
            self._header_bytes += len(name) + len(value)
            if self._header_bytes > MAX_HEADER_BYTES:
                self._refusal = (431, _HEADER_DETAIL)
                raise ValueError("header fields too large")
            super().on_header(name, value)

        def send_400_response(self, msg: str) -> None:
            status, detail = self._refusal or (400, _MALFORMED_DETAIL)
            self.transport.write(problem_bytes(status, detail))
            self.transport.close()

    HTTP_PROTOCOL = "service.http_protocol:ProblemHttpToolsProtocol"
