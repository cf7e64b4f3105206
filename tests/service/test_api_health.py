"""GET /v1/health and GET /v1/ready."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.service.conftest import assert_problem, both_stores

#: Every test here runs on SQLite and on PostgreSQL.
pytestmark = both_stores


class TestHealth:
    def test_alive(self, client: TestClient) -> None:
        response = client.get("/v1/health")
        assert response.status_code == 200
        assert response.json() == {"status": "ok"}
        assert response.headers["content-type"] == "application/json"

    def test_carries_a_request_id(self, client: TestClient) -> None:
        first = client.get("/v1/health").headers["x-request-id"]
        second = client.get("/v1/health").headers["x-request-id"]
        assert first and second and first != second

    def test_echoes_a_sane_client_request_id(self, client: TestClient) -> None:
        response = client.get("/v1/health", headers={"X-Request-ID": "abc-123.x"})
        assert response.headers["x-request-id"] == "abc-123.x"

    def test_replaces_an_insane_client_request_id(self, client: TestClient) -> None:
        response = client.get("/v1/health", headers={"X-Request-ID": "a b\tc" + "x" * 200})
        assert response.headers["x-request-id"] != "a b\tc" + "x" * 200
        assert len(response.headers["x-request-id"]) == 32


class TestReady:
    def test_ready_when_the_store_answers(self, client: TestClient) -> None:
        response = client.get("/v1/ready")
        assert response.status_code == 200
        assert response.json() == {"status": "ok"}

    def test_503_when_the_store_is_closed(self, client: TestClient) -> None:
        client.app.state.store.close()
        body = assert_problem(client.get("/v1/ready"), 503)
        assert body["title"] == "Service unavailable"

    def test_503_when_no_store_is_open(self, client: TestClient) -> None:
        store = client.app.state.store
        client.app.state.store = None
        try:
            assert_problem(client.get("/v1/ready"), 503, "not open")
        finally:
            client.app.state.store = store
