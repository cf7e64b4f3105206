"""Request body limits: size (before and while a body is read) and read time.

Offers:

- `BodyLimitMiddleware`: pure ASGI middleware. A request whose ``Content-Length`` exceeds
  ``Settings.max_body_bytes`` gets a 413 problem at once, before any of its body is read.
  Paths matching an override pattern (the image endpoints ``.../estimate/images`` and
  ``.../relight``, see `service.app`) use their own limit
  (``Settings.image_max_body_bytes``).
  A body without ``Content-Length`` (chunked) is counted as it streams; as soon as it
  passes the limit the read fails and the client gets the same 413, whatever the endpoint
  was doing with the body. A malformed ``Content-Length`` is a 400. JSON bodies have a
  smaller limit (``Settings.max_json_body_bytes``): large arrays go as ``.npy``.
  A body must keep arriving: a pause longer than ``Settings.body_idle_timeout_s`` between
  two of its pieces, or a body not complete within ``Settings.body_timeout_s``, ends the
  request with a 408 problem (and the connection is closed), so slow or stalled clients
  do not hold connections and memory.
- `too_large(what, size, limit, setting)`: the `PayloadTooLarge` problem of one limit,
  used by the endpoints for pixel counts, sample counts and matrix sizes.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence

import anyio
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import (
    BadRequest,
    PayloadTooLarge,
    ProblemError,
    RequestTimeout,
    render_problem,
)

__all__ = ["BodyLimitMiddleware", "too_large"]


def too_large(what: str, size: int, limit: int, setting: str) -> PayloadTooLarge:
    """Return the 413 problem for ``what`` of ``size`` over ``limit``.

    Parameters
    ----------
    what : str
        What was counted (``"pixel vectors"``, ``"request body bytes"``, ...).
    size, limit : int
        The size found and the configured limit.
    setting : str
        The settings field of the limit (its environment variable is ``BRDF_`` + upper).

    Returns
    -------
    PayloadTooLarge
    """
    variable = "BRDF_" + setting.upper()
    shown = str(size) if size < 10**15 else f"about {float(size):.3g}"
    return PayloadTooLarge(
        f"{shown} {what} exceed the limit of {limit} (setting {setting}, env {variable}); "
        "split the request or raise the limit",
        limit=limit,
        setting=setting,
    )


class BodyLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` (413) and bodies that are read too slowly (408).

    Parameters
    ----------
    app : ASGI app
        The wrapped application.
    max_bytes : int
        The limit (``Settings.max_body_bytes``).
    overrides : sequence of (pattern, limit, setting), optional
        Paths matching ``pattern`` (``re.search``) get ``limit`` instead, named ``setting``
        in the problem; the first match wins.
    json_max_bytes : int, optional
        The limit of JSON bodies (``Settings.max_json_body_bytes``): decoded, a JSON array
        of numbers takes about 30 times its text in Python objects.
    idle_timeout_s : float, optional
        Longest wait for the next piece of an unfinished body (``body_idle_timeout_s``).
    total_timeout_s : float, optional
        Longest time to receive a whole body (``body_timeout_s``).
    """

    def __init__(
        self,
        app: ASGIApp,
        max_bytes: int,
        overrides: Sequence[tuple[str, int, str]] = (),
        json_max_bytes: int | None = None,
        idle_timeout_s: float | None = None,
        total_timeout_s: float | None = None,
    ) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.overrides = [(re.compile(p), limit, name) for p, limit, name in overrides]
        self.json_max_bytes = json_max_bytes
        self.idle_timeout_s = idle_timeout_s
        self.total_timeout_s = total_timeout_s

    def _limit(self, scope: Scope) -> tuple[int, str]:
        path = scope.get("path", "")
        for pattern, limit, setting in self.overrides:
            if pattern.search(path):
                return limit, setting
        if self.json_max_bytes is not None and self.json_max_bytes < self.max_bytes:
            content_type = _header(scope, b"content-type") or b""
            media = content_type.split(b";")[0].strip().lower()
            if media == b"application/json" or media.endswith(b"+json"):
                return self.json_max_bytes, "max_json_body_bytes"
        return self.max_bytes, "max_body_bytes"

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        max_bytes, setting = self._limit(scope)
        declared = _header(scope, b"content-length")
        if declared is not None:
            try:
                length = int(declared)
                if length < 0:
                    raise ValueError
            except ValueError:
                problem: ProblemError = BadRequest(
                    f"Content-Length {declared.decode('latin-1')!r} is not a non-negative integer"
                )
                await render_problem(problem, scope)(scope, receive, send)
                return
            if length > max_bytes:
                problem = too_large("request body bytes", length, max_bytes, setting)
                await render_problem(problem, scope)(scope, receive, send)
                return

        received = 0
        body_done = False
        refused: ProblemError | None = None
        replaced = False
        deadline = None if self.total_timeout_s is None else time.monotonic() + self.total_timeout_s

        async def counting_receive() -> Message:
            nonlocal received, refused, body_done
            if body_done:  # e.g. a streaming answer listening for the disconnect
                return await receive()
            try:
                with anyio.fail_after(self._wait(deadline)):
                    message = await receive()
            except TimeoutError:
                refused = self._timeout(received, deadline)
                raise refused from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                body_done = not message.get("more_body", False)
                if received > max_bytes:
                    refused = too_large("or more request body bytes", received, max_bytes, setting)
                    raise refused
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal replaced
            if refused is None:
                await send(message)
                return
            # The body was refused: whatever the endpoint answered, the client gets that.
            if not replaced and message["type"] == "http.response.start":
                replaced = True
                await render_problem(refused, scope)(scope, receive, send)

        try:
            await self.app(scope, counting_receive, guarded_send)
        except (PayloadTooLarge, RequestTimeout):
            if refused is None:
                raise
            if not replaced:
                replaced = True
                await render_problem(refused, scope)(scope, receive, send)

    def _wait(self, deadline: float | None) -> float | None:
        """Seconds the next receive may take: the idle bound, cut at the whole-body deadline."""
        waits = [w for w in (self.idle_timeout_s,) if w is not None]
        if deadline is not None:
            waits.append(max(0.0, deadline - time.monotonic()))
        return min(waits) if waits else None

    def _timeout(self, received: int, deadline: float | None) -> RequestTimeout:
        if deadline is not None and time.monotonic() >= deadline:
            seconds, setting = self.total_timeout_s, "body_timeout_s"
            what = "the whole body did not arrive"
        else:
            seconds, setting = self.idle_timeout_s, "body_idle_timeout_s"
            what = "no more of the body arrived"
        return RequestTimeout(
            f"{what} within {seconds:g} s (setting {setting}, env BRDF_{setting.upper()}) "
            f"after {received} bytes; send the body without pauses",
            setting=setting,
            limit_s=seconds,
        )


def _header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value
    return None
