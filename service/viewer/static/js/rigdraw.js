// The drawing of a rig in its incidence plane, to scale (docs/method.md,
// 'Conventions'): the measured
// point at the origin, the surface and its normal (+z), the camera's direction
// (-view_deg), the mirror direction, and every source of every illumination at its
// position in cm (from GET /v1/rigs/{id}, "geometry"). A distant light has no position:
// it is drawn as a diamond on the rim, in its direction.

import { colour, fmt, svg } from "./dom.js";

const WIDTH = 720;
const MARKER_PX = 4.5;

function niceLength(approx) {
  const power = 10 ** Math.floor(Math.log10(approx));
  for (const step of [1, 2, 5, 10]) {
    if (step * power >= approx) return step * power;
  }
  return 10 * power;
}

function radians(deg) {
  return (deg * Math.PI) / 180;
}

/** The region (cm) that holds everything: the sources, the camera and the rim. */
function extent(geometry) {
  const points = geometry.flatMap((item) => item.sources.map((s) => [s.x_cm, s.z_cm]));
  const radius = Math.max(1, ...points.map(([x, z]) => Math.hypot(x, z)));
  return { radius };
}

/**
 * Draw the rig into `container`; returns {svg, zoomTo(index|null)}.
 *
 * @param {HTMLElement} container
 * @param {object} rig  GET /v1/rigs/{id}: view_deg, angles_deg, geometry.
 */
