"""Auto exposure in the browser on the README's own test stack (issue 16, item 6.5).

The README's "A realistic test stack" code writes stack.tif, dark.tif and white.tif (a
Ward surface with a highlight near the mirror angle); they are stored as an object of the
quickstart's rig and Wiener estimator, and the object page's slider moves the light over
the angles where a perfect diffuser's value mapped to 255 clipped 73-90 % of the pixels.
The canvas, one image pixel per canvas pixel, must keep its highlights in range: at most
`MAX_SATURATED` of the pixels at 255, and the brightest percent above `MIN_HIGHLIGHT`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from harness.process import ServerProcess, patent_rig, ward_training_grid
from tests.service.test_readme_recipes import _readme_block
from tests.viewer.conftest import REPORT
from tests.viewer.test_object_page import (
    _actual_pixels_at_top_left,
    _canvas,
    _open_object,
    _repaints,
    _wait_repaint,
)

#: Auto exposure maps the 99.5th percentile to 255: 0.5 % clip, plus the sample's error.
MAX_SATURATED = 0.02
#: The brightest percent of a lit view reaches at least this level.
MIN_HIGHLIGHT = 128
#: Light angles (source-array centres) looked at: the issue's 30-55 degrees and the ends.
ANGLES = (15.0, 30.0, 40.0, 45.0, 55.0)


@pytest.fixture(scope="module")
def readme_object(api: httpx.Client, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("readme-stack")
    here = Path.cwd()
    os.chdir(folder)
    try:
        exec(compile(_readme_block('tifffile.imwrite("stack.tif"'), "README.md", "exec"), {})
    finally:
        os.chdir(here)
    rig = api.post("/v1/rigs", json=patent_rig()).json()["id"]
    training = {
        "method": "wiener",
        "noise": {"relative": 0.02},
        "samples": {"model": "ward", "parameters": ward_training_grid()},
    }
    estimator = api.post(f"/v1/rigs/{rig}/estimators", json=training).json()["id"]
    files = [
        (part, (f"{name}.tif", (folder / f"{name}.tif").read_bytes(), "image/tiff"))
        for part, name in (("images", "stack"), ("dark", "dark"), ("white", "white"))
    ]
    data = {"estimator_id": estimator, "label": "README test stack"}
    response = api.post("/v1/objects", files=files, data=data, timeout=300.0)
    assert response.status_code in (200, 201), response.text
    return response.json()


def _move_light_to(tab: Any, target: float) -> None:
    slider = tab.locator("#light-slider")
    slider.focus()
    step = float(slider.get_attribute("step") or 0.5)
    current = float(slider.input_value())
    key = "ArrowRight" if target > current else "ArrowLeft"
    before = _repaints(tab)
    for _ in range(round(abs(target - current) / step)):
        tab.keyboard.press(key)
    if abs(target - current) >= step / 2:
        _wait_repaint(tab, before)
    tab.wait_for_function(
        f"() => Number(document.body.dataset.lightDeg) === {target} "
        "&& !document.body.dataset.repainting",
        timeout=30_000,
    )


class TestAutoExposure:
    def test_highlights_stay_in_range_over_the_lights(
        self,
        page: Any,
        server: ServerProcess,
        readme_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open_object(tab, server, readme_object, log)
        fractions = {}
        for angle in ANGLES:
            _move_light_to(tab, angle)
            _actual_pixels_at_top_left(tab)
            canvas = _canvas(tab)[..., :3].astype(int)
            # the object's own pixels only (the README stack is 384 x 256)
            image = canvas[:256, :384].max(axis=-1)
            fractions[angle] = float(np.mean(image >= 255))
            tab.screenshot(path=str(screenshot_dir / f"exposure-{angle:g}deg.png"))
            assert fractions[angle] <= MAX_SATURATED, (angle, fractions)
            assert np.percentile(image, 99) >= MIN_HIGHLIGHT, (angle, np.percentile(image, 99))
        REPORT.append(
            "auto exposure, README stack, share of pixels at 255: "
            + ", ".join(f"{a:g} deg {100 * f:.2f} %" for a, f in fractions.items())
        )
        log.check()
