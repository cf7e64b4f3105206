"""Endpoints of the named priors (issue 10).

Offers ``router`` (mounted under ``/v1``):

- ``GET /priors`` (listPriors): the named priors a training request can give as
  ``{"samples": {"prior": NAME}}``, each with its one-line description and components.
"""

from __future__ import annotations

from fastapi import APIRouter
from starlette.responses import Response

from service.arrays import OrjsonResponse
from service.deps import ReadAuth
from service.errors import problem_responses
from service.priors import service
from service.priors.schemas import PriorList

__all__ = ["router"]

router = APIRouter(tags=["priors"])

_PROBLEMS = {401: "Missing or wrong API key."}


@router.get(
    "/priors",
    operation_id="listPriors",
    summary="List the named priors",
    response_model=PriorList,
    responses=problem_responses(_PROBLEMS, 401),
    dependencies=[ReadAuth],
)
def list_priors() -> Response:
    """The named priors (``ward-patent``, ``dielectrics``, ``metals``, ``matte``,
    ``layered``, ``common-materials``, ``polished`` and ``common-materials-2``, the default
    for wiener_mixture when the material is not known) with what each is meant for and
    its components."""
    return OrjsonResponse(service.prior_list())
