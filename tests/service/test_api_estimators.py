"""The estimator endpoints: train (every method, JSON and .npy), list, read, delete, matrix.

The tests marked ``both_rigs`` run on the in-plane and on the hemisphere rig of conftest
(every method, model_fit's training included: on a dome it fits the normal too,
`models.model_fit.hemisphere`).
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from models.estimators import train
from models.grid import AngleGrid
from models.reflectance import sample_brdfs
from tests.service.conftest import (
    DOME_RIG,
    NPY,
    SMALL_RIG,
    SQUARE_RIG,
    WARD_GRID,
    WIENER_REQUEST,
    ClientFactory,
    RigKind,
    assert_problem,
    both_rigs,
    both_stores,
    load_npy,
    npy_bytes,
)

#: Every test here runs on SQLite and on PostgreSQL.
pytestmark = both_stores

#: The API trains with `models` on the same numbers: only rounding may differ.
SAME_COMPUTATION_RTOL = 1e-10
SAME_COMPUTATION_ATOL = 1e-12


def _grid() -> AngleGrid:
    return AngleGrid.from_spec(SMALL_RIG["angles_deg"])


def _samples(rig_kind: RigKind | None = None) -> np.ndarray:
    """The Ward grid's training vectors on the rig of ``rig_kind`` (default in-plane)."""
    if rig_kind is not None and rig_kind.hemisphere:
        return rig_kind.samples(WARD_GRID)
    return sample_brdfs("ward", _grid(), 45.0, WARD_GRID["parameters"])


def _square_rig(rig_kind: RigKind) -> dict:
    """A square rig (m = n = 4) of ``rig_kind``: one light on each angle or direction."""
    if not rig_kind.hemisphere:
        return SQUARE_RIG
    directions = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [-0.6, -0.6, 0.6]]
    lights = [{"directional": {"direction": d}} for d in directions]
    return {"directions": directions, "illuminations": lights}


def _H(client: TestClient, rig_id: str) -> np.ndarray:
    response = client.get(
        f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "application/x-npy"}
    )
    return load_npy(response.content)


def _W(client: TestClient, estimator_id: str) -> np.ndarray:
    response = client.get(
        f"/v1/estimators/{estimator_id}/matrix", headers={"accept": "application/x-npy"}
    )
    assert response.status_code == 200, response.text
    return load_npy(response.content)


