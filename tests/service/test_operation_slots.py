"""Every costly operation holds a slot (issue 16, item 2): the route table, walked.

Twins that copied their siblings' declarations drifted: ``estimate.npz`` and
``simulate.npy`` took no computing slot, and tiles, pixels and IIIF images took no slot
and had no time budget. Each operation family now declares its slot once
(`service.families`); these tests walk the application's route table:

- every route is classified as costly (it must hold the computing or the image slot) or
  light, so a new route cannot be added without saying which it is;
- with each worker's slots held (``BRDF_MAX_CONCURRENT_HEAVY=1``,
  ``BRDF_IMAGE_MAX_CONCURRENT=1``), every costly operation is refused with a 503 and
  ``Retry-After`` naming its queue's setting once it has waited its (short) queue time,
  and answers once the slot is free;
- the twins of a family declare the same dependencies;
- renderings past the image time budget stop with a 413.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient

from service.slots import heavy_slots, image_slots
from tests.service.conftest import (
    NPY,
    NPY_BOTH,
    SMALL_RIG,
    WIENER_REQUEST,
    ClientFactory,
    assert_problem,
    npy_bytes,
)
from tests.service.test_objects_api import _open, _upload, make_scene, train_estimator

#: A queue time short enough for the refusals (the server's own timeout, not the test's).
QUEUE_S = 0.05
#: Bound on one request of these tests (a request that hangs fails here, never passes).
REQUEST_TIMEOUT_S = 120.0
UNKNOWN = "0" * 64
M, N = len(SMALL_RIG["illuminations"]), 9  # the small rig: m = 5 illuminations, n = 9 angles

#: Operations that are not costly: reads of stored rows and documents, deletes.
LIGHT = {
    "health",
    "ready",
    "listRigs",
    "getRig",
    "getRigDirections",
    "deleteRig",
    "getSystemMatrix",
    "getSystemMatrixNpy",
    "listEstimators",
    "getEstimator",
    "deleteEstimator",
    "getEstimatorMatrix",
    "getEstimatorMatrixNpy",
    "listObjects",
    "getObject",
    "deleteObject",
    "getObjectIiifBase",
    "getObjectIiifInfo",
    "listPriors",
    # routes outside the API document, by path
    "/metrics",
    "/docs",
    "/docs/assets/{name}",
}


def _stack() -> bytes:
    return npy_bytes(np.full((M, 4, 4), 100.0, dtype=np.float32))


def _requests(rig: str, est: str) -> dict[str, tuple[str, str, dict[str, Any], set[int]]]:
    """Costly operation -> (slot, method, url and httpx arguments, statuses once free)."""
    pixels = {"pixels": [[1.0] * M]}
    samples = npy_bytes(np.linspace(0.1, 0.9, 4 * N).reshape(4, N))
    relight = '[{"source_array": {"centre_deg": 30, "distance_cm": 10}}]'
    return {
        "registerRig": ("heavy", "POST", {"url": "/v1/rigs", "json": SMALL_RIG}, {200}),
        "simulate": (
            "heavy",
            "POST",
            {"url": f"/v1/rigs/{rig}/simulate", "json": {"brdfs": [[0.5] * N]}},
            {200},
        ),
        "simulateNpy": (
            "heavy",
            "POST",
            {"url": f"/v1/rigs/{rig}/simulate.npy", "json": {"brdfs": [[0.5] * N]}},
            {200},
        ),
        "trainEstimator": (
            "heavy",
            "POST",
            {"url": f"/v1/rigs/{rig}/estimators", "json": WIENER_REQUEST},
            {200},
        ),
        "trainEstimatorNpy": (
            "heavy",
            "POST",
            {
                "url": f"/v1/rigs/{rig}/estimators.npy?method=pseudo_inverse",
                "content": samples,
                "headers": NPY,
            },
            {201},
        ),
        "estimate": (
            "heavy",
            "POST",
            {"url": f"/v1/estimators/{est}/estimate", "json": pixels},
            {200},
        ),
        "estimateNpy": (
            "heavy",
            "POST",
            {
                "url": f"/v1/estimators/{est}/estimate.npy",
                "content": npy_bytes(np.ones((1, M))),
                "headers": NPY_BOTH,
            },
            {200},
        ),
        "estimateNpz": (
            "heavy",
            "POST",
            {"url": f"/v1/estimators/{est}/estimate.npz", "json": pixels},
            {200},
        ),
        "estimateImages": (
            "image",
            "POST",
            {"url": f"/v1/estimators/{est}/estimate/images", "content": _stack(), "headers": NPY},
            {200},
        ),
        "relightImages": (
            "image",
            "POST",
            {
                "url": f"/v1/estimators/{est}/relight",
                "params": {"targets": relight, "format": "npy"},
                "content": _stack(),
                "headers": NPY,
            },
            {200},
        ),
        "createObject": (
            "image",
            "POST",
            {
                "url": "/v1/objects",
                "params": {"estimator_id": est},
                "content": _stack(),
                "headers": NPY,
            },
            {201},
        ),
        "getObjectTile": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/tiles/0/0/0.png"},
            {404},
        ),
        "getObjectPixel": ("image", "GET", {"url": f"/v1/objects/{UNKNOWN}/pixels/0,0"}, {404}),
        "getObjectIiifImage": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/iiif/default/full/max/0/default.png"},
            {404},
        ),
        "exportRelight": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/export/relight", "params": {"type": "ptm"}},
            {404},
        ),
        "exportOpenlimeBrdf": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/export/openlime-brdf"},
            {404},
        ),
        "getObjectRtiInfo": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/rti/bln/info.json"},
            {404},
        ),
        "getObjectRtiPlaneInfo": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/rti/bln/plane_0/info.json"},
            {404},
        ),
        "getObjectRtiPlaneImage": (
            "image",
            "GET",
            {"url": f"/v1/objects/{UNKNOWN}/rti/bln/plane_0/full/max/0/default.png"},
            {404},
        ),
    }


HEAVY = sorted(_requests("r", "e"))
#: The twins of each family (their routes must declare the same dependencies).
FAMILIES = [
    ("simulate", "simulateNpy"),
    ("trainEstimator", "trainEstimatorNpy"),
    ("estimate", "estimateNpy", "estimateNpz"),
    ("getObjectTile", "getObjectIiifImage"),
    ("exportRelight", "exportOpenlimeBrdf", "getObjectRtiInfo", "getObjectRtiPlaneImage"),
]


def _routes(client: TestClient) -> dict[str, APIRoute]:
    """The application's API routes by operation id (by path where they have none)."""
    routes = {}
    for context in iter_route_contexts(client.app.routes):
        route = context.route
        if isinstance(route, APIRoute):
            routes[route.operation_id or context.path_format] = route
    return routes


