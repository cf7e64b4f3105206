"""Rigs are values, loaded once (issue 9 section 2), and noise has one serialised form.

A registered rig is parsed into `models` values once per process: simulating, training,
reading and estimating images reuse the cached value; a put does not decode the arrays it
has just written; deleting a rig forgets its value. The noise of a training request is
stored and answered in the form it was given, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

import service.rigs.service as rig_service
import service.storage.sql as sqlite_store
from models.grid import AngleGrid
from tests.service.conftest import SMALL_RIG, WIENER_REQUEST, assert_problem

SIMULATION = {"model": "ward", "parameters": {"rho_d": 0.3, "rho_s": 0.2, "alpha": 0.2}}


class _Counter:
    """Wraps a function and counts its calls."""

    def __init__(self, function):
        self.function = function
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.function(*args, **kwargs)


@pytest.fixture
def parses(monkeypatch: pytest.MonkeyPatch) -> dict[str, _Counter]:
    """Counters of the rig service's grid and illumination parsing."""
    grids = _Counter(AngleGrid.from_spec)
    lights = _Counter(rig_service.illumination_from_spec)
    monkeypatch.setattr(rig_service.AngleGrid, "from_spec", grids)
    monkeypatch.setattr(rig_service, "illumination_from_spec", lights)
    return {"grid": grids, "illuminations": lights}


@pytest.fixture
def decodes(monkeypatch: pytest.MonkeyPatch) -> _Counter:
    """Counter of the SQLite store's array decoding (SHA-256 check and .npy parse)."""
    counter = _Counter(sqlite_store.decode_array)
    monkeypatch.setattr(sqlite_store, "decode_array", counter)
    return counter


class TestRigValue:
    def test_the_definition_is_parsed_once_for_every_later_use(
        self, client: TestClient, parses: dict[str, _Counter]
    ) -> None:
        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        m = len(SMALL_RIG["illuminations"])
        assert (parses["grid"].calls, parses["illuminations"].calls) == (1, m)
        assert client.post("/v1/rigs", json=SMALL_RIG).status_code == 200
        assert client.get(f"/v1/rigs/{rig_id}").status_code == 200
        assert client.get(f"/v1/rigs/{rig_id}/system-matrix").status_code == 200
        assert client.get("/v1/rigs").json()["total"] == 1
        for exact in (False, True):
            response = client.post(
                f"/v1/rigs/{rig_id}/simulate", json={**SIMULATION, "exact": exact}
            )
            assert response.status_code == 200, response.text
        trained = client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST)
        assert trained.status_code == 201, trained.text
        assert (parses["grid"].calls, parses["illuminations"].calls) == (1, m)

    def test_the_condition_number_is_computed_once(
        self, client: TestClient, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        counter = _Counter(rig_service._condition_number)
        monkeypatch.setattr(rig_service, "_condition_number", counter)
        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        first = client.get(f"/v1/rigs/{rig_id}").json()["condition_number"]
        assert client.get(f"/v1/rigs/{rig_id}").json()["condition_number"] == first
        assert counter.calls == 1

    def test_a_put_does_not_decode_what_it_has_just_written(
        self, client: TestClient, decodes: _Counter
    ) -> None:
        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST)
        assert response.status_code == 201, response.text
        assert decodes.calls == 0
        # a store read still decodes and verifies (the rig's own GET reads the store)
        assert client.get(f"/v1/rigs/{rig_id}").status_code == 200
        assert decodes.calls == 1

    def test_a_deleted_rig_is_forgotten(self, client: TestClient) -> None:
        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        assert client.post(f"/v1/rigs/{rig_id}/simulate", json=SIMULATION).status_code == 200
        assert client.delete(f"/v1/rigs/{rig_id}").status_code == 204
        assert rig_id not in client.app.state.rigs
        assert_problem(client.post(f"/v1/rigs/{rig_id}/simulate", json=SIMULATION), 404)
        assert_problem(client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST), 404)
        assert client.post("/v1/rigs", json=SMALL_RIG).status_code == 201


class TestNoiseForm:
    def test_a_covariance_is_stored_and_answered_as_given(
        self, client: TestClient, rig_id: str
    ) -> None:
        m = len(SMALL_RIG["illuminations"])
        rng = np.random.default_rng(7)
        A = rng.normal(size=(m, m))
        # symmetric within round-off: symmetrising it changes the last bits of entries
        C = (A @ A.T / m * 1e-4).tolist()
        C[0][1] = np.nextafter(C[0][1], 1.0)
        request = {**WIENER_REQUEST, "noise": {"covariance": C}}
        body = client.post(f"/v1/rigs/{rig_id}/estimators", json=request).json()
        assert body["noise"] == {"covariance": C}
        assert body["request"]["noise"] == {"covariance": C}
        again = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert again.status_code == 200 and again.json()["id"] == body["id"]

    def test_simulate_answers_the_noise_in_the_same_form(
        self, client: TestClient, rig_id: str
    ) -> None:
        for noise in ({"relative": 0.02}, {"sigma": 0.5}, None):
            request = {**SIMULATION, "seed": 1, **({"noise": noise} if noise else {})}
            body = client.post(f"/v1/rigs/{rig_id}/simulate", json=request).json()
            assert body["noise"] == noise
