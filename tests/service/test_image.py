"""The production image, built with buildah and run (``scripts/test-image``), marked slow.

The script makes a stand-in for the ``python:3.11-slim`` base from Debian packages (cached
under /var/tmp between runs), builds the Dockerfile on it, runs the image and checks
readiness, a registration, an estimator and an estimate, that the server runs as the
unprivileged user, and that the data survive a restart on the same volume. It exits with
77 only where buildah cannot be installed: then this test is skipped, loudly.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: From nothing the base and the dependency layer take minutes; cached, well under one.
BUILD_TIMEOUT_S = 1800


@pytest.mark.slow
@pytest.mark.timeout(BUILD_TIMEOUT_S + 60)
def test_the_image_builds_runs_and_keeps_its_data() -> None:
    result = subprocess.run(
        [str(ROOT / "scripts" / "test-image")],
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
        check=False,
    )
    if result.returncode == 77:
        message = f"THE IMAGE WAS NOT BUILT, test SKIPPED: {result.stderr.strip()[-500:]}"
        print(f"\n!!! {message}", file=sys.stderr)
        pytest.skip(message)
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-6000:]}"
    assert "test-image: passed" in result.stderr
