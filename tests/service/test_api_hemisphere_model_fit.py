"""model_fit on hemisphere rigs over HTTP (issue 18): a family's parameters and the normal
per pixel (models.model_fit.hemisphere), trained on a dome, answered as JSON, .npy, .npz
and image maps, against closed forms.

The dome of tests/service/test_api_hemisphere (49 directional lights, a 15-degree domain).
Pixels are the service's own exact simulation (``"exact": true``: each light on its own
ray, the fit's forward model), of known Ward materials at a normal tilted 25 degrees, so
the fit gives them back to the fit's rounding; the images are a small sphere rendered
the same way, as 16-bit PNG frames.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from typing import Any

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.directions import DirectionSet
from models.domain import ray_matrix
from models.lights import illumination_from_spec
from models.reflectance import reflectance_field
from models.reflectance.hemisphere import ward_to_rti
from service.app import create_app
from service.settings import Settings
from tests.service.conftest import NPY_BOTH, assert_problem, load_npy, npy_bytes
from tests.service.test_api_hemisphere import RESOLUTION, dome_rig

TILT = math.radians(25.0)
NORMAL = [math.sin(TILT) * math.cos(2.0), math.sin(TILT) * math.sin(2.0), math.cos(TILT)]
WARD = {"rho_d": [0.35, 0.7], "rho_s": [0.1, 0.3], "alpha": [0.15, 0.3]}
#: The fit's ranges (a smaller seeding table than Ward's whole range: faster training).
RANGES = {"rho_d": [0.0, 1.0], "rho_s": [0.0, 1.0], "alpha": [0.05, 0.6]}
NPZ = "application/x-npz"

NORMAL_DEG = 1e-3
"""Exact pixels of Ward materials: the fitted normal (measured below 1e-5 degree)."""

PARAMETER_RTOL = 1e-5
"""Exact pixels: Ward's parameters (measured below 1e-9 relative)."""

SPHERE_NORMAL_DEG = 0.01
"""The rendered sphere (16-bit frames, tilts below 60 degrees): the mean normal error of
output=normals (measured 0.002 degree: the frames' rounding)."""


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    data = tmp_path_factory.mktemp("brdf-hemifit")
    with TestClient(create_app(Settings(data_dir=data))) as test_client:
        yield test_client


@pytest.fixture(scope="module")
def dome_id(client: TestClient) -> str:
    response = client.post("/v1/rigs", json=dome_rig())
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture(scope="module")
def ward_fit(client: TestClient, dome_id: str) -> dict[str, Any]:
    request = {"method": "model_fit", "model": "ward",
               "samples": {"model": "ward", "parameters": RANGES}}  # fmt: skip
    response = client.post(f"/v1/rigs/{dome_id}/estimators", json=request)
    assert response.status_code == 201, response.text
    return response.json()


def _truth(client: TestClient, dome_id: str) -> dict[str, Any]:
    body = {"model": "ward", "parameters": WARD, "normal": NORMAL, "exact": True}
    response = client.post(f"/v1/rigs/{dome_id}/simulate", json=body)
    assert response.status_code == 200, response.text
    return response.json()


def _estimate(client: TestClient, estimator_id: str, pixels: Any, **params: Any) -> Any:
    return client.post(
        f"/v1/estimators/{estimator_id}/estimate", json={"pixels": pixels}, params=params
    )


def _angle_deg(normals: Any, truth: Any) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.asarray(normals) @ np.asarray(truth), -1.0, 1.0)))


