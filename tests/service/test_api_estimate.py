"""POST /v1/estimators/{id}/estimate: JSON and .npy, float32 and float64, model_fit."""

from __future__ import annotations

import functools

import numpy as np
import orjson
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.grid import AngleGrid
from models.lights import illumination_from_spec
from models.reflectance import sample_brdfs
from models.system import system_matrix
from tests.service.conftest import (
    NPY,
    NPY_BOTH,
    RIG_KINDS,
    SMALL_RIG,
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

#: Every test here runs on SQLite and on PostgreSQL; those marked both_rigs also on a
#: hemisphere rig (model_fit there fits the normal too: `models.model_fit.hemisphere`).
pytestmark = both_stores

#: The service's W against eq. 22 solved here with numpy.linalg.solve instead of the
#: service's Cholesky factorisation (H R H^t + R_nn has condition ~1e4 for this rig).
EQ22_RTOL = 1e-9
#: float32 estimates against a float64 product of the same numbers.
FLOAT32_RTOL = 1e-5
#: model_fit on noise-free ray-exact pixels gives back the parameters closely.
FIT_RTOL = 1e-3


@functools.cache
def _wiener_W(kind: str) -> np.ndarray:
    """W of the ``wiener_id`` fixture (`WIENER_REQUEST` on the rig of ``kind``), computed here.

    Patent eq. 22 written out: W = R H^t (H R H^t + R_nn)^-1 with R = <rho rho^t> over
    the Ward training grid and, for relative noise r, R_nn = diag(r^2 <(H rho)_i^2>).
    Only H (the rig's light distributions) and the sample vectors (BRDFs on the grid,
    fields under the normal +z on the hemisphere) come from `models`.
    """
    rig = RIG_KINDS[kind]
    H = rig.H()
    rho = rig.samples(WIENER_REQUEST["samples"])
    R = rho.T @ rho / rho.shape[0]
    r = WIENER_REQUEST["noise"]["relative"]
    R_nn = np.diag(r**2 * np.mean((rho @ H.T) ** 2, axis=0))
    # W^t = (H R H^t + R_nn)^-1 H R, both matrices symmetric
    return np.linalg.solve(H @ R @ H.T + R_nn, H @ R).T


def test_the_in_plane_w_is_eq22_on_the_grid() -> None:
    # the shared helper gives the in-plane samples the in-plane suites always used
    grid = AngleGrid.from_spec(SMALL_RIG["angles_deg"])
    lights = [illumination_from_spec(spec) for spec in SMALL_RIG["illuminations"]]
    samples = WIENER_REQUEST["samples"]
    rho = sample_brdfs(samples["model"], grid, SMALL_RIG["view_deg"], samples["parameters"])
    assert_allclose(RIG_KINDS["plane"].samples(samples), rho, rtol=1e-15, atol=0)
    assert_allclose(RIG_KINDS["plane"].H(), system_matrix(lights, grid, 1.0), rtol=0, atol=0)


SERIALIZE = orjson.OPT_SERIALIZE_NUMPY


def _pixels(count: int = 6, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.01, 0.2, size=(count, 5))


class TestEstimate:
    """The tests marked both_rigs run on both kinds of rig; the others read a body that is
    refused before any estimator is loaded (the same code for both)."""

    @both_rigs
    def test_json_in_and_out(self, client: TestClient, wiener_id: str, rig_kind: RigKind) -> None:
        v = _pixels()
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": v.tolist()})
        assert response.status_code == 200
        body = response.json()
        assert set(body) == rig_kind.estimate_members
        assert body["estimator_id"] == wiener_id
        if not rig_kind.hemisphere:
            assert body["angles_deg"] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
        else:
            assert np.array(body["normals"]).shape == (6, 3)
            assert np.array(body["albedo"]).shape == (6,)
        W = _wiener_W(rig_kind.name)
        assert_allclose(np.array(body[rig_kind.field]), v @ W.T, rtol=EQ22_RTOL)

    @both_rigs
    def test_npy_float64_in_and_out(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        v = _pixels(50)
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY_BOTH
        )
        assert response.headers["content-type"] == "application/x-npy"
        rho = load_npy(response.content)
        assert rho.dtype == np.float64 and rho.shape == (50, rig_kind.n)
        assert_allclose(rho, v @ _wiener_W(rig_kind.name).T, rtol=EQ22_RTOL)

    @both_rigs
    def test_npy_float32_stays_float32(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        v = _pixels(20).astype(np.float32)
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY_BOTH
        )
        rho = load_npy(response.content)
        assert rho.dtype == np.float32
        expected = v.astype(np.float64) @ _wiener_W(rig_kind.name).T
        assert_allclose(rho, expected, rtol=FLOAT32_RTOL, atol=1e-7)

    @both_rigs
    def test_json_float32_numbers_answer_float32_numbers(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        v = _pixels(20).astype(np.float32)
        url = f"/v1/estimators/{wiener_id}/estimate"
        as_json = client.post(
            url,
            content=orjson.dumps({"pixels": v}, option=orjson.OPT_SERIALIZE_NUMPY),
            headers={"content-type": "application/json"},
        )
        as_npy = client.post(url, content=npy_bytes(v), headers=NPY)
        assert as_json.status_code == 200, as_json.text
        # the float32 estimate, each number in its shortest float32 form
        assert as_json.content == as_npy.content
        field = load_npy(client.post(url, content=npy_bytes(v), headers=NPY_BOTH).content)
        assert field.dtype == np.float32
        answer = as_json.json()[rig_kind.field]
        assert answer == orjson.loads(orjson.dumps(field, option=SERIALIZE))
        expected = v.astype(np.float64) @ _wiener_W(rig_kind.name).T
        # float32 rounding of a sum of terms up to max |rho| in size
        atol = FLOAT32_RTOL * float(np.abs(expected).max())
        assert_allclose(np.array(answer), expected, rtol=FLOAT32_RTOL, atol=atol)

    @both_rigs
    def test_json_integers_and_float64_numbers_answer_float64(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        url = f"/v1/estimators/{wiener_id}/estimate"
        for v in (np.arange(1.0, 11.0).reshape(2, 5), _pixels(3)):
            field = np.array(client.post(url, json={"pixels": v.tolist()}).json()[rig_kind.field])
            assert_allclose(field, v @ _wiener_W(rig_kind.name).T, rtol=EQ22_RTOL)

    @both_rigs
    def test_npy_big_endian_and_fortran_order(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        v = np.asfortranarray(_pixels(4).astype(">f8"))
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY_BOTH
        )
        expected = v @ _wiener_W(rig_kind.name).T
        assert_allclose(load_npy(response.content), expected, rtol=EQ22_RTOL)

    @both_rigs
    def test_npy_in_json_out(self, client: TestClient, wiener_id: str, rig_kind: RigKind) -> None:
        v = _pixels(3)
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY
        )
        assert response.headers["content-type"] == "application/json"
        assert np.array(response.json()[rig_kind.field]).shape == (3, rig_kind.n)

    @both_rigs
    def test_one_npy_vector(self, client: TestClient, wiener_id: str, rig_kind: RigKind) -> None:
        v = _pixels(1)[0]
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY_BOTH
        )
        assert load_npy(response.content).shape == (rig_kind.n,)

    @both_rigs
    def test_counts_estimated_pixels(self, client: TestClient, wiener_id: str) -> None:
        client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": _pixels(7).tolist()})
        client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(_pixels(5)), headers=NPY
        )
        metrics = client.get("/metrics").text
        assert 'brdf_pixels_estimated_total{method="wiener"} 12.0' in metrics

    @both_rigs
    def test_pixels_of_the_wrong_length_are_422_naming_m(
        self, client: TestClient, wiener_id: str
    ) -> None:
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": [[1.0] * 4]})
        assert_problem(response, 422, "m = 5")
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(np.ones((2, 7))), headers=NPY
        )
        assert_problem(response, 422, "m = 5")

    @both_rigs
    def test_nan_in_npy_is_422(self, client: TestClient, wiener_id: str) -> None:
        v = _pixels()
        v[2, 3] = np.inf
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY
        )
        assert_problem(response, 422, "NaN or inf", "(2, 3)")

    @pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity", b"1e999"])
    def test_non_finite_json_numbers_are_422(
        self, client: TestClient, wiener_id: str, literal: bytes
    ) -> None:
        body = b'{"pixels": [[1, 2, 3, 4, ' + literal + b"]]}"
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            content=body,
            headers={"content-type": "application/json"},
        )
        assert_problem(response, 422, "non-finite")

    @pytest.mark.parametrize("body", [b'{"pixels": [[1, 2,]]}', b"{", b"pixels", b"[" * 100_000])
    def test_malformed_json_is_400(self, client: TestClient, wiener_id: str, body: bytes) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            content=body,
            headers={"content-type": "application/json"},
        )
        assert_problem(response, 400, "not valid JSON")

    @both_rigs
    def test_pixels_that_overflow_the_estimate_are_422(
        self, client: TestClient, wiener_id: str
    ) -> None:
        v = np.full((2, 5), 1e308)
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(v), headers=NPY
        )
        assert_problem(response, 422, "overflow")

    @pytest.mark.parametrize(
        "pixels",
        [
            [[1.0] * 5, [1.0] * 4],
            [["1.0"] * 5],
            [[True] * 5],
            [1.0] * 5,
            [],
            [[[1.0] * 5]],
            [[None] * 5],
        ],
    )
    def test_malformed_pixels_are_422(
        self, client: TestClient, wiener_id: str, pixels: list
    ) -> None:
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", json={"pixels": pixels})
        assert_problem(response, 422, "pixel")

    def test_missing_or_extra_members_are_422(self, client: TestClient, wiener_id: str) -> None:
        url = f"/v1/estimators/{wiener_id}/estimate"
        assert_problem(client.post(url, json={"pixel": [[1.0] * 5]}), 422, "pixels")
        assert_problem(client.post(url, json=[[1.0] * 5]), 422)
        assert_problem(client.post(url, json={"pixels": [[1.0] * 5], "x": 1}), 422, "x")

    @pytest.mark.parametrize(
        "content",
        [
            b"",
            b"not an npy file at all",
            npy_bytes(np.ones((2, 5)))[:-8],
            npy_bytes(np.ones((2, 5))) + b"\x00" * 8,
            b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8'\n",  # unterminated header dict
            npy_bytes(np.ones((2, 5))).replace(b"(2, 5)", b"(-2, 5)"),
        ],
        ids=["empty", "not-npy", "truncated", "trailing-bytes", "unterminated", "negative"],
    )
    def test_malformed_npy_is_400(self, client: TestClient, wiener_id: str, content: bytes) -> None:
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", content=content, headers=NPY)
        assert_problem(response, 400, ".npy")

    def test_npy_header_claiming_a_huge_array_is_400_without_allocating(
        self, client: TestClient, wiener_id: str
    ) -> None:
        header = npy_bytes(np.ones((2, 5)))
        lying = header.replace(b"(2, 5)", b"(10000000000000, 5)".ljust(6))
        response = client.post(f"/v1/estimators/{wiener_id}/estimate", content=lying, headers=NPY)
        assert_problem(response, 400, "declare shape")

    @pytest.mark.parametrize(
        "array",
        [
            np.ones((2, 5), dtype=np.int64),
            np.ones((2, 5), dtype=np.complex128),
            np.array([[b"x"] * 5]),
        ],
    )
    def test_npy_of_another_dtype_is_422(
        self, client: TestClient, wiener_id: str, array: np.ndarray
    ) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=npy_bytes(array), headers=NPY
        )
        assert_problem(response, 422, "float32 or float64")

    def test_pickled_npy_is_refused(self, client: TestClient, wiener_id: str) -> None:
        import io

        buffer = io.BytesIO()
        np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate", content=buffer.getvalue(), headers=NPY
        )
        assert response.status_code in (400, 422)
        assert_problem(response, response.status_code)

    @pytest.mark.parametrize("shape", [(2, 2, 5), (0, 5), (0,)], ids=["3-d", "no-rows", "empty"])
    def test_npy_not_one_or_more_vectors_is_422(
        self, client: TestClient, wiener_id: str, shape: tuple[int, ...]
    ) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            content=npy_bytes(np.ones(shape)),
            headers=NPY,
        )
        assert_problem(response, 422, "(P, m)")

    def test_other_media_type_is_415(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            content=b"1,2,3",
            headers={"content-type": "text/csv"},
        )
        assert_problem(response, 415, "text/csv")

    def test_unacceptable_accept_is_406(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            json={"pixels": [[1.0] * 5]},
            headers={"accept": "text/csv"},
        )
        assert_problem(response, 406)

    @both_rigs
    def test_unknown_estimator_is_404(self, client: TestClient) -> None:
        response = client.post(
            "/v1/estimators/" + "c" * 64 + "/estimate", json={"pixels": [[1.0] * 5]}
        )
        assert_problem(response, 404, "no estimator")

    @both_rigs
    def test_too_many_pixels_is_413(self, make_client: ClientFactory, rig_kind: RigKind) -> None:
        with make_client(max_pixels_per_request=10) as client:
            rig = client.post("/v1/rigs", json=rig_kind.definition).json()["id"]
            estimator = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            url = f"/v1/estimators/{estimator}/estimate"
            assert client.post(url, json={"pixels": _pixels(10).tolist()}).status_code == 200
            body = assert_problem(
                client.post(url, content=npy_bytes(_pixels(11)), headers=NPY),
                413,
                "11 pixel vectors",
                "limit of 10",
            )
        assert body["setting"] == "max_pixels_per_request"

    @both_rigs
    def test_saturation_on_a_linear_estimator_is_422(
        self, client: TestClient, wiener_id: str
    ) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate",
            params={"saturation": 1.0},
            json={"pixels": [[1.0] * 5]},
        )
        assert_problem(response, 422, "model_fit")


