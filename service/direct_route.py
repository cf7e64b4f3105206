"""The estimate routes' direct path: their dependencies solved without FastAPI's solver.

A ``.npy`` estimation of 10,000 pixels spent as much of its time in FastAPI's
`solve_dependencies` (the machinery of the computing slot's ``yield`` dependency, the
body, the validation of query parameters the request does not have) as in the product
itself (py-spy on ``python -m benchmarks.bench_http``). `EstimateRoute` is the
`fastapi.routing.APIRoute` of the ESTIMATE family (`service.families`): for a request of
the common shape (no query string, no ``app.dependency_overrides``, an ``estimator_id``
that its path parameter accepts) it takes the family's steps itself, in FastAPI's order:
the read key (`service.auth.require_read`), the body (`service.arrays.read_body`), the
store (`service.deps.get_store`: 503 while it is not open), one computing slot
(`service.slots.heavy_slot_held`: 503 with ``Retry-After`` after its queue time), then
the endpoint in the thread pool with the values FastAPI would have passed. Every other
request takes FastAPI's own path. The route is declared, documented and classified like
any other (the OpenAPI document does not change), and what the endpoint raises goes
through the application's problem+json handlers.

The direct path is used only when the route's dependencies are exactly the ones it
knows (checked when the route is built), so a dependency added to the family later is
never skipped: the route then takes FastAPI's path for every request.

Offers:

- `EstimateRoute`: the route class.
- `estimate_route(router, path, **kwargs)`: ``@router.post(path, **kwargs)`` with
  `EstimateRoute` as the route class.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import APIRouter
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from service.arrays import read_body
from service.auth import require_read
from service.deps import (
    HeavySlot,
    get_cache,
    get_metrics,
    get_rigs,
    get_settings,
    get_store,
)
from service.slots import heavy_slot_held

__all__ = ["EstimateRoute", "estimate_route"]

Handler = Callable[[Request], Coroutine[Any, Any, Response]]

#: The endpoint's parameters filled from dependencies: name -> the dependency.
_PARAMETERS: dict[str, Callable[..., Any]] = {
    "body": read_body,  # read before the slot is taken: a slow client holds none
    "store": get_store,
    "cache": get_cache,
    "rigs": get_rigs,
    "settings": get_settings,
    "metrics": get_metrics,
}
#: The route's own dependencies (``dependencies=ESTIMATE``) and what the slot depends on.
_ROUTE_DEPENDENCIES = (require_read, HeavySlot.dependency)
_SLOT_DEPENDENCIES = {read_body, get_store}
_PATH_PARAMETER = "estimator_id"


def _direct_path_applies(dependant: Dependant) -> bool:
    """Whether the route depends on exactly what the direct path solves."""
    if dependant.request_param_name != "request":
        return False
    if [p.name for p in dependant.path_params] != [_PATH_PARAMETER]:
        return False
    if dependant.header_params or dependant.cookie_params or dependant.body_params:
        return False
    if any(p.field_info.is_required() for p in dependant.query_params):
        return False
    own = [d.call for d in dependant.dependencies if d.name is None]
    named = {d.name: d.call for d in dependant.dependencies if d.name is not None}
    if tuple(own) != _ROUTE_DEPENDENCIES or named != _PARAMETERS:
        return False
    slot = next(d for d in dependant.dependencies if d.call is HeavySlot.dependency)
    slot_calls = {d.call for d in slot.dependencies}
    nested = [d for d in dependant.dependencies if d.dependencies and d is not slot]
    return slot_calls == _SLOT_DEPENDENCIES and not nested


class EstimateRoute(APIRoute):
    """An estimate route that solves its own dependencies for requests of the common shape.

    See the module's description; every other request, and every request of a route
    whose dependencies differ from the family's, takes FastAPI's path.
    """

    def get_route_handler(self) -> Handler:
        general = super().get_route_handler()
        if not _direct_path_applies(self.dependant):
            return general
        endpoint = self.endpoint
        path_field = self.dependant.path_params[0]
        defaults = {p.name: p.field_info.get_default() for p in self.dependant.query_params}

        async def handler(request: Request) -> Response:
            if request.scope.get("query_string") or request.app.dependency_overrides:
                return await general(request)
            estimator_id, errors = path_field.validate(
                request.path_params.get(_PATH_PARAMETER), loc=("path", _PATH_PARAMETER)
            )
            if errors:
                return await general(request)  # FastAPI's 422 for the path parameter
            await require_read(request)
            # in FastAPI's order: the body, the store, then the endpoint's other values
            values = {name: await dependency(request) for name, dependency in _PARAMETERS.items()}
            call = functools.partial(
                endpoint, estimator_id=estimator_id, request=request, **values, **defaults
            )
            async with heavy_slot_held(request):
                return await run_in_threadpool(call)

        return handler


def estimate_route(router: APIRouter, path: str, **kwargs: Any) -> Callable[[Any], Any]:
    """``@router.post(path, **kwargs)`` with `EstimateRoute` as the route's class.

    Parameters
    ----------
    router : APIRouter
        Where the route is added.
    path : str
        The route's path.
    **kwargs
        Any further argument of `fastapi.APIRouter.add_api_route`.

    Returns
    -------
    callable
        A decorator that adds the endpoint and returns it unchanged.
    """

    def decorate(endpoint: Any) -> Any:
        router.add_api_route(
            path, endpoint, methods=["POST"], route_class_override=EstimateRoute, **kwargs
        )
        return endpoint

    return decorate
