"""Regressions of issue 8 (hardening): each class reproduces one numbered finding.

Every test here failed on main before its fix; the in-process cases use the app through
`TestClient`, the real-server cases are in `test_hostile_server.py`.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient

from tests.service.conftest import (
    NPY_BOTH,
    SMALL_RIG,
    WIENER_REQUEST,
    assert_problem,
    npy_bytes,
)


@pytest.fixture(scope="module")
def spec() -> dict:
    """The committed OpenAPI document."""
    return json.loads((Path(__file__).parents[2] / "openapi" / "openapi.json").read_text())


def _stack(m: int = 5, shape: tuple[int, int] = (4, 4)) -> bytes:
    return npy_bytes(np.full((m, *shape), 1000, dtype=np.uint16))


class TestSubnormalGridStep:
    """Item 2: a step of 1e-308 overflowed the grid-size computation (500)."""

    @pytest.mark.parametrize("step", [1e-308, 5e-324, 1e-320])
    def test_is_the_grid_too_large_problem(self, client: TestClient, step: float) -> None:
        body = {
            "view_deg": 45,
            "angles_deg": {"start": 0, "stop": 2, "step": step},
            "illuminations": [{"distant": {"theta_deg": 10}}],
        }
        problem = assert_problem(client.post("/v1/rigs", json=body), 413, "grid angles")
        assert problem["setting"] == "max_angles"


class TestAllowHeader:
    """Item 8: a 405's Allow header named the methods of one route only."""

    def test_collection(self, client: TestClient) -> None:
        response = client.put("/v1/rigs", json={})
        assert_problem(response, 405)
        assert {m.strip() for m in response.headers["allow"].split(",")} >= {"GET", "POST"}

    def test_item(self, client: TestClient, rig_id: str) -> None:
        response = client.post(f"/v1/rigs/{rig_id}", json={})
        assert_problem(response, 405, "DELETE", "GET")
        allowed = {m.strip() for m in response.headers["allow"].split(",")}
        assert {"GET", "DELETE"} <= allowed
        assert "POST" not in allowed

    def test_every_method_in_allow_is_served(self, client: TestClient, rig_id: str) -> None:
        for path in ("/v1/rigs", f"/v1/rigs/{rig_id}", f"/v1/estimators/{rig_id}"):
            response = client.patch(path)
            assert response.status_code == 405
            for method in response.headers["allow"].split(", "):
                if method in ("GET", "HEAD"):
                    assert client.request(method, path).status_code != 405


class TestWorkBounds:
    """Item 5: simulate had no bound on combinations x angles; MemoryError was a 500."""

    def test_simulate_combinations_times_angles(self, make_client) -> None:
        wide = {**SMALL_RIG, "angles_deg": {"start": -89, "stop": 89, "step": 0.1}}  # n=1781
        with make_client() as client:
            rig = client.post("/v1/rigs", json=wide).json()["id"]
            body = {
                "model": "ward",
                "parameters": {
                    "rho_d": [0.01 * i for i in range(100)],
                    "rho_s": [0.01 * i for i in range(100)],
                    "alpha": [0.05 + 0.001 * i for i in range(100)],
                },
            }
            problem = assert_problem(client.post(f"/v1/rigs/{rig}/simulate", json=body), 413)
            assert problem["setting"] == "max_result_values"
            assert "BRDF and pixels" in problem["detail"]

    def test_simulate_within_the_bound_still_works(self, make_client) -> None:
        with make_client(max_result_values=14 * 10) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]  # n + m = 14
            ok = {"model": "ward", "parameters": {"rho_d": [0.1] * 10, "rho_s": 0.1, "alpha": 0.2}}
            assert client.post(f"/v1/rigs/{rig}/simulate", json=ok).status_code == 200
            ok["parameters"]["rho_d"] = [0.1] * 11
            problem = assert_problem(client.post(f"/v1/rigs/{rig}/simulate", json=ok), 413)
            assert problem["setting"] == "max_result_values"

    def test_estimate_pixels_times_angles(self, make_client) -> None:
        with make_client(max_result_values=9 * 100) as client:  # n = 9
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            url = f"/v1/estimators/{est}/estimate"
            assert client.post(url, json={"pixels": [[1.0] * 5] * 100}).status_code == 200
            problem = assert_problem(client.post(url, json={"pixels": [[1.0] * 5] * 101}), 413)
            assert problem["setting"] == "max_result_values"

    def test_memory_error_is_a_503(self, client: TestClient, rig_id: str, monkeypatch) -> None:
        from service.rigs import service as rigs_service

        def exhausted(*args, **kwargs):
            raise MemoryError

        monkeypatch.setattr(rigs_service, "simulate_on_grid", exhausted)
        body = {"brdfs": [[0.5] * 9]}
        response = client.post(f"/v1/rigs/{rig_id}/simulate", json=body)
        problem = assert_problem(response, 503, "no memory")
        assert response.headers["retry-after"] == "5"
        assert problem["title"] == "Service unavailable"