class TestTrainEstimator:
    @both_rigs
    def test_wiener_from_a_ward_grid_is_the_models_estimator(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST)
        assert response.status_code == 201
        body = response.json()
        assert response.headers["location"] == f"/v1/estimators/{body['id']}"
        assert body["rig_id"] == rig_id
        assert (body["kind"], body["method"]) == ("linear", "wiener")
        assert (body["m"], body["n"]) == (5, rig_kind.n)
        assert body["domain"] == rig_kind.name
        assert body["noise"] == {"relative": 0.02}
        assert body["summary"]["sample_count"] == 12
        samples = _samples(rig_kind)
        expected = train("wiener", _H(client, rig_id), samples, {"relative": 0.02})
        assert_allclose(
            _W(client, body["id"]),
            expected.W,
            rtol=SAME_COMPUTATION_RTOL,
            atol=SAME_COMPUTATION_ATOL,
        )
        assert_allclose(body["predicted_error"]["error_std"], expected.error_std, rtol=1e-9)
        assert_allclose(
            body["predicted_error"]["predicted_rmse"], expected.predicted_rmse, rtol=1e-9
        )

    @both_rigs
    @pytest.mark.parametrize("method", ["pseudo_inverse", "wiener_affine"])
    def test_other_linear_methods(
        self, client: TestClient, rig_id: str, method: str, rig_kind: RigKind
    ) -> None:
        request = {"method": method, "samples": WARD_GRID, "noise": {"sigma": 0.01}}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        expected = train(method, _H(client, rig_id), _samples(rig_kind), {"sigma": 0.01})
        estimator_id = response.json()["id"]
        assert_allclose(
            _W(client, estimator_id),
            expected.W,
            rtol=SAME_COMPUTATION_RTOL,
            atol=SAME_COMPUTATION_ATOL,
        )
        matrix = client.get(f"/v1/estimators/{estimator_id}/matrix").json()
        assert_allclose(matrix["b"], expected.b, rtol=1e-9, atol=1e-12)

    @both_rigs
    def test_inverse_on_a_square_rig_is_H_inverse(
        self, client: TestClient, rig_kind: RigKind
    ) -> None:
        rig = client.post("/v1/rigs", json=_square_rig(rig_kind)).json()["id"]
        response = client.post(f"/v1/rigs/{rig}/estimators", json={"method": "inverse"})
        assert response.status_code == 201, response.text
        assert response.json()["summary"]["prior"] == "none"
        H = _H(client, rig)
        assert_allclose(_W(client, response.json()["id"]) @ H, np.eye(4), atol=1e-12)

    @both_rigs
    def test_inverse_on_a_non_square_rig_is_422_with_the_condition_number(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json={"method": "inverse"})
        body = assert_problem(response, 422, "square", f"5 x {rig_kind.n}")
        assert body["condition_number"] > 1.0

    @both_rigs
    def test_inverse_on_a_singular_rig_is_422(self, client: TestClient, rig_kind: RigKind) -> None:
        # two identical lights: H is square but singular
        square = _square_rig(rig_kind)
        rig = dict(
            square, illuminations=[square["illuminations"][0]] * 2 + square["illuminations"][2:]
        )
        rig_id = client.post("/v1/rigs", json=rig).json()["id"]
        body = assert_problem(
            client.post(f"/v1/rigs/{rig_id}/estimators", json={"method": "inverse"}), 422
        )
        assert "condition_number" in body

    @both_rigs
    def test_same_request_again_is_200_with_the_same_id(
        self, client: TestClient, rig_id: str, wiener_id: str
    ) -> None:
        reordered = {"noise": {"relative": 2e-2}, "samples": WARD_GRID, "method": "wiener"}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=reordered)
        assert response.status_code == 200
        assert response.json()["id"] == wiener_id
        assert client.get(f"/v1/rigs/{rig_id}/estimators").json()["total"] == 1

    @both_rigs
    def test_other_noise_is_another_estimator(
        self, client: TestClient, rig_id: str, wiener_id: str
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", json={**WIENER_REQUEST, "noise": {"relative": 0.03}}
        )
        assert response.status_code == 201
        assert response.json()["id"] != wiener_id

    @both_rigs
    def test_explicit_brdfs_as_json_and_as_npy_are_one_estimator(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        samples = _samples(rig_kind)
        as_json = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            json={
                "method": "wiener",
                "samples": {"brdfs": samples.tolist()},
                "noise": {"relative": 0.02},
            },
        )
        assert as_json.status_code == 201, as_json.text
        as_npy = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener", "noise_relative": 0.02},
            content=npy_bytes(samples),
            headers=NPY,
        )
        assert as_npy.status_code == 200, as_npy.text
        assert as_npy.json()["id"] == as_json.json()["id"]
        assert as_json.json()["request"]["samples"]["brdfs"]["shape"] == [12, rig_kind.n]

    @both_rigs
    def test_npy_samples_in_float32(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        samples = _samples(rig_kind).astype(np.float32)
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener", "noise_sigma": 0.01},
            content=npy_bytes(samples),
            headers=NPY,
        )
        assert response.status_code == 201, response.text
        expected = train("wiener", _H(client, rig_id), samples.astype(np.float64), {"sigma": 0.01})
        assert_allclose(
            _W(client, response.json()["id"]),
            expected.W,
            rtol=SAME_COMPUTATION_RTOL,
            atol=SAME_COMPUTATION_ATOL,
        )

    @both_rigs
    def test_model_fit(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> None:
        request = {
            "method": "model_fit",
            "model": "ward",
            "samples": WARD_GRID,
            "noise": {"relative": 0.02},
        }
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        body = response.json()
        assert (body["kind"], body["method"], body["model"]) == ("model_fit", "model_fit", "ward")
        assert (body["m"], body["n"]) == (rig_kind.m, rig_kind.n)
        assert body["domain"] == rig_kind.name
        assert body["predicted_error"]["error_std"] is None
        again = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert again.status_code == 200 and again.json()["id"] == body["id"]

    @both_rigs
    def test_model_fit_ggx(self, client: TestClient, rig_id: str) -> None:
        request = {
            "method": "model_fit",
            "model": "ggx",
            "samples": {"model": "ggx", "parameters": {"rho_d": [0, 1], "rho_s": [0, 1],
                                                       "alpha": [0.05, 0.5], "f0": [0, 1]}},
        }  # fmt: skip
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        assert response.json()["model"] == "ggx"

    @both_rigs
    def test_model_fit_auto(self, client: TestClient, rig_id: str) -> None:
        request = {
            "method": "model_fit", "model": "auto", "families": ["ggx", "ward"],
            "noise": {"relative": 0.02},
        }  # fmt: skip
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        body = response.json()
        assert (body["kind"], body["method"], body["model"]) == ("model_fit", "model_fit", "auto")
        assert body["summary"]["families"] == ["ggx", "ward"]
        assert "BIC" in body["summary"]["criterion"]
        assert body["request"]["families"] == ["ggx", "ward"]
        assert body["predicted_error"]["predicted_rmse"] is not None
        again = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert again.status_code == 200 and again.json()["id"] == body["id"]

    def test_model_fit_auto_of_the_default_families(self, client: TestClient, rig_id: str) -> None:
        # the request's identity and defaults: read before the rig's kind matters
        request = {"method": "model_fit", "model": "auto", "families": ["ggx", "ward"]}
        body = client.post(f"/v1/rigs/{rig_id}/estimators", json=request).json()
        # another list of families is another estimator; the default list is all three
        default = client.post(
            f"/v1/rigs/{rig_id}/estimators", json={"method": "model_fit", "model": "auto"}
        )
        assert default.status_code == 201, default.text
        assert default.json()["id"] != body["id"]
        assert default.json()["summary"]["families"] == ["ward", "cook_torrance", "ggx"]

    @pytest.mark.parametrize(
        ("request_body", "fragment"),
        [
            ({"method": "model_fit", "model": "ward", "families": ["ward"]}, "auto"),
            ({"method": "wiener", "samples": WARD_GRID, "families": ["ward"]}, "auto"),
            ({"method": "model_fit", "model": "auto", "samples": WARD_GRID}, "samples"),
            ({"method": "model_fit", "model": "auto", "families": ["ward", "ward"]}, "distinct"),
            ({"method": "model_fit", "model": "auto", "families": ["ward", "lambert"]}, "lambert"),
            ({"method": "model_fit", "model": "auto", "families": []}, "families"),
        ],
    )
    def test_bad_model_selection_is_422(
        self, client: TestClient, rig_id: str, request_body: dict, fragment: str
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request_body)
        assert_problem(response, 422, fragment)

    @pytest.mark.parametrize(
        ("request_body", "fragment"),
        [
            ({"method": "model_fit"}, "model"),
            ({"method": "model_fit", "model": "ward", "samples": {"brdfs": [[0.5] * 9]}}, "brdfs"),
            (
                {
                    "method": "model_fit",
                    "model": "ward",
                    "samples": {**WARD_GRID, "model": "lambert"},
                },
                "differs",
            ),
            ({"method": "wiener", "model": "ward", "samples": WARD_GRID}, "model_fit"),
            ({"method": "wiener_fast", "samples": WARD_GRID}, "method"),
            ({"method": "wiener", "samples": {"rho": [1]}}, "samples"),
            (
                {"method": "wiener", "samples": WARD_GRID, "noise": {"relative": 0.1, "sigma": 1}},
                "at most one",
            ),
            (
                {"method": "wiener", "samples": WARD_GRID, "noise": {"covariance": [[1.0, 0.0]]}},
                "square",
            ),
        ],
    )
    def test_inconsistent_requests_are_422(
        self, client: TestClient, rig_id: str, request_body: dict, fragment: str
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request_body)
        assert_problem(response, 422, fragment)

    @both_rigs
    def test_wiener_without_samples_is_422(self, client: TestClient, rig_id: str) -> None:
        assert_problem(client.post(f"/v1/rigs/{rig_id}/estimators", json={"method": "wiener"}), 422)

    @both_rigs
    def test_model_fit_of_an_unfittable_family_is_422(
        self, client: TestClient, rig_id: str
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", json={"method": "model_fit", "model": "lambert"}
        )
        assert_problem(response, 422, "lambert")

    @both_rigs
    def test_brdfs_of_the_wrong_length_are_422_naming_n(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        request = {"method": "wiener", "samples": {"brdfs": [[0.5] * 4, [0.2] * 4]}}
        body = assert_problem(
            client.post(f"/v1/rigs/{rig_id}/estimators", json=request), 422, f"n = {rig_kind.n}"
        )
        assert body["n"] == rig_kind.n

    @both_rigs
    def test_covariance_of_the_wrong_size_is_422(self, client: TestClient, rig_id: str) -> None:
        request = {**WIENER_REQUEST, "noise": {"covariance": np.eye(3).tolist()}}
        assert_problem(client.post(f"/v1/rigs/{rig_id}/estimators", json=request), 422)

    @both_rigs
    def test_npy_without_method_is_422(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", content=npy_bytes(_samples()), headers=NPY
        )
        assert_problem(response, 422, "method")

    def test_the_api_offers_exactly_the_methods_of_models(self) -> None:
        from models.estimators import METHODS as TRAINERS
        from service.estimators.schemas import LINEAR_METHODS

        assert set(LINEAR_METHODS) == set(TRAINERS)

    def test_npy_for_model_fit_is_422(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "model_fit"},
            content=npy_bytes(_samples()),
            headers=NPY,
        )
        assert_problem(response, 422, "model_fit")

    @both_rigs
    def test_npy_with_nan_is_422(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> None:
        samples = _samples(rig_kind)
        samples[3, 4] = np.nan
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener"},
            content=npy_bytes(samples),
            headers=NPY,
        )
        assert_problem(response, 422, "NaN")

    @both_rigs
    def test_npy_with_huge_values_is_422(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener"},
            content=npy_bytes(np.full((3, rig_kind.n), 1e300)),
            headers=NPY,
        )
        assert_problem(response, 422, "magnitude")

    @both_rigs
    def test_json_with_huge_values_is_422(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        request = {"method": "wiener", "samples": {"brdfs": [[1e300] * rig_kind.n] * 3}}
        assert_problem(client.post(f"/v1/rigs/{rig_id}/estimators", json=request), 422, "brdfs")

    @both_rigs
    def test_npy_of_one_dimension_is_422(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener"},
            content=npy_bytes(np.ones(rig_kind.n)),
            headers=NPY,
        )
        assert_problem(response, 422, "(N, n)")

    @both_rigs
    @pytest.mark.parametrize(
        "noise",
        [{"noise_sigma": "inf"}, {"noise_sigma": "1e308"}, {"noise_relative": "nan"}],
        ids=["sigma-inf", "sigma-huge", "relative-nan"],
    )
    def test_npy_noise_out_of_the_json_bounds_is_422(
        self, client: TestClient, rig_id: str, noise: dict[str, str], rig_kind: RigKind
    ) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            params={"method": "wiener", **noise},
            content=npy_bytes(_samples(rig_kind)),
            headers=NPY,
        )
        assert_problem(response, 422, next(iter(noise)))

    @both_rigs
    def test_query_parameters_contradicting_a_json_body_are_422(
        self, client: TestClient, rig_id: str
    ) -> None:
        # issue 8 item 9: the schema allows them, so agreeing ones are accepted
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", params={"method": "wiener"}, json=WIENER_REQUEST
        )
        assert response.status_code == 201, response.text
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", params={"method": "inverse"}, json=WIENER_REQUEST
        )
        assert_problem(response, 422, "method=inverse")

    @both_rigs
    def test_nan_literal_is_422(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            content=b'{"method": "wiener", "samples": {"brdfs": [[NaN]]}}',
            headers={"content-type": "application/json"},
        )
        assert_problem(response, 422, "non-finite")

    @both_rigs
    def test_malformed_json_is_400(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            content=b'{"method": wiener}',
            headers={"content-type": "application/json"},
        )
        assert_problem(response, 400, "not valid JSON")

    @both_rigs
    def test_other_media_type_is_415(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            content=b"method=wiener",
            headers={"content-type": "application/x-www-form-urlencoded"},
        )
        assert_problem(response, 415, "application/x-npy")

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        response = client.post("/v1/rigs/" + "a" * 64 + "/estimators", json=WIENER_REQUEST)
        assert_problem(response, 404, "no rig")

    @both_rigs
    def test_too_many_samples_is_413(self, make_client: ClientFactory, rig_kind: RigKind) -> None:
        with make_client(max_samples=10) as client:
            rig = client.post("/v1/rigs", json=rig_kind.definition).json()["id"]
            response = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST)
            body = assert_problem(response, 413, "12 training samples", "limit of 10")
        assert body["setting"] == "max_samples"

    @both_rigs
    def test_too_many_sample_values_is_413(
        self, make_client: ClientFactory, rig_kind: RigKind
    ) -> None:
        with make_client(max_sample_values=100) as client:
            rig = client.post("/v1/rigs", json=rig_kind.definition).json()["id"]
            response = client.post(
                f"/v1/rigs/{rig}/estimators",
                params={"method": "wiener"},
                content=npy_bytes(_samples(rig_kind)),
                headers=NPY,
            )
            assert_problem(response, 413, str(12 * rig_kind.n), "limit of 100")

    def test_a_set_with_normals_counts_materials_times_normals(
        self, make_client: ClientFactory
    ) -> None:
        samples = {"model": "lambert", "ranges": {"rho_d": [0.1, 0.9]}, "count": 4,
                   "normals": {"max_tilt_deg": 30.0, "count": 3}}  # fmt: skip
        request = {"method": "wiener", "samples": samples, "noise": {"relative": 0.01}}
        with make_client(max_samples=10) as client:
            rig = client.post("/v1/rigs", json=DOME_RIG).json()["id"]
            response = client.post(f"/v1/rigs/{rig}/estimators", json=request)
            body = assert_problem(response, 413, "12 training samples", "limit of 10")
        assert body["setting"] == "max_samples"
        with make_client(max_samples=12) as client:
            rig = client.post("/v1/rigs", json=DOME_RIG).json()["id"]
            response = client.post(f"/v1/rigs/{rig}/estimators", json=request)
            assert response.status_code == 201, response.text


