"""The ``.npy`` operations (issue 13): the binary forms of the negotiated endpoints.

Each answers what its negotiated sibling answers with ``application/x-npy`` (the same bytes
and ETag), refuses other bodies with 415 and an ``Accept`` without .npy with 406, while the
sibling keeps both forms (the fixed contract of docs/http.md, 'Compatibility'). Every
test runs on an in-plane and on a hemisphere rig.
"""

from __future__ import annotations

import io

import numpy as np
from fastapi.testclient import TestClient
from numpy.testing import assert_array_equal

from tests.service.conftest import (
    NPY,
    NPY_BOTH,
    WARD_GRID,
    WIENER_REQUEST,
    RigKind,
    assert_problem,
    both_rigs,
    load_npy,
    npy_bytes,
)

pytestmark = both_rigs

ACCEPT_NPY = {"accept": "application/x-npy"}


class TestSystemMatrixNpy:
    def test_same_bytes_and_etag_as_negotiated(self, client: TestClient, rig_id: str) -> None:
        negotiated = client.get(f"/v1/rigs/{rig_id}/system-matrix", headers=ACCEPT_NPY)
        direct = client.get(f"/v1/rigs/{rig_id}/system-matrix.npy")
        assert direct.status_code == 200
        assert direct.headers["content-type"] == "application/x-npy"
        assert direct.content == negotiated.content
        assert direct.headers["etag"] == negotiated.headers["etag"]
        again = client.get(
            f"/v1/rigs/{rig_id}/system-matrix.npy",
            headers={"if-none-match": direct.headers["etag"]},
        )
        assert again.status_code == 304

    def test_accept_without_npy_is_406(self, client: TestClient, rig_id: str) -> None:
        response = client.get(
            f"/v1/rigs/{rig_id}/system-matrix.npy", headers={"accept": "application/json"}
        )
        assert_problem(response, 406, "application/x-npy")

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        assert_problem(client.get("/v1/rigs/" + "a" * 64 + "/system-matrix.npy"), 404, "no rig")


class TestSimulateNpy:
    def test_pixels_as_npy(self, client: TestClient, rig_id: str) -> None:
        request = {"model": "ward", "parameters": WARD_GRID["parameters"], "seed": 3}
        pixels_json = client.post(f"/v1/rigs/{rig_id}/simulate", json=request).json()["pixels"]
        response = client.post(f"/v1/rigs/{rig_id}/simulate.npy", json=request)
        assert response.status_code == 200
        assert response.headers["content-type"] == "application/x-npy"
        assert_array_equal(load_npy(response.content), np.asarray(pixels_json))

    def test_body_must_be_json(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate.npy", content=npy_bytes(np.ones((2, 9))), headers=NPY
        )
        assert_problem(response, 415, "application/json")


class TestTrainEstimatorNpy:
    def test_same_estimator_as_json_brdfs(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        brdfs = np.random.default_rng(7).uniform(0.05, 0.9, (20, rig_kind.n))
        json_request = {
            "method": "wiener",
            "samples": {"brdfs": brdfs.tolist()},
            "noise": {"relative": 0.02},
        }
        from_json = client.post(f"/v1/rigs/{rig_id}/estimators", json=json_request)
        assert from_json.status_code == 201, from_json.text
        from_npy = client.post(
            f"/v1/rigs/{rig_id}/estimators.npy?method=wiener&noise_relative=0.02",
            content=npy_bytes(brdfs),
            headers=NPY,
        )
        assert from_npy.status_code == 200, from_npy.text
        assert from_npy.json()["id"] == from_json.json()["id"]
        assert from_npy.headers["location"] == f"/v1/estimators/{from_json.json()['id']}"

    def test_method_is_required_and_an_enum(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        body = npy_bytes(np.ones((3, rig_kind.n)))
        path = f"/v1/rigs/{rig_id}/estimators.npy"
        missing = client.post(path, content=body, headers=NPY)
        assert_problem(missing, 422, "query.method")
        model_fit = client.post(path + "?method=model_fit", content=body, headers=NPY)
        assert_problem(model_fit, 422, "query.method")

    def test_json_body_is_415(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators.npy?method=wiener", json=WIENER_REQUEST
        )
        body = assert_problem(response, 415, "application/x-npy")
        assert body["accepted"] == ["application/x-npy"]

    def test_the_json_path_still_reads_npy(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators?method=pseudo_inverse",
            content=npy_bytes(np.ones((3, rig_kind.n))),
            headers=NPY,
        )
        assert response.status_code == 201, response.text


class TestEstimatorMatrixNpy:
    def test_same_bytes_as_negotiated(self, client: TestClient, wiener_id: str) -> None:
        negotiated = client.get(f"/v1/estimators/{wiener_id}/matrix", headers=ACCEPT_NPY)
        direct = client.get(f"/v1/estimators/{wiener_id}/matrix.npy")
        assert direct.status_code == 200
        assert direct.content == negotiated.content
        assert direct.headers["etag"] == negotiated.headers["etag"]


class TestEstimateNpy:
    def test_same_bytes_as_negotiated(self, client: TestClient, wiener_id: str) -> None:
        pixels = npy_bytes(np.linspace(0.1, 1.0, 4 * 5, dtype=np.float32).reshape(4, 5))
        path = f"/v1/estimators/{wiener_id}/estimate"
        negotiated = client.post(path, content=pixels, headers=NPY_BOTH)
        direct = client.post(path + ".npy", content=pixels, headers=NPY)
        assert direct.status_code == 200
        assert direct.headers["content-type"] == "application/x-npy"
        assert direct.content == negotiated.content
        assert load_npy(direct.content).dtype == np.float32

    def test_json_body_is_415(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate.npy", json={"pixels": [[1, 2, 3, 4, 5]]}
        )
        assert_problem(response, 415, "application/x-npy")

    def test_wrong_pixel_length_is_422(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate.npy",
            content=npy_bytes(np.ones((2, 3))),
            headers=NPY,
        )
        assert_problem(response, 422, "m = 5")


class TestEstimateNpz:
    def test_same_arrays_as_negotiated(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        pixels = {"pixels": np.linspace(0.1, 1.0, 3 * 5).reshape(3, 5).tolist()}
        path = f"/v1/estimators/{wiener_id}/estimate"
        negotiated = client.post(path, json=pixels, headers={"accept": "application/x-npz"})
        direct = client.post(path + ".npz", json=pixels)
        assert direct.status_code == 200, direct.text
        assert direct.headers["content-type"] == "application/x-npz"
        expected = np.load(io.BytesIO(negotiated.content))
        answer = np.load(io.BytesIO(direct.content))
        assert sorted(answer.files) == sorted(expected.files)
        for name in expected.files:
            assert_array_equal(answer[name], expected[name])
        from_npy = client.post(
            path + ".npz", content=npy_bytes(np.asarray(pixels["pixels"])), headers=NPY
        )
        field = rig_kind.field
        assert_array_equal(np.load(io.BytesIO(from_npy.content))[field], expected[field])