class TestSchemaTellsTheTruth:
    """Item 9: requests the schema allowed were refused; the bounds now live in the schema."""

    def test_page_limit_bound_is_the_page_size(self, client: TestClient, spec: dict) -> None:
        (limit,) = [
            p for p in spec["paths"]["/v1/rigs"]["get"]["parameters"] if p["name"] == "limit"
        ]
        assert limit["schema"]["maximum"] == 500
        assert client.get("/v1/rigs", params={"limit": 500}).status_code == 200
        assert_problem(client.get("/v1/rigs", params={"limit": 501}), 422)

    def test_a_smaller_page_size_is_a_clamp(self, make_client) -> None:
        with make_client(max_page_size=10) as client:
            response = client.get("/v1/rigs", params={"limit": 11})
            assert response.status_code == 200, response.text
            assert response.json()["limit"] == 10

    def test_empty_lists_are_refused_by_the_schema(self, spec: dict) -> None:
        schemas = spec["components"]["schemas"]
        grid = schemas["RigDefinition"]["properties"]["angles_deg"]["anyOf"]
        (listed,) = [g for g in grid if g.get("type") == "array"]
        assert listed["minItems"] == 1 and listed["maxItems"] == 2048
        pixels = schemas["EstimateRequest"]["properties"]["pixels"]
        assert pixels["items"]["minItems"] == 1

    def test_source_count_bound_is_max_sources(self, client: TestClient, spec: dict) -> None:
        count = spec["components"]["schemas"]["SourceArraySpec"]["properties"]["count"]
        assert count["maximum"] == 10_000
        array = {"centre_deg": 30, "distance_cm": 10, "count": 10_000, "spacing_cm": 1e-4}
        rig = {
            "view_deg": 45,
            "angles_deg": {"start": 0, "stop": 80, "step": 10},
            "illuminations": [{"source_array": array}],
        }
        assert client.post("/v1/rigs", json=rig).status_code == 201
        rig["illuminations"][0]["source_array"]["count"] = 10_001
        assert_problem(client.post("/v1/rigs", json=rig), 422, "10000")

    def test_limits_cannot_exceed_the_ceilings(self) -> None:
        from pydantic import ValidationError

        from service.settings import Settings

        for name, ceiling in [
            ("max_sources", 10_000),
            ("max_angles", 2048),
            ("max_page_size", 500),
        ]:
            with pytest.raises(ValidationError, match=name):
                Settings(**{name: ceiling + 1})

    def test_query_parameters_with_a_json_body(self, client: TestClient, rig_id: str) -> None:
        url = f"/v1/rigs/{rig_id}/estimators"
        agreeing = client.post(url, params={"method": "wiener"}, json=WIENER_REQUEST)
        assert agreeing.status_code == 201, agreeing.text
        without_noise = {k: v for k, v in WIENER_REQUEST.items() if k != "noise"}
        filled = client.post(url, params={"noise_relative": 0.02}, json=without_noise)
        assert filled.status_code == 200  # the same estimator as WIENER_REQUEST
        assert filled.json()["id"] == agreeing.json()["id"]
        conflict = client.post(url, params={"method": "inverse"}, json=WIENER_REQUEST)
        assert_problem(conflict, 422, "method")


