"""The viewer's hemisphere widgets in a real Chromium, each on its own with given data.

The light disc (js/lightdisc.js), the rig in 3-D (js/rig3d.js) and the field over the
hemisphere (js/fieldplot.js) are ES modules of the viewer; each test imports one into a
page of the real server (the rig page with no rig: it only says so) and mounts it in a
fresh element with data made here, then drives it with the mouse and the keyboard and
checks what it drew against the geometry. The object page on a hemisphere object uses
the same modules (tests/viewer/test_object_hemisphere.py).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from harness.process import ServerProcess
from models.directions import hemisphere

#: The disc's SVG geometry (js/lightdisc.js): a 300-unit box, the rim at radius 124.
DISC_SIZE, DISC_RADIUS = 300.0, 124.0


def _mount(tab: Any, server: ServerProcess, log: Any, script: str, arg: Any = None) -> Any:
    """Open a viewer page, then run `script` (async (arg) => ...) with a fresh #mount."""
    tab.goto(f"{server.url}/viewer/rig.html")
    tab.wait_for_selector("[role=alert]", timeout=20_000)
    tab.evaluate(
        """() => { const box = document.createElement("div"); box.id = "mount";
          box.style.width = "720px"; box.style.padding = "8px";
          document.getElementById("page").replaceChildren(box); }"""
    )
    try:
        return tab.evaluate(script, arg)
    except Exception as error:
        raise AssertionError(f"the widget could not be mounted: {log}") from error


def _disc_point(box: dict[str, float], azimuth: float, elevation: float) -> tuple[float, float]:
    """The page coordinates of a light direction on the disc."""
    a, e = math.radians(azimuth), math.radians(elevation)
    u, v = math.cos(e) * math.cos(a), math.cos(e) * math.sin(a)
    x = (DISC_SIZE / 2 + DISC_RADIUS * u) * box["width"] / DISC_SIZE
    y = (DISC_SIZE / 2 - DISC_RADIUS * v) * box["height"] / DISC_SIZE
    return box["x"] + x, box["y"] + y


MOUNT_DISC = """async (spec) => {
  const { lightDisc } = await import(new URL("js/lightdisc.js", document.baseURI));
  window.inputs = [];
  window.disc = lightDisc(document.getElementById("mount"), {
    ...spec, onInput: (value) => window.inputs.push(value) });
  return window.disc.value();
}"""


