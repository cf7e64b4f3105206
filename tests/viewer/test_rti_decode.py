"""A PTM export decoded in Chromium, on a canvas, as OpenLIME's ShaderRTI decodes it.

The page is the test's own (``page.set_content``): it draws the zip's plane PNGs on a
canvas, reads their codes back with ``getImageData`` and evaluates, per pixel and colour,
the PTM formula of relight's info.json: plane value ``(code / 255 - bias) * scale``
(materials[0]), image j holding planes 3 j .. 3 j + 2 in R, G, B, and colour k at light l
is ``sum_j b_j(l) value_{3 j + k}`` with b = (1, lx, ly, lx^2, lx ly, ly^2); the result
times 255 is written to a second canvas and read back. The JavaScript is written here from
the format, not taken from the service.

The object is the in-plane synthetic one: its relighting depends on the light's angle in
the incidence plane, so a light (sin t, 0, cos t) is compared with the relit tile at
theta_deg = t, at the exposure the export records (info.json's ``exposure.scale``).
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

from tests.service._images_synthetic import (
    NOISE_RELATIVE,
    TRAINING,
    make_object,
    png_bytes,
    rig_definition,
    tiff_bytes,
)
from tests.viewer.conftest import REPORT

HEIGHT, WIDTH = 48, 64  # one tile at full resolution (max_level 6)
THETA_DEG = 30.0
#: The canvas's value is rounded to a code (half a step) and may differ from the float
#: decode by one step where the float lies near a half (float32 in the browser's colour
#: path); the tile is itself rounded to a code (half a step).
CANVAS_CODES = 1.0
TILE_ROUNDING_CODES = 0.5

DECODE_PAGE = """<!doctype html>
<html><head><title>PTM decode</title></head>
<body style="margin:0;background:#222;color:#eee;font:14px sans-serif">
<p id="caption">decoding</p>
<canvas id="decoded" style="image-rendering:pixelated;width:512px"></canvas>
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

function ptmBasis(l) {
  const [lx, ly] = l;
  return [1, lx, ly, lx * lx, lx * ly, ly * ly];
}

