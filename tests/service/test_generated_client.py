"""A client generated from the committed spec works: the integrator's path of issue 13.

openapi-python-client (a test dependency) generates a client from `openapi/openapi.json`
with the shipped `openapi/openapi-python-client.yaml` into a temporary folder; any warning
it prints (a dropped body, response or endpoint) fails the test. The README quickstart then
runs through that generated client against the application, over the generated models:
register the patent's rig, train a Wiener estimator, simulate the test patterns, estimate
them as JSON and as .npy, and read a 422 back as a typed `Problem` with its detail. The
application is the real server process (`harness.process.ServerProcess`) with an API key,
reached over loopback HTTP as an integrator reaches it.
"""

from __future__ import annotations

import importlib
import io
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from harness.process import ServerProcess, patent_rig, ward_training_grid
from service.openapi import SPEC_PATH

CONFIG_PATH = SPEC_PATH.parent / "openapi-python-client.yaml"
PACKAGE = "brdf_api_client"
API_KEY = "generated-client-test-key"
#: The patent's Table 6 RMSE of Wiener estimation; the quickstart's setup does better.
PATENT_WIENER_RMSE = 0.179
#: float64 round-off of the same product computed twice (JSON text round trip included).
ROUND_TRIP_RTOL = 1e-12

#: The quickstart's test patterns (README step 3): 4 x 5 x 6 = 120 Ward surfaces.
TEST_PATTERNS = {
    "rho_d": [0.1, 0.3, 0.5, 0.7],
    "rho_s": [0.1, 0.3, 0.5, 0.7, 0.9],
    "alpha": [0.10, 0.15, 0.20, 0.25, 0.30, 0.35],
}


def _generate(output: Path) -> str:
    """Run the generator as an integrator would; return everything it printed."""
    # the generator's post hooks run ruff (a test dependency): find it beside this Python
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "openapi_python_client",
            "generate",
            "--path",
            str(SPEC_PATH),
            "--config",
            str(CONFIG_PATH),
            "--meta",
            "none",
            "--output-path",
            str(output),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    printed = completed.stdout + completed.stderr
    assert completed.returncode == 0, printed
    return printed


def _kinded(rig: dict[str, Any]) -> dict[str, Any]:
    """The rig with each illumination's ``kind``, which the document requires of a client.

    The service also takes an illumination without it (its one member says the same); a
    client generated from the document follows the discriminator and so needs it.
    """
    illuminations = [{"kind": next(iter(light)), **light} for light in rig["illuminations"]]
    return {**rig, "illuminations": illuminations}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ModuleType]:
    """The generated package, imported from a temporary folder."""
    root = tmp_path_factory.mktemp("generated")
    printed = _generate(root / PACKAGE)
    unexpected = [
        line for line in printed.splitlines() if line.strip() and not line.startswith("Generating")
    ]
    assert unexpected == [], "openapi-python-client printed warnings:\n" + printed
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(root))
        for name in [name for name in sys.modules if name.split(".")[0] == PACKAGE]:
            del sys.modules[name]


def _module(name: str) -> Any:
    return importlib.import_module(f"{PACKAGE}.{name}")