class _CountingStore:
    """Delegates to a store and counts the estimator reads."""

    def __init__(self, store) -> None:
        self._store = store
        self.estimator_reads = 0

    def get_estimator(self, estimator_id: str):
        self.estimator_reads += 1
        return self._store.get_estimator(estimator_id)

    def __getattr__(self, name: str):
        return getattr(self._store, name)


@both_rigs
class TestHotPath:
    def test_estimation_does_not_read_the_store_again(
        self, client: TestClient, wiener_id: str
    ) -> None:
        client.app.state.cache.clear()
        counting = _CountingStore(client.app.state.store)
        client.app.state.store = counting
        try:
            url = f"/v1/estimators/{wiener_id}/estimate"
            for _ in range(5):
                assert client.post(url, json={"pixels": _pixels(3).tolist()}).status_code == 200
        finally:
            client.app.state.store = counting._store
        assert counting.estimator_reads == 1


class TestContract:
    @both_rigs
    def test_linear_bodies_match_the_documented_schemas(
        self, client: TestClient, wiener_id: str, rig_kind: RigKind
    ) -> None:
        from service.estimators.schemas import EstimateOut

        url = f"/v1/estimators/{wiener_id}/estimate"
        pixels = {"pixels": _pixels(2).tolist()}
        EstimateOut.model_validate(client.post(url, json=pixels).json())
        maps = client.post(url, json=pixels, params={"include": "kd,ks,gloss"})
        if rig_kind.hemisphere:  # the Ward maps of the field
            assert set(EstimateOut.model_validate(maps.json()).model_fields_set) >= {"kd", "gloss"}
        else:
            assert_problem(maps, 422, "kd")

    @both_rigs
    def test_model_fit_bodies_match_the_documented_schemas(
        self, client: TestClient, rig_id: str, rig_kind: RigKind
    ) -> None:
        from service.estimators.schemas import EstimateOut

        request = {"method": "model_fit", "model": "ward", "samples": WARD_GRID}
        fit = client.post(f"/v1/rigs/{rig_id}/estimators", json=request).json()["id"]
        # a pixel without signal answers null in every per-pixel member (the dome's field,
        # normals, albedo and Ward maps as the plane's BRDF): the schema says so
        params = {"include": "kd,ks,gloss"} if rig_kind.hemisphere else {}
        body = client.post(
            f"/v1/estimators/{fit}/estimate",
            json={"pixels": [[0.0] * 5, [0.1] * 5]},
            params=params,
        ).json()
        assert body[rig_kind.field][0][0] is None and body["converged"][0] is False
        EstimateOut.model_validate(body)


