// The rig page: its geometry drawn to scale and each illumination's l_i(theta) on the grid.
//
// l_i comes from the system matrix, H = s [l_1 .. l_m]^t (docs/method.md,
// 'The measurement model'): row i of H
// divided by the camera sensitivity s. A hemisphere rig (issue 18) is drawn in 3-D
// instead (rig3d.js: top and side views, one marker per light source), and its l_i are
// drawn over the disc of its directions (fieldplot.js), one illumination at a time.

import { getAll, getJSON, pageParam } from "./api.js";
import { colour, fmt, h, keyValueTable, shortId, showError } from "./dom.js";
import { fieldDisc } from "./fieldplot.js";
import { linePlot } from "./plot.js";
import { drawRig3d } from "./rig3d.js";
import { drawRig } from "./rigdraw.js";
import { angles } from "./sphere.js";

function describe(item, definition) {
  const spec = definition ?? {};
  if (item.kind === "source_array") {
    const a = spec.source_array ?? {};
    return `source array at ${fmt(item.nominal_deg)}\u00b0, ${fmt(a.distance_cm)} cm, ${item.sources.length} sources ${fmt(a.spacing_cm)} cm apart`;
  }
  if (item.kind === "point_sources") {
    return `${item.sources.length} point source${item.sources.length === 1 ? "" : "s"}, mean angle ${fmt(item.nominal_deg)}\u00b0`;
  }
  if (item.kind === "distant") return `distant light at ${fmt(item.nominal_deg)}\u00b0`;
  return `measured distribution (no positions), mean angle ${fmt(item.nominal_deg)}\u00b0`;
}

async function main() {
  const page = document.getElementById("page");
  const id = pageParam("id");
  if (!id) {
    showError(page, "No rig given: open this page as rig.html?id=<rig id> (see the overview).");
    return;
  }
  try {
    const [rig, system, estimators] = await Promise.all([
      getJSON(`rigs/${encodeURIComponent(id)}`),
      getJSON(`rigs/${encodeURIComponent(id)}/system-matrix`),
      getAll(`rigs/${encodeURIComponent(id)}/estimators`),
    ]);
    if (rig.domain === "hemisphere") {
      const domain = await getJSON(`rigs/${encodeURIComponent(id)}/directions`);
      renderHemisphere(page, rig, system, estimators, domain);
    } else {
      render(page, rig, system, estimators);
    }
  } catch (error) {
    showError(page, error);
  }
  document.body.dataset.ready = "true";
}

function render(page, rig, system, estimators) {
  document.title = `${rig.label || "Rig"} \u2014 BRDF viewer`;
  document.getElementById("title").textContent = `Rig: ${rig.label || "(no label)"}`;
  document.getElementById("subtitle").textContent = `id ${rig.id}`;
  const geometry = rig.geometry ?? [];
  const definitions = rig.definition?.illuminations ?? [];

  const drawingBox = h("div", { id: "rig-drawing" });
  const legend = h("div", { class: "legend", role: "group", "aria-label": "Zoom the drawing" });
  const plotBox = h("div", { id: "light-plot" });
  const geometryCard = h(
    "section",
    { class: "card", "aria-labelledby": "geometry-h" },
    h("h2", { id: "geometry-h" }, "Geometry (incidence plane, to scale)"),
    h(
      "p",
      { class: "sub" },
      "The measured point at the origin, the surface normal +z, the camera at \u2212view. " +
        "Each dot is one point source; choose an illumination to zoom to its sources.",
    ),
    legend,
    drawingBox,
  );
  const plotCard = h(
    "section",
    { class: "card", "aria-labelledby": "plot-h" },
    h("h2", { id: "plot-h" }, "Light distributions l\u1d62(\u03b8) on the grid"),
    h("p", { class: "sub" }, `Row i of H divided by the sensitivity s = ${fmt(rig.sensitivity)}.`),
    plotBox,
  );
  page.replaceChildren(
    h(
      "div",
      { class: "grid2" },
      geometryCard,
      plotCard,
    ),
    h(
      "div",
      { class: "grid2" },
      h(
        "section",
        { class: "card", "aria-labelledby": "facts-h" },
        h("h2", { id: "facts-h" }, "Facts"),
        keyValueTable({
          illuminations: rig.m,
          "grid angles": rig.n,
          grid: `${fmt(rig.angles_deg[0])}\u00b0 .. ${fmt(rig.angles_deg[rig.angles_deg.length - 1])}\u00b0`,
          "view (deg)": rig.view_deg,
          sensitivity: rig.sensitivity,
          "condition number of H": rig.condition_number,
          registered: rig.created_at,
        }),
      ),
      h("section", { class: "card", "aria-labelledby": "est-h" }, h("h2", { id: "est-h" }, "Estimators"), estimatorList(estimators)),
    ),
  );

  const drawing = drawRig(drawingBox, rig);
  const buttons = [];
  const press = (active) => buttons.forEach((b, j) => b.setAttribute("aria-pressed", String(j === active)));
  const whole = h("button", { type: "button", "aria-pressed": "true" }, "Whole rig");
  whole.addEventListener("click", () => {
    drawing.zoomTo(null);
    press(0);
  });
  buttons.push(whole);
  legend.append(whole);
  geometry.forEach((item, i) => {
    const button = h(
      "button",
      { type: "button", "aria-pressed": "false", title: describe(item, definitions[i]) },
      h("span", { class: "swatch", style: `background:${colour(i)}` }),
      `${i + 1}: ${describe(item, definitions[i])}`,
    );
    button.addEventListener("click", () => {
      drawing.zoomTo(i);
      press(i + 1);
    });
    buttons.push(button);
    legend.append(button);
  });

  const s = rig.sensitivity || 1;
  linePlot(plotBox, {
    x: system.angles_deg,
    series: system.H.map((row, i) => ({
      label: `l${i + 1}`,
      values: row.map((value) => value / s),
      colour: colour(i),
    })),
    yLabel: "irradiance per grid angle",
    ariaLabel: "Light distribution of each illumination against the incidence angle",
    markers: [{ x: rig.view_deg, label: "mirror" }],
    height: 300,
  });
}

