// The object page: a deep-zoom view of a stored object relit under a virtual light.
//
// Tiles come from GET /v1/objects/{id}/tiles/{level}/{col}/{row}.png?light=...; the light
// is the one of the rig's kind (objectlight.js): on an in-plane rig its first illumination
// moved to the direction theta chosen with the slider or the half-sphere, on a hemisphere
// rig a directional light dragged over the disc. Clicking the image plots what was
// estimated there (GET /v1/objects/{id}/pixels/{x},{y}): the BRDF against the angle with
// its predicted error band, or on a hemisphere rig the reflectance field over the disc
// with its predicted error (fieldplot.js, on GET /v1/rigs/{id}/directions); a second click
// adds a point to compare.
//
// A change of light, layer or exposure loads a second image on top of the first and
// removes the first once every tile of the second is drawn, so the view never goes blank;
// the time from the input to that moment is the repaint time shown (and kept on
// document.body.dataset.repaintMs for the browser tests).

import { apiKey, authHeaders, getJSON, pageParam } from "./api.js";
import { colour, fmt, h, keyValueTable, showError } from "./dom.js";
import { fieldPlot } from "./fieldplot.js";
import {
  actualPixels,
  chooseDrawer,
  crispWhenMagnified,
  exactTilesWhenPixelAligned,
  OSD,
} from "./deepzoom.js";
import { discLight, planeLight } from "./objectlight.js";
import { iiifBase, tileUrl } from "./objects.js";
import { linePlot } from "./plot.js";

const LAYER_NAMES = {
  relit: "Relit (virtual light)",
  brdf: "BRDF at one angle",
  residual: "Fit residual",
  converged: "Fit converged",
  class: "Class map",
  uncertainty: "Uncertainty (predicted error)",
  normals: "Normals ((n + 1)/2 as RGB)",
  albedo: "Albedo",
};

async function main() {
  const page = document.getElementById("page");
  const id = pageParam("id");
  if (!id) {
    showError(page, "No object given: open this page as object.html?id=<object id>.");
    return;
  }
  try {
    const object = await getJSON(`objects/${encodeURIComponent(id)}`);
    const [rig, estimator] = await Promise.all([
      getJSON(`rigs/${encodeURIComponent(object.rig_id)}`),
      getJSON(`estimators/${encodeURIComponent(object.estimator_id)}`),
    ]);
    const directions =
      rig.domain === "hemisphere"
        ? (await getJSON(`rigs/${encodeURIComponent(rig.id)}/directions`)).directions
        : null;
    render(page, object, rig, estimator, directions);
  } catch (error) {
    showError(page, error);
    document.body.dataset.ready = "true";
  }
}

