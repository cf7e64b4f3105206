"""FastAPI dependencies as ``Annotated`` aliases (override with ``app.dependency_overrides``).

Offers:

- `get_settings`, `SettingsDep`: the application's `Settings`.
- `get_store`, `StoreDep`: the open `service.storage.Store` (opened by the lifespan).
- `get_catalogue`, `CatalogueDep`: the settings, store, chunks and caches as one typed
  `service.catalogue.Catalogue`, built from the dependencies below (so an override of
  one of them holds for it too).
- `get_cache`, `CacheDep`: the in-memory cache of loaded estimators (`LoadedEstimatorCache`).
- `get_rigs`, `RigsDep`: the in-memory cache of rig values (`RigValueCache`).
- `get_metrics`, `MetricsDep`: the `service.observability.Metrics` of the application.
- `get_chunks`, `ChunksDep`: the `service.storage.chunks.ChunkStore` of stored objects.
- `get_objects`, `ObjectsDep`: the cache of opened objects (`OpenedObjectCache`).
- `Page`, `PageDep`: the ``limit`` and ``offset`` query parameters of a list (``limit``
  bounded by ``Settings.max_page_size``).
- `RigId`, `EstimatorId`, `ObjectId`: the ``rig_id``, ``estimator_id`` and ``object_id``
  path parameters.
- `HeavySlot`, `ImageWork`: the slots of the two families of costly operations, declared
  once per family (`service.families`): computing (``Settings.max_concurrent_heavy``:
  register, train, simulate, estimate) and image work (``Settings.image_max_concurrent``
  with the time budget ``image_request_timeout_s``: tiles, pixels, IIIF images; the
  image uploads take the same slot through `image_slot`). A request that finds no slot
  within the family's queue time answers 503 with ``Retry-After``.
  The slots themselves are `service.slots`'.
- `WriteAuth`, `ReadAuth`: dependencies (for ``dependencies=[...]``) that enforce the API
  key on state-changing requests and, when ``auth_reads`` is set, on reads.
- `ConditionalGet`: dependency (for ``dependencies=[...]``) that declares the
  ``If-None-Match`` header of a GET that can answer 304 (`service.conditional` answers
  it).

These dependencies only read application state, so they are ``async def``: FastAPI runs a
plain ``def`` dependency in the thread pool, and a hop there per dependency per request
cost the estimation endpoint about a fifth of its throughput (``python -m benchmarks.bench_http``).
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Header, Path, Query, Request

from service.arrays import read_body
from service.auth import require_read, require_write
from service.budget import time_budget
from service.catalogue import Catalogue, LoadedEstimatorCache, OpenedObjectCache, RigValueCache
from service.errors import ServiceUnavailable
from service.observability import Metrics
from service.schemas import MAX_PAGE_SIZE
from service.settings import Settings
from service.slots import heavy_slot_held, image_slot
from service.storage.base import Store
from service.storage.chunks import ChunkStore

__all__ = [
    "CacheDep",
    "CatalogueDep",
    "ChunksDep",
    "ConditionalGet",
    "EstimatorId",
    "HeavySlot",
    "ImageWork",
    "MetricsDep",
    "ObjectId",
    "ObjectsDep",
    "Page",
    "PageDep",
    "ReadAuth",
    "RigId",
    "RigsDep",
    "SettingsDep",
    "StoreDep",
    "WriteAuth",
    "get_cache",
    "get_catalogue",
    "get_chunks",
    "get_metrics",
    "get_objects",
    "get_page",
    "get_rigs",
    "get_settings",
    "get_store",
]


async def get_settings(request: Request) -> Settings:
    """Return the settings the application was created with."""
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    """Return the open store; 503 if the lifespan has not opened it (or closed it)."""
    store = getattr(request.app.state, "store", None)
    if store is None:
        raise ServiceUnavailable("the store is not open (the service is starting or stopping)")
    return store


async def get_cache(request: Request) -> LoadedEstimatorCache:
    """Return the application's estimator cache."""
    return request.app.state.cache


async def get_rigs(request: Request) -> RigValueCache:
    """Return the application's cache of rig values."""
    return request.app.state.rigs


async def get_metrics(request: Request) -> Metrics:
    """Return the application's Prometheus metrics."""
    return request.app.state.metrics


async def get_chunks(request: Request) -> ChunkStore:
    """Return the chunk store of objects; 503 if the lifespan has not opened it."""
    chunks = getattr(request.app.state, "chunks", None)
    if chunks is None:
        raise ServiceUnavailable("the object store is not open (the service is starting)")
    return chunks