class TestContract:
    @both_rigs
    def test_linear_bodies_match_the_documented_schemas(
        self, client: TestClient, rig_id: str, wiener_id: str
    ) -> None:
        from service.estimators.schemas import EstimatorMatrixOut, EstimatorOut, EstimatorPage

        EstimatorOut.model_validate(client.get(f"/v1/estimators/{wiener_id}").json())
        EstimatorPage.model_validate(client.get(f"/v1/rigs/{rig_id}/estimators").json())
        EstimatorMatrixOut.model_validate(client.get(f"/v1/estimators/{wiener_id}/matrix").json())

    @both_rigs
    def test_model_fit_bodies_match_the_documented_schemas(
        self, client: TestClient, rig_id: str
    ) -> None:
        from service.estimators.schemas import EstimatorOut

        request = {"method": "model_fit", "model": "ward", "samples": WARD_GRID}
        EstimatorOut.model_validate(
            client.post(f"/v1/rigs/{rig_id}/estimators", json=request).json()
        )


@both_rigs
class TestListEstimators:
    def test_lists_the_rigs_estimators_oldest_first(
        self, client: TestClient, rig_id: str, wiener_id: str, rig_kind: RigKind
    ) -> None:
        other = client.post(
            f"/v1/rigs/{rig_id}/estimators", json={**WIENER_REQUEST, "method": "pseudo_inverse"}
        ).json()["id"]
        other_rig = client.post("/v1/rigs", json=rig_kind.rig(sensitivity=2.0)).json()["id"]
        client.post(f"/v1/rigs/{other_rig}/estimators", json=WIENER_REQUEST)
        body = client.get(f"/v1/rigs/{rig_id}/estimators").json()
        assert body["total"] == 2
        assert [item["id"] for item in body["items"]] == [wiener_id, other]
        assert body["items"][0]["predicted_error"]["predicted_rmse"] > 0
        page = client.get(f"/v1/rigs/{rig_id}/estimators", params={"limit": 1, "offset": 1}).json()
        assert [item["id"] for item in page["items"]] == [other]

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        assert_problem(client.get("/v1/rigs/nope/estimators"), 404)

    def test_limit_over_the_page_size_is_clamped(
        self, make_client: ClientFactory, rig_kind: RigKind
    ) -> None:
        # issue 8 item 9: the schema's bound is the ceiling; a smaller setting clamps
        with make_client(max_page_size=10) as client:
            rig_id = client.post("/v1/rigs", json=rig_kind.rig()).json()["id"]
            response = client.get(f"/v1/rigs/{rig_id}/estimators", params={"limit": 11})
            assert response.status_code == 200
            assert response.json()["limit"] == 10
            assert_problem(
                client.get(f"/v1/rigs/{rig_id}/estimators", params={"limit": 501}), 422, "limit"
            )


