"""Training and estimation on hemisphere rigs over HTTP (issue 18, DESIGN 5).

A dome of 49 directional lights on a 15-degree hemisphere domain (n = 104). Pixels are
simulated by the service itself (``POST /v1/rigs/{id}/simulate`` with a tilted
``normal``) from known materials; the estimated fields, normals, albedo and Ward maps are
compared with the truth. The tolerances are the estimation's own error, measured with
these rigs and priors and stated at each assertion, with a margin for other platforms'
rounding: Wiener estimation from 49 values of a 104-value field is not exact.

One application serves the module (training takes a few seconds per estimator).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.directions import DirectionSet
from models.domain import channel_gains
from models.field_maps import normals_albedo
from models.lights import illumination_from_spec
from models.reflectance.hemisphere import ward_to_rti
from service.app import create_app
from service.settings import Settings
from tests.service.conftest import NPY_BOTH, assert_problem, load_npy, npy_bytes
from tests.service.test_api_hemisphere import RESOLUTION, dome_directions, dome_rig

#: The prior of the Ward tests: random Ward materials times normals tilted up to 35 degrees.
WARD_PRIOR: dict[str, Any] = {
    "model": "ward",
    "ranges": {"rho_d": [0.1, 0.9], "rho_s": [0.0, 0.3], "alpha": [0.15, 0.4]},
    "count": 150,
    "seed": 3,
    "normals": {"max_tilt_deg": 35, "count": 12},
}
#: Diffuse materials of the named prior "matte" times the same normals.
MATTE_PRIOR: dict[str, Any] = {"prior": "matte", "normals": {"max_tilt_deg": 35, "count": 12}}

#: The truth: a normal tilted 25 degrees (azimuth 2 rad) and four Ward materials.
TILT = math.radians(25.0)
NORMAL = [math.sin(TILT) * math.cos(2.0), math.sin(TILT) * math.sin(2.0), math.cos(TILT)]
WARD = {"rho_d": [0.35, 0.7], "rho_s": [0.02, 0.15], "alpha": [0.3]}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    data = tmp_path_factory.mktemp("brdf-hemisphere")
    with TestClient(create_app(Settings(data_dir=data))) as test_client:
        yield test_client


@pytest.fixture(scope="module")
def dome_id(client: TestClient) -> str:
    response = client.post("/v1/rigs", json=dome_rig())
    assert response.status_code == 201, response.text
    return response.json()["id"]


def train(client: TestClient, rig_id: str, request: dict[str, Any]) -> dict[str, Any]:
    response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
    assert response.status_code in (200, 201), response.text
    return response.json()


def simulate(client: TestClient, rig_id: str, model: str, parameters: dict, **extra: Any) -> dict:
    body = {"model": model, "parameters": parameters, "normal": NORMAL, **extra}
    response = client.post(f"/v1/rigs/{rig_id}/simulate", json=body)
    assert response.status_code == 200, response.text
    return response.json()


def estimate(client: TestClient, estimator_id: str, pixels: Any, **params: Any) -> dict:
    response = client.post(
        f"/v1/estimators/{estimator_id}/estimate", json={"pixels": pixels}, params=params
    )
    assert response.status_code == 200, response.text
    return response.json()


def angle_deg(normals: Any, truth: Any) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.asarray(normals) @ np.asarray(truth), -1.0, 1.0)))


class TestTrainOnADome:
    @pytest.mark.parametrize("method", ["wiener", "wiener_affine", "wiener_mixture"])
    def test_wiener_methods_recover_field_normals_and_ward_maps(
        self, client: TestClient, dome_id: str, method: str
    ) -> None:
        request = {"method": method, "samples": WARD_PRIOR, "noise": {"relative": 0.01}}
        if method == "wiener_mixture":
            request["components"] = 3
        estimator = train(client, dome_id, request)
        assert estimator["domain"] == "hemisphere" and "angles_deg" not in estimator
        assert (estimator["m"], estimator["n"]) == (49, DirectionSet.from_resolution(RESOLUTION).n)
        assert estimator["summary"]["sample_count"] == 150 * 12  # materials times normals
        truth = simulate(client, dome_id, "ward", WARD)
        answer = estimate(client, estimator["id"], truth["pixels"], include="kd,ks,gloss")
        assert set(answer) >= {"estimator_id", "field", "normals", "albedo", "kd", "ks", "gloss"}
        assert "brdf" not in answer and "angles_deg" not in answer
        field, true_field = np.array(answer["field"]), np.array(truth["field"])
        # relative RMSE of the field: measured 0.026-0.10 (the sharper lobes the worst)
        error = np.sqrt(((field - true_field) ** 2).mean(axis=1) / (true_field**2).mean(axis=1))
        assert (error < 0.15).all(), error
        kd, ks = np.array(answer["kd"]), np.array(answer["ks"])
        true_kd = np.repeat(WARD["rho_d"], 2)
        true_ks = np.tile(WARD["rho_s"], 2)
        assert_allclose(kd, true_kd, rtol=0.04)  # measured within 1.3 %
        assert_allclose(ks, true_ks, rtol=0, atol=0.025)  # measured within 0.016
        # gloss (alpha) where the lobe shows (rho_s = 0.15; with 0.02 it is barely
        # determined): measured 0.16-0.17 against 0.19, the rig's 49 lights and 15-degree
        # domain broaden a lobe of alpha 0.3
        diffuse = np.array(truth["parameters"]["rho_s"]) == 0.02
        true_gloss = ward_to_rti(0.5, 0.1, 0.3)[2]
        assert_allclose(np.array(answer["gloss"])[~diffuse], true_gloss, rtol=0, atol=0.05)
        # normals refined by Lambertian least squares (models.field_refine; the moment
        # alone measured 1.0-2.0 deg with rho_s = 0.02): with rho_s = 0.02 measured
        # 0.27-0.49 deg, with the broad lobe of rho_s = 0.15 (alpha 0.3, its tails
        # outside the mirror cone) 2.0-4.7 deg
        errors = angle_deg(answer["normals"], NORMAL)
        assert (errors[diffuse] < 1.0).all() and (errors[~diffuse] < 6.0).all(), errors
        assert_allclose(np.linalg.norm(answer["normals"], axis=1), 1.0, rtol=1e-6)

    def test_a_named_prior_with_normals_recovers_diffuse_normals_and_albedo(
        self, client: TestClient, dome_id: str
    ) -> None:
        estimator = train(client, dome_id, {"method": "wiener", "samples": MATTE_PRIOR})
        truth = simulate(client, dome_id, "lambert", {"rho_d": [0.35, 0.7]})
        answer = estimate(client, estimator["id"], truth["pixels"])
        # measured: normals within 0.08 degree, albedo within 0.1 %
        assert (angle_deg(answer["normals"], NORMAL) < 0.5).all()
        assert_allclose(answer["albedo"], [0.35, 0.7], rtol=0.01)
        assert estimator["request"]["samples"] == MATTE_PRIOR | {
            "normals": {"max_tilt_deg": 35.0, "count": 12, "seed": 0}
        }

    def test_pseudo_inverse_fields_reproduce_the_pixels(
        self, client: TestClient, dome_id: str
    ) -> None:
        estimator = train(client, dome_id, {"method": "pseudo_inverse", "samples": WARD_PRIOR})
        truth = simulate(client, dome_id, "ward", WARD)
        field = np.array(estimate(client, estimator["id"], truth["pixels"])["field"])
        H = load_npy(
            client.get(
                f"/v1/rigs/{dome_id}/system-matrix", headers={"accept": "application/x-npy"}
            ).content
        )
        # the minimum-norm solution of H f = v (H has full row rank 49 < n)
        pixels = np.array(truth["pixels"])
        assert_allclose(field @ H.T, pixels, rtol=1e-9, atol=1e-12 * np.abs(pixels).max())

    def test_inverse_on_a_square_rig(self, client: TestClient) -> None:
        # the domain is the lights' own directions: each ray falls on one direction, H = I
        directions = dome_directions()
        lights = [{"directional": {"direction": d}} for d in directions]
        response = client.post("/v1/rigs", json={"directions": directions, "illuminations": lights})
        assert response.status_code == 201, response.text
        rig_id = response.json()["id"]
        estimator = train(client, rig_id, {"method": "inverse"})
        pixels = np.random.default_rng(5).uniform(0.0, 1.0, (3, len(directions)))
        field = estimate(client, estimator["id"], pixels.tolist())["field"]
        assert_allclose(field, pixels, rtol=1e-12)

    def test_explicit_fields_of_the_wrong_length_are_422(
        self, client: TestClient, dome_id: str
    ) -> None:
        request = {"method": "wiener", "samples": {"brdfs": [[0.1] * 7, [0.2] * 7]}}
        response = client.post(f"/v1/rigs/{dome_id}/estimators", json=request)
        assert_problem(response, 422, "104 directions")

    def test_normals_on_an_in_plane_rig_are_422(self, client: TestClient) -> None:
        from tests.service.conftest import SMALL_RIG

        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        request = {"method": "wiener", "samples": WARD_PRIOR}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert_problem(response, 422, "hemisphere")


class TestEstimateAnswers:
    @pytest.fixture(scope="class")
    def wiener(self, client: TestClient, dome_id: str) -> dict[str, Any]:
        return train(client, dome_id, {"method": "wiener", "samples": WARD_PRIOR})

    def test_npy_is_the_field(self, client: TestClient, dome_id: str, wiener: dict) -> None:
        truth = simulate(client, dome_id, "ward", WARD)
        pixels = np.array(truth["pixels"], dtype=np.float32)
        response = client.post(
            f"/v1/estimators/{wiener['id']}/estimate", content=npy_bytes(pixels), headers=NPY_BOTH
        )
        assert response.status_code == 200, response.text
        field = load_npy(response.content)
        assert field.shape == (4, wiener["n"]) and field.dtype == np.float32
        as_json = np.array(estimate(client, wiener["id"], truth["pixels"])["field"])
        # float32 against float64 arithmetic: within float32 rounding of the field's scale
        assert_allclose(field, as_json, rtol=0, atol=1e-5 * np.abs(as_json).max())

    def test_npz_holds_every_array(self, client: TestClient, dome_id: str, wiener: dict) -> None:
        truth = simulate(client, dome_id, "ward", WARD)
        response = client.post(
            f"/v1/estimators/{wiener['id']}/estimate.npz", json={"pixels": truth["pixels"]}
        )
        assert response.status_code == 200, response.text
        import io

        arrays = np.load(io.BytesIO(response.content))
        assert set(arrays.files) == {"field", "normals", "albedo", "kd", "ks", "gloss"}
        assert arrays["field"].shape == (4, wiener["n"]) and arrays["normals"].shape == (4, 3)
        answer = estimate(client, wiener["id"], truth["pixels"], include="kd,ks,gloss")
        for name in arrays.files:
            assert_allclose(arrays[name], answer[name], rtol=1e-12, atol=1e-15)

    def test_json_without_include_has_no_ward_maps(
        self, client: TestClient, dome_id: str, wiener: dict
    ) -> None:
        truth = simulate(client, dome_id, "ward", WARD)
        answer = estimate(client, wiener["id"], truth["pixels"], include="gloss")
        assert "gloss" in answer and "kd" not in answer and "ks" not in answer

    def test_unknown_include_is_422(self, client: TestClient, wiener: dict) -> None:
        response = client.post(
            f"/v1/estimators/{wiener['id']}/estimate",
            json={"pixels": [[0.1] * 49]},
            params={"include": "roughness"},
        )
        assert_problem(response, 422, "roughness", "kd, ks, gloss")

    def test_pixels_of_the_wrong_length_are_422(self, client: TestClient, wiener: dict) -> None:
        response = client.post(
            f"/v1/estimators/{wiener['id']}/estimate", json={"pixels": [[0.1] * 5]}
        )
        assert_problem(response, 422, "m = 49")

    def test_channel_on_scalar_lights_is_422(self, client: TestClient, wiener: dict) -> None:
        response = client.post(
            f"/v1/estimators/{wiener['id']}/estimate",
            json={"pixels": [[0.1] * 49]},
            params={"channel": 0},
        )
        assert_problem(response, 422, "scalar intensities")


class TestColourLights:
    def test_each_channel_is_divided_by_its_gains(self, client: TestClient) -> None:
        rng = np.random.default_rng(11)
        colours = rng.uniform(0.5, 1.5, (49, 3))
        rig = dome_rig()
        for spec, colour in zip(rig["illuminations"], colours, strict=True):
            spec["directional"]["intensity"] = colour.tolist()
        response = client.post("/v1/rigs", json=rig)
        assert response.status_code == 201, response.text
        rig_id = response.json()["id"]
        estimator = train(client, rig_id, {"method": "wiener", "samples": WARD_PRIOR})
        lights = [illumination_from_spec(spec) for spec in rig["illuminations"]]
        gains = channel_gains(lights)
        assert gains is not None and gains.shape == (49, 3)
        # H uses each light's mean intensity: v are the pixels of a grey (mean) light
        v = np.array(simulate(client, rig_id, "ward", WARD)["pixels"])
        matrix = client.get(f"/v1/estimators/{estimator['id']}/matrix").json()
        expected = v @ np.array(matrix["W"]).T + np.array(matrix["b"])
        for channel in range(3):
            answer = estimate(client, estimator["id"], (v * gains[:, channel]).tolist(),
                              channel=channel)  # fmt: skip
            scale = np.abs(expected).max()
            assert_allclose(answer["field"], expected, rtol=0, atol=1e-12 * scale)
        missing = client.post(
            f"/v1/estimators/{estimator['id']}/estimate", json={"pixels": v.tolist()}
        )
        assert_problem(missing, 422, "per-channel", "channel=c")
        beyond = client.post(
            f"/v1/estimators/{estimator['id']}/estimate",
            json={"pixels": v.tolist()},
            params={"channel": 3},
        )
        assert_problem(beyond, 422, "0 to 2")

    def test_channel_on_an_in_plane_estimator_is_422(self, client: TestClient) -> None:
        from tests.service.conftest import SMALL_RIG, WIENER_REQUEST

        rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        estimator = train(client, rig_id, WIENER_REQUEST)
        response = client.post(
            f"/v1/estimators/{estimator['id']}/estimate",
            json={"pixels": [[0.1] * 5]},
            params={"channel": 0},
        )
        assert_problem(response, 422, "channel")


class TestShinyNormals:
    def test_a_specular_lobe_does_not_pull_the_normal(self, client: TestClient) -> None:
        # 24 lights on a 10-degree domain, a Ward material with a small lobe at a normal
        # tilted 30 degrees: the field's moment is pulled towards the mirror direction
        # (measured 5.2 degrees off, albedo 0.62); the normals and albedo of the answer
        # are the Lambertian least squares on the lights' directions, the mirror cone left
        # out (models.field_refine): measured 1.1 degrees and 0.616
        rig = client.post("/v1/rigs", json=dome_rig(24, 10.0)).json()
        prior = {"prior": "common-materials", "normals": {"max_tilt_deg": 60, "count": 12}}
        estimator = train(client, rig["id"], {"method": "wiener", "samples": prior})
        normal = [0.5, 0.0, math.sqrt(0.75)]
        truth = simulate(client, rig["id"], "ward",
                         {"rho_d": 0.6, "rho_s": 0.05, "alpha": 0.2}, normal=normal)  # fmt: skip
        answer = estimate(client, estimator["id"], truth["pixels"])
        moment, _ = normals_albedo(np.array(answer["field"]), DirectionSet.from_resolution(10.0))
        before, after = angle_deg(moment, normal)[0], angle_deg(answer["normals"], normal)[0]
        assert before > 3.0  # the case is shiny: the moment is off (measured 5.2 degrees)
        assert after < 2.5 and after < before / 2
        assert_allclose(answer["albedo"], 0.6, rtol=0.05)