export function drawRig(container, rig) {
  const geometry = rig.geometry ?? [];
  const { radius } = extent(geometry);
  const rim = radius * 1.12;
  const full = { x0: -rim * 1.08, x1: rim * 1.08, z0: -rim * 0.12, z1: rim * 1.08 };
  const height = Math.round((WIDTH * (full.z1 - full.z0)) / (full.x1 - full.x0));
  const root = svg("svg", {
    class: "rig",
    viewBox: `0 0 ${WIDTH} ${height}`,
    role: "img",
    "aria-label":
      `Rig geometry to scale: ${geometry.length} illuminations, ` +
      `${geometry.reduce((sum, g) => sum + g.sources.length, 0)} point sources, camera at ` +
      `${-rig.view_deg} degrees`,
  });
  container.replaceChildren(root);

  function render(view) {
    const scale = WIDTH / (view.x1 - view.x0); // px per cm
    const px = (x) => (x - view.x0) * scale;
    const zScale = height / (view.z1 - view.z0); // equal to scale: the views keep the aspect
    const py = (z) => height - (z - view.z0) * zScale;
    root.replaceChildren();
    const defs = svg(
      "defs",
      {},
      svg(
        "marker",
        { id: "arrow", viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: "auto" },
        svg("path", { d: "M0,0 L10,5 L0,10 z", fill: "#333" }),
      ),
    );
    root.append(defs);
    // the surface, hatched below
    root.append(
      svg("line", { x1: 0, y1: py(0), x2: WIDTH, y2: py(0), stroke: "#333", "stroke-width": 1.5 }),
      svg("rect", { x: 0, y: py(0), width: WIDTH, height: Math.max(0, height - py(0)), fill: "#e9ecef" }),
    );
    const reach = (view.z1 - view.z0) * 0.9;
    const ray = (deg, length) => [Math.sin(radians(deg)) * length, Math.cos(radians(deg)) * length];
    // the normal, the camera's direction and the mirror direction
    const [nx, nz] = ray(0, Math.min(reach * 0.35, radius * 0.35));
    root.append(
      svg("line", {
        x1: px(0), y1: py(0), x2: px(nx), y2: py(nz),
        stroke: "#333", "stroke-width": 1.5, "marker-end": "url(#arrow)", class: "normal",
      }),
      svg("text", { x: px(nx) + 6, y: py(nz) + 4 }, "normal (+z)"),
    );
    const [cx, cz] = ray(-rig.view_deg, radius);
    root.append(
      svg("line", {
        x1: px(0), y1: py(0), x2: px(cx), y2: py(cz), stroke: "#222", "stroke-dasharray": "6 4",
      }),
    );
    const camera = svg(
      "g",
      { class: "camera", transform: `translate(${px(cx)},${py(cz)}) rotate(${-rig.view_deg})` },
      svg("rect", { x: -11, y: -8, width: 22, height: 16, rx: 3, fill: "#222" }),
      svg("path", { d: "M-6,8 L6,8 L9,15 L-9,15 z", fill: "#222" }),
      svg("title", {}, `camera, looking from ${-rig.view_deg}\u00b0 (direction only)`),
    );
    root.append(camera, svg("text", { x: px(cx) - 40, y: py(cz) - 16 }, `camera (${fmt(-rig.view_deg)}\u00b0)`));
    const [mx, mz] = ray(rig.view_deg, radius * 0.55);
    root.append(
      svg("line", { x1: px(0), y1: py(0), x2: px(mx), y2: py(mz), stroke: "#999", "stroke-dasharray": "2 4" }),
      svg("text", { x: px(mx) + 4, y: py(mz) }, `mirror ${fmt(rig.view_deg)}\u00b0`),
    );
    // the grid's range of incidence angles, as an arc
    const angles = rig.angles_deg;
    if (angles.length > 1) {
      const arcR = radius * 0.25;
      const [ax0, az0] = ray(angles[0], arcR);
      const [ax1, az1] = ray(angles[angles.length - 1], arcR);
      const large = angles[angles.length - 1] - angles[0] > 180 ? 1 : 0;
      root.append(
        svg("path", {
          d: `M${px(ax0)},${py(az0)} A${arcR * scale},${arcR * zScale} 0 ${large} 1 ${px(ax1)},${py(az1)}`,
          fill: "none", stroke: "#6a737d", "stroke-width": 3, opacity: 0.5, class: "grid-arc",
        }),
        svg(
          "text",
          { x: px(ax1) + 4, y: py(az1) + 12, class: "grid-label" },
          `grid ${fmt(angles[0])}..${fmt(angles[angles.length - 1])}\u00b0`,
        ),
      );
    }
    // the sources: rays to the point, then markers on top
    const markers = [];
    geometry.forEach((item, i) => {
      const tint = colour(i);
      if (item.kind === "distant") {
        const [dx, dz] = ray(item.nominal_deg, rim);
        root.append(svg("line", { x1: px(dx), y1: py(dz), x2: px(0), y2: py(0), stroke: tint, opacity: 0.5, "stroke-dasharray": "8 3" }));
        markers.push(
          svg(
            "path",
            {
              class: "source distant",
              "data-illumination": i,
              d: `M${px(dx)},${py(dz) - 7} l7,7 l-7,7 l-7,-7 z`,
              fill: tint,
              stroke: "#fff",
            },
            svg("title", {}, `illumination ${i + 1}: distant light at ${fmt(item.nominal_deg)}\u00b0`),
          ),
        );
        return;
      }
      for (const [k, source] of item.sources.entries()) {
        root.append(
          svg("line", {
            x1: px(source.x_cm), y1: py(source.z_cm), x2: px(0), y2: py(0),
            stroke: tint, opacity: 0.18,
          }),
        );
        markers.push(
          svg(
            "circle",
            {
              class: "source",
              "data-illumination": i,
              "data-source": k,
              cx: px(source.x_cm),
              cy: py(source.z_cm),
              r: MARKER_PX,
              fill: tint,
              stroke: "#fff",
              "stroke-width": 1,
            },
            svg(
              "title",
              {},
              `illumination ${i + 1}, source ${k + 1}: x = ${fmt(source.x_cm)} cm, ` +
                `z = ${fmt(source.z_cm)} cm, intensity ${fmt(source.intensity)}`,
            ),
          ),
        );
      }
    });
    root.append(...markers);
    // the point
    root.append(
      svg("circle", { cx: px(0), cy: py(0), r: 4, fill: "#000", class: "point" }),
      // below the surface and to the left (the camera's side): the grid's label ends the
      // arc on the right of the point, at the surface for a grid that reaches 90 degrees
      svg("text", { x: px(0) - 8, y: py(0) + 16, "text-anchor": "end", class: "point-label" }, "measured point"),
    );
    // scale bar
    const barCm = niceLength((view.x1 - view.x0) / 6);
    const barPx = barCm * scale;
    const bx = WIDTH - barPx - 20;
    const by = height - 12;
    root.append(
      svg("line", { x1: bx, y1: by, x2: bx + barPx, y2: by, stroke: "#000", "stroke-width": 3, class: "scale-bar" }),
      svg("text", { x: bx, y: by - 6, fill: "#000" }, `${fmt(barCm)} cm`),
    );
  }

  let current = full;
  render(full);

  /** Zoom to one illumination's sources (null: the whole rig). */
  function zoomTo(index) {
    const item = index === null ? null : geometry[index];
    if (!item || item.sources.length === 0) {
      current = full;
    } else {
      const xs = item.sources.map((s) => s.x_cm);
      const zs = item.sources.map((s) => s.z_cm);
      const span = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...zs) - Math.min(...zs), radius * 0.02);
      const cx = (Math.max(...xs) + Math.min(...xs)) / 2;
      const cz = (Math.max(...zs) + Math.min(...zs)) / 2;
      const halfW = span * 1.2;
      const halfH = (halfW * height) / WIDTH;
      current = { x0: cx - halfW, x1: cx + halfW, z0: cz - halfH, z1: cz + halfH };
    }
    render(current);
  }

  return { svg: root, zoomTo };
}
