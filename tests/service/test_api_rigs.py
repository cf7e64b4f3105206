"""The rig endpoints: register, list, read, delete, system matrix, simulate.

The tests marked ``both_rigs`` run on the in-plane and on the hemisphere rig of conftest.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from models.domain import ray_matrix
from models.grid import AngleGrid
from models.lights import illumination_from_spec
from models.reflectance import parameter_combinations
from models.reflectance.hemisphere import reflectance_field
from models.system import simulate_exact, system_matrix
from tests.service.conftest import (
    NPY,
    SMALL_RIG,
    WIENER_REQUEST,
    ClientFactory,
    RigKind,
    assert_problem,
    both_rigs,
    both_stores,
    load_npy,
    small_rig,
)

#: Every test here runs on SQLite and on PostgreSQL.
pytestmark = both_stores

#: H from the API and from `models` are the same computation on the same numbers.
SAME_COMPUTATION_RTOL = 1e-12


def _models_H(rig: dict) -> np.ndarray:
    grid = AngleGrid.from_spec(rig["angles_deg"])
    lights = [illumination_from_spec(spec) for spec in rig["illuminations"]]
    return system_matrix(lights, grid, rig.get("sensitivity", 1.0))


class TestRegisterRig:
    def test_new_rig_is_201_with_location_and_id(self, client: TestClient) -> None:
        response = client.post("/v1/rigs", json=SMALL_RIG)
        assert response.status_code == 201
        body = response.json()
        assert len(body["id"]) == 64
        assert response.headers["location"] == f"/v1/rigs/{body['id']}"
        assert body["label"] == "small test rig"
        assert (body["m"], body["n"]) == (5, 9)
        assert body["angles_deg"] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
        assert body["view_deg"] == 45.0
        singular = np.linalg.svd(_models_H(SMALL_RIG), compute_uv=False)
        assert_allclose(body["condition_number"], singular[0] / singular[-1], rtol=1e-9)

    def test_same_rig_again_is_200_and_keeps_the_first_label(self, client: TestClient) -> None:
        first = client.post("/v1/rigs", json=SMALL_RIG).json()
        again = client.post("/v1/rigs", json=small_rig(label="renamed"))
        assert again.status_code == 200
        assert again.json()["id"] == first["id"]
        assert again.json()["label"] == "small test rig"
        assert again.headers["location"] == f"/v1/rigs/{first['id']}"
        assert client.get("/v1/rigs").json()["total"] == 1

    def test_key_order_label_and_number_spelling_do_not_change_the_id(
        self, client: TestClient
    ) -> None:
        first = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        # reversed key order everywhere, no label, 45 / 4.5e1 / 1e0 spellings, defaults
        # written out
        text = (
            '{"illuminations": ['
            + ", ".join(
                '{"source_array": {"anisotropy": 0, "intensity": 1e0, "spacing_cm": 0.17, '
                f'"count": 5, "distance_cm": 1e1, "centre_deg": {c}}}}}'
                for c in ("12", "27.0", "4.1e1", "56", "69.000")
            )
            + '], "sensitivity": 1, "angles_deg": {"step": 10.0, "stop": 8e1, "start": 0},'
            ' "view_deg": 4.5e1}'
        )
        response = client.post(
            "/v1/rigs", content=text.encode(), headers={"content-type": "application/json"}
        )
        assert response.status_code == 200, response.text
        assert response.json()["id"] == first

    def test_a_different_rig_gets_another_id(self, client: TestClient) -> None:
        first = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
        other = client.post("/v1/rigs", json=small_rig(view_deg=44.0))
        assert other.status_code == 201
        assert other.json()["id"] != first

    def test_every_illumination_form(self, client: TestClient) -> None:
        rig = small_rig(
            illuminations=[
                {"measured": [0.0, 0.5, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]},
                {"point_sources": [{"x_cm": 3.0, "z_cm": 9.0}, {"x_cm": 5.0, "z_cm": 8.0}]},
                {"source_array": {"centre_deg": 40, "distance_cm": 10, "count": 3}},
                {"distant": {"theta_deg": 35.0, "irradiance": 2.0}},
            ],
            channel_sensitivity=[0.9, 1.0, 1.1],
        )
        response = client.post("/v1/rigs", json=rig)
        assert response.status_code == 201, response.text
        assert response.json()["channel_sensitivity"] == [0.9, 1.0, 1.1]
        H = load_npy(
            client.get(
                f"/v1/rigs/{response.json()['id']}/system-matrix",
                headers={"accept": NPY["content-type"]},
            ).content
        )
        assert_allclose(H, _models_H(rig), rtol=SAME_COMPUTATION_RTOL)

    def test_explicit_angle_list(self, client: TestClient) -> None:
        rig = small_rig(angles_deg=[0, 10, 20, 30, 40, 50, 60, 70, 80])
        response = client.post("/v1/rigs", json=rig)
        assert response.status_code == 201
        assert response.json()["n"] == 9

    def test_ray_off_the_grid_is_422_naming_the_angles(self, client: TestClient) -> None:
        rig = small_rig(angles_deg={"start": 30, "stop": 80, "step": 10})
        assert_problem(client.post("/v1/rigs", json=rig), 422, "outside the grid", "[30, 80]")

    def test_measured_of_the_wrong_length_is_422(self, client: TestClient) -> None:
        rig = small_rig(illuminations=[{"measured": [1.0, 2.0]}])
        assert_problem(client.post("/v1/rigs", json=rig), 422, "2 values", "9 angles")

    def test_unknown_illumination_kind_is_422(self, client: TestClient) -> None:
        rig = small_rig(illuminations=[{"laser": {"theta_deg": 10}}])
        body = assert_problem(client.post("/v1/rigs", json=rig), 422, "illuminations[0]")
        assert body["errors"][0]["loc"] == ["body", "illuminations", 0]

    def test_two_illumination_kinds_in_one_is_422(self, client: TestClient) -> None:
        both = {"distant": {"theta_deg": 10}, "measured": [1.0] * 9}
        assert_problem(client.post("/v1/rigs", json=small_rig(illuminations=[both])), 422)

    @pytest.mark.parametrize(
        ("change", "location"),
        [
            ({"view_deg": 90.0}, "view_deg"),
            ({"sensitivity": 0.0}, "sensitivity"),
            ({"angles_deg": {"start": 0, "stop": 80}}, "angles_deg"),
            ({"illuminations": []}, "illuminations"),
            ({"channel_sensitivity": [1.0, -1.0, 1.0]}, "channel_sensitivity"),
            ({"colour": "red"}, "colour"),
        ],
    )
    def test_schema_violations_are_422_with_the_field(
        self, client: TestClient, change: dict, location: str
    ) -> None:
        body = assert_problem(client.post("/v1/rigs", json=small_rig(**change)), 422, location)
        assert body["type"].endswith("/validation-error")
        assert body["errors"]

    @pytest.mark.parametrize(
        "illumination",
        [
            {"point_sources": [{"x_cm": 1e300, "z_cm": 1e300}]},
            {"point_sources": [{"x_cm": 1.0, "z_cm": 5.0, "intensity": 1e300}]},
            {"distant": {"theta_deg": 40.0, "irradiance": 1e300}},
            {"measured": [1e300] * 9},
            {"source_array": {"centre_deg": 40.0, "distance_cm": 10.0, "spacing_cm": 1e300}},
        ],
    )
    def test_magnitudes_outside_float64_safety_are_422(
        self, client: TestClient, illumination: dict
    ) -> None:
        response = client.post("/v1/rigs", json=small_rig(illuminations=[illumination]))
        assert_problem(response, 422, "less than or equal to")

    def test_nan_literal_is_refused(self, client: TestClient) -> None:
        text = json.dumps(SMALL_RIG).replace('"view_deg": 45.0', '"view_deg": NaN')
        response = client.post(
            "/v1/rigs", content=text.encode(), headers={"content-type": "application/json"}
        )
        assert_problem(response, 422, "view_deg", "finite")

    def test_overflowing_number_is_refused(self, client: TestClient) -> None:
        text = json.dumps(SMALL_RIG).replace('"sensitivity": 1.0', '"sensitivity": 1e999')
        response = client.post(
            "/v1/rigs", content=text.encode(), headers={"content-type": "application/json"}
        )
        assert_problem(response, 422, "sensitivity")

    def test_malformed_json_is_400(self, client: TestClient) -> None:
        response = client.post(
            "/v1/rigs", content=b'{"view_deg": 45,', headers={"content-type": "application/json"}
        )
        assert_problem(response, 400, "not valid JSON")

    def test_other_media_type_is_415(self, client: TestClient) -> None:
        response = client.post(
            "/v1/rigs", content=json.dumps(SMALL_RIG), headers={"content-type": "text/plain"}
        )
        assert_problem(response, 415, "text/plain", "application/json")

    def test_too_many_illuminations_is_413_naming_the_limit(
        self, make_client: ClientFactory
    ) -> None:
        with make_client(max_illuminations=4) as client:
            body = assert_problem(
                client.post("/v1/rigs", json=SMALL_RIG), 413, "5 illuminations", "limit of 4"
            )
        assert body["limit"] == 4
        assert body["setting"] == "max_illuminations"

    def test_too_many_angles_is_413_before_building_the_grid(
        self, make_client: ClientFactory
    ) -> None:
        rig = small_rig(angles_deg={"start": 0, "stop": 80, "step": 1e-9})
        with make_client(max_angles=100) as client:
            assert_problem(client.post("/v1/rigs", json=rig), 413, "grid angles", "limit of 100")

    def test_too_many_sources_is_413(self, make_client: ClientFactory) -> None:
        rig = small_rig(
            illuminations=[{"source_array": {"centre_deg": 40, "distance_cm": 10, "count": 50}}]
        )
        with make_client(max_sources=10) as client:
            assert_problem(client.post("/v1/rigs", json=rig), 413, "point sources", "10")

    def test_body_over_the_limit_is_413_from_content_length(
        self, make_client: ClientFactory
    ) -> None:
        with make_client(max_body_bytes=2048) as client:
            padded = small_rig(label="x" * 150, illuminations=SMALL_RIG["illuminations"] * 10)
            body = assert_problem(
                client.post("/v1/rigs", json=padded), 413, "request body bytes", "2048"
            )
        assert body["setting"] == "max_body_bytes"

    def test_streamed_body_over_the_limit_is_413(self, make_client: ClientFactory) -> None:
        def chunks():
            for _ in range(10):
                yield b" " * 1024

        with make_client(max_body_bytes=4096) as client:
            response = client.post(
                "/v1/rigs", content=chunks(), headers={"content-type": "application/json"}
            )
            assert "content-length" not in response.request.headers
            assert_problem(response, 413, "limit of 4096")


class TestContract:
    @both_rigs
    def test_bodies_match_the_documented_schemas(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        from service.rigs.schemas import RigOut, RigPage, SimulateOut, SystemMatrixOut

        RigOut.model_validate(client.get(f"/v1/rigs/{rig_id}").json())
        RigPage.model_validate(client.get("/v1/rigs").json())
        SystemMatrixOut.model_validate(client.get(f"/v1/rigs/{rig_id}/system-matrix").json())
        for request in (
            {"brdfs": [[0.5] * rig_kind.n]},
            {"model": "ward", "parameters": {"rho_d": 0.5, "rho_s": 0.1, "alpha": 0.2}},
        ):
            body = client.post(f"/v1/rigs/{rig_id}/simulate", json=request).json()
            SimulateOut.model_validate(body)


class TestListRigs:
    def test_empty(self, client: TestClient) -> None:
        body = client.get("/v1/rigs").json()
        assert body == {"items": [], "total": 0, "limit": 50, "offset": 0}

    def test_pages_oldest_first(self, client: TestClient) -> None:
        ids = [
            client.post("/v1/rigs", json=small_rig(view_deg=float(view))).json()["id"]
            for view in (40, 41, 42)
        ]
        first = client.get("/v1/rigs", params={"limit": 2}).json()
        second = client.get("/v1/rigs", params={"limit": 2, "offset": 2}).json()
        assert first["total"] == second["total"] == 3
        assert [item["id"] for item in first["items"] + second["items"]] == ids
        assert first["items"][0]["definition"]["view_deg"] == 40.0

    def test_limit_over_the_page_size_is_clamped(self, make_client: ClientFactory) -> None:
        # issue 8 item 9: the schema's bound is the ceiling; a smaller setting clamps
        with make_client(max_page_size=10) as client:
            assert client.get("/v1/rigs", params={"limit": 11}).json()["limit"] == 10
            assert_problem(client.get("/v1/rigs", params={"limit": 501}), 422, "limit")

    @pytest.mark.parametrize("offset", [-1, 2**63, 10**30])
    def test_offset_out_of_range_is_422(self, client: TestClient, offset: int) -> None:
        assert_problem(client.get("/v1/rigs", params={"offset": offset}), 422, "offset")


class TestGetRig:
    def test_reads_the_stored_rig(self, client: TestClient, rig_id: str) -> None:
        body = client.get(f"/v1/rigs/{rig_id}").json()
        assert body["id"] == rig_id
        assert body["definition"]["illuminations"][0]["source_array"]["count"] == 5
        assert "label" not in body["definition"]

    def test_unknown_id_is_404(self, client: TestClient) -> None:
        body = assert_problem(client.get("/v1/rigs/" + "0" * 64), 404, "no rig")
        assert body["type"].endswith("/rig-not-found")


class TestDeleteRig:
    @both_rigs
    def test_delete(self, client: TestClient, rig_id: str) -> None:
        response = client.delete(f"/v1/rigs/{rig_id}")
        assert response.status_code == 204
        assert response.content == b""
        assert_problem(client.get(f"/v1/rigs/{rig_id}"), 404)

    def test_unknown_id_is_404(self, client: TestClient) -> None:
        assert_problem(client.delete("/v1/rigs/" + "f" * 64), 404)

    @both_rigs
    def test_with_estimators_is_409_unless_cascade(
        self, client: TestClient, rig_id: str, wiener_id: str
    ) -> None:
        body = assert_problem(client.delete(f"/v1/rigs/{rig_id}"), 409, "1 estimator", "cascade")
        assert body["estimator_count"] == 1
        assert client.get(f"/v1/estimators/{wiener_id}").status_code == 200
        assert client.delete(f"/v1/rigs/{rig_id}", params={"cascade": "true"}).status_code == 204
        assert_problem(client.get(f"/v1/estimators/{wiener_id}"), 404)
        # the cached estimator is forgotten too
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": [[1.0] * 5]})
        assert_problem(response, 404)


@both_rigs
class TestSystemMatrix:
    def test_json_is_the_models_matrix(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        body = client.get(f"/v1/rigs/{rig_id}/system-matrix").json()
        assert (body["m"], body["n"]) == (5, rig_kind.n)
        assert_allclose(np.array(body["H"]), rig_kind.H(), rtol=SAME_COMPUTATION_RTOL)

    def test_npy_is_the_stored_matrix_exactly(self, client: TestClient, rig_id: str) -> None:
        response = client.get(
            f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "application/x-npy"}
        )
        assert response.headers["content-type"] == "application/x-npy"
        H = load_npy(response.content)
        assert H.dtype == np.float64
        assert_array_equal(H, np.array(client.get(f"/v1/rigs/{rig_id}/system-matrix").json()["H"]))

    def test_accept_preferences(self, client: TestClient, rig_id: str) -> None:
        url = f"/v1/rigs/{rig_id}/system-matrix"
        prefer_npy = "application/json;q=0.5, application/x-npy"
        assert client.get(url, headers={"accept": prefer_npy}).headers["content-type"] == (
            "application/x-npy"
        )
        assert client.get(url, headers={"accept": "*/*"}).headers["content-type"] == (
            "application/json"
        )

    def test_etag_and_not_modified(self, client: TestClient, rig_id: str) -> None:
        url = f"/v1/rigs/{rig_id}/system-matrix"
        as_json = client.get(url)
        as_npy = client.get(url, headers={"accept": "application/x-npy"})
        assert as_json.headers["etag"] != as_npy.headers["etag"]
        assert rig_id in as_json.headers["etag"]
        assert as_json.headers["vary"] == "Accept"
        again = client.get(url, headers={"if-none-match": as_json.headers["etag"]})
        assert again.status_code == 304 and again.content == b""
        stale = client.get(url, headers={"if-none-match": as_npy.headers["etag"]})
        assert stale.status_code == 200

    @pytest.mark.parametrize("form", ['"x", W/{tag}', '{tag} , "y"', "*"])
    def test_if_none_match_lists_weak_tags_and_star(
        self, client: TestClient, rig_id: str, form: str
    ) -> None:
        url = f"/v1/rigs/{rig_id}/system-matrix"
        tag = client.get(url).headers["etag"]
        again = client.get(url, headers={"if-none-match": form.format(tag=tag)})
        assert again.status_code == 304 and again.content == b""
        assert (again.headers["etag"], again.headers["vary"]) == (tag, "Accept")

    def test_unacceptable_accept_is_406(self, client: TestClient, rig_id: str) -> None:
        response = client.get(f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "text/html"})
        assert_problem(response, 406, "text/html", "application/x-npy")

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        assert_problem(client.get("/v1/rigs/nope/system-matrix"), 404)


class TestSimulate:
    @both_rigs
    def test_brdfs_give_H_rho(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> None:
        rho = np.linspace(0.1, 0.9, 2 * rig_kind.n).reshape(2, rig_kind.n)
        body = client.post(f"/v1/rigs/{rig_id}/simulate", json={"brdfs": rho.tolist()}).json()
        assert_allclose(np.array(body["pixels"]), rho @ rig_kind.H().T, rtol=1e-12)
        assert body.get(rig_kind.field) is None and body["noise"] is None

    @both_rigs
    def test_model_parameters_on_the_grid(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        # on a dome: the fields of the materials facing the camera (the default normal)
        parameters = {"rho_d": [0.2, 0.5], "rho_s": 0.1, "alpha": [0.2]}
        body = client.post(
            f"/v1/rigs/{rig_id}/simulate", json={"model": "ward", "parameters": parameters}
        ).json()
        rho = rig_kind.samples({"model": "ward", "parameters": parameters})
        assert_allclose(np.array(body[rig_kind.field]), rho, rtol=1e-12, atol=1e-15)
        assert_allclose(np.array(body["pixels"]), rho @ rig_kind.H().T, rtol=1e-12)
        assert body["parameters"] == {"rho_d": [0.2, 0.5], "rho_s": [0.1, 0.1], "alpha": [0.2, 0.2]}
        if rig_kind.hemisphere:
            assert_allclose(body["normals"], [[0.0, 0.0, 1.0]] * 2, rtol=1e-15)

    @both_rigs
    def test_exact_forward_model(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> None:
        parameters = {"rho_d": [0.3], "rho_s": [0.2], "alpha": [0.15, 0.3]}
        body = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"model": "ward", "parameters": parameters, "exact": True},
        ).json()
        lights = [illumination_from_spec(s) for s in rig_kind.definition["illuminations"]]
        combinations = parameter_combinations("ward", parameters)
        if rig_kind.hemisphere:  # each light's field value on its own ray, times its irradiance
            w, A = ray_matrix(lights)
            expected = reflectance_field("ward", w, **combinations) @ A.T
        else:
            expected = simulate_exact("ward", combinations, lights, 45.0, 1.0)
        assert body["exact"] is True
        assert_allclose(np.array(body["pixels"]), expected, rtol=1e-12)

    @both_rigs
    def test_seeded_noise_is_reproducible(self, client: TestClient, rig_id: str) -> None:
        request = {
            "model": "ward",
            "parameters": {"rho_d": [0.2, 0.5], "rho_s": [0.1], "alpha": [0.2]},
            "noise": {"relative": 0.05},
            "seed": 7,
        }
        url = f"/v1/rigs/{rig_id}/simulate"
        first = np.array(client.post(url, json=request).json()["pixels"])
        again = np.array(client.post(url, json=request).json()["pixels"])
        other = np.array(client.post(url, json={**request, "seed": 8}).json()["pixels"])
        clean = np.array(client.post(url, json={**request, "noise": None}).json()["pixels"])
        assert_array_equal(first, again)
        assert not np.allclose(first, other)
        assert not np.allclose(first, clean)
        assert_allclose(first, clean, rtol=0.5)  # 5 % noise stays well within 50 %

    @both_rigs
    def test_npy_response(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"brdfs": [[0.5] * rig_kind.n]},
            headers={"accept": "application/x-npy"},
        )
        assert load_npy(response.content).shape == (1, 5)

    @both_rigs
    def test_brdf_of_the_wrong_length_is_422_naming_n(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/simulate", json={"brdfs": [[0.5] * 4]})
        assert_problem(response, 422, str(rig_kind.n))

    @both_rigs
    def test_ragged_brdfs_are_422(self, client: TestClient, rig_id: str, rig_kind) -> None:
        brdfs = [[0.5] * rig_kind.n, [0.5]]
        response = client.post(f"/v1/rigs/{rig_id}/simulate", json={"brdfs": brdfs})
        assert_problem(response, 422, "same length")

    @both_rigs
    @pytest.mark.parametrize(
        "request_body",
        [
            {"brdfs": "n values", "model": "ward", "parameters": {}},
            {"model": "ward"},
            {},
            {"brdfs": "n values", "exact": True},
        ],
    )
    def test_inconsistent_requests_are_422(
        self, client: TestClient, rig_id: str, request_body: dict, rig_kind: RigKind
    ) -> None:
        if "brdfs" in request_body:  # BRDFs of the rig's n: the request's members are wrong
            request_body = {**request_body, "brdfs": [[0.5] * rig_kind.n]}
        assert_problem(client.post(f"/v1/rigs/{rig_id}/simulate", json=request_body), 422)

    @both_rigs
    def test_unknown_family_is_422(self, client: TestClient, rig_id: str) -> None:
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate", json={"model": "phong9", "parameters": {"a": [1.0]}}
        )
        assert_problem(response, 422, "phong9")

    @both_rigs
    def test_parameter_out_of_range_is_422(self, client: TestClient, rig_id: str) -> None:
        parameters = {"rho_d": [1.5], "rho_s": [0.1], "alpha": [0.2]}
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate", json={"model": "ward", "parameters": parameters}
        )
        assert_problem(response, 422, "rho_d")

    @both_rigs
    def test_too_many_pixels_is_413(self, make_client: ClientFactory, rig_kind: RigKind) -> None:
        with make_client(max_pixels_per_request=3) as client:
            rig = client.post("/v1/rigs", json=rig_kind.definition).json()["id"]
            parameters = {"rho_d": [0.1, 0.2], "rho_s": [0.1, 0.2], "alpha": [0.2]}
            response = client.post(
                f"/v1/rigs/{rig}/simulate", json={"model": "ward", "parameters": parameters}
            )
            assert_problem(response, 413, "4 parameter combinations", "limit of 3")

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        response = client.post("/v1/rigs/nope/simulate", json={"brdfs": [[0.5] * 9]})
        assert_problem(response, 404)

    @both_rigs
    def test_simulate_then_train_uses_the_same_rig(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        # simulate is a read: it stores nothing
        client.post(f"/v1/rigs/{rig_id}/simulate", json={"brdfs": [[0.5] * rig_kind.n]})
        assert client.get(f"/v1/rigs/{rig_id}/estimators").json()["total"] == 0
        assert client.post(f"/v1/rigs/{rig_id}/estimators", json=WIENER_REQUEST).status_code == 201
