// A function on the hemisphere's directions drawn over the disc (sphere.js: the camera's
// view of the hemisphere, x right, y up): each canvas pixel of the disc shows the value of
// the domain direction nearest to it (the direction's Voronoi cell), on a sequential
// colour scale with its colour bar. `fieldPlot` draws a pixel's reflectance field
// f(w) = rho max(0, n . w) this way and, where the method gives it, the predicted error's
// standard deviation beside it on its own scale; the pixel's normal and the virtual light
// are marked. Hovering reads the value (and its std) of the direction under the pointer;
// a collapsed table holds every direction's values (the view from above squeezes the
// cells near the horizon to less than a pixel).

import { fmt, h, valuesTable } from "./dom.js";
import { angles, fromDisc } from "./sphere.js";

/** Viridis at 9 stops (matplotlib's), interpolated linearly. */
const VIRIDIS = [
  [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
  [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
];

/** The colour [r, g, b] of t in [0, 1] (clamped). */
export function viridis(t) {
  const s = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (VIRIDIS.length - 1);
  const k = Math.min(VIRIDIS.length - 2, Math.floor(s));
  const f = s - k;
  return VIRIDIS[k].map((c, j) => Math.round(c + (VIRIDIS[k + 1][j] - c) * f));
}

/**
 * The index of the nearest direction of `directions` (unit vectors) to any unit vector:
 * a 3-D bucket grid of cell size `cell`; a hit within one cell is exact (every nearer
 * direction lies in the 27 cells around), else every direction is searched.
 */
export function nearestIndex(directions) {
  const n = directions.length;
  const cell = Math.min(0.5, 2.5 * Math.sqrt((2 * Math.PI) / Math.max(n, 1)));
  const key = (i, j, k) => `${i},${j},${k}`;
  const buckets = new Map();
  directions.forEach((w, index) => {
    const name = key(...w.map((c) => Math.floor(c / cell)));
    if (!buckets.has(name)) buckets.set(name, []);
    buckets.get(name).push(index);
  });
  const distance2 = (w, v) => (w[0] - v[0]) ** 2 + (w[1] - v[1]) ** 2 + (w[2] - v[2]) ** 2;
  return (v) => {
    const [i, j, k] = v.map((c) => Math.floor(c / cell));
    let best = -1;
    let bestD = Infinity;
    for (let a = i - 1; a <= i + 1; a += 1) {
      for (let b = j - 1; b <= j + 1; b += 1) {
        for (let c = k - 1; c <= k + 1; c += 1) {
          for (const index of buckets.get(key(a, b, c)) ?? []) {
            const d = distance2(directions[index], v);
            if (d < bestD) [best, bestD] = [index, d];
          }
        }
      }
    }
    if (bestD <= cell * cell) return best;
    for (let index = 0; index < n; index += 1) {
      const d = distance2(directions[index], v);
      if (d < bestD) [best, bestD] = [index, d];
    }
    return best;
  };
}

/** Per canvas pixel of a disc of `size` px, the nearest direction's index (-1 outside). */
function cellsOf(directions, size) {
  const nearest = nearestIndex(directions);
  const cells = new Int32Array(size * size).fill(-1);
  const r = size / 2;
  for (let row = 0; row < size; row += 1) {
    for (let col = 0; col < size; col += 1) {
      const u = (col + 0.5 - r) / r;
      const v = (r - row - 0.5) / r;
      if (u * u + v * v <= 1) cells[row * size + col] = nearest(fromDisc(u, v));
    }
  }
  return cells;
}

const CELLS = new WeakMap();

/** The disc's cells for a directions array (computed once per array and size). */
function cachedCells(directions, size) {
  let bySize = CELLS.get(directions);
  if (!bySize) CELLS.set(directions, (bySize = new Map()));
  if (!bySize.has(size)) bySize.set(size, cellsOf(directions, size));
  return bySize.get(size);
}

/** A vertical colour bar of `height` px in all, its labels inside that height. */
function colourBar(range, total, map) {
  const height = Math.max(40, total - 36);
  const bar = h("canvas", { width: 14, height, class: "field-bar", style: `width:14px;height:${height}px` });
  const ctx = bar.getContext("2d");
  for (let y = 0; y < height; y += 1) {
    const [r, g, b] = map(1 - y / (height - 1));
    ctx.fillStyle = `rgb(${r},${g},${b})`;
    ctx.fillRect(0, y, 14, 1);
  }
  return h(
    "div",
    { class: "colorbar", style: `height:${total}px` },
    h("span", {}, fmt(range[1], 3)),
    bar,
    h("span", {}, fmt(range[0], 3)),
  );
}

/**
 * Draw `values` (one per direction) over the disc into `container`.
 *
 * @param {HTMLElement} container
 * @param {object} spec  directions ([[x, y, z], ...] unit), values (n), range ([lo, hi],
 *   default [min(0, min), max]), size (px, default 220), label (aria), title,
 *   marks ([{direction, label, colour}]), describe(index): text of the hover read-out,
 *   colourMap (t in [0, 1] -> [r, g, b], default viridis).
 * @returns {HTMLCanvasElement} the disc (with .range, .cells, .size for tests).
 */
export function fieldDisc(container, spec) {
  const size = spec.size ?? 220;
  const { directions, values } = spec;
  const finite = values.filter(Number.isFinite);
  const range = spec.range ?? [Math.min(0, ...finite), Math.max(1e-12, ...finite)];
  const span = range[1] - range[0] || 1;
  const cells = cachedCells(directions, size);
  const canvas = h("canvas", { class: "field-disc", width: size, height: size, role: "img", "aria-label": spec.label ?? "values over the hemisphere" });
  const ctx = canvas.getContext("2d");
  const image = ctx.createImageData(size, size);
  const map = spec.colourMap ?? viridis;
  const colours = values.map((value) => map((value - range[0]) / span));
  for (let p = 0; p < cells.length; p += 1) {
    const index = cells[p];
    if (index < 0) continue;
    const [r, g, b] = colours[index];
    image.data.set([r, g, b, 255], 4 * p);
  }
  ctx.putImageData(image, 0, 0);
  ctx.strokeStyle = "#8c959f";
  ctx.beginPath();
  ctx.arc(size / 2, size / 2, size / 2 - 0.5, 0, 2 * Math.PI);
  ctx.stroke();
  for (const mark of spec.marks ?? []) {
    const x = size / 2 + (size / 2) * mark.direction[0];
    const y = size / 2 - (size / 2) * mark.direction[1];
    ctx.strokeStyle = "#fff";
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.arc(x, y, 6, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.strokeStyle = mark.colour ?? "#000";
    ctx.lineWidth = 1.5;
    ctx.stroke();
    // dark text on a white halo: readable on every colour of the scale
    ctx.font = "bold 11px system-ui, sans-serif";
    ctx.textAlign = x > size * 0.75 ? "right" : "left";
    const tx = x > size * 0.75 ? x - 8 : x + 8;
    ctx.lineWidth = 3;
    ctx.strokeStyle = "#fff";
    ctx.strokeText(mark.label, tx, y - 6);
    ctx.fillStyle = "#000";
    ctx.fillText(mark.label, tx, y - 6);
  }
  Object.assign(canvas, { range, cells, size });
  const readout = h("div", { class: "tooltip", "aria-live": "polite" }, "\u00a0");
  canvas.addEventListener("mousemove", (event) => {
    const box = canvas.getBoundingClientRect();
    const col = Math.floor(((event.clientX - box.left) * size) / box.width);
    const row = Math.floor(((event.clientY - box.top) * size) / box.height);
    const index = col >= 0 && row >= 0 && col < size && row < size ? cells[row * size + col] : -1;
    readout.textContent = index < 0 ? "\u00a0" : (spec.describe ?? ((k) => fmt(values[k], 4)))(index);
  });
  container.replaceChildren(
    h("div", { class: "field-title" }, spec.title ?? ""),
    h("div", { class: "heatmap-wrap" }, canvas, colourBar(range, size, map)),
    readout,
  );
  return canvas;
}

/**
 * A pixel's reflectance field over the hemisphere and, when `std` is given, its predicted
 * error beside it. Both discs share the directions' cells; the data drawn is kept on
 * `container.field` ({values, std, range, stdRange}) for the browser tests.
 *
 * @param {HTMLElement} container
 * @param {object} spec  directions, values, std (n or null), range (shared by several
 *   pixels, optional), marks, label (e.g. the pixel's name).
 */
export function fieldPlot(container, spec) {
  const { directions, values, std } = spec;
  const where = (k) => {
    const { azimuth, elevation } = angles(directions[k]);
    return `azimuth ${fmt(azimuth, 3)}\u00b0, elevation ${fmt(elevation, 3)}\u00b0`;
  };
  const describe = (k) =>
    `${where(k)}: f = ${fmt(values[k], 4)}${Array.isArray(std) ? ` \u00b1 ${fmt(std[k], 3)}` : ""}`;
  const fieldBox = h("div", { class: "field-part" });
  const stdBox = h("div", { class: "field-part" });
  const field = fieldDisc(fieldBox, {
    directions,
    values,
    range: spec.range,
    marks: spec.marks,
    title: `${spec.label ?? ""} reflectance field f(\u03c9)`,
    label: `Reflectance field of ${spec.label ?? "the pixel"} over the hemisphere, seen from above`,
    describe,
  });
  let stdRange = null;
  if (Array.isArray(std)) {
    const uncertainty = fieldDisc(stdBox, {
      directions,
      values: std,
      range: spec.stdRange,
      marks: spec.marks,
      title: "\u00b1 1 std (predicted error)",
      label: `Predicted error (one standard deviation) of ${spec.label ?? "the pixel"}'s field`,
      describe,
    });
    stdRange = uncertainty.range;
  } else {
    stdBox.append(h("p", { class: "empty" }, "This method gives no uncertainty."));
  }
  const directionAngles = directions.map(angles);
  const columns = [directionAngles.map((a) => a.azimuth), directionAngles.map((a) => a.elevation), values];
  const headers = ["azimuth (deg)", "elevation (deg)", "f"];
  if (Array.isArray(std)) {
    columns.push(std);
    headers.push("\u00b1 1 std");
  }
  container.replaceChildren(
    h("div", { class: "field-plot" }, fieldBox, stdBox),
    valuesTable(`Values of ${spec.label ?? "the pixel"} as a table`, headers, columns),
  );
  container.field = { values, std: std ?? null, range: field.range, stdRange };
  return container.field;
}
