"""API keys: writes need ``Authorization: Bearer <key>``; reads only with ``auth_reads``."""

from __future__ import annotations

import json
import logging
import re
from typing import Any

import numpy as np
import pytest
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient

from service.settings import Settings
from tests.service.conftest import (
    SMALL_RIG,
    WIENER_REQUEST,
    ClientFactory,
    assert_problem,
    npy_bytes,
)

KEY = "s3cret-key-for-tests"
OTHER_KEY = "second-key"
AUTH = {"Authorization": f"Bearer {KEY}"}


def _assert_401(response) -> dict:
    body = assert_problem(response, 401)
    assert response.headers["www-authenticate"].startswith("Bearer ")
    return body


@pytest.fixture
def keyed(make_client: ClientFactory):
    with make_client(api_keys=[KEY, OTHER_KEY]) as client:
        yield client


@pytest.fixture
def keyed_reads(make_client: ClientFactory):
    with make_client(api_keys=[KEY], auth_reads=True) as client:
        yield client


class TestWrites:
    def test_without_a_key_is_401(self, keyed: TestClient) -> None:
        response = keyed.post("/v1/rigs", json=SMALL_RIG)
        body = _assert_401(response)
        assert "Authorization: Bearer" in body["detail"]
        assert response.headers["www-authenticate"] == 'Bearer realm="brdf"'
        wrong = keyed.post("/v1/rigs", json=SMALL_RIG, headers={"Authorization": "Bearer no"})
        assert 'error="invalid_token"' in wrong.headers["www-authenticate"]
        assert keyed.get("/v1/rigs").json()["total"] == 0

    @pytest.mark.parametrize(
        "header",
        [f"Bearer {KEY}x", f"Bearer {KEY[:-1]}", f"Basic {KEY}", KEY, "Bearer ", "Bearer"],
    )
    def test_a_wrong_key_or_scheme_is_401(self, keyed: TestClient, header: str) -> None:
        _assert_401(keyed.post("/v1/rigs", json=SMALL_RIG, headers={"Authorization": header}))

    def test_each_configured_key_works(self, keyed: TestClient) -> None:
        response = keyed.post("/v1/rigs", json=SMALL_RIG, headers=AUTH)
        assert response.status_code == 201
        again = keyed.post(
            "/v1/rigs", json=SMALL_RIG, headers={"Authorization": f"bearer {OTHER_KEY}"}
        )
        assert again.status_code == 200

    def test_every_state_changing_endpoint_needs_a_key(self, keyed: TestClient) -> None:
        rig = keyed.post("/v1/rigs", json=SMALL_RIG, headers=AUTH).json()["id"]
        estimator = keyed.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST, headers=AUTH)
        estimator_id = estimator.json()["id"]
        _assert_401(keyed.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST))
        _assert_401(keyed.delete(f"/v1/estimators/{estimator_id}"))
        _assert_401(keyed.delete(f"/v1/rigs/{rig}?cascade=true"))
        assert keyed.get(f"/v1/estimators/{estimator_id}").status_code == 200
        assert keyed.delete(f"/v1/estimators/{estimator_id}", headers=AUTH).status_code == 204
        assert keyed.delete(f"/v1/rigs/{rig}", headers=AUTH).status_code == 204

    def test_auth_comes_before_validation(self, keyed: TestClient) -> None:
        _assert_401(keyed.post("/v1/rigs", json={"not": "a rig"}))


#: The POST routes that compute an answer and change nothing: reads, open unless
#: ``auth_reads``. Every other POST, PUT, PATCH and DELETE route changes state and needs the
#: write key, a route added later included (it is found in the route table).
COMPUTATIONS = frozenset(
    {
        "/v1/estimators/{estimator_id}/estimate",
        "/v1/estimators/{estimator_id}/estimate.npz",
        "/v1/estimators/{estimator_id}/estimate.npy",
        "/v1/estimators/{estimator_id}/estimate/images",
        "/v1/estimators/{estimator_id}/relight",
        "/v1/rigs/{rig_id}/simulate",
        "/v1/rigs/{rig_id}/simulate.npy",
    }
)
STATE_CHANGING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def _route_table(app: Any) -> list[tuple[str, str]]:
    """(method, path template) of every POST/PUT/PATCH/DELETE route of the application
    (included routers flattened, as the auth middleware reads them)."""
    return sorted(
        (method, context.path_format)
        for context in iter_route_contexts(app.routes)
        for method in frozenset(context.methods or ()) & STATE_CHANGING_METHODS
    )


def _concrete(path: str) -> str:
    """The path template with an id of the right form (that names nothing) per parameter."""
    return re.sub(r"\{[^}]+\}", "0" * 64, path)