main();

function estimatorList(estimators) {
  if (estimators.length === 0) return h("p", { class: "empty" }, "No estimator is trained for this rig yet.");
  return h(
    "ul",
    {},
    estimators.map((e) =>
      h(
        "li",
        {},
        h("a", { href: `estimator.html?id=${encodeURIComponent(e.id)}` }, `${e.method} ${shortId(e.id)}`),
        ` \u2014 predicted RMSE ${fmt(e.predicted_error?.predicted_rmse)}`,
      ),
    ),
  );
}

/** The page of a hemisphere rig: the rig in 3-D and each l_i over the disc. */
function renderHemisphere(page, rig, system, estimators, domain) {
  document.title = `${rig.label || "Rig"} \u2014 BRDF viewer`;
  document.getElementById("title").textContent = `Rig: ${rig.label || "(no label)"}`;
  document.getElementById("subtitle").textContent = `id ${rig.id} \u00b7 hemisphere rig`;
  const drawingBox = h("div", { id: "rig-drawing" });
  const legend = h("div", { class: "legend", role: "group", "aria-label": "Show the light distribution of one illumination" });
  const discBox = h("div", { id: "light-field" });
  const camera = rig.definition.camera ?? {};
  page.replaceChildren(
    h(
      "section",
      { class: "card", "aria-labelledby": "geometry-h" },
      h("h2", { id: "geometry-h" }, "Geometry in 3-D (top and side views)"),
      h(
        "p",
        { class: "sub" },
        "The measured point at the origin, the object's surface z = 0, the camera's direction dashed. " +
          "Each dot is one LED at its position (to scale), each diamond a directional light on the dome " +
          "in its direction; grey dots are the domain's directions. Click a light for its distribution.",
      ),
      drawingBox,
    ),
    h(
      "div",
      { class: "grid2" },
      h(
        "section",
        { class: "card", "aria-labelledby": "plot-h" },
        h("h2", { id: "plot-h" }, "Light distribution l\u1d62(\u03c9) over the directions"),
        h("p", { class: "sub" }, `Row i of H divided by the sensitivity s = ${fmt(rig.sensitivity)}, over the disc seen from the camera.`),
        legend,
        discBox,
      ),
      h(
        "section",
        { class: "card", "aria-labelledby": "facts-h" },
        h("h2", { id: "facts-h" }, "Facts"),
        keyValueTable({
          illuminations: rig.m,
          directions: rig.n,
          "camera direction": (camera.direction ?? [0, 0, 1]).map((c) => fmt(c, 4)).join(", "),
          "pixel size (cm)": camera.pixel_size_cm ?? "none (every pixel sees the same lights)",
          sensitivity: rig.sensitivity,
          "condition number of H": rig.condition_number,
          registered: rig.created_at,
        }),
        h("h2", { id: "est-h" }, "Estimators"),
        estimatorList(estimators),
      ),
    ),
  );
  const drawing = drawRig3d(drawingBox, rig, { directions: domain.directions });
  const s = rig.sensitivity || 1;
  const buttons = [];
  function show(i) {
    buttons.forEach((b, j) => b.setAttribute("aria-pressed", String(j === i)));
    const values = system.H[i].map((value) => value / s);
    fieldDisc(discBox, {
      directions: domain.directions,
      values,
      size: 260,
      title: `l${i + 1}`,
      label: `Light distribution of illumination ${i + 1} over the hemisphere, seen from above`,
      describe: (k) => {
        const { azimuth, elevation } = angles(domain.directions[k]);
        return `azimuth ${fmt(azimuth, 3)}\u00b0, elevation ${fmt(elevation, 3)}\u00b0: l = ${fmt(values[k], 4)}`;
      },
    });
    discBox.shown = { illumination: i, values };
  }
  system.H.forEach((_, i) => {
    const button = h("button", { type: "button", "aria-pressed": "false" }, h("span", { class: "swatch", style: `background:${colour(i)}` }), `${i + 1}`);
    button.addEventListener("click", () => show(i));
    buttons.push(button);
    legend.append(button);
  });
  for (const view of [drawing.top, drawing.side]) {
    view.addEventListener("click", (event) => {
      const marker = event.target.closest(".led");
      if (marker) show(Number(marker.dataset.illumination));
    });
  }
  if (drawing.unplaced.length) {
    drawingBox.append(
      h("p", { class: "sub" }, `Measured illuminations (no position to draw): ${drawing.unplaced.map((u) => u.illumination + 1).join(", ")}.`),
    );
  }
  show(0);
}