def _fit_members(rig_kind: RigKind, *extra: str) -> set[str]:
    """The members of a model fit's JSON estimate: the linear ones and the fit's own."""
    return rig_kind.estimate_members | {"parameters", "residual", "converged", *extra}


@both_rigs
class TestEstimateModelFit:
    """On the dome the fit's unknowns are Ward's three and the normal's two (m = 5): the
    noise-free pixels of a material facing the camera give both back."""

    @pytest.fixture
    def model_fit_id(self, client: TestClient, rig_id: str) -> str:
        request = {"method": "model_fit", "model": "ward", "samples": WARD_GRID}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        return response.json()["id"]

    def test_returns_the_parameters_of_noise_free_pixels(
        self, client: TestClient, rig_id: str, model_fit_id: str, rig_kind: RigKind
    ) -> None:
        truth = {"rho_d": [0.25, 0.6], "rho_s": [0.12], "alpha": [0.18]}
        simulated = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"model": "ward", "parameters": truth, "exact": True},
        ).json()
        response = client.post(
            f"/v1/estimators/{model_fit_id}/estimate", json={"pixels": simulated["pixels"]}
        )
        assert response.status_code == 200, response.text
        body = response.json()
        assert set(body) == _fit_members(rig_kind)
        for name, values in simulated["parameters"].items():
            assert_allclose(body["parameters"][name], values, rtol=FIT_RTOL)
        assert body["converged"] == [True, True]
        field = rig_kind.field
        assert_allclose(np.array(body[field]), np.array(simulated[field]), rtol=FIT_RTOL, atol=1e-6)
        if rig_kind.hemisphere:  # the simulated material faces the camera
            assert_allclose(body["normals"], [[0.0, 0.0, 1.0]] * 2, atol=FIT_RTOL)
            assert_allclose(body["albedo"], simulated["parameters"]["rho_d"], rtol=FIT_RTOL)

    def test_npy_returns_the_brdfs(
        self, client: TestClient, rig_id: str, model_fit_id: str, rig_kind: RigKind
    ) -> None:
        v = np.array(
            client.post(
                f"/v1/rigs/{rig_id}/simulate",
                json={
                    "model": "ward",
                    "parameters": {"rho_d": [0.3], "rho_s": [0.1], "alpha": [0.2]},
                    "exact": True,
                },
            ).json()["pixels"]
        )
        response = client.post(
            f"/v1/estimators/{model_fit_id}/estimate", content=npy_bytes(v), headers=NPY_BOTH
        )
        assert load_npy(response.content).shape == (1, rig_kind.n)

    def test_zero_pixels_are_flagged(self, client: TestClient, model_fit_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{model_fit_id}/estimate", json={"pixels": [[0.0] * 5]}
        )
        assert response.status_code == 200
        assert response.json()["converged"] == [False]

    def test_counts_pixels_under_model_fit(self, client: TestClient, model_fit_id: str) -> None:
        client.post(f"/v1/estimators/{model_fit_id}/estimate", json={"pixels": [[0.1] * 5] * 3})
        assert 'brdf_pixels_estimated_total{method="model_fit"} 3.0' in client.get("/metrics").text


