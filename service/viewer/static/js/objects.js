// URLs of a stored object's resources (the objects API of issue 11, section 1).

import { apiUrl } from "./api.js";

/** The deep-zoom level at which the whole object fits in one tile. */
export function thumbnailLevel(object) {
  const over = Math.max(object.width, object.height) / object.tile_size;
  return Math.max(0, object.max_level - Math.max(0, Math.ceil(Math.log2(over))));
}

/** The URL of one tile (query: light, layer, angle_deg, scale, gain ...). */
export function tileUrl(object, level, col, row, query = {}) {
  return apiUrl(`objects/${encodeURIComponent(object.id)}/tiles/${level}/${col}/${row}.png`, query)
    .href;
}

/** A small relit picture of the object: the one tile of the level that fits in it. */
export function objectThumbnailUrl(object) {
  return tileUrl(object, thumbnailLevel(object), 0, 0);
}

/** base64url of a string's UTF-8 bytes, without padding. */
function base64url(text) {
  const bytes = new TextEncoder().encode(text);
  let binary = "";
  for (const byte of bytes) binary += String.fromCharCode(byte);
  return btoa(binary).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

/**
 * The IIIF Image API base URI of the object under a view ({light, layer, angle_deg,
 * scale}); the object's own `iiif` member is the default view (the rig's first
 * illumination at the capture's own exposure; scale "auto" is the viewer's choice).
 */
export function iiifBase(object, view = null) {
  if (!view) return object.iiif;
  return object.iiif.replace(/\/[^/]*$/, `/${base64url(JSON.stringify(view))}`);
}
