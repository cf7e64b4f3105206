// The overview: every rig, every estimator (by rig) and every object with a thumbnail.

import { ApiError, getAll } from "./api.js";
import { fmt, h, shortId, showError } from "./dom.js";
import { objectThumbnailUrl } from "./objects.js";

function rigTable(rigs, estimatorCounts) {
  if (rigs.length === 0) {
    return h("p", { class: "empty" }, "No rig is stored yet: register one with POST /v1/rigs (see API docs).");
  }
  return h(
    "table",
    { class: "data" },
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        ["Label", "Id", "Illuminations m", "Angles or directions n", "View (deg)", "Estimators", "Registered"].map((t) =>
          h("th", { scope: "col" }, t),
        ),
      ),
    ),
    h(
      "tbody",
      {},
      rigs.map((rig) =>
        h(
          "tr",
          {},
          h("td", {}, h("a", { href: `rig.html?id=${encodeURIComponent(rig.id)}` }, rig.label || "(no label)")),
          h("td", { class: "mono", title: rig.id }, shortId(rig.id)),
          h("td", { class: "num" }, rig.m),
          h("td", { class: "num" }, rig.n),
          rig.domain === "hemisphere" ? h("td", {}, "hemisphere") : h("td", { class: "num" }, fmt(rig.view_deg)),
          h("td", { class: "num" }, estimatorCounts.get(rig.id) ?? 0),
          h("td", {}, rig.created_at),
        ),
      ),
    ),
  );
}

function estimatorTable(rows) {
  if (rows.length === 0) {
    return h("p", { class: "empty" }, "No estimator is trained yet: POST /v1/rigs/{rig_id}/estimators.");
  }
  return h(
    "table",
    { class: "data" },
    h(
      "thead",
      {},
      h("tr", {}, ["Method", "Id", "Rig", "Predicted RMSE", "Trained"].map((t) => h("th", { scope: "col" }, t))),
    ),
    h(
      "tbody",
      {},
      rows.map(({ estimator, rig }) =>
        h(
          "tr",
          {},
          h(
            "td",
            {},
            h("a", { href: `estimator.html?id=${encodeURIComponent(estimator.id)}` }, estimator.method),
            estimator.model ? ` (${estimator.model})` : "",
          ),
          h("td", { class: "mono", title: estimator.id }, shortId(estimator.id)),
          h("td", {}, h("a", { href: `rig.html?id=${encodeURIComponent(rig.id)}` }, rig.label || shortId(rig.id))),
          h("td", { class: "num" }, fmt(estimator.predicted_error?.predicted_rmse)),
          h("td", {}, estimator.created_at),
        ),
      ),
    ),
  );
}

function objectList(objects) {
  if (objects.length === 0) {
    return h("p", { class: "empty" }, "No object is stored yet: upload an image stack with POST /v1/objects.");
  }
  return h(
    "ul",
    { class: "thumbs" },
    objects.map((object) => {
      const label = object.label || "(no label)";
      const size = object.width && object.height ? `${object.width} \u00d7 ${object.height} px` : "";
      return h(
        "li",
        {},
        h(
          "a",
          { href: `object.html?id=${encodeURIComponent(object.id)}` },
          h("img", {
            src: objectThumbnailUrl(object),
            alt: `Thumbnail of ${label}, relit by the rig's first illumination`,
            loading: "lazy",
            width: 200,
            height: 160,
          }),
        ),
        h(
          "div",
          { class: "caption" },
          h("a", { href: `object.html?id=${encodeURIComponent(object.id)}` }, label),
          h("br"),
          h("span", { class: "sub" }, [size, object.m ? `m = ${object.m}` : ""].filter(Boolean).join(", ")),
        ),
      );
    }),
  );
}

async function main() {
  const rigsBox = document.getElementById("rigs");
  const estimatorsBox = document.getElementById("estimators");
  const objectsBox = document.getElementById("object-list");
  try {
    const rigs = await getAll("rigs");
    const perRig = await Promise.all(rigs.map((rig) => getAll(`rigs/${rig.id}/estimators`)));
    const counts = new Map(rigs.map((rig, i) => [rig.id, perRig[i].length]));
    rigsBox.replaceChildren(rigTable(rigs, counts));
    const rows = rigs.flatMap((rig, i) => perRig[i].map((estimator) => ({ estimator, rig })));
    estimatorsBox.replaceChildren(estimatorTable(rows));
  } catch (error) {
    showError(rigsBox, error);
    estimatorsBox.replaceChildren();
  }
  try {
    objectsBox.replaceChildren(objectList(await getAll("objects")));
  } catch (error) {
    if (error instanceof ApiError && error.status === 404) {
      objectsBox.replaceChildren(h("p", { class: "empty" }, "This service version stores no objects."));
    } else {
      showError(objectsBox, error);
    }
  }
  document.body.dataset.ready = "true";
}

main();
