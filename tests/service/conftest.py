"""Fixtures of the HTTP API tests: apps on temporary data directories, small rigs.

The rigs are small (n = 9 angles, m = 5 illuminations) so that every test is fast; the
physics is checked against `models` directly, never against hard-coded numbers.

Both kinds of rig (issue 18: "both kinds of rig pass the same suite"): a test or module
marked ``both_rigs`` runs once on the in-plane `SMALL_RIG` and once on the hemisphere
`DOME_RIG` (the same m = 5 lights' count, a coarse 15-degree domain); its ``rig_kind``
fixture (a `RigKind`) says which, and ``rig_id``/``wiener_id`` are of that rig.
"""

from __future__ import annotations

import copy
import functools
import io
import math
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from models.domain import Domain, domain_of, is_hemisphere, training_samples
from models.lights import illumination_from_spec
from models.sample_sets import sample_set
from models.system import system_matrix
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


def _dome_directions(count: int) -> list[list[float]]:
    """``count`` unit vectors on a golden-angle spiral from 30 to 75 degrees of elevation."""
    golden = math.pi * (3.0 - math.sqrt(5.0))
    directions = []
    for i in range(count):
        elevation = math.radians(30.0 + 45.0 * i / max(count - 1, 1))
        r, z = math.cos(elevation), math.sin(elevation)
        directions.append([r * math.cos(i * golden), r * math.sin(i * golden), z])
    return directions


#: A hemisphere rig of five directional lights (m = 5, as `SMALL_RIG`) on a coarse
#: 15-degree domain (n = 104): the hemisphere kind of the suites marked ``both_rigs``.
DOME_RIG: dict[str, Any] = {
    "label": "small test dome",
    "directions": {"hemisphere": {"resolution_deg": 15.0}},
    "sensitivity": 1.0,
    "illuminations": [{"directional": {"direction": d}} for d in _dome_directions(5)],
}


@dataclass(frozen=True)
class RigKind:
    """One kind of rig as the shared suites see it: its definition and what follows.

    Attributes
    ----------
    name : str
        ``"plane"`` or ``"hemisphere"`` (the ``domain`` member of the rig's answer).
    definition : dict
        The rig definition the ``rig_id`` fixture registers.
    """

    name: str
    definition: dict[str, Any]

    def __repr__(self) -> str:
        return self.name

    @property
    def hemisphere(self) -> bool:
        return self.name == "hemisphere"

    @property
    def domain(self) -> Domain:
        return _domain(self.name)

    @property
    def m(self) -> int:
        return len(self.definition["illuminations"])

    @property
    def n(self) -> int:
        return int(self.domain.n)

    @property
    def field(self) -> str:
        """The member of an estimate that holds the estimated vectors (P, n)."""
        return "field" if self.hemisphere else "brdf"

    @property
    def estimate_members(self) -> set[str]:
        """The members of a linear estimate's JSON answer without includes."""
        if self.hemisphere:
            return {"estimator_id", "field", "normals", "albedo"}
        return {"estimator_id", "angles_deg", "brdf"}

    @property
    def light(self) -> dict[str, Any]:
        """A light of this kind for relight, tiles and IIIF views (not one of the rig's)."""
        if self.hemisphere:
            return {"directional": {"direction": [0.3, -0.2, math.sqrt(0.87)]}}
        return {"distant": {"theta_deg": 35.0}}

    def rig(self, **changes: Any) -> dict[str, Any]:
        """A deep copy of the definition with top-level members replaced."""
        rig = copy.deepcopy(self.definition)
        rig.update(changes)
        return rig

    def H(self) -> np.ndarray:
        """The rig's system matrix, computed here by `models`."""
        return _system_matrix(self.name)

    def samples(self, spec: dict[str, Any]) -> np.ndarray:
        """The (N, n) training vectors of a sample-set spec on the rig's domain."""
        view = self.definition.get("view_deg")
        return training_samples(sample_set(copy.deepcopy(spec)), self.domain, view_deg=view)


RIG_KINDS: dict[str, RigKind] = {
    "plane": RigKind("plane", SMALL_RIG),
    "hemisphere": RigKind("hemisphere", DOME_RIG),
}


@functools.cache
def _domain(name: str) -> Domain:
    domain = domain_of(RIG_KINDS[name].definition)
    assert is_hemisphere(domain) == (name == "hemisphere")
    return domain


@functools.cache
def _system_matrix(name: str) -> np.ndarray:
    definition = RIG_KINDS[name].definition
    lights = [illumination_from_spec(spec) for spec in definition["illuminations"]]
    H = system_matrix(lights, _domain(name), definition.get("sensitivity", 1.0))
    H.setflags(write=False)
    return H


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
#: The kinds of rig a test marked ``both_rigs`` runs on (its ``rig_kind`` fixture).
both_rigs = pytest.mark.both_rigs


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    marked = metafunc.definition.get_closest_marker
    stores = "store_kind" in metafunc.fixturenames and marked("both_stores")
    # ``kind_scene``: the image suites' module-scoped objects of both kinds of rig
    scenes = "kind_scene" in metafunc.fixturenames
    rigs = "rig_kind" in metafunc.fixturenames and marked("both_rigs")
    if stores and (rigs or scenes):
        # the stores on the in-plane rig, the hemisphere rig on one store: the rig's kind
        # does not meet the store (rigs and estimators are stored as values)
        pairs = [(store, "plane") for store in STORE_KINDS] + [("sqlite", "hemisphere")]
        names = ("store_kind", "kind_scene" if scenes else "rig_kind")
        metafunc.parametrize(names, pairs, indirect=True,
                             ids=[f"{s}-{r}" for s, r in pairs])  # fmt: skip
    elif scenes:
        metafunc.parametrize("kind_scene", list(RIG_KINDS), indirect=True, scope="module")
    elif stores:
        metafunc.parametrize("store_kind", STORE_KINDS, indirect=True)
    elif rigs:
        metafunc.parametrize("rig_kind", list(RIG_KINDS), indirect=True)


@pytest.fixture
def store_kind(request: pytest.FixtureRequest) -> str:
    """``"sqlite"`` unless the test is parametrised with `both_stores`."""
    return getattr(request, "param", "sqlite")


@pytest.fixture
def rig_kind(request: pytest.FixtureRequest) -> RigKind:
    """The in-plane rig unless the test is parametrised with `both_rigs`."""
    return RIG_KINDS[getattr(request, "param", "plane")]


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
def rig_id(client: TestClient, rig_kind: RigKind) -> str:
    response = client.post("/v1/rigs", json=rig_kind.definition)
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture
def wiener_id(client: TestClient, rig_id: str) -> str:
    response = client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST)
    assert response.status_code == 201, response.text
    return response.json()["id"]
