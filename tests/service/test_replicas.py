"""Three real service processes on three ports sharing one PostgreSQL database.

``python -m service`` runs three times (`harness.process.ServerProcess`, one worker each)
with ``BRDF_DATABASE_URL`` naming one database of a throwaway server of this module's
own (it is restarted by one test):

- concurrent registration and training of the same and of different rigs, from all three
  at once, end with one row each and the same ids everywhere;
- a delete on one is seen by the others within a second (LISTEN/NOTIFY);
- a replica killed with SIGKILL in the middle of a transaction leaves nothing half-written;
- PostgreSQL restarted mid-run: 503s while it is down, then full service from every
  replica by itself, with nothing lost.
"""

from __future__ import annotations

import contextlib
import copy
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psycopg
import pytest

from harness.pgcluster import PostgresCluster, PostgresUnavailable
from harness.process import ServerProcess
from tests.service.conftest import NPY_BOTH, SMALL_RIG, WIENER_REQUEST, load_npy, npy_bytes

pytestmark = pytest.mark.slow

REPLICAS = 3
#: No replica may serve a deleted estimator for longer than this.
INVALIDATION_BOUND_S = 1.0
#: Bound on the wait for full service after the database is back.
RECOVERY_BOUND_S = 20.0


def _rig(index: int) -> dict[str, Any]:
    """A distinct rig per index (another view angle), all on the small test grid."""
    rig = copy.deepcopy(SMALL_RIG)
    rig["view_deg"] = 30.0 + index
    rig["label"] = f"rig {index}"
    return rig


class Replicas:
    """The three servers, the database they share, and the server it runs on."""

    def __init__(self, cluster: PostgresCluster, url: str, servers: list[ServerProcess]):
        self.cluster = cluster
        self.url = url
        self.servers = servers

    def urls(self) -> list[str]:
        return [server.url for server in self.servers]

    def count(self, table: str, where: str = "", *params: object) -> int:
        with psycopg.connect(self.url) as conn:
            row = conn.execute(f"SELECT count(*) FROM {table} {where}", params).fetchone()
            return int(row[0])  # type: ignore[index]

    def replace(self, index: int, data_dir: Path) -> None:
        """Start a new process in place of server ``index`` (after it was killed)."""
        server = _server(self.url, data_dir)
        server.start()
        self.servers[index] = server


def _server(url: str, data_dir: Path) -> ServerProcess:
    env = {
        "BRDF_DATABASE_URL": url,
        "BRDF_DATABASE_POOL_TIMEOUT_S": "2",
        "BRDF_DATABASE_CONNECT_TIMEOUT_S": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }
    return ServerProcess(data_dir, env=env)


@pytest.fixture(scope="module")
def replicas(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Replicas]:
    try:
        cluster = PostgresCluster()
    except PostgresUnavailable as exc:
        pytest.skip(f"NO POSTGRESQL HERE, its tests are SKIPPED: {exc}")
    try:
        cluster.start()
        url = cluster.create_database("brdf")
        data_dir = tmp_path_factory.mktemp("unused-data")
        servers = [_server(url, data_dir) for _ in range(REPLICAS)]
        try:
            with ThreadPoolExecutor(REPLICAS) as pool:  # they import NumPy in parallel
                list(pool.map(lambda server: server.start(), servers))
            yield Replicas(cluster, url, servers)
        finally:
            for server in servers:
                if server.process is not None and server.process.poll() is None:
                    server.stop()
    finally:
        cluster.cleanup()


def _post_all(requests: list[tuple[str, str, dict[str, Any]]]) -> list[httpx.Response]:
    """Post every (base url, path, body) at once, each from its own thread."""
    barrier = threading.Barrier(len(requests))

    def post(item: tuple[str, str, dict[str, Any]]) -> httpx.Response:
        base, path, body = item
        with httpx.Client(base_url=base, timeout=60.0) as client:
            barrier.wait()
            return client.post(path, json=body)

    with ThreadPoolExecutor(len(requests)) as pool:
        return list(pool.map(post, requests))


def _estimate(base: str, estimator_id: str) -> httpx.Response:
    pixels = np.random.default_rng(0).random((3, 5)).astype(np.float32)
    return httpx.post(
        f"{base}/v1/estimators/{estimator_id}/estimate",
        content=npy_bytes(pixels),
        headers=NPY_BOTH,
        timeout=30.0,
    )


