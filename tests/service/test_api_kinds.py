"""Discriminated unions and named vocabularies (issue 13): the optional ``kind`` member.

Illuminations and sample sets may name their form with ``kind`` (what a generated client
sends); it is never part of an id, answers' rig definitions carry it, and a wrong kind, a
misspelt member or a wrong vocabulary name is a 422 that names it.
"""

from __future__ import annotations

import copy

from fastapi.testclient import TestClient

from tests.service.conftest import SMALL_RIG, WIENER_REQUEST, assert_problem


def _with_kinds(rig: dict) -> dict:
    rig = copy.deepcopy(rig)
    rig["illuminations"] = [{"kind": next(iter(i)), **i} for i in rig["illuminations"]]
    return rig


class TestIlluminationKind:
    def test_kind_does_not_change_the_id(self, client: TestClient, rig_id: str) -> None:
        response = client.post("/v1/rigs", json=_with_kinds(SMALL_RIG))
        assert response.status_code == 200, response.text
        assert response.json()["id"] == rig_id

    def test_answers_carry_the_kind_and_can_be_posted_again(
        self, client: TestClient, rig_id: str
    ) -> None:
        definition = client.get(f"/v1/rigs/{rig_id}").json()["definition"]
        assert [i["kind"] for i in definition["illuminations"]] == ["source_array"] * 5
        again = client.post("/v1/rigs", json=definition)
        assert again.status_code == 200 and again.json()["id"] == rig_id

    def test_unknown_kind_is_named(self, client: TestClient) -> None:
        rig = copy.deepcopy(SMALL_RIG)
        rig["illuminations"][0] = {"kind": "laser", "distant": {"theta_deg": 10}}
        assert_problem(client.post("/v1/rigs", json=rig), 422, "'laser'", "illuminations[0]")

    def test_misspelt_member_is_named(self, client: TestClient) -> None:
        rig = copy.deepcopy(SMALL_RIG)
        rig["illuminations"][0] = {"distnat": {"theta_deg": 10}}
        assert_problem(client.post("/v1/rigs", json=rig), 422, "distnat", "source_array")

    def test_kind_must_match_the_member(self, client: TestClient) -> None:
        rig = copy.deepcopy(SMALL_RIG)
        rig["illuminations"][0] = {"kind": "measured", "distant": {"theta_deg": 10}}
        assert_problem(client.post("/v1/rigs", json=rig), 422, "measured", "distant")


class TestSampleSetKind:
    def test_kind_does_not_change_the_estimator(
        self, client: TestClient, rig_id: str, wiener_id: str
    ) -> None:
        request = copy.deepcopy(WIENER_REQUEST)
        request["samples"] = {"kind": "grid", **request["samples"]}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 200, response.text
        assert response.json()["id"] == wiener_id
        assert "kind" not in response.json()["request"]["samples"]

    def test_unknown_form_is_named(self, client: TestClient, rig_id: str) -> None:
        request = {"method": "wiener", "samples": {"brdf": [[0.5] * 9]}}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert_problem(response, 422, "brdf", "samples")


class TestVocabularies:
    def test_a_wrong_name_is_quoted(self, client: TestClient, rig_id: str) -> None:
        request = {"method": "wienr", "samples": WIENER_REQUEST["samples"]}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert_problem(response, 422, "got 'wienr'", "'wiener'")

    def test_a_wrong_family_is_quoted(self, client: TestClient, rig_id: str) -> None:
        request = {"model": "wrd", "parameters": {"rho_d": [0.5]}}
        response = client.post(f"/v1/rigs/{rig_id}/simulate", json=request)
        assert_problem(response, 422, "got 'wrd'", "'ward'")
