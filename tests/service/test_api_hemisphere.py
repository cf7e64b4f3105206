"""Hemisphere rigs over HTTP (issue 18, DESIGN 5): register, directions, .lp, errors.

A dome of 49 directional lights (a golden-angle spiral above 15 degrees of elevation) on
a near-uniform hemisphere domain; the numbers are checked against `models` (the domain's
directions, H), never against hard-coded values. Training and estimation on these rigs
are in test_api_hemisphere_estimate.py.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from brdf_client.rig_files import parse_lp
from models.directions import DirectionSet
from models.domain import channel_gains
from models.lights import illumination_from_spec
from models.sample_sets import sample_set
from models.system import system_matrix
from tests.service.conftest import (
    SMALL_RIG,
    ClientFactory,
    assert_problem,
    load_npy,
    small_rig,
)

#: The resolution of the tests' domain: 15 degrees (104 directions) keeps H small.
RESOLUTION = 15.0


def dome_directions(count: int = 49, min_elevation_deg: float = 15.0) -> list[list[float]]:
    """``count`` unit directions on a golden-angle spiral above ``min_elevation_deg``."""
    golden = math.pi * (3.0 - math.sqrt(5.0))
    low = math.sin(math.radians(min_elevation_deg))
    directions = []
    for i in range(count):
        z = low + (1.0 - low) * (i + 0.5) / count
        r = math.sqrt(1.0 - z * z)
        directions.append([r * math.cos(i * golden), r * math.sin(i * golden), z])
    return directions


def dome_rig(count: int = 49, resolution_deg: float = RESOLUTION, **changes: Any) -> dict:
    """A hemisphere rig of ``count`` directional lights of intensity 1."""
    rig: dict[str, Any] = {
        "label": "dome",
        "directions": {"hemisphere": {"resolution_deg": resolution_deg}},
        "illuminations": [{"directional": {"direction": d}} for d in dome_directions(count)],
    }
    rig.update(changes)
    return rig


def register(client: TestClient, rig: dict, status: int = 201) -> dict:
    response = client.post("/v1/rigs", json=rig)
    assert response.status_code == status, response.text
    return response.json()


def assert_nothing_stored(client: TestClient) -> None:
    assert client.get("/v1/rigs").json()["total"] == 0


class TestRegisterHemisphereRig:
    def test_dome_is_201_with_its_domain_size_and_default_camera(self, client: TestClient) -> None:
        body = register(client, dome_rig())
        domain = DirectionSet.from_resolution(RESOLUTION)
        assert body["domain"] == "hemisphere"
        assert (body["m"], body["n"]) == (49, domain.n)
        assert body["camera"] == {"direction": [0.0, 0.0, 1.0]}
        assert "angles_deg" not in body and "view_deg" not in body
        assert body["definition"]["camera"] == {"direction": [0.0, 0.0, 1.0]}
        # each directional light is drawn along its own direction
        for geometry, direction in zip(body["geometry"], dome_directions(), strict=True):
            assert geometry["kind"] == "directional" and geometry["sources"] == []
            assert_allclose(geometry["direction"], direction, rtol=0, atol=1e-15)
        got = client.get(f"/v1/rigs/{body['id']}").json()
        assert got["id"] == body["id"] and got["domain"] == "hemisphere"

    def test_h_is_the_models_system_matrix(self, client: TestClient) -> None:
        rig = dome_rig()
        body = register(client, rig)
        response = client.get(
            f"/v1/rigs/{body['id']}/system-matrix", headers={"accept": "application/x-npy"}
        )
        lights = [illumination_from_spec(spec) for spec in rig["illuminations"]]
        expected = system_matrix(lights, DirectionSet.from_resolution(RESOLUTION), 1.0)
        H = load_npy(response.content)
        assert H.shape == (49, body["n"])
        assert_allclose(H, expected, rtol=0, atol=0)  # the same computation, stored as is
        assert_allclose(H.sum(axis=1), 1.0, rtol=1e-12)  # each ray split with weights summing to 1
        as_json = client.get(f"/v1/rigs/{body['id']}/system-matrix").json()
        assert "angles_deg" not in as_json and as_json["n"] == body["n"]

    def test_same_rig_again_is_200_with_the_first_label(self, client: TestClient) -> None:
        first = register(client, dome_rig())
        again = register(client, dome_rig(label="another label"), status=200)
        assert again["id"] == first["id"] and again["label"] == "dome"
        explicit_camera = dome_rig(camera={"direction": [0, 0, 1]})
        assert register(client, explicit_camera, status=200)["id"] == first["id"]

    def test_in_plane_ids_are_those_of_before(self, client: TestClient) -> None:
        # the id docs/http.md shows for its rig, computed before hemisphere rigs existed
        docs_rig = {
            "label": "docs rig",
            "view_deg": 45,
            "sensitivity": 1,
            "angles_deg": {"start": 0, "stop": 80, "step": 20},
            "illuminations": [
                {"source_array": {"centre_deg": 20, "distance_cm": 10}},
                {"source_array": {"centre_deg": 40, "distance_cm": 10}},
                {"point_sources": [{"x_cm": 5, "z_cm": 5, "anisotropy": 1}]},
                {"distant": {"theta_deg": 60}},
            ],
        }
        body = register(client, docs_rig)
        assert body["id"] == "4215bdeeac79c3eedd84c4a2b2498212ade5acdd689889b22670ad5e1d6b696a"
        assert body["domain"] == "plane" and "camera" not in body

    def test_every_hemisphere_light_form(self, client: TestClient) -> None:
        domain = DirectionSet.from_resolution(30.0)
        rig = {
            "directions": {"hemisphere": {"resolution_deg": 30.0}},
            "camera": {"direction": [0.1, 0.0, 1.0], "pixel_size_cm": 0.01},
            "illuminations": [
                {"directional": {"direction": [0, 0.5, 1], "intensity": [1.0, 0.8, 0.6]}},
                {"point": {"position_cm": [10, 0, 30], "mu": 1.0, "intensity": [2, 2, 2]}},
                {"points": [{"position_cm": [-5, 5, 20]}, {"position_cm": [-5, -5, 20]}]},
                {"measured": [0.01] * domain.n, "kind": "measured"},
            ],
        }
        body = register(client, rig)
        assert (body["m"], body["n"]) == (4, domain.n)
        kinds = [g["kind"] for g in body["geometry"]]
        assert kinds == ["directional", "point", "points", "measured"]
        point, points = body["geometry"][1], body["geometry"][2]
        assert point["sources"] == [{"x_cm": 10.0, "y_cm": 0.0, "z_cm": 30.0, "intensity": 2.0}]
        assert_allclose(point["direction"], np.array([10, 0, 30]) / math.sqrt(1000), atol=1e-15)
        assert_allclose(points["direction"], [-5 / math.sqrt(425), 0, 20 / math.sqrt(425)])
        assert body["geometry"][3]["direction"] is None
        assert body["camera"] == {"direction": [0.1, 0.0, 1.0], "pixel_size_cm": 0.01}
        stored = body["definition"]["illuminations"]
        lights = [
            illumination_from_spec({k: v for k, v in s.items() if k != "kind"}) for s in stored
        ]
        assert channel_gains(lights) is not None  # RGB intensities are kept per channel


class TestDirections:
    def test_directions_and_solid_angles_of_the_domain(self, client: TestClient) -> None:
        rig_id = register(client, dome_rig())["id"]
        response = client.get(f"/v1/rigs/{rig_id}/directions")
        assert response.status_code == 200, response.text
        body = response.json()
        domain = DirectionSet.from_resolution(RESOLUTION)
        assert body["rig_id"] == rig_id and body["n"] == domain.n
        assert_allclose(body["directions"], domain.vectors, rtol=0, atol=0)
        assert_allclose(body["solid_angles_sr"], domain.solid_angles, rtol=0, atol=0)
        assert_allclose(sum(body["solid_angles_sr"]), 2 * math.pi, rtol=1e-12)
        again = client.get(
            f"/v1/rigs/{rig_id}/directions", headers={"if-none-match": response.headers["etag"]}
        )
        assert again.status_code == 304

    def test_explicit_directions_are_normalised(self, client: TestClient) -> None:
        vectors = [[0, 0, 2], [1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1], [1, 0, 0], [-1, 0, 0]]
        rig = {"directions": vectors, "illuminations": [{"directional": {"direction": [0, 0, 1]}}]}
        rig_id = register(client, rig)["id"]
        body = client.get(f"/v1/rigs/{rig_id}/directions").json()
        assert_allclose(body["directions"], DirectionSet.from_vectors(vectors).vectors, atol=0)
        assert_allclose(np.linalg.norm(body["directions"], axis=1), 1.0, rtol=1e-15)

    def test_in_plane_rig_is_409(self, client: TestClient, rig_id: str) -> None:
        assert_problem(client.get(f"/v1/rigs/{rig_id}/directions"), 409, "in-plane", "angles_deg")

    def test_unknown_rig_is_404(self, client: TestClient) -> None:
        assert_problem(client.get(f"/v1/rigs/{'0' * 64}/directions"), 404)


LP_TEXT = (
    "\ufeff4\r\n"
    "image 01.jpg 0 0 2\r\n"
    "\r\n"
    "image 02.jpg 3 0 4\r\n"
    "dir/with space/image 03.jpg -0.5 0.5 0.70710678\r\n"
    "image_04.jpg 0.1 -0.2 0.9\r\n"
)
LP = {"content-type": "text/x-lp"}


class TestLpBody:
    def test_registers_the_rig_the_client_reads(self, client: TestClient) -> None:
        response = client.post(
            "/v1/rigs",
            content=LP_TEXT.encode(),
            headers=LP,
            params={"label": "lp dome", "resolution_deg": 10},
        )
        assert response.status_code == 201, response.text
        body = response.json()
        assert body["label"] == "lp dome" and body["m"] == 4
        assert body["n"] == DirectionSet.from_resolution(10.0).n
        lights = [spec["directional"] for spec in body["definition"]["illuminations"]]
        assert all(light["intensity"] == 1.0 for light in lights)
        assert_allclose([light["direction"] for light in lights][1], [0.6, 0.0, 0.8], atol=1e-16)
        assert_allclose(np.linalg.norm([light["direction"] for light in lights], axis=1), 1.0)
        # the client's reader gives the same rig, so JSON and .lp registrations share an id
        read = parse_lp(LP_TEXT, directions={"hemisphere": {"resolution_deg": 10}})
        assert register(client, read.definition, status=200)["id"] == body["id"]

    def test_default_resolution_is_3_degrees(self, client: TestClient) -> None:
        response = client.post("/v1/rigs", content=b"1\nimg.png 0 0 1\n", headers=LP)
        assert response.status_code == 201, response.text
        body = response.json()
        assert body["definition"]["directions"] == {"hemisphere": {"resolution_deg": 3.0}}
        assert body["n"] == DirectionSet.from_resolution(3.0).n
        assert body["label"] is None

    @pytest.mark.parametrize(
        ("text", "fragments"),
        [
            ("", ("empty",)),
            ("   \n\n", ("empty",)),
            ("three\na.jpg 0 0 1\n", ("line 1", "number of lights")),
            ("0\n", ("must be >= 1",)),
            ("2\na.jpg 0 0 1\n", ("declares 2 lights", "1 light lines")),
            ("1\na.jpg 0 0 1\nb.jpg 0 0 1\n", ("declares 1 lights", "2 light lines")),
            ("1\na.jpg 0 x 1\n", ("line 2", "must be numbers")),
            ("1\n0 0 1\n", ("line 2", "filename x y z")),
            ("1\na.jpg 0 0 nan\n", ("line 2", "not finite")),
            ("1\na.jpg 0 0 0\n", ("line 2", "zero vector")),
            ("1\na.jpg 1 0 0\n", ("line 2", "z must be > 0")),
            ("2\na.jpg 0 0 1\nb.jpg 0.5 0 -0.5\n", ("line 3", "z must be > 0")),
        ],
    )
    def test_bad_files_are_422_naming_the_line(
        self, client: TestClient, text: str, fragments: tuple[str, ...]
    ) -> None:
        response = client.post("/v1/rigs", content=text.encode(), headers=LP)
        assert_problem(response, 422, *fragments)
        assert_nothing_stored(client)

    def test_not_utf8_is_400(self, client: TestClient) -> None:
        response = client.post("/v1/rigs", content=b"1\n\xff\xfe.jpg 0 0 1\n", headers=LP)
        assert_problem(response, 400, "UTF-8")
        assert_nothing_stored(client)

    def test_more_lights_than_the_limit_is_413(self, make_client: ClientFactory) -> None:
        with make_client(max_illuminations=2) as client:
            text = "3\na 0 0 1\nb 0 0.1 1\nc 0.1 0 1\n"
            problem = assert_problem(
                client.post("/v1/rigs", content=text.encode(), headers=LP), 413
            )
            assert problem["setting"] == "max_illuminations"

    def test_a_bad_query_is_422(self, client: TestClient) -> None:
        for resolution in (0, 91, -1):
            response = client.post(
                "/v1/rigs",
                content=b"1\na 0 0 1\n",
                headers=LP,
                params={"resolution_deg": resolution},
            )
            assert_problem(response, 422, "resolution_deg")

    def test_other_media_types_are_415(self, client: TestClient) -> None:
        response = client.post(
            "/v1/rigs", content=b"1\na 0 0 1\n", headers={"content-type": "text/plain"}
        )
        assert_problem(response, 415, "text/x-lp")


def _hemi(**changes: Any) -> dict:
    rig = dome_rig(count=3)
    rig.update(changes)
    return rig


BAD_RIGS = {
    "angles and directions": (
        _hemi(angles_deg={"start": 0, "stop": 80, "step": 10}),
        ("angles_deg", "directions", "not both"),
    ),
    "neither": (
        {"illuminations": [{"directional": {"direction": [0, 0, 1]}}]},
        ("angles_deg", "directions"),
    ),
    "view_deg on a hemisphere": (_hemi(view_deg=45.0), ("no view_deg",)),
    "camera in the plane": (
        small_rig(camera={"direction": [0, 0, 1]}),
        ("camera applies to hemisphere rigs",),
    ),
    "in-plane light on a hemisphere": (
        _hemi(illuminations=[{"distant": {"theta_deg": 10}}]),
        ("illumination 0", "'distant'", "directional"),
    ),
    "hemisphere light in the plane": (
        small_rig(illuminations=[{"directional": {"direction": [0, 0, 1]}}]),
        ("illumination 0", "'directional'", "source_array"),
    ),
    "light below the horizon": (
        _hemi(illuminations=[{"directional": {"direction": [1, 0, -0.1]}}]),
        ("below or on the horizon",),
    ),
    "light on the horizon": (
        _hemi(illuminations=[{"directional": {"direction": [1, 0, 0]}}]),
        ("below or on the horizon",),
    ),
    "zero direction": (
        _hemi(illuminations=[{"directional": {"direction": [0, 0, 0]}}]),
        ("zero vector",),
    ),
    "led below the object": (
        _hemi(illuminations=[{"point": {"position_cm": [0, 0, -3]}}]),
        ("position_cm", "z must be > 0"),
    ),
    "direction below the horizon": (
        _hemi(directions=[[0, 0, 1], [1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, -1]]),
        ("directions",),
    ),
    "light outside the domain": (
        # a cap of directions within about 45 degrees of the zenith, a light at 80 degrees
        _hemi(
            directions=[[0, 0, 1], [1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1]],
            illuminations=[{"directional": {"direction": [1, 0, 0.18]}}],
        ),
        ("illumination 0",),
    ),
    "measured of the wrong length": (
        _hemi(illuminations=[{"measured": [0.1, 0.2, 0.3]}]),
        ("measured",),
    ),
    "camera below the object": (
        _hemi(camera={"direction": [0, 0, -1]}),
        ("camera direction",),
    ),
    "principal point without pixel size": (
        _hemi(camera={"principal_point_px": [10, 10]}),
        ("principal_point_px needs pixel_size_cm",),
    ),
    "unknown resolution member": (
        _hemi(directions={"hemisphere": {"step_deg": 3}}),
        ("directions",),
    ),
    "resolution out of range": (
        _hemi(directions={"hemisphere": {"resolution_deg": 0}}),
        ("resolution_deg",),
    ),
    "rgb of no light": (
        _hemi(illuminations=[{"directional": {"direction": [0, 0, 1], "intensity": [0, 0, 0]}}]),
        ("intensity",),
    ),
}


class TestHemisphereRigErrors:
    @pytest.mark.parametrize("name", list(BAD_RIGS))
    def test_malformed_rigs_are_422_and_store_nothing(self, client: TestClient, name: str) -> None:
        rig, fragments = BAD_RIGS[name]
        assert_problem(client.post("/v1/rigs", json=rig), 422, *fragments)
        assert_nothing_stored(client)

    def test_more_directions_than_the_limit_is_413(self, make_client: ClientFactory) -> None:
        with make_client(max_directions=100) as client:
            problem = assert_problem(client.post("/v1/rigs", json=dome_rig(count=3)), 413)
            assert problem["setting"] == "max_directions"
            for resolution in (0.1, 5e-324):  # refused before the set is built
                problem = assert_problem(
                    client.post("/v1/rigs", json=dome_rig(count=3, resolution_deg=resolution)),
                    413,
                    "estimated",
                )
                assert problem["setting"] == "max_directions"
            listed = _hemi(directions=dome_directions(101, 0.5))
            problem = assert_problem(client.post("/v1/rigs", json=listed), 413)
            assert problem["setting"] == "max_directions" and "101" in problem["detail"]
            assert_nothing_stored(client)

    def test_the_small_in_plane_rig_still_registers(self, client: TestClient) -> None:
        assert register(client, SMALL_RIG)["domain"] == "plane"


NORMAL = [0.3, -0.2, math.sqrt(1.0 - 0.13)]
WARD = {"rho_d": [0.2, 0.6], "rho_s": [0.1], "alpha": [0.15, 0.3]}


class TestSimulateHemisphere:
    def test_a_model_under_a_normal_is_h_times_its_field(self, client: TestClient) -> None:
        rig = dome_rig(camera={"direction": [0.1, 0.0, 1.0]})
        rig_id = register(client, rig)["id"]
        response = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"model": "ward", "parameters": WARD, "normal": NORMAL},
        )
        assert response.status_code == 200, response.text
        body = response.json()
        domain = DirectionSet.from_resolution(RESOLUTION)
        grid = sample_set({"model": "ward", "parameters": WARD})
        camera = np.array([0.1, 0.0, 1.0]) / math.sqrt(1.01)
        expected = grid.fields(domain.vectors, [NORMAL], camera)
        assert_allclose(body["field"], expected, rtol=1e-12, atol=0)
        H = load_npy(
            client.get(
                f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "application/x-npy"}
            ).content
        )
        assert_allclose(body["pixels"], np.array(body["field"]) @ H.T, rtol=1e-12, atol=0)
        assert_allclose(body["normals"], [NORMAL] * 4, rtol=1e-15)
        assert body["parameters"]["alpha"] == [0.15, 0.3, 0.15, 0.3]
        assert "brdf" not in body and "angles_deg" not in body

    def test_normals_are_materials_times_normals(self, client: TestClient) -> None:
        rig_id = register(client, dome_rig())["id"]
        normals = [[0.0, 0.0, 1.0], NORMAL]
        body = client.post(
            f"/v1/rigs/{rig_id}/simulate",
            json={"model": "lambert", "parameters": {"rho_d": [0.2, 0.8]}, "normals": normals},
        ).json()
        assert body["parameters"]["rho_d"] == [0.2, 0.2, 0.8, 0.8]
        assert_allclose(body["normals"], normals * 2, rtol=1e-15)
        domain = DirectionSet.from_resolution(RESOLUTION)
        cosine = np.maximum(np.array(normals * 2) @ domain.vectors.T, 0.0)
        assert_allclose(body["field"], np.array([0.2, 0.2, 0.8, 0.8])[:, None] * cosine,
                        rtol=1e-12, atol=1e-15)  # fmt: skip

    def test_near_leds_reach_another_point_from_elsewhere(self, client: TestClient) -> None:
        leds = [[10.0 * math.cos(a), 10.0 * math.sin(a), 12.0] for a in np.linspace(0, 6, 8)]
        rig = {
            "directions": {"hemisphere": {"resolution_deg": RESOLUTION}},
            "illuminations": [{"point": {"position_cm": p, "mu": 1.0}} for p in leds],
        }
        rig_id = register(client, rig)["id"]
        request = {"model": "lambert", "parameters": {"rho_d": [0.5]}}
        origin = client.post(f"/v1/rigs/{rig_id}/simulate", json=request).json()
        moved = client.post(
            f"/v1/rigs/{rig_id}/simulate", json=request | {"position_cm": [3.0, -2.0, 0.0]}
        ).json()
        lights = [illumination_from_spec(spec) for spec in rig["illuminations"]]
        domain = DirectionSet.from_resolution(RESOLUTION)
        H = system_matrix(lights, domain, 1.0, point_cm=[3.0, -2.0, 0.0])
        assert_allclose(moved["pixels"], np.array(moved["field"]) @ H.T, rtol=1e-12, atol=0)
        ratio = np.array(moved["pixels"]) / np.array(origin["pixels"])
        assert np.ptp(ratio) > 0.1  # nearer LEDs brighter, farther ones dimmer

    def test_exact_evaluates_each_source_on_its_own_ray(self, client: TestClient) -> None:
        leds = [[8.0 * math.cos(a), 8.0 * math.sin(a), 10.0] for a in np.linspace(0, 6, 6)]
        rig = {
            "directions": {"hemisphere": {"resolution_deg": RESOLUTION}},
            "illuminations": [{"point": {"position_cm": p, "mu": 1.0}} for p in leds],
        }
        rig_id = register(client, rig)["id"]
        request = {"model": "lambert", "parameters": {"rho_d": [0.5]}, "normal": NORMAL}
        exact = client.post(f"/v1/rigs/{rig_id}/simulate", json=request | {"exact": True})
        assert exact.status_code == 200, exact.text
        assert exact.json()["exact"] is True
        # Lambert's closed form: an LED pointing at the point lights it with I / d^2 from
        # u = S / d (its axis is -u: cos(psi)^mu = 1), so v = s rho_d max(0, n . u) I / d^2
        p = np.array(leds)
        d = np.linalg.norm(p, axis=1)
        u = p / d[:, None]
        expected = 0.5 * np.maximum(u @ np.array(NORMAL), 0.0) / d**2
        assert_allclose(exact.json()["pixels"][0], expected, rtol=1e-12)
        binned = client.post(f"/v1/rigs/{rig_id}/simulate", json=request).json()
        # binned on a 15-degree domain: the clipped cosine interpolated between directions
        assert_allclose(binned["pixels"][0], expected, rtol=0.05)
        assert not np.allclose(binned["pixels"][0], expected, rtol=1e-6, atol=0)

    def test_fields_give_h_f(self, client: TestClient) -> None:
        rig_id = register(client, dome_rig())["id"]
        n = DirectionSet.from_resolution(RESOLUTION).n
        field = np.random.default_rng(2).uniform(0.0, 0.5, (3, n))
        body = client.post(f"/v1/rigs/{rig_id}/simulate", json={"brdfs": field.tolist()}).json()
        H = load_npy(
            client.get(
                f"/v1/rigs/{rig_id}/system-matrix", headers={"accept": "application/x-npy"}
            ).content
        )
        assert_allclose(body["pixels"], field @ H.T, rtol=1e-12, atol=0)

    @pytest.mark.parametrize(
        ("request_body", "fragments"),
        [
            ({"normal": NORMAL, "normals": [NORMAL]}, ("normal or normals",)),
            ({"normal": [0.0, 1.0, -0.1]}, ("z > 0",)),
        ],
    )
    def test_bad_requests_are_422(
        self, client: TestClient, request_body: dict, fragments: tuple[str, ...]
    ) -> None:
        rig_id = register(client, dome_rig())["id"]
        body = {"model": "ward", "parameters": WARD, **request_body}
        assert_problem(client.post(f"/v1/rigs/{rig_id}/simulate", json=body), 422, *fragments)

    def test_hemisphere_members_on_an_in_plane_rig_are_422(
        self, client: TestClient, rig_id: str
    ) -> None:
        for extra in ({"normal": NORMAL}, {"position_cm": [1.0, 0.0, 0.0]}):
            body = {"model": "ward", "parameters": WARD, **extra}
            response = client.post(f"/v1/rigs/{rig_id}/simulate", json=body)
            assert_problem(response, 422, "hemisphere rigs")