class TestConcurrentWrites:
    def test_same_and_different_rigs_and_estimators_from_all_three(
        self, replicas: Replicas
    ) -> None:
        urls = replicas.urls()
        # the same rig twice from each replica, and one rig of its own from each
        same = [(url, "/v1/rigs", _rig(0)) for url in urls for _ in range(2)]
        own = [(url, "/v1/rigs", _rig(1 + index)) for index, url in enumerate(urls)]
        answers = _post_all(same + own)
        assert all(answer.status_code in (200, 201) for answer in answers), [
            answer.text for answer in answers
        ]
        same_ids = {answer.json()["id"] for answer in answers[: len(same)]}
        assert len(same_ids) == 1
        assert [answer.status_code for answer in answers[: len(same)]].count(201) == 1
        own_ids = [answer.json()["id"] for answer in answers[len(same) :]]
        assert all(answer.status_code == 201 for answer in answers[len(same) :])
        rig_id = same_ids.pop()
        ids = [rig_id, *own_ids]
        assert len(set(ids)) == 4
        for table, column in (("rigs", "id"), ("rig_arrays", "rig_id")):
            assert replicas.count(table, f"WHERE {column} = ANY(%s)", ids) == 4

        # the same estimator of the shared rig from all three, one of its own rig from each
        path = f"/v1/rigs/{rig_id}/estimators"
        same_est = [(url, path, WIENER_REQUEST) for url in urls for _ in range(2)]
        own_est = [
            (url, f"/v1/rigs/{own_id}/estimators", WIENER_REQUEST)
            for url, own_id in zip(urls, own_ids, strict=True)
        ]
        trained = _post_all(same_est + own_est)
        assert all(answer.status_code in (200, 201) for answer in trained), [
            answer.text for answer in trained
        ]
        estimator_ids = {answer.json()["id"] for answer in trained[: len(same_est)]}
        assert len(estimator_ids) == 1
        assert [answer.status_code for answer in trained[: len(same_est)]].count(201) == 1
        own_estimators = {answer.json()["id"] for answer in trained[len(same_est) :]}
        assert len(own_estimators) == 3
        all_estimators = [*estimator_ids, *own_estimators]
        assert replicas.count("estimators", "WHERE id = ANY(%s)", all_estimators) == 4
        arrays_per_estimator = replicas.count(
            "estimator_arrays", "WHERE estimator_id = %s", next(iter(estimator_ids))
        )
        assert arrays_per_estimator >= 1
        assert (
            replicas.count("estimator_arrays", "WHERE estimator_id = ANY(%s)", all_estimators)
            == 4 * arrays_per_estimator
        )
        # every replica serves the same numbers for the one estimator
        results = [load_npy(_estimate(url, next(iter(estimator_ids))).content) for url in urls]
        for result in results[1:]:
            np.testing.assert_array_equal(result, results[0])


class TestDeleteAcrossReplicas:
    def test_a_delete_on_one_is_seen_by_the_others_within_a_second(
        self, replicas: Replicas
    ) -> None:
        urls = replicas.urls()
        rig_id = httpx.post(f"{urls[0]}/v1/rigs", json=_rig(10)).json()["id"]
        trained = httpx.post(
            f"{urls[0]}/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST, timeout=60.0
        )
        estimator_id = trained.json()["id"]
        for url in urls:  # every replica now holds it in its cache
            assert _estimate(url, estimator_id).status_code == 200
        assert httpx.delete(f"{urls[0]}/v1/estimators/{estimator_id}").status_code == 204
        deleted_at = time.monotonic()
        for url in urls[1:]:
            while _estimate(url, estimator_id).status_code == 200:
                assert time.monotonic() - deleted_at < INVALIDATION_BOUND_S, (
                    f"{url} still serves the deleted estimator"
                )
                time.sleep(0.02)
            assert _estimate(url, estimator_id).status_code == 404