function render(page, object, rig, estimator, directions) {
  const label = object.label || "(no label)";
  document.title = `${label} \u2014 BRDF viewer`;
  document.getElementById("title").textContent = `Object: ${label}`;
  document.getElementById("subtitle").replaceChildren(
    `${object.width} \u00d7 ${object.height} px, ${object.channels} channel${object.channels > 1 ? "s" : ""}, m = ${object.m} \u00b7 estimator `,
    h("a", { href: `estimator.html?id=${encodeURIComponent(estimator.id)}` }, estimator.method),
    " \u00b7 rig ",
    h("a", { href: `rig.html?id=${encodeURIComponent(rig.id)}` }, rig.label || rig.id.slice(0, 12)),
  );
  const angles = estimator.angles_deg ?? [];
  const state = {
    layer: "relit",
    angle: angles[Math.floor(angles.length / 2)],
    stops: 0,
    points: [],
  };
  const light = (directions ? discLight : planeLight)(rig, (started) => {
    reload(started);
    if (directions) drawPoints(); // the light's mark on the fields
  });

  // -- the controls ------------------------------------------------------------------
  const exposure = h("input", { type: "range", id: "exposure", min: -4, max: 4, step: 0.5, value: 0 });
  const exposureOut = h("output", { for: "exposure" }, "auto");
  const layerSelect = h(
    "select",
    { id: "layer" },
    // on a hemisphere rig there are no grid angles for the layer of the BRDF at one angle
    object.layers
      .filter((name) => !(directions && name === "brdf"))
      .map((name) => h("option", { value: name }, LAYER_NAMES[name] ?? name)),
  );
  const angleSelect = h(
    "select",
    { id: "layer-angle", disabled: true },
    angles.map((a) => h("option", { value: a, selected: a === state.angle }, `${fmt(a)}\u00b0`)),
  );
  const status = h("p", { class: "status", id: "status", "aria-live": "polite" }, "\u00a0");
  const save = h("button", { type: "button", class: "primary", id: "save-png" }, "Save view as PNG");
  const actual = h("button", { type: "button", class: "secondary", id: "actual-pixels" }, "1:1 pixels");
  const clear = h("button", { type: "button", class: "secondary", id: "clear-points" }, "Clear points");
  const xInput = h("input", { type: "number", id: "pick-x", min: 0, max: object.width - 1, value: 0, style: "width:6em" });
  const yInput = h("input", { type: "number", id: "pick-y", min: 0, max: object.height - 1, value: 0, style: "width:6em" });
  const pickForm = h(
    "form",
    { id: "pick-form" },
    h("label", { for: "pick-x" }, "Column x ", xInput),
    h("label", { for: "pick-y" }, "Row y ", yInput),
    h("button", { type: "submit", class: "secondary" }, "Inspect pixel"),
  );
  const osdBox = h("div", { id: "osd", role: "application", "aria-label": `Deep-zoom view of ${label}; click a point to plot its BRDF` });
  const what = directions ? "reflectance field" : "BRDF";
  const plotBox = h("div", { id: directions ? "field-plot" : "brdf-plot" }, h("p", { class: "empty" }, `Click the image (or inspect a pixel) to plot the ${what} there; a second click compares two points.`));
  const pointInfo = h("div", { id: "point-info" });

  const iiifLink = h("a", { id: "iiif-link" }, "this view as a IIIF image");
  const updateIiif = () => {
    // auto exposure, as the tiles here: an image service's own default is the capture's
    const view = state.layer === "relit"
      ? { light: light.spec(), scale: "auto" }
      : { layer: state.layer, angle_deg: state.angle, scale: "auto" };
    const base = iiifBase(object, view);
    iiifLink.href = `iiif.html?url=${encodeURIComponent(`${base}/info.json`)}`;
    iiifLink.title = base;
  };
  updateIiif();
  const controls = h(
    "div",
    { class: "controls" },
    light.element,
    h(
      "fieldset",
      {},
      h("legend", {}, "Display"),
      h("label", { for: "exposure" }, "Exposure (stops from auto) ", exposureOut),
      exposure,
      h("label", { for: "layer" }, "Layer "),
      layerSelect,
      directions ? null : h("label", { for: "layer-angle" }, "Angle of the BRDF layer "),
      directions ? null : angleSelect,
    ),
    h("div", {}, save, " ", actual),
    status,
    h(
      "p",
      { class: "sub" },
      "IIIF Image API: ",
      iiifLink,
      " (the base URI opens in Mirador, Universal Viewer and other IIIF viewers).",
    ),
  );
  page.replaceChildren(
    object.warnings?.length ? h("div", { class: "error", role: "note" }, object.warnings.join(" ")) : "",
    h("div", { class: "object-layout" }, osdBox, controls),
    h(
      "section",
      { class: "card", "aria-labelledby": "brdf-h", style: "margin-top:1rem" },
      h("h2", { id: "brdf-h" }, directions ? "Reflectance field at a point" : "BRDF at a point"),
      directions
        ? h("p", { class: "sub" }, "The estimated field f(\u03c9) = \u03c1 max(0, n \u00b7 \u03c9) over the rig's directions, seen from the camera like the light disc, with the predicted error beside it where the method gives one; n is the pixel's normal. Both points share each colour scale.")
        : null,
      h("div", { style: "display:flex;gap:1rem;flex-wrap:wrap;align-items:end" }, pickForm, clear),
      plotBox,
      pointInfo,
    ),
  );

  // -- the deep-zoom view ------------------------------------------------------------
  const query = () => {
    const q = { layer: state.layer === "relit" ? undefined : state.layer };
    if (state.layer === "relit") q.light = JSON.stringify(light.spec());
    if (state.layer === "brdf") q.angle_deg = state.angle;
    if (state.stops !== 0) q.gain = 2 ** state.stops;
    return q;
  };
  const tileSource = (q) => ({
    width: object.width,
    height: object.height,
    tileSize: object.tile_size,
    tileOverlap: 0,
    minLevel: 0,
    maxLevel: object.max_level,
    getTileUrl: (level, x, y) => tileUrl(object, level, x, y, q),
  });
  const viewer = OSD({
    element: osdBox,
    prefixUrl: "vendor/openseadragon/images/",
    drawer: chooseDrawer(),
    showNavigator: true,
    navigatorPosition: "BOTTOM_RIGHT",
    gestureSettingsMouse: { clickToZoom: false },
    gestureSettingsTouch: { clickToZoom: false },
    loadTilesWithAjax: Boolean(apiKey()),
    ajaxHeaders: authHeaders(),
    maxZoomPixelRatio: 8,
    // at 1:1 and beyond draw the full-resolution tiles (OSD's default 0.5 would show the
    // level below, enlarged, down to half a tile pixel per screen pixel)
    minPixelRatio: 0.9,
    // the image being replaced stays on screen: load the level needed at once, not the
    // blurry lower levels first
    immediateRender: true,
    blendTime: 0,
    crossOriginPolicy: false,
  });
  osdBox.viewer = viewer;
  exactTilesWhenPixelAligned(viewer);
  crispWhenMagnified(viewer);
  viewer.world.addOnceHandler("add-item", (event) => {
    const ready = () => {
      document.body.dataset.ready = "true";
      Object.assign(document.body.dataset, light.snapshot());
      document.body.dataset.query = JSON.stringify(query());
    };
    if (event.item.getFullyLoaded()) ready();
    else event.item.addOnceHandler("fully-loaded-change", ready);
  });
  viewer.addTiledImage({ tileSource: tileSource(query()), index: 0 });

  let loading = null; // {item, started}
  let queued = null; // time of the newest input waiting for the current load
  const repaints = [];
  function reload(started = performance.now()) {
    if (loading) {
      queued = queued ?? started;
      return;
    }
    document.body.dataset.repainting = "true";
    updateIiif();
    const wanted = query();
    const key = JSON.stringify(wanted);
    loading = { item: null, started, key, snapshot: light.snapshot() };
    viewer.addTiledImage({
      tileSource: tileSource(wanted),
      index: viewer.world.getItemCount(),
      success: ({ item }) => {
        loading.item = item;
        const finish = () => {
          // wait for the frame that draws it, then drop the image below
          requestAnimationFrame(() => {
            while (viewer.world.getItemCount() > 1) viewer.world.removeItem(viewer.world.getItemAt(0));
            requestAnimationFrame(() => {
              const ms = performance.now() - loading.started;
              repaints.push(ms);
              document.body.dataset.repaintMs = ms.toFixed(1);
              document.body.dataset.repaints = String(repaints.length);
              Object.assign(document.body.dataset, loading.snapshot);
              document.body.dataset.query = loading.key;
              status.textContent = `Repainted in ${ms.toFixed(0)} ms`;
              loading = null;
              delete document.body.dataset.repainting;
              if (queued !== null) {
                const next = queued;
                queued = null;
                reload(next);
              }
            });
          });
        };
        if (item.getFullyLoaded()) finish();
        else item.addOnceHandler("fully-loaded-change", finish);
      },
      error: (event) => {
        loading = null;
        status.textContent = `The tiles could not be loaded: ${event.message}`;
      },
    });
  }

  // -- light, exposure, layer --------------------------------------------------------
  exposure.addEventListener("input", () => {
    state.stops = Number(exposure.value);
    exposureOut.textContent = state.stops === 0 ? "auto" : `auto ${state.stops > 0 ? "+" : ""}${state.stops}`;
    reload();
  });
  layerSelect.addEventListener("change", () => {
    state.layer = layerSelect.value;
    angleSelect.disabled = state.layer !== "brdf";
    light.setEnabled(state.layer === "relit");
    reload();
  });
  angleSelect.addEventListener("change", () => {
    state.angle = Number(angleSelect.value);
    reload();
  });

  // -- points and their BRDFs --------------------------------------------------------
  async function pick(x, y) {
    if (!(x >= 0 && y >= 0 && x < object.width && y < object.height)) return;
    if (state.points.length >= 2) clearPoints();
    const letter = state.points.length === 0 ? "A" : "B";
    const marker = h("div", { class: "point-marker", title: `point ${letter}: ${x}, ${y}`, style: `width:14px;height:14px;border-radius:50%;border:2px solid #fff;background:${colour(state.points.length)};box-shadow:0 0 0 1px #000;color:#fff;font-size:9px;text-align:center;line-height:14px` }, letter);
    const item = viewer.world.getItemAt(0);
    viewer.addOverlay({ element: marker, location: item.imageToViewportCoordinates(x + 0.5, y + 0.5), placement: OSD.Placement.CENTER });
    const entry = { x, y, letter, marker, data: null };
    state.points.push(entry);
    try {
      entry.data = await getJSON(`objects/${encodeURIComponent(object.id)}/pixels/${x},${y}`);
    } catch (error) {
      showError(pointInfo, error);
      return;
    }
    drawPoints();
  }
  function clearPoints() {
    for (const p of state.points) viewer.removeOverlay(p.marker);
    state.points = [];
    plotBox.replaceChildren(h("p", { class: "empty" }, "No point chosen."));
    pointInfo.replaceChildren();
  }
  function drawPoints() {
    const ready = state.points.filter((p) => p.data);
    if (ready.length === 0) return;
    if (directions) drawFields(ready);
    else drawBrdfs(ready);
    pointInfo.replaceChildren(
      ...ready.map((p) =>
        keyValueTable(
          {
            point: `${p.letter}: x = ${p.x}, y = ${p.y}`,
            "pixel values v": p.data.v.map((row) => row.map((value) => fmt(value, 4)).join(", ")).join(" | "),
            ...(directions ? pixelShape(p.data) : {}),
            ...(p.data.parameters ?? {}),
            ...(p.data.extra ?? {}),
          },
        ),
      ),
    );
    document.body.dataset.points = String(ready.length);
  }
  function drawFields(ready) {
    const finite = (rows) => rows.flat().filter(Number.isFinite);
    const span = (values) => (values.length ? [Math.min(0, ...values), Math.max(1e-12, ...values)] : undefined);
    const stds = ready.map((p) => (Array.isArray(p.data.error_std) ? p.data.error_std : null));
    const range = span(finite(ready.map((p) => fieldOf(p.data))));
    const stdRange = span(finite(stds.filter(Boolean)));
    const boxes = ready.map((p, k) => {
      const box = h("div", { class: "field-point", "data-point": p.letter });
      const marks = [{ direction: light.direction(), label: "light", colour: "#e69f00" }];
      const normal = pixelNormal(p.data);
      if (normal) marks.push({ direction: normal, label: "n", colour: "#000" });
      const values = fieldOf(p.data);
      if (values.length !== directions.length) {
        box.append(h("p", { class: "error" }, `The field at ${p.letter} has ${values.length} values, the rig ${directions.length} directions.`));
        return box;
      }
      fieldPlot(box, { directions, values, std: stds[k], range, stdRange, marks, label: `${p.letter} (${p.x}, ${p.y})` });
      return box;
    });
    plotBox.replaceChildren(...boxes);
    plotBox.fields = boxes.map((box) => box.field);
  }
  function drawBrdfs(ready) {
    const series = ready.map((p, k) => {
      const { brdf, error_std: std } = p.data;
      const s = { label: `${p.letter} (${p.x}, ${p.y})`, values: brdf, colour: colour(k) };
      if (Array.isArray(std)) {
        s.band = { upper: brdf.map((b, i) => b + std[i]), lower: brdf.map((b, i) => b - std[i]) };
      }
      return s;
    });
    linePlot(plotBox, {
      x: ready[0].data.angles_deg,
      series,
      yLabel: "BRDF (luminance factor)",
      ariaLabel: "Estimated BRDF against the incidence angle at the chosen points, with \u00b11 standard deviation bands",
      markers: [{ x: rig.view_deg, label: "mirror" }],
      height: 280,
    });
  }
  viewer.addHandler("canvas-click", (event) => {
    if (!event.quick) return;
    const item = viewer.world.getItemAt(viewer.world.getItemCount() - 1);
    const p = item.viewerElementToImageCoordinates(event.position);
    pick(Math.floor(p.x), Math.floor(p.y));
  });
  pickForm.addEventListener("submit", (event) => {
    event.preventDefault();
    pick(Number(xInput.value), Number(yInput.value));
  });
  clear.addEventListener("click", clearPoints);

  // -- view tools --------------------------------------------------------------------
  actual.addEventListener("click", () => actualPixels(viewer));
  save.addEventListener("click", () => {
    viewer.drawer.canvas.toBlob((blob) => {
      const link = h("a", {
        href: URL.createObjectURL(blob),
        download: `${(object.label || object.id.slice(0, 12)).replace(/[^\w.-]+/g, "_")}-${state.layer}-${light.name()}.png`,
      });
      document.body.append(link);
      link.click();
      setTimeout(() => {
        URL.revokeObjectURL(link.href);
        link.remove();
      }, 1000);
    }, "image/png");
  });
}

/** A hemisphere pixel's field on the rig's directions. */
function fieldOf(data) {
  return data.field ?? [];
}

/** A hemisphere pixel's unit normal ([x, y, z], or null where the answer has none). */
function pixelNormal(data) {
  const normal = data.normal ?? data.normals;
  if (!Array.isArray(normal)) return null;
  return Array.isArray(normal[0]) ? normal[0] : normal;
}

/** The shape facts of a hemisphere pixel: its normal (and tilt) and albedo. */
function pixelShape(data) {
  const normal = pixelNormal(data);
  const facts = {};
  if (normal) {
    facts["normal n"] = normal.map((c) => fmt(c, 4)).join(", ");
    facts["tilt from +z (deg)"] = fmt((Math.acos(Math.min(1, Math.max(-1, normal[2]))) * 180) / Math.PI, 3);
  }
  if (Array.isArray(data.albedo)) facts.albedo = data.albedo.map((a) => fmt(a, 4)).join(", ");
  else if (typeof data.albedo === "number") facts.albedo = data.albedo;
  return facts;
}

main();