class TestAuthMatrix:
    """Every state-changing route of the route table: 401 without the key, not with it."""

    def test_every_state_changing_route_needs_the_write_key(self, keyed: TestClient) -> None:
        writes = [
            (method, path)
            for method, path in _route_table(keyed.app)
            if not (method == "POST" and path in COMPUTATIONS)
        ]
        # the table is the app's: these are known to be in it (a walk that finds nothing,
        # or misses objects, fails here rather than passing vacuously)
        for known in (
            ("POST", "/v1/rigs"),
            ("DELETE", "/v1/rigs/{rig_id}"),
            ("POST", "/v1/rigs/{rig_id}/estimators"),
            ("DELETE", "/v1/estimators/{estimator_id}"),
            ("POST", "/v1/objects"),
            ("DELETE", "/v1/objects/{object_id}"),
        ):
            assert known in writes, f"{known} is not in the route table {writes}"
        open_writes = []
        for method, path in writes:
            url = _concrete(path)
            without = keyed.request(method, url)
            if without.status_code != 401:
                open_writes.append(f"{method} {path}: {without.status_code}")
                continue
            _assert_401(without)
            wrong = keyed.request(method, url, headers={"Authorization": f"Bearer {KEY}x"})
            assert wrong.status_code == 401, f"{method} {path} with a wrong key"
            with_key = keyed.request(method, url, headers=AUTH)
            assert with_key.status_code != 401, f"{method} {path} refuses the write key"
        assert not open_writes, f"state-changing routes open without a key: {open_writes}"

    def test_computations_are_reads(self, keyed: TestClient, keyed_reads: TestClient) -> None:
        posts = {path for method, path in _route_table(keyed.app) if method == "POST"}
        assert posts >= COMPUTATIONS, f"not in the route table: {COMPUTATIONS - posts}"
        for path in sorted(COMPUTATIONS):
            url = _concrete(path)
            assert keyed.post(url).status_code != 401, f"POST {path} needs a key by default"
            _assert_401(keyed_reads.post(url))
            assert keyed_reads.post(url, headers=AUTH).status_code != 401, path


class TestReads:
    def test_reads_and_estimation_are_open_by_default(self, keyed: TestClient) -> None:
        rig = keyed.post("/v1/rigs", json=SMALL_RIG, headers=AUTH).json()["id"]
        estimator = keyed.post(
            f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST, headers=AUTH
        ).json()["id"]
        assert keyed.get(f"/v1/rigs/{rig}").status_code == 200
        assert keyed.get(f"/v1/rigs/{rig}/system-matrix").status_code == 200
        assert (
            keyed.post(f"/v1/rigs/{rig}/simulate", json={"brdfs": [[0.5] * 9]}).status_code == 200
        )
        response = keyed.post(f"/v1/estimators/{estimator}/estimate", json={"pixels": [[0.1] * 5]})
        assert response.status_code == 200

    def test_auth_reads_protects_reads_and_estimation(self, keyed_reads: TestClient) -> None:
        stack = [("images", ("stack.npy", npy_bytes(np.ones((5, 2, 3))), "application/x-npy"))]
        target = json.dumps([{"distant": {"theta_deg": 30.0}}])
        rig = keyed_reads.post("/v1/rigs", json=SMALL_RIG, headers=AUTH).json()["id"]
        estimator = keyed_reads.post(
            f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST, headers=AUTH
        ).json()["id"]
        for response in (
            keyed_reads.get("/v1/rigs"),
            keyed_reads.get(f"/v1/rigs/{rig}"),
            keyed_reads.get(f"/v1/rigs/{rig}/system-matrix"),
            keyed_reads.post(f"/v1/rigs/{rig}/simulate", json={"brdfs": [[0.5] * 9]}),
            keyed_reads.get(f"/v1/rigs/{rig}/estimators"),
            keyed_reads.get(f"/v1/estimators/{estimator}"),
            keyed_reads.get(f"/v1/estimators/{estimator}/matrix"),
            keyed_reads.post(f"/v1/estimators/{estimator}/estimate", json={"pixels": [[0.1] * 5]}),
            keyed_reads.post(f"/v1/estimators/{estimator}/estimate/images", files=stack),
            keyed_reads.post(
                f"/v1/estimators/{estimator}/relight", files=stack, data={"targets": target}
            ),
        ):
            _assert_401(response)
        response = keyed_reads.post(
            f"/v1/estimators/{estimator}/estimate", json={"pixels": [[0.1] * 5]}, headers=AUTH
        )
        assert response.status_code == 200
        response = keyed_reads.post(
            f"/v1/estimators/{estimator}/estimate/images", files=stack, headers=AUTH
        )
        assert response.status_code == 200, response.text

    def test_health_ready_and_metrics_stay_open(self, keyed_reads: TestClient) -> None:
        assert keyed_reads.get("/v1/health").status_code == 200
        assert keyed_reads.get("/v1/ready").status_code == 200
        assert keyed_reads.get("/metrics").status_code == 200


class TestSettings:
    def test_keys_from_a_comma_separated_environment_variable(
        self, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_API_KEYS", f" {KEY}, {OTHER_KEY} ,")
        keys = [key.get_secret_value() for key in Settings().api_keys]
        assert keys == [KEY, OTHER_KEY]

    def test_keys_from_a_json_list(self, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.setenv("BRDF_API_KEYS", f'["{KEY}"]')
        assert [key.get_secret_value() for key in Settings().api_keys] == [KEY]

    def test_no_keys_by_default(self, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.delenv("BRDF_API_KEYS", raising=False)
        assert Settings().api_keys == []
        assert not Settings().auth_enabled

    def test_keys_are_not_shown(self) -> None:
        assert KEY not in repr(Settings(api_keys=[KEY]))

    def test_open_writes_are_warned_about_at_start(
        self, make_client: ClientFactory, caplog: pytest.LogCaptureFixture
    ) -> None:
        with caplog.at_level(logging.WARNING, logger="service.auth"), make_client():
            pass
        assert any("every write is open" in record.getMessage() for record in caplog.records)

    def test_no_warning_with_keys(
        self, make_client: ClientFactory, caplog: pytest.LogCaptureFixture
    ) -> None:
        with caplog.at_level(logging.WARNING, logger="service.auth"), make_client(api_keys=[KEY]):
            pass
        assert not [r for r in caplog.records if r.name == "service.auth"]
