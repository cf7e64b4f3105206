"""Observability: Prometheus metrics, request ids, one JSON log line per request.

Offers:

- `Metrics`: the application's Prometheus metrics in their own registry (so several apps
  in one process, as in tests, do not collide): request counts and latencies by route,
  pixels estimated by method, and the estimator cache counters.
- `RequestContextMiddleware`: pure ASGI middleware around the whole application. For each
  HTTP request it takes the client's ``X-Request-ID`` (if it is a sane token) or makes
  one, returns it in the ``X-Request-ID`` header and as ``request.state.request_id``,
  times the request, counts it, writes one JSON access-log line, and turns an unexpected
  exception into a logged 500 problem (with traceback) instead of a bare error page. A
  client that disconnects before its answer is counted and logged as status 499 (one
  access-log line with ``"disconnected": true``, no traceback).
- `JsonFormatter`, `configure_logging()`: JSON log lines for the ``service`` loggers,
  rendered by structlog (the access log, errors, and every other ``service.*`` record).
- `metrics_router`: ``GET /metrics`` in the Prometheus text format.

With several uvicorn workers each process has its own registry; scrape each worker or
run one worker per container.
"""

from __future__ import annotations

import logging
import re
import time
import uuid
from collections.abc import Iterable
from typing import Any

import orjson
import structlog
from fastapi import APIRouter, Request
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector
from starlette.requests import ClientDisconnect
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from structlog.typing import EventDict

from service.errors import InternalError, render_problem

__all__ = [
    "CLIENT_CLOSED_REQUEST",
    "REQUEST_ID_HEADER",
    "JsonFormatter",
    "Metrics",
    "RequestContextMiddleware",
    "configure_logging",
    "metrics_router",
]

REQUEST_ID_HEADER = "X-Request-ID"
#: The status a request is counted and logged with when its client disconnected before
#: the answer (nginx's 499 "client closed request"; never sent: nobody is listening).
CLIENT_CLOSED_REQUEST = 499
#: Exceptions that mean the client went away: Starlette's while reading the body, the
#: server's or the socket's while writing the answer.
_DISCONNECTS: tuple[type[BaseException], ...] = (ClientDisconnect, ConnectionError)
_REQUEST_ID_PATTERN = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")

access_logger = logging.getLogger("service.access")
error_logger = logging.getLogger("service.errors")

#: Latency buckets (seconds): from sub-millisecond estimates to multi-second training.
_LATENCY_BUCKETS = (
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
)  # fmt: skip


class _CacheCollector(Collector):
    """Exports the counters of a `ValueCache` at scrape time."""

    def __init__(self, cache: Any) -> None:
        self._cache = cache

    def collect(self) -> Iterable[Any]:
        stats = self._cache.stats()
        for name, value, doc in (
            ("hits", stats.hits, "Estimator cache lookups served from memory."),
            ("misses", stats.misses, "Estimator cache lookups that were not in memory."),
            ("loads", stats.loads, "Estimators loaded from the store into the cache."),
            ("evictions", stats.evictions, "Estimators evicted to respect the cache bounds."),
        ):
            yield CounterMetricFamily(f"brdf_estimator_cache_{name}", doc, value=value)
        yield GaugeMetricFamily(
            "brdf_estimator_cache_entries", "Estimators held in memory.", value=stats.entries
        )
        yield GaugeMetricFamily(
            "brdf_estimator_cache_bytes", "Bytes of estimator arrays in memory.", value=stats.bytes
        )


class Metrics:
    """The Prometheus metrics of one application.

    Parameters
    ----------
    cache : ValueCache, optional
        Its counters are exported as ``brdf_estimator_cache_*``.

    Attributes
    ----------
    registry : CollectorRegistry
        The registry ``GET /metrics`` renders.
    requests : Counter
        ``brdf_http_requests_total{method, route, status}``.
    latency : Histogram
        ``brdf_http_request_duration_seconds{method, route}``.
    in_progress : Gauge
        ``brdf_http_requests_in_progress``.
    pixels : Counter
        ``brdf_pixels_estimated_total{method}``: pixel vectors estimated.
    """

    def __init__(self, cache: Any | None = None) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "brdf_http_requests",
            "HTTP requests handled, by method, route template and status.",
            ("method", "route", "status"),
            registry=self.registry,
        )
        self.latency = Histogram(
            "brdf_http_request_duration_seconds",
            "Time from receiving a request to the end of its response.",
            ("method", "route"),
            buckets=_LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.in_progress = Gauge(
            "brdf_http_requests_in_progress",
            "HTTP requests being handled now.",
            registry=self.registry,
        )
        self.pixels = Counter(
            "brdf_pixels_estimated",
            "Pixel vectors estimated, by estimator method.",
            ("method",),
            registry=self.registry,
        )
        if cache is not None:
            self.registry.register(_CacheCollector(cache))

    def count_pixels(self, method: str, count: int) -> None:
        """Add ``count`` estimated pixel vectors for estimator ``method``."""
        self.pixels.labels(method=method).inc(count)

    def render(self) -> bytes:
        """Return the registry in the Prometheus text exposition format."""
        return generate_latest(self.registry)


# -- logging ------------------------------------------------------------------------------


def _merge_fields(_: Any, __: str, event: EventDict) -> EventDict:
    """Merge the mapping a stdlib record carries as ``extra={"fields": {...}}``."""
    fields = getattr(event.get("_record"), "fields", None)
    if isinstance(fields, dict):
        event.update(fields)
    return event


def _traceback_as_exc_info(_: Any, __: str, event: EventDict) -> EventDict:
    """Name the rendered traceback ``exc_info``, as the service's log lines always have."""
    if "exception" in event:
        event["exc_info"] = event.pop("exception")
    return event


def _dumps(value: Any, **_: Any) -> str:
    return orjson.dumps(value, default=str).decode()


class JsonFormatter(structlog.stdlib.ProcessorFormatter):
    """Formats a stdlib record as one JSON object per line, by structlog.

    Members: ``ts`` (ISO 8601 UTC), ``level``, ``logger``, ``message``, the mapping passed
    as ``extra={"fields": {...}}`` merged in, and ``exc_info`` as a traceback string (its
    newlines escaped, so a traceback stays on its line).
    """

    def __init__(self) -> None:
        super().__init__(
            foreign_pre_chain=[
                structlog.processors.TimeStamper(fmt="iso", utc=True, key="ts"),
                structlog.stdlib.add_log_level,
                structlog.stdlib.add_logger_name,
            ],
            processors=[
                _merge_fields,
                structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                structlog.processors.format_exc_info,
                _traceback_as_exc_info,
                structlog.processors.EventRenamer("message"),
                structlog.processors.JSONRenderer(serializer=_dumps),
            ],
        )


def configure_logging(level: int = logging.INFO) -> None:
    """Give the ``service`` loggers a JSON handler on stderr (once; idempotent).

    Records still propagate to the root logger, so test log capture sees them.
    """
    logger = logging.getLogger("service")
    if logger.level == logging.NOTSET or logger.level > level:
        logger.setLevel(level)
    if any(getattr(h, "_brdf_json", False) for h in logger.handlers):
        return
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter())
    handler._brdf_json = True  # type: ignore[attr-defined]
    logger.addHandler(handler)