class TestNestedJsonInFormFields:
    """Item 3: JSON nested 1000 deep in a form field raised RecursionError (500)."""

    DEEP = "[" * 1000 + "]" * 1000

    def test_targets(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/relight",
            files={"images": ("stack.npy", _stack())},
            data={"targets": self.DEEP},
        )
        problem = assert_problem(response, 422, "body.targets", "recursion")
        assert problem["errors"][0]["loc"] == ["body", "targets"]

    def test_angles(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate/images",
            files={"images": ("stack.npy", _stack())},
            data={"angles_deg": self.DEEP},
        )
        assert_problem(response, 422, "body.angles_deg", "recursion")

    def test_deep_objects_too(self, client: TestClient, wiener_id: str) -> None:
        deep = '{"a":' * 1000 + "1" + "}" * 1000
        response = client.post(
            f"/v1/estimators/{wiener_id}/relight",
            files={"images": ("stack.npy", _stack())},
            data={"targets": deep},
        )
        assert_problem(response, 422, "body.targets")


class TestAngleSubset:
    """Item 6: 100,000 copies of one angle answered 200 with a 200 kB header."""

    def _post(self, client: TestClient, estimator: str, angles: str, **data: str):
        return client.post(
            f"/v1/estimators/{estimator}/estimate/images",
            files={"images": ("stack.npy", _stack())},
            data={"angles_deg": angles, **data},
        )

    def test_repeated_angles_are_422(self, client: TestClient, wiener_id: str) -> None:
        response = self._post(client, wiener_id, ",".join(["10"] * 100_000))
        assert_problem(response, 422, "angles_deg")
        assert_problem(self._post(client, wiener_id, "10,10"), 422, "strictly increasing")

    def test_decreasing_angles_are_422(self, client: TestClient, wiener_id: str) -> None:
        assert_problem(self._post(client, wiener_id, "[20, 10]"), 422, "strictly increasing")

    def test_no_header_carries_an_array(self, client: TestClient, wiener_id: str) -> None:
        every = ",".join(str(a) for a in range(0, 81, 10))
        for fmt in ("npy", "npz", "tiff", "coefficients"):
            response = self._post(client, wiener_id, every, format=fmt)
            assert response.status_code == 200, response.text
            assert "x-angles-deg" not in response.headers
            longest = max(len(value) for value in response.headers.values())
            assert longest < 200, response.headers
        with np.load(
            io.BytesIO(self._post(client, wiener_id, "0,40", format="npz").content)
        ) as npz:
            assert npz["angles_deg"].tolist() == [0.0, 40.0]


def _tiff(frames: int = 1, *, bigtiff: bool = False) -> bytes:
    buffer = io.BytesIO()
    data = np.arange(frames * 16, dtype=np.uint16).reshape(frames, 4, 4)
    tifffile.imwrite(buffer, data, bigtiff=bigtiff, metadata=None, photometric="minisblack")
    return buffer.getvalue()


def _relink(data: bytes, page: int, target: int | None = None) -> bytes:
    """The TIFF with page ``page``'s next-page link pointing at page ``target`` (0-based)."""
    bigtiff = data[2:4] in (b"+\x00", b"\x00+")
    count_format, entry, offset_format, first_at = (
        ("<Q", 20, "<Q", 8) if bigtiff else ("<H", 12, "<I", 4)
    )
    offsets = []
    (offset,) = struct.unpack_from(offset_format, data, first_at)
    while offset:
        offsets.append(offset)
        (entries,) = struct.unpack_from(count_format, data, offset)
        link = offset + struct.calcsize(count_format) + entries * entry
        (offset,) = struct.unpack_from(offset_format, data, link)
    out = bytearray(data)
    (entries,) = struct.unpack_from(count_format, out, offsets[page])
    link = offsets[page] + struct.calcsize(count_format) + entries * entry
    struct.pack_into(offset_format, out, link, offsets[page if target is None else target])
    return bytes(out)


