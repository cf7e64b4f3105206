// The drawing of a hemisphere rig in 3-D (the hemisphere frame of issue 18, sphere.js): a top view (x
// right, y up, as the camera sees the object) and a side view (x right, z up, looking
// along +y), with one marker per light source. Point LEDs (`point`, and each source of
// `points`) sit at their positions in cm, drawn to scale with a scale bar; directional
// lights have no position and sit on the dome's rim in their direction (diamonds), as do
// the domain's directions (faint dots, from GET /v1/rigs/{id}/directions) when given.
// A measured illumination has neither and is only listed.

import { colour, fmt, svg } from "./dom.js";
import { angles, unit } from "./sphere.js";

const VIEW = 340;
const PAD = 30;
const MARKER_PX = 4.5;

function niceLength(approx) {
  const power = 10 ** Math.floor(Math.log10(approx));
  for (const step of [1, 2, 5, 10]) {
    if (step * power >= approx) return step * power;
  }
  return 10 * power;
}

/** The member of an illumination that names its kind (with or without a `kind` key). */
function kindOf(illumination) {
  if (illumination.kind) return illumination.kind;
  return ["directional", "point", "points", "measured"].find((k) => k in illumination) ?? "unknown";
}

/**
 * Every light source of a hemisphere rig's definition, in illumination order:
 * [{illumination, source, kind, position_cm | null, direction (unit), intensity}], and
 * the illuminations without a position (measured) as `unplaced`.
 */
export function rigSources(definition) {
  const sources = [];
  const unplaced = [];
  (definition.illuminations ?? []).forEach((item, i) => {
    const kind = kindOf(item);
    if (kind === "directional") {
      const light = item.directional;
      sources.push({ illumination: i, source: 0, kind, position_cm: null, direction: unit(light.direction), intensity: light.intensity ?? 1 });
    } else if (kind === "point" || kind === "points") {
      const points = kind === "point" ? [item.point] : item.points;
      points.forEach((p, k) => {
        sources.push({ illumination: i, source: k, kind: "point", position_cm: p.position_cm, direction: unit(p.position_cm), intensity: p.intensity ?? 1, mu: p.mu ?? 0 });
      });
    } else {
      unplaced.push({ illumination: i, kind });
    }
  });
  return { sources, unplaced };
}

function describe(s) {
  const { azimuth, elevation } = angles(s.direction);
  const intensity = Array.isArray(s.intensity) ? s.intensity.map((v) => fmt(v, 3)).join(", ") : fmt(s.intensity, 3);
  const where = s.position_cm
    ? `LED at (${s.position_cm.map((c) => fmt(c, 3)).join(", ")}) cm`
    : "directional light";
  return `illumination ${s.illumination + 1}${s.kind === "point" ? `, source ${s.source + 1}` : ""}: ${where}, azimuth ${fmt(azimuth, 3)}\u00b0, elevation ${fmt(elevation, 3)}\u00b0, intensity ${intensity}`;
}

