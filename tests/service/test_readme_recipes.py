"""The README's image recipes, run as written (issue 16, items 6.1 and 6.5).

The README's "A realistic test stack" code is executed from the README itself (so the
test follows the text), then its relight recipe (``curl -F images=@stack.tif -F
dark=@dark.tif -F white=@white.tif -F 'targets=[...]' .../relight``) and its object
recipe go to the application with the quickstart's rig and Wiener estimator. The relit
PNG must be an image (not black), and auto exposure must keep the highlights in range:
at most `MAX_SATURATED` of the pixels at full scale, at every rig illumination and in
between, where a perfect diffuser's value mapped to full scale clipped 73-90 % of them
near the mirror angle.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Any

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient

from harness.process import patent_rig, ward_training_grid

README = Path(__file__).resolve().parents[2] / "README.md"
#: Auto exposure maps the 99.5th percentile to full scale: 0.5 % clip, plus rounding.
MAX_SATURATED = 0.01
#: A lit image uses the range: its brightest percent reaches at least this share of it.
MIN_HIGHLIGHT = 0.5
#: Source-array centres (degrees) the light is moved to, over the rig's range.
LIGHT_ANGLES = (15, 25, 30, 35, 40, 45, 50, 55, 65, 75)


def _readme_block(marker: str) -> str:
    """The README's fenced python block that contains ``marker``."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    (block,) = [b for b in blocks if marker in b]
    return block


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """stack.tif, dark.tif and white.tif written by the README's own code."""
    folder = tmp_path_factory.mktemp("readme")
    here = Path.cwd()
    os.chdir(folder)
    try:
        exec(compile(_readme_block('tifffile.imwrite("stack.tif"'), "README.md", "exec"), {})
    finally:
        os.chdir(here)
    return folder


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """(client, estimator id) of the quickstart's rig and Wiener estimator."""
    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data")))
    with TestClient(app) as client:
        rig = client.post("/v1/rigs", json=patent_rig()).json()["id"]
        request = {
            "method": "wiener",
            "noise": {"relative": 0.02},
            "samples": {"model": "ward", "parameters": ward_training_grid()},
        }
        response = client.post(f"/v1/rigs/{rig}/estimators", json=request)
        assert response.status_code == 201, response.text
        yield client, response.json()["id"]


def _files(stack: Path) -> list[tuple[str, tuple[str, bytes, str]]]:
    return [
        (part, (f"{name}.tif", (stack / f"{name}.tif").read_bytes(), "image/tiff"))
        for part, name in (("images", "stack"), ("dark", "dark"), ("white", "white"))
    ]


def _saturated(image: np.ndarray, full: int) -> float:
    return float(np.mean(image >= full))


class TestRelightRecipe:
    def _relight(self, quickstart: Any, stack: Path, **fields: str) -> np.ndarray:
        client, estimator = quickstart
        response = client.post(
            f"/v1/estimators/{estimator}/relight",
            files=_files(stack),
            data={"targets": '[{"distant": {"theta_deg": 30}}]', **fields},
        )
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "image/png"
        return np.asarray(imagecodecs.png_decode(response.content))

    def test_the_readme_command_gives_an_image_not_black(self, quickstart, stack) -> None:
        image = self._relight(quickstart, stack)  # no scale: as the README's curl
        assert image.dtype == np.uint16 and image.shape == (256, 384)
        assert np.percentile(image, 99) >= MIN_HIGHLIGHT * 65535, np.percentile(image, 99)
        assert _saturated(image, 65535) <= MAX_SATURATED

    def test_auto_is_the_default_and_accepted(self, quickstart, stack) -> None:
        default = self._relight(quickstart, stack)
        auto = self._relight(quickstart, stack, scale="auto")
        np.testing.assert_array_equal(auto, default)

    def test_a_number_still_multiplies(self, quickstart, stack) -> None:
        once = self._relight(quickstart, stack, scale="100000").astype(np.int64)
        twice = self._relight(quickstart, stack, scale="200000").astype(np.int64)
        both = (once > 100) & (twice < 65535)
        assert both.any()
        # rounding to integers: within one count of twice the value
        assert np.max(np.abs(twice[both] - 2 * once[both])) <= 1