class TestLightDisc:
    def test_drag_sets_azimuth_and_elevation(
        self, page: Any, server: ServerProcess, screenshot_dir: Path
    ) -> None:
        tab, log = page
        lights = [[math.cos(k), math.sin(k), 0.8] for k in range(0, 12)]
        start = _mount(
            tab, server, log, MOUNT_DISC, {"azimuth": 0, "elevation": 45, "lights": lights}
        )
        assert start == {"azimuth": 0, "elevation": 45}
        assert tab.locator("svg.light-disc .rig-light").count() == len(lights)
        disc = tab.locator("svg.light-disc")
        assert disc.get_attribute("role") == "slider"
        box = disc.bounding_box()
        handle = tab.locator("svg.light-disc .light-handle").bounding_box()
        assert_allclose(
            [handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2],
            _disc_point(box, 0, 45),
            atol=1.0,
        )
        for azimuth, elevation in [(120.0, 30.0), (-60.0, 70.0), (180.0, 10.0)]:
            tab.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
            tab.mouse.down()
            tab.mouse.move(*_disc_point(box, azimuth, elevation), steps=6)
            tab.mouse.up()
            got = tab.evaluate("() => window.inputs.at(-1)")
            # one screen pixel is about one degree of elevation at 10 degrees
            assert got["azimuth"] % 360 == pytest.approx(azimuth % 360, abs=1.5)
            assert got["elevation"] == pytest.approx(elevation, abs=1.5)
            assert got["azimuth"] * 2 == round(got["azimuth"] * 2)  # 0.5-degree steps
            handle = tab.locator("svg.light-disc .light-handle").bounding_box()
            centre = [handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2]
            assert_allclose(centre, _disc_point(box, got["azimuth"], got["elevation"]), atol=1.0)
            assert disc.get_attribute("data-azimuth") == f"{got['azimuth']:g}"
        assert tab.locator("#disc-azimuth").input_value() == f"{got['azimuth']:g}"

        # beyond the rim the light is on the horizon, at the lowest elevation allowed
        tab.mouse.move(*_disc_point(box, 90.0, 45.0))
        tab.mouse.down()
        tab.mouse.move(box["x"] + box["width"] / 2, box["y"] - 40, steps=4)
        tab.mouse.up()
        assert tab.evaluate("() => window.inputs.at(-1)") == {"azimuth": 90, "elevation": 0}
        tab.locator("#mount").screenshot(path=str(screenshot_dir / "widget-light-disc.png"))
        log.check()

    def test_keys_and_fields(self, page: Any, server: ServerProcess) -> None:
        tab, log = page
        _mount(tab, server, log, MOUNT_DISC, {"azimuth": 179, "elevation": 80, "minElevation": 5})
        tab.locator("svg.light-disc").focus()
        for key in ["ArrowRight", "ArrowRight", "ArrowRight", "ArrowUp", "ArrowUp"]:
            tab.keyboard.press(key)
        # past 180 the azimuth wraps to the other side
        assert tab.evaluate("() => window.inputs.at(-1)") == {"azimuth": -179.5, "elevation": 81}
        tab.keyboard.press("Home")
        assert tab.evaluate("() => window.disc.value()") == {"azimuth": -179.5, "elevation": 90}
        count = tab.evaluate("() => window.inputs.length")
        tab.keyboard.press("ArrowUp")  # already straight above: no change, no input
        assert tab.evaluate("() => window.inputs.length") == count
        for _ in range(20):  # ten steps of 0.5 degrees each, past the minimum
            tab.keyboard.press("PageDown")
        assert tab.evaluate("() => window.disc.value()")["elevation"] == 5  # the minimum
        text = tab.locator("svg.light-disc").get_attribute("aria-valuetext")
        assert text == "azimuth -179.5 degrees, elevation 5.0 degrees"

        tab.get_by_label("Azimuth (deg)").fill("-30.2")
        tab.get_by_label("Elevation (deg)").fill("44")
        tab.get_by_label("Elevation (deg)").press("Enter")
        tab.get_by_label("Azimuth (deg)").focus()  # the change of the last field
        assert tab.evaluate("() => window.inputs.at(-1)") == {"azimuth": -30, "elevation": 44}
        assert tab.get_by_label("Azimuth (deg)").input_value() == "-30"
        log.check()


#: A hemisphere rig's definition as GET /v1/rigs/{id} answers it (kinds filled in).
RIG_DEFINITION: dict[str, Any] = {
    "directions": {"hemisphere": {"resolution_deg": 10}},
    "camera": {"direction": [0.0, 0.0, 1.0]},
    "sensitivity": 1.0,
    "illuminations": [
        *(
            {
                "kind": "directional",
                "directional": {
                    "direction": [math.cos(k) * 0.6, math.sin(k) * 0.6, 0.5 + 0.05 * k],
                    "intensity": [1.0, 0.9, 0.8] if k == 0 else 1.0,
                },
            }
            for k in range(8)
        ),
        {
            "kind": "points",
            "points": [
                {"position_cm": [10.0, 0.0, 20.0], "intensity": 2.0},
                {"position_cm": [-5.0, 8.0, 25.0], "intensity": 2.0, "mu": 1.0},
                {"position_cm": [0.0, -30.0, 12.0], "intensity": 2.0},
            ],
        },
        {"kind": "point", "point": {"position_cm": [18.0, 18.0, 15.0], "axis": [0, 0, -1]}},
        {"kind": "measured", "measured": [0.0] * 224},
    ],
}


