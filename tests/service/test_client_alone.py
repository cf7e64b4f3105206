"""The client installs and runs alone, without the server's stack (issue 9 section 4).

The distribution ``brdf-client`` (``client/pyproject.toml``) declares httpx, NumPy and
tenacity (its retries), and a fresh interpreter that cannot import the server's
dependencies (FastAPI, Starlette, pydantic, SciPy, orjson, tqdm, structlog, ...) nor the
``service`` and ``models`` packages imports every client module and does its wire work
(JSON and ``.npy``) with the standard library.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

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
