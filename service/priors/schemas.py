"""Schemas of the priors endpoint.

Offers `PriorComponentOut`, `PriorOut` and `PriorList`.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, Field, TypeAdapter, WithJsonSchema, field_validator

from service.openapi_parts import REF_TEMPLATE
from service.schemas import Samples

__all__ = ["PriorComponentOut", "PriorList", "PriorOut"]

_SAMPLES: TypeAdapter[Any] = TypeAdapter(Samples)


class PriorComponentOut(BaseModel):
    """One component of a named prior."""

    label: str = Field(description="The component's name (a wiener_mixture weight's label).")
    # The answer names its variant (``kind``, which requests may omit) so that it is the
    # SampleSet of the document, whose discriminator needs it.
    samples: Annotated[
        dict[str, Any],
        WithJsonSchema({"allOf": [{"$ref": REF_TEMPLATE.format(model="SampleSet")}]}),
    ] = Field(description="Its sample set, in the form a training request takes (with kind).")

    @field_validator("samples", mode="before")
    @classmethod
    def _with_kind(cls, value: Any) -> Any:
        kind = _SAMPLES.validate_python(value).kind
        return {"kind": kind, **value}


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
