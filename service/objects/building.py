"""An object's pyramid, built behind its upload: full resolution is viewable first.

An upload (`service.objects.service.create_object`) writes part of its pyramid
(`service.objects.pyramid`) before its row is stored: full resolution, the exposure
level (the one of at most 256 px a side that ``scale=auto`` measures, computed in one
pass, `pyramid.direct_level`) and the levels below it. The row names those and the
checksums of their chunks only. The levels in between are then built here, on a thread,
finest first: each is written
under an array name unique to its build, and only then named by the row (one compare
and set, `service.storage.base.Store.update_object`), so no request ever reads a level
half written and a crash mid-build leaves a row naming only chunks that exist. A
service that starts resumes the builds of rows whose pyramid is incomplete
(`resume_builds`); two workers resuming the same object write different arrays, and
the one whose update is second removes its own.

A tile or IIIF region of a level not built yet is answered ``503`` with ``Retry-After``
(`LevelNotBuilt`, docs/http.md "Objects").

- `first_levels(v, dtype)`: the arrays an upload writes and the metadata naming them.
- `level_arrays(metadata)`: level -> array name of the levels a row names;
  `row_moved(store, stored)`: whether another worker's build named more since.
- `start_build(store, chunks, objects, stored, v)`, `build_levels(...)`, `resume_builds(...)`;
  `stop_build(store, object_id)` (before a delete), `stop_builds(store)` (at shutdown).
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from service.errors import ServiceUnavailable
from service.objects.pyramid import (
    coarser_levels,
    direct_level,
    halve,
    level_name,
    max_level_of,
)
from service.objects.schemas import TILE_SIZE
from service.storage.base import NotFoundError, Store, StoredObject
from service.storage.cache import ValueCache
from service.storage.chunks import ChunkStore

__all__ = [
    "EXPOSURE_LEVEL",
    "LevelNotBuilt",
    "build_levels",
    "first_levels",
    "level_arrays",
    "resume_builds",
    "row_moved",
    "start_build",
    "stop_build",
    "stop_builds",
]

logger = logging.getLogger(__name__)

#: Auto exposure is measured on the level of at most 2**8 = 256 pixels a side.
EXPOSURE_LEVEL = 8
_UPDATE_ATTEMPTS = 20
"""Compare-and-set attempts of one level against other builders' updates of the row."""


class LevelNotBuilt(ServiceUnavailable):
    """A level of an object's pyramid is still being built; retry after ``Retry-After``."""

    slug = "level-not-built"
    title = "Level not built yet"

    def __init__(self, object_id: str, level: int, built: list[int]) -> None:
        super().__init__(
            f"level {level} of object {object_id} is still being built (its pyramid is "
            f"built after the upload, full resolution first); levels {built} are served "
            "now: retry after Retry-After seconds",
            level=level,
            levels=built,
        )


#: Seconds between looks at the row of an object whose pyramid is still being built.
_ROW_RECHECK_S = 0.5
_checked: dict[tuple[int, str], float] = {}


def row_moved(store: Store, stored: StoredObject) -> bool:
    """Whether the row of an object whose pyramid is being built (by any worker) names
    more levels than ``stored`` (looked at most every `_ROW_RECHECK_S` per object)."""
    key, now = (id(store), stored.id), time.monotonic()
    if now - _checked.get(key, 0.0) < _ROW_RECHECK_S:
        return False
    _checked[key] = now
    try:
        return store.get_object(stored.id).metadata != stored.metadata
    except NotFoundError:
        return True


def level_arrays(metadata: Mapping[str, Any]) -> dict[int, str]:
    """Level -> array name of the levels a row names (every level for older rows)."""
    named = metadata.get("level_arrays")
    if named is None:
        return {level: level_name(level) for level in range(int(metadata["max_level"]) + 1)}
    return {int(level): str(name) for level, name in named.items()}


def exposure_level(max_level: int) -> int:
    """The level auto exposure is measured on."""
    return min(max_level, EXPOSURE_LEVEL)


def first_levels(
    v: np.ndarray, dtype: np.dtype[Any]
) -> tuple[list[tuple[str, np.ndarray, tuple[int, ...]]], dict[str, str]]:
    """What an upload writes: full resolution, the exposure level and every level below it.

    Full resolution keeps integer frames in their dtype (unsigned integers, read as
    float32 exactly: `service.images.pipeline.kept_frames`), other values are ``dtype``,
    as every level below. The exposure level is computed from full resolution in one pass
    (`service.objects.pyramid.direct_level`); those below it are its 2 x 2 means (at most
    256 px a side: they cost nothing). The levels in between are `build_levels`'s.

    Returns
    -------
    arrays : list of (name, array, chunks)
        For `service.storage.chunks.ChunkStore.write`.
    names : dict of str to str
        The row's ``level_arrays`` (level, as a string, -> array name).
    """
    height, width, channels, m = v.shape
    top = max_level_of(width, height)
    chunks = (TILE_SIZE, TILE_SIZE, channels, m)
    full = v if v.dtype.kind == "u" else v.astype(dtype, copy=False)
    arrays = [(level_name(top), full, chunks)]
    current = direct_level(v, exposure_level(top)) if top > 0 else None
    for level in range(exposure_level(top), -1, -1):
        if level != top and current is not None:
            arrays.append((level_name(level), current.astype(dtype, copy=False), chunks))
        if level > 0 and current is not None:
            current = halve(current)
    return arrays, {name[len("level_") :]: name for name, _, _ in arrays}