class TestRig3d:
    def test_one_marker_per_source_in_both_views_to_scale(
        self, page: Any, server: ServerProcess, screenshot_dir: Path
    ) -> None:
        tab, log = page
        directions = hemisphere(10).vectors
        drawn = _mount(
            tab,
            server,
            log,
            """async ([definition, directions]) => {
              const { drawRig3d } = await import(new URL("js/rig3d.js", document.baseURI));
              const out = drawRig3d(document.getElementById("mount"), { definition },
                { directions });
              const read = (view) => {
                const point = view.querySelector("circle.origin");
                return {
                  origin: [point.cx.baseVal.value, point.cy.baseVal.value],
                  leds: [...view.querySelectorAll(".led")].map((m) => {
                    const b = m.getBBox();
                    return [Number(m.dataset.illumination), Number(m.dataset.source),
                      b.x + b.width / 2, b.y + b.height / 2];
                  }),
                  domain: view.querySelectorAll(".domain").length,
                  bar: view.querySelector(".scale-bar") && [
                    view.querySelector(".scale-bar").x2.baseVal.value
                      - view.querySelector(".scale-bar").x1.baseVal.value,
                    parseFloat(view.querySelector(".scale-bar").nextElementSibling.textContent)],
                };
              };
              return { top: read(out.top), side: read(out.side), radius: out.radius,
                unplaced: out.unplaced };
            }""",
            [RIG_DEFINITION, directions.tolist()],
        )
        illuminations = RIG_DEFINITION["illuminations"]
        radius = max(
            math.dist(p["position_cm"], (0, 0, 0))
            for item in illuminations
            for p in item.get("points", []) + ([item["point"]] if "point" in item else [])
        )
        assert drawn["radius"] == pytest.approx(radius)
        assert drawn["unplaced"] == [{"illumination": 10, "kind": "measured"}]
        expected: dict[tuple[int, int], np.ndarray] = {}
        for i, item in enumerate(illuminations[:8]):
            w = np.array(item["directional"]["direction"])
            expected[(i, 0)] = w / np.linalg.norm(w) * radius
        for k, p in enumerate(illuminations[8]["points"]):
            expected[(8, k)] = np.array(p["position_cm"])
        expected[(9, 0)] = np.array(illuminations[9]["point"]["position_cm"])
        for name, axes in (("top", (0, 1)), ("side", (0, 2))):
            view = drawn[name]
            assert view["domain"] == len(directions)
            assert len(view["leds"]) == len(expected) == 12
            px_per_cm = view["bar"][0] / view["bar"][1]
            x0, y0 = view["origin"]
            for i, k, x, y in view["leds"]:
                at = expected[(i, k)]
                assert_allclose(
                    [(x - x0) / px_per_cm, (y0 - y) / px_per_cm],
                    [at[axes[0]], at[axes[1]]],
                    atol=0.05,
                    err_msg=f"{name} view, illumination {i}, source {k}",
                )
        title = tab.locator("svg.rig3d.top .led[data-illumination='0'] title").text_content()
        assert title.startswith("illumination 1: directional light, azimuth 0\u00b0")
        assert title.endswith("intensity 1, 0.9, 0.8")
        said = tab.locator("svg.rig3d.top .led[data-illumination='8'][data-source='1'] title")
        assert said.text_content().startswith("illumination 9, source 2: LED at (-5, 8, 25) cm")
        tab.locator("#mount").screenshot(path=str(screenshot_dir / "widget-rig3d.png"))
        log.check()


