"""Fixtures of the HTTP API tests: apps on temporary data directories, small rigs.

The rigs are small (n = 9 angles, m = 5 illuminations) so that every test is fast; the
physics is checked against `models` directly, never against hard-coded numbers.
"""

from __future__ import annotations

import copy
import io
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.errors import PROBLEM_MEDIA_TYPE, Problem
from service.settings import Settings

#: A rig of five source arrays over a 9-angle grid (0..80 degrees in steps of 10).
SMALL_RIG: dict[str, Any] = {
    "label": "small test rig",
    "view_deg": 45.0,
    "angles_deg": {"start": 0, "stop": 80, "step": 10},
    "sensitivity": 1.0,
    "illuminations": [
        {"source_array": {"centre_deg": centre, "distance_cm": 10.0}}
        for centre in (12.0, 27.0, 41.0, 56.0, 69.0)
    ],
}

#: A square rig (m = n = 4): one distant light on each grid angle, so H is diagonal.
SQUARE_RIG: dict[str, Any] = {
    "view_deg": 30.0,
    "angles_deg": [0.0, 20.0, 40.0, 60.0],
    "illuminations": [{"distant": {"theta_deg": theta}} for theta in (0.0, 20.0, 40.0, 60.0)],
}

#: A small Ward training grid: 3 * 2 * 2 = 12 combinations.
WARD_GRID: dict[str, Any] = {
    "model": "ward",
    "parameters": {"rho_d": [0.1, 0.4, 0.7], "rho_s": [0.05, 0.2], "alpha": [0.1, 0.3]},
}

WIENER_REQUEST: dict[str, Any] = {
    "method": "wiener",
    "samples": WARD_GRID,
    "noise": {"relative": 0.02},
}


def small_rig(**changes: Any) -> dict[str, Any]:
    """A deep copy of `SMALL_RIG` with top-level members replaced."""
    rig = copy.deepcopy(SMALL_RIG)
    rig.update(changes)
    return rig


def npy_bytes(array: np.ndarray) -> bytes:
    """The .npy serialisation of ``array``."""
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def load_npy(content: bytes) -> np.ndarray:
    """Read an .npy response body."""
    return np.load(io.BytesIO(content), allow_pickle=False)


NPY = {"content-type": "application/x-npy"}
NPY_BOTH = {"content-type": "application/x-npy", "accept": "application/x-npy"}


def assert_problem(response: Any, status: int, *fragments: str) -> dict[str, Any]:
    """Assert an RFC 9457 problem of ``status`` whose detail contains every fragment.

    The body must also match the `Problem` schema that the OpenAPI document declares.
    """
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_MEDIA_TYPE)
    body = response.json()
    Problem.model_validate(body)
    assert body["status"] == status
    assert body["type"].startswith("https://")
    assert isinstance(body["title"], str) and body["title"]
    assert isinstance(body["detail"], str) and body["detail"]
    assert body["request_id"] == response.headers["x-request-id"]
    for fragment in fragments:
        assert fragment in body["detail"], body["detail"]
    return body


ClientFactory = Callable[..., AbstractContextManager[TestClient]]


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


#: The stores the API tests run on: a module runs on both with ``pytestmark = both_stores``
#: (each of its tests that uses a client, once per store).
STORE_KINDS = ("sqlite", "postgresql")
both_stores = pytest.mark.both_stores


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "store_kind" in metafunc.fixturenames and metafunc.definition.get_closest_marker(
        "both_stores"
    ):
        metafunc.parametrize("store_kind", STORE_KINDS, indirect=True)


@pytest.fixture
def store_kind(request: pytest.FixtureRequest) -> str:
    """``"sqlite"`` unless the test is parametrised with `both_stores`."""
    return getattr(request, "param", "sqlite")


@pytest.fixture
def store_settings(store_kind: str, data_dir: Path, request: pytest.FixtureRequest) -> dict:
    """The settings that put the application on the store of ``store_kind``."""
    if store_kind == "postgresql":
        return {"data_dir": data_dir, "database_url": request.getfixturevalue("postgres_url")}
    return {"data_dir": data_dir}


@pytest.fixture
def make_client(store_settings: dict[str, Any]) -> ClientFactory:
    """``with make_client(**settings) as client``: an app on the test's store (lifespan run).

    The store is SQLite in ``data_dir``, or a fresh PostgreSQL database for tests
    parametrised with `both_stores`; every client of one test shares it.
    """

    @contextmanager
    def factory(**overrides: Any) -> Iterator[TestClient]:
        raise_errors = overrides.pop("raise_server_exceptions", True)
        for name, value in store_settings.items():
            overrides.setdefault(name, value)
        app = create_app(Settings(**overrides))
        with TestClient(app, raise_server_exceptions=raise_errors) as client:
            yield client

    return factory


@pytest.fixture
def client(make_client: ClientFactory) -> Iterator[TestClient]:
    with make_client() as test_client:
        yield test_client


@pytest.fixture
def rig_id(client: TestClient) -> str:
    response = client.post("/v1/rigs", json=SMALL_RIG)
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture
def wiener_id(client: TestClient, rig_id: str) -> str:
    response = client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST)
    assert response.status_code == 201, response.text
    return response.json()["id"]
