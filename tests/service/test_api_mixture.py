"""Issue 10 over HTTP: the new sample-set forms, wiener_mixture training and estimation
(weights, error_std, .npy and .npz), and GET /v1/priors.

The tests marked ``both_rigs`` (what a rig's kind can change: the sample sets evaluated on
its domain, the mixture trained on them, its answers and their forms) run on the in-plane
and on the hemisphere rig of conftest; the others read a request that is refused, or
answered, before any sample is evaluated on a domain (the same code for both).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from models.estimators import train
from models.field_refine import refine_normals
from models.grid import AngleGrid
from models.priors import PRIORS, get_prior
from models.sample_sets import sample_set
from tests.service.conftest import (
    NPY_BOTH,
    SMALL_RIG,
    WARD_GRID,
    RigKind,
    assert_problem,
    both_rigs,
    load_npy,
    npy_bytes,
)

GRID = AngleGrid.from_spec(SMALL_RIG["angles_deg"])
RANDOM_GGX: dict[str, Any] = {
    "model": "ggx",
    "ranges": {"rho_d": [0.0, 0.5], "rho_s": [0.1, 0.9], "alpha": [0.1, 0.5], "f0": 0.04},
    "count": 64,
    "seed": 3,
}
LAYERED: dict[str, Any] = {
    "lobes": [
        {"model": "lambert", "ranges": {"rho_d": [0.1, 0.5]}},
        {"model": "ward", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.2, 0.4]}},
        {"model": "ward", "ranges": {"rho_s": [0.1, 0.4], "alpha": [0.08, 0.15]}},
    ],
    "count": 64,
    "seed": 4,
}
MATTE = {"model": "lambert", "ranges": {"rho_d": [0.05, 0.95]}, "count": 32, "seed": 5}
NOISE = {"relative": 0.01}
#: The service trains with `models` on the same numbers; only the JSON round trip differs.
SAME = 1e-10


def _H(client: TestClient, rig_id: str) -> np.ndarray:
    response = client.get(
        f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "application/x-npy"}
    )
    return load_npy(response.content)


def _train(client: TestClient, rig_id: str, body: dict[str, Any], status: int = 201) -> dict:
    response = client.post(f"/v1/rigs/{rig_id}/estimators", json=body)
    assert response.status_code == status, response.text
    return response.json()


def _brdfs(spec: dict[str, Any], rig_kind: RigKind | None = None) -> np.ndarray:
    """The set's training vectors on the rig's domain (the in-plane grid by default)."""
    if rig_kind is None:
        return sample_set(spec).brdfs(GRID, SMALL_RIG["view_deg"])
    return rig_kind.samples(spec)


def _normals_albedo(fields: np.ndarray, H: np.ndarray, rig_kind: RigKind) -> tuple:
    """A dome's normals and albedo of estimated fields, as docs/method.md defines them:
    Lambertian least squares on the directions the rig's lights reach."""
    return refine_normals(fields, rig_kind.domain, seen=H.sum(axis=0) > 0)


def _angles(rig_kind: RigKind) -> AngleGrid | None:
    """What `models.estimators.train` takes as the angles: the grid, none on a dome."""
    return None if rig_kind.hemisphere else GRID


@pytest.fixture
def mixture(client: TestClient, rig_id: str) -> dict[str, Any]:
    """The mixture of three sample sets, trained on the test's rig."""
    body = {
        "method": "wiener_mixture",
        "noise": NOISE,
        "samples": {"mixture": [RANDOM_GGX, LAYERED, MATTE]},
    }
    return _train(client, rig_id, body)