def _wait_for_lock_wait(url: str, timeout_s: float = 30.0) -> None:
    """Wait until a service connection is blocked on a lock (mid-transaction)."""
    deadline = time.monotonic() + timeout_s
    with psycopg.connect(url, autocommit=True) as conn:
        while time.monotonic() < deadline:
            row = conn.execute(
                "SELECT count(*) FROM pg_stat_activity WHERE application_name = "
                "'brdf-service' AND wait_event_type = 'Lock'"
            ).fetchone()
            if row and row[0]:
                return
            time.sleep(0.02)
    raise TimeoutError("no replica blocked inside its transaction")


class TestKilledMidTransaction:
    def test_sigkill_inside_a_put_leaves_nothing_half_written(
        self, replicas: Replicas, tmp_path: Path
    ) -> None:
        urls = replicas.urls()
        rig_id = httpx.post(f"{urls[1]}/v1/rigs", json=_rig(20)).json()["id"]
        # Hold the array table so that the victim's put blocks after inserting its
        # estimator row and before its arrays: then kill it there.
        blocker = psycopg.connect(replicas.url)
        try:
            blocker.execute("LOCK TABLE estimator_arrays IN EXCLUSIVE MODE")
            victim = replicas.servers[0]
            request = threading.Thread(
                target=lambda: _swallow(
                    lambda: httpx.post(
                        f"{victim.url}/v1/rigs/{rig_id}/estimators",
                        json=WIENER_REQUEST,
                        timeout=30.0,
                    )
                ),
                daemon=True,
            )
            request.start()
            _wait_for_lock_wait(replicas.url)
            assert victim.process is not None
            victim.process.kill()  # SIGKILL: no cleanup at all
            victim.process.wait(10)
        finally:
            blocker.rollback()
            blocker.close()
        request.join(30)
        # PostgreSQL rolled the dead client's transaction back: no row, no array
        deadline = time.monotonic() + 10.0
        while replicas.count("estimators", "WHERE rig_id = %s", rig_id):
            assert time.monotonic() < deadline, "the killed replica's row stayed"
            time.sleep(0.05)
        assert replicas.count("estimator_arrays") == replicas.count(
            "estimator_arrays", "WHERE estimator_id IN (SELECT id FROM estimators)"
        )
        # another replica trains the same estimator: it is new, and whole
        trained = httpx.post(
            f"{urls[1]}/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST, timeout=60.0
        )
        assert trained.status_code == 201, trained.text
        assert _estimate(urls[2], trained.json()["id"]).status_code == 200
        replicas.replace(0, tmp_path)


def _swallow(call: Any) -> None:
    with contextlib.suppress(httpx.HTTPError):  # the server was killed under this request
        call()


class TestDatabaseRestart:
    def test_503_while_down_then_full_service_with_nothing_lost(self, replicas: Replicas) -> None:
        urls = replicas.urls()
        rig_id = httpx.post(f"{urls[2]}/v1/rigs", json=_rig(30)).json()["id"]
        estimator_id = httpx.post(
            f"{urls[2]}/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST, timeout=60.0
        ).json()["id"]
        before = {table: replicas.count(table) for table in ("rigs", "estimators")}
        replicas.cluster.stop()
        try:
            for url in urls:
                for path in ("/v1/rigs", "/v1/ready", f"/v1/estimators/{estimator_id}"):
                    answer = httpx.get(f"{url}{path}", timeout=30.0)
                    assert answer.status_code == 503, (url, path, answer.text)
                    assert answer.headers["retry-after"].isdigit()
                    assert answer.headers["content-type"].startswith("application/problem+json")
                posted = httpx.post(f"{url}/v1/rigs", json=_rig(31), timeout=30.0)
                assert posted.status_code == 503, posted.text
        finally:
            replicas.cluster.start()
        deadline = time.monotonic() + RECOVERY_BOUND_S
        for url in urls:
            while httpx.get(f"{url}/v1/ready", timeout=30.0).status_code != 200:
                assert time.monotonic() < deadline, f"{url} did not recover by itself"
                time.sleep(0.2)
        assert {table: replicas.count(table) for table in before} == before
        for url in urls:
            assert httpx.get(f"{url}/v1/estimators/{estimator_id}").status_code == 200
            assert _estimate(url, estimator_id).status_code == 200
        registered = httpx.post(f"{urls[0]}/v1/rigs", json=_rig(31), timeout=30.0)
        assert registered.status_code == 201, registered.text
        assert httpx.get(f"{urls[1]}/v1/rigs/{registered.json()['id']}").status_code == 200
