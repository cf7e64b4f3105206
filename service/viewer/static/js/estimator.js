// The estimator page: predicted error per angle, training summary, W as a heatmap and,
// for a mixture prior (wiener_mixture), its components. On a hemisphere rig the error
// and each column of W (what one illumination's pixel value adds to the field) are drawn
// over the disc of the rig's directions (fieldplot.js) instead.

import { getJSON, pageParam } from "./api.js";
import { colour, fmt, h, keyValueTable, showError } from "./dom.js";
import { fieldDisc } from "./fieldplot.js";
import { diverging, heatmap } from "./heatmap.js";
import { linePlot } from "./plot.js";

async function main() {
  const page = document.getElementById("page");
  const id = pageParam("id");
  if (!id) {
    showError(page, "No estimator given: open this page as estimator.html?id=<estimator id>.");
    return;
  }
  try {
    const estimator = await getJSON(`estimators/${encodeURIComponent(id)}`);
    const [rig, matrix] = await Promise.all([
      getJSON(`rigs/${encodeURIComponent(estimator.rig_id)}`),
      getJSON(`estimators/${encodeURIComponent(id)}/matrix`).catch((error) => ({ error })),
    ]);
    const directions =
      rig.domain === "hemisphere"
        ? (await getJSON(`rigs/${encodeURIComponent(rig.id)}/directions`)).directions
        : null;
    render(page, estimator, rig, matrix, directions);
  } catch (error) {
    showError(page, error);
  }
  document.body.dataset.ready = "true";
}

/** Flat members of the summary first; lists and objects shown apart. */
function splitSummary(summary) {
  const flat = {};
  const nested = {};
  for (const [key, value] of Object.entries(summary ?? {})) {
    if (value !== null && typeof value === "object") nested[key] = value;
    else flat[key] = value;
  }
  return [flat, nested];
}

/** The mixture's components, from the summary (labels, weights, counts) and means. */
function mixtureComponents(estimator) {
  const summary = estimator.summary ?? {};
  const source = estimator.components ?? summary.components;
  const list = Array.isArray(source) ? source : null;
  const weights = summary.weights ?? list?.map((c) => c.weight);
  if (!Array.isArray(weights)) return null;
  return weights.map((weight, k) => ({
    label: summary.component_labels?.[k] ?? list?.[k]?.label ?? `component ${k + 1}`,
    weight,
    count: summary.component_counts?.[k] ?? list?.[k]?.count ?? list?.[k]?.sample_count,
    condition: summary.component_conditions?.[k] ?? null,
    mean: list?.[k]?.mean ?? list?.[k]?.mu ?? null,
    errorStd: list?.[k]?.error_std ?? null,
  }));
}