/** One orthographic view: `axes` picks the two components drawn (right, up). */
function drawView(spec, geometry) {
  const { axes, title, half } = spec;
  const { radius, scale, sources, domain, cameraDirection } = geometry;
  const height = half ? VIEW / 2 + PAD : VIEW;
  const cx = VIEW / 2;
  const cy = half ? VIEW / 2 : VIEW / 2;
  const px = (point) => [cx + point[axes[0]] * scale, cy - point[axes[1]] * scale];
  const root = svg("svg", { class: `rig3d ${spec.name}`, viewBox: `0 0 ${VIEW} ${height}`, role: "img", "aria-label": `${title}: ${sources.length} light sources` });
  const rim = radius * scale;
  root.append(
    half
      ? svg("path", { d: `M${cx - rim},${cy} A${rim},${rim} 0 0 1 ${cx + rim},${cy} z`, fill: "#f6f8fa", stroke: "#8c959f", class: "dome" })
      : svg("circle", { cx, cy, r: rim, fill: "#f6f8fa", stroke: "#8c959f", class: "dome" }),
  );
  if (half) {
    root.append(
      svg("line", { x1: PAD / 2, y1: cy, x2: VIEW - PAD / 2, y2: cy, stroke: "#333", "stroke-width": 1.5, class: "surface" }),
      svg("rect", { x: PAD / 2, y: cy, width: VIEW - PAD, height: PAD / 2, fill: "#e9ecef" }),
    );
  }
  for (const w of domain) {
    const [x, y] = px(w.map((c) => c * radius));
    root.append(svg("circle", { class: "domain", cx: x, cy: y, r: 1.1, fill: "#8c959f", opacity: 0.45 }));
  }
  const names = ["x", "y", "z"];
  root.append(
    svg("text", { x: VIEW - PAD / 2 - 14, y: cy - 4, class: "axis" }, `+${names[axes[0]]}`),
    svg("text", { x: cx + 4, y: 12, class: "axis" }, `+${names[axes[1]]}`),
  );
  // the camera: its direction as a dashed line from the point, to the rim
  const [camX, camY] = px(cameraDirection.map((c) => c * radius));
  // (no label in the drawing, where the lights above would hide it: the caption says it)
  const cameraTitle = `camera, looking at the object from (${cameraDirection.map((c) => fmt(c, 3)).join(", ")})`;
  if (Math.hypot(camX - cx, camY - cy) > 12) {
    root.append(
      svg("line", { x1: cx, y1: cy, x2: camX, y2: camY, stroke: "#222", "stroke-dasharray": "6 4", class: "camera" }, svg("title", {}, cameraTitle)),
    );
  } else {
    root.append(svg("circle", { cx, cy, r: 9, fill: "none", stroke: "#222", "stroke-dasharray": "3 2", class: "camera" }, svg("title", {}, cameraTitle)));
  }
  // far sources first, so the near ones stay visible on top
  const depth = 3 - axes[0] - axes[1];
  const ordered = [...sources].sort((a, b) => a.at[depth] - b.at[depth]);
  for (const s of ordered) {
    const [x, y] = px(s.at);
    const attrs = { class: `led ${s.kind}`, "data-illumination": s.illumination, "data-source": s.source, fill: colour(s.illumination), stroke: "#fff", "stroke-width": 1 };
    const marker = s.position_cm
      ? svg("circle", { ...attrs, cx: x, cy: y, r: MARKER_PX })
      : svg("path", { ...attrs, d: `M${x},${y - 6} l6,6 l-6,6 l-6,-6 z` });
    marker.append(svg("title", {}, describe(s)));
    root.append(marker);
  }
  root.append(svg("circle", { cx, cy, r: 3.5, fill: "#000", class: "origin" }));
  if (geometry.barCm) {
    const barPx = geometry.barCm * scale;
    root.append(
      svg("line", { x1: VIEW - PAD / 2 - barPx, y1: height - 8, x2: VIEW - PAD / 2, y2: height - 8, stroke: "#000", "stroke-width": 3, class: "scale-bar" }),
      svg("text", { x: VIEW - PAD / 2 - barPx, y: height - 13, fill: "#000" }, `${fmt(geometry.barCm)} cm`),
    );
  }
  return root;
}

/**
 * Draw a hemisphere rig into `container`: its top and side views.
 *
 * @param {HTMLElement} container
 * @param {object} rig  GET /v1/rigs/{id} of a hemisphere rig (its `definition`).
 * @param {object} [options]  directions: the domain's unit vectors, drawn faintly.
 * @returns {{top: SVGElement, side: SVGElement, sources: object[], unplaced: object[],
 *   radius: number, scale: number, unitsCm: boolean}}
 */
export function drawRig3d(container, rig, options = {}) {
  const { sources, unplaced } = rigSources(rig.definition);
  const positions = sources.filter((s) => s.position_cm).map((s) => Math.hypot(...s.position_cm));
  const unitsCm = positions.length > 0;
  // the dome: the farthest LED's distance (cm), or the unit sphere for directions only
  const radius = unitsCm ? Math.max(...positions) : 1;
  const scale = (VIEW / 2 - PAD) / radius;
  const placed = sources.map((s) => ({ ...s, at: s.position_cm ?? s.direction.map((c) => c * radius) }));
  const cameraDirection = unit(rig.definition.camera?.direction ?? [0, 0, 1]);
  const geometry = {
    radius,
    scale,
    sources: placed,
    domain: options.directions ?? [],
    cameraDirection,
    barCm: unitsCm ? niceLength(radius / 3) : null,
  };
  const top = drawView({ name: "top", axes: [0, 1], title: "Top view (x right, y up)", half: false }, geometry);
  const side = drawView({ name: "side", axes: [0, 2], title: "Side view (x right, z up)", half: true }, geometry);
  const figure = (view, caption) => {
    const node = document.createElement("figure");
    node.className = "rig3d-view";
    const text = document.createElement("figcaption");
    text.textContent = caption;
    node.append(view, text);
    return node;
  };
  const wrap = document.createElement("div");
  wrap.className = "rig3d-wrap";
  wrap.append(
    figure(top, "Top view, as the camera sees the object (x right, y up); the camera's direction dashed"),
    figure(side, "Side view, looking along +y (x right, z up); the camera's direction dashed"),
  );
  container.replaceChildren(wrap);
  return { top, side, sources: placed, unplaced, radius, scale, unitsCm };
}
