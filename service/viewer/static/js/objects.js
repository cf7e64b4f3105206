// URLs of a stored object's resources (the objects API of issue 11, section 1).

import { apiUrl } from "./api.js";

/** A small relit picture of the object (the rig's first illumination, auto exposure). */
export function objectThumbnailUrl(object) {
  return apiUrl(`objects/${encodeURIComponent(object.id)}/thumbnail.png`).href;
}
