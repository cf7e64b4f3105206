"""Tests of the estimator LRU cache (`service.storage.cache`)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from service.storage import NotFoundError, StoredEstimator, StoredRig, open_store
from service.storage.cache import ValueCache, array_nbytes

THREADS = 8
WAIT_S = 10.0
KIB = 1024


class CountingLoader:
    """Loads an array of ``nbytes`` bytes for any key and counts the calls per key."""

    def __init__(self, nbytes: int = 8 * KIB) -> None:
        self.nbytes = nbytes
        self.calls: dict[str, int] = {}
        self._lock = threading.Lock()

    def __call__(self, key: str):  # type: ignore[no-untyped-def]
        def load() -> np.ndarray:
            with self._lock:
                self.calls[key] = self.calls.get(key, 0) + 1
            return np.zeros(self.nbytes, dtype=np.uint8)

        return load


class TestBounds:
    def test_least_recently_used_goes_first(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=2, max_bytes=10**9)
        loader = CountingLoader()
        cache.get_or_load("a", loader("a"))
        cache.get_or_load("b", loader("b"))
        cache.get_or_load("a", loader("a"))  # a is now more recent than b
        cache.get_or_load("c", loader("c"))
        assert "a" in cache
        assert "b" not in cache
        assert "c" in cache
        assert loader.calls == {"a": 1, "b": 1, "c": 1}
        stats = cache.stats()
        assert (stats.entries, stats.hits, stats.misses, stats.evictions) == (2, 1, 3, 1)

    def test_bytes_bound_evicts_until_it_fits(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=100, max_bytes=20 * KIB)
        loader = CountingLoader(nbytes=8 * KIB)
        for key in "abc":
            cache.get_or_load(key, loader(key))
        assert len(cache) == 2
        assert "a" not in cache
        assert cache.stats().bytes == 16 * KIB

    def test_value_larger_than_the_bound_is_returned_but_not_cached(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=10, max_bytes=4 * KIB)
        loader = CountingLoader(nbytes=8 * KIB)
        first = cache.get_or_load("big", loader("big"))
        assert first.nbytes == 8 * KIB
        cache.get_or_load("big", loader("big"))
        assert loader.calls["big"] == 2
        assert len(cache) == 0
        assert cache.stats().oversized == 2

    def test_zero_entries_disables_caching(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=0, max_bytes=10**9)
        loader = CountingLoader()
        cache.get_or_load("a", loader("a"))
        cache.get_or_load("a", loader("a"))
        assert loader.calls["a"] == 2

    @pytest.mark.parametrize(("max_entries", "max_bytes"), [(-1, 10), (1, -1), (1.5, 10)])
    def test_bad_bounds_are_refused(self, max_entries: object, max_bytes: object) -> None:
        with pytest.raises(ValueError, match="non-negative integer"):
            ValueCache(max_entries, max_bytes)  # type: ignore[arg-type]


class TestInvalidation:
    def test_invalidate_forces_a_reload(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=4, max_bytes=10**9)
        loader = CountingLoader()
        cache.get_or_load("a", loader("a"))
        assert cache.invalidate("a") is True
        assert cache.invalidate("a") is False
        assert cache.stats().bytes == 0
        cache.get_or_load("a", loader("a"))
        assert loader.calls["a"] == 2

    def test_invalidate_many_and_clear(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=4, max_bytes=10**9)
        loader = CountingLoader()
        for key in "abc":
            cache.get_or_load(key, loader(key))
        assert cache.invalidate_many(["a", "b", "zz"]) == 2
        assert len(cache) == 1
        cache.clear()
        assert len(cache) == 0
        assert cache.stats().bytes == 0

    def test_invalidation_during_a_load_keeps_the_value_out(self) -> None:
        cache: ValueCache[str] = ValueCache(max_entries=4, max_bytes=10**9)
        started, release = threading.Event(), threading.Event()

        def slow_load() -> str:
            started.set()
            assert release.wait(WAIT_S)
            return "loaded before the delete"

        with ThreadPoolExecutor(1) as pool:
            future = pool.submit(cache.get_or_load, "a", slow_load)
            assert started.wait(WAIT_S)
            cache.invalidate("a")
            release.set()
            assert future.result(WAIT_S) == "loaded before the delete"
        assert "a" not in cache

    def test_store_delete_then_invalidate(self, tmp_path: Path) -> None:
        cache: ValueCache[StoredEstimator] = ValueCache(max_entries=4, max_bytes=10**9)
        with open_store(tmp_path) as store:
            store.put_rig(StoredRig("rig", None, {}, "", np.eye(3)))
            store.put_estimator(StoredEstimator("est", "rig", {}, {}, "", {"W": np.eye(3)}))
            loaded = cache.get_or_load("est", lambda: store.get_estimator("est"))
            np.testing.assert_array_equal(loaded.arrays["W"], np.eye(3))
            store.delete_estimator("est")
            assert cache.get_or_load("est", lambda: store.get_estimator("est")) is loaded
            cache.invalidate("est")
            with pytest.raises(NotFoundError):
                cache.get_or_load("est", lambda: store.get_estimator("est"))

    def test_a_deletion_counter_bump_reloads_what_it_followed(self, tmp_path: Path) -> None:
        # another worker's delete reaches this cache only through the store's counter:
        # every lookup, get_or_load included, reads it before answering from memory
        cache: ValueCache[StoredEstimator] = ValueCache(max_entries=4, max_bytes=10**9)
        loads: list[str] = []

        def load(estimator_id: str) -> StoredEstimator:
            loads.append(estimator_id)
            return store.get_estimator(estimator_id)

        with open_store(tmp_path) as store, open_store(tmp_path) as other_worker:
            store.put_rig(StoredRig("rig", None, {}, "", np.eye(3)))
            for estimator_id in ("est", "gone"):
                store.put_estimator(
                    StoredEstimator(estimator_id, "rig", {}, {}, "", {"W": np.eye(3)})
                )
            cache.follow(store.deletions)
            first = cache.get_or_load("est", lambda: load("est"))
            assert cache.get_or_load("est", lambda: load("est")) is first
            assert loads == ["est"]
            other_worker.delete_estimator("gone")  # the counter moves; "est" is unchanged
            again = cache.get_or_load("est", lambda: load("est"))
            assert loads == ["est", "est"] and again is not first
            other_worker.delete_estimator("est")
            with pytest.raises(NotFoundError):
                cache.get_or_load("est", lambda: load("est"))


class TestConcurrency:
    def test_concurrent_misses_load_once(self) -> None:
        cache: ValueCache[object] = ValueCache(max_entries=4, max_bytes=10**9)
        barrier = threading.Barrier(THREADS)
        release = threading.Event()
        calls = []

        def load() -> object:
            calls.append(1)
            assert release.wait(WAIT_S)
            return object()

        def get(_: int) -> object:
            barrier.wait()
            return cache.get_or_load("a", load)

        with ThreadPoolExecutor(THREADS) as pool:
            futures = [pool.submit(get, index) for index in range(THREADS)]
            # Release the load only once every thread has missed and is waiting on it.
            deadline = time.monotonic() + WAIT_S
            while cache.stats().misses < THREADS and time.monotonic() < deadline:
                time.sleep(0.001)
            release.set()
            values = [future.result(WAIT_S) for future in futures]
        assert len(calls) == 1
        assert cache.stats().misses == THREADS
        assert all(value is values[0] for value in values)

    def test_a_failed_load_reaches_every_waiter_and_is_not_cached(self) -> None:
        cache: ValueCache[str] = ValueCache(max_entries=4, max_bytes=10**9)
        started, release = threading.Event(), threading.Event()

        def failing_load() -> str:
            started.set()
            assert release.wait(WAIT_S)
            raise NotFoundError("estimator", "a")

        with ThreadPoolExecutor(2) as pool:
            owner = pool.submit(cache.get_or_load, "a", failing_load)
            assert started.wait(WAIT_S)
            waiter = pool.submit(cache.get_or_load, "a", failing_load)
            release.set()
            for future in (owner, waiter):
                with pytest.raises(NotFoundError):
                    future.result(WAIT_S)
        assert "a" not in cache
        assert cache.get_or_load("a", lambda: "second try") == "second try"

    def test_many_keys_from_many_threads_respect_the_bounds(self) -> None:
        cache: ValueCache[np.ndarray] = ValueCache(max_entries=5, max_bytes=32 * KIB)
        loader = CountingLoader(nbytes=4 * KIB)

        def work(index: int) -> int:
            key = f"k{index % 11}"
            return cache.get_or_load(key, loader(key)).nbytes

        with ThreadPoolExecutor(THREADS) as pool:
            assert set(pool.map(work, range(400))) == {4 * KIB}
        stats = cache.stats()
        assert stats.entries <= 5
        assert stats.bytes == stats.entries * 4 * KIB
        assert stats.hits + stats.misses == 400


@dataclass(frozen=True)
class _Value:
    W: np.ndarray
    parts: dict[str, np.ndarray]
    label: str


class TestArrayNbytes:
    def test_counts_nested_arrays_and_views_once(self) -> None:
        W = np.zeros((10, 7))
        value = _Value(W=W, parts={"b": np.zeros(10), "view": W[:2]}, label="x")
        assert array_nbytes(value) == W.nbytes + 10 * 8

    def test_objects_without_arrays_are_free(self) -> None:
        assert array_nbytes({"a": 1, "b": "text", "c": None}) == 0
