"""The compiled kernels where numba has nowhere to keep its cache (the container's case).

A clone of the kernels' modules on a read-only bind mount (a private mount namespace:
``unshare -m``, root only; skipped where it is not allowed), with no home and no
``NUMBA_CACHE_DIR``: ``njit(cache=True)`` alone refuses there when the module is imported;
`models._jit.cached_njit` compiles without the cache and the kernels answer.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from models._jit import cached_njit

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import numpy as np
from models.pixel_solve import cholesky_solve
import models.reflectance.lobes, models.light_normals
A = np.array([[[4.0, 1.0], [1.0, 3.0]]])
y, failed = cholesky_solve(A, np.array([[[1.0], [2.0]]]))
print(y[0, :, 0].round(6).tolist())
"""

PLAIN = """
import numba
@numba.njit(cache=True)
def twice(x):
    return 2 * x
"""


def test_the_decorator_compiles() -> None:
    @cached_njit(nogil=True)
    def add(a: float, b: float) -> float:
        return a + b

    assert add(1.5, 2.0) == 3.5


def _read_only_run(tree: Path, code: str) -> subprocess.CompletedProcess[str]:
    env = {key: value for key, value in os.environ.items() if not key.startswith("NUMBA_")} | {
        "HOME": "/proc/nonexistent",
        "XDG_CACHE_HOME": "/proc/nonexistent",
        "PYTHONPATH": "",
    }
    script = (
        f"mount --bind {tree} {tree} && mount -o remount,bind,ro {tree} && "
        f'cd {tree} && exec {sys.executable} -c "$PROBE"'
    )
    return subprocess.run(
        ["unshare", "-m", "sh", "-c", script],
        env=env | {"PROBE": code},
        capture_output=True,
        text=True,
        timeout=240,
    )


def test_kernels_work_where_no_cache_can_be_written(tmp_path: Path) -> None:
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) for a read-only mount")
    check = subprocess.run(["unshare", "-m", "true"], capture_output=True, text=True, timeout=30)
    if check.returncode != 0:
        pytest.skip(f"no private mount namespace here: {check.stderr.strip()}")
    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "models", tree / "models", ignore=shutil.ignore_patterns("__pycache__"))
    (tree / "plain.py").write_text(PLAIN)

    plain = _read_only_run(tree, "import plain")
    assert plain.returncode != 0 and "no locator available" in plain.stderr, plain.stderr

    probe = _read_only_run(tree, PROBE)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.strip() == str([round(v, 6) for v in (1 / 11, 7 / 11)])
    assert not any(tree.rglob("*.nbi"))
