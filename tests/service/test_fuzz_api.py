"""Fuzzing the HTTP API from its committed OpenAPI document (schemathesis, issue 8).

Every operation of ``openapi/openapi.json`` gets generated requests, valid and invalid,
sent to the application in process (schemathesis' ASGI transport runs its lifespan, so
the store is a real SQLite file), and every response goes through all of schemathesis'
checks: no 5xx, status codes, content types, headers and bodies conforming to the
document, invalid data refused. The seed is fixed and the examples per operation few, so
the run is short and repeatable; the long run (thousands of cases per operation, stateful
links too) is the README's command (``schemathesis run`` against a server).

Valid requests may still be refused for what no schema can say: an unknown id (404), a
rig whose rays miss its grid or an ill-conditioned system (422, domain errors of
`models`), or a configured size limit (413). `ACCEPTED` lists those statuses for the
positive-data check; 400 (malformed) is not among them, so a request the schema allows
but the service cannot even read is still a failure.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import schemathesis
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from schemathesis.config import SchemathesisConfig
from schemathesis.core.failures import AcceptedNegativeData, FailureGroup

from service.app import create_app
from service.settings import Settings

SPEC = Path(__file__).parents[2] / "openapi" / "openapi.json"
#: Examples per operation and phase: few in the suite; the README's long run sets
#: BRDF_FUZZ_EXAMPLES to thousands.
EXAMPLES = int(os.environ.get("BRDF_FUZZ_EXAMPLES", "12"))
SEED = 20261215
ACCEPTED = ["2xx", "3xx", "401", "404", "409", "413", "422"]

#: The application runs as in production, with a key: writes need it (the document
#: declares the bearer scheme on them; schemathesis sends it, and checks the 401s).
KEY = "fuzz-test-key"

CONFIG = SchemathesisConfig.from_dict(
    {
        "seed": SEED,
        "auth": {"openapi": {"bearerAuth": {"bearer": KEY}}},
        "generation": {"max-examples": EXAMPLES, "database": "none"},
        "checks": {"positive_data_acceptance": {"expected-statuses": ACCEPTED}},
    }
)


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


# .npy bodies: arrays as numpy.save writes them (float32/float64, 1-d or 2-d, any values);
# "any bytes" would only test the .npy reader, which tests/service/test_fuzz_decoders.py does.
NPY_BODIES = st.builds(
    _npy,
    hnp.arrays(
        dtype=st.sampled_from([np.float32, np.float64]),
        shape=hnp.array_shapes(min_dims=1, max_dims=2, min_side=1, max_side=12),
        elements=st.floats(-1e6, 1e6, width=32),
    ),
)
schemathesis.openapi.media_type("application/x-npy", NPY_BODIES)
schema = schemathesis.openapi.from_path(SPEC, config=CONFIG)
# One application for the whole run, on a data directory of its own (removed at exit).
_DATA = tempfile.TemporaryDirectory(prefix="brdf-fuzz-")
schema.app = create_app(Settings(data_dir=Path(_DATA.name), api_keys=[KEY]))


@schema.parametrize()
@settings(deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_document(case: schemathesis.Case) -> None:
    try:
        case.call_and_validate()
    except FailureGroup as group:
        rest = [failure for failure in group.exceptions if not _omits_kind_only(failure)]
        if rest:
            raise FailureGroup(rest, str(group)) from None


def _omits_kind_only(failure: Exception) -> bool:
    """Whether a failure is an accepted request whose only fault is a missing ``kind``.

    The document requires ``kind`` in every variant of an illumination or sample set, so
    that generated clients can follow the discriminator; the service also accepts the
    variant's own member alone (docs/http.md, 'Rigs'; the README's requests omit kind).
    That one leniency is documented; every other accepted violation still fails.
    """
    return isinstance(failure, AcceptedNegativeData) and failure.message.rstrip().endswith(
        "Missing required property: kind"
    )
