"""Schemas of the priors endpoint.

Offers `PriorComponentOut`, `PriorOut` and `PriorList`.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from service.schemas import Samples

__all__ = ["PriorComponentOut", "PriorList", "PriorOut"]


class PriorComponentOut(BaseModel):
    """One component of a named prior."""

    label: str = Field(description="The component's name (a wiener_mixture weight's label).")
    samples: Samples = Field(description="Its sample set, in the form a training request takes.")


class PriorOut(BaseModel):
    """A named prior: a documented set of sample sets."""

    name: str = Field(description='The name to give as {"samples": {"prior": NAME}}.')
    description: str = Field(description="The materials it is meant for, in one line.")
    sample_count: int = Field(ge=1, description="BRDFs over all its components.")
    components: list[PriorComponentOut] = Field(
        description="Its components: one Gaussian each for wiener_mixture, pooled otherwise."
    )


class PriorList(BaseModel):
    """The named priors."""

    items: list[PriorOut] = Field(description="Every named prior, in a fixed order.")