class TestTrainAndEstimate:
    def test_the_estimator(self, ward_fit: dict[str, Any]) -> None:
        assert ward_fit["method"] == "model_fit" and ward_fit["domain"] == "hemisphere"
        assert (ward_fit["m"], ward_fit["n"]) == (49, DirectionSet.from_resolution(RESOLUTION).n)

    def test_json_answers_the_field_normals_parameters_and_maps(
        self, client: TestClient, dome_id: str, ward_fit: dict[str, Any]
    ) -> None:
        truth = _truth(client, dome_id)
        response = _estimate(client, ward_fit["id"], truth["pixels"], include="kd,ks,gloss")
        assert response.status_code == 200, response.text
        answer = response.json()
        assert set(answer) >= {"field", "normals", "albedo", "parameters", "residual",
                               "converged", "kd", "ks", "gloss"}  # fmt: skip
        assert "brdf" not in answer
        assert all(answer["converged"])
        assert (_angle_deg(answer["normals"], NORMAL) < NORMAL_DEG).all()
        for name in ("rho_d", "rho_s", "alpha"):
            expected = truth["parameters"][name]
            assert_allclose(answer["parameters"][name], expected, rtol=PARAMETER_RTOL)
        assert_allclose(answer["field"], truth["field"], rtol=1e-5, atol=1e-7)
        assert_allclose(answer["albedo"], truth["parameters"]["rho_d"], rtol=PARAMETER_RTOL)
        kd, ks, gloss = ward_to_rti(*(np.array(truth["parameters"][k]) for k in WARD))
        assert_allclose(answer["kd"], kd, rtol=PARAMETER_RTOL)
        assert_allclose(answer["ks"], ks, rtol=PARAMETER_RTOL)
        assert_allclose(answer["gloss"], gloss, rtol=1e-4)

    def test_npy_answers_the_field_and_npz_every_array(
        self, client: TestClient, dome_id: str, ward_fit: dict[str, Any]
    ) -> None:
        truth = _truth(client, dome_id)
        pixels = np.asarray(truth["pixels"], dtype=np.float32)
        url = f"/v1/estimators/{ward_fit['id']}/estimate"
        response = client.post(url, content=npy_bytes(pixels), headers=NPY_BOTH)
        assert response.status_code == 200, response.text
        field = load_npy(response.content)
        assert field.shape == (pixels.shape[0], ward_fit["n"])
        # float32 pixels: within float32 rounding amplified by the fit, of the field's scale
        assert_allclose(field, truth["field"], rtol=0, atol=1e-4 * np.abs(field).max())
        arrays = np.load(io.BytesIO(client.post(
            url, content=npy_bytes(pixels), headers={**NPY_BOTH, "accept": NPZ}
        ).content))  # fmt: skip
        assert {"field", "normals", "albedo", "kd", "ks", "gloss", "residual", "converged",
                "parameter_alpha"} <= set(arrays.files)  # fmt: skip
        assert (_angle_deg(arrays["normals"], NORMAL) < 0.01).all()

    def test_model_selection(self, client: TestClient, dome_id: str) -> None:
        request = {"method": "model_fit", "model": "auto", "families": ["ward", "ggx"]}
        response = client.post(f"/v1/rigs/{dome_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        truth = _truth(client, dome_id)
        answer = _estimate(client, response.json()["id"], truth["pixels"][:2]).json()
        assert answer["family"] == ["ward", "ward"]
        assert (_angle_deg(answer["normals"], NORMAL) < NORMAL_DEG).all()


class TestImages:
    def test_output_normals_and_kd_of_a_sphere(self, client: TestClient) -> None:
        scale = 20_000.0  # the camera's counts of a white diffuser lit head-on
        rig = client.post("/v1/rigs", json=dome_rig(sensitivity=scale)).json()
        request = {"method": "model_fit", "model": "ward",
                   "samples": {"model": "ward", "parameters": RANGES}}  # fmt: skip
        trained = client.post(f"/v1/rigs/{rig['id']}/estimators", json=request)
        assert trained.status_code == 201, trained.text
        size, radius = 10, 4.5
        row, col = np.mgrid[0:size, 0:size].astype(np.float64)
        x, y = (col - (size - 1) / 2) / radius, ((size - 1) / 2 - row) / radius
        inside = x * x + y * y < np.sin(np.radians(60.0)) ** 2
        z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))
        normals = np.where(inside[..., None], np.stack([x, y, z], -1), [0.0, 0.0, 1.0])
        lights = [illumination_from_spec(s) for s in dome_rig()["illuminations"]]
        w, A = ray_matrix(lights)
        fields = reflectance_field("ward", w, normals.reshape(-1, 3), rho_d=0.5, rho_s=0.2,
                                   alpha=0.25)  # fmt: skip
        frames = np.rint(scale * (fields @ A.T)).T.reshape(len(lights), size, size)
        assert frames.max() < 65535
        files = [("images", (f"f_{i:02d}.png", bytes(imagecodecs.png_encode(f)), "image/png"))
                 for i, f in enumerate(np.ascontiguousarray(frames, np.uint16))]  # fmt: skip
        url = f"/v1/estimators/{trained.json()['id']}/estimate/images"
        data = {"output": "normals", "format": "npy"}
        answer = client.post(url, files=files, data=data)
        assert answer.status_code == 200, answer.text
        got = np.load(io.BytesIO(answer.content))
        assert got.shape == (size, size, 3) and got.dtype == np.float32
        error = np.degrees(np.arccos(np.clip(np.sum(got * normals, -1), -1.0, 1.0)))
        assert error.mean() < SPHERE_NORMAL_DEG, error.mean()
        answer = client.post(url, files=files, data={**data, "output": "kd"})
        assert answer.status_code == 200, answer.text
        assert_allclose(np.load(io.BytesIO(answer.content)), 0.5, rtol=1e-3)


class TestBadInput:
    def test_pixels_of_the_wrong_length(self, client: TestClient, ward_fit: dict) -> None:
        assert_problem(_estimate(client, ward_fit["id"], [[0.1] * 7]), 422, "49")

    def test_an_include_a_fit_has_not(self, client: TestClient, ward_fit: dict) -> None:
        response = _estimate(client, ward_fit["id"], [[0.1] * 49], include="weights")
        assert_problem(response, 422, "weights")

    def test_a_family_the_fit_cannot_fit(self, client: TestClient, dome_id: str) -> None:
        request = {"method": "model_fit", "model": "lambert"}
        assert_problem(client.post(f"/v1/rigs/{dome_id}/estimators", json=request), 422)

    def test_saturation_is_for_model_fits(
        self, client: TestClient, dome_id: str, ward_fit: dict
    ) -> None:
        flagged = _estimate(client, ward_fit["id"], [[0.5] * 49], saturation=0.4).json()
        assert flagged["converged"] == [False]
        request = {"method": "pseudo_inverse"}
        inverse = client.post(f"/v1/rigs/{dome_id}/estimators", json=request).json()
        assert_problem(_estimate(client, inverse["id"], [[0.5] * 49], saturation=0.4), 422)