class TestTiffPageCycle:
    """Item 1: a TIFF whose next-page link points back at its first page hung forever."""

    @pytest.mark.timeout(30)
    @pytest.mark.parametrize("bigtiff", [False, True])
    def test_self_link_is_a_400(self, client: TestClient, wiener_id: str, bigtiff: bool) -> None:
        cyclic = _relink(_tiff(5, bigtiff=bigtiff), page=4, target=0)
        for path in ("estimate/images", "relight"):
            response = client.post(
                f"/v1/estimators/{wiener_id}/{path}",
                files={"images": ("stack.tif", cyclic)},
                data={"targets": '[{"distant": {"theta_deg": 20}}]'} if path == "relight" else {},
            )
            assert_problem(response, 400, "loops", "page 5")

    @pytest.mark.timeout(30)
    def test_the_reported_single_page_file(self, client: TestClient, wiener_id: str) -> None:
        cyclic = _relink(_tiff(1), page=0)
        assert len(cyclic) < 400
        response = client.post(
            f"/v1/estimators/{wiener_id}/estimate/images",
            files={"images": ("one.tif", cyclic)},
        )
        assert_problem(response, 400, "loops")

    def test_page_chain_over_the_limit_is_413(self, make_client) -> None:
        with make_client(image_max_pages=3) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            response = client.post(
                f"/v1/estimators/{est}/estimate/images", files={"images": ("s.tif", _tiff(5))}
            )
            problem = assert_problem(response, 413, "more than 3 pages")
            assert problem["setting"] == "image_max_pages"

    def test_time_budget_abandons_the_work(self, make_client) -> None:
        with make_client(image_request_timeout_s=1e-9) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            response = client.post(
                f"/v1/estimators/{est}/estimate/images", files={"images": ("s.tif", _tiff(5))}
            )
            problem = assert_problem(response, 413, "time budget")
            assert problem["setting"] == "image_request_timeout_s"
            assert client.get("/v1/health").status_code == 200


KEY = "hardening-test-key"
AUTH = {"Authorization": f"Bearer {KEY}"}


class TestAmplification:
    """Item 10: work and memory inside the limits; the body of an unauthenticated write."""

    def test_rig_sources_in_all_illuminations(self, client: TestClient) -> None:
        array = {"centre_deg": 30, "distance_cm": 10, "count": 10_000, "spacing_cm": 1e-4}
        rig = {**SMALL_RIG, "illuminations": [{"source_array": array}] * 11}
        problem = assert_problem(client.post("/v1/rigs", json=rig), 413, "110000")
        assert problem["setting"] == "max_rig_sources"

    def test_json_bodies_have_their_own_limit(self, make_client, tmp_path) -> None:
        with make_client(max_json_body_bytes=4096) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            pixels = np.full((200, 5), 1.0)
            url = f"/v1/estimators/{est}/estimate"
            problem = assert_problem(client.post(url, json={"pixels": pixels.tolist()}), 413)
            assert problem["setting"] == "max_json_body_bytes"
            npy = client.post(url, content=npy_bytes(pixels), headers=NPY_BOTH)
            assert npy.status_code == 200, npy.text

    def test_image_memory_budget(self, make_client) -> None:
        with make_client(image_max_request_bytes=1 << 20) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            response = client.post(
                f"/v1/estimators/{est}/estimate/images",
                files={"images": ("s.npy", _stack(shape=(256, 256)))},
            )
            problem = assert_problem(response, 413, "memory", "budget")
            assert problem["setting"] == "image_max_request_bytes"
            small = client.post(
                f"/v1/estimators/{est}/estimate/images",
                files={"images": ("s.npy", _stack(shape=(64, 64)))},
            )
            assert small.status_code == 200, small.text

    def test_unauthenticated_write_is_refused_before_its_body_is_parsed(self, make_client) -> None:
        with make_client(api_keys=[KEY]) as client:
            broken = b'{"view_deg": 45, "angles_deg": [' + b"1," * 1000  # never valid JSON
            headers = {"content-type": "application/json"}
            response = client.post("/v1/rigs", content=broken, headers=headers)
            assert_problem(response, 401, "API key")
            assert response.headers["connection"] == "close"
            assert_problem(client.post("/v1/rigs", content=broken, headers=headers | AUTH), 400)

    def test_computing_requests_take_turns(self, make_client, monkeypatch) -> None:
        import threading
        import time
        from concurrent.futures import ThreadPoolExecutor

        from service.estimators import service as estimators_service

        running, most, guard = 0, 0, threading.Lock()
        original = estimators_service.estimate

        def slow(*args, **kwargs):
            nonlocal running, most
            with guard:
                running += 1
                most = max(most, running)
            time.sleep(0.2)
            with guard:
                running -= 1
            return original(*args, **kwargs)

        monkeypatch.setattr(estimators_service, "estimate", slow)
        with make_client(max_concurrent_heavy=2) as client:
            rig = client.post("/v1/rigs", json=SMALL_RIG).json()["id"]
            est = client.post(f"/v1/rigs/{rig}/estimators", json=WIENER_REQUEST).json()["id"]
            body = {"pixels": [[1.0] * 5]}
            with ThreadPoolExecutor(6) as pool:
                futures = [
                    pool.submit(client.post, f"/v1/estimators/{est}/estimate", json=body)
                    for _ in range(6)
                ]
                statuses = [f.result().status_code for f in futures]
        assert statuses == [200] * 6
        assert most == 2


