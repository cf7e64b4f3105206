// The rig page: its geometry drawn to scale and each illumination's l_i(theta) on the grid.
//
// l_i comes from the system matrix, H = s [l_1 .. l_m]^t (docs/method.md,
// 'The measurement model'): row i of H
// divided by the camera sensitivity s.

import { getAll, getJSON, pageParam } from "./api.js";
import { colour, fmt, h, keyValueTable, shortId, showError } from "./dom.js";
import { linePlot } from "./plot.js";
import { drawRig } from "./rigdraw.js";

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
    render(page, rig, system, estimators);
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
  const estimatorList =
    estimators.length === 0
      ? h("p", { class: "empty" }, "No estimator is trained for this rig yet.")
      : h(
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
      h("section", { class: "card", "aria-labelledby": "est-h" }, h("h2", { id: "est-h" }, "Estimators"), estimatorList),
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