# -- middleware ---------------------------------------------------------------------------


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


def _route_template(scope: Scope) -> str:
    # FastAPI >= 0.16x nests included routers: the full template is in its route context.
    context = scope.get("fastapi", {}).get("effective_route_context")
    path = getattr(context, "path_format", None)
    if not isinstance(path, str):
        path = getattr(scope.get("route"), "path", None)
    # Unmatched paths share one label so that scanners cannot blow up the label set.
    return path if isinstance(path, str) else "unmatched"


class RequestContextMiddleware:
    """Request id, timing, metrics, JSON access log, and last-resort 500 for HTTP requests.

    Parameters
    ----------
    app : ASGI app
        The wrapped application.
    metrics : Metrics
        Where requests are counted and timed.
    """

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = _header(scope, b"x-request-id")
        request_id = given if given and _REQUEST_ID_PATTERN.match(given) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id
        status = 500
        started = False
        response_bytes = 0
        start = time.perf_counter()
        id_header = (REQUEST_ID_HEADER.lower().encode(), request_id.encode())

        async def send_with_id(message: Message) -> None:
            nonlocal status, started, response_bytes
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                message["headers"] = [*message.get("headers", []), id_header]
            elif message["type"] == "http.response.body":
                response_bytes += len(message.get("body", b""))
            await send(message)

        disconnected = False

        async def receive_watching() -> Message:
            nonlocal disconnected
            message = await receive()
            if message["type"] == "http.disconnect" and not started:
                disconnected = True  # before any answer: whatever follows reaches nobody
            return message

        self.metrics.in_progress.inc()
        try:
            await self.app(scope, receive_watching, send_with_id)
        except Exception as exc:
            if disconnected or isinstance(exc, _DISCONNECTS):
                # The client left (mid-body or before the answer): nobody to answer, and
                # not the server's fault. Counted and logged once, as nginx does, as 499.
                status = CLIENT_CLOSED_REQUEST
                return
            error_logger.error(
                "unhandled exception in %s %s",
                scope.get("method"),
                scope.get("path"),
                exc_info=exc,
                extra={"fields": {"request_id": request_id}},
            )
            if started:
                raise
            problem = InternalError(
                "the server failed to handle this request; it has been logged with request "
                f"id {request_id}"
            )
            await render_problem(problem, scope)(scope, receive, send_with_id)
        finally:
            if disconnected:
                status = CLIENT_CLOSED_REQUEST
            self.metrics.in_progress.dec()
            elapsed = time.perf_counter() - start
            method = scope.get("method", "")
            route = _route_template(scope)
            self.metrics.requests.labels(method=method, route=route, status=str(status)).inc()
            self.metrics.latency.labels(method=method, route=route).observe(elapsed)
            client = scope.get("client")
            access_logger.info(
                "%s %s %s",
                method,
                scope.get("path", ""),
                status,
                extra={
                    "fields": {
                        "request_id": request_id,
                        "method": method,
                        "path": scope.get("path", ""),
                        "route": route,
                        "status": status,
                        "duration_ms": round(elapsed * 1000.0, 3),
                        "response_bytes": response_bytes,
                        "client": f"{client[0]}:{client[1]}" if client else None,
                        "disconnected": disconnected or status == CLIENT_CLOSED_REQUEST,
                    }
                },
            )


metrics_router = APIRouter()


@metrics_router.get("/metrics", include_in_schema=False)
def metrics_endpoint(request: Request) -> Response:
    """Prometheus metrics of this process (text exposition format)."""
    metrics: Metrics = request.app.state.metrics
    return Response(content=metrics.render(), media_type=CONTENT_TYPE_LATEST)
