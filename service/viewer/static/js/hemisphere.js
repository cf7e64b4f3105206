// The half-sphere widget: the incidence plane's upper half seen from the side, with the
// measured point at the centre of the base. Drag the light's handle along the rim (or
// focus the widget and use the arrow keys) to set the light's direction theta; the rig's
// range is the thick arc, the camera's direction a dashed line.

import { dragWith, svg } from "./dom.js";

const SIZE = 300;
const CX = SIZE / 2;
const CY = SIZE / 2 + 10;
const R = SIZE / 2 - 24;

function point(deg, radius = R) {
  const t = (deg * Math.PI) / 180;
  return [CX + radius * Math.sin(t), CY - radius * Math.cos(t)];
}

function arc(from, to, radius) {
  const [x0, y0] = point(from, radius);
  const [x1, y1] = point(to, radius);
  return `M${x0},${y0} A${radius},${radius} 0 ${to - from > 180 ? 1 : 0} 1 ${x1},${y1}`;
}

/**
 * Build the widget in `container`.
 *
 * @param {HTMLElement} container
 * @param {object} spec  min, max, step, value (degrees), viewDeg, onInput(value), label.
 * @returns {{set(value): void, element: SVGElement}}
 */
export function hemisphere(container, spec) {
  const root = svg("svg", {
    class: "hemisphere",
    viewBox: `0 0 ${SIZE} ${CY + 22}`,
    role: "slider",
    tabindex: 0,
    "aria-label": spec.label ?? "Light direction on the half-sphere",
    "aria-valuemin": spec.min,
    "aria-valuemax": spec.max,
    "aria-orientation": "horizontal",
  });
  root.append(
    svg("path", { d: arc(-90, 90, R), fill: "#f6f8fa", stroke: "#d0d7de" }),
    svg("line", { x1: CX - R - 8, y1: CY, x2: CX + R + 8, y2: CY, stroke: "#333", "stroke-width": 1.5 }),
    svg("path", { d: arc(spec.min, spec.max, R), fill: "none", stroke: "#0a5bd3", "stroke-width": 6, opacity: 0.35 }),
    svg("line", { x1: CX, y1: CY, x2: CX, y2: CY - R * 0.35, stroke: "#333" }),
    svg("text", { x: CX + 4, y: CY - R * 0.35, "font-size": 11, fill: "#57606a" }, "normal"),
  );
  const [camX, camY] = point(-spec.viewDeg, R);
  root.append(
    svg("line", { x1: CX, y1: CY, x2: camX, y2: camY, stroke: "#222", "stroke-dasharray": "5 4" }),
    svg("text", { x: camX - 10, y: camY - 8, "font-size": 11, fill: "#57606a" }, "camera"),
    svg("circle", { cx: CX, cy: CY, r: 3.5, fill: "#000" }),
  );
  const ray = svg("line", { x1: CX, y1: CY, stroke: "#e69f00", "stroke-width": 2 });
  const handle = svg("circle", { r: 10, fill: "#e69f00", stroke: "#fff", "stroke-width": 2, class: "light-handle" });
  const readout = svg("text", { x: CX, y: CY + 18, "text-anchor": "middle", "font-size": 12, fill: "#1b1f24" });
  root.append(ray, handle, readout);
  container.replaceChildren(root);

  let value = spec.value;
  function set(next) {
    value = Math.min(spec.max, Math.max(spec.min, next));
    const [x, y] = point(value);
    ray.setAttribute("x2", x);
    ray.setAttribute("y2", y);
    handle.setAttribute("cx", x);
    handle.setAttribute("cy", y);
    readout.textContent = `light at ${value.toFixed(1)}\u00b0`;
    root.setAttribute("aria-valuenow", value.toFixed(1));
    root.setAttribute("aria-valuetext", `${value.toFixed(1)} degrees`);
  }
  set(value);

  function fromPointer(event) {
    const box = root.getBoundingClientRect();
    const scale = SIZE / box.width;
    const x = (event.clientX - box.left) * scale - CX;
    const y = CY - (event.clientY - box.top) * scale;
    const deg = (Math.atan2(x, Math.max(y, 1e-6)) * 180) / Math.PI;
    const snapped = Math.round(deg / spec.step) * spec.step;
    set(snapped);
    spec.onInput(value);
  }
  dragWith(root, fromPointer);
  root.addEventListener("keydown", (event) => {
    const steps = { ArrowLeft: -1, ArrowDown: -1, ArrowRight: 1, ArrowUp: 1, PageDown: -10, PageUp: 10 };
    if (event.key in steps) {
      set(value + steps[event.key] * spec.step);
    } else if (event.key === "Home") {
      set(spec.min);
    } else if (event.key === "End") {
      set(spec.max);
    } else {
      return;
    }
    event.preventDefault();
    spec.onInput(value);
  });
  return { set, element: root };
}
