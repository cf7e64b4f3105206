// A plain IIIF Image API 3.0 viewer: OpenSeadragon on an info.json of this server
// (iiif.html?url=<base URI>/info.json), as an archive's viewer would open an object.

import { pageParam } from "./api.js";
import { actualPixels, chooseDrawer, crispWhenMagnified, exactTilesWhenPixelAligned, OSD } from "./deepzoom.js";
import { h, showError } from "./dom.js";

async function main() {
  const page = document.getElementById("page");
  const url = pageParam("url");
  if (!url || new URL(url, document.baseURI).origin !== window.location.origin) {
    showError(page, "Give the info.json of one of this server's IIIF image services: iiif.html?url=<base URI>/info.json");
    document.body.dataset.ready = "true";
    return;
  }
  const box = h("div", { id: "iiif-osd", role: "img", "aria-label": `IIIF image ${url}` });
  const actual = h("button", { type: "button", class: "secondary", id: "actual-pixels" }, "1:1 pixels");
  document.getElementById("subtitle").replaceChildren("Image service ", h("a", { href: url, class: "mono" }, url));
  page.replaceChildren(box, h("p", {}, actual));
  // OpenSeadragon asks for jpg tiles unless told: ask for lossless png (?format=jpg: jpg)
  let info;
  try {
    const response = await fetch(url, { headers: { Accept: "application/json" } });
    if (!response.ok) throw new Error(`HTTP ${response.status} for ${url}`);
    info = await response.json();
  } catch (error) {
    showError(page, `The image service could not be opened: ${error.message}`);
    document.body.dataset.ready = "true";
    return;
  }
  const format = pageParam("format") === "jpg" ? "jpg" : "png";
  const viewer = OSD({
    element: box,
    prefixUrl: "vendor/openseadragon/images/",
    drawer: chooseDrawer(),
    tileSources: { ...info, tileFormat: format },
    showNavigator: true,
    minPixelRatio: 0.9,
    immediateRender: true,
    blendTime: 0,
  });
  box.viewer = viewer;
  exactTilesWhenPixelAligned(viewer);
  crispWhenMagnified(viewer);
  actual.addEventListener("click", () => actualPixels(viewer));
  viewer.addHandler("open-failed", (event) => {
    showError(page, `The image service could not be opened: ${event.message}`);
    document.body.dataset.ready = "true";
  });
  viewer.world.addOnceHandler("add-item", (event) => {
    const ready = () => {
      document.body.dataset.ready = "true";
    };
    if (event.item.getFullyLoaded()) ready();
    else event.item.addOnceHandler("fully-loaded-change", ready);
  });
}

main();
