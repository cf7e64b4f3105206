"""Deep-zoom tiling of RTI exports (``layout=deepzoom``): the tiles assemble to the planes.

The layout, from OpenLIME's ``LayoutTiles`` (type ``deepzoom``): ``plane_j.dzi`` gives
``TileSize``, ``Overlap``, ``Format`` and ``Size``; with ``n = ceil(log2(max(W, H) /
TileSize)) + 1`` levels, level ``n - 1`` is full resolution, level ``l`` is
``ceil(W / 2^(n - 1 - l))`` pixels wide (and high likewise), and its tile ``(col, row)`` is
``plane_j_files/l/col_row.<Format>``. The tests assemble the tiles of each level, compare
the full-resolution level with the single-image export's planes and each coarser level
with the 2 x 2 mean of the finer one's plane values, and decode a deep-zoom export of an
object too large for a single-image export.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import xml.etree.ElementTree as ET
import zipfile

import imagecodecs
import numpy as np
import pytest

import service.rti.export as rti_export
from tests.service import test_rti_export as single_image
from tests.service.test_rti_export import (
    HEIGHT,
    NODE_MAX_CODES,
    WIDTH,
    _decode_bilinear,
    _node,
    _tile,
)

# the single-image export tests' object (fixtures)
scene, estimator = single_image.scene, single_image.estimator
client, object_id = single_image.client, single_image.object_id

TILE = 16  # 64 x 48 pixels: levels of 16 x 12 (one tile), 32 x 24 and 64 x 48
DZ = "{http://schemas.microsoft.com/deepzoom/2008}"


def _zip(client, object_id, **params):
    response = client.get(f"/v1/objects/{object_id}/export/relight", params=params)
    assert response.status_code == 200, response.text
    return zipfile.ZipFile(io.BytesIO(response.content))


def _levels(archive, info):
    """Codes (H_l, W_l, nplanes) of every level, assembled from the tiles."""
    dzi = ET.fromstring(archive.read("plane_0.dzi"))
    size = dzi.find(f"{DZ}Size")
    width, height = int(size.get("Width")), int(size.get("Height"))
    tile, overlap, fmt = int(dzi.get("TileSize")), int(dzi.get("Overlap")), dzi.get("Format")
    assert (width, height, overlap, fmt) == (info["width"], info["height"], 0, info["format"])
    n = math.ceil(math.log2(max(width, height) / tile)) + 1
    decode = imagecodecs.png_decode if fmt == "png" else imagecodecs.jpeg8_decode
    levels = []
    for level in range(n):
        factor = 2 ** (n - 1 - level)
        w, h = -(-width // factor), -(-height // factor)
        images = []
        for j in range(-(-info["nplanes"] // 3)):
            image = np.zeros((h, w, 3), dtype=np.uint8)
            for row in range(-(-h // tile)):
                for col in range(-(-w // tile)):
                    name = f"plane_{j}_files/{level}/{col}_{row}.{fmt}"
                    part = decode(archive.read(name))
                    y0, x0 = row * tile, col * tile
                    assert part.shape == (min(tile, h - y0), min(tile, w - x0), 3), name
                    image[y0 : y0 + part.shape[0], x0 : x0 + part.shape[1]] = part
            images.append(image)
        levels.append(np.concatenate(images, axis=-1)[..., : info["nplanes"]])
    return levels


def _values(info, codes):
    material = info["materials"][0]
    return (codes / 255.0 - np.array(material["bias"])) * np.array(material["scale"])


def _halve(x):
    """2 x 2 mean, an odd last row or column repeated."""
    if x.shape[0] % 2:
        x = np.concatenate([x, x[-1:]], axis=0)
    if x.shape[1] % 2:
        x = np.concatenate([x, x[:, -1:]], axis=1)
    return (x[0::2, 0::2] + x[1::2, 0::2] + x[0::2, 1::2] + x[1::2, 1::2]) / 4


@pytest.mark.parametrize("kind", ["bln", "ptm"])
def test_tiles_assemble_to_the_single_image_planes(client, object_id, kind):
    params = {"type": kind, "format": "png", "resolution": 8}
    archive = _zip(client, object_id, **params, layout="deepzoom", tile_size=TILE)
    info = json.loads(archive.read("info.json"))
    assert info["deepzoom"] == {"tile_size": TILE, "levels": 3, "overlap": 0}
    levels = _levels(archive, info)
    assert [level.shape[:2] for level in levels] == [(12, 16), (24, 32), (HEIGHT, WIDTH)]

    single = zipfile.ZipFile(
        io.BytesIO(client.get(f"/v1/objects/{object_id}/export/relight", params=params).content)
    )
    single_info = json.loads(single.read("info.json"))
    for key in ("scale", "bias"):
        np.testing.assert_allclose(
            info["materials"][0][key], single_info["materials"][0][key], rtol=1e-5, atol=1e-7
        )
    codes = np.concatenate(
        [
            imagecodecs.png_decode(single.read(f"plane_{j}.png"))
            for j in range(-(-info["nplanes"] // 3))
        ],
        axis=-1,
    )[..., : info["nplanes"]]
    difference = np.abs(levels[-1].astype(int) - codes)
    # the same float32 products on tiles instead of bands of rows: a code at a rounding tie
    assert difference.max() <= 1 and np.mean(difference == 0) > 0.99

    step = np.array(info["materials"][0]["scale"]) / 255.0  # one code of each plane
    for coarse, fine in itertools.pairwise(levels):
        expected = _halve(_values(info, fine.astype(np.float64)))
        error = np.abs(_values(info, coarse.astype(np.float64)) - expected)
        assert np.all(error <= step + 1e-9), (error / step).max()


def test_deepzoom_exports_an_object_too_large_for_one_image(client, object_id, monkeypatch):
    monkeypatch.setattr(rti_export, "MAX_EXPORT_VALUES", HEIGHT * WIDTH)  # fewer than it has
    url = f"/v1/objects/{object_id}/export/relight"
    refused = client.get(url, params={"type": "bln", "format": "png"})
    assert refused.status_code == 413, refused.text
    assert refused.json()["limit"] == HEIGHT * WIDTH
    archive = _zip(
        client, object_id, type="bln", format="png", resolution=8, layout="deepzoom", tile_size=TILE
    )
    info = json.loads(archive.read("info.json"))
    values = _values(info, _levels(archive, info)[-1].astype(np.float64))
    scale = info["exposure"]["scale"]
    for i, j in [(3, 4), (5, 5)]:
        light = _node(info, i, j)
        decoded = np.clip(_decode_bilinear(info, values, light) * 255, 0, 255)
        tile = _tile(client, object_id, light, scale)
        assert np.max(np.abs(decoded[..., 0] - tile)) <= NODE_MAX_CODES


def test_bad_tile_sizes(client, object_id):
    url = f"/v1/objects/{object_id}/export/relight"
    for size in (8, 17, 4096):
        response = client.get(url, params={"type": "ptm", "layout": "deepzoom", "tile_size": size})
        assert response.status_code == 422, (size, response.text)
        assert response.headers["content-type"] == "application/problem+json"
    response = client.get(url, params={"type": "ptm", "layout": "zoomify"})
    assert response.status_code == 422
