"""The OpenAPI document tells the truth (issue 16, item 7).

What the document allows the service accepts, and what the service refuses the document
refuses: tile ``bits``, the simulation's seed, ``channel_sensitivity``, ``createObject``'s
images, kinded unions a discriminator can read, every operation's security. Redocly's
recommended rules pass on the committed document (``@redocly/cli``, a devDependency of
package.json installed by ``scripts/setup-viewer``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.openapi import SPEC_PATH
from tests.service.conftest import SMALL_RIG, assert_problem, small_rig

ROOT = Path(__file__).resolve().parents[2]
REDOCLY = ROOT / "node_modules" / "@redocly" / "cli" / "bin" / "cli.js"
#: Largest int64: the largest seed NumPy's generators take.
INT64_MAX = 9223372036854775807


@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    return json.loads(SPEC_PATH.read_text(encoding="utf-8"))


def _schemas(spec: dict[str, Any]) -> dict[str, Any]:
    return spec["components"]["schemas"]


def _parameter(spec: dict[str, Any], path: str, name: str) -> dict[str, Any]:
    parameters = spec["paths"][path]["get"]["parameters"]
    return next(p for p in parameters if p["name"] == name)["schema"]


class TestTileBits:
    PATH = "/v1/objects/{object_id}/tiles/{level}/{col}/{row}.{format}"

    def test_the_spec_offers_8_and_16_only(self, spec: dict[str, Any]) -> None:
        path = next(p for p in spec["paths"] if p.startswith("/v1/objects/{object_id}/tiles/"))
        bits = _parameter(spec, path, "bits")
        assert bits["enum"] == [8, 16]
        assert "minimum" not in bits and "maximum" not in bits


class TestSeed:
    def _bound(self, spec: dict[str, Any]) -> dict[str, Any]:
        seed = _schemas(spec)["SimulateRequest"]["properties"]["seed"]
        return next(branch for branch in seed["anyOf"] if branch.get("type") == "integer")

    def test_the_bound_is_an_integer(self, spec: dict[str, Any]) -> None:
        bound = self._bound(spec)
        values = [bound[k] for k in ("maximum", "exclusiveMaximum") if k in bound]
        assert values and all(isinstance(v, int) for v in values), bound
        assert all(isinstance(v, int) for v in (bound["minimum"],))

    def test_spec_and_service_agree_at_the_bound(
        self, spec: dict[str, Any], client: TestClient, rig_id: str
    ) -> None:
        bound = self._bound(spec)

        def allowed(seed: int) -> bool:
            if "maximum" in bound:
                return seed <= bound["maximum"]
            return seed < bound["exclusiveMaximum"]

        request = {"model": "ward", "parameters": {"rho_d": 0.3, "rho_s": 0.2, "alpha": 0.2}}
        for seed in (INT64_MAX, INT64_MAX + 1, 9223372036854775999):
            response = client.post(
                f"/v1/rigs/{rig_id}/simulate",
                json={**request, "noise": {"relative": 0.01}, "seed": seed},
            )
            assert (response.status_code == 200) == allowed(seed), (seed, response.text)
        assert allowed(INT64_MAX)


class TestChannelSensitivity:
    def test_declares_exclusive_minimum_zero(self, spec: dict[str, Any]) -> None:
        field = _schemas(spec)["RigDefinition"]["properties"]["channel_sensitivity"]
        items = next(branch for branch in field["anyOf"] if branch.get("type") == "array")
        assert items["items"]["exclusiveMinimum"] == 0

    def test_zero_is_refused_and_a_tiny_positive_value_accepted(self, client: TestClient) -> None:
        refused = client.post("/v1/rigs", json=small_rig(channel_sensitivity=[0.0, 1.0, 1.0]))
        assert_problem(refused, 422, "channel_sensitivity")
        accepted = client.post("/v1/rigs", json=small_rig(channel_sensitivity=[1e-9, 1.0, 1.0]))
        assert accepted.status_code == 201, accepted.text


class TestBooleansAreNotNumbers:
    """``false`` where the document says ``type: number`` is a 422 (lax pydantic read it as 0)."""

    def test_a_boolean_camera_angle_is_refused(self, client: TestClient) -> None:
        assert_problem(client.post("/v1/rigs", json=small_rig(view_deg=False)), 422, "view_deg")

    def test_a_boolean_inside_a_list_is_refused(self, client: TestClient) -> None:
        rig = small_rig()
        rig["illuminations"][0] = {"measured": [True] + [0.0] * 8}  # 9 angles: 0 to 80 by 10
        assert_problem(client.post("/v1/rigs", json=rig), 422, "illuminations")

    def test_integers_are_still_numbers(self, client: TestClient) -> None:
        assert client.post("/v1/rigs", json=small_rig(view_deg=45)).status_code in (200, 201)

    def test_a_boolean_among_pixel_values_is_refused(
        self, client: TestClient, wiener_id: str
    ) -> None:
        # the pixels' own reader: NumPy reads [true, 1.5] as [1.0, 1.5]
        url = f"/v1/estimators/{wiener_id}/estimate"
        m = len(SMALL_RIG["illuminations"])
        pixels = [[0.5] * m, [True] + [0.5] * (m - 1)]
        assert_problem(client.post(url, json={"pixels": pixels}), 422, "boolean")
        assert client.post(url, json={"pixels": [[1] + [0.5] * (m - 1)]}).status_code == 200


class TestCreateObjectImages:
    def test_images_are_required_and_not_empty(self, spec: dict[str, Any]) -> None:
        body = spec["paths"]["/v1/objects"]["post"]["requestBody"]
        form = body["content"]["multipart/form-data"]["schema"]
        assert "images" in form["required"]
        assert form["properties"]["images"]["minItems"] == 1

    def test_a_form_without_images_is_refused(self, client: TestClient, wiener_id: str) -> None:
        response = client.post(
            "/v1/objects",
            data={"estimator_id": wiener_id},
            files={"dark": ("dark.npy", b"\x93NUMPY", "application/x-npy")},
        )
        assert 400 <= response.status_code < 500, response.text


class TestKindedUnions:
    @pytest.mark.parametrize("union", ["Illumination", "SampleSet"])
    def test_every_member_requires_the_discriminator(
        self, spec: dict[str, Any], union: str
    ) -> None:
        schemas = _schemas(spec)
        discriminator = schemas[union]["discriminator"]
        name = discriminator["propertyName"]
        for kind, ref in discriminator["mapping"].items():
            member = schemas[ref.rsplit("/", 1)[-1]]
            assert name in member["required"], ref
            assert member["properties"][name]["const"] == kind

    def test_requests_without_kind_are_still_accepted(self, client: TestClient) -> None:
        # tolerant parsing: the members say which variant (as before the discriminator)
        assert all("kind" not in light for light in SMALL_RIG["illuminations"])
        response = client.post("/v1/rigs", json=SMALL_RIG)
        assert response.status_code in (200, 201), response.text

    def test_the_priors_answer_names_each_sample_sets_kind(self, client: TestClient) -> None:
        priors = client.get("/v1/priors").json()["items"]
        kinds = {c["samples"]["kind"] for prior in priors for c in prior["components"]}
        assert kinds and kinds <= {"brdfs", "grid", "random", "lobes", "prior"}


class TestRedoclyLint:
    def test_recommended_rules_pass(self) -> None:
        node = shutil.which("node")
        if node is None:
            pytest.skip("node is not installed: the Redocly lint of openapi.json needs Node.js")
        if not REDOCLY.exists():
            pytest.skip("@redocly/cli is not installed: run scripts/setup-viewer (npm ci)")
        run = subprocess.run(
            [node, str(REDOCLY), "lint", str(SPEC_PATH), "--format=stylish"],
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
            cwd=ROOT,
        )
        output = run.stdout + run.stderr
        assert run.returncode == 0, output
        assert "warning" not in run.stdout.lower(), output
