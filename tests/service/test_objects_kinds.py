"""Objects of non-linear estimators: wiener_mixture (class and uncertainty layers) and
model_fit (parameter, residual and convergence layers), through HTTP with real files.

A small synthetic object (16 x 24 pixels, one tile) keeps the per-pixel fits fast; every
value is compared with the same estimator applied in process to the flat-fielded stack.

Both tests run on the in-plane object and on its hemisphere twin (``kind_scene``,
parametrised by the conftest): there the estimators are trained on reflectance fields
facing the camera, the fit fits the normal too (`models.model_fit.hemisphere`), and an
object offers the field's ``normals`` and ``albedo`` layers.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.domain import training_samples
from models.estimators import train
from models.model_fit import train_model_fit
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig
from tests.service._images_synthetic import (
    DOME_LIGHTS,
    GRID,
    ILLUMINATIONS,
    NOISE_RELATIVE,
    TRAINING,
    VIEW_DEG,
    make_object,
)
from tests.service.test_objects_api import _files, _flat_fielded, _h_new

RIG_ID = "5" * 64
MIXTURE_ID = "6" * 64
FIT_ID = "7" * 64
#: float32 products and storage against float64 in-process values.
RTOL = 1e-4


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    return make_object(height=16, width=24, hemisphere=request.param == "hemisphere")


@pytest.fixture(scope="module")
def scene(kind_scene):
    return kind_scene


@pytest.fixture(scope="module")
def mixture(scene):
    if scene.hemisphere:  # fields facing the camera; a diffuser's is max(0, w_z)
        ward = training_samples(sample_set({"model": WARD, "parameters": TRAINING}), scene.domain)
        white, angles = np.maximum(scene.domain.vectors[:, 2], 0.0), None
    else:
        ward = sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)
        white, angles = np.ones(GRID.n), GRID.degrees
    matte = np.linspace(0.02, 1.0, 50)[:, None] * white[None, :]
    return train(
        "wiener_mixture",
        scene.H,
        [ward, matte],
        RelativeNoise(NOISE_RELATIVE),
        angles,
        labels=["ward", "matte"],
    )


@pytest.fixture(scope="module")
def fit(scene):
    lights, view = (DOME_LIGHTS, None) if scene.hemisphere else (ILLUMINATIONS, VIEW_DEG)
    return train_model_fit(
        "ward",
        lights,
        scene.domain,
        view,
        scene.sensitivity,
        parameters=TRAINING,
        noise=RelativeNoise(NOISE_RELATIVE),
    )


@pytest.fixture
def client(tmp_path, scene, mixture, fit):
    app = create_app(Settings(data_dir=tmp_path))
    with TestClient(app) as client:
        store = app.state.store
        store.put_rig(StoredRig(RIG_ID, "s", scene.rig_definition(), "", scene.H))
        for identity, estimator, method in (
            (MIXTURE_ID, mixture, "wiener_mixture"),
            (FIT_ID, fit, "model_fit"),
        ):
            arrays, metadata = estimator.to_stored()
            store.put_estimator(
                StoredEstimator(identity, RIG_ID, {"method": method}, metadata, "", arrays)
            )
        yield client


def _upload(client, scene, estimator_id):
    response = client.post("/v1/objects", files=_files(scene), data={"estimator_id": estimator_id})
    assert response.status_code == 201, response.text
    return response.json()


def _tiff(client, object_id, **params):
    response = client.get(f"/v1/objects/{object_id}/tiles/5/0/0.tif", params=params)
    assert response.status_code == 200, response.text
    return tifffile.imread(io.BytesIO(response.content))


def _light(scene):
    """A light of the scene's kind that is none of its rig's."""
    if scene.hemisphere:
        return {"directional": {"direction": [0.3, -0.2, 0.87**0.5]}}
    return {"distant": {"theta_deg": 30}}


def _estimated(scene):
    """The layers of the estimated vectors: the BRDF (on a dome the field's value towards
    a direction) and, on a dome, the normals and albedo."""
    return ["brdf", "normals", "albedo"] if scene.hemisphere else ["brdf"]


def test_a_mixture_object_relights_and_offers_class_and_uncertainty(client, scene, mixture):
    body = _upload(client, scene, MIXTURE_ID)
    assert body["layers"] == ["relit", *_estimated(scene), "class", "uncertainty"]
    v = _flat_fielded(scene)
    relit = _tiff(client, body["id"], light=json.dumps(_light(scene)))
    expected = mixture.estimate(v) @ _h_new(scene, _light(scene))
    assert_allclose(relit, expected, rtol=RTOL, atol=RTOL * expected.max())
    classes = _tiff(client, body["id"], layer="class")
    posterior = mixture.posterior(v)
    assert np.mean(classes == np.argmax(posterior.weights, axis=-1)) > 0.99  # float32 ties
    uncertainty = _tiff(client, body["id"], layer="uncertainty")
    assert_allclose(uncertainty, posterior.error_std.mean(axis=-1), rtol=1e-3, atol=1e-5)
    pixel = client.get(f"/v1/objects/{body['id']}/pixels/3,4").json()
    field = pixel["field"] if scene.hemisphere else pixel["brdf"]
    assert_allclose(field, posterior.brdf[4, 3], rtol=1e-4, atol=1e-6)
    assert_allclose(pixel["extra"]["weights"][0], posterior.weights[4, 3], atol=1e-4)
    assert pixel["extra"]["labels"] == ["ward", "matte"]
    # an RTI export is a linear map of the pixel vectors, which the mixture's relighting is not
    export = client.get(f"/v1/objects/{body['id']}/export/relight", params={"type": "ptm"})
    assert export.status_code == 409, export.text
    assert export.headers["content-type"].startswith("application/problem+json")
    assert "wiener_mixture of kind mixture" in export.json()["detail"]


def test_a_model_fit_object_offers_its_parameter_maps(client, scene, fit):
    body = _upload(client, scene, FIT_ID)
    fitted = ["rho_d", "rho_s", "alpha", "residual", "converged"]
    assert body["layers"] == ["relit", *_estimated(scene), *fitted]
    result = fit.estimate(_flat_fielded(scene))
    rho_d = _tiff(client, body["id"], layer="rho_d")
    assert_allclose(rho_d, result.parameters["rho_d"], atol=2e-3)
    assert np.sqrt(np.mean((rho_d - scene.params["rho_d"]) ** 2)) < 0.01
    converged = _tiff(client, body["id"], layer="converged")
    assert converged.mean() > 0.9
    relit = _tiff(client, body["id"], light=json.dumps(_light(scene)))
    expected = np.nan_to_num(result.brdf) @ _h_new(scene, _light(scene))
    assert_allclose(relit, expected, rtol=1e-2, atol=1e-2 * expected.max())
    if scene.hemisphere:  # the fit's own normals ((n + 1)/2) and albedo (its rho_d)
        normals = _tiff(client, body["id"], layer="normals")
        fitted = np.nan_to_num(result.normals, nan=0.0)
        assert_allclose(normals[result.converged], (fitted[result.converged] + 1) / 2, atol=1e-4)
        albedo = _tiff(client, body["id"], layer="albedo")
        assert_allclose(albedo, rho_d, rtol=1e-5, atol=1e-6)
    pixel = client.get(f"/v1/objects/{body['id']}/pixels/5,6").json()
    assert set(pixel["parameters"]) == {"rho_d", "rho_s", "alpha"}
    response = client.get(f"/v1/objects/{body['id']}/tiles/5/0/0.png", params={"layer": "class"})
    assert response.status_code == 422 and "rho_d" in response.json()["detail"]
