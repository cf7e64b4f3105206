"""The one error envelope: RFC 9457 problem+json for every failure, 500s logged."""

from __future__ import annotations

import logging
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.deps import get_store
from service.storage.base import IntegrityError, StorageUnavailableError
from tests.service.conftest import SMALL_RIG, RigKind, assert_problem, both_rigs, both_stores

#: Every test here runs on SQLite and on PostgreSQL.
pytestmark = both_stores


class _FailingStore:
    """A store whose every call raises the given exception."""

    def __init__(self, error: Exception) -> None:
        self.error = error

    def __getattr__(self, name: str) -> Any:
        def fail(*args: Any, **kwargs: Any) -> Any:
            raise self.error

        return fail


@pytest.fixture
def failing(client: TestClient):
    def install(error: Exception) -> TestClient:
        client.app.dependency_overrides[get_store] = lambda: _FailingStore(error)
        return client

    yield install
    client.app.dependency_overrides.clear()


class TestEnvelope:
    def test_unknown_path_is_a_404_problem(self, client: TestClient) -> None:
        body = assert_problem(client.get("/v2/rigs"), 404, "/v2/rigs", "/v1")
        assert body["instance"] == "/v2/rigs"

    def test_wrong_method_is_a_405_problem(self, client: TestClient) -> None:
        response = client.put("/v1/rigs")
        assert_problem(response, 405, "PUT")
        assert "POST" in response.headers["allow"]

    def test_json_too_deep_for_the_decoder_is_400(self, client: TestClient) -> None:
        response = client.post(
            "/v1/rigs", content=b"[" * 100_000, headers={"content-type": "application/json"}
        )
        assert_problem(response, 400, "could not be read")["type"].endswith("/bad-request")

    def test_validation_errors_list_each_field(self, client: TestClient) -> None:
        body = assert_problem(
            client.post(
                "/v1/rigs", json={"view_deg": "high", "sensitivity": "one", "illuminations": []}
            ),
            422,
        )
        locations = {tuple(error["loc"]) for error in body["errors"]}
        assert ("body", "view_deg") in locations
        assert ("body", "sensitivity") in locations
        assert ("body", "illuminations") in locations
        assert all(error["msg"] and error["type"] for error in body["errors"])
        assert "body.view_deg" in body["detail"]

    @both_rigs
    def test_locations_are_json_paths_of_the_body(
        self, client: TestClient, rig_kind: RigKind
    ) -> None:
        if rig_kind.hemisphere:
            light = {"point": {"position_cm": [1e9, 0.0, 1.0]}}
            path = ["illuminations", 0, "point", "position_cm", 0]
            written = "body.illuminations[0].point.position_cm[0]"
        else:
            light = {"point_sources": [{"x_cm": 1e9, "z_cm": 1.0}]}
            path = ["illuminations", 0, "point_sources", 0, "x_cm"]
            written = "body.illuminations[0].point_sources[0].x_cm"
        body = assert_problem(
            client.post("/v1/rigs", json=rig_kind.rig(illuminations=[light])), 422
        )
        assert body["errors"][0]["loc"] == ["body", *path]
        assert written in body["detail"]

    @both_rigs
    def test_domain_errors_name_their_kind(self, client: TestClient, rig_kind: RigKind) -> None:
        if rig_kind.hemisphere:  # a light at 10 degrees of elevation, a cap of directions
            cap = [[0, 0, 1], [1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1]]
            light = {"directional": {"direction": [1, 0, 0.18]}}
            rig = rig_kind.rig(directions=cap, illuminations=[light])
        else:
            rig = dict(SMALL_RIG, angles_deg={"start": 50, "stop": 80, "step": 10})
        body = assert_problem(client.post("/v1/rigs", json=rig), 422)
        assert body["error"] == "RayOffGridError"
        assert body["type"].endswith("/unprocessable")

    def test_request_id_is_in_body_and_header(self, client: TestClient) -> None:
        response = client.get("/v1/rigs/nope", headers={"X-Request-ID": "trace-42"})
        assert assert_problem(response, 404)["request_id"] == "trace-42"


class TestServerFaults:
    def test_unexpected_exception_is_a_logged_500_without_internals(
        self, failing, caplog: pytest.LogCaptureFixture
    ) -> None:
        client = failing(RuntimeError("secret internal state"))
        with caplog.at_level(logging.ERROR):
            response = client.get("/v1/rigs/abc")
        body = assert_problem(response, 500, response.headers["x-request-id"])
        assert "secret internal state" not in response.text
        logged = [r for r in caplog.records if r.exc_info and r.levelno >= logging.ERROR]
        assert logged, "the 500 must be logged with its traceback"
        assert "secret internal state" in str(logged[0].exc_info[1])
        assert body["title"] == "Internal server error"

    def test_integrity_error_is_a_logged_500(
        self, failing, caplog: pytest.LogCaptureFixture
    ) -> None:
        client = failing(IntegrityError("estimator", "e1", "W", "sha256 mismatch"))
        with caplog.at_level(logging.ERROR):
            response = client.get("/v1/estimators/e1")
        assert_problem(response, 500, "'W'", "corrupted")
        assert any(r.exc_info for r in caplog.records if r.name == "service.errors")

    def test_storage_unavailable_is_503(self, failing) -> None:
        client = failing(StorageUnavailableError("database is locked"))
        response = client.get("/v1/rigs")
        assert_problem(response, 503, "database is locked")
        assert response.headers["retry-after"] == "1"

    def test_500s_are_counted(self, failing) -> None:
        client = failing(RuntimeError("boom"))
        client.get("/v1/rigs/abc")
        client.app.dependency_overrides.clear()
        metrics = client.get("/metrics").text
        assert 'route="/v1/rigs/{rig_id}",status="500"' in metrics