class TestTrainWithNewSampleSets:
    @both_rigs
    @pytest.mark.parametrize("samples", [RANDOM_GGX, LAYERED, {"prior": "matte"}])
    def test_linear_methods_take_every_form(
        self, client: TestClient, rig_id: str, rig_kind: RigKind, samples: dict[str, Any]
    ) -> None:
        body = _train(client, rig_id, {"method": "wiener", "samples": samples, "noise": NOISE})
        brdfs = _brdfs(samples, rig_kind)
        expected = train("wiener", _H(client, rig_id), brdfs, NOISE, _angles(rig_kind))
        assert body["summary"]["sample_count"] == len(brdfs)
        assert_allclose(
            body["predicted_error"]["predicted_rmse"], expected.predicted_rmse, rtol=SAME
        )
        again = _train(
            client, rig_id, {"method": "wiener", "samples": samples, "noise": NOISE}, status=200
        )
        assert again["id"] == body["id"]

    def test_a_log_range_trains_and_a_bad_one_is_a_problem(
        self, client: TestClient, rig_id: str
    ) -> None:
        sharp = {**RANDOM_GGX, "ranges": {**RANDOM_GGX["ranges"], "alpha": {"log": [0.01, 0.1]}}}
        body = _train(client, rig_id, {"method": "wiener", "samples": sharp, "noise": NOISE})
        assert body["request"]["samples"]["ranges"]["alpha"] == {"log": [0.01, 0.1]}
        expected = train("wiener", _H(client, rig_id), _brdfs(sharp), NOISE, GRID)
        assert_allclose(
            body["predicted_error"]["predicted_rmse"], expected.predicted_rmse, rtol=SAME
        )
        # the same box drawn uniformly is another prior, another estimator
        uniform = {**sharp, "ranges": {**sharp["ranges"], "alpha": [0.01, 0.1]}}
        other = _train(client, rig_id, {"method": "wiener", "samples": uniform, "noise": NOISE})
        assert other["id"] != body["id"]
        for alpha, match in (([0.0, 0.1], "low > 0"), ([1e-4, 0.1], "valid range")):
            bad = {**sharp, "ranges": {**sharp["ranges"], "alpha": {"log": alpha}}}
            response = client.post(
                f"/v1/rigs/{rig_id}/estimators", json={"method": "wiener", "samples": bad}
            )
            assert_problem(response, 422, match)
        bad = {**sharp, "ranges": {**sharp["ranges"], "alpha": {"exp": [0.01, 0.1]}}}
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators", json={"method": "wiener", "samples": bad}
        )
        assert response.status_code == 422

    def test_random_sets_are_identified_by_their_definition(
        self, client: TestClient, rig_id: str
    ) -> None:
        first = _train(client, rig_id, {"method": "wiener", "samples": RANDOM_GGX})
        # the default sampler spelled out is the same request; another seed is not
        same = _train(
            client,
            rig_id,
            {"method": "wiener", "samples": {**RANDOM_GGX, "sampler": "sobol"}},
            status=200,
        )
        other = _train(client, rig_id, {"method": "wiener", "samples": {**RANDOM_GGX, "seed": 9}})
        assert first["id"] == same["id"] != other["id"]

    def test_model_fit_takes_a_prior_as_its_bounds(self, client: TestClient, rig_id: str) -> None:
        body = _train(
            client,
            rig_id,
            {"method": "model_fit", "model": "ward", "samples": {"prior": "ward-patent"}},
        )
        assert body["request"]["samples"]["parameters"]["alpha"] == [0.05, 0.41]
        response = client.post(
            f"/v1/rigs/{rig_id}/estimators",
            json={"method": "model_fit", "model": "ward", "samples": {"prior": "metals"}},
        )
        assert_problem(response, 422, "no ward sample set")

    @pytest.mark.parametrize(
        ("body", "fragments"),
        [
            ({"method": "wiener", "samples": {"prior": "velvet"}}, ("prior",)),
            (
                {
                    "method": "wiener",
                    "samples": {**RANDOM_GGX, "ranges": {**RANDOM_GGX["ranges"], "rho_d": [0, 2]}},
                },
                ("valid range",),
            ),
            ({"method": "wiener", "samples": {**RANDOM_GGX, "sampler": "halton"}}, ("sampler",)),
            ({"method": "wiener", "samples": {**RANDOM_GGX, "count": 0}}, ("count",)),
            (
                {
                    "method": "wiener",
                    "samples": {
                        "lobes": [{"model": "lambert", "ranges": {"rho_d": 0.5}}],
                        "count": 4,
                    },
                },
                ("specular",),
            ),
            ({"method": "wiener", "samples": {"mixture": [MATTE]}}, ("wiener_mixture only",)),
            ({"method": "wiener", "samples": MATTE, "components": 2}, ("wiener_mixture only",)),
            ({"method": "wiener_mixture"}, ("needs samples",)),
            (
                {
                    "method": "wiener_mixture",
                    "samples": {"mixture": [MATTE, LAYERED], "weights": [1.0]},
                },
                ("one per component",),
            ),
            (
                {"method": "wiener_mixture", "samples": {"mixture": [MATTE]}, "components": 2},
                ("components",),
            ),
        ],
    )
    def test_bad_requests(
        self, client: TestClient, rig_id: str, body: dict, fragments: tuple[str, ...]
    ) -> None:
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=body)
        assert_problem(response, 422, *fragments)

    def test_sample_limits_count_every_component(self, make_client: Any) -> None:
        with make_client(max_samples=100) as client:
            rig_id = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            response = client.post(
                f"/v1/rigs/{rig_id}/estimators",
                json={"method": "wiener_mixture", "samples": {"mixture": [RANDOM_GGX, LAYERED]}},
            )
            assert_problem(response, 413, "128", "100")


