"""The viewer on a hemisphere object in a real Chromium, end to end over HTTP.

A dome rig of 25 directional lights (three rings and one overhead, issue 18) is
registered through the API, a Wiener estimator trained on Ward materials times tilted
normals, and a synthetic capture uploaded: a hemispherical bump on a flat plate, two
albedos, Lambertian, its frames v = H f computed here from the rig's own system matrix
and directions (GET /v1/rigs/{id}/system-matrix, /directions) with 0.5 % noise, as a
float32 TIFF (no white frames: the values are already in the rig's units). The object
page is then driven like a person would: the light dragged over the disc, the normals
layer switched on, a pixel clicked; the rig page draws the dome in 3-D.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from harness.process import ServerProcess
from tests.service._images_synthetic import tiff_bytes
from tests.viewer.test_object_page import (
    PNG_STEP,
    _actual_pixels_at_top_left,
    _canvas,
    _repaints,
    _server_region,
    _wait_repaint,
)

READY = "body[data-ready='true']"
WIDTH, HEIGHT = 320, 240
#: The bump: centre (col, row) and radius in pixels.
BUMP = (150.0, 110.0, 80.0)
ALBEDO = (0.35, 0.7)  # left and right of the middle column
NOISE_RELATIVE = 0.005


def _dome_directions() -> list[list[float]]:
    lights = []
    for elevation, offset in ((20.0, 0.0), (45.0, 22.5), (70.0, 0.0)):
        for k in range(8):
            a, e = math.radians(45.0 * k + offset), math.radians(elevation)
            lights.append([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return [*lights, [0.0, 0.0, 1.0]]


DOME: dict[str, Any] = {
    "label": "viewer test dome",
    "directions": {"hemisphere": {"resolution_deg": 10}},
    "sensitivity": 1.0,
    "illuminations": [{"directional": {"direction": d}} for d in _dome_directions()],
}

TRAINING: dict[str, Any] = {
    "method": "wiener",
    "noise": {"relative": 0.01},
    "samples": {
        "model": "ward",
        "parameters": {"rho_d": [0.2, 0.5, 0.8], "rho_s": [0.0, 0.05], "alpha": [0.2, 0.4]},
        "normals": {"max_tilt_deg": 60},
    },
}


def _true_normals() -> np.ndarray:
    """(H, W, 3) unit normals: the bump's sphere, +z elsewhere (issue 18's frame)."""
    cx, cy, radius = BUMP
    cols, rows = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    x, y = (cols - cx) / radius, (cy - rows) / radius
    inside = x**2 + y**2 < 0.81  # tilts up to 64 degrees
    z = np.sqrt(np.clip(1 - x**2 - y**2, 0, None))
    normals = np.zeros((HEIGHT, WIDTH, 3))
    normals[..., 2] = 1.0
    normals[inside] = np.stack([x, y, z], axis=-1)[inside]
    return normals


def _albedo() -> np.ndarray:
    albedo = np.full((HEIGHT, WIDTH), ALBEDO[0])
    albedo[:, WIDTH // 2 :] = ALBEDO[1]
    return albedo


@pytest.fixture(scope="module")
def dome_object(api: httpx.Client) -> dict[str, Any]:
    rig = api.post("/v1/rigs", json=DOME)
    assert rig.status_code in (200, 201), rig.text
    rig_id = rig.json()["id"]
    estimator = api.post(f"/v1/rigs/{rig_id}/estimators", json=TRAINING, timeout=300.0)
    assert estimator.status_code in (200, 201), estimator.text
    H = np.array(api.get(f"/v1/rigs/{rig_id}/system-matrix").json()["H"])
    directions = np.array(api.get(f"/v1/rigs/{rig_id}/directions").json()["directions"])
    # the Lambertian field f(w) = albedo max(0, n . w) of every pixel, then v = H f
    field = _albedo()[..., None] * np.maximum(0.0, _true_normals() @ directions.T)
    clean = np.einsum("mn,hwn->mhw", H, field)
    noise = np.random.default_rng(5).normal(0.0, NOISE_RELATIVE * clean.mean(), clean.shape)
    frames = (clean + noise).astype(np.float32)
    files = [("images", ("dome.tif", tiff_bytes(frames), "image/tiff"))]
    data = {"estimator_id": estimator.json()["id"], "label": "synthetic dome bump"}
    response = api.post("/v1/objects", files=files, data=data, timeout=300.0)
    assert response.status_code in (200, 201), response.text
    body = response.json()
    assert (body["width"], body["height"]) == (WIDTH, HEIGHT)
    return {**body, "rig": api.get(f"/v1/rigs/{rig_id}").json(), "directions": directions}


def _open(tab: Any, server: ServerProcess, stored: dict[str, Any], log: Any) -> None:
    tab.goto(f"{server.url}/viewer/object.html?id={stored['id']}")
    try:
        tab.wait_for_selector(READY, state="attached", timeout=60_000)
    except Exception as error:
        raise AssertionError(f"the object page did not become ready: {log}") from error


def _disc_point(box: dict[str, float], azimuth: float, elevation: float) -> tuple[float, float]:
    a, e = math.radians(azimuth), math.radians(elevation)
    size, radius = 300.0, 124.0  # js/lightdisc.js
    x = (size / 2 + radius * math.cos(e) * math.cos(a)) * box["width"] / size
    y = (size / 2 - radius * math.cos(e) * math.sin(a)) * box["height"] / size
    return box["x"] + x, box["y"] + y


def _light_of(tab: Any) -> np.ndarray:
    query = json.loads(tab.evaluate("() => document.body.dataset.query"))
    return np.array(json.loads(query["light"])["directional"]["direction"])


class TestHemisphereObjectPage:
    def test_light_dragged_over_the_disc_relights_from_there(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        dome_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open(tab, server, dome_object, log)
        assert tab.locator("#light-slider").count() == 0
        disc = tab.locator("svg.light-disc")
        assert tab.locator("svg.light-disc .rig-light").count() == len(DOME["illuminations"])
        # it starts at the rig's first light (azimuth 0, elevation 20)
        assert_allclose(
            _light_of(tab), DOME["illuminations"][0]["directional"]["direction"], atol=1e-6
        )
        tab.screenshot(path=str(screenshot_dir / "object-dome.png"), full_page=True)

        box = disc.bounding_box()
        handle = tab.locator("svg.light-disc .light-handle").bounding_box()
        before = _repaints(tab)
        tab.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
        tab.mouse.down()
        tab.mouse.move(*_disc_point(box, 135.0, 40.0), steps=8)
        tab.mouse.up()
        _wait_repaint(tab, before)
        azimuth = float(disc.get_attribute("data-azimuth"))
        elevation = float(disc.get_attribute("data-elevation"))
        assert azimuth == pytest.approx(135.0, abs=1.5)
        assert elevation == pytest.approx(40.0, abs=1.5)
        tab.wait_for_function(
            f"() => document.body.dataset.lightAzimuth === '{azimuth:g}' "
            f"&& document.body.dataset.lightElevation === '{elevation:g}' "
            "&& !document.body.dataset.repainting",
            timeout=30_000,
        )
        a, e = math.radians(azimuth), math.radians(elevation)
        light = [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
        assert_allclose(_light_of(tab), light, atol=1e-6)
        query = json.loads(tab.evaluate("() => document.body.dataset.query"))

        # the canvas at 1:1 holds the server's relit tiles for that light, which equal the
        # tiles of the azimuth/elevation shorthand
        _actual_pixels_at_top_left(tab)
        canvas = _canvas(tab)
        height, width = (min(c, s) for c, s in zip(canvas.shape[:2], (HEIGHT, WIDTH), strict=True))
        expected = _server_region(api, dome_object, query, width, height).astype(int)
        shorthand = {"azimuth_deg": azimuth, "elevation_deg": elevation}
        same = _server_region(api, dome_object, shorthand, width, height).astype(int)
        assert np.abs(same - expected).max() <= PNG_STEP
        drawn = canvas[:height, :width, :3].astype(int)
        if expected.ndim == 2:
            expected = expected[..., None]
        assert np.abs(drawn - expected).max(axis=-1).max() <= PNG_STEP
        # the light comes from the upper left: the bump's upper-left flank is bright,
        # its lower-right one dark (the disc's up is the image's top row)
        cx, cy, radius = BUMP
        flank = int(0.5 * radius / math.sqrt(2))
        grey = expected.mean(axis=-1)
        upper_left = grey[int(cy) - flank, int(cx) - flank]
        lower_right = grey[int(cy) + flank, int(cx) + flank]
        assert upper_left > lower_right + 40, (upper_left, lower_right)
        tab.screenshot(path=str(screenshot_dir / "object-dome-relit.png"))
        log.check()

    def test_a_clicked_pixels_field_over_the_disc(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        dome_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open(tab, server, dome_object, log)
        # no grid angles on a hemisphere rig: no layer of the BRDF at one, no angle to pick
        assert tab.locator("#layer-angle").count() == 0
        assert tab.locator("#layer option[value='brdf']").count() == 0
        _actual_pixels_at_top_left(tab)
        cx, cy, radius = BUMP
        points = [(int(cx - 0.4 * radius), int(cy - 0.3 * radius)), (40, 200)]
        osd = tab.locator("#osd .openseadragon-canvas").first
        for count, (col, row) in enumerate(points, start=1):
            osd.click(position={"x": col + 0.5, "y": row + 0.5})
            tab.wait_for_function(
                f"() => document.body.dataset.points === '{count}'", timeout=30_000
            )
        plotted = tab.evaluate("() => document.getElementById('field-plot').fields")
        assert len(plotted) == 2
        for drawn, (col, row) in zip(plotted, points, strict=True):
            truth = api.get(f"/v1/objects/{dome_object['id']}/pixels/{col},{row}").json()
            assert len(truth["field"]) == len(dome_object["directions"])
            assert_allclose(drawn["values"], truth["field"], rtol=1e-12)
            assert_allclose(drawn["std"], truth["error_std"], rtol=1e-12)
        # both share one scale: from the lower of 0 and both fields' minima to their maximum
        both = [value for d in plotted for value in d["values"]]
        for drawn in plotted:
            assert_allclose(drawn["range"], [min(0.0, *both), max(both)], rtol=1e-12)
        assert tab.locator("#field-plot canvas.field-disc").count() == 4  # field and std each
        # each point's normal and albedo beside its plot, as the service answers them
        info = tab.locator("#point-info table").all_inner_texts()
        for said, (col, row) in zip(info, points, strict=True):
            truth = api.get(f"/v1/objects/{dome_object['id']}/pixels/{col},{row}").json()
            shown = said.split("normal n")[1].split("\n")[0].strip()
            assert_allclose([float(c) for c in shown.split(",")], truth["normals"], atol=5e-4)
            assert "albedo" in said
        # the bump's pixel faces the upper left: its field peaks there (the disc's frame)
        first = np.array(plotted[0]["values"])
        peak = dome_object["directions"][int(np.argmax(first))]
        assert peak[0] < 0 < peak[1], peak
        tab.locator("#field-plot").scroll_into_view_if_needed()
        tab.screenshot(path=str(screenshot_dir / "object-dome-field.png"), full_page=True)
        log.check()

    def test_normals_layer(
        self,
        page: Any,
        server: ServerProcess,
        dome_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        assert "normals" in dome_object["layers"]
        _open(tab, server, dome_object, log)
        before = _repaints(tab)
        tab.locator("#layer").select_option("normals")
        _wait_repaint(tab, before)
        query = json.loads(tab.evaluate("() => document.body.dataset.query"))
        assert query["layer"] == "normals" and "light" not in query
        assert tab.locator("svg.light-disc").get_attribute("aria-disabled") == "true"
        _actual_pixels_at_top_left(tab)
        canvas = _canvas(tab)[..., :3].astype(float)
        # (n + 1)/2 as RGB: the estimated normals near the true ones on the bump's flanks
        truth = _true_normals()
        cx, cy, radius = BUMP
        for dx, dy in ((-0.5, 0.0), (0.5, 0.0), (0.0, -0.5), (0.0, 0.5), (0.0, 0.0)):
            col, row = int(cx + dx * radius), int(cy + dy * radius)
            drawn = canvas[row, col] / 255 * 2 - 1
            cosine = drawn @ truth[row, col] / np.linalg.norm(drawn)
            assert math.degrees(math.acos(np.clip(cosine, -1, 1))) < 8.0, (col, row, drawn)
        tab.screenshot(path=str(screenshot_dir / "object-dome-normals.png"))
        log.check()


class TestHemisphereRigPage:
    def test_dome_in_3d_and_each_light_over_the_disc(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        dome_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        rig = dome_object["rig"]
        # the overview lists it as a hemisphere rig, and links to its page
        tab.goto(f"{server.url}/viewer/")
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
        row = tab.locator("#rigs tr", has=tab.get_by_role("link", name=DOME["label"]))
        assert "hemisphere" in row.inner_text()
        row.get_by_role("link", name=DOME["label"]).click()
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
        assert rig["id"] in tab.url
        count = len(DOME["illuminations"])
        assert tab.locator("svg.rig3d.top .led").count() == count
        assert tab.locator("svg.rig3d.side .led").count() == count
        assert tab.locator("svg.rig3d.top .domain").count() == len(dome_object["directions"])
        H = np.array(api.get(f"/v1/rigs/{rig['id']}/system-matrix").json()["H"])
        shown = tab.evaluate("() => document.getElementById('light-field').shown")
        assert shown["illumination"] == 0
        assert_allclose(shown["values"], H[0] / DOME["sensitivity"], rtol=1e-12)
        tab.locator("svg.rig3d.top .led[data-illumination='12']").click()
        shown = tab.evaluate("() => document.getElementById('light-field').shown")
        assert shown["illumination"] == 12
        assert_allclose(shown["values"], H[12], rtol=1e-12)
        tab.screenshot(path=str(screenshot_dir / "rig-dome.png"), full_page=True)
        log.check()


class TestHemisphereEstimatorPage:
    def test_error_and_w_columns_over_the_disc(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        dome_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        estimator_id = dome_object["estimator_id"]
        tab.goto(f"{server.url}/viewer/estimator.html?id={estimator_id}")
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
        estimator = api.get(f"/v1/estimators/{estimator_id}").json()
        W = np.array(api.get(f"/v1/estimators/{estimator_id}/matrix").json()["W"])
        std = estimator["predicted_error"]["error_std"]
        assert tab.locator("#error-plot canvas.field-disc").count() == 1
        assert_allclose(
            tab.evaluate("() => document.querySelector('#error-plot canvas.field-disc').range"),
            [0.0, max(std)],
            rtol=1e-12,
        )
        shown = tab.evaluate("() => document.getElementById('w-column').shown")
        assert shown["column"] == 0
        assert_allclose(shown["values"], W[:, 0], rtol=1e-12)
        tab.locator("#w-heatmap .legend button", has_text="7").first.click()
        shown = tab.evaluate("() => document.getElementById('w-column').shown")
        assert_allclose(shown["values"], W[:, 6], rtol=1e-12)
        tab.screenshot(path=str(screenshot_dir / "estimator-dome.png"), full_page=True)
        log.check()