@both_rigs
class TestGetEstimator:
    def test_reads_with_predicted_error_and_summary(
        self, client: TestClient, rig_id: str, wiener_id: str, rig_kind: RigKind
    ) -> None:
        body = client.get(f"/v1/estimators/{wiener_id}").json()
        assert body["id"] == wiener_id and body["rig_id"] == rig_id
        assert len(body["predicted_error"]["error_std"]) == rig_kind.n
        if rig_kind.hemisphere:
            assert "angles_deg" not in body and body["domain"] == "hemisphere"
        else:
            assert body["angles_deg"] == _grid().degrees.tolist()
        assert body["summary"]["condition_number_H"] > 1.0
        assert body["request"]["method"] == "wiener"

    def test_unknown_id_is_404(self, client: TestClient) -> None:
        body = assert_problem(client.get("/v1/estimators/" + "b" * 64), 404, "no estimator")
        assert body["type"].endswith("/estimator-not-found")


@both_rigs
class TestDeleteEstimator:
    def test_delete(self, client: TestClient, rig_id: str, wiener_id: str) -> None:
        assert client.delete(f"/v1/estimators/{wiener_id}").status_code == 204
        assert_problem(client.get(f"/v1/estimators/{wiener_id}"), 404)
        assert_problem(
            client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": [[1.0] * 5]}), 404
        )
        assert client.delete(f"/v1/rigs/{rig_id}").status_code == 204

    def test_unknown_id_is_404(self, client: TestClient) -> None:
        assert_problem(client.delete("/v1/estimators/nope"), 404)


