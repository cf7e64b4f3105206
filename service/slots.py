"""The slots of a worker's costly work: at most so many at once, the others wait a while.

Two families of operations share a worker's cores and memory (`service.families`):
computing (register, train, simulate, estimate: ``Settings.max_concurrent_heavy`` slots)
and image work (uploads of image stacks, tiles, pixels and IIIF images of objects:
``Settings.image_max_concurrent`` slots). A request waits for a slot at most its
family's queue time (``heavy_queue_timeout_s``, ``image_queue_timeout_s``); then it is
refused with a 503 problem and ``Retry-After``, so a burst cannot pile up requests (and
their bodies) without bound.

Offers:

- `heavy_slots(app)`, `image_slots(app)`: the application's limiters (made on first use,
  in its event loop).
- `heavy_slot_held(request)`, `image_slot(request)`: async context managers that hold one
  slot of the family while the block runs.

A module of its own (anyio and the error types only), so that every layer that takes a
slot (`service.deps`, `service.intake`) imports it without a cycle.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio
from starlette.requests import Request

from service.errors import ServiceUnavailable

__all__ = ["heavy_slot_held", "heavy_slots", "image_slot", "image_slots"]

#: Seconds a refused request is told to wait before it tries again (``Retry-After``).
_RETRY_AFTER_S = 2


def heavy_slots(app: Any) -> anyio.CapacityLimiter:
    """The application's ``max_concurrent_heavy`` computing slots (made on first use)."""
    slots = getattr(app.state, "heavy_slots", None)
    if slots is None:
        total = app.state.settings.max_concurrent_heavy
        slots = app.state.heavy_slots = anyio.CapacityLimiter(total)
    return slots


def image_slots(app: Any) -> anyio.Semaphore:
    """The application's ``image_max_concurrent`` image slots (made on first use)."""
    slots = getattr(app.state, "image_slots", None)
    if slots is None:
        slots = app.state.image_slots = anyio.Semaphore(app.state.settings.image_max_concurrent)
    return slots


async def _acquire(acquire: Any, wait_s: float, what: str, setting: str) -> None:
    """Wait at most ``wait_s`` for a slot; then a 503 problem with ``Retry-After``."""
    try:
        with anyio.fail_after(wait_s):
            await acquire()
    except TimeoutError:
        raise ServiceUnavailable(
            f"every {what} slot of this worker stayed busy for {wait_s:g} s (setting "
            f"{setting}, env BRDF_{setting.upper()}); retry later",
            retry_after_s=_RETRY_AFTER_S,
            setting=setting,
        ) from None


@asynccontextmanager
async def heavy_slot_held(request: Request) -> AsyncIterator[None]:
    """Hold one of ``max_concurrent_heavy`` computing slots (503 after its queue time)."""
    slots = heavy_slots(request.app)
    wait_s = request.app.state.settings.heavy_queue_timeout_s
    await _acquire(slots.acquire, wait_s, "computing", "heavy_queue_timeout_s")
    try:
        yield
    finally:
        slots.release()


@asynccontextmanager
async def image_slot(request: Request) -> AsyncIterator[None]:
    """Hold one of ``image_max_concurrent`` image slots (503 after ``image_queue_timeout_s``).

    The one slot of image work: uploads of image stacks (`service.intake`) and the
    renderings of stored objects (`service.deps.ImageWork`) take turns on it, so the
    memory of concurrent image work stays bounded.
    """
    slots = image_slots(request.app)
    wait_s = request.app.state.settings.image_queue_timeout_s
    await _acquire(slots.acquire, wait_s, "image", "image_queue_timeout_s")
    try:
        yield
    finally:
        slots.release()
