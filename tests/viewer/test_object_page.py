"""The object page in a real Chromium: relit tiles, the light controls, points, saving.

Everything goes through the public API of the real server: a rig is registered, a Wiener
estimator trained and a synthetic object (tests.service._images_synthetic, rendered at a
quarter of its size and enlarged to 1632 x 1224 = 2.0 MP) uploaded as 16-bit TIFF and PNG
files. The page is then driven like a person would: keyboard on the slider, a drag on the
half-sphere, clicks on the image, the layer switch and the save button.
"""

from __future__ import annotations

import base64
import json
import statistics
import time
from pathlib import Path
from typing import Any

import httpx
import imagecodecs
import numpy as np
import pytest
from numpy.testing import assert_allclose

from harness.process import ServerProcess
from tests.service._images_synthetic import (
    NOISE_RELATIVE,
    TRAINING,
    make_object,
    png_bytes,
    rig_definition,
    tiff_bytes,
)
from tests.viewer.conftest import REPORT

READY = "body[data-ready='true']"
#: The synthetic object is rendered at 408 x 306 and enlarged 4 times: 1632 x 1224 px.
ENLARGE = 4
#: A canvas pixel may differ from the PNG's by one step (the browser's colour handling).
PNG_STEP = 1


def _enlarge(frames: np.ndarray) -> np.ndarray:
    return np.repeat(np.repeat(frames, ENLARGE, axis=-2), ENLARGE, axis=-1)


@pytest.fixture(scope="module")
def stored_object(api: httpx.Client) -> dict[str, Any]:
    scene = make_object(height=306, width=408)
    rig = api.post("/v1/rigs", json=rig_definition(scene.sensitivity))
    assert rig.status_code in (200, 201), rig.text
    training = {
        "method": "wiener",
        "noise": {"relative": NOISE_RELATIVE},
        "samples": {"model": "ward", "parameters": TRAINING},
    }
    estimator = api.post(f"/v1/rigs/{rig.json()['id']}/estimators", json=training)
    assert estimator.status_code in (200, 201), estimator.text
    files = [
        ("images", ("stack.tif", tiff_bytes(_enlarge(scene.raw)), "image/tiff")),
        ("dark", ("dark.png", png_bytes(_enlarge(scene.dark)), "image/png")),
        ("white", ("white.tif", tiff_bytes(_enlarge(scene.white)), "image/tiff")),
    ]
    data = {"estimator_id": estimator.json()["id"], "label": "synthetic Ward tile"}
    response = api.post("/v1/objects", files=files, data=data, timeout=300.0)
    assert response.status_code in (200, 201), response.text
    body = response.json()
    assert (body["width"], body["height"]) == (408 * ENLARGE, 306 * ENLARGE)
    return {**body, "rig": api.get(f"/v1/rigs/{body['rig_id']}").json()}


def _open_object(tab: Any, server: ServerProcess, stored: dict[str, Any], log: Any) -> None:
    tab.goto(f"{server.url}/viewer/object.html?id={stored['id']}")
    try:
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
    except Exception as error:
        raise AssertionError(f"the object page did not become ready: {log}") from error


def _repaints(tab: Any) -> int:
    return int(tab.evaluate("() => document.body.dataset.repaints || '0'"))


def _wait_repaint(tab: Any, before: int) -> float:
    tab.wait_for_function(
        f"() => Number(document.body.dataset.repaints || 0) > {before} "
        "&& !document.body.dataset.repainting",
        timeout=30_000,
    )
    return float(tab.evaluate("() => document.body.dataset.repaintMs"))


def _actual_pixels_at_top_left(tab: Any) -> None:
    """Zoom to one image pixel per canvas pixel, the image's corner at the canvas's."""
    tab.evaluate(
        """() => {
          const v = document.getElementById("osd").viewer;
          const item = v.world.getItemAt(v.world.getItemCount() - 1);
          v.viewport.zoomTo(item.imageToViewportZoom(1), null, true);
          const size = v.viewport.getContainerSize();
          v.viewport.panTo(item.imageToViewportCoordinates(size.x / 2, size.y / 2), true);
          v.forceRedraw();
        }"""
    )
    tab.wait_for_function(
        """() => new Promise((resolve) => {
          const v = document.getElementById("osd").viewer;
          const item = v.world.getItemAt(0);
          const check = () => v.world.getItemCount() === 1 && item.getFullyLoaded()
            ? requestAnimationFrame(() => requestAnimationFrame(() => resolve(true)))
            : setTimeout(check, 50);
          check();
        })""",
        timeout=30_000,
    )