class TestEstimateModelSelection:
    @pytest.fixture
    def auto_id(self, client: TestClient, rig_id: str) -> str:
        request = {"method": "model_fit", "model": "auto", "noise": {"relative": 0.01}}
        response = client.post(f"/v1/rigs/{rig_id}/estimators", json=request)
        assert response.status_code == 201, response.text
        return response.json()["id"]

    def _simulate(self, client: TestClient, rig_id: str, model: str, parameters: dict) -> dict:
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"model": model, "parameters": parameters, "exact": True},
        )
        assert response.status_code == 200, response.text
        return response.json()

    def test_returns_the_chosen_family_per_pixel(
        self, client: TestClient, rig_id: str, auto_id: str
    ) -> None:
        ward = self._simulate(client, rig_id, "ward", {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.15})
        ggx = self._simulate(
            client, rig_id, "ggx", {"rho_d": 0.3, "rho_s": 0.5, "alpha": 0.2, "f0": 0.3}
        )
        pixels = ward["pixels"] + ggx["pixels"] + [[0.0] * 5]
        response = client.post(f"/v1/estimators/{auto_id}/estimate", json={"pixels": pixels})
        assert response.status_code == 200, response.text
        body = response.json()
        assert set(body) == {
            "estimator_id", "angles_deg", "brdf", "parameters", "residual", "converged", "family",
        }  # fmt: skip
        assert body["family"] == ["ward", "ggx", None]
        assert body["converged"] == [True, True, False]
        assert set(body["parameters"]) == {"rho_d", "rho_s", "alpha", "m", "f0"}
        assert body["parameters"]["m"] == [None, None, None]
        assert body["parameters"]["f0"][0] is None
        assert_allclose(body["parameters"]["f0"][1], 0.3, rtol=FIT_RTOL)
        assert_allclose(body["parameters"]["alpha"][:2], [0.15, 0.2], rtol=FIT_RTOL)
        assert_allclose(
            np.array(body["brdf"][:2]), np.array(ward["brdf"] + ggx["brdf"]), rtol=FIT_RTOL,
            atol=1e-6,
        )  # fmt: skip
        from service.estimators.schemas import EstimateOut

        EstimateOut.model_validate(body)

    def test_the_stored_value_rebuilds(self, client: TestClient, rig_id: str, auto_id: str) -> None:
        # the stored value (arrays of every family) rebuilds to the same estimator
        from models.model_fit import ModelSelectionEstimator
        from service.estimators.service import rebuild

        stored = client.app.state.store.get_estimator(auto_id)
        rebuilt = rebuild(stored)
        assert isinstance(rebuilt, ModelSelectionEstimator)
        assert rebuilt.families == ("ward", "cook_torrance", "ggx")