class TestAuthCoversTheDocuments:
    """Item 12: with BRDF_AUTH_READS, /docs and /openapi.json were open; /metrics is a choice."""

    @pytest.mark.parametrize("path", ["/openapi.json", "/docs"])
    def test_documents_need_a_key_with_auth_reads(self, make_client, path: str) -> None:
        with make_client(api_keys=[KEY], auth_reads=True) as client:
            assert_problem(client.get(path), 401)
            assert client.get(path, headers=AUTH).status_code == 200
        with make_client(api_keys=[KEY]) as client:
            assert client.get(path).status_code == 200  # reads are open without auth_reads

    def test_metrics_need_a_key_when_the_operator_says_so(self, make_client) -> None:
        with make_client(api_keys=[KEY], auth_reads=True) as client:
            assert client.get("/metrics").status_code == 200  # the default: scrapers keep working
        with make_client(api_keys=[KEY], auth_metrics=True) as client:
            assert_problem(client.get("/metrics"), 401)
            assert client.get("/metrics", headers=AUTH).status_code == 200

    def test_health_stays_open(self, make_client) -> None:
        with make_client(api_keys=[KEY], auth_reads=True, auth_metrics=True) as client:
            assert client.get("/v1/health").status_code == 200
            assert client.get("/v1/ready").status_code == 200


class TestSecureByDefault:
    """Issue 9 section 5: no open writes on a non-loopback address unless the operator says so."""

    @pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.7", "brdf.example"])
    def test_refused_without_keys(self, host: str) -> None:
        from service.auth import OpenWritesError, check_open_writes
        from service.settings import Settings

        with pytest.raises(OpenWritesError, match="BRDF_ALLOW_OPEN_WRITES=1"):
            check_open_writes(Settings(host=host))
        check_open_writes(Settings(host=host, api_keys=[KEY]))
        check_open_writes(Settings(host=host, allow_open_writes=True))

    @pytest.mark.parametrize("host", ["127.0.0.1", "::1", "localhost", "127.0.0.2"])
    def test_loopback_is_fine(self, host: str) -> None:
        from service.auth import check_open_writes
        from service.settings import Settings

        check_open_writes(Settings(host=host))

    def test_the_command_exits_with_one_line(self, tmp_path: Path) -> None:
        import os
        import subprocess
        import sys

        env = {k: v for k, v in os.environ.items() if not k.startswith("BRDF_")}
        done = subprocess.run(
            [sys.executable, "-m", "service", "--host", "0.0.0.0", "--data-dir", str(tmp_path)],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "BRDF_ALLOW_OPEN_WRITES=1" in lines[0], done.stderr


def test_deeply_nested_light_of_a_tile_is_a_400() -> None:
    """Item 3 again: the objects' ``light`` query parameter was json.loads'ed (RecursionError)."""
    from service.errors import BadRequest
    from service.objects.service import parse_light
    from service.settings import Settings

    with pytest.raises(BadRequest, match="not valid JSON"):
        parse_light("[" * 100_000 + "]" * 100_000, {}, None, Settings())
