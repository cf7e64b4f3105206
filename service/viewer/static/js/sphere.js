// Directions on the hemisphere in the frame of hemisphere rigs (docs/method.md, "Hemisphere
// rigs"):
// x to the right of the image, y towards its top row, z out of the object's surface.
// Azimuth is measured from +x towards +y, elevation above the z = 0 plane (the
// `azimuth_deg` / `elevation_deg` of the API). The viewer draws the hemisphere as a disc
// seen from the camera above it (orthographic): a direction w is the disc point (w_x, w_y),
// so the disc's right is the image's right and its top the image's top.

const DEG = Math.PI / 180;

/** The unit vector [x, y, z] of an azimuth and an elevation in degrees. */
export function direction(azimuthDeg, elevationDeg) {
  const a = azimuthDeg * DEG;
  const e = elevationDeg * DEG;
  return [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
}

/** {azimuth, elevation} in degrees of a vector (need not be unit); azimuth in (-180, 180]. */
export function angles(vector) {
  const [x, y, z] = vector;
  const horizontal = Math.hypot(x, y);
  return {
    azimuth: horizontal > 0 ? Math.atan2(y, x) / DEG : 0,
    elevation: Math.atan2(z, horizontal) / DEG,
  };
}

/** The vector divided by its length (a zero vector stays zero). */
export function unit(vector) {
  const length = Math.hypot(...vector);
  return length > 0 ? vector.map((c) => c / length) : vector.map(() => 0);
}

/**
 * The direction of a disc point (u, v) in units of the disc's radius (u right, v up):
 * w = (u, v, sqrt(1 - u^2 - v^2)); a point outside the disc is pulled onto its rim.
 */
export function fromDisc(u, v) {
  const r = Math.hypot(u, v);
  if (r >= 1) return [u / r, v / r, 0];
  return [u, v, Math.sqrt(1 - r * r)];
}

/** A unit vector's components rounded to `digits` decimals (short, stable URLs). */
export function rounded(vector, digits = 6) {
  const scale = 10 ** digits;
  return vector.map((c) => Math.round(c * scale) / scale + 0);
}