class TestTrainMixture:
    @both_rigs
    def test_is_the_models_estimator(
        self, client: TestClient, rig_id: str, rig_kind: RigKind, mixture: dict[str, Any]
    ) -> None:
        assert mixture["kind"] == "mixture" and mixture["method"] == "wiener_mixture"
        assert (mixture["m"], mixture["n"]) == (rig_kind.m, rig_kind.n)
        assert mixture["domain"] == rig_kind.name
        summary = mixture["summary"]
        assert summary["components"] == 3
        assert summary["component_labels"] == ["ggx", "layered", "lambert"]
        assert summary["component_counts"] == [64, 64, 32]
        expected = train(
            "wiener_mixture",
            _H(client, rig_id),
            [_brdfs(s, rig_kind) for s in (RANDOM_GGX, LAYERED, MATTE)],
            NOISE,
            _angles(rig_kind),
        )
        assert_allclose(
            mixture["predicted_error"]["predicted_rmse"], expected.predicted_rmse, rtol=1e-9
        )
        assert len(mixture["predicted_error"]["error_std"]) == rig_kind.n

    @both_rigs
    def test_weights_split_and_prior_forms(self, client: TestClient, rig_id: str) -> None:
        weighted = _train(
            client,
            rig_id,
            {
                "method": "wiener_mixture",
                "samples": {"mixture": [MATTE, LAYERED], "weights": [3, 1]},
                "noise": NOISE,
            },
        )
        assert weighted["summary"]["weights"] == [0.75, 0.25]
        split = _train(
            client,
            rig_id,
            {"method": "wiener_mixture", "samples": LAYERED, "components": 3, "noise": NOISE},
        )
        assert split["summary"]["component_labels"] == ["layered 0", "layered 1", "layered 2"]
        common = _train(
            client,
            rig_id,
            {"method": "wiener_mixture", "noise": NOISE, "samples": {"prior": "common-materials"}},
        )
        labels = [label for label, _ in get_prior("common-materials").components]
        assert common["summary"]["component_labels"] == labels
        pooled = _train(
            client,
            rig_id,
            {
                "method": "wiener_mixture",
                "noise": NOISE,
                "samples": {"prior": "common-materials"},
                "components": 1,
            },
        )
        assert pooled["summary"]["components"] == 1 and pooled["id"] != common["id"]

    def test_has_no_one_matrix(self, client: TestClient, mixture: dict[str, Any]) -> None:
        response = client.get(f"/v1/estimators/{mixture['id']}/matrix")
        assert_problem(response, 409, "weighs K linear estimators")


