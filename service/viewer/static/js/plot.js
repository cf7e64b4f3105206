// Line plots of functions of the incidence angle, drawn with uPlot (from npm, served by
// the app). Each plot keeps its uPlot instance on its container (`container.plot`) so
// the browser tests read back exactly the values that were drawn.

import uPlot from "../vendor/uplot/uPlot.esm.js";

import { valuesTable } from "./dom.js";

function withAlpha(hex, alpha) {
  const value = parseInt(hex.slice(1), 16);
  return `rgba(${value >> 16}, ${(value >> 8) & 255}, ${value & 255}, ${alpha})`;
}

/** A uPlot hook drawing vertical marker lines (e.g. the specular direction). */
function markerHook(markers) {
  return (u) => {
    const { ctx } = u;
    ctx.save();
    ctx.setLineDash([4, 4]);
    ctx.strokeStyle = "#888";
    ctx.fillStyle = "#555";
    ctx.font = `${Math.round(11 * devicePixelRatio)}px system-ui, sans-serif`;
    for (const marker of markers) {
      const x = u.valToPos(marker.x, "x", true);
      if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
      ctx.beginPath();
      ctx.moveTo(x, u.bbox.top);
      ctx.lineTo(x, u.bbox.top + u.bbox.height);
      ctx.stroke();
      ctx.fillText(marker.label, x + 4, u.bbox.top + 12 * devicePixelRatio);
    }
    ctx.restore();
  };
}

/**
 * Draw a line plot into `container` (replacing what it held).
 *
 * @param {HTMLElement} container
 * @param {object} spec
 *   x: the angles (degrees); series: [{label, values, colour, dash, band: {lower, upper}}];
 *   xLabel, yLabel; height; markers: [{x, label}]; tableSummary: text of the values table.
 * @returns {uPlot} the plot (also kept as container.plot).
 */
export function linePlot(container, spec) {
  container.replaceChildren();
  const data = [spec.x];
  const series = [{ label: spec.xLabel ?? "angle (deg)" }];
  const bands = [];
  for (const item of spec.series) {
    const index = data.length;
    data.push(item.values);
    series.push({
      label: item.label,
      stroke: item.colour,
      width: 2,
      dash: item.dash,
      points: { show: spec.x.length <= 40, size: 5 },
    });
    if (item.band) {
      data.push(item.band.upper, item.band.lower);
      const band = { stroke: withAlpha(item.colour, 0.35), width: 1 };
      series.push({ label: `${item.label} + 1 std`, ...band, band: true, points: { show: false } });
      series.push({ label: `${item.label} \u2212 1 std`, ...band, band: true, points: { show: false } });
      bands.push({ series: [index + 1, index + 2], fill: withAlpha(item.colour, 0.15) });
    }
  }
  const width = Math.max(320, container.clientWidth || 480);
  const options = {
    width,
    height: spec.height ?? 260,
    series,
    bands,
    scales: { x: { time: false } },
    axes: [
      { label: spec.xLabel ?? "incidence angle \u03b8 (deg)" },
      { label: spec.yLabel ?? "", size: 60 },
    ],
    legend: { live: true },
    cursor: { drag: { x: true, y: false } },
    hooks: spec.markers ? { draw: [markerHook(spec.markers)] } : {},
  };
  const plot = new uPlot(options, data, container);
  // the band's edges are series for uPlot, but not entries a reader needs in the legend
  const rows = plot.root.querySelectorAll(".u-legend .u-series");
  series.forEach((s, i) => {
    if (s.band && rows[i]) rows[i].style.display = "none";
  });
  plot.root.setAttribute("role", "img");
  plot.root.setAttribute("aria-label", spec.ariaLabel ?? spec.yLabel ?? "plot");
  container.plot = plot;
  if (spec.tableSummary !== false) {
    const headers = series.map((s) => s.label);
    container.append(valuesTable(spec.tableSummary ?? "Values as a table", headers, data));
  }
  if (!container.resizeWatch) {
    container.resizeWatch = new ResizeObserver(() => {
      const current = container.plot;
      const next = Math.max(320, container.clientWidth);
      if (current && Math.abs(current.width - next) > 4) {
        current.setSize({ width: next, height: current.height });
      }
    });
    container.resizeWatch.observe(container);
  }
  return plot;
}