async def get_objects(request: Request) -> OpenedObjectCache:
    """Return the application's cache of opened objects."""
    return request.app.state.objects


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
CacheDep = Annotated[LoadedEstimatorCache, Depends(get_cache)]
RigsDep = Annotated[RigValueCache, Depends(get_rigs)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
ChunksDep = Annotated[ChunkStore, Depends(get_chunks)]
ObjectsDep = Annotated[OpenedObjectCache, Depends(get_objects)]


async def get_catalogue(
    settings: SettingsDep,
    store: StoreDep,
    chunks: ChunksDep,
    estimators: CacheDep,
    rigs: RigsDep,
    objects: ObjectsDep,
) -> Catalogue:
    """Return the application's stores and caches as one typed value."""
    return Catalogue(settings, store, chunks, estimators, rigs, objects)


CatalogueDep = Annotated[Catalogue, Depends(get_catalogue)]

_PageLimit = Annotated[
    int,
    Query(
        ge=1,
        le=MAX_PAGE_SIZE,
        description=(
            "Most items to return (50 by default); a server configured with a smaller "
            "max_page_size returns at most that many (the page's limit says how many)."
        ),
    ),
]
_PageOffset = Annotated[int, Query(ge=0, le=2**62, description="Items to skip, oldest first.")]


@dataclass(frozen=True)
class Page:
    """The page a list request asks for.

    Attributes
    ----------
    limit : int
        Most items to return (1 to ``max_page_size``).
    offset : int
        Items to skip, oldest first.
    """

    limit: int
    offset: int


async def get_page(settings: SettingsDep, limit: _PageLimit = 50, offset: _PageOffset = 0) -> Page:
    """Return the requested page, its ``limit`` clamped to ``max_page_size``."""
    return Page(min(limit, settings.max_page_size), offset)


PageDep = Annotated[Page, Depends(get_page)]

#: ``{rig_id}`` in a path.
RigId = Annotated[
    str, Path(description="The rig's id (from POST /v1/rigs).", min_length=1, max_length=128)
]
#: ``{estimator_id}`` in a path.
EstimatorId = Annotated[
    str,
    Path(
        description="The estimator's id (from POST /v1/rigs/{rig_id}/estimators).",
        min_length=1,
        max_length=128,
    ),
]

#: ``{object_id}`` in a path.
ObjectId = Annotated[
    str,
    Path(description="The object's id (from POST /v1/objects).", min_length=1, max_length=128),
]


async def heavy_slot(
    request: Request,
    _body: Annotated[bytes, Depends(read_body)],
    _store: StoreDep,
) -> AsyncIterator[None]:
    """Hold one of ``max_concurrent_heavy`` slots of this worker while the request computes.

    Computing requests beyond the limit wait their turn, at most ``heavy_queue_timeout_s``
    (then 503), so a burst of trainings or large estimations cannot take every core and
    the memory of all at once. The slot is taken once the body is in and the store is at
    hand (both are dependencies of this one), so a slow client never holds one.
    """
    async with heavy_slot_held(request):
        yield


async def image_work(request: Request) -> AsyncIterator[None]:
    """Dependency of renderings: an image slot and the image time budget for the request.

    The work checks the budget at its steps (`service.budget.check_time`): past
    ``image_request_timeout_s`` it stops with a 413 problem.
    """
    settings = request.app.state.settings
    async with image_slot(request):
        with time_budget(settings.image_request_timeout_s, "image_request_timeout_s"):
            yield


#: Use as ``dependencies=[HeavySlot]`` on endpoints that compute (train, simulate, ...).
HeavySlot = Depends(heavy_slot)
#: Use as ``dependencies=[ImageWork]`` on renderings of stored objects (tiles, IIIF, ...).
ImageWork = Depends(image_work)
#: Use as ``dependencies=[WriteAuth]`` on endpoints that change state.
WriteAuth = Depends(require_write)
#: Use as ``dependencies=[ReadAuth]`` on reads and estimation.
ReadAuth = Depends(require_read)


async def _if_none_match(
    if_none_match: Annotated[
        str | None,
        Header(
            alias="If-None-Match",
            max_length=8192,
            description=(
                "ETags of representations the client holds (comma-separated, or *); when "
                "one matches, the answer is 304 Not Modified without a body."
            ),
        ),
    ] = None,
) -> None:
    """Declare ``If-None-Match`` (`service.conditional.conditional_response` answers it)."""


#: Use as ``dependencies=[ConditionalGet]`` on GETs that answer 304 for a matching ETag.
ConditionalGet = Depends(_if_none_match)