MOUNT_FIELD = """async ([directions, values, std]) => {
  const { fieldPlot, viridis } = await import(new URL("js/fieldplot.js", document.baseURI));
  const box = document.getElementById("mount");
  const field = fieldPlot(box, { directions, values, std, label: "A (3, 4)",
    marks: [{ direction: [0.3, 0.2, Math.sqrt(0.87)], label: "n" }] });
  const canvases = [...box.querySelectorAll("canvas.field-disc")];
  const disc = canvases[0];
  return {
    field, size: disc.size, cells: Array.from(disc.cells), discs: canvases.length,
    pixels: canvases.map((c) => Array.from(c.getContext("2d").getImageData(0, 0, c.width,
      c.height).data)),
    colours: values.map((v) => viridis((v - field.range[0]) / (field.range[1] - field.range[0]))),
    stdColours: (std ?? []).map((v) => viridis(v / field.stdRange[1])),
    empty: box.querySelector(".empty")?.textContent ?? null,
  };
}"""


class TestFieldPlot:
    def test_each_pixel_shows_its_nearest_direction(
        self, page: Any, server: ServerProcess, screenshot_dir: Path
    ) -> None:
        tab, log = page
        directions = hemisphere(6).vectors
        normal = np.array([0.3, 0.2, math.sqrt(0.87)])
        # a Lambertian field under a tilted normal, plus a lobe: values of both signs' sides
        values = 0.7 * np.maximum(0.0, directions @ normal) + 2.0 * np.exp(
            -np.sum((directions - [-0.5, 0.0, math.sqrt(0.75)]) ** 2, axis=1) / 0.02
        )
        std = 0.05 + 0.1 * (1 - directions[:, 2])
        out = _mount(
            tab, server, log, MOUNT_FIELD, [directions.tolist(), values.tolist(), std.tolist()]
        )
        assert out["discs"] == 2
        assert_allclose(out["field"]["range"], [0.0, values.max()], rtol=1e-12)
        assert_allclose(out["field"]["stdRange"], [0.0, std.max()], rtol=1e-12)
        size = out["size"]
        cells = np.array(out["cells"]).reshape(size, size)
        # the cells: a disc pixel's index is the direction nearest to the pixel's direction
        r = size / 2
        u, v = np.meshgrid((np.arange(size) + 0.5 - r) / r, (r - np.arange(size) - 0.5) / r)
        inside = u**2 + v**2 <= 1
        assert np.array_equal(cells >= 0, inside)
        w = np.stack([u, v, np.sqrt(np.clip(1 - u**2 - v**2, 0, None))], axis=-1)[inside]
        nearest = np.argmax(w @ directions.T, axis=1)
        picked = cells[inside]
        # ties (a pixel on a cell's edge) may go either way: compare distances, not indices
        gap = np.einsum("pi,pi->p", w, directions[nearest]) - np.einsum(
            "pi,pi->p", w, directions[picked]
        )
        assert np.all(gap <= 1e-12), f"{np.sum(gap > 1e-12)} pixels not in their nearest cell"
        # every direction has its cell, but for the horizon's, which the view from above
        # squeezes to less than a pixel (those are in the table)
        above = np.flatnonzero(directions[:, 2] > math.sin(math.radians(8)))
        assert np.isin(above, picked).all()
        # the colours: each pixel has its direction's colour on the field's scale
        field = np.array(out["pixels"][0]).reshape(size, size, 4)
        colours = np.array(out["colours"])
        rgb = field[..., :3][inside]
        # the outline and the normal's mark are drawn over some pixels: the rest are exact
        exact = np.all(rgb == colours[picked], axis=1)
        assert exact.mean() > 0.95
        assert field[0, 0, 3] == 0  # outside the disc: transparent
        # the std disc likewise, on its own scale from 0
        std_pixels = np.array(out["pixels"][1]).reshape(size, size, 4)[..., :3][inside]
        assert np.all(std_pixels == np.array(out["stdColours"])[picked], axis=1).mean() > 0.95
        # and the scale is not flat: the brightest direction's colour is the scale's top
        assert_allclose(out["colours"][int(np.argmax(values))], [253, 231, 37])
        tab.locator("#mount").screenshot(path=str(screenshot_dir / "widget-field.png"))

        # hovering reads the direction's value and its std
        disc = tab.locator("canvas.field-disc").first
        box = disc.bounding_box()
        top = int(np.argmax(directions[:, 2]))
        tab.mouse.move(
            box["x"] + box["width"] * (0.5 + directions[top, 0] / 2),
            box["y"] + box["height"] * (0.5 - directions[top, 1] / 2),
        )
        said = tab.locator(".field-part .tooltip").first.inner_text()
        assert said.startswith("azimuth 0\u00b0, elevation 90\u00b0: f = ")
        assert float(said.split("f = ")[1].split(" ")[0]) == pytest.approx(values[top], rel=1e-3)
        assert float(said.split("\u00b1 ")[1]) == pytest.approx(std[top], rel=1e-2)
        # and the table holds every direction's values
        rows = tab.locator("details.values tbody tr")
        assert rows.count() == len(directions)
        log.check()

    def test_without_uncertainty_says_so(self, page: Any, server: ServerProcess) -> None:
        tab, log = page
        directions = hemisphere(15).vectors
        out = _mount(
            tab, server, log, MOUNT_FIELD, [directions.tolist(), directions[:, 2].tolist(), None]
        )
        assert out["discs"] == 1
        assert out["field"]["std"] is None
        assert out["empty"] == "This method gives no uncertainty."
        log.check()


