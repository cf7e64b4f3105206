"""RTI exports of a dome capture decoded in Chromium, on a canvas, as OpenLIME's ShaderRTI does.

The object is captured on a dome (a hemisphere rig of 25 directional lights: rings at 20,
45 and 70 degrees and one overhead), a glossy Ward relief whose frames v = H f are made
here from the rig's own system matrix and directions. Its ``bln`` export (OpenLIME's
bilinear light basis with PCA planes, colour space ``mrgb``) carries the estimator's own
relighting; the page decodes it, and a PTM export, with JavaScript written here from the
format description (relight's info.json, OpenLIME's ShaderRTI), not from the service:

- a plane's value is ``(code / 255 - bias_p) * scale_p`` (materials[0]); image j holds
  planes 3 j .. 3 j + 2 in R, G, B;
- ``bilinear``/``mrgb``: the basis bytes are (nplanes + 1) x R^2 x 3, plane 0 ``q / 255``
  (the mean), plane p ``(q - 127) / range[p - 1]``; a light l has the bilinear weights of
  its cell at x = ((lx + ly) / s + 1) / 2 (R - 1), y = ((ly - lx) / s + 1) / 2 (R - 1),
  s = |lx| + |ly| + |lz| (the cell clamped to the grid); colour k is
  ``W_0k + sum_p W_pk value_{p - 1}`` with W the basis weighted by those weights;
- ``ptm``/``rgb``: colour k is ``sum_j b_j(l) value_{3 j + k}``, b = (1, lx, ly, lx^2,
  lx ly, ly^2).

The canvas holds the decoded value times 255, rounded. It is compared pixel by pixel with
the service's relit tile (PNG, the same exposure: info.json's ``exposure.scale``):

- at node lights of the basis that are not lights of the capture (held out of the
  estimate), within 8-bit quantisation;
- at held-out lights between nodes, with the same lights' bilinear blend of the relit
  tiles at the cell's four nodes (what the format can carry), within 8-bit quantisation;
  the difference from the relit tile at the light itself (the basis' interpolation error)
  is reported and bounded by a PSNR.
"""

from __future__ import annotations

import base64
import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import httpx
import imagecodecs
import numpy as np
import pytest

from models.reflectance.hemisphere import reflectance_field
from tests.service._images_synthetic import tiff_bytes
from tests.viewer.conftest import REPORT

HEIGHT, WIDTH = 48, 64  # one tile at full resolution (max_level 6)
RESOLUTION = 17  # bilinear nodes per side: about 6 degrees apart
NOISE_RELATIVE = 0.005

#: |canvas - tile| at most: each of the canvas and the tile rounded to a code (half a step
#: each), plus the planes' own 8-bit rounding at the light (`_float_bln`), plus the PCA
#: truncation (planes chosen for 0.25 codes RMS; this allows a code at a pixel).
ROUNDING_CODES = 1.0
TRUNCATION_CODES = 1.0
#: RMS of |canvas - tile|: rounding to codes is about 0.4 of these, the planes' a little more.
QUANTISATION_RMS_CODES = 0.6
#: The canvas against the same formula in float64 (rounding, float32 colour path).
CANVAS_CODES = 1.5
#: Between nodes the bilinear basis interpolates the relighting: PSNR (peak 255) of the
#: canvas against the relit tile at the light itself.
BETWEEN_NODES_PSNR_DB = 30.0