class _Build:
    """A build running on a thread of this process, and how to stop it."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None


#: Builds of this process by (store, object id): several applications may share it.
_builds: dict[tuple[int, str], _Build] = {}
_builds_lock = threading.Lock()


def start_build(
    store: Store,
    chunks: ChunkStore,
    objects: ValueCache[Any],
    stored: StoredObject,
    v: np.ndarray | None = None,
) -> threading.Thread | None:
    """Build the missing levels of an object on a daemon thread (None: nothing missing,
    or this process builds it already)."""
    if len(level_arrays(stored.metadata)) == int(stored.metadata["max_level"]) + 1:
        return None
    build = _Build()
    key = (id(store), stored.id)
    with _builds_lock:
        if key in _builds:
            return None
        _builds[key] = build
    build.thread = threading.Thread(
        target=_build_logged,
        args=(store, chunks, objects, stored, v, build),
        name=f"pyramid-{stored.id[:12]}",
        daemon=True,
    )
    build.thread.start()
    return build.thread


def stop_build(store: Store, object_id: str) -> None:
    """Stop this process's build of an object (before it is deleted) and wait for it."""
    with _builds_lock:
        build = _builds.get((id(store), object_id))
    if build is not None and build.thread is not None:
        build.stop.set()
        build.thread.join()


def stop_builds(store: Store) -> None:
    """Stop every build of this process on a store (a service shutting down; a restart
    resumes them)."""
    with _builds_lock:
        ids = [object_id for owner, object_id in _builds if owner == id(store)]
    for object_id in ids:
        stop_build(store, object_id)


def _build_logged(
    store: Store,
    chunks: ChunkStore,
    objects: ValueCache[Any],
    stored: StoredObject,
    v: np.ndarray | None,
    build: _Build,
) -> None:
    try:
        build_levels(store, chunks, objects, stored, v, build.stop)
    except Exception:  # a thread's error would be lost: log it (a restart resumes)
        logger.exception("building the pyramid of object %s failed", stored.id)
    finally:
        with _builds_lock:
            _builds.pop((id(store), stored.id), None)


def build_levels(
    store: Store,
    chunks: ChunkStore,
    objects: ValueCache[Any],
    stored: StoredObject,
    v: np.ndarray | None = None,
    stop: threading.Event | None = None,
) -> list[int]:
    """Write the levels the row does not name, each named by the row once written.

    Parameters
    ----------
    v : (H, W, C, m) ndarray, optional
        Full resolution as stored (read from the chunks when not given).
    stop : threading.Event, optional
        Set: return before the next level.

    Returns
    -------
    list of int
        The levels this call stored (not those another builder stored first).
    """
    metadata = stored.metadata
    named = level_arrays(metadata)
    group = chunks.open(stored.location, stored.checksums, stored.id)
    top = int(metadata["max_level"])
    if v is None:
        v = np.asarray(group[named[top]][...])
    known = {level: np.asarray(group[name][...]) for level, name in named.items() if level != top}
    dtype = np.dtype(metadata["dtype"])
    token = secrets.token_hex(4)
    built = []
    for level, array in coarser_levels(v, dtype, known):
        if stop is not None and stop.is_set():
            return built
        name = f"{level_name(level)}-{token}"
        sums = chunks.add(stored.location, [(name, array, (TILE_SIZE, TILE_SIZE, *v.shape[2:]))])
        stored_level = _name_level(store, stored, level, name, sums)
        if stored_level is None:  # the object was deleted meanwhile
            chunks.delete(stored.location)
            return built
        if stored_level:
            built.append(level)
        else:
            chunks.remove_array(stored.location, name)
        objects.invalidate(stored.id)
    return built


def _name_level(
    store: Store, stored: StoredObject, level: int, name: str, sums: Mapping[str, str]
) -> bool | None:
    """Name a written level in the row: True; False if another builder named it; None if
    the row is gone."""
    for _ in range(_UPDATE_ATTEMPTS):
        try:
            row = store.get_object(stored.id)
        except NotFoundError:
            return None
        if row.location != stored.location:
            return None
        named = dict(row.metadata.get("level_arrays") or {})
        if str(level) in named:
            return False
        named[str(level)] = name
        metadata = {**row.metadata, "level_arrays": named}
        if store.update_object(row.id, row.metadata, metadata, {**row.checksums, **sums}):
            return True
    return False


def resume_builds(store: Store, chunks: ChunkStore, objects: ValueCache[Any]) -> list[str]:
    """Start the builds of every stored object whose pyramid is incomplete (at start-up)."""
    started, offset = [], 0
    while True:
        items, total = store.list_objects(100, offset)
        for item in items:
            named = level_arrays(item.metadata)
            if len(named) < int(item.metadata["max_level"]) + 1:
                thread = start_build(store, chunks, objects, store.get_object(item.id))
                if thread is not None:
                    started.append(item.id)
        offset += len(items)
        if not items or offset >= total:
            return started