class TestDiscLight:
    def test_the_object_pages_light_starts_at_the_rigs_first_and_stays_above(
        self, page: Any, server: ServerProcess
    ) -> None:
        """objectlight.discLight: the tiles' directional light from the disc's angles."""
        tab, log = page
        first = [[10.0, 0.0, 20.0], [0.0, 10.0, 20.0]]  # two LEDs lit together
        definition = {
            "illuminations": [
                {"kind": "points", "points": [{"position_cm": p} for p in first]},
                *RIG_DEFINITION["illuminations"][:3],
            ]
        }
        out = _mount(
            tab,
            server,
            log,
            """async (definition) => {
              const { discLight } = await import(new URL("js/objectlight.js", document.baseURI));
              window.changes = [];
              window.light = discLight({ definition }, (started) => window.changes.push(started));
              document.getElementById("mount").append(window.light.element);
              return { spec: window.light.spec(), snapshot: window.light.snapshot() };
            }""",
            definition,
        )
        # the mean direction of the first illumination's LEDs, on the 0.5-degree steps
        mean = np.sum([np.array(p) / np.linalg.norm(p) for p in first], axis=0)
        azimuth = round(math.degrees(math.atan2(mean[1], mean[0])) * 2) / 2
        elevation = round(math.degrees(math.atan2(mean[2], math.hypot(*mean[:2]))) * 2) / 2
        assert out["snapshot"] == {
            "lightAzimuth": f"{azimuth:g}",
            "lightElevation": f"{elevation:g}",
        }
        a, e = math.radians(azimuth), math.radians(elevation)
        expected = [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
        assert out["spec"].keys() == {"directional"}
        assert_allclose(out["spec"]["directional"]["direction"], expected, atol=5e-7)
        assert tab.locator("svg.light-disc .rig-light").count() == 2 + 3

        tab.locator("svg.light-disc").focus()
        tab.keyboard.press("ArrowLeft")
        assert tab.evaluate("() => window.changes.length") == 1
        assert tab.evaluate("() => window.light.snapshot().lightAzimuth") == f"{azimuth - 0.5:g}"
        for _ in range(30):
            tab.keyboard.press("PageDown")
        # a directional light must be above the horizon: the lowest is one step up
        spec = tab.evaluate("() => window.light.spec()")
        assert tab.evaluate("() => window.light.snapshot().lightElevation") == "0.5"
        assert_allclose(spec["directional"]["direction"][2], math.sin(math.radians(0.5)), atol=1e-6)
        tab.evaluate("() => window.light.setEnabled(false)")
        assert tab.locator("svg.light-disc").get_attribute("aria-disabled") == "true"
        assert tab.get_by_label("Azimuth (deg)").is_disabled()
        log.check()