def _dome_directions() -> list[list[float]]:
    lights = []
    for elevation, offset in ((20.0, 0.0), (45.0, 22.5), (70.0, 0.0)):
        for k in range(8):
            a, e = math.radians(45.0 * k + offset), math.radians(elevation)
            lights.append([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return [*lights, [0.0, 0.0, 1.0]]


CAPTURE = np.array(_dome_directions())
DOME: dict[str, Any] = {
    "label": "rti decode dome",
    "directions": {"hemisphere": {"resolution_deg": 10}},
    "sensitivity": 1.0,
    "illuminations": [{"directional": {"direction": d}} for d in CAPTURE.tolist()],
}
TRAINING: dict[str, Any] = {
    "method": "wiener",
    "noise": {"relative": 0.01},
    "samples": {
        "model": "ward",
        "parameters": {"rho_d": [0.2, 0.5, 0.8], "rho_s": [0.0, 0.1], "alpha": [0.2, 0.4]},
        "normals": {"max_tilt_deg": 60},
    },
}

DECODE_PAGE = """<!doctype html>
<html><head><title>RTI decode</title></head>
<body style="margin:0;background:#222;color:#eee;font:13px sans-serif">
<div id="rows"></div>
<script>
async function codes(url, width, height) {
  const image = new Image();
  image.src = url;
  await image.decode();
  const canvas = new OffscreenCanvas(width, height);
  const context = canvas.getContext("2d", { colorSpace: "srgb" });
  context.drawImage(image, 0, 0);
  return context.getImageData(0, 0, width, height).data;
}

function planeValue(info, images, p, pixel) {
  const { scale, bias } = info.materials[0];
  const code = images[Math.floor(p / 3)][4 * pixel + (p % 3)];
  return (code / 255 - bias[p]) * scale[p];
}

// bilinear (mrgb): the basis of the light's node cell, weighted, for the mean and each plane
function blnWeights(info, light) {
  const R = info.resolution, np = info.nplanes, range = info.materials[0].range;
  const [lx, ly, lz] = light;
  const s = Math.abs(lx) + Math.abs(ly) + Math.abs(lz);
  const x = (((lx + ly) / s + 1) / 2) * (R - 1);
  const y = (((ly - lx) / s + 1) / 2) * (R - 1);
  const sx = Math.min(R - 2, Math.max(0, Math.floor(x)));
  const sy = Math.min(R - 2, Math.max(0, Math.floor(y)));
  const dx = x - sx, dy = y - sy;
  const corners = [
    [sx, sy, (1 - dx) * (1 - dy)], [sx + 1, sy, dx * (1 - dy)],
    [sx, sy + 1, (1 - dx) * dy], [sx + 1, sy + 1, dx * dy],
  ];
  const w = new Float64Array((np + 1) * 3);
  for (let p = 0; p <= np; p++) {
    for (let k = 0; k < 3; k++) {
      for (const [cx, cy, weight] of corners) {
        const q = info.basis[(p * R * R + cx + cy * R) * 3 + k];
        w[3 * p + k] += weight * (p === 0 ? q / 255 : (q - 127) / range[p - 1]);
      }
    }
  }
  return w;
}

function decodeBln(info, images, light, pixel, k, w) {
  let value = w[k];
  for (let p = 0; p < info.nplanes; p++) {
    value += w[3 * (p + 1) + k] * planeValue(info, images, p, pixel);
  }
  return value;
}

function decodePtm(info, images, light, pixel, k) {
  const [lx, ly] = light;
  const b = [1, lx, ly, lx * lx, lx * ly, ly * ly];
  let value = 0;
  for (let j = 0; j < b.length; j++) value += b[j] * planeValue(info, images, 3 * j + k, pixel);
  return value;
}

window.decodeExport = async function (info, planeUrls, light, caption, tileUrl) {
  const { width, height } = info;
  const images = await Promise.all(planeUrls.map((u) => codes(u, width, height)));
  const w = info.type === "bilinear" ? blnWeights(info, light) : null;
  const row = document.createElement("div");
  row.style.cssText = "display:flex;gap:8px;align-items:center;margin:4px";
  const canvas = document.createElement("canvas");
  canvas.width = width;
  canvas.height = height;
  canvas.style.cssText = "image-rendering:pixelated;width:256px";
  const context = canvas.getContext("2d");
  const out = context.createImageData(width, height);
  for (let pixel = 0; pixel < width * height; pixel++) {
    for (let k = 0; k < 3; k++) {
      const value = w ? decodeBln(info, images, light, pixel, k, w)
                      : decodePtm(info, images, light, pixel, k);
      out.data[4 * pixel + k] = Math.round(Math.min(Math.max(value, 0), 1) * 255);
    }
    out.data[4 * pixel + 3] = 255;
  }
  context.putImageData(out, 0, 0);
  const tile = document.createElement("img");
  tile.src = tileUrl;
  tile.style.cssText = "image-rendering:pixelated;width:256px";
  const label = document.createElement("span");
  label.textContent = caption + " | left: decoded on the canvas, right: the relit tile";
  row.append(canvas, tile, label);
  document.getElementById("rows").append(row);
  await tile.decode();
  return Array.from(context.getImageData(0, 0, width, height).data);
};
document.body.dataset.ready = "true";
</script></body></html>
"""


def _relief() -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) unit normals of a bumpy relief and (H, W) diffuse albedo, two halves."""
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH] / WIDTH
    height = 0.05 * np.sin(11 * cols) * np.cos(9 * rows) + 0.05 * np.exp(
        -((cols - 0.5) ** 2 + (rows - 0.37) ** 2) / 0.015
    )
    gy, gx = np.gradient(height, 1 / WIDTH)
    normals = np.dstack([-gx, gy, np.ones_like(gx)])  # rows go down, y up
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    albedo = np.where(cols < 0.5, 0.35, 0.7)
    return normals, albedo


@pytest.fixture(scope="module")
def dome_object(api: httpx.Client) -> str:
    rig = api.post("/v1/rigs", json=DOME)
    assert rig.status_code in (200, 201), rig.text
    rig_id = rig.json()["id"]
    estimator = api.post(f"/v1/rigs/{rig_id}/estimators", json=TRAINING, timeout=300.0)
    assert estimator.status_code in (200, 201), estimator.text
    H = np.array(api.get(f"/v1/rigs/{rig_id}/system-matrix").json()["H"])
    directions = np.array(api.get(f"/v1/rigs/{rig_id}/directions").json()["directions"])
    normals, albedo = _relief()
    field = reflectance_field(
        "ward",
        directions,
        normals.reshape(-1, 3),
        rho_d=albedo.ravel(),
        rho_s=np.full(albedo.size, 0.08),
        alpha=np.full(albedo.size, 0.25),
    ).reshape(HEIGHT, WIDTH, -1)
    clean = np.einsum("mn,hwn->mhw", H, field)
    noise = np.random.default_rng(7).normal(0.0, NOISE_RELATIVE * clean.mean(), clean.shape)
    files = [("images", ("dome.tif", tiff_bytes((clean + noise).astype(np.float32)), "image/tiff"))]
    data = {"estimator_id": estimator.json()["id"], "label": "synthetic dome relief"}
    response = api.post("/v1/objects", files=files, data=data, timeout=300.0)
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def _light(direction: np.ndarray) -> str:
    return json.dumps({"directional": {"direction": [float(c) for c in direction]}})


def _tile(api: httpx.Client, object_id: str, direction: np.ndarray, scale: float, ext: str):
    response = api.get(
        f"/v1/objects/{object_id}/tiles/6/0/0.{ext}",
        params={"light": _light(direction), "scale": scale},
    )
    assert response.status_code == 200, response.text
    decode = imagecodecs.png_decode if ext == "png" else imagecodecs.tiff_decode
    image = decode(response.content).astype(np.float64)
    image = np.repeat(image[..., None], 3, axis=-1) if image.ndim == 2 else image[..., :3]
    return image, response.content


def _export(api: httpx.Client, object_id: str, **params: Any) -> tuple[dict, list[bytes]]:
    response = api.get(
        f"/v1/objects/{object_id}/export/relight", params={"format": "png", **params}
    )
    assert response.status_code == 200, response.text
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    info = json.loads(archive.read("info.json"))
    planes = [archive.read(f"plane_{j}.png") for j in range(-(-info["nplanes"] // 3))]
    return info, planes


def _node(i: int, j: int) -> np.ndarray:
    """Node (i, j) of the bilinear grid: the octahedral map turned by 45 degrees."""
    u, v = 2 * i / (RESOLUTION - 1) - 1, 2 * j / (RESOLUTION - 1) - 1
    lx, ly = (u - v) / 2, (u + v) / 2
    d = np.array([lx, ly, max(0.0, 1 - abs(lx) - abs(ly))])
    return d / np.linalg.norm(d)


def _angle_to_capture_deg(light: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(CAPTURE @ light, -1, 1))).min())


def _decode(
    tab: Any, info: dict, planes: list[bytes], light: np.ndarray, caption: str, tile: bytes
):
    urls = ["data:image/png;base64," + base64.b64encode(p).decode() for p in planes]
    tile_url = "data:image/png;base64," + base64.b64encode(tile).decode()
    pixels = tab.evaluate(
        "([info, urls, light, caption, tile]) => "
        "window.decodeExport(info, urls, light, caption, tile)",
        [info, urls, [float(c) for c in light], caption, tile_url],
    )
    return np.array(pixels, dtype=np.float64).reshape(HEIGHT, WIDTH, 4)[..., :3]


def _float_bln(info: dict, planes: list[bytes], light: np.ndarray) -> tuple[np.ndarray, float]:
    """The bilinear formula in float64 (the same description as the page's), and the most
    the planes' 8-bit rounding moves it at this light: half a step of each plane's scale,
    weighted by the basis there, in codes."""
    codes = np.concatenate([imagecodecs.png_decode(p) for p in planes], axis=-1)
    k, R = info["nplanes"], info["resolution"]
    material = info["materials"][0]
    scale = np.array(material["scale"])
    values = (codes[..., :k] / 255.0 - np.array(material["bias"])) * scale
    q = np.array(info["basis"], dtype=np.float64).reshape(k + 1, R * R, 3)
    basis = np.concatenate(
        [q[:1] / 255, (q[1:] - 127) / np.array(material["range"])[:, None, None]]
    )
    w = sum(weight * basis[:, i + j * R] for (i, j), weight in _cell(light))
    rounding = float(np.max(0.5 * scale @ np.abs(w[1:])))
    return np.clip(w[0] + values @ w[1:], 0, 1) * 255, rounding


def _cell(light: np.ndarray) -> list[tuple[tuple[int, int], float]]:
    """The four nodes (i, j) of a light's cell and their bilinear weights."""
    s = np.abs(light).sum()
    x = ((light[0] + light[1]) / s + 1) / 2 * (RESOLUTION - 1)
    y = ((light[1] - light[0]) / s + 1) / 2 * (RESOLUTION - 1)
    sx, sy = (min(RESOLUTION - 2, max(0, math.floor(c))) for c in (x, y))
    dx, dy = x - sx, y - sy
    return [
        ((sx, sy), (1 - dx) * (1 - dy)),
        ((sx + 1, sy), dx * (1 - dy)),
        ((sx, sy + 1), (1 - dx) * dy),
        ((sx + 1, sy + 1), dx * dy),
    ]


def _stats(difference: np.ndarray) -> tuple[float, float]:
    return float(np.abs(difference).max()), float(np.sqrt(np.mean(difference**2)))


def _held_out_nodes(count: int = 6) -> list[tuple[int, int]]:
    """Node lights (i, j) at 20 to 80 degrees of elevation and at least 4 degrees from
    every capture light (held out of the estimate), ``count`` of them spread over the grid."""
    nodes = [
        (i, j)
        for j in range(RESOLUTION)
        for i in range(RESOLUTION)
        if 20.0 <= math.degrees(math.asin(_node(i, j)[2])) <= 80.0
        and _angle_to_capture_deg(_node(i, j)) > 4.0
    ]
    return [nodes[round(k * (len(nodes) - 1) / (count - 1))] for k in range(count)]


#: Held-out lights between nodes: (azimuth, elevation) in degrees.
BETWEEN_NODES = [(17.0, 33.0), (128.0, 52.0), (251.0, 27.0), (305.0, 61.0)]


def test_bln_export_of_a_dome_object_decodes_on_a_canvas_to_the_relit_tiles(
    api: httpx.Client, dome_object: str, page: tuple[Any, Any], screenshot_dir: Path
) -> None:
    auto = _export(api, dome_object, type="bln", resolution=RESOLUTION)[0]["exposure"]["scale"]
    held_out = _held_out_nodes()
    nodes = [_node(i, j) for i, j in held_out]
    brightest = max(_tile(api, dome_object, n, auto, "tif")[0].max() for n in nodes)
    # an exposure that keeps the brightest of these tiles at about 230 codes: not 255s
    info, planes = _export(
        api, dome_object, type="bln", resolution=RESOLUTION, scale=auto * 230.0 / brightest
    )
    assert (info["type"], info["colorspace"], info["resolution"]) == (
        "bilinear",
        "mrgb",
        RESOLUTION,
    )
    assert (info["width"], info["height"]) == (WIDTH, HEIGHT)
    scale = info["exposure"]["scale"]
    tab, log = page
    tab.set_content(DECODE_PAGE)
    tab.wait_for_selector("body[data-ready='true']", state="attached")

    at_nodes, against_float, bounds = [], [], []
    for (i, j), light in zip(held_out, nodes, strict=True):
        tile, png = _tile(api, dome_object, light, scale, "png")
        elevation = math.degrees(math.asin(light[2]))
        canvas = _decode(tab, info, planes, light, f"bln node ({i}, {j}), {elevation:.0f} deg", png)
        assert tile.max() > 100, tile.max()  # a lit object, not black
        expected, rounding = _float_bln(info, planes, light)
        against_float.append(canvas - expected)
        bound = ROUNDING_CODES + rounding + TRUNCATION_CODES
        assert np.abs(canvas - tile).max() <= bound, ((i, j), np.abs(canvas - tile).max(), bound)
        at_nodes.append(canvas - tile)
        bounds.append(bound)
    node_max, node_rms = _stats(np.array(at_nodes))
    float_max, _ = _stats(np.array(against_float))
    assert float_max <= CANVAS_CODES, float_max
    assert node_rms <= QUANTISATION_RMS_CODES, node_rms

    blended, interpolation, psnrs = [], [], []
    for azimuth, elevation in BETWEEN_NODES:
        a, e = math.radians(azimuth), math.radians(elevation)
        light = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        assert _angle_to_capture_deg(light) > 5.0, (azimuth, elevation)
        blend = sum(
            w * _tile(api, dome_object, _node(*ij), scale, "tif")[0] for ij, w in _cell(light)
        )
        blend = np.clip(blend, 0, 255)
        tile, png = _tile(api, dome_object, light, scale, "png")
        canvas = _decode(tab, info, planes, light, f"bln at ({azimuth:g}, {elevation:g}) deg", png)
        # the blend is of float tiles: the canvas's rounding only, no tile rounding
        bound = ROUNDING_CODES / 2 + _float_bln(info, planes, light)[1] + TRUNCATION_CODES
        assert np.abs(canvas - blend).max() <= bound, ((azimuth, elevation), bound)
        blended.append(canvas - blend)
        bounds.append(bound)
        interpolation.append(canvas - tile)
        psnrs.append(10 * math.log10(255.0**2 / np.mean((canvas - tile) ** 2)))
    blend_max, blend_rms = _stats(np.array(blended))
    assert blend_rms <= QUANTISATION_RMS_CODES, blend_rms
    assert min(psnrs) > BETWEEN_NODES_PSNR_DB, psnrs
    tab.screenshot(path=str(screenshot_dir / "rti-bln-dome-decode.png"), full_page=True)
    log.check()
    tile_max, tile_rms = _stats(np.array(interpolation))
    REPORT.append(
        f"bln export (R = {RESOLUTION}, {info['nplanes']} planes) of a dome object on a canvas: "
        f"held-out node lights |canvas - relit tile| max {node_max:.2f}, rms {node_rms:.2f} "
        f"codes (bounds {min(bounds):.2f}-{max(bounds):.2f}; canvas vs float decode max "
        f"{float_max:.2f}); between nodes |canvas - blend "
        f"of node tiles| max {blend_max:.2f}, rms {blend_rms:.2f}; |canvas - relit tile| max "
        f"{tile_max:.2f}, rms {tile_rms:.2f} codes, PSNR {min(psnrs):.1f}-{max(psnrs):.1f} dB"
    )


def test_ptm_export_of_the_dome_object_decodes_on_a_canvas_as_the_formula(
    api: httpx.Client, dome_object: str, page: tuple[Any, Any]
) -> None:
    info, planes = _export(api, dome_object, type="ptm")
    assert (info["type"], info["colorspace"], info["nplanes"]) == ("ptm", "rgb", 18)
    codes = np.concatenate([imagecodecs.png_decode(p) for p in planes], axis=-1)
    material = info["materials"][0]
    values = (codes / 255.0 - np.array(material["bias"])) * np.array(material["scale"])
    tab, log = page
    tab.set_content(DECODE_PAGE)
    tab.wait_for_selector("body[data-ready='true']", state="attached")
    worst = 0.0
    for light in (CAPTURE[3], _node(2, 4)):
        lx, ly = light[0], light[1]
        b = np.array([1.0, lx, ly, lx * lx, lx * ly, ly * ly])
        expected = np.clip(np.einsum("j,hwjk->hwk", b, values.reshape(HEIGHT, WIDTH, 6, 3)), 0, 1)
        _, png = _tile(api, dome_object, light, info["exposure"]["scale"], "png")
        canvas = _decode(tab, info, planes, light, "ptm (against the formula only)", png)
        worst = max(worst, float(np.abs(canvas - expected * 255).max()))
    log.check()
    assert worst <= CANVAS_CODES, worst
