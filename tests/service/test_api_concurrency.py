"""Concurrent registration and training of the same thing: one stored row, one id.

Each test proves that its requests overlapped: the racing requests meet at a barrier
inside the service (in a store call, or in the store dependency every request passes),
which only opens when all of them are in flight at once. Requests served one after
another would never fill it, and the test would fail on the barrier's timeout.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import anyio
import pytest
from fastapi import Request
from fastapi.testclient import TestClient

from service.deps import get_store
from tests.service.conftest import WIENER_REQUEST, ClientFactory, both_stores, small_rig

#: Every test here runs on SQLite and on PostgreSQL.
pytestmark = both_stores

ROUNDS = 4
#: Seconds the racing requests wait for each other before the test fails.
MEETING_TIMEOUT_S = 20.0


class _MeetingStore:
    """The application's store, whose next ``parties`` calls of one method meet.

    They meet before the call (``put_*``: all reach the store before any writes) or
    after it (``get_*``: all have looked before any goes on).

    Every call is counted by method name, so a test can tell which path ran (e.g. both
    racing registrations reached ``put_rig``: the store's conflict handling decided).
    """

    def __init__(self, store: Any) -> None:
        self._store = store
        self._lock = threading.Lock()
        self._method: str | None = None
        self._barrier: threading.Barrier | None = None
        self._after = False
        self._remaining = 0
        self.calls: Counter[str] = Counter()

    def expect(self, method: str, barrier: threading.Barrier, *, after: bool = False) -> None:
        """Make the next ``barrier.parties`` calls of ``method`` wait for each other."""
        with self._lock:
            self._method, self._barrier, self._remaining = method, barrier, barrier.parties
            self._after = after

    def __getattr__(self, name: str) -> Any:
        attribute = getattr(self._store, name)
        if not callable(attribute):
            return attribute

        def call(*args: Any, **kwargs: Any) -> Any:
            with self._lock:
                self.calls[name] += 1
                barrier = None
                if name == self._method and self._remaining > 0:
                    self._remaining -= 1
                    barrier = self._barrier
                after = self._after
            if barrier is None:
                return attribute(*args, **kwargs)
            if not after:
                barrier.wait()  # BrokenBarrierError if the others never come
                return attribute(*args, **kwargs)
            try:
                return attribute(*args, **kwargs)
            finally:
                barrier.wait()

        return call


def _meeting_store(client: TestClient) -> _MeetingStore:
    store = _MeetingStore(client.app.state.store)
    client.app.state.store = store
    return store


class _Arrivals:
    """A store dependency that lets requests through once ``barrier.parties`` arrived.

    The wait runs in a worker thread, so the event loop keeps accepting the others; one
    barrier may be shared by several applications (workers).
    """

    def __init__(self, barrier: threading.Barrier) -> None:
        self._barrier = barrier
        self.arrived = 0

    async def __call__(self, request: Request) -> Any:
        self.arrived += 1
        await anyio.to_thread.run_sync(self._barrier.wait)
        return request.app.state.store


def _arrivals(clients: Sequence[TestClient], parties: int) -> list[_Arrivals]:
    barrier = threading.Barrier(parties, timeout=MEETING_TIMEOUT_S)
    arrivals = []
    for client in clients:
        arrival = _Arrivals(barrier)
        client.app.dependency_overrides[get_store] = arrival
        arrivals.append(arrival)
    return arrivals


def _race(calls: list[Callable[[], Any]]) -> list[Any]:
    """Run the calls in threads released together; return their results in order."""
    barrier = threading.Barrier(len(calls))
    results: list[Any] = [None] * len(calls)
    errors: list[BaseException] = []

    def run(index: int) -> None:
        try:
            barrier.wait(timeout=10)
            results[index] = calls[index]()
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(calls))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert not errors, errors
    return results


def _assert_one_created(responses: list[Any]) -> str:
    statuses = sorted(response.status_code for response in responses)
    assert statuses == [200] * (len(responses) - 1) + [201], [r.text for r in responses]
    ids = {response.json()["id"] for response in responses}
    assert len(ids) == 1
    return ids.pop()


@pytest.fixture
def two_workers(make_client: ClientFactory):
    """Two applications (as two worker processes would be) on one data directory."""
    with make_client() as first, make_client() as second:
        yield first, second


class TestConcurrentRegistration:
    def test_same_app_two_threads(self, client: TestClient) -> None:
        store = _meeting_store(client)
        for round_ in range(ROUNDS):
            rig = small_rig(view_deg=40.0 + round_)
            # both look the rig up, both miss, then both put: the store picks one
            barrier = threading.Barrier(2, timeout=MEETING_TIMEOUT_S)
            store.expect("get_rig", barrier, after=True)
            responses = _race([partial(client.post, "/v1/rigs", json=rig)] * 2)
            _assert_one_created(responses)
        assert store.calls["put_rig"] == 2 * ROUNDS
        assert client.get("/v1/rigs").json()["total"] == ROUNDS

    def test_two_workers(self, two_workers: tuple[TestClient, TestClient]) -> None:
        first, second = two_workers
        stores = [_meeting_store(worker) for worker in two_workers]
        for round_ in range(ROUNDS):
            rig = small_rig(view_deg=40.0 + round_, label=f"round {round_}")
            barrier = threading.Barrier(2, timeout=MEETING_TIMEOUT_S)
            for store in stores:
                store.expect("put_rig", barrier)
            responses = _race(
                [
                    partial(first.post, "/v1/rigs", json=rig),
                    partial(second.post, "/v1/rigs", json=rig),
                ]
            )
            _assert_one_created(responses)
        assert [store.calls["put_rig"] for store in stores] == [ROUNDS, ROUNDS]
        assert first.get("/v1/rigs").json()["total"] == ROUNDS
        assert second.get("/v1/rigs").json()["total"] == ROUNDS


class TestConcurrentTraining:
    def test_same_app_three_threads_train_once(self, client: TestClient, rig_id: str) -> None:
        url = f"/v1/rigs/{rig_id}/estimators"
        store = _meeting_store(client)
        for round_ in range(ROUNDS):
            request = {**WIENER_REQUEST, "noise": {"relative": 0.01 * (round_ + 1)}}
            (arrivals,) = _arrivals([client], 3)
            _assert_one_created(_race([partial(client.post, url, json=request)] * 3))
            client.app.dependency_overrides.clear()
            assert arrivals.arrived == 3
        # in flight together, trained and stored once per estimator (the others waited)
        assert store.calls["put_estimator"] == ROUNDS
        assert client.get(url).json()["total"] == ROUNDS

    def test_two_workers(self, two_workers: tuple[TestClient, TestClient]) -> None:
        first, second = two_workers
        rig = first.post("/v1/rigs", json=small_rig()).json()["id"]
        url = f"/v1/rigs/{rig}/estimators"
        stores = [_meeting_store(worker) for worker in two_workers]
        for round_ in range(ROUNDS):
            request = {**WIENER_REQUEST, "noise": {"relative": 0.01 * (round_ + 1)}}
            # In flight together. Both applications live in this one process and so share
            # its training lock: the second finds the first's row (separate processes would
            # both train and meet in the store's conflict handling, as registrations do).
            arrivals = _arrivals(two_workers, 2)
            estimator = _assert_one_created(
                _race(
                    [
                        partial(first.post, url, json=request),
                        partial(second.post, url, json=request),
                    ]
                )
            )
            assert [arrival.arrived for arrival in arrivals] == [1, 1]
            for worker in two_workers:
                worker.app.dependency_overrides.clear()
                response = worker.post(
                    f"/v1/estimators/{estimator}/estimate", json={"pixels": [[0.1] * 5]}
                )
                assert response.status_code == 200
        assert sum(store.calls["put_estimator"] for store in stores) == ROUNDS
        assert first.get(url).json()["total"] == ROUNDS

    def test_estimation_in_parallel_is_consistent(self, client: TestClient, wiener_id: str) -> None:
        url = f"/v1/estimators/{wiener_id}/estimate"
        pixels = {"pixels": [[0.05 * (i + 1)] * 5 for i in range(20)]}
        (arrivals,) = _arrivals([client], 6)
        responses = _race([partial(client.post, url, json=pixels)] * 6)
        client.app.dependency_overrides.clear()
        assert arrivals.arrived == 6
        bodies = [response.json()["brdf"] for response in responses]
        assert all(response.status_code == 200 for response in responses)
        assert all(body == bodies[0] for body in bodies)
