"""Limits that count everything (issue 16, item 4).

- A mixture estimate's answer is every array it holds: ``?include=weights,error_std`` and
  the ``.npz`` answer count against ``BRDF_MAX_RESULT_VALUES`` before anything is
  computed, and a JSON answer (whose encoding holds the worker) against its own,
  smaller ``BRDF_MAX_JSON_RESULT_VALUES``.
- An ``.npy`` stack with bytes after its array is refused (400, saying so), as an
  ``.npy`` body of pixel vectors is.
- An object upload refuses the stacks estimate/images refuses (values whose estimate
  leaves the float32 range): one rule, the image pipeline's.

Every test runs on an in-plane and on a hemisphere rig (whose answers also hold the
normals and albedo of each pixel: 4 values more per pixel).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.service.conftest import (
    NPY,
    SMALL_RIG,
    WARD_GRID,
    RigKind,
    assert_problem,
    both_rigs,
    npy_bytes,
)

pytestmark = both_rigs

M = len(SMALL_RIG["illuminations"])
P = 40
K = 2
MIXTURE_REQUEST = {
    "method": "wiener_mixture",
    "samples": {
        "mixture": [
            WARD_GRID,
            {
                "model": "ward",
                "parameters": {"rho_d": [0.02, 0.05], "rho_s": [0.3, 0.6], "alpha": [0.05, 0.1]},
            },
        ]
    },
    "noise": {"relative": 0.02},
}
PIXELS = {"pixels": np.linspace(0.01, 0.05, P * M).reshape(P, M).tolist()}


def _sizes(rig_kind: RigKind) -> tuple[int, int]:
    """n and the values per pixel of an answer without includes (n, plus normals and albedo)."""
    return rig_kind.n, rig_kind.n + (3 + 1 if rig_kind.hemisphere else 0)


def _mixture(client, rig_kind: RigKind) -> str:
    rig = client.post("/v1/rigs", json=rig_kind.definition).json()["id"]
    response = client.post(f"/v1/rigs/{rig}/estimators", json=MIXTURE_REQUEST)
    assert response.status_code == 201, response.text
    return response.json()["id"]


class TestEveryArrayOfTheAnswerIsCounted:
    def test_includes_and_npz_count_against_max_result_values(self, make_client, rig_kind) -> None:
        # the BRDFs alone fit; with the weights (P x K) and error_std (P x n) they do not
        N, base = _sizes(rig_kind)
        with make_client(max_result_values=P * base + P) as client:
            est = _mixture(client, rig_kind)
            url = f"/v1/estimators/{est}/estimate"
            assert client.post(url, json=PIXELS).status_code == 200
            for include in ("weights,error_std", "error_std", "weights"):
                extra = (K if "weights" in include else 0) + (N if "error_std" in include else 0)
                if P * (base + extra) <= P * base + P:
                    continue
                problem = assert_problem(
                    client.post(url, params={"include": include}, json=PIXELS),
                    413,
                    str(P * (base + extra)),
                )
                assert problem["setting"] == "max_result_values"
            npz = client.post(f"{url}.npz", json=PIXELS)
            assert assert_problem(npz, 413, "error_std")["setting"] == "max_result_values"

    def test_json_answers_have_their_own_limit(self, make_client, rig_kind) -> None:
        N, base = _sizes(rig_kind)
        values = P * (base + K + N)
        with make_client(max_json_result_values=values - 1) as client:
            est = _mixture(client, rig_kind)
            url = f"/v1/estimators/{est}/estimate"
            include = {"include": "weights,error_std"}
            problem = assert_problem(client.post(url, params=include, json=PIXELS), 413, ".npz")
            assert problem["setting"] == "max_json_result_values"
            # the same arrays in binary are answered
            npz = client.post(f"{url}.npz", json=PIXELS)
            assert npz.status_code == 200, npz.text
            answered = client.post(url, json=PIXELS)  # the BRDFs alone fit the JSON limit
            assert answered.status_code == 200
            assert np.asarray(answered.json()[rig_kind.field]).shape == (P, N)


@pytest.fixture
def linear(client, wiener_id) -> str:
    return wiener_id


class TestStacksEstimationRefusesAreRefusedEverywhere:
    def _stack(self, value: float) -> np.ndarray:
        return np.full((M, 8, 8), value, dtype=np.float32)

    @pytest.mark.parametrize("where", ["estimate/images", "objects"])
    def test_trailing_bytes_after_the_array_are_400(self, client, linear, where) -> None:
        body = npy_bytes(self._stack(0.5)) + b"\x00garbage" * 640  # 5 KB after the data
        url = "/v1/objects" if where == "objects" else f"/v1/estimators/{linear}/{where}"
        params = {"estimator_id": linear} if where == "objects" else {}
        response = client.post(url, params=params, content=body, headers=NPY)
        assert_problem(response, 400, "5120 bytes of trailing data")
        # the same stack without them is accepted
        clean = client.post(url, params=params, content=npy_bytes(self._stack(0.5)), headers=NPY)
        assert clean.status_code in (200, 201), clean.text

    def test_values_beyond_float32_estimates_are_422_for_both(self, client, linear) -> None:
        body = npy_bytes(self._stack(3e38))
        estimated = client.post(
            f"/v1/estimators/{linear}/estimate/images", content=body, headers=NPY
        )
        stored = client.post(
            "/v1/objects", params={"estimator_id": linear}, content=body, headers=NPY
        )
        first = assert_problem(estimated, 422, "float32 range")
        second = assert_problem(stored, 422, "float32 range")
        assert first["type"] == second["type"]
        assert client.get("/v1/objects").json()["total"] == 0