window.decodePtm = async function (info, planeUrls, light) {
  const { width, height, nplanes } = info;
  const { scale, bias } = info.materials[0];
  const images = await Promise.all(planeUrls.map((u) => codes(u, width, height)));
  const b = ptmBasis(light);
  const canvas = document.getElementById("decoded");
  canvas.width = width;
  canvas.height = height;
  const context = canvas.getContext("2d");
  const out = context.createImageData(width, height);
  for (let p = 0; p < width * height; p++) {
    for (let k = 0; k < 3; k++) {
      let sum = 0;
      for (let j = 0; j < b.length; j++) {
        const plane = 3 * j + k;
        if (plane >= nplanes) break;
        const code = images[Math.floor(plane / 3)][4 * p + (plane % 3)];
        sum += b[j] * (code / 255 - bias[plane]) * scale[plane];
      }
      out.data[4 * p + k] = Math.round(Math.min(Math.max(sum, 0), 1) * 255);
    }
    out.data[4 * p + 3] = 255;
  }
  context.putImageData(out, 0, 0);
  document.getElementById("caption").textContent =
    "PTM decoded at light (" + light.map((v) => v.toFixed(3)).join(", ") + ")";
  return Array.from(context.getImageData(0, 0, width, height).data);
};
document.body.dataset.ready = "true";
</script></body></html>
"""


@pytest.fixture(scope="module")
def rti_object(api: httpx.Client) -> str:
    scene = make_object(height=HEIGHT, width=WIDTH)
    rig = api.post("/v1/rigs", json=rig_definition(scene.sensitivity))
    assert rig.status_code in (200, 201), rig.text
    training = {
        "method": "wiener",
        "noise": {"relative": NOISE_RELATIVE},
        "samples": {"model": "ward", "parameters": TRAINING},
    }
    estimator = api.post(f"/v1/rigs/{rig.json()['id']}/estimators", json=training)
    assert estimator.status_code in (200, 201), estimator.text
    files = [
        ("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff")),
        ("dark", ("dark.png", png_bytes(scene.dark), "image/png")),
        ("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")),
    ]
    data = {"estimator_id": estimator.json()["id"], "label": "synthetic RTI export"}
    response = api.post("/v1/objects", files=files, data=data, timeout=300.0)
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def _plane_values(info: dict[str, Any], planes: list[bytes]) -> np.ndarray:
    codes = np.concatenate([imagecodecs.png_decode(p) for p in planes], axis=-1)
    codes = codes[..., : info["nplanes"]].astype(np.float64)
    material = info["materials"][0]
    return (codes / 255.0 - np.array(material["bias"])) * np.array(material["scale"])


def _rgb(image: np.ndarray) -> np.ndarray:
    """A tile as (H, W, 3) floats: a grey tile is the same value in each colour."""
    image = image.astype(np.float64)
    if image.ndim == 2:
        return np.repeat(image[..., None], 3, axis=-1)
    return image[..., :3]


def _export(api: httpx.Client, object_id: str, **params: Any) -> tuple[dict, list[bytes]]:
    """The PTM export with PNG planes: its info.json and its plane images' bytes."""
    response = api.get(
        f"/v1/objects/{object_id}/export/relight", params={"type": "ptm", "format": "png", **params}
    )
    assert response.status_code == 200, response.text
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    info = json.loads(archive.read("info.json"))
    planes = [archive.read(f"plane_{j}.png") for j in range(-(-info["nplanes"] // 3))]
    return info, planes


def _relit(api: httpx.Client, object_id: str, scale: float) -> np.ndarray:
    """The relit tile at THETA_DEG and a scale, as float codes (the TIFF tile)."""
    tile = api.get(
        f"/v1/objects/{object_id}/tiles/6/0/0.tif",
        params={"theta_deg": THETA_DEG, "scale": scale},
    )
    assert tile.status_code == 200, tile.text
    return _rgb(imagecodecs.tiff_decode(tile.content))


def test_ptm_export_decodes_on_a_canvas_to_the_relit_tile(
    api: httpx.Client, rti_object: str, page: tuple[Any, Any], screenshot_dir: Path
) -> None:
    t = math.radians(THETA_DEG)
    light = [math.sin(t), 0.0, math.cos(t)]
    # the automatic exposure saturates most of this light's tile: export at an exposure
    # that keeps its brightest pixel at about 240 codes, so the comparison is not of 255s
    auto = _export(api, rti_object)[0]["exposure"]["scale"]
    brightest = _relit(api, rti_object, auto).max()
    info, planes = _export(api, rti_object, scale=auto * 240.0 / brightest)
    assert (info["type"], info["colorspace"], info["nplanes"]) == ("ptm", "rgb", 18)
    assert (info["width"], info["height"]) == (WIDTH, HEIGHT)

    scale = info["exposure"]["scale"]
    relit = _relit(api, rti_object, scale)  # codes, float
    png_tile = api.get(
        f"/v1/objects/{rti_object}/tiles/6/0/0.png",
        params={"theta_deg": THETA_DEG, "scale": scale},
    )
    assert png_tile.status_code == 200, png_tile.text
    tile_codes = _rgb(imagecodecs.png_decode(png_tile.content))
    assert relit.shape == tile_codes.shape == (HEIGHT, WIDTH, 3)
    assert 200 < relit.max() < 255, relit.max()  # bright, and not saturated

    # the PTM fit's error at this light, by the same formula in numpy (float, not rounded),
    # against the relit value clipped to the codes a tile holds
    values = _plane_values(info, planes)
    lx, ly = light[0], light[1]
    b = np.array([1.0, lx, ly, lx * lx, lx * ly, ly * ly])
    decoded = np.clip(np.einsum("j,hwjk->hwk", b, values.reshape(HEIGHT, WIDTH, 6, 3)), 0, 1)
    decoded *= 255.0
    fit_error = np.abs(decoded - np.clip(relit, 0.0, 255.0))

    tab, log = page
    tab.set_content(DECODE_PAGE)
    tab.wait_for_selector("body[data-ready='true']")
    urls = ["data:image/png;base64," + base64.b64encode(p).decode() for p in planes]
    pixels = tab.evaluate(
        "([info, urls, light]) => window.decodePtm(info, urls, light)", [info, urls, light]
    )
    canvas = np.array(pixels, dtype=np.float64).reshape(HEIGHT, WIDTH, 4)[..., :3]
    tab.screenshot(path=str(screenshot_dir / "rti-ptm-decode.png"))
    log.check()

    # the canvas is the format's decode, rounded to a code
    against_float = np.abs(canvas - decoded)
    assert against_float.max() <= 0.5 + CANVAS_CODES, against_float.max()
    # and our relit tile at that light within 8-bit quantisation plus the fit's error
    tolerance = fit_error + 0.5 + CANVAS_CODES + TILE_ROUNDING_CODES
    against_tile = np.abs(canvas - tile_codes)
    assert np.all(against_tile <= tolerance), (against_tile - tolerance).max()
    REPORT.append(
        f"PTM export decoded on a canvas at theta {THETA_DEG:g} deg, scale {scale:.4g}: "
        f"|canvas - float decode| max {against_float.max():.2f} codes; "
        f"|canvas - relit tile| max {against_tile.max():.2f}, rms "
        f"{np.sqrt(np.mean(against_tile**2)):.2f} codes; PTM fit error max "
        f"{fit_error.max():.2f}, rms {np.sqrt(np.mean(fit_error**2)):.2f} codes"
    )
