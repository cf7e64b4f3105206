"""The service on PostgreSQL: what only a shared database adds (in-process applications).

- Two applications on one database (two replicas in one process): a delete in one reaches
  the other's estimator and rig caches through LISTEN/NOTIFY within a second.
- The database goes away: estimation from a cached estimator keeps working, requests that
  need the database get 503 with ``Retry-After``, readiness says so; when it comes back the
  service recovers by itself with everything stored before.
- Settings: ``--database-url`` / ``BRDF_DATABASE_URL`` and pool sizing reach the store; the
  URL's password is never printed.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from harness.pgcluster import PostgresCluster, PostgresUnavailable
from service.__main__ import _describe, _settings_from, build_parser
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredRig
from service.storage.postgres import PostgresStore, redact
from tests.service.conftest import (
    NPY_BOTH,
    SMALL_RIG,
    WIENER_REQUEST,
    assert_problem,
    load_npy,
    npy_bytes,
)

#: The service's promise: no replica serves a deleted estimator for more than this.
INVALIDATION_BOUND_S = 1.0
#: Bound on the wait for the service to recover after the database is back.
RECOVERY_BOUND_S = 15.0


def _pixels(m: int = 5, count: int = 4) -> np.ndarray:
    return np.random.default_rng(3).random((count, m)).astype(np.float32)


def _app(url: str, **overrides: object) -> TestClient:
    settings = Settings(database_url=url, data_dir=Path("/nonexistent-unused"), **overrides)
    return TestClient(create_app(settings))


def _train(client: TestClient) -> str:
    rig = client.post("/v1/rigs", json=SMALL_RIG)
    assert rig.status_code in (200, 201), rig.text
    est = client.post(f"/v1/rigs/{rig.json()['id']}/estimators", json=WIENER_REQUEST)
    assert est.status_code in (200, 201), est.text
    return est.json()["id"]


def _estimate(client: TestClient, estimator_id: str):  # type: ignore[no-untyped-def]
    return client.post(
        f"/v1/estimators/{estimator_id}/estimate", content=npy_bytes(_pixels()), headers=NPY_BOTH
    )


class TestTwoReplicasInOneProcess:
    def test_a_delete_in_one_reaches_the_cache_of_the_other(self, postgres_url: str) -> None:
        with _app(postgres_url) as first, _app(postgres_url) as second:
            estimator_id = _train(first)
            before = _estimate(second, estimator_id)  # loads it into the second's cache
            assert before.status_code == 200, before.text
            assert estimator_id in second.app.state.cache
            assert first.delete(f"/v1/estimators/{estimator_id}").status_code == 204
            deadline = time.monotonic() + INVALIDATION_BOUND_S
            # the caches follow the store's deletion counter: a lookup no longer finds it
            cache = second.app.state.cache
            while cache.get(estimator_id) is not None and time.monotonic() < deadline:
                time.sleep(0.01)
            assert cache.get(estimator_id) is None
            assert_problem(_estimate(second, estimator_id), 404, estimator_id)

    def test_an_estimate_right_after_a_delete_in_the_other_is_404(self, postgres_url: str) -> None:
        # nothing but estimates on the second between the delete and the 404: the
        # estimation path (the cache's get_or_load) must itself follow the deletion counter
        with _app(postgres_url) as first, _app(postgres_url) as second:
            estimator_id = _train(first)
            assert _estimate(second, estimator_id).status_code == 200  # now in its cache
            assert first.delete(f"/v1/estimators/{estimator_id}").status_code == 204
            deleted_at = time.monotonic()
            response = _estimate(second, estimator_id)
            while response.status_code == 200:
                assert time.monotonic() - deleted_at < INVALIDATION_BOUND_S, (
                    "the second still estimates with the deleted estimator"
                )
                time.sleep(0.01)
                response = _estimate(second, estimator_id)
            assert_problem(response, 404, estimator_id)

    def test_a_cascading_rig_delete_reaches_the_other(self, postgres_url: str) -> None:
        with _app(postgres_url) as first, _app(postgres_url) as second:
            estimator_id = _train(first)
            assert _estimate(second, estimator_id).status_code == 200
            rig_id = first.get(f"/v1/estimators/{estimator_id}").json()["rig_id"]
            assert second.get(f"/v1/rigs/{rig_id}").status_code == 200
            assert rig_id in second.app.state.rigs
            assert first.delete(f"/v1/rigs/{rig_id}?cascade=true").status_code == 204
            deadline = time.monotonic() + INVALIDATION_BOUND_S
            cache, rigs = second.app.state.cache, second.app.state.rigs
            while (
                cache.get(estimator_id) is not None or rigs.get(rig_id) is not None
            ) and time.monotonic() < deadline:
                time.sleep(0.01)
            assert rigs.get(rig_id) is None
            assert_problem(_estimate(second, estimator_id), 404, estimator_id)
            assert_problem(second.get(f"/v1/rigs/{rig_id}"), 404, rig_id)


class TestDeletionCounter:
    def test_it_moves_when_another_store_deletes(self, postgres_url: str) -> None:
        with PostgresStore(postgres_url) as first, PostgresStore(postgres_url) as second:
            before = second.deletions()
            rig = StoredRig("rig-x", None, {"view_deg": 45.0}, "", np.eye(2))
            first.put_rig(rig)
            assert second.deletions() == before  # a put is no delete
            first.delete_rig("rig-x", cascade=False)
            deadline = time.monotonic() + INVALIDATION_BOUND_S
            while second.deletions() == before:
                assert time.monotonic() < deadline, "the delete was not heard"
                time.sleep(0.01)


@pytest.fixture
def own_cluster() -> Iterator[PostgresCluster]:
    """A server of this test's own, which it may stop and start."""
    try:
        cluster = PostgresCluster()
    except PostgresUnavailable as exc:
        pytest.skip(f"NO POSTGRESQL HERE, its tests are SKIPPED: {exc}")
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.cleanup()


