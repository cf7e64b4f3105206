"""The work behind ``GET /v1/priors``: the named priors of `models.priors` as JSON.

Offers `prior_list()`.
"""

from __future__ import annotations

from models.priors import PRIORS
from service.priors.schemas import PriorList, PriorOut

__all__ = ["prior_list"]


def prior_list() -> PriorList:
    """Every named prior with its description and components."""
    return PriorList(items=[PriorOut.model_validate(p.to_spec()) for p in PRIORS.values()])
