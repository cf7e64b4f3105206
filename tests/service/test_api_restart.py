"""A new application on the same data directory serves everything stored before.

On both stores for the in-plane rig, and for the hemisphere rig on SQLite (``both_rigs``:
its estimates, model_fit's fitted normals included, come back equal after a restart).
"""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from tests.service.conftest import (
    NPY_BOTH,
    WARD_GRID,
    WIENER_REQUEST,
    ClientFactory,
    RigKind,
    both_rigs,
    both_stores,
    load_npy,
    npy_bytes,
)

#: Every test here runs on SQLite and on PostgreSQL, and on the hemisphere rig.
pytestmark = [both_stores, both_rigs]


class TestRestart:
    def test_serves_rigs_estimators_and_estimates(
        self, make_client: ClientFactory, rig_kind: RigKind
    ) -> None:
        pixels = np.random.default_rng(5).uniform(0.01, 0.2, size=(8, rig_kind.m))
        with make_client() as before:
            rig = before.post("/v1/rigs", json=rig_kind.definition).json()
            assert rig["domain"] == rig_kind.name
            wiener = before.post(f"/v1/rigs/{rig['id']}/estimators", json=WIENER_REQUEST).json()
            fit_request = {"method": "model_fit", "model": "ward", "samples": WARD_GRID}
            fit = before.post(f"/v1/rigs/{rig['id']}/estimators", json=fit_request).json()
            H = before.get(f"/v1/rigs/{rig['id']}/system-matrix", headers=NPY_BOTH).content
            rho = load_npy(
                before.post(
                    f"/v1/estimators/{wiener['id']}/estimate",
                    content=npy_bytes(pixels),
                    headers=NPY_BOTH,
                ).content
            )
            fitted = before.post(
                f"/v1/estimators/{fit['id']}/estimate", json={"pixels": pixels.tolist()}
            ).json()

        with make_client() as after:
            assert after.get(f"/v1/rigs/{rig['id']}").json() == rig
            assert after.get("/v1/rigs").json()["total"] == 1
            assert after.get(f"/v1/rigs/{rig['id']}/estimators").json()["total"] == 2
            assert after.get(f"/v1/estimators/{wiener['id']}").json() == wiener
            assert after.get(f"/v1/estimators/{fit['id']}").json() == fit
            assert after.get(f"/v1/rigs/{rig['id']}/system-matrix", headers=NPY_BOTH).content == H
            again = load_npy(
                after.post(
                    f"/v1/estimators/{wiener['id']}/estimate",
                    content=npy_bytes(pixels),
                    headers=NPY_BOTH,
                ).content
            )
            assert_array_equal(again, rho)
            refit = after.post(
                f"/v1/estimators/{fit['id']}/estimate", json={"pixels": pixels.tolist()}
            ).json()
            assert refit == fitted
            # registering and training again after the restart finds the stored values
            assert after.post("/v1/rigs", json=rig_kind.definition).status_code == 200
            response = after.post(f"/v1/rigs/{rig['id']}/estimators", json=WIENER_REQUEST)
            assert response.status_code == 200
            assert response.json()["id"] == wiener["id"]

    def test_deletes_survive_a_restart(self, make_client: ClientFactory, rig_kind: RigKind) -> None:
        with make_client() as before:
            rig = before.post("/v1/rigs", json=rig_kind.definition).json()["id"]
            estimator = before.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            assert before.delete(f"/v1/estimators/{estimator}").status_code == 204
        with make_client() as after:
            assert after.get(f"/v1/estimators/{estimator}").status_code == 404
            assert after.get(f"/v1/rigs/{rig}").status_code == 200
