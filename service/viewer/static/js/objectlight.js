// The virtual light of the object page, one control per kind of rig. Both return
// {element, spec(), snapshot(), setEnabled(lit), name()}: spec() is the illumination JSON
// of the tiles' and the IIIF view's `light`, snapshot() what the page records on
// document.body.dataset once tiles of that light are drawn (for the browser tests).
//
// - planeLight (in-plane rigs): the rig's first illumination moved to the direction theta
//   chosen with the slider or the half-sphere (a source array keeps its distance, count
//   and spacing; point sources turn about the measured point; a distant or measured light
//   becomes a distant light).
// - discLight (hemisphere rigs): a directional light of intensity 1 dragged over the disc
//   (azimuth and elevation, issue 18; elevation at least one step, above the horizon),
//   starting at the rig's first illumination's direction.

import { fmt, h } from "./dom.js";
import { hemisphere } from "./hemisphere.js";
import { lightDisc } from "./lightdisc.js";
import { rigSources } from "./rig3d.js";
import { angles, direction, rounded, unit } from "./sphere.js";

export const STEP_DEG = 0.5;

function degrees(rad) {
  return (rad * 180) / Math.PI;
}

/** The in-plane virtual light's family, from the rig's first illumination. */
export function lightModel(rig) {
  const first = rig.definition.illuminations[0];
  const geometry = rig.geometry[0];
  const nominals = rig.geometry.map((g) => g.nominal_deg).filter((d) => d !== null);
  const grid = rig.angles_deg;
  // how far the first illumination's rays spread around its nominal angle
  const spread = Math.max(
    0,
    ...geometry.sources.map((s) => Math.abs(degrees(Math.atan2(s.x_cm, s.z_cm)) - geometry.nominal_deg)),
  );
  let min = Math.min(...nominals);
  let max = Math.max(...nominals);
  if (!(max > min)) {
    min = grid[0];
    max = grid[grid.length - 1];
  }
  min = Math.max(min, grid[0] + spread);
  max = Math.min(max, grid[grid.length - 1] - spread);
  const snap = (d) => Math.round(d / STEP_DEG) * STEP_DEG;
  const start = geometry.nominal_deg ?? (min + max) / 2;
  let spec;
  if (first.source_array) {
    spec = (theta) => ({ source_array: { ...first.source_array, centre_deg: theta } });
  } else if (first.point_sources) {
    spec = (theta) => {
      const turn = ((theta - geometry.nominal_deg) * Math.PI) / 180;
      const [c, s] = [Math.cos(turn), Math.sin(turn)];
      return {
        point_sources: first.point_sources.map(({ axis, ...source }) => ({
          ...source,
          x_cm: source.x_cm * c + source.z_cm * s,
          z_cm: -source.x_cm * s + source.z_cm * c,
        })),
      };
    };
  } else {
    spec = (theta) => ({ distant: { theta_deg: theta } });
  }
  return {
    min: Math.ceil(min / STEP_DEG) * STEP_DEG,
    max: Math.floor(max / STEP_DEG) * STEP_DEG,
    start: snap(Math.min(max, Math.max(min, start))),
    spec,
  };
}

/** The slider and the half-sphere of an in-plane rig; onChange(started) on every move. */
export function planeLight(rig, onChange) {
  const model = lightModel(rig);
  let theta = model.start;
  const slider = h("input", {
    type: "range",
    id: "light-slider",
    min: model.min,
    max: model.max,
    step: STEP_DEG,
    value: theta,
    "aria-describedby": "light-help",
  });
  const sliderOut = h("output", { for: "light-slider", id: "light-value" }, `${fmt(theta)}\u00b0`);
  const hemiBox = h("div", { id: "hemisphere" });
  const element = h(
    "fieldset",
    {},
    h("legend", {}, "Virtual light"),
    h("label", { for: "light-slider" }, "Direction \u03b8 (deg) ", sliderOut),
    slider,
    h("p", { class: "sub", id: "light-help" }, `From ${fmt(model.min)}\u00b0 to ${fmt(model.max)}\u00b0, the rig's range; arrow keys move it by ${STEP_DEG}\u00b0. Or drag the light on the half-sphere:`),
    hemiBox,
  );
  const widget = hemisphere(hemiBox, {
    min: model.min,
    max: model.max,
    step: STEP_DEG,
    value: theta,
    viewDeg: rig.view_deg,
    label: "Light direction on the half-sphere (drag, or arrow keys)",
    onInput: (value) => set(value),
  });
  function set(value) {
    const started = performance.now();
    if (value === theta) return;
    theta = value;
    slider.value = String(value);
    sliderOut.textContent = `${fmt(value)}\u00b0`;
    widget.set(value);
    onChange(started);
  }
  slider.addEventListener("input", () => set(Number(slider.value)));
  return {
    element,
    spec: () => model.spec(theta),
    snapshot: () => ({ lightDeg: String(theta) }),
    setEnabled(lit) {
      slider.disabled = !lit;
      widget.element.setAttribute("aria-disabled", String(!lit));
      widget.element.style.opacity = lit ? "" : "0.4";
    },
    name: () => `${fmt(theta)}deg`,
  };
}

/** The direction the disc starts at: the rig's first light source's (else straight above). */
function startAngles(rig) {
  const { sources } = rigSources(rig.definition);
  const first = sources.filter((s) => s.illumination === (sources[0]?.illumination ?? -1));
  if (first.length === 0) return { azimuth: 0, elevation: 90 };
  const mean = unit([0, 1, 2].map((j) => first.reduce((sum, s) => sum + s.direction[j], 0)));
  const snap = (d) => Math.round(d / STEP_DEG) * STEP_DEG + 0;
  const { azimuth, elevation } = angles(mean);
  return { azimuth: snap(azimuth), elevation: Math.max(STEP_DEG, snap(elevation)) };
}

/** The light disc of a hemisphere rig; onChange(started) on every move. */
export function discLight(rig, onChange) {
  let value = startAngles(rig);
  const box = h("div", { id: "light-disc-box" });
  const { sources } = rigSources(rig.definition);
  const disc = lightDisc(box, {
    id: "light",
    ...value,
    step: STEP_DEG,
    // a directional light must be above the horizon (z > 0)
    minElevation: STEP_DEG,
    lights: sources.map((s) => s.direction),
    label: "Light direction on the disc, seen from the camera (drag, or arrow keys)",
    onInput: (next) => {
      const started = performance.now();
      value = next;
      onChange(started);
    },
  });
  const element = h(
    "fieldset",
    {},
    h("legend", {}, "Virtual light"),
    h(
      "p",
      { class: "sub", id: "light-help" },
      "A directional light over the hemisphere, seen from the camera: the centre is straight " +
        "above, the rim the horizon; grey dots are the rig's lights. Drag it, or use the arrow " +
        `keys (left/right: azimuth, up/down: elevation, ${STEP_DEG}\u00b0 steps).`,
    ),
    box,
  );
  disc.element.setAttribute("aria-describedby", "light-help");
  return {
    element,
    spec: () => ({ directional: { direction: rounded(direction(value.azimuth, value.elevation)) } }),
    snapshot: () => ({ lightAzimuth: String(value.azimuth), lightElevation: String(value.elevation) }),
    direction: () => direction(value.azimuth, value.elevation),
    setEnabled(lit) {
      disc.element.setAttribute("aria-disabled", String(!lit));
      disc.element.style.opacity = lit ? "" : "0.4";
      for (const input of disc.fields.querySelectorAll("input")) input.disabled = !lit;
    },
    name: () => `az${fmt(value.azimuth)}-el${fmt(value.elevation)}`,
  };
}