class TestDatabaseOutage:
    def test_cached_estimation_goes_on_the_rest_is_503_then_recovers(
        self, own_cluster: PostgresCluster
    ) -> None:
        url = own_cluster.create_database("brdf")
        with _app(url, database_pool_timeout_s=1.0, database_connect_timeout_s=1.0) as client:
            estimator_id = _train(client)
            expected = load_npy(_estimate(client, estimator_id).content)
            own_cluster.stop()
            try:
                served = _estimate(client, estimator_id)
                assert served.status_code == 200, served.text
                np.testing.assert_array_equal(load_npy(served.content), expected)
                for path in ("/v1/rigs", "/v1/ready", f"/v1/estimators/{estimator_id}"):
                    started = time.monotonic()
                    body = assert_problem(client.get(path), 503, "retry later")
                    assert body["type"].endswith("/service-unavailable")
                    assert client.get(path).headers["retry-after"] == "1"
                    assert time.monotonic() - started < 5.0, "a 503 must not hang"
            finally:
                own_cluster.start()
            deadline = time.monotonic() + RECOVERY_BOUND_S
            while client.get("/v1/ready").status_code != 200:
                assert time.monotonic() < deadline, "the service did not recover by itself"
                time.sleep(0.2)
            listed = client.get("/v1/rigs").json()
            assert listed["total"] == 1
            assert client.get(f"/v1/estimators/{estimator_id}").status_code == 200
            # the deletion listener is back as well: a delete elsewhere reaches this cache
            cache = client.app.state.cache
            assert _estimate(client, estimator_id).status_code == 200
            assert cache.get(estimator_id) is not None
            with _app(url) as other:
                assert other.delete(f"/v1/estimators/{estimator_id}").status_code == 204
            deadline = time.monotonic() + RECOVERY_BOUND_S
            while cache.get(estimator_id) is not None:
                assert time.monotonic() < deadline, "the delete did not reach this cache"
                time.sleep(0.02)
            assert_problem(_estimate(client, estimator_id), 404)


class TestSettings:
    def test_database_url_option_and_pool_sizing_reach_the_store(
        self, postgres_url: str, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_DATABASE_POOL_MAX_SIZE", "3")
        settings = _settings_from(build_parser().parse_args(["--database-url", postgres_url]))
        assert settings.database_url is not None
        assert settings.store_location() == postgres_url
        with TestClient(create_app(settings)) as client:
            store = client.app.state.store
            assert isinstance(store, PostgresStore)
            assert store.pool_stats()["pool_max"] == 3
            assert client.get("/v1/ready").json() == {"status": "ok"}

    def test_password_is_never_printed(self) -> None:
        url = "postgresql://brdf:hunter2@db:5432/brdf"
        settings = Settings(database_url=url)
        assert "hunter2" not in repr(settings)
        with pytest.raises(ValueError) as error:
            Settings(database_url=url, database_pool_max_size=0)
        assert "hunter2" not in _describe(error.value)  # type: ignore[arg-type]
        assert redact(url) == "postgresql://brdf:***@db:5432/brdf"