@pytest.fixture
def slots_of_one(make_client: ClientFactory):
    """A worker with one computing and one image slot, both refusing after ``QUEUE_S``."""
    with make_client(
        max_concurrent_heavy=1,
        image_max_concurrent=1,
        heavy_queue_timeout_s=QUEUE_S,
        image_queue_timeout_s=QUEUE_S,
        raise_server_exceptions=False,
    ) as client:
        yield client


class _HeldSlots:
    """Both slots of the worker, taken in its event loop as a running request takes them."""

    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.token = object()

    async def _take(self) -> None:
        await heavy_slots(self.client.app).acquire_on_behalf_of(self.token)
        await image_slots(self.client.app).acquire()

    def _give_back(self) -> None:
        heavy_slots(self.client.app).release_on_behalf_of(self.token)
        image_slots(self.client.app).release()

    def __enter__(self) -> _HeldSlots:
        self.client.portal.call(self._take)
        return self

    def __exit__(self, *exc: object) -> None:
        self.client.portal.call(self._give_back)


def _send(client: TestClient, method: str, arguments: dict[str, Any]) -> Any:
    """The request, in a thread: one that waited forever would fail on the bound."""
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(client.request, method, **arguments).result(REQUEST_TIMEOUT_S)


class TestRouteTable:
    def test_every_route_is_classified(self, client: TestClient) -> None:
        operations = set(_routes(client))
        unclassified = operations - LIGHT - set(HEAVY)
        assert not unclassified, f"say whether these are costly (HEAVY) or light: {unclassified}"
        assert set(HEAVY) <= operations
        assert not LIGHT & set(HEAVY)

    @pytest.mark.parametrize("family", FAMILIES, ids="-".join)
    def test_twins_declare_the_same_dependencies(self, client: TestClient, family) -> None:
        routes = _routes(client)
        declared = [[d.dependency for d in routes[op].dependencies] for op in family]
        assert all(d == declared[0] for d in declared), declared

    @pytest.mark.parametrize("operation", HEAVY)
    def test_every_costly_operation_holds_a_slot(
        self, slots_of_one: TestClient, operation: str
    ) -> None:
        client = slots_of_one
        rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
        slot, method, arguments, free = _requests(rig, est)[operation]
        route = _routes(client)[operation]
        assert method in route.methods
        with _HeldSlots(client):
            held = _send(client, method, arguments)
        setting = f"{slot}_queue_timeout_s"
        problem = assert_problem(held, 503, setting)
        assert problem["setting"] == setting
        assert int(held.headers["retry-after"]) >= 1
        answered = _send(client, method, arguments)  # the slot is free again
        assert answered.status_code in free, answered.text


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def estimator(scene):
    return train_estimator(scene)


class TestRenderingsHaveATimeBudget:
    """Tiles and IIIF images stop at the image time budget (413), as image uploads do."""

    @pytest.mark.parametrize(
        "path", ["tiles/9/0/0.png", "iiif/default/full/max/0/default.png"], ids=["tile", "iiif"]
    )
    def test_past_the_budget_is_413(self, store_settings, scene, estimator, path) -> None:
        relaxed = _open(store_settings, scene, estimator)
        try:
            object_id = _upload(relaxed, scene).json()["id"]
            response = relaxed.get(f"/v1/objects/{object_id}/{path}")
            assert response.status_code == 200, response.text
        finally:
            relaxed.__exit__(None, None, None)
        # a budget of a nanosecond is over before the first band of pixels is rendered
        strict = _open(store_settings, scene, estimator, image_request_timeout_s=1e-9)
        try:
            response = strict.get(f"/v1/objects/{object_id}/{path}")
            problem = assert_problem(response, 413, "time budget")
            assert problem["setting"] == "image_request_timeout_s"
        finally:
            strict.__exit__(None, None, None)