class TestTileAutoExposure:
    @pytest.fixture(scope="class")
    def object_id(self, quickstart: Any, stack: Path) -> str:
        client, estimator = quickstart
        response = client.post("/v1/objects", files=_files(stack), data={"estimator_id": estimator})
        assert response.status_code in (200, 201), response.text
        return response.json()["id"]

    @pytest.mark.parametrize("centre_deg", LIGHT_ANGLES)
    def test_highlights_stay_in_range(self, quickstart, object_id, centre_deg) -> None:
        client, _ = quickstart
        # the README object is 384 x 256: level 9 is full resolution, tiles (0|1, 0)
        tiles = [
            client.get(
                f"/v1/objects/{object_id}/tiles/9/{col}/0.png",
                params={"centre_deg": centre_deg, "distance_cm": 10},
            )
            for col in (0, 1)
        ]
        assert all(t.status_code == 200 for t in tiles), [t.text for t in tiles]
        pixels = np.concatenate(
            [np.asarray(imagecodecs.png_decode(t.content)).reshape(-1) for t in tiles]
        )
        assert _saturated(pixels, 255) <= MAX_SATURATED, (centre_deg, _saturated(pixels, 255))
        assert np.percentile(pixels, 99) >= MIN_HIGHLIGHT * 255


class TestRtiRecipes:
    """The README's RTI export commands, run as written on the README's object, and the
    import of the PTM export it shows (201, then 200 for the same file)."""

    @pytest.fixture(scope="class")
    def object_id(self, quickstart: Any, stack: Path) -> str:
        client, estimator = quickstart
        response = client.post("/v1/objects", files=_files(stack), data={"estimator_id": estimator})
        assert response.status_code in (200, 201), response.text
        return response.json()["id"]

    def test_every_export_command_answers_its_zip(self, quickstart, object_id) -> None:
        client, _ = quickstart
        text = README.read_text(encoding="utf-8")
        commands = re.findall(r'-o ([\w.-]+\.zip) "\$BRDF(/v1/objects/\$OBJ/export/[^"]+)"', text)
        assert {name for name, _ in commands} >= {"bln.zip", "ptm.zip", "lrgb.zip", "dz.zip"}
        written = {}
        for name, url in commands:
            response = client.get(url.replace("$OBJ", object_id))
            assert response.status_code == 200, (url, response.text)
            archive = zipfile.ZipFile(io.BytesIO(response.content))
            info = json.loads(archive.read("info.json"))
            query = dict(part.split("=") for part in url.split("?")[1].split("&"))
            assert info["type"] == {"bln": "bilinear"}.get(query["type"], query["type"])
            assert info["colorspace"] == query.get(
                "colorspace", "mrgb" if query["type"] == "bln" else "rgb"
            )
            fmt = query.get("format", "jpg")
            image = "plane_0.dzi" if query.get("layout") == "deepzoom" else f"plane_0.{fmt}"
            assert image in archive.namelist(), (url, archive.namelist()[:5])
            written[name] = response.content
        imported = [
            client.post(
                "/v1/objects?label=coin",
                content=written["ptm.zip"],
                headers={"Content-Type": "application/zip"},
            ).status_code
            for _ in range(2)
        ]
        assert imported == [201, 200]
        bilinear = client.post(
            "/v1/objects", content=written["bln.zip"], headers={"Content-Type": "application/zip"}
        )
        assert bilinear.status_code == 201 and bilinear.json()["method"] == "rti_bilinear"


#: How the README's commands name the files they write into the clone's root.
_WRITES = (
    r"> ([\w.-]+\.(?:json|npy|npz|png|tif|zip))\b",
    r"-o ([\w.-]+\.\w+)",
    r"imwrite\(\"([\w.-]+)\"",
    r"numpy\.save\('([\w.-]+)'",
    r"--output-path ([\w.-]+)",
    r"> (\.?[\w-]*\.?env)\b",
)


class TestGitIgnore:
    def test_every_file_the_readme_writes_is_ignored(self) -> None:
        git = shutil.which("git")
        root = README.parent
        if git is None or not (root / ".git").exists():
            pytest.skip("not a git checkout with git installed")
        text = README.read_text(encoding="utf-8")
        written = sorted({name for pattern in _WRITES for name in re.findall(pattern, text)})
        assert {"mixed.json", "simulated-ggx.json", "stack.tif", "brdf.env"} <= set(written)
        run = subprocess.run(
            [git, "check-ignore", "--no-index", "--verbose", "--non-matching", *written],
            cwd=root,
            capture_output=True,
            text=True,
            check=False,
        )
        not_ignored = [line.split("\t")[-1] for line in run.stdout.splitlines() if line[:2] == "::"]
        assert not_ignored == [], f"written by the README but not git-ignored: {not_ignored}"
