// What every deep-zoom view of the viewer shares: OpenSeadragon (loaded by the page as a
// classic script from the npm package), the choice of its drawer, and exact pixels at 1:1.

import { pageParam } from "./api.js";

export const OSD = window.OpenSeadragon;

/**
 * The OpenSeadragon drawer: WebGL where a GPU draws it (it lays abutting tiles exactly),
 * else the 2-D canvas (WebGL in software, SwiftShader or llvmpipe, takes seconds a frame).
 * ``?drawer=webgl`` or ``?drawer=canvas`` on the page's URL forces one.
 */
export function chooseDrawer() {
  const asked = pageParam("drawer");
  if (asked === "webgl" || asked === "canvas") return [asked];
  const gl = document.createElement("canvas").getContext("webgl2");
  const info = gl?.getExtension("WEBGL_debug_renderer_info");
  const renderer = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
  gl?.getExtension("WEBGL_lose_context")?.loseContext();
  return !gl || /swiftshader|llvmpipe|softpipe|software/i.test(renderer) ? ["canvas"] : ["webgl", "canvas"];
}

/**
 * Let the 2-D canvas drawer lay tiles edge to edge when the view is pixel-aligned.
 *
 * It draws every tile one pixel larger to hide seams at fractional positions, which
 * shifts the pixels of a view at 1:1. When each image pixel covers a whole number of
 * canvas pixels and the image's corner sits on a canvas pixel, tile edges fall on pixel
 * edges and there is no seam to hide: then the tiles are drawn at their size, so the
 * canvas shows the tiles' pixels exactly (the "1:1 pixels" button aligns the view so).
 * (minimumOverlapRequired is the drawer's own hook for this, OpenSeadragon 6.)
 */
export function exactTilesWhenPixelAligned(viewer) {
  const drawer = viewer.drawer;
  if (drawer.getType() !== "canvas" || typeof drawer.minimumOverlapRequired !== "function") return;
  const enlarge = drawer.minimumOverlapRequired.bind(drawer);
  drawer.minimumOverlapRequired = (item) => !pixelAligned(viewer, item) && enlarge(item);
}

function pixelAligned(viewer, item) {
  const ratio = window.devicePixelRatio || 1;
  const perPixel = item.viewportToImageZoom(viewer.viewport.getZoom(true)) * ratio;
  const whole = Math.round(perPixel);
  if (whole < 1 || Math.abs(perPixel - whole) > 1e-6) return false;
  const corner = item.imageToViewerElementCoordinates(new OSD.Point(0, 0)).times(ratio);
  return Math.abs(corner.x - Math.round(corner.x)) < 1e-3 && Math.abs(corner.y - Math.round(corner.y)) < 1e-3;
}

/** Zoom to one image pixel per canvas pixel, the image's corner on a canvas pixel. */
export function actualPixels(viewer) {
  const item = viewer.world.getItemAt(0);
  const ratio = window.devicePixelRatio || 1;
  viewer.viewport.zoomTo(item.imageToViewportZoom(1 / ratio), null, true);
  const corner = item.imageToViewerElementCoordinates(new OSD.Point(0, 0)).times(ratio);
  const shift = new OSD.Point(corner.x - Math.round(corner.x), corner.y - Math.round(corner.y));
  viewer.viewport.panBy(viewer.viewport.deltaPointsFromPixels(shift.divide(ratio)), true);
  viewer.forceRedraw();
}

/** Magnified pixels stay square (no blur at 1:1 and beyond): what a measurement shows. */
export function crispWhenMagnified(viewer) {
  const update = () => {
    const item = viewer.world.getItemAt(0);
    if (!item) return;
    const magnified = item.viewportToImageZoom(viewer.viewport.getZoom(true)) >= 0.999;
    viewer.drawer.setImageSmoothingEnabled(!magnified);
  };
  viewer.addHandler("zoom", update);
  viewer.addHandler("animation-finish", update);
}