class TestEstimatorMatrix:
    @both_rigs
    def test_json_and_npy_agree(self, client: TestClient, wiener_id: str, rig_kind) -> None:
        body = client.get(f"/v1/estimators/{wiener_id}/matrix").json()
        assert (body["n"], body["m"]) == (rig_kind.n, 5)
        assert_array_equal(np.array(body["W"]), _W(client, wiener_id))
        assert body["b"] == [0.0] * rig_kind.n

    @both_rigs
    def test_not_modified_while_it_exists(self, client: TestClient, wiener_id: str) -> None:
        url = f"/v1/estimators/{wiener_id}/matrix"
        etag = client.get(url, headers={"accept": "application/x-npy"}).headers["etag"]
        conditional = {"accept": "application/x-npy", "if-none-match": etag}
        assert client.get(url, headers=conditional).status_code == 304
        assert client.delete(f"/v1/estimators/{wiener_id}").status_code == 204
        assert_problem(client.get(url, headers=conditional), 404)

    def test_model_fit_has_no_matrix_409(self, client: TestClient, rig_id: str) -> None:
        request = {"method": "model_fit", "model": "ward", "samples": WARD_GRID}
        estimator = client.post(f"/v1/rigs/{rig_id}/estimators", json=request).json()["id"]
        assert_problem(client.get(f"/v1/estimators/{estimator}/matrix"), 409, "no linear matrix")

    @both_rigs
    def test_unacceptable_accept_is_406(self, client: TestClient, wiener_id: str) -> None:
        response = client.get(f"/v1/estimators/{wiener_id}/matrix", headers={"accept": "image/png"})
        assert_problem(response, 406)

    def test_unknown_id_is_404(self, client: TestClient) -> None:
        assert_problem(client.get("/v1/estimators/nope/matrix"), 404)
