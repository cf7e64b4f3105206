// The light disc: the hemisphere above the object seen from the camera (sphere.js), on
// which the virtual light of a hemisphere rig is dragged. The disc's centre is the light
// straight above (elevation 90), its rim the horizon (elevation 0); the angle around the
// centre is the azimuth, from +x (right) towards +y (up). Rings mark elevations 30 and
// 60 degrees; the rig's own lights may be drawn as small dots, so a light can be put on
// one of them. Keys, with the disc focused: left/right turn the azimuth, up/down raise
// and lower the elevation (Page Up/Down by ten steps, Home straight above); two labelled
// number fields take exact values.

import { dragWith, fmt, h, svg } from "./dom.js";
import { angles, direction, fromDisc } from "./sphere.js";

const SIZE = 300;
const C = SIZE / 2;
const R = SIZE / 2 - 26;

/** The SVG point of a direction. */
function place(vector) {
  return [C + R * vector[0], C - R * vector[1]];
}

function snap(value, step) {
  return Math.round(value / step) * step + 0;
}

/** Azimuth in (-180, 180]. */
function wrap(azimuth) {
  const a = ((((azimuth + 180) % 360) + 360) % 360) - 180;
  return a === -180 ? 180 : a;
}

function drawFrame(root, spec) {
  root.append(
    svg("circle", { cx: C, cy: C, r: R, fill: "#f6f8fa", stroke: "#8c959f", "stroke-width": 1.5 }),
  );
  for (const elevation of [30, 60]) {
    const radius = R * Math.cos((elevation * Math.PI) / 180);
    root.append(
      svg("circle", { cx: C, cy: C, r: radius, fill: "none", stroke: "#d0d7de", "stroke-dasharray": "3 3" }),
      svg("text", { x: C + 3, y: C - radius - 3, "font-size": 10, fill: "#57606a" }, `${elevation}\u00b0`),
    );
  }
  root.append(
    svg("line", { x1: C - R, y1: C, x2: C + R, y2: C, stroke: "#d0d7de" }),
    svg("line", { x1: C, y1: C - R, x2: C, y2: C + R, stroke: "#d0d7de" }),
    svg("text", { x: C + R + 4, y: C + 4, "font-size": 11, fill: "#57606a" }, "+x"),
    svg("text", { x: C - 7, y: C - R - 6, "font-size": 11, fill: "#57606a" }, "+y"),
  );
  for (const [k, vector] of (spec.lights ?? []).entries()) {
    const [x, y] = place(vector);
    const { azimuth, elevation } = angles(vector);
    root.append(
      svg(
        "circle",
        { class: "rig-light", cx: x, cy: y, r: 2.6, fill: "#57606a", opacity: 0.7 },
        svg("title", {}, `light ${k + 1} of the rig: azimuth ${fmt(azimuth, 3)}\u00b0, elevation ${fmt(elevation, 3)}\u00b0`),
      ),
    );
  }
}

/**
 * Build the disc in `container`.
 *
 * @param {HTMLElement} container
 * @param {object} spec  azimuth, elevation (degrees, the start), step (degrees, default
 *   0.5), minElevation (default 0), lights ([[x, y, z], ...] drawn as dots), label,
 *   onInput({azimuth, elevation}) called on every change by the user.
 * @returns {{set(value): void, value(): object, element: SVGElement, fields: object}}
 */
export function lightDisc(container, spec) {
  const step = spec.step ?? 0.5;
  const minElevation = spec.minElevation ?? 0;
  const root = svg("svg", {
    class: "light-disc",
    viewBox: `0 0 ${SIZE} ${SIZE}`,
    role: "slider",
    tabindex: 0,
    "aria-label": spec.label ?? "Light direction on the disc (drag, or arrow keys)",
    "aria-roledescription": "two-dimensional slider",
    "aria-valuemin": minElevation,
    "aria-valuemax": 90,
    "aria-keyshortcuts": "ArrowLeft ArrowRight ArrowUp ArrowDown PageUp PageDown Home",
  });
  drawFrame(root, spec);
  const ray = svg("line", { x1: C, y1: C, stroke: "#e69f00", "stroke-width": 2 });
  const handle = svg("circle", { r: 10, fill: "#e69f00", stroke: "#fff", "stroke-width": 2, class: "light-handle" });
  root.append(svg("circle", { cx: C, cy: C, r: 3, fill: "#000" }), ray, handle);

  const azimuthField = h("input", { type: "number", id: `${spec.id ?? "disc"}-azimuth`, min: -180, max: 180, step });
  const elevationField = h("input", { type: "number", id: `${spec.id ?? "disc"}-elevation`, min: minElevation, max: 90, step });
  const fields = h(
    "div",
    { class: "disc-fields" },
    h("label", { for: azimuthField.id }, "Azimuth (deg) ", azimuthField),
    h("label", { for: elevationField.id }, "Elevation (deg) ", elevationField),
  );
  container.replaceChildren(root, fields);

  let current = { azimuth: 0, elevation: 90 };
  function set(next) {
    const elevation = Math.min(90, Math.max(minElevation, snap(next.elevation, step)));
    current = { azimuth: wrap(snap(next.azimuth, step)), elevation };
    const [x, y] = place(direction(current.azimuth, current.elevation));
    ray.setAttribute("x2", x);
    ray.setAttribute("y2", y);
    handle.setAttribute("cx", x);
    handle.setAttribute("cy", y);
    azimuthField.value = String(current.azimuth);
    elevationField.value = String(current.elevation);
    const text = `azimuth ${current.azimuth.toFixed(1)} degrees, elevation ${current.elevation.toFixed(1)} degrees`;
    root.setAttribute("aria-valuetext", text);
    // a slider needs one number: the elevation (the text says both)
    root.setAttribute("aria-valuenow", String(current.elevation));
    root.dataset.azimuth = String(current.azimuth);
    root.dataset.elevation = String(current.elevation);
  }
  set({ azimuth: spec.azimuth ?? 0, elevation: spec.elevation ?? 90 });
  const changed = (next) => {
    const before = JSON.stringify(current);
    set(next);
    if (JSON.stringify(current) !== before) spec.onInput?.({ ...current });
  };

  function fromPointer(event) {
    const box = root.getBoundingClientRect();
    const u = ((event.clientX - box.left) * (SIZE / box.width) - C) / R;
    const v = (C - (event.clientY - box.top) * (SIZE / box.height)) / R;
    const found = angles(fromDisc(u, v));
    // straight above, the azimuth is arbitrary: keep the one the light had
    const azimuth = Math.hypot(u, v) < 1e-3 ? current.azimuth : found.azimuth;
    changed({ azimuth, elevation: found.elevation });
  }
  dragWith(root, fromPointer);
  root.addEventListener("keydown", (event) => {
    const turns = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1], PageUp: [0, 10], PageDown: [0, -10] };
    if (event.key in turns) {
      const [da, de] = turns[event.key];
      changed({ azimuth: current.azimuth + da * step, elevation: current.elevation + de * step });
    } else if (event.key === "Home") {
      changed({ azimuth: current.azimuth, elevation: 90 });
    } else {
      return;
    }
    event.preventDefault();
  });
  const typed = () => {
    const azimuth = Number(azimuthField.value);
    const elevation = Number(elevationField.value);
    if (azimuthField.value === "" || elevationField.value === "" || !Number.isFinite(azimuth + elevation)) return;
    changed({ azimuth, elevation });
  };
  azimuthField.addEventListener("change", typed);
  elevationField.addEventListener("change", typed);
  return { set, value: () => ({ ...current }), element: root, fields };
}
