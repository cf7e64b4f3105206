"""The estimate routes' direct path (issue 20, item 1): `service.direct_route`.

A request of the common shape is answered without FastAPI's dependency solver, and gets
what FastAPI's path answers; any other request, and any route whose dependencies are not
the family's, takes FastAPI's path. The contract of the family (key, slot, errors, access
log, metrics) is tested on these routes by test_api_auth, test_operation_slots,
test_api_errors and test_api_metrics; the tests here show which path a request takes.
"""

from __future__ import annotations

from typing import Annotated, Any

import fastapi.routing
import numpy as np
import pytest
from fastapi import APIRouter, Depends, Request
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose
from starlette.responses import Response

from service.deps import get_settings
from service.direct_route import EstimateRoute, _direct_path_applies, estimate_route
from service.families import ESTIMATE
from tests.service.conftest import NPY_BOTH, assert_problem, load_npy, npy_bytes

PIXELS = np.linspace(0.1, 0.9, 4 * 5, dtype=np.float32).reshape(4, 5)  # the small rig: m = 5


@pytest.fixture
def solver_calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """FastAPI's dependency solver, counted: the path of each request it solves."""
    calls: list[str] = []
    solve = fastapi.routing.solve_dependencies

    async def counted(*, request: Request, **kwargs: Any) -> Any:
        calls.append(request.url.path)
        return await solve(request=request, **kwargs)

    monkeypatch.setattr(fastapi.routing, "solve_dependencies", counted)
    return calls


def _estimate(client: TestClient, estimator: str, suffix: str = "") -> Any:
    return client.post(
        f"/v1/estimators/{estimator}/estimate{suffix}", content=npy_bytes(PIXELS), headers=NPY_BOTH
    )


class TestWhichPath:
    def test_every_estimate_route_is_direct(self, client: TestClient) -> None:
        contexts = {c.name: c for c in iter_route_contexts(client.app.routes)}
        for name in ("estimate", "estimate_npz", "estimate_npy"):
            assert isinstance(contexts[name].original_route, EstimateRoute), name
            assert contexts[name].dependencies == list(ESTIMATE)
            assert _direct_path_applies(contexts[name].dependant), name  # as included

    def test_common_request_skips_the_solver(
        self, client: TestClient, wiener_id: str, solver_calls: list[str]
    ) -> None:
        for suffix in ("", ".npy"):
            response = _estimate(client, wiener_id, suffix)
            assert response.status_code == 200, response.text
        assert solver_calls == []

    def test_query_or_override_takes_fastapis_path(
        self, client: TestClient, wiener_id: str, solver_calls: list[str]
    ) -> None:
        direct = load_npy(_estimate(client, wiener_id).content)
        settings = client.app.state.settings
        client.app.dependency_overrides[get_settings] = lambda: settings
        try:
            solved = load_npy(_estimate(client, wiener_id).content)
        finally:
            client.app.dependency_overrides.clear()
        assert solver_calls == [f"/v1/estimators/{wiener_id}/estimate"]
        assert solved.dtype == direct.dtype == np.float32
        assert_allclose(solved, direct, rtol=1e-6, atol=0.0)
        # a query parameter is validated by FastAPI: 422 problem for a channel out of range
        refused = client.post(
            f"/v1/estimators/{wiener_id}/estimate?channel=99",
            content=npy_bytes(PIXELS),
            headers=NPY_BOTH,
        )
        assert_problem(refused, 422)
        assert len(solver_calls) == 2

    def test_estimator_id_out_of_bounds_is_fastapis_422(
        self, client: TestClient, solver_calls: list[str]
    ) -> None:
        response = _estimate(client, "e" * 129)
        assert_problem(response, 422)
        assert len(solver_calls) == 1

    def test_direct_path_errors_are_problems(
        self, client: TestClient, solver_calls: list[str]
    ) -> None:
        missing = _estimate(client, "0" * 64)
        assert_problem(missing, 404)
        assert solver_calls == []


async def _extra(request: Request) -> None:
    """A dependency the direct path does not know."""


def test_a_route_with_another_dependency_is_never_direct() -> None:
    router = APIRouter()

    @estimate_route(router, "/estimators/{estimator_id}/estimate", dependencies=ESTIMATE)
    def endpoint(
        estimator_id: str, request: Request, extra: Annotated[None, Depends(_extra)]
    ) -> Response:
        return Response(estimator_id)

    route = next(r for r in router.routes if isinstance(r, EstimateRoute))
    assert not _direct_path_applies(route.dependant)
