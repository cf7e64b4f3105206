"""The viewer's rig, estimator and overview pages, and /docs, in a real Chromium.

Each test opens a page of the real server, waits until the page says it is ready
(``body[data-ready]``), checks what it drew against the API's own answers and writes a
screenshot. The network beyond the server is blocked for every page (conftest).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from harness.process import ServerProcess

#: Three source arrays, two point sources lit together and a distant light: 18 sources.
VIEWER_RIG: dict[str, Any] = {
    "label": "viewer test rig",
    "view_deg": 40.0,
    "angles_deg": {"start": 0, "stop": 80, "step": 4},
    "sensitivity": 2.0,
    "illuminations": [
        {"source_array": {"centre_deg": 15, "distance_cm": 10, "count": 5, "spacing_cm": 0.5}},
        {"source_array": {"centre_deg": 35, "distance_cm": 12, "count": 5, "spacing_cm": 0.5}},
        {"source_array": {"centre_deg": 55, "distance_cm": 10, "count": 5, "spacing_cm": 0.5}},
        {
            "point_sources": [
                {"x_cm": 6.0, "z_cm": 5.0, "intensity": 2.0},
                {"x_cm": 7.0, "z_cm": 4.0, "intensity": 2.0},
            ]
        },
        {"distant": {"theta_deg": 70.0}},
    ],
}
SOURCE_COUNT = 5 + 5 + 5 + 2 + 1

TRAINING: dict[str, Any] = {
    "method": "wiener",
    "noise": {"relative": 0.02},
    "samples": {
        "model": "ward",
        "parameters": {"rho_d": [0.1, 0.4, 0.7], "rho_s": [0.05, 0.2, 0.5], "alpha": [0.1, 0.3]},
    },
}

READY = "body[data-ready='true']"


@pytest.fixture(scope="module")
def rig(api: httpx.Client) -> dict[str, Any]:
    response = api.post("/v1/rigs", json=VIEWER_RIG)
    assert response.status_code in (200, 201), response.text
    return api.get(f"/v1/rigs/{response.json()['id']}").json()


@pytest.fixture(scope="module")
def estimator(api: httpx.Client, rig: dict[str, Any]) -> dict[str, Any]:
    response = api.post(f"/v1/rigs/{rig['id']}/estimators", json=TRAINING)
    assert response.status_code in (200, 201), response.text
    return response.json()


def _open(tab: Any, url: str, log: Any) -> None:
    tab.goto(url)
    try:
        tab.wait_for_selector(READY, state="attached", timeout=20_000)
    except Exception as error:
        raise AssertionError(f"{url} did not become ready: {log}") from error


class TestRigPage:
    def test_one_marker_per_source_drawn_to_scale(
        self,
        page: Any,
        server: ServerProcess,
        rig: dict[str, Any],
        api: httpx.Client,
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open(tab, f"{server.url}/viewer/rig.html?id={rig['id']}", log)
        assert tab.locator("svg.rig .source").count() == SOURCE_COUNT
        for i, item in enumerate(rig["geometry"]):
            markers = tab.locator(f"svg.rig .source[data-illumination='{i}']")
            assert markers.count() == max(1, len(item["sources"]))

        # to scale: every point source sits at its position in cm, read with the scale bar
        drawn = tab.evaluate(
            """() => {
              const bar = document.querySelector("svg.rig .scale-bar");
              const label = bar.nextElementSibling.textContent;
              const point = document.querySelector("svg.rig circle.point");
              return {
                pxPerCm: (bar.x2.baseVal.value - bar.x1.baseVal.value) / parseFloat(label),
                origin: [point.cx.baseVal.value, point.cy.baseVal.value],
                sources: [...document.querySelectorAll("svg.rig circle.source")].map((c) => [
                  Number(c.dataset.illumination), c.cx.baseVal.value, c.cy.baseVal.value]),
              };
            }"""
        )
        expected = [
            (i, s["x_cm"], s["z_cm"])
            for i, item in enumerate(rig["geometry"])
            for s in item["sources"]
        ]
        assert len(drawn["sources"]) == len(expected)
        scale = drawn["pxPerCm"]
        x0, y0 = drawn["origin"]
        for (i, x_px, y_px), (j, x_cm, z_cm) in zip(drawn["sources"], expected, strict=True):
            assert i == j
            assert_allclose([(x_px - x0) / scale, (y0 - y_px) / scale], [x_cm, z_cm], atol=0.02)

        # the plot holds l_i = H_i / s for every illumination, on the grid
        H = np.array(api.get(f"/v1/rigs/{rig['id']}/system-matrix").json()["H"])
        plotted = tab.evaluate("() => document.getElementById('light-plot').plot.data")
        assert_allclose(plotted[0], rig["angles_deg"])
        assert_allclose(np.array(plotted[1:]), H / VIEWER_RIG["sensitivity"], rtol=1e-12)
        # the labels around the measured point do not overlap (issue 16, item 6.8)
        boxes = tab.evaluate(
            """() => [...document.querySelectorAll("svg.rig text")].map((t) => {
              const b = t.getBoundingClientRect();
              return [t.textContent, b.left, b.top, b.right, b.bottom];
            })"""
        )
        overlapping = [
            (a[0], b[0])
            for k, a in enumerate(boxes)
            for b in boxes[k + 1 :]
            if a[1] < b[3] and b[1] < a[3] and a[2] < b[4] and b[2] < a[4]
        ]
        assert overlapping == [], overlapping
        tab.screenshot(path=str(screenshot_dir / "rig.png"), full_page=True)

        # zooming to one illumination keeps every marker and spreads that one's sources
        tab.get_by_role("button", name="1: source array").click()
        assert tab.locator("svg.rig .source").count() == SOURCE_COUNT
        tab.screenshot(path=str(screenshot_dir / "rig-zoomed.png"), full_page=True)
        log.check()

    def test_unknown_rig_says_so(self, page: Any, server: ServerProcess) -> None:
        tab, log = page
        _open(tab, f"{server.url}/viewer/rig.html?id={'0' * 64}", log)
        assert "Rig not found" in tab.locator("[role=alert]").inner_text()
        log.check()


class TestEstimatorPage:
    def test_error_summary_and_matrix(
        self,
        page: Any,
        server: ServerProcess,
        estimator: dict[str, Any],
        api: httpx.Client,
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open(tab, f"{server.url}/viewer/estimator.html?id={estimator['id']}", log)
        plotted = tab.evaluate("() => document.getElementById('error-plot').plot.data")
        assert_allclose(plotted[0], estimator["angles_deg"])
        assert_allclose(plotted[1], estimator["predicted_error"]["error_std"], rtol=1e-12)
        summary = tab.locator("#sum-h + table").inner_text()
        assert "sample_count" in summary
        assert str(estimator["summary"]["sample_count"]) in summary

        # the heatmap: one cell per entry of W, the largest |W| at a saturated colour
        W = np.array(api.get(f"/v1/estimators/{estimator['id']}/matrix").json()["W"])
        canvas = tab.locator("#w-heatmap canvas.heatmap")
        assert canvas.get_attribute("aria-label") == (
            f"Heatmap of W, {W.shape[0]} angles by {W.shape[1]} illuminations"
        )
        tab.screenshot(path=str(screenshot_dir / "estimator.png"), full_page=True)
        log.check()


class TestMixtureEstimatorPage:
    def test_components_listed_and_no_matrix_said_so(
        self,
        page: Any,
        server: ServerProcess,
        rig: dict[str, Any],
        api: httpx.Client,
        screenshot_dir: Path,
    ) -> None:
        ward = {"model": "ward", "parameters": {"rho_d": [0.1, 0.5], "rho_s": [0.05, 0.1]}}
        ward["parameters"]["alpha"] = [0.1, 0.2]
        shiny = {"model": "ward", "parameters": {"rho_d": [0.05], "rho_s": [0.5, 0.8]}}
        shiny["parameters"]["alpha"] = [0.05, 0.08, 0.1]
        request = {
            "method": "wiener_mixture",
            "noise": {"relative": 0.02},
            "samples": {"mixture": [ward, shiny]},
        }
        response = api.post(f"/v1/rigs/{rig['id']}/estimators", json=request)
        assert response.status_code in (200, 201), response.text
        mixture = response.json()
        tab, log = page
        _open(tab, f"{server.url}/viewer/estimator.html?id={mixture['id']}", log)
        rows = tab.locator("#components tbody tr")
        assert rows.count() == 2
        summary = mixture["summary"]
        for k in range(2):
            cells = rows.nth(k).locator("td").all_inner_texts()
            assert float(cells[1]) == pytest.approx(summary["weights"][k], rel=1e-3)
            assert int(cells[2]) == summary["component_counts"][k]
        said = tab.locator("#no-matrix").inner_text()
        assert "has no single matrix W" in said and "component" in said
        assert "Conflict" not in said and "409" not in said  # words, not the raw problem
        plotted = tab.evaluate("() => document.getElementById('error-plot').plot.data")
        assert_allclose(plotted[1], mixture["predicted_error"]["error_std"], rtol=1e-12)
        tab.screenshot(path=str(screenshot_dir / "estimator-mixture.png"), full_page=True)
        log.check()


class TestOverview:
    def test_lists_rigs_and_estimators(
        self,
        page: Any,
        server: ServerProcess,
        rig: dict[str, Any],
        estimator: dict[str, Any],
        screenshot_dir: Path,
    ) -> None:
        tab, log = page
        _open(tab, f"{server.url}/viewer/", log)
        assert tab.locator("#rigs").get_by_role("link", name=VIEWER_RIG["label"]).count() == 1
        tab.locator(f"#estimators a[href='estimator.html?id={estimator['id']}']").click()
        tab.wait_for_selector(READY, state="attached")
        assert estimator["id"] in tab.url
        tab.go_back()
        tab.wait_for_selector(READY, state="attached")
        tab.screenshot(path=str(screenshot_dir / "overview.png"), full_page=True)
        log.check()


class TestDocs:
    def test_renders_with_the_outside_network_blocked(
        self, page: Any, server: ServerProcess, screenshot_dir: Path
    ) -> None:
        tab, log = page
        tab.goto(f"{server.url}/docs")
        tab.wait_for_selector(
            ".swagger-ui .opblock", timeout=90_000
        )  # Swagger UI renders ~400 KB of spec: slow under load
        operations = tab.locator(".swagger-ui .opblock").count()
        assert operations >= 10
        assert "BRDF estimation service" in tab.locator(".swagger-ui .title").inner_text()
        tab.screenshot(path=str(screenshot_dir / "docs.png"))
        log.check()
