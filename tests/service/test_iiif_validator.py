"""The IIIF community's own validator against a real server of ours (issue 16, item 3).

``iiif-validator`` (PyPI; ``iiif-validate.py --version=3.0 --level=2``) checks an image
service with its 1000 x 1000 test image of 10 x 10 coloured squares. The test image is
made here from the validator's own table of the squares' colours
(`iiif_validator.validator.ValidationInfo.colorInfo`), stored through the public API as
an object of one illumination with an inverse estimator (every pixel relit under its own
light is what was captured), and its ``default`` view, served by ``python -m service`` on
loopback, is run through every level 0-2 test of the validator's 3.0 suite, through its
Python API (the command's own loop).

One check is left out: ``size_noup`` asks for ``!2000,3000`` on the 1000 x 1000 image and
expects 400 (an upscale without ``^``), while the 3.0 text says ``!w,h`` scales the region
for the best fit within w x h without upscaling it unless ``^`` is given, i.e. the full
size, which the service answers. Its four other sizes are checked with the validator's
own ``checkSize``.

Both kinds of rig (issue 18): the server also holds the squares as an object of the
hemisphere twin (`tests.service._one_light.ONE_LIGHT_DOME` and its pseudo-inverse), and
the validator's tests that read the served image's pixels (`DOME_TESTS`: identity,
regions, sizes, rotations, qualities, formats) run on it too; those of errors, headers,
redirects and escaping read the request only, one code for both.
"""

from __future__ import annotations

import random

import httpx
import iiif_validator.validator
import numpy as np
import pytest
from iiif_validator.tests.size_noup import Test_No_Size_Up
from iiif_validator.validator import ImageAPI, TestSuite, ValidationInfo

from harness.process import ServerProcess
from tests.service._one_light import store_image

LEVEL = 2
VERSION = "3.0"
#: size_noup's !2000,3000 contradicts the 3.0 text (see the module docstring).
SKIPPED = {"size_noup"}
TESTS = sorted(
    name
    for name, test in TestSuite(ValidationInfo()).list_tests(VERSION).items()
    if test["level"] <= LEVEL
)
#: The tests that read the image (what a rig's kind can change); the others read the
#: request only (errors, CORS, JSON-LD, redirects, escaping, upscaling refused).
DOME_TESTS = sorted(
    name
    for name in TESTS
    if "error" not in name
    and name not in {"baseurl_redirect", "cors", "jsonld", "id_escaped", "info_json"}
    and name not in {"size_nofull", *SKIPPED}
)
KIND_TESTS = [("plane", name) for name in TESTS] + [("hemisphere", n) for n in DOME_TESTS]
SQUARE = 100  # pixels of each of the 10 x 10 squares
#: The validator gives each request 5 s; on a loaded machine (the suite's neighbours) a
#: full-size rendering may take longer, which is no failure of the service.
FETCH_TIMEOUT_S = 120.0


def squares_image() -> np.ndarray:
    """The validator's test image: square (x, y) of colour ``colorInfo[x][y]``."""
    colours = np.asarray(ValidationInfo().colorInfo, dtype=np.uint8)  # (x, y, 3)
    grid = colours.transpose(1, 0, 2)  # rows y, columns x
    return np.repeat(np.repeat(grid, SQUARE, axis=0), SQUARE, axis=1)


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """A real server with the squares stored on both kinds of rig; (server, prefixes of
    their image services by kind)."""
    with (
        # a start-up of the real process on a loaded machine can take its time
        ServerProcess(
            tmp_path_factory.mktemp("iiif-validator") / "data", ready_timeout_s=120.0
        ) as server,
        httpx.Client(base_url=server.url, timeout=60.0) as client,
    ):
        ids = {kind: store_image(client, squares_image(), hemisphere=kind == "hemisphere")
               for kind in ("plane", "hemisphere")}  # fmt: skip
        yield server, {kind: f"v1/objects/{object_id}/iiif" for kind, object_id in ids.items()}


@pytest.fixture(autouse=True)
def _patient_fetches(monkeypatch):
    """The validator's own fetches, with more time (nothing else of it changes)."""
    urlopen = iiif_validator.validator.urlopen

    def patient(request, timeout=None, **kwargs):
        return urlopen(request, timeout=FETCH_TIMEOUT_S, **kwargs)

    monkeypatch.setattr(iiif_validator.validator, "urlopen", patient)


def _image_api(service, kind: str = "plane") -> ImageAPI:
    server, prefixes = service
    return ImageAPI(
        "default", f"{server.host}:{server.port}", prefixes[kind], "http", "", VERSION, debug=False
    )


def test_the_suite_is_the_one_of_the_issue() -> None:
    assert len(TESTS) == 33  # the 33 tests of level 0 to 2 of the 3.0 suite
    assert set(TESTS) >= SKIPPED
    assert len(DOME_TESTS) == 18  # every test that reads the served image's pixels


@pytest.mark.parametrize(("kind", "name"), KIND_TESTS, ids=[f"{k}-{n}" for k, n in KIND_TESTS])
def test_the_validator_passes(service, kind: str, name: str) -> None:
    if name in SKIPPED:
        pytest.skip("!2000,3000 is the full size by the 3.0 text; this release expects 400")
    random.seed(f"iiif-{name}")  # the validator picks squares and sizes at random
    result = _image_api(service, kind)
    TestSuite(ValidationInfo()).run_test(name, result)
    error = result.exception
    assert error is None, (
        f"{name}: {error} (urls {result.urls}; got {error.got}, expected {error.expected})"
    )


@pytest.mark.parametrize("size", ["1500,1500", ",1500", "1500,", "pct:200"])
def test_no_upscale_without_caret_but_the_best_fit(service, size: str) -> None:
    """size_noup's other sizes, with its own check (a 400 for each)."""
    result = _image_api(service)
    Test_No_Size_Up(ValidationInfo()).checkSize(result, size)
    assert result.last_status == 400
