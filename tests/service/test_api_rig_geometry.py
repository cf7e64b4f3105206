"""GET /v1/rigs/{rig_id}: the geometry of each illumination (what a drawing of it needs)."""

from __future__ import annotations

import math

import numpy as np
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.lights import SourceArray

RIG = {
    "view_deg": 45.0,
    "angles_deg": {"start": -20, "stop": 80, "step": 5},
    "illuminations": [
        {"source_array": {"centre_deg": 30, "distance_cm": 10, "count": 4, "spacing_cm": 0.5}},
        {"point_sources": [{"x_cm": -2.0, "z_cm": 9.0, "intensity": 3.0}, {"x_cm": 4, "z_cm": 8}]},
        {"distant": {"theta_deg": 60.0}},
        {"measured": [0.0] * 10 + [1.0, 3.0] + [0.0] * 9},
    ],
}


class TestRigGeometry:
    def test_each_illumination_has_its_sources_and_angle(self, client: TestClient) -> None:
        rig_id = client.post("/v1/rigs", json=RIG).json()["id"]
        geometry = client.get(f"/v1/rigs/{rig_id}").json()["geometry"]
        assert [item["kind"] for item in geometry] == [
            "source_array",
            "point_sources",
            "distant",
            "measured",
        ]
        array = geometry[0]
        expected = SourceArray(centre_deg=30, distance_cm=10, count=4, spacing_cm=0.5)
        positions = np.array([[s["x_cm"], s["z_cm"]] for s in array["sources"]])
        assert_allclose(positions, expected.positions_cm(), rtol=1e-12)
        assert array["nominal_deg"] == 30.0
        assert [s["intensity"] for s in array["sources"]] == [1.0] * 4

        points = geometry[1]
        assert points["sources"] == [
            {"x_cm": -2.0, "z_cm": 9.0, "intensity": 3.0},
            {"x_cm": 4.0, "z_cm": 8.0, "intensity": 1.0},
        ]
        # irradiance-weighted mean of the two rays' angles lies between them
        low, high = math.degrees(math.atan2(-2, 9)), math.degrees(math.atan2(4, 8))
        assert low < points["nominal_deg"] < high

        assert geometry[2] == {"kind": "distant", "nominal_deg": 60.0, "sources": []}
        measured = geometry[3]
        assert measured["sources"] == []
        assert_allclose(measured["nominal_deg"], (30 * 1 + 35 * 3) / 4)

    def test_a_dark_measured_distribution_has_no_angle(self, client: TestClient) -> None:
        rig = {**RIG, "illuminations": [*RIG["illuminations"][:1], {"measured": [0.0] * 21}]}
        rig_id = client.post("/v1/rigs", json=rig).json()["id"]
        assert client.get(f"/v1/rigs/{rig_id}").json()["geometry"][1]["nominal_deg"] is None

    def test_lists_leave_it_out(self, client: TestClient) -> None:
        client.post("/v1/rigs", json=RIG)
        (item,) = client.get("/v1/rigs").json()["items"]
        assert item["geometry"] is None
