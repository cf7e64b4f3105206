"""The client installs and runs alone, without the server's stack (issue 9 section 4).

The distribution ``brdf-client`` (``client/pyproject.toml``) declares httpx, NumPy and
tenacity (its retries), and a fresh interpreter that cannot import the server's
dependencies (FastAPI, Starlette, pydantic, SciPy, orjson, tqdm, structlog, ...) nor the
``service`` and ``models`` packages imports every client module and does its wire work
(JSON and ``.npy``) with the standard library.

The README's client example runs from ``pip install ./client`` alone (issue 16 section 6.4):
the distribution is installed into a folder of its own and run by an interpreter that sees
only that folder and the third-party packages (no ``.pth`` hook, so neither the ``service``
nor the ``models`` package of this tree), against a real server process.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import tomllib
from pathlib import Path

import pytest

from harness.process import ServerProcess, patent_rig, ward_training_grid

ROOT = Path(__file__).resolve().parents[2]
CLIENT = Path(__file__).resolve().parents[2] / "client"

#: Top-level modules an ingest machine does not have.
BLOCKED = (
    "fastapi",
    "starlette",
    "pydantic",
    "pydantic_settings",
    "uvicorn",
    "scipy",
    "orjson",
    "tqdm",
    "tifffile",
    "imagecodecs",
    "multipart",
    "prometheus_client",
    "structlog",
    "service",
    "models",
)

_SCRIPT = textwrap.dedent(
    """
    import importlib.abc, sys

    BLOCKED = set(sys.argv[1].split(","))

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"blocked: {name}", name=name)
            return None

    sys.meta_path.insert(0, Block())
    sys.path.insert(0, sys.argv[2])

    import numpy as np
    import brdf_client
    from brdf_client import client, ingest, transfer, wire

    assert wire.orjson is None
    body = wire.dumps_json({"pixels": np.arange(6.0).reshape(2, 3)[:, ::2], "n": np.int64(2)})
    assert wire.loads_json(body) == {"pixels": [[0.0, 2.0], [3.0, 5.0]], "n": 2}, body
    array = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert (wire.decode_npy(wire.encode_npy(array)) == array).all()
    brdf_client.BRDFClient("http://127.0.0.1:9", retries=0).close()
    assert ingest.output_name("e" * 64, "tiff") == "brdf-" + "e" * 12 + ".tif"
    loaded = sorted(m.split(".")[0] for m in sys.modules)
    leaked = sorted(BLOCKED.intersection(loaded))
    assert not leaked, leaked
    print("ok")
    """
)


def test_the_client_distribution_declares_only_httpx_numpy_and_tenacity() -> None:
    project = tomllib.loads((CLIENT / "pyproject.toml").read_text())["project"]
    names = {re.match(r"[A-Za-z0-9._-]+", spec)[0].lower() for spec in project["dependencies"]}
    assert names == {"httpx", "numpy", "tenacity"}
    assert project["name"] == "brdf-client"


def test_the_client_imports_and_works_without_the_server_dependencies() -> None:
    result = subprocess.run(
        [sys.executable, "-I", "-c", _SCRIPT, ",".join(BLOCKED), str(CLIENT)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


#: Runs argv[3] (Python source) with only argv[2] (the installed client) and the
#: third-party packages (argv[4]) importable, the server's stack blocked as above.
_ALONE = textwrap.dedent(
    """
    import importlib.abc, sys

    BLOCKED = set(sys.argv[1].split(","))

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"blocked: {name}", name=name)
            return None

    sys.meta_path.insert(0, Block())
    sys.path[:0] = [sys.argv[2]]
    sys.path.append(sys.argv[4])  # without its .pth files: no editable service or models
    import brdf_client
    assert brdf_client.__file__.startswith(sys.argv[2]), brdf_client.__file__
    exec(compile(sys.argv[3], "README.md", "exec"))
    leaked = sorted(BLOCKED.intersection(m.split(".")[0] for m in sys.modules))
    assert not leaked, leaked
    """
)


def _readme_client_example() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Python client", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.fixture(scope="module")
def installed_client(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pip install ./client`` into a folder of its own (its dependencies are not needed:
    the interpreter that runs it sees this environment's third-party packages)."""
    target = tmp_path_factory.mktemp("client-alone")
    # from a copy: setuptools builds in the source folder (build/, *.egg-info)
    source = shutil.copytree(CLIENT, tmp_path_factory.mktemp("client-source") / "client")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "-t", str(target), str(source)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert (target / "brdf_client" / "client.py").is_file()
    assert not (target / "service").exists()
    return target


def _run_alone(installed: Path, source: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-I", "-S", "-c", _ALONE, ",".join(BLOCKED), str(installed)]
    return subprocess.run(
        [*command, source, sysconfig.get_paths()["purelib"]],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_the_readme_client_example_runs_with_the_client_alone(
    installed_client: Path, tmp_path: Path
) -> None:
    example = _readme_client_example()
    assert "service" not in re.findall(r"^(?:from|import) (\w+)", example, flags=re.M)
    archive = tmp_path / "archive"
    archive.mkdir()
    # and --dask, whose runner is the server's, is a usage error that says so
    dask = textwrap.dedent(
        f"""
        from brdf_client import ingest
        status = ingest.main([{str(archive)!r}, "--estimator", est.id, "--url", URL,
                              "--dask", "local:1", "--quiet"])
        print("dask", status)
        """
    )
    with ServerProcess(tmp_path / "data", ready_timeout_s=120.0) as server:
        source = example.replace("http://127.0.0.1:8000", server.url)
        source += "\nprint(json.dumps({'rig': patent_rig, 'grid': ward_grid}))\n"
        source += dask.replace("URL", repr(server.url))
        result = _run_alone(installed_client, "import json\n" + source)
    assert result.returncode == 0, result.stderr
    error_line, definitions, dask_status = result.stdout.strip().splitlines()
    assert error_line.startswith("422 pixel values must have m = 7 values")
    # the README's literal rig and grid are the quickstart's (the tests' and benchmarks')
    assert json.loads(definitions) == {"rig": patent_rig(), "grid": ward_training_grid()}
    assert dask_status == "dask 2"
    assert "--dask needs the server's distribution with its dask extra" in result.stderr
