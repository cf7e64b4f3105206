// Small DOM helpers shared by the pages: element building, numbers, errors, colours.

import { ApiError, setApiKey } from "./api.js";

/** Build an element: h("a", {href: "x", class: "y"}, "text", child, ...). */
export function h(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs ?? {})) {
    if (value === undefined || value === null || value === false) continue;
    if (name.startsWith("on") && typeof value === "function") {
      node.addEventListener(name.slice(2), value);
    } else {
      node.setAttribute(name, value === true ? "" : String(value));
    }
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** An SVG element with attributes. */
export function svg(tag, attrs = {}, ...children) {
  const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value !== undefined && value !== null) node.setAttribute(name, String(value));
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** A number with `digits` significant digits (null/undefined as an em dash). */
/** Call onPoint(event) on a press and on every move while the pointer is held on root. */
export function dragWith(root, onPoint) {
  let dragging = false;
  root.addEventListener("pointerdown", (event) => {
    dragging = true;
    root.setPointerCapture(event.pointerId);
    root.style.cursor = "grabbing";
    onPoint(event);
  });
  root.addEventListener("pointermove", (event) => {
    if (dragging) onPoint(event);
  });
  const stop = () => {
    dragging = false;
    root.style.cursor = "";
  };
  root.addEventListener("pointerup", stop);
  root.addEventListener("pointercancel", stop);
}

export function fmt(value, digits = 4) {
  if (value === null || value === undefined || Number.isNaN(value)) return "\u2014";
  if (typeof value !== "number") return String(value);
  if (value !== 0 && (Math.abs(value) >= 1e5 || Math.abs(value) < 1e-3)) {
    return value.toExponential(digits - 1);
  }
  return Number(value.toPrecision(digits)).toString();
}

/** A short form of a content hash for tables (the full id stays in the title). */
export function shortId(id) {
  return id.length > 12 ? `${id.slice(0, 12)}\u2026` : id;
}

/** Ten colours that stay apart for colour-blind readers too (Okabe-Ito, then Tableau). */
export const PALETTE = [
  "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00",
  "#56B4E9", "#7f7f7f", "#8c564b", "#bcbd22", "#17becf",
];

/** The colour of item i. */
export function colour(i) {
  return PALETTE[i % PALETTE.length];
}

/** Replace a container's content with an error (a form for the key on a 401). */
export function showError(container, error) {
  container.replaceChildren();
  const box = h("div", { class: "error", role: "alert" });
  if (error instanceof ApiError && error.status === 401) {
    const input = h("input", { type: "password", id: "api-key", autocomplete: "off" });
    const form = h(
      "form",
      {
        onsubmit: (event) => {
          event.preventDefault();
          setApiKey(input.value.trim());
          window.location.reload();
        },
      },
      h("p", {}, "This service needs an API key: ", error.detail || error.title),
      h("label", { for: "api-key" }, "API key "),
      input,
      " ",
      h("button", { type: "submit", class: "primary" }, "Use key"),
    );
    box.append(form);
  } else {
    box.append(error instanceof Error ? error.message : String(error));
  }
  container.append(box);
}

/** A key/value table of a flat object (nested values as compact JSON). */
export function keyValueTable(object, caption = undefined) {
  const rows = Object.entries(object ?? {}).map(([key, value]) =>
    h(
      "tr",
      {},
      h("th", { scope: "row" }, key),
      h(
        "td",
        { class: typeof value === "number" ? "num" : "" },
        typeof value === "object" && value !== null ? JSON.stringify(value) : fmt(value, 6),
      ),
    ),
  );
  return h("table", { class: "data" }, caption ? h("caption", {}, caption) : null, h("tbody", {}, rows));
}

/** A collapsed table of columns of numbers, for readers that cannot see a plot. */
export function valuesTable(summaryText, headers, columns) {
  const rows = columns[0].map((_, i) =>
    h("tr", {}, columns.map((column) => h("td", { class: "num" }, fmt(column[i], 5)))),
  );
  return h(
    "details",
    { class: "values" },
    h("summary", {}, summaryText),
    h(
      "div",
      { class: "scroll" },
      h(
        "table",
        { class: "data" },
        h("thead", {}, h("tr", {}, headers.map((text) => h("th", { scope: "col", class: "num" }, text)))),
        h("tbody", {}, rows),
      ),
    ),
  );
}