def _canvas(tab: Any) -> np.ndarray:
    data_url = tab.evaluate(
        "() => document.getElementById('osd').viewer.drawer.canvas.toDataURL('image/png')"
    )
    return imagecodecs.png_decode(base64.b64decode(data_url.split(",", 1)[1]))


def _server_region(
    api: httpx.Client, stored: dict[str, Any], query: dict[str, Any], width: int, height: int
) -> np.ndarray:
    """The full-resolution relit tiles covering the top-left width x height pixels."""
    size, level = stored["tile_size"], stored["max_level"]
    rows = []
    for row in range(-(-height // size)):
        tiles = []
        for col in range(-(-width // size)):
            response = api.get(
                f"/v1/objects/{stored['id']}/tiles/{level}/{col}/{row}.png", params=query
            )
            assert response.status_code == 200, response.text
            tiles.append(imagecodecs.png_decode(response.content))
        rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)[:height, :width]


class TestObjectPage:
    def test_slider_repaints_with_the_servers_relit_tiles(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        stored_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open_object(tab, server, stored_object, log)
        tab.screenshot(path=str(screenshot_dir / "object.png"), full_page=True)
        first = stored_object["rig"]["definition"]["illuminations"][0]["source_array"]
        start = float(tab.locator("#light-slider").input_value())
        assert start == first["centre_deg"]

        # keyboard: to the end of the range, then two steps of 0.5 degrees back
        slider = tab.locator("#light-slider")
        target = float(slider.get_attribute("max")) - 1.0
        slider.focus()
        before = _repaints(tab)
        tab.keyboard.press("End")
        tab.keyboard.press("ArrowLeft")
        tab.keyboard.press("ArrowLeft")
        _wait_repaint(tab, before)
        tab.wait_for_function(
            f"() => Number(document.body.dataset.lightDeg) === {target} "
            "&& !document.body.dataset.repainting"
        )
        assert tab.locator("#light-value").inner_text() == f"{target:g}\u00b0"
        assert tab.locator("svg.hemisphere").get_attribute("aria-valuenow") == f"{target:.1f}"
        query = json.loads(tab.evaluate("() => document.body.dataset.query"))
        assert json.loads(query["light"]) == {"source_array": {**first, "centre_deg": target}}

        # the canvas at 1:1 holds exactly the server's relit tiles for that light
        _actual_pixels_at_top_left(tab)
        canvas = _canvas(tab)
        height, width = canvas.shape[:2]
        expected = _server_region(api, stored_object, query, width, height).astype(int)
        drawn = canvas[..., :3].astype(int)
        assert np.all(canvas[..., 3] == 255)
        difference = np.abs(drawn - expected[..., None]).max(axis=-1)
        wrong = np.argwhere(difference > PNG_STEP)
        assert wrong.size == 0, f"{len(wrong)} pixels differ, e.g. (row, col) {wrong[:10]}"
        # and the light mattered: the default light's tiles differ
        default = _server_region(api, stored_object, {}, width, height).astype(int)
        assert np.abs(default - expected).max() > 10
        tab.screenshot(path=str(screenshot_dir / "object-actual-pixels.png"))
        log.check()

    def test_clicks_plot_the_brdf_with_its_band_and_compare(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        stored_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open_object(tab, server, stored_object, log)
        _actual_pixels_at_top_left(tab)
        osd = tab.locator("#osd .openseadragon-canvas").first
        points = [(120, 90), (700, 400)]
        for count, (x, y) in enumerate(points, start=1):
            osd.click(position={"x": x + 0.5, "y": y + 0.5})
            tab.wait_for_function(f"() => document.body.dataset.points === '{count}'")
        plotted = tab.evaluate("() => document.getElementById('brdf-plot').plot.data")
        assert len(plotted) == 1 + 3 * len(points)  # angles, then brdf and band per point
        for k, (x, y) in enumerate(points):
            truth = api.get(f"/v1/objects/{stored_object['id']}/pixels/{x},{y}").json()
            brdf, std = np.array(truth["brdf"]), np.array(truth["error_std"])
            assert_allclose(plotted[0], truth["angles_deg"])
            assert_allclose(plotted[1 + 3 * k], brdf, rtol=1e-12)
            assert_allclose(plotted[2 + 3 * k], brdf + std, rtol=1e-12)
            assert_allclose(plotted[3 + 3 * k], brdf - std, rtol=1e-12)
        assert tab.locator(".point-marker").count() == 2
        tab.locator("#brdf-plot").scroll_into_view_if_needed()
        tab.screenshot(path=str(screenshot_dir / "object-two-points.png"), full_page=True)

        # the keyboard way to the same: the pixel form
        tab.locator("#clear-points").click()
        tab.locator("#pick-x").fill(str(points[0][0]))
        tab.locator("#pick-y").fill(str(points[0][1]))
        tab.locator("#pick-y").press("Enter")
        tab.wait_for_function("() => document.body.dataset.points === '1'")
        again = tab.evaluate("() => document.getElementById('brdf-plot').plot.data")
        assert_allclose(again[1], plotted[1], rtol=1e-12)
        log.check()

    def test_half_sphere_drag_layers_and_saving(
        self,
        page: Any,
        server: ServerProcess,
        stored_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open_object(tab, server, stored_object, log)
        unlabelled = tab.evaluate(
            """() => [...document.querySelectorAll("#page input, #page select")]
              .filter((c) => c.labels.length === 0 && !c.getAttribute("aria-label"))
              .map((c) => c.id || c.outerHTML)"""
        )
        assert unlabelled == []
        hemi = tab.locator("svg.hemisphere")
        assert hemi.get_attribute("role") == "slider"
        assert hemi.get_attribute("aria-label")
        handle = tab.locator("svg.hemisphere .light-handle").bounding_box()
        box = hemi.bounding_box()
        before = _repaints(tab)
        tab.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
        tab.mouse.down()
        # towards the top of the half-sphere: the light moves to the normal
        tab.mouse.move(box["x"] + box["width"] / 2, box["y"] + 20, steps=5)
        tab.mouse.up()
        _wait_repaint(tab, before)
        now = float(hemi.get_attribute("aria-valuenow"))
        assert abs(now) <= 5.0
        assert float(tab.locator("#light-slider").input_value()) == now
        tab.wait_for_function(f"() => Number(document.body.dataset.lightDeg) === {now}")

        # exposure: one stop up asks the server for gain 2
        before = _repaints(tab)
        tab.locator("#exposure").focus()
        tab.keyboard.press("ArrowRight")
        tab.keyboard.press("ArrowRight")
        _wait_repaint(tab, before)
        tab.wait_for_function(
            "() => JSON.parse(document.body.dataset.query).gain === 2 "
            "&& !document.body.dataset.repainting"
        )
        assert tab.get_by_label("Exposure (stops from auto)").input_value() == "1"

        # the BRDF layer at a grid angle
        before = _repaints(tab)
        tab.locator("#layer").select_option("brdf")
        _wait_repaint(tab, before)
        query = json.loads(tab.evaluate("() => document.body.dataset.query"))
        assert query["layer"] == "brdf" and "angle_deg" in query
        assert tab.locator("#light-slider").is_disabled()
        tab.screenshot(path=str(screenshot_dir / "object-brdf-layer.png"))

        # save the view: a PNG of the canvas's size
        with tab.expect_download() as download:
            tab.locator("#save-png").click()
        saved = imagecodecs.png_decode(Path(download.value.path()).read_bytes())
        size = tab.evaluate(
            "() => { const c = document.getElementById('osd').viewer.drawer.canvas;"
            " return [c.height, c.width]; }"
        )
        assert list(saved.shape[:2]) == size
        assert download.value.suggested_filename.endswith(".png")
        log.check()

    def test_repaint_time_after_the_slider(
        self, page: Any, server: ServerProcess, stored_object: dict[str, Any]
    ) -> None:
        """Print the slider-to-repaint time measured in the browser (a figure, no limit)."""
        tab, log = page
        _open_object(tab, server, stored_object, log)
        slider = tab.locator("#light-slider")
        slider.focus()
        figures: dict[str, list[float]] = {"fit to view": [], "1:1 pixels": []}
        for name, times in figures.items():
            if name == "1:1 pixels":
                _actual_pixels_at_top_left(tab)
            for step in range(6):
                before = _repaints(tab)
                tab.keyboard.press("ArrowRight" if step % 2 == 0 else "ArrowLeft")
                times.append(_wait_repaint(tab, before))
                time.sleep(0.05)
        size = tab.evaluate(
            "() => { const c = document.getElementById('osd').viewer.drawer.canvas;"
            " return `${c.width} x ${c.height}`; }"
        )
        megapixels = stored_object["width"] * stored_object["height"] / 1e6
        drawer = tab.evaluate("() => document.getElementById('osd').viewer.drawer.getType()")
        for name, times in figures.items():
            REPORT.append(
                f"slider-to-repaint ({megapixels:.1f} MP object, {name}, canvas {size}, "
                f"{drawer} drawer): median {statistics.median(times):.0f} ms, "
                f"min {min(times):.0f} ms, max {max(times):.0f} ms over {len(times)} moves"
            )
        log.check()


class TestObjectList:
    def test_thumbnails_with_alt_text(
        self, page: Any, server: ServerProcess, stored_object: dict[str, Any]
    ) -> None:
        tab, log = page
        tab.goto(f"{server.url}/viewer/#objects")
        tab.wait_for_selector(READY, state="attached", timeout=20_000)
        # the session's server holds other tests' objects too: find this one's thumbnail
        image = tab.locator(f"ul.thumbs img[alt*={stored_object['label']!r}]")
        image.scroll_into_view_if_needed()
        tab.wait_for_function(
            "() => [...document.querySelectorAll('ul.thumbs img')].every("
            "(i) => i.complete && i.naturalWidth > 0)"
        )
        assert image.count() == 1
        assert stored_object["label"] in image.get_attribute("alt")
        image.click()
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
        assert stored_object["id"] in tab.url
        log.check()


class TestIIIF:
    def test_openseadragon_opens_the_image_service(
        self,
        page: Any,
        server: ServerProcess,
        api: httpx.Client,
        stored_object: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        """OpenSeadragon's own IIIF support draws what the image service's regions hold."""
        tab, log = page
        base = stored_object["iiif"]
        tab.goto(f"{server.url}/viewer/iiif.html?url={base}/info.json")
        tab.wait_for_selector(READY, state="attached", timeout=30_000)
        tab.screenshot(path=str(screenshot_dir / "iiif.png"))
        tab.locator("#actual-pixels").click()
        tab.wait_for_function(
            """() => new Promise((resolve) => {
              const v = document.getElementById("iiif-osd").viewer;
              const check = () => v.world.getItemAt(0).getFullyLoaded()
                ? requestAnimationFrame(() => requestAnimationFrame(() => resolve(true)))
                : setTimeout(check, 50);
              check();
            })""",
            timeout=30_000,
        )
        corner = tab.evaluate(
            """() => { const v = document.getElementById("iiif-osd").viewer;
              const p = v.world.getItemAt(0).imageToViewerElementCoordinates(
                new OpenSeadragon.Point(0, 0));
              return [p.x, p.y]; }"""
        )
        ox, oy = (round(c) for c in corner)
        assert_allclose(corner, [ox, oy], atol=1e-3)
        data_url = tab.evaluate(
            "() => document.getElementById('iiif-osd').viewer.drawer.canvas.toDataURL()"
        )
        canvas = imagecodecs.png_decode(base64.b64decode(data_url.split(",", 1)[1]))
        height, width = canvas.shape[:2]
        x0, y0 = max(0, -ox), max(0, -oy)
        x1 = min(stored_object["width"], width - ox)
        y1 = min(stored_object["height"], height - oy)
        region = api.get(f"{base}/{x0},{y0},{x1 - x0},{y1 - y0}/max/0/default.png")
        assert region.status_code == 200, region.text
        expected = imagecodecs.png_decode(region.content).astype(int)
        drawn = canvas[y0 + oy : y1 + oy, x0 + ox : x1 + ox, :3].astype(int)
        if expected.ndim == 2:
            expected = expected[..., None]
        assert drawn.shape[:2] == expected.shape[:2]
        assert np.abs(drawn - expected).max() <= PNG_STEP
        log.check()
