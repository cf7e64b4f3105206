"""The FastAPI application: `create_app(settings)` and the factory `get_app` for the server.

Offers:

- `create_app(settings=None)`: build an application. Its lifespan opens the store
  (`service.storage.open_store` on ``settings.database_url``, ``settings.store_url`` or
  ``settings.data_dir``), has the rig, estimator and object caches follow deletes made
  by other processes (`Store.deletions`) and closes the store on shutdown; it
  creates the caches and the metrics, installs the problem+json error handlers, the
  request middleware (request id, JSON access log, metrics, CORS and HEAD of the image
  services, API keys, body limit) and the routers
  under ``/v1``, plus ``GET /metrics``.
- `get_app()`: ``create_app(Settings())`` from the ``BRDF_*`` environment, in a process
  whose allocator keeps large blocks (`service.allocator`); the import
  string ``service.app:get_app`` is what ``python -m service`` hands to uvicorn
  (``factory=True``), so there is no module-level application object.
- `health_router`: ``GET /v1/health`` (liveness) and ``GET /v1/ready`` (readiness: the
  store answers).
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel, Field

from service import __doc__ as service_doc
from service.allocator import keep_large_allocations
from service.arrays import OrjsonResponse
from service.auth import (
    AuthMiddleware,
    check_open_writes,
    require_read,
    require_write,
    warn_if_open,
)
from service.catalogue import LoadedEstimatorCache, OpenedObjectCache, RigValueCache
from service.cors import CrossOriginReads
from service.deps import StoreDep, get_store
from service.docs import docs_router
from service.errors import install_error_handlers, problem_responses
from service.estimators.router import estimator_router, rig_estimators_router
from service.images.router import router as images_router
from service.limits import BodyLimitMiddleware
from service.objects.building import resume_builds, stop_builds
from service.objects.router import router as objects_router
from service.objects.service import sweep_orphans
from service.observability import (
    Metrics,
    RequestContextMiddleware,
    configure_logging,
    metrics_router,
)
from service.openapi_parts import complete_openapi
from service.priors.router import router as priors_router
from service.rigs.router import router as rigs_router
from service.rti.router import router as rti_router
from service.settings import Settings
from service.storage import open_store
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore
from service.viewer import ViewerApp, default_vendor_dir

__all__ = ["API_PREFIX", "create_app", "get_app", "health_router"]

API_PREFIX = "/v1"
API_VERSION = "1.0.0"

logger = logging.getLogger("service.app")


class Health(BaseModel):
    """Liveness or readiness of the service."""

    status: str = Field(description="'ok' when alive (health) or ready (ready).", max_length=16)


health_router = APIRouter(tags=["health"])


@health_router.get(
    "/health",
    operation_id="health",
    summary="Liveness",
    response_model=Health,
    response_class=OrjsonResponse,
)
def health() -> Health:
    """The process is alive and serving HTTP (does not touch the store)."""
    return Health(status="ok")


@health_router.get(
    "/ready",
    operation_id="ready",
    summary="Readiness",
    response_model=Health,
    response_class=OrjsonResponse,
    responses=problem_responses({503: "The store is not open or does not answer."}),
)
def ready(store: StoreDep) -> Health:
    """The store is open and answers; 503 problem otherwise."""
    store.ping()
    return Health(status="ok")


def _openapi(app: FastAPI) -> dict[str, Any]:
    """The OpenAPI document, completed by `service.openapi_parts.complete_openapi`.

    That adds the schemas of bodies endpoints parse themselves, the `Problem` of every
    error, the response headers, the bearer scheme on writes and the default server.
    """
    if app.openapi_schema is None:
        schema = get_openapi(
            title=app.title,
            version=app.version,
            description=app.description,
            routes=app.routes,
        )
        app.openapi_schema = complete_openapi(
            schema,
            app.routes,
            write_auth=require_write,
            store=get_store,
            read_auth=require_read,
        )
    return app.openapi_schema


def _body_limit_overrides(settings: Settings) -> list[tuple[str, int, str]]:
    """The two image endpoints (multipart stacks) have their own, larger body limit."""
    images = rf"^{API_PREFIX}/(estimators/[^/]+/(estimate/images|relight)|objects)/?$"
    return [(images, settings.image_max_body_bytes, "image_max_body_bytes")]


#: The image services archive viewers read from other origins (tiles and IIIF).
_CROSS_ORIGIN_READS = (rf"^{API_PREFIX}/objects/[^/]+/(tiles|iiif|rti)(/|$)",)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the application.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to ``Settings()`` (the ``BRDF_*`` environment).

    Returns
    -------
    FastAPI
        The store is opened when the application starts (lifespan) and closed when it
        stops; ``app.state`` holds ``settings``, ``store``, ``cache`` (estimators), ``rigs``
        and ``metrics``.
    """
    settings = settings if settings is not None else Settings()
    configure_logging()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        check_open_writes(settings)  # also when uvicorn is started on the factory directly
        location = settings.store_location()
        store = open_store(location, **settings.store_options())
        app.state.store = store
        try:
            chunks = ChunkStore(settings.chunk_location)
            orphans = sweep_orphans(store, chunks)
        except BaseException:
            store.close()
            raise
        app.state.chunks = chunks
        # A delete answered by any worker (or replica) empties every worker's caches before
        # they serve: SQLite reads its counter row, PostgreSQL a counter its LISTEN thread
        # moves (no query; after a reconnect it moves too, so deletes missed are made good).
        for cached in (app.state.cache, app.state.rigs, app.state.objects):
            cached.follow(store.deletions)
        warn_if_open(settings)
        logger.info("store open: %r, object chunks at %s", store, chunks.root)
        if orphans:
            logger.warning("removed %d chunk group(s) of unfinished uploads", len(orphans))
        resumed = resume_builds(store, chunks, app.state.objects)
        if resumed:
            logger.warning("resumed building the pyramids of %d object(s)", len(resumed))
        try:
            yield
        finally:
            stop_builds(store)  # before the store closes (a restart resumes them)
            app.state.store = None
            app.state.chunks = None
            for cached in (app.state.cache, app.state.rigs, app.state.objects):
                cached.follow(None)
                cached.clear()
            store.close()
            logger.info("store closed")

    app = FastAPI(
        title="BRDF estimation service",
        version=API_VERSION,
        description=(service_doc or "").strip(),
        lifespan=lifespan,
        default_response_class=OrjsonResponse,
        # FastAPI's /docs and /redoc load their files from a CDN: /docs is service.docs.
        docs_url=None,
        redoc_url=None,
    )
    cache: LoadedEstimatorCache = ValueCache(
        max_entries=settings.estimator_cache_size, max_bytes=settings.estimator_cache_bytes
    )
    # Rig values share the estimators' bounds (a rig's H is no larger than its W).
    rigs: RigValueCache = ValueCache(
        max_entries=settings.estimator_cache_size, max_bytes=settings.estimator_cache_bytes
    )
    metrics = Metrics(cache)
    app.state.settings = settings
    app.state.store = None
    app.state.chunks = None
    app.state.cache = cache
    app.state.rigs = rigs
    # opened objects hold no arrays (their chunks are read per request): bound by count
    objects: OpenedObjectCache = ValueCache(
        max_entries=settings.object_cache_size, max_bytes=1 << 62, sizeof=lambda _: 0
    )
    app.state.objects = objects
    app.state.metrics = metrics

    install_error_handlers(app)
    # Added innermost first: RequestContext wraps BodyLimit so 413s are logged and counted.
    app.add_middleware(
        BodyLimitMiddleware,
        max_bytes=settings.max_body_bytes,
        overrides=_body_limit_overrides(settings),
        json_max_bytes=settings.max_json_body_bytes,
        idle_timeout_s=settings.body_idle_timeout_s,
        total_timeout_s=settings.body_timeout_s,
    )
    # Keys are checked from the route before any body is read (a 401 costs no parsing).
    app.add_middleware(AuthMiddleware, application=app, settings=settings)
    # Outside Auth: preflights never carry a key, and a HEAD is checked as its GET.
    app.add_middleware(CrossOriginReads, patterns=_CROSS_ORIGIN_READS)
    app.add_middleware(RequestContextMiddleware, metrics=metrics)

    app.include_router(health_router, prefix=API_PREFIX)
    app.include_router(rigs_router, prefix=API_PREFIX)
    app.include_router(rig_estimators_router, prefix=API_PREFIX)
    app.include_router(estimator_router, prefix=API_PREFIX)
    app.include_router(images_router, prefix=API_PREFIX)
    app.include_router(objects_router, prefix=API_PREFIX)
    app.include_router(rti_router, prefix=API_PREFIX)
    app.include_router(priors_router, prefix=API_PREFIX)
    app.include_router(metrics_router)
    app.include_router(docs_router)
    app.mount("/viewer", ViewerApp(settings.viewer_vendor_dir or default_vendor_dir()))

    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def get_app() -> FastAPI:
    """Application factory for uvicorn (``service.app:get_app``, ``factory=True``).

    Runs in each server worker, so it also tunes that process's allocator
    (`service.allocator.keep_large_allocations`: no page faults per large answer).
    """
    keep_large_allocations()
    return create_app(Settings())
