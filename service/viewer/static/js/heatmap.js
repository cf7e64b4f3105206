// A matrix drawn as a heatmap on a canvas, with a diverging colour scale centred on zero
// (an estimator's W has both signs), axis labels, a colour bar and a hover read-out.

import { fmt, h } from "./dom.js";

/** Diverging blue - white - red for t in [-1, 1]. */
export function diverging(t) {
  const s = Math.max(-1, Math.min(1, t));
  const blue = [33, 102, 172];
  const red = [178, 24, 43];
  const end = s < 0 ? blue : red;
  const a = Math.abs(s);
  return end.map((c) => Math.round(255 + (c - 255) * a));
}

/**
 * Draw `rows` (an array of equal-length arrays) into `container`.
 *
 * @param {HTMLElement} container
 * @param {object} spec  rows, rowLabels, colLabels, rowTitle, colTitle, label (aria).
 */
export function heatmap(container, spec) {
  const { rows } = spec;
  const n = rows.length;
  const m = rows[0]?.length ?? 0;
  const limit = Math.max(1e-300, ...rows.flat().map((v) => Math.abs(v)));
  const cellW = Math.max(10, Math.min(48, Math.floor(420 / Math.max(m, 1))));
  const cellH = Math.max(3, Math.min(24, Math.floor(360 / Math.max(n, 1))));
  const left = 56;
  const top = 8;
  const bottom = 40;
  const width = left + m * cellW + 8;
  const height = top + n * cellH + bottom;
  const ratio = window.devicePixelRatio || 1;
  const canvas = h("canvas", {
    class: "heatmap",
    role: "img",
    "aria-label": spec.label ?? "heatmap",
    width: Math.round(width * ratio),
    height: Math.round(height * ratio),
    style: `width:${width}px;height:${height}px`,
  });
  const ctx = canvas.getContext("2d");
  ctx.scale(ratio, ratio);
  for (let i = 0; i < n; i += 1) {
    for (let j = 0; j < m; j += 1) {
      const [r, g, b] = diverging(rows[i][j] / limit);
      ctx.fillStyle = `rgb(${r},${g},${b})`;
      ctx.fillRect(left + j * cellW, top + i * cellH, cellW, cellH);
    }
  }
  ctx.fillStyle = "#444";
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  const rowStep = Math.max(1, Math.ceil(14 / cellH));
  for (let i = 0; i < n; i += rowStep) {
    ctx.fillText(spec.rowLabels[i], left - 4, top + (i + 0.5) * cellH);
  }
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  const colStep = Math.max(1, Math.ceil(22 / cellW));
  for (let j = 0; j < m; j += colStep) {
    ctx.fillText(spec.colLabels[j], left + (j + 0.5) * cellW, top + n * cellH + 3);
  }
  ctx.fillText(spec.colTitle ?? "", left + (m * cellW) / 2, top + n * cellH + 20);
  ctx.save();
  ctx.translate(12, top + (n * cellH) / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.fillText(spec.rowTitle ?? "", 0, -6);
  ctx.restore();

  const barH = Math.max(60, n * cellH - 28);
  const bar = h("canvas", { width: 16, height: barH, style: `width:16px;height:${barH}px` });
  const barCtx = bar.getContext("2d");
  for (let y = 0; y < barH; y += 1) {
    const [r, g, b] = diverging(1 - (2 * y) / (barH - 1));
    barCtx.fillStyle = `rgb(${r},${g},${b})`;
    barCtx.fillRect(0, y, 16, 1);
  }
  const readout = h("div", { class: "tooltip", "aria-live": "polite" }, "\u00a0");
  canvas.addEventListener("mousemove", (event) => {
    const box = canvas.getBoundingClientRect();
    const j = Math.floor((event.clientX - box.left - left) / cellW);
    const i = Math.floor((event.clientY - box.top - top) / cellH);
    readout.textContent =
      i >= 0 && i < n && j >= 0 && j < m
        ? `${spec.rowTitle} ${spec.rowLabels[i]}, ${spec.colTitle} ${spec.colLabels[j]}: ${fmt(rows[i][j], 5)}`
        : "\u00a0";
  });
  container.replaceChildren(
    h(
      "div",
      { class: "heatmap-wrap" },
      canvas,
      h(
        "div",
        { class: "colorbar", style: `margin-top:${top}px;height:${n * cellH}px` },
        h("span", {}, `+${fmt(limit, 3)}`),
        bar,
        h("span", {}, `\u2212${fmt(limit, 3)}`),
      ),
    ),
    readout,
  );
  return canvas;
}