@pytest.fixture(scope="module")
def server_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The real server with an API key configured (writes need it, reads do not)."""
    data_dir = tmp_path_factory.mktemp("generated-data")
    with ServerProcess(data_dir, env={"BRDF_API_KEYS": API_KEY}) as server:
        yield server.url


@pytest.fixture(scope="module")
def writer(api: ModuleType, server_url: str) -> Iterator[Any]:
    """A generated AuthenticatedClient (bearer key)."""
    with api.AuthenticatedClient(base_url=server_url, token=API_KEY, timeout=60.0) as client:
        yield client


@pytest.fixture(scope="module")
def reader(api: ModuleType, server_url: str) -> Iterator[Any]:
    """A generated Client without a key (reads and estimation need none by default)."""
    with api.Client(base_url=server_url, timeout=60.0) as client:
        yield client


@pytest.fixture(scope="module")
def quickstart(api: ModuleType, writer: Any) -> dict[str, Any]:
    """README steps 1 and 2 through the generated client: the rig and the estimator."""
    models = _module("models")
    register_rig = _module("api.rigs.register_rig")
    train_estimator = _module("api.estimators.train_estimator")
    rig_response = register_rig.sync_detailed(
        client=writer, body=models.RigDefinition.from_dict(_kinded(patent_rig()))
    )
    assert rig_response.status_code in (200, 201)
    rig = rig_response.parsed
    assert isinstance(rig, models.RigOut)
    request = models.TrainRequest.from_dict(
        {
            "method": "wiener",
            "noise": {"relative": 0.02},
            "samples": {"kind": "grid", "model": "ward", "parameters": ward_training_grid()},
        }
    )
    estimator_response = train_estimator.sync_detailed(rig.id, client=writer, body=request)
    estimator = estimator_response.parsed
    assert isinstance(estimator, models.EstimatorOut), estimator_response.content
    return {
        "rig": rig,
        "rig_location": rig_response.headers["location"],
        "estimator": estimator,
        "estimator_location": estimator_response.headers["location"],
    }


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _load(answer: Any) -> np.ndarray:
    """An .npy answer: the generated `File` of a binary response, or raw bytes."""
    content = answer if isinstance(answer, bytes) else answer.payload.read()
    return np.load(io.BytesIO(content), allow_pickle=False)


class TestGeneration:
    def test_every_operation_is_generated(self, api: ModuleType) -> None:
        import json

        spec = json.loads(SPEC_PATH.read_text(encoding="utf-8"))
        generated = {
            path.stem
            for path in Path(api.__file__).parent.joinpath("api").rglob("*.py")
            if path.stem != "__init__"
        }
        expected = {
            _snake(operation["operationId"])
            for item in spec["paths"].values()
            for operation in item.values()
        }
        assert expected - generated == set()

    def test_binary_answers_are_files(self, api: ModuleType) -> None:
        for name in ("rigs.get_system_matrix_npy", "estimators.estimate_npy"):
            source = Path(_module(f"api.{name}").__file__).read_text(encoding="utf-8")
            assert "File(payload=BytesIO(response.content))" in source


def _snake(operation_id: str) -> str:
    return "".join("_" + c.lower() if c.isupper() else c for c in operation_id).lstrip("_")


class TestQuickstart:
    def test_rig_and_estimator_are_typed(self, api: ModuleType, quickstart: dict) -> None:
        rig, estimator = quickstart["rig"], quickstart["estimator"]
        assert (rig.m, rig.n) == (7, 90)
        assert quickstart["rig_location"] == f"/v1/rigs/{rig.id}"
        assert quickstart["estimator_location"] == f"/v1/estimators/{estimator.id}"
        assert estimator.rig_id == rig.id
        assert 0.0 < estimator.predicted_error.predicted_rmse < 1.0

    def test_json_and_npy_estimates(self, api: ModuleType, reader: Any, quickstart: dict) -> None:
        models = _module("models")
        types = _module("types")
        rig, estimator = quickstart["rig"], quickstart["estimator"]
        simulated = _module("api.rigs.simulate").sync(
            rig.id,
            client=reader,
            body=models.SimulateRequest.from_dict(
                {
                    "model": "ward",
                    "exact": True,
                    "noise": {"relative": 0.02},
                    "seed": 1,
                    "parameters": TEST_PATTERNS,
                }
            ),
        )
        assert isinstance(simulated, models.SimulateOut)
        pixels = np.asarray(simulated.pixels)
        truth = np.asarray(simulated.brdf)
        assert pixels.shape == (120, 7)

        estimated = _module("api.estimators.estimate").sync(
            estimator.id, client=reader, body=models.EstimateRequest(pixels=pixels.tolist())
        )
        assert isinstance(estimated, models.EstimateOut)
        brdf = np.asarray(estimated.brdf)
        assert brdf.shape == (120, 90)
        rmse = float(np.sqrt(np.mean((brdf - truth) ** 2)))
        assert rmse < PATENT_WIENER_RMSE

        W = _load(
            _module("api.estimators.get_estimator_matrix_npy").sync(estimator.id, client=reader)
        )
        assert_allclose(brdf, pixels @ W.T, rtol=ROUND_TRIP_RTOL, atol=1e-12)

        answer = _module("api.estimators.estimate_npy").sync(
            estimator.id,
            client=reader,
            body=types.File(
                payload=io.BytesIO(_npy(pixels.astype(np.float32))), mime_type="application/x-npy"
            ),
        )
        brdf32 = _load(answer)
        assert brdf32.dtype == np.float32
        assert_allclose(brdf32, brdf, rtol=1e-4, atol=1e-5)

    def test_npy_training_takes_the_method_enum(
        self, api: ModuleType, writer: Any, quickstart: dict
    ) -> None:
        models = _module("models")
        types = _module("types")
        rig = quickstart["rig"]
        H = _load(_module("api.rigs.get_system_matrix_npy").sync(rig.id, client=writer))
        samples = np.linspace(0.05, 0.95, 12 * rig.n).reshape(12, rig.n)
        trained = _module("api.estimators.train_estimator_npy").sync(
            rig.id,
            client=writer,
            body=types.File(payload=io.BytesIO(_npy(samples)), mime_type="application/x-npy"),
            method=models.LinearMethod.PSEUDO_INVERSE,
        )
        assert isinstance(trained, models.EstimatorOut)
        assert trained.method == "pseudo_inverse"
        W = _load(
            _module("api.estimators.get_estimator_matrix_npy").sync(trained.id, client=writer)
        )
        assert_allclose(W, np.linalg.pinv(H), rtol=1e-8, atol=1e-10)

    def test_a_422_is_a_typed_problem(self, api: ModuleType, reader: Any, quickstart: dict) -> None:
        models = _module("models")
        problem = _module("api.estimators.estimate").sync(
            quickstart["estimator"].id,
            client=reader,
            body=models.EstimateRequest(pixels=[[1.0, 2.0, 3.0]]),
        )
        assert isinstance(problem, models.Problem)
        assert problem.status == 422
        assert "m = 7 values" in problem.detail
        assert problem.type_.endswith("/unprocessable")

    def test_a_validation_problem_lists_its_issues(self, api: ModuleType, writer: Any) -> None:
        models = _module("models")
        rig = patent_rig()
        rig["illuminations"][0]["source_array"]["distance_cm"] = -1.0
        problem = _module("api.rigs.register_rig").sync(
            client=writer, body=models.RigDefinition.from_dict(_kinded(rig))
        )
        assert isinstance(problem, models.Problem)
        assert problem.status == 422
        assert problem.errors and isinstance(problem.errors[0], models.ValidationIssue)
        assert "distance_cm" in problem.errors[0].loc

    def test_a_write_without_the_key_is_a_401_problem(self, api: ModuleType, reader: Any) -> None:
        models = _module("models")
        response = _module("api.rigs.register_rig").sync_detailed(
            client=reader, body=models.RigDefinition.from_dict(_kinded(patent_rig()))
        )
        assert response.status_code == 401
        assert isinstance(response.parsed, models.Problem)
        assert response.headers["www-authenticate"].startswith("Bearer")

    def test_if_none_match_gives_304(self, api: ModuleType, reader: Any, quickstart: dict) -> None:
        get_matrix = _module("api.rigs.get_system_matrix_npy")
        rig = quickstart["rig"]
        first = get_matrix.sync_detailed(rig.id, client=reader)
        assert first.status_code == 200
        again = get_matrix.sync_detailed(rig.id, client=reader, if_none_match=first.headers["etag"])
        assert again.status_code == 304
        assert again.content == b""
        H = _load(first.content)
        H_json = _module("api.rigs.get_system_matrix").sync(rig.id, client=reader).h
        assert_array_equal(H, np.asarray(H_json))


class TestRelight:
    def test_targets_are_the_illumination_models(
        self, api: ModuleType, reader: Any, quickstart: dict
    ) -> None:
        """relight's targets are filled with the generated illumination models."""
        models = _module("models")
        types = _module("types")
        estimator = quickstart["estimator"]
        stack = np.random.default_rng(3).uniform(0.1, 1.0, (7, 4, 5)).astype(np.float32)
        targets = [
            models.DistantIllumination(distant=models.DistantSpec(theta_deg=30.0)),
            models.SourceArrayIllumination(
                source_array=models.SourceArraySpec(centre_deg=20.0, distance_cm=10.0)
            ),
        ]
        body = models.RelightImagesFilesBody(
            images=[types.File(payload=io.BytesIO(_npy(stack)), file_name="stack.npy")],
            targets=targets,
            format_=models.RelightImagesFilesBodyFormat.NPY,
        )
        answer = _module("api.images.relight_images").sync(estimator.id, client=reader, body=body)
        assert not isinstance(answer, models.Problem), answer
        relit = _load(answer)
        assert relit.shape == (2, 4, 5)
        assert np.all(np.isfinite(relit))