function render(page, estimator, rig, matrix, directions) {
  document.title = `${estimator.method} estimator \u2014 BRDF viewer`;
  document.getElementById("title").textContent =
    `Estimator: ${estimator.method}${estimator.model ? ` (${estimator.model})` : ""}`;
  const subtitle = document.getElementById("subtitle");
  subtitle.replaceChildren(
    `id ${estimator.id} \u00b7 rig `,
    h("a", { href: `rig.html?id=${encodeURIComponent(rig.id)}` }, rig.label || rig.id),
  );

  const errorBox = h("div", { id: "error-plot" });
  const matrixBox = h("div", { id: "w-heatmap" });
  const [flat, nested] = splitSummary(estimator.summary);
  const facts = {
    method: estimator.method,
    kind: estimator.kind,
    m: estimator.m,
    n: estimator.n,
    noise: estimator.noise ? JSON.stringify(estimator.noise) : "none",
    "predicted RMSE": estimator.predicted_error?.predicted_rmse,
    trained: estimator.created_at,
    ...flat,
  };
  const components = mixtureComponents(estimator);
  const cards = [
    h(
      "section",
      { class: "card", "aria-labelledby": "err-h" },
      h("h2", { id: "err-h" }, `Predicted error standard deviation per ${directions ? "direction" : "angle"}`),
      h("p", { class: "sub" }, `Under the training prior and the noise model, for one estimated ${directions ? "reflectance field" : "BRDF"}.`),
      errorBox,
    ),
    h(
      "section",
      { class: "card", "aria-labelledby": "sum-h" },
      h("h2", { id: "sum-h" }, "Training summary"),
      keyValueTable(facts),
      Object.keys(nested).length
        ? h("details", { class: "values" }, h("summary", {}, "More of the summary"), h("pre", { class: "mono" }, JSON.stringify(nested, null, 1)))
        : null,
    ),
    h(
      "section",
      { class: "card", "aria-labelledby": "w-h" },
      h("h2", { id: "w-h" }, "W: the estimation matrix (\u03c1\u0302 = W v + b)"),
      h(
        "p",
        { class: "sub" },
        directions
          ? "Column j of W over the directions, seen from the camera: what a unit value of illumination j adds to the estimated field. Choose j:"
          : "Rows: grid angles; columns: illuminations. Hover for a value.",
      ),
      matrixBox,
    ),
  ];
  if (components) {
    const table = h(
      "table",
      { class: "data", id: "components" },
      h(
        "thead",
        {},
        h(
          "tr",
          {},
          ["Component", "Weight \u03c0\u2096", "Samples", "Condition of H C\u2096 H\u1d57 + R\u2099\u2099"].map((t) =>
            h("th", { scope: "col" }, t),
          ),
        ),
      ),
      h(
        "tbody",
        {},
        components.map((c, k) =>
          h(
            "tr",
            {},
            h("td", {}, h("span", { class: "swatch", style: `background:${colour(k)}` }), c.label),
            h("td", { class: "num" }, fmt(c.weight)),
            h("td", { class: "num" }, c.count ?? "\u2014"),
            h("td", { class: "num" }, fmt(c.condition)),
          ),
        ),
      ),
    );
    const meansBox = h("div", { id: "component-means" });
    cards.push(
      h(
        "section",
        { class: "card", "aria-labelledby": "mix-h" },
        h("h2", { id: "mix-h" }, `Mixture prior: ${components.length} components`),
        table,
        meansBox,
      ),
    );
    if (!directions && components.some((c) => Array.isArray(c.mean))) {
      queueMicrotask(() =>
        linePlot(meansBox, {
          x: estimator.angles_deg,
          series: components
            .map((c, k) => ({ label: `mean of ${c.label}`, values: c.mean, colour: colour(k) }))
            .filter((s) => Array.isArray(s.values)),
          yLabel: "mean BRDF \u03bc\u2096 (luminance factor)",
        }),
      );
    }
  }
  page.replaceChildren(h("div", { class: "grid2" }, cards));

  const std = estimator.predicted_error?.error_std;
  if (directions) {
    renderHemisphere(errorBox, matrixBox, directions, std, matrix, estimator);
    return;
  }
  if (Array.isArray(std)) {
    linePlot(errorBox, {
      x: estimator.angles_deg,
      series: [{ label: "error std", values: std, colour: colour(1) }],
      yLabel: "error std (luminance factor)",
      markers: [{ x: rig.view_deg, label: "mirror" }],
    });
  } else {
    errorBox.append(h("p", { class: "empty" }, "This estimator predicts no error per angle."));
  }

  if (matrix.error) {
    matrixBox.append(h("p", { class: "empty", id: "no-matrix" }, noMatrixMessage(estimator, matrix.error)));
  } else {
    heatmap(matrixBox, {
      rows: matrix.W,
      rowLabels: matrix.angles_deg.map((a) => `${fmt(a, 3)}\u00b0`),
      colLabels: matrix.W[0].map((_, j) => String(j + 1)),
      rowTitle: "\u03b8",
      colTitle: "illumination",
      label: `Heatmap of W, ${matrix.n} angles by ${matrix.m} illuminations`,
    });
    if (matrix.b?.some((value) => value !== 0)) {
      const bBox = h("div", { id: "b-plot" });
      matrixBox.append(h("h3", {}, "Offset b"), bBox);
      linePlot(bBox, { x: matrix.angles_deg, series: [{ label: "b", values: matrix.b, colour: colour(2) }], yLabel: "b", height: 180 });
    }
  }
}

/** The error and W of a hemisphere estimator over the disc of its directions. */
function renderHemisphere(errorBox, matrixBox, directions, std, matrix, estimator) {
  if (Array.isArray(std)) {
    fieldDisc(errorBox, { directions, values: std, size: 260, title: "error std (luminance factor)", label: "Predicted error standard deviation over the hemisphere, seen from above" });
  } else {
    errorBox.append(h("p", { class: "empty" }, "This estimator predicts no error per direction."));
  }
  if (matrix.error) {
    matrixBox.append(h("p", { class: "empty", id: "no-matrix" }, noMatrixMessage(estimator, matrix.error)));
    return;
  }
  const legend = h("div", { class: "legend", role: "group", "aria-label": "Column of W to draw" });
  const disc = h("div", { id: "w-column" });
  const buttons = matrix.W[0].map((_, j) => {
    const button = h("button", { type: "button", "aria-pressed": "false" }, String(j + 1));
    button.addEventListener("click", () => show(j));
    legend.append(button);
    return button;
  });
  function show(j) {
    buttons.forEach((b, k) => b.setAttribute("aria-pressed", String(k === j)));
    const values = matrix.W.map((row) => row[j]);
    const limit = Math.max(1e-300, ...values.map(Math.abs));
    fieldDisc(disc, { directions, values, range: [-limit, limit], colourMap: (t) => diverging(2 * t - 1), size: 260, title: `W column ${j + 1}`, label: `Column ${j + 1} of W over the hemisphere, seen from above` });
    disc.shown = { column: j, values };
  }
  matrixBox.append(legend, disc);
  show(0);
}

/** Why there is no W to draw, in words (never the raw problem). */
function noMatrixMessage(estimator, error) {
  if (error.status === 409) {
    // the service has no single W for estimators that are not one linear map
    return estimator.method === "wiener_mixture"
      ? "A mixture estimator has no single matrix W: each pixel's estimate is the posterior-weighted sum of " +
          "one W\u2096 v + b\u2096 per component (the components and their weights are listed below)."
      : `A ${estimator.method} estimator has no matrix W: it fits each pixel's BRDF on its own.`;
  }
  const status = error.status ? `HTTP ${error.status}` : "no answer";
  return `The matrix W could not be loaded (${status}); reload the page to try again.`;
}

main();
