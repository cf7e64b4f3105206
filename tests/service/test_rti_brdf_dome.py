"""The OpenLIME BRDF export of a hemisphere object over HTTP: a Ward sphere on a dome.

The dome of tests.service.test_images_hemisphere (40 directional lights, 16-bit PNG
frames of a Ward sphere) is stored as a rig and a Wiener estimator, its frames go to
``POST /v1/objects`` as a multipart upload, and ``GET .../export/openlime-brdf`` is read
back as OpenLIME's LayerBRDF reads it (8-bit linear PNGs, normals (n + 1) / 2, gloss
linear in alpha^(1/4) between alphaLimits) and compared with the sphere it was made of.
"""

from __future__ import annotations

import io
import json
import zipfile

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient

from models.lights import illumination_to_spec
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig
from tests.service.test_images_hemisphere import (  # noqa: F401 (fixture)
    LIGHTS,
    MATERIAL,
    SENSITIVITY,
    SIZE,
    dome,
)

RIG_ID, ESTIMATOR_ID = "a" * 64, "b" * 64
#: The sphere's normals from the Ward fit of Wiener fields on a 10-degree domain, where
#: the tilt is below 60 degrees (mean, degrees), and its one material's kd and ks
#: (medians over that region) within these of MATERIAL's.
NORMAL_MEAN_DEG = 6.0
KD_TOLERANCE, KS_TOLERANCE = 0.1, 0.05


@pytest.fixture
def client(store_settings, dome):  # noqa: F811
    app = create_app(Settings(**store_settings))
    client = TestClient(app, raise_server_exceptions=False)
    client.__enter__()
    context = dome["context"]
    definition = {
        "directions": {"hemisphere": {"resolution_deg": 10.0}},
        "camera": {"direction": [0.0, 0.0, 1.0]},
        "sensitivity": SENSITIVITY,
        "illuminations": [illumination_to_spec(light) for light in LIGHTS],
    }
    store = app.state.store
    store.put_rig(StoredRig(RIG_ID, "dome", definition, "", context.H))
    arrays, metadata = context.estimator.to_stored()
    store.put_estimator(
        StoredEstimator(ESTIMATOR_ID, RIG_ID, {"method": "wiener"}, metadata, "", arrays)
    )
    yield client
    client.__exit__(None, None, None)


def _object(client, frames):
    files = [
        ("images", (f"dome_{i:02d}.png", bytes(imagecodecs.png_encode(frame)), "image/png"))
        for i, frame in enumerate(frames)
    ]
    response = client.post("/v1/objects", files=files, data={"estimator_id": ESTIMATOR_ID})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def test_the_maps_are_the_spheres(client, dome):  # noqa: F811
    object_id = _object(client, dome["frames"])
    response = client.get(f"/v1/objects/{object_id}/export/openlime-brdf")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    info = json.loads(archive.read("info.json"))
    assert (info["width"], info["height"]) == (SIZE, SIZE)
    maps = {
        name: imagecodecs.png_decode(archive.read(file)) / 255.0
        for name, file in info["channels"].items()
    }
    mask = dome["mask"]
    n = maps["normals"] * 2.0 - 1.0
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cosine = np.clip(np.sum(n * dome["normals"], axis=-1), -1.0, 1.0)
    error = np.degrees(np.arccos(cosine))[mask]
    assert error.mean() < NORMAL_MEAN_DEG, error.mean()
    kd = np.median(maps["kd"][mask].mean(axis=-1))
    ks = np.median(maps["ks"][mask])
    assert abs(kd - MATERIAL["rho_d"][0]) < KD_TOLERANCE, kd
    assert abs(ks - MATERIAL["rho_s"][0]) < KS_TOLERANCE, ks
    a0, a1 = (limit**0.25 for limit in info["alphaLimits"])
    alpha = np.median((a1 - maps["gloss"][mask] * (a1 - a0)) ** 4)
    assert 0.15 < alpha < 0.5, alpha
