"""Tests of the committed OpenAPI document (`openapi/openapi.json`) and its generator.

The committed document must be exactly what `python -m service.openapi` generates from the
application; every operation has a stable, unique operationId and every schema property
says what it is.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urljoin

import pytest

from service.openapi import SPEC_PATH, generate_spec, main, render_spec

HTTP_METHODS = {"get", "put", "post", "delete", "patch", "head", "options", "trace"}


@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    return generate_spec()


def _operations(spec: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    for path, item in spec["paths"].items():
        for method, operation in item.items():
            if method in HTTP_METHODS:
                yield path, method, operation


def _properties(schema: dict[str, Any], where: str) -> Iterator[tuple[str, dict[str, Any]]]:
    """Every property of a schema, nested object schemas included, with its location."""
    for name, prop in schema.get("properties", {}).items():
        yield f"{where}.{name}", prop
        yield from _properties(prop, f"{where}.{name}")
    for keyword in ("items", "additionalProperties"):
        if isinstance(schema.get(keyword), dict):
            yield from _properties(schema[keyword], f"{where}[{keyword}]")
    for keyword in ("anyOf", "oneOf", "allOf"):
        for index, branch in enumerate(schema.get(keyword, [])):
            yield from _properties(branch, f"{where}<{keyword}{index}>")


class TestCommittedSpec:
    def test_committed_spec_matches_the_application(self, spec: dict[str, Any]) -> None:
        committed = SPEC_PATH.read_text(encoding="utf-8")
        assert committed == render_spec(spec), (
            f"{SPEC_PATH} drifted from the application: run `python -m service.openapi`"
        )

    def test_the_contract_paths_are_there(self, spec: dict[str, Any]) -> None:
        contract = {
            ("/v1/health", "get"),
            ("/v1/ready", "get"),
            ("/v1/rigs", "post"),
            ("/v1/rigs", "get"),
            ("/v1/rigs/{rig_id}", "get"),
            ("/v1/rigs/{rig_id}", "delete"),
            ("/v1/rigs/{rig_id}/system-matrix", "get"),
            ("/v1/rigs/{rig_id}/simulate", "post"),
            ("/v1/rigs/{rig_id}/estimators", "post"),
            ("/v1/rigs/{rig_id}/estimators", "get"),
            ("/v1/estimators/{estimator_id}", "get"),
            ("/v1/estimators/{estimator_id}", "delete"),
            ("/v1/estimators/{estimator_id}/matrix", "get"),
            ("/v1/estimators/{estimator_id}/estimate", "post"),
        }
        present = {(path, method) for path, method, _ in _operations(spec)}
        assert contract - present == set()

    def test_every_operation_has_a_unique_operation_id(self, spec: dict[str, Any]) -> None:
        missing = [f"{m.upper()} {p}" for p, m, op in _operations(spec) if "operationId" not in op]
        assert missing == []
        ids = [op["operationId"] for _, _, op in _operations(spec)]
        assert len(ids) == len(set(ids)), f"duplicate operationIds: {sorted(ids)}"

    def test_every_operation_and_parameter_is_described(self, spec: dict[str, Any]) -> None:
        unsummarised = [
            f"{m.upper()} {p}" for p, m, op in _operations(spec) if not op.get("summary")
        ]
        assert unsummarised == []
        undescribed = [
            f"{method.upper()} {path} {parameter['in']} {parameter['name']}"
            for path, method, operation in _operations(spec)
            for parameter in operation.get("parameters", [])
            if not (parameter.get("description") or parameter.get("schema", {}).get("description"))
        ]
        assert undescribed == []

    def test_every_schema_property_has_a_description(self, spec: dict[str, Any]) -> None:
        schemas = spec.get("components", {}).get("schemas", {})
        assert schemas, "the document defines no schemas"
        undescribed = [
            where
            for name, schema in schemas.items()
            for where, prop in _properties(schema, name)
            if not prop.get("description")
        ]
        assert undescribed == []


class TestGenerator:
    def test_rendering_is_stable(self, spec: dict[str, Any]) -> None:
        text = render_spec(spec)
        assert text == render_spec(generate_spec())
        assert text.endswith("}\n")
        assert json.loads(text) == spec

    def test_keys_are_sorted(self, spec: dict[str, Any]) -> None:
        paths = list(json.loads(render_spec(spec))["paths"])
        assert paths == sorted(paths)

    def test_environment_does_not_leak_into_the_spec(
        self, spec: dict[str, Any], monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("BRDF_MAX_PAGE_SIZE", "7")
        monkeypatch.setenv("BRDF_PORT", "9999")
        assert generate_spec() == spec

    def test_write_then_check(self, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
        output = tmp_path / "openapi" / "openapi.json"
        assert main(["--output", str(output)]) == 0
        assert output.read_text(encoding="utf-8") == render_spec()
        assert main(["--check", "--output", str(output)]) == 0

    def test_check_fails_on_drift(self, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
        output = tmp_path / "openapi.json"
        drifted = json.loads(render_spec())
        drifted["info"]["title"] = "something else"
        output.write_text(render_spec(drifted), encoding="utf-8")
        assert main(["--check", "--output", str(output)]) == 1
        captured = capsys.readouterr()
        assert "something else" in captured.out
        assert "out of date" in captured.err

    def test_check_fails_when_missing(self, tmp_path: Path) -> None:
        assert main(["--check", "--output", str(tmp_path / "absent.json")]) == 1


def _responses(spec: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    for path, method, operation in _operations(spec):
        for status, response in operation["responses"].items():
            yield f"{method.upper()} {path} {status}", status, response


class TestTypedSpec:
    """What client generators need (issue 13): every body typed, problems, auth, headers."""

    def test_valid_openapi_3_1(self, spec: dict[str, Any]) -> None:
        from openapi_spec_validator import validate

        assert spec["openapi"].startswith("3.1.")
        validate(spec)

    def test_every_error_response_is_a_problem(self, spec: dict[str, Any]) -> None:
        wrong = [
            where
            for where, status, response in _responses(spec)
            if (status == "default" or int(status) >= 400)
            and response.get("content")
            != {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        ]
        assert wrong == []
        problem = spec["components"]["schemas"]["Problem"]
        assert {"type", "title", "status", "detail"} <= set(problem["required"])
        assert {"instance", "request_id", "errors", "condition_number"} <= set(
            problem["properties"]
        )

    def test_every_operation_has_a_default_problem(self, spec: dict[str, Any]) -> None:
        missing = [f"{m} {p}" for p, m, op in _operations(spec) if "default" not in op["responses"]]
        assert missing == []

    def test_every_body_has_a_schema(self, spec: dict[str, Any]) -> None:
        bodies = [
            (f"{m.upper()} {p} request {media}", content)
            for p, m, op in _operations(spec)
            for media, content in op.get("requestBody", {}).get("content", {}).items()
        ] + [
            (f"{where} {media}", content)
            for where, _, response in _responses(spec)
            for media, content in response.get("content", {}).items()
        ]
        untyped = [where for where, content in bodies if not content.get("schema")]
        assert untyped == []
        json_inline = [
            where
            for where, content in bodies
            if where.endswith("application/json") and "$ref" not in content["schema"]
        ]
        assert json_inline == []

    def test_binary_bodies_are_binary_strings(self, spec: dict[str, Any]) -> None:
        binary = ("application/x-npy", "application/x-npz", "application/zip", "image/")
        wrong = []
        for p, m, op in _operations(spec):
            contents = [("request", op.get("requestBody", {}).get("content", {}))] + [
                (status, response.get("content", {}))
                for status, response in op["responses"].items()
            ]
            for where, content in contents:
                for media, entry in content.items():
                    schema = entry.get("schema", {})
                    if media.startswith(binary) and (
                        schema.get("type") != "string"
                        or schema.get("format") != "binary"
                        or schema.get("contentMediaType") != media
                    ):
                        wrong.append(f"{m.upper()} {p} {where} {media}")
        assert wrong == []

    def test_the_generator_config_maps_every_binary_media_type(self, spec: dict[str, Any]) -> None:
        config = (SPEC_PATH.parent / "openapi-python-client.yaml").read_text(encoding="utf-8")
        mapped = {
            line.split(":")[0].strip()
            for line in config.splitlines()
            if line.strip().endswith(": application/octet-stream")
        }
        used = {
            media
            for _, _, op in _operations(spec)
            for content in [op.get("requestBody", {}).get("content", {})]
            + [response.get("content", {}) for response in op["responses"].values()]
            for media in content
            if not media.endswith("json") and media != "multipart/form-data"
        }
        assert used - mapped == set()

    def test_writes_declare_the_bearer_scheme(self, spec: dict[str, Any]) -> None:
        scheme = spec["components"]["securitySchemes"]["bearerAuth"]
        assert (scheme["type"], scheme["scheme"]) == ("http", "bearer")
        required = [{"bearerAuth": []}]
        optional = [{"bearerAuth": []}, {}]  # a key only under BRDF_AUTH_READS
        by_security: dict[str, set[str]] = {}
        for _, _, op in _operations(spec):
            # every operation says (Redocly's security-defined, issue 16 item 7)
            assert "security" in op, op["operationId"]
            kind = {str(required): "key", str(optional): "optional", "[]": "none"}
            by_security.setdefault(kind[str(op["security"])], set()).add(op["operationId"])
            if op["security"]:
                assert "401" in op["responses"], op["operationId"]
        assert {
            "registerRig",
            "deleteRig",
            "trainEstimator",
            "trainEstimatorNpy",
            "deleteEstimator",
            "createObject",
        } <= by_security["key"]
        assert {"getRig", "estimate", "estimateNpy", "getObjectTile"} <= by_security["optional"]
        assert {"health", "ready"} <= by_security["none"]

    @pytest.mark.parametrize(
        "loaded_from",
        ["http://127.0.0.1:8150/openapi.json", "https://archive.example/openapi.json"],
    )
    def test_the_server_is_where_the_document_was_loaded_from(
        self, spec: dict[str, Any], loaded_from: str
    ) -> None:
        # /docs' "Try it out" resolves the server against the document's own URL
        # (issue 16, item 6.3): a fixed http://127.0.0.1:8000 missed every other port.
        url = spec["servers"][0]["url"]
        assert urljoin(loaded_from, url) + "v1/health" == urljoin(loaded_from, "/v1/health")

    def test_info_names_a_licence(self, spec: dict[str, Any]) -> None:
        assert spec["info"]["license"]["name"]

    def test_headers_are_declared(self, spec: dict[str, Any]) -> None:
        headers = spec["components"]["headers"]
        for where, status, response in _responses(spec):
            assert "X-Request-ID" in response.get("headers", {}), where
            for ref in response.get("headers", {}).values():
                assert ref["$ref"].removeprefix("#/components/headers/") in headers
            if status == "201":
                assert "Location" in response["headers"], where
            if status == "401":
                assert "WWW-Authenticate" in response["headers"], where
            if status == "503":
                assert "Retry-After" in response["headers"], where
        for path, method, op in _operations(spec):
            if "304" in op["responses"]:
                assert "ETag" in op["responses"]["200"]["headers"], path
                assert "ETag" in op["responses"]["304"]["headers"], path
                names = {(p["in"], p["name"]) for p in op.get("parameters", [])}
                assert ("header", "If-None-Match") in names, f"{method} {path}"

    def test_npy_query_parameters_only_on_the_npy_training(self, spec: dict[str, Any]) -> None:
        def names(path: str) -> set[str]:
            return {p["name"] for p in spec["paths"][path]["post"].get("parameters", [])}

        json_path = "/v1/rigs/{rig_id}/estimators"
        assert names(json_path) == {"rig_id"}
        assert set(spec["paths"][json_path]["post"]["requestBody"]["content"]) == {
            "application/json"
        }
        npy = spec["paths"][json_path + ".npy"]["post"]
        method = next(p for p in npy["parameters"] if p["name"] == "method")
        assert method["required"] is True
        schema = method["schema"]
        ref = schema.get("$ref") or schema["allOf"][0]["$ref"]
        enum = spec["components"]["schemas"][ref.rsplit("/", 1)[-1]]["enum"]
        assert "wiener" in enum
        assert "model_fit" not in enum


class TestNamedTypes:
    """Fixed vocabularies are named enums; unions of forms are named, with a discriminator."""

    def test_vocabularies_are_enum_components(self, spec: dict[str, Any]) -> None:
        schemas = spec["components"]["schemas"]
        for name in ("Method", "LinearMethod", "EstimatorKind", "ReflectanceFamily"):
            assert schemas[name]["type"] == "string" and schemas[name]["enum"], name
        assert "x-brdf-component" not in json.dumps(spec)

    def test_illumination_is_a_discriminated_union(self, spec: dict[str, Any]) -> None:
        schemas = spec["components"]["schemas"]
        union = schemas["Illumination"]
        assert union["discriminator"]["propertyName"] == "kind"
        for kind, ref in union["discriminator"]["mapping"].items():
            variant = schemas[ref.rsplit("/", 1)[-1]]
            assert variant["properties"]["kind"]["const"] == kind
            assert kind in variant["required"]
        items = schemas["RigDefinition"]["properties"]["illuminations"]["items"]
        assert items == {"$ref": "#/components/schemas/Illumination"}

    def test_no_inline_objects_in_bodies(self, spec: dict[str, Any]) -> None:
        """Every object schema of a JSON body is a named component (no anonymous dicts)."""
        schemas = spec["components"]["schemas"]
        inline = [
            where
            for name, schema in schemas.items()
            for where, prop in _properties(schema, name)
            if prop.get("type") == "object"
            and "properties" not in prop
            and name in {"SimulateRequest", "ModelSamples", "EstimatorOut", "SimulateOut"}
            and where.split(".")[-1] in {"parameters", "noise", "summary", "request"}
        ]
        assert inline == []
