"""A bounded, thread-safe LRU cache of loaded values (estimators, rigs) by id.

- `ValueCache(max_entries, max_bytes)`: the cache.
- `CacheStats`: its counters (for metrics).
- `array_nbytes(value)`: the default size measure (bytes of the NumPy arrays in a value).

The estimation hot path must not re-read and re-verify a matrix from the database on
every request, nor rebuild a rig from its definition. The API loads an estimator (and,
in a second cache, a rig) once through the cache::

    cache = ValueCache(max_entries=64, max_bytes=256 * 2**20)

    def load() -> Estimator:                       # runs only on a miss
        stored = store.get_estimator(estimator_id)  # arrays SHA-256-verified here, once
        return rebuild(stored)

    estimator = cache.get_or_load(estimator_id, load)

and forgets it when it is deleted::

    store.delete_estimator(estimator_id)
    cache.invalidate(estimator_id)

After a cascading rig delete, invalidate the rig's estimator ids (``invalidate_many``) or
``clear()`` the cache (deletes are rare; it refills from the store).

Behaviour:

- Bounded by entry count and by total size (``sizeof(value)``, by default the bytes of
  the NumPy arrays the value holds); the least recently used entries are evicted first.
  A single value larger than ``max_bytes`` is returned but not cached.
- Concurrent misses of one id run the loader once; the other callers wait for its result
  (or its exception, which is not cached).
- ``invalidate`` during a load makes that load's value not enter the cache.
- Values are shared between threads: they must be immutable (estimators are frozen and
  the store returns read-only arrays).
- The cache is per process. So that a delete answered by one worker holds in every
  other, a cache can follow a deletion counter of the store (`follow`,
  ``Store.deletions``): every lookup reads the counter first (one small read) and, when it
  has moved, forgets everything it holds before answering.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = ["CacheStats", "ValueCache", "array_nbytes"]

V = TypeVar("V")

_MAX_DEPTH = 6


def array_nbytes(value: Any) -> int:
    """Return the bytes held by the NumPy arrays inside ``value``.

    Walks arrays, mappings, lists, tuples, sets, dataclasses and objects' ``__dict__``
    (to a small depth, each object once).

    Parameters
    ----------
    value : object
        An estimator or any container of arrays.

    Returns
    -------
    int
        Sum of ``ndarray.nbytes`` (a view counts its base array once).
    """
    seen: set[int] = set()

    def walk(item: Any, depth: int) -> int:
        if isinstance(item, np.ndarray):
            base = item
            while isinstance(base.base, np.ndarray):
                base = base.base
            if id(base) in seen:
                return 0
            seen.add(id(base))
            return int(base.nbytes)
        if depth >= _MAX_DEPTH or item is None or isinstance(item, str | bytes | int | float):
            return 0
        if id(item) in seen:
            return 0
        seen.add(id(item))
        if isinstance(item, Mapping):
            return sum(walk(v, depth + 1) for v in item.values())
        if isinstance(item, list | tuple | set | frozenset):
            return sum(walk(v, depth + 1) for v in item)
        if dataclasses.is_dataclass(item) and not isinstance(item, type):
            return sum(walk(getattr(item, f.name), depth + 1) for f in dataclasses.fields(item))
        attributes = getattr(item, "__dict__", None)
        if isinstance(attributes, dict):
            return sum(walk(v, depth + 1) for v in attributes.values())
        return 0

    return walk(value, 0)


@dataclass(frozen=True)
class CacheStats:
    """Counters of a `ValueCache`.

    Attributes
    ----------
    entries, bytes : int
        What the cache holds now.
    max_entries, max_bytes : int
        Its bounds.
    hits, misses, loads, evictions, invalidations, oversized : int
        Lookups served from memory; lookups that were not; loader runs that succeeded;
        entries evicted to respect a bound; entries removed by ``invalidate``/``clear``;
        loaded values too large to cache.
    """

    entries: int
    bytes: int
    max_entries: int
    max_bytes: int
    hits: int
    misses: int
    loads: int
    evictions: int
    invalidations: int
    oversized: int


class _Loading:
    """A load in progress: its future and whether an invalidation hit it."""

    __slots__ = ("discard", "future")

    def __init__(self) -> None:
        self.future: Future[Any] = Future()
        self.discard = False


class ValueCache(Generic[V]):
    """Bounded, thread-safe LRU cache of loaded values (estimators, rigs), keyed by id.

    Parameters
    ----------
    max_entries : int
        Most values held (>= 0; 0 disables caching, every call loads).
    max_bytes : int
        Most total size held, as measured by ``sizeof`` (>= 0).
    sizeof : callable, optional
        ``sizeof(value) -> int`` bytes; default `array_nbytes`.
    """

    def __init__(
        self, max_entries: int, max_bytes: int, sizeof: Callable[[Any], int] = array_nbytes
    ) -> None:
        for name, bound in (("max_entries", max_entries), ("max_bytes", max_bytes)):
            if isinstance(bound, bool) or not isinstance(bound, int) or bound < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {bound!r}")
        self._max_entries = max_entries
        self._max_bytes = max_bytes
        self._sizeof = sizeof
        self._entries: OrderedDict[str, tuple[V, int]] = OrderedDict()
        self._bytes = 0
        self._loading: dict[str, _Loading] = {}
        self._lock = threading.Lock()
        self._hits = self._misses = self._loads = 0
        self._evictions = self._invalidations = self._oversized = 0
        self._deletions: Callable[[], int] | None = None
        self._seen_deletions: int | None = None

    def follow(self, deletions: Callable[[], int] | None) -> None:
        """Check ``deletions()`` (a counter of the store's deletions) before every lookup.

        Parameters
        ----------
        deletions : callable or None
            ``Store.deletions`` of the store the values come from; None stops following.
            When its value differs from the one seen at the last lookup, the cache is
            cleared first: whatever was deleted (by any process) is not served again.
        """
        with self._lock:
            self._deletions = deletions
            self._seen_deletions = None

    def _check_deletions(self) -> None:
        deletions = self._deletions
        if deletions is None:
            return
        current = deletions()
        if current == self._seen_deletions:
            return
        with self._lock:
            if current != self._seen_deletions:
                self._clear_locked()
                self._seen_deletions = current

    def get(self, estimator_id: str) -> V | None:
        """Return the cached value (marking it recently used), or None; never loads."""
        self._check_deletions()
        with self._lock:
            entry = self._entries.get(estimator_id)
            if entry is None:
                return None
            self._entries.move_to_end(estimator_id)
            self._hits += 1
            return entry[0]

    def get_or_load(self, estimator_id: str, loader: Callable[[], V]) -> V:
        """Return the cached value, or run ``loader()`` once, cache and return its value.

        Parameters
        ----------
        estimator_id : str
            The key.
        loader : callable
            ``loader() -> value``; called without the cache lock held. Its exceptions
            propagate (to every caller waiting on the same load) and nothing is cached.

        Returns
        -------
        value
            The cached or freshly loaded value.
        """
        self._check_deletions()
        with self._lock:
            entry = self._entries.get(estimator_id)
            if entry is not None:
                self._entries.move_to_end(estimator_id)
                self._hits += 1
                return entry[0]
            self._misses += 1
            loading = self._loading.get(estimator_id)
            owner = loading is None
            if owner:
                loading = self._loading[estimator_id] = _Loading()
        if not owner:
            return loading.future.result()
        try:
            value = loader()
            size = self._sizeof(value)
        except BaseException as exc:
            with self._lock:
                self._loading.pop(estimator_id, None)
            loading.future.set_exception(exc)
            raise
        with self._lock:
            self._loading.pop(estimator_id, None)
            self._loads += 1
            if not loading.discard:
                self._insert(estimator_id, value, size)
        loading.future.set_result(value)
        return value

    def _insert(self, estimator_id: str, value: V, size: int) -> None:
        # Caller holds the lock.
        if size > self._max_bytes:
            self._oversized += 1
            return
        if self._max_entries == 0:
            return
        previous = self._entries.pop(estimator_id, None)
        if previous is not None:
            self._bytes -= previous[1]
        self._entries[estimator_id] = (value, size)
        self._bytes += size
        while len(self._entries) > self._max_entries or self._bytes > self._max_bytes:
            _, (_, evicted_size) = self._entries.popitem(last=False)
            self._bytes -= evicted_size
            self._evictions += 1

    def invalidate(self, estimator_id: str) -> bool:
        """Forget one estimator (also a load of it in progress); return whether it was cached."""
        with self._lock:
            loading = self._loading.get(estimator_id)
            if loading is not None:
                loading.discard = True
            entry = self._entries.pop(estimator_id, None)
            if entry is None:
                return False
            self._bytes -= entry[1]
            self._invalidations += 1
            return True

    def invalidate_many(self, estimator_ids: Iterable[str]) -> int:
        """Forget several estimators; return how many were cached."""
        return sum(self.invalidate(estimator_id) for estimator_id in estimator_ids)

    def clear(self) -> None:
        """Forget everything (loads in progress do not enter the cache)."""
        with self._lock:
            self._clear_locked()

    def _clear_locked(self) -> None:
        for loading in self._loading.values():
            loading.discard = True
        self._invalidations += len(self._entries)
        self._entries.clear()
        self._bytes = 0

    def __contains__(self, estimator_id: object) -> bool:
        with self._lock:
            return estimator_id in self._entries

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def stats(self) -> CacheStats:
        """Return the current counters."""
        with self._lock:
            return CacheStats(
                entries=len(self._entries),
                bytes=self._bytes,
                max_entries=self._max_entries,
                max_bytes=self._max_bytes,
                hits=self._hits,
                misses=self._misses,
                loads=self._loads,
                evictions=self._evictions,
                invalidations=self._invalidations,
                oversized=self._oversized,
            )
