"""GET /v1/objects/{id}/tiles/...?gain=: the exposure correction of the viewer's control.

The tests marked ``both_rigs`` run on the in-plane object and on its hemisphere twin; the
twin's tiles are relit under a directional light (`RigKind.light`), the in-plane object's
under the rig's first illumination (the default view). The gain's validation is one
code for both kinds of rig: it runs in the plane.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from typing import Any

import imagecodecs
import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient

from tests.service._images_synthetic import (
    NOISE_RELATIVE,
    TRAINING,
    make_object,
    png_bytes,
    rig_definition,
    tiff_bytes,
)
from tests.service.conftest import RigKind, assert_problem, both_rigs
from tests.service.test_objects_api import _flat_fielded, _h_new

TILE = "/v1/objects/{id}/tiles/{level}/0/0.{ext}"


@pytest.fixture
def stored(client: TestClient, rig_kind: RigKind) -> Iterator[dict[str, Any]]:
    scene = make_object(height=40, width=60, hemisphere=rig_kind.hemisphere)
    rig_json = rig_definition(scene.sensitivity, hemisphere=rig_kind.hemisphere)
    rig = client.post("/v1/rigs", json=rig_json).json()
    training = {
        "method": "wiener",
        "noise": {"relative": NOISE_RELATIVE},
        "samples": {"model": "ward", "parameters": TRAINING},
    }
    estimator = client.post(f"/v1/rigs/{rig['id']}/estimators", json=training).json()
    files = [
        ("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff")),
        ("dark", ("dark.png", png_bytes(scene.dark), "image/png")),
        ("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")),
    ]
    response = client.post("/v1/objects", files=files, data={"estimator_id": estimator["id"]})
    assert response.status_code == 201, response.text
    # the light of the tiles: the default view in the plane, a directional one on the dome
    light = {"light": json.dumps(rig_kind.light)} if rig_kind.hemisphere else {}
    yield {**response.json(), "scene": scene, "estimator_id": estimator["id"], "params": light}


def _tile(client: TestClient, stored: dict[str, Any], ext: str = "png", **params: Any) -> Any:
    url = TILE.format(id=stored["id"], level=stored["max_level"], ext=ext)
    response = client.get(url, params={**stored["params"], **params})
    assert response.status_code == 200, response.text
    return response


class TestTileGain:
    @both_rigs
    def test_one_stop_doubles_auto_exposure(self, client: TestClient, stored: dict) -> None:
        auto = imagecodecs.png_decode(_tile(client, stored).content).astype(int)
        brighter = imagecodecs.png_decode(_tile(client, stored, gain=2).content).astype(int)
        darker = imagecodecs.png_decode(_tile(client, stored, gain=0.5).content).astype(int)
        # auto maps the highlights (99.5th percentile) to 255: few pixels clip
        assert auto.max() > 20 and (auto < 255).mean() > 0.98
        # each is rint(value * factor): doubling a rounded value is off by at most 1
        assert np.abs(brighter - np.minimum(2 * auto, 255)).max() <= 1
        assert np.abs(np.minimum(2 * darker, 255) - auto).max() <= 1

    @both_rigs
    def test_multiplies_a_given_scale_and_a_tiff(self, client: TestClient, stored: dict) -> None:
        given = imagecodecs.png_decode(_tile(client, stored, scale="0.01").content).astype(int)
        both = imagecodecs.png_decode(_tile(client, stored, scale="0.005", gain=2).content)
        assert np.abs(both.astype(int) - given).max() <= 1
        raw = tifffile.imread(io.BytesIO(_tile(client, stored, ext="tif").content))
        doubled = tifffile.imread(io.BytesIO(_tile(client, stored, ext="tif", gain=2).content))
        np.testing.assert_allclose(doubled, 2 * raw, rtol=1e-6)

    @both_rigs
    def test_the_tiff_is_the_relit_stack_under_the_light(
        self, client: TestClient, stored: dict, rig_kind: RigKind
    ) -> None:
        # the values the gains multiply: (h_new W) v + h_new b of the flat-fielded stack,
        # h_new computed by `models` for the light (on the dome: the directional light)
        scene = stored["scene"]
        light = rig_kind.light if rig_kind.hemisphere else scene.lights[0]
        matrix = client.get(f"/v1/estimators/{stored['estimator_id']}/matrix").json()
        W, b = np.asarray(matrix["W"]), np.asarray(matrix["b"])
        h = _h_new(scene, light)
        expected = _flat_fielded(scene) @ (h @ W) + h @ b
        raw = tifffile.imread(io.BytesIO(_tile(client, stored, ext="tif").content))
        assert raw.shape == expected.shape == (40, 60)
        np.testing.assert_allclose(raw, expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())

    @both_rigs
    def test_cached_apart(self, client: TestClient, stored: dict) -> None:
        plain, brighter = _tile(client, stored), _tile(client, stored, gain=2)
        assert plain.headers["etag"] != brighter.headers["etag"]

    @pytest.mark.parametrize("gain", ["0", "-1", "nan", "1e7"])
    def test_out_of_range_is_422(self, client: TestClient, stored: dict, gain: str) -> None:
        url = TILE.format(id=stored["id"], level=stored["max_level"], ext="png")
        assert_problem(client.get(url, params={"gain": gain}), 422, "gain")