class TestEstimateMixture:
    def _pixels(self, client: TestClient, rig_id: str, rig_kind: RigKind) -> np.ndarray:
        truth = np.concatenate([_brdfs(RANDOM_GGX, rig_kind)[:4], _brdfs(MATTE, rig_kind)[:4]])
        return truth @ _H(client, rig_id).T

    @both_rigs
    def test_json_with_weights_and_error_std(
        self, client: TestClient, rig_id: str, rig_kind: RigKind, mixture: dict[str, Any]
    ) -> None:
        v = self._pixels(client, rig_id, rig_kind)
        url = f"/v1/estimators/{mixture['id']}/estimate"
        plain = client.post(url, json={"pixels": v.tolist()}).json()
        assert set(plain) == rig_kind.estimate_members
        response = client.post(
            url, params={"include": "weights,error_std"}, json={"pixels": v.tolist()}
        )
        assert response.status_code == 200, response.text
        body = response.json()
        assert body["components"] == ["ggx", "layered", "lambert"]
        weights, error_std = np.array(body["weights"]), np.array(body["error_std"])
        assert weights.shape == (8, 3) and error_std.shape == (8, rig_kind.n)
        assert_allclose(weights.sum(axis=1), 1.0, rtol=1e-12)
        assert np.all(weights[4:, 2] > 0.5)  # Lambertian pixels: mostly the lambert component
        H = _H(client, rig_id)
        sets = [_brdfs(s, rig_kind) for s in (RANDOM_GGX, LAYERED, MATTE)]
        expected = train("wiener_mixture", H, sets, NOISE, _angles(rig_kind)).posterior(v)
        field = np.array(body[rig_kind.field])
        assert_allclose(field, expected.brdf, rtol=SAME, atol=SAME)
        if rig_kind.hemisphere:  # the fields' normals and albedo (docs/method.md)
            normals, albedo = _normals_albedo(expected.brdf, H, rig_kind)
            assert_allclose(np.array(body["normals"]), normals, rtol=1e-9, atol=1e-12)
            assert_allclose(np.array(body["albedo"]), albedo, rtol=1e-9, atol=1e-12)
        assert_allclose(weights, expected.weights, rtol=1e-8, atol=1e-12)
        assert_allclose(error_std, expected.error_std, rtol=1e-8)
        only = client.post(url, params={"include": "weights"}, json={"pixels": v.tolist()})
        assert "error_std" not in only.json()

    @both_rigs
    def test_npy_and_npz(
        self, client: TestClient, rig_id: str, rig_kind: RigKind, mixture: dict[str, Any]
    ) -> None:
        v = self._pixels(client, rig_id, rig_kind).astype(np.float32)
        url = f"/v1/estimators/{mixture['id']}/estimate"
        headers = {"content-type": NPY_BOTH["content-type"]}
        npy = client.post(url, content=npy_bytes(v), headers=NPY_BOTH)
        brdf = load_npy(npy.content)
        assert brdf.dtype == np.float32 and brdf.shape == (8, rig_kind.n)
        npz = client.post(
            url, content=npy_bytes(v), headers={**headers, "accept": "application/x-npz"}
        )
        assert npz.status_code == 200 and npz.headers["content-type"] == "application/x-npz"
        arrays = np.load(io.BytesIO(npz.content))
        members = {"field", "normals", "albedo"} if rig_kind.hemisphere else {"angles_deg"}
        assert {rig_kind.field, "weights", "error_std"} | members <= set(arrays.files)
        assert_array_equal(arrays[rig_kind.field], brdf)
        assert arrays["weights"].shape == (8, 3)
        assert arrays["error_std"].shape == (8, rig_kind.n)
        if rig_kind.hemisphere:  # the maps of the answered fields
            normals, albedo = _normals_albedo(brdf.astype(np.float64), _H(client, rig_id), rig_kind)
            assert arrays["normals"].shape == (8, 3)
            assert_allclose(arrays["normals"], normals, atol=1e-5)
            assert_allclose(arrays["albedo"], albedo, rtol=1e-5)

    def test_include_errors(
        self, client: TestClient, wiener_id: str, mixture: dict[str, Any]
    ) -> None:
        pixels = {"pixels": [[0.1] * 5]}
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", params={"include": "weights"}, json=pixels
        )
        assert_problem(response, 422, "wiener_mixture")
        response = client.post(
            f"/v1/estimators/{mixture['id']}/estimate",
            params={"include": "weights,colour"},
            json=pixels,
        )
        assert_problem(response, 422, "colour")


class TestListPriors:
    def test_lists_every_prior(self, client: TestClient) -> None:
        response = client.get("/v1/priors")
        assert response.status_code == 200
        items = response.json()["items"]
        assert [p["name"] for p in items] == list(PRIORS)
        for item in items:
            prior = PRIORS[item["name"]]
            assert item["description"] == prior.description
            assert item["sample_count"] == prior.count
            assert [c["label"] for c in item["components"]] == [lb for lb, _ in prior.components]
        # each component's samples are a request's sample set as they are
        ward = items[0]["components"][0]["samples"]
        assert ward["model"] == "ward" and len(ward["parameters"]["alpha"]) == 19

    def test_lists_the_shiny_priors_with_their_log_ranges(self, client: TestClient) -> None:
        items = {p["name"]: p for p in client.get("/v1/priors").json()["items"]}
        assert {"polished", "common-materials-2", "common-materials"} <= set(items)
        labels = [c["label"] for c in items["common-materials-2"]["components"]]
        assert labels == [c["label"] for c in items["common-materials"]["components"]] + [
            c["label"] for c in items["polished"]["components"]
        ]
        mirror = next(c for c in items["polished"]["components"] if c["label"] == "mirror-metal")
        assert mirror["samples"]["kind"] == "random"
        assert mirror["samples"]["ranges"]["alpha"] == {"log": [0.008, 0.035]}

    def test_a_listed_component_trains(self, client: TestClient, rig_id: str) -> None:
        metals = client.get("/v1/priors").json()["items"]
        (metal,) = next(p for p in metals if p["name"] == "metals")["components"]
        by_spec = _train(
            client, rig_id, {"method": "wiener", "samples": metal["samples"], "noise": NOISE}
        )
        assert by_spec["summary"]["sample_count"] == 1024
        # a ward grid as before issue 10 keeps its id-defining form
        old = _train(client, rig_id, {"method": "wiener", "samples": WARD_GRID, "noise": NOISE})
        assert "components" not in old["request"]
