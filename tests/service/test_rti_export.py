"""HTTP tests of RTI exports: the zips decode, by the formats' own formulas, to
what the object's relit tiles show.

The decoders are written here from the format descriptions (relight's info.json and
OpenLIME's ShaderRTI), not taken from the service:

- a plane's value is ``(c / 255 - bias) * scale`` (materials[0], one entry per plane;
  image j holds planes 3 j, 3 j + 1, 3 j + 2 in R, G, B);
- ``ptm``, colour space ``rgb``: colour k at light l is sum_j b_j(l) value_{3 j + k},
  b = (1, lx, ly, lx^2, lx ly, ly^2);
- ``bilinear``, colour space ``mrgb``: the basis is (nplanes + 1) x R^2 x 3 bytes, plane 0
  ``q / 255`` (the mean), plane p ``(q - 127) / range[p - 1]``; a light's weights are the
  bilinear weights of its node cell at x = ((lx + ly) / s + 1) / 2 (R - 1),
  y = ((ly - lx) / s + 1) / 2 (R - 1), s = |lx| + |ly| + |lz|; colour k is
  sum_n w_n (basis[0, n, k] + sum_p basis[p, n, k] value_{p - 1}).

The object is in-plane (the synthetic one of tests.service._images_synthetic): its
relighting depends on a light's angle in the incidence plane, atan2(lx, lz), so each
export light is compared with the tile of the distant light at that angle.
"""

from __future__ import annotations

import io
import json
import math
import zipfile

import imagecodecs
import numpy as np
import pytest

from service.rti.formats import read_rti_file
from tests.service._images_synthetic import object_fixtures
from tests.service._images_synthetic import upload_object as _upload

HEIGHT, WIDTH = 48, 64  # one tile at full resolution (max_level 6)
PROBLEM = "application/problem+json"
#: Where the PCA planes are exact (node lights), the decoded value differs from the tile
#: by the 8-bit rounding of the planes, the basis and the tile itself: a few codes at most.
NODE_MAX_CODES = 3.0
NODE_RMS_CODES = 1.0
#: PTM/HSH coefficients decoded from PNG planes are the least-squares fit of the relit
#: values within half a quantisation step of their plane (scale / 510), plus float32.
FIT_RTOL = 1e-4


scene, estimator, client = object_fixtures(HEIGHT, WIDTH)


@pytest.fixture
def object_id(client, scene):
    response = _upload(client, scene)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _export(client, object_id, **params):
    response = client.get(f"/v1/objects/{object_id}/export/relight", params=params)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    info = json.loads(archive.read("info.json"))
    images = []
    for j in range(-(-info["nplanes"] // 3)):
        data = archive.read(f"plane_{j}.{info['format']}")
        decode = imagecodecs.png_decode if info["format"] == "png" else imagecodecs.jpeg8_decode
        images.append(decode(data))
    codes = np.concatenate(images, axis=-1)[..., : info["nplanes"]].astype(np.float64)
    material = info["materials"][0]
    values = (codes / 255.0 - np.array(material["bias"])) * np.array(material["scale"])
    return info, values  # values (H, W, nplanes)


def _theta_deg(light):
    return math.degrees(math.atan2(light[0], light[2]))


def _tile(client, object_id, light, scale, ext="png"):
    """The full-resolution tile under the in-plane light of a direction, at a scale."""
    theta = min(max(_theta_deg(light), -80.0), 80.0)
    response = client.get(
        f"/v1/objects/{object_id}/tiles/6/0/0.{ext}", params={"theta_deg": theta, "scale": scale}
    )
    assert response.status_code == 200, response.text
    if ext == "png":
        return imagecodecs.png_decode(response.content).astype(np.float64)
    return imagecodecs.tiff_decode(response.content).astype(np.float64)


def _bilinear_weights(light, R):
    lx, ly, lz = light
    s = abs(lx) + abs(ly) + abs(lz)
    x = ((lx + ly) / s + 1) / 2 * (R - 1)
    y = ((ly - lx) / s + 1) / 2 * (R - 1)
    sx = min(R - 2, max(0, math.floor(x)))
    sy = min(R - 2, max(0, math.floor(y)))
    dx, dy = x - sx, y - sy
    w = np.zeros(R * R)
    w[sx + sy * R] += (1 - dx) * (1 - dy)
    w[sx + 1 + sy * R] += dx * (1 - dy)
    w[sx + (sy + 1) * R] += (1 - dx) * dy
    w[sx + 1 + (sy + 1) * R] += dx * dy
    return w


def _decode_bilinear(info, values, light):
    R, k = info["resolution"], info["nplanes"]
    q = np.array(info["basis"], dtype=np.float64).reshape(k + 1, R * R, 3)
    ranges = np.array(info["materials"][0]["range"])
    basis = np.concatenate([q[:1] / 255.0, (q[1:] - 127.0) / ranges[:, None, None]])
    weighted = np.einsum("n,pnk->pk", _bilinear_weights(light, R), basis)  # (k + 1, 3)
    return weighted[0] + values @ weighted[1:]  # (H, W, 3)


def _node(info, i, j):
    R = info["resolution"]
    u, v = 2 * i / (R - 1) - 1, 2 * j / (R - 1) - 1
    lx, ly = (u - v) / 2, (u + v) / 2
    light = np.array([lx, ly, 1 - abs(lx) - abs(ly)])
    return light / np.linalg.norm(light)


def _psnr(a, b, peak=255.0):
    return 10 * math.log10(peak**2 / np.mean((a - b) ** 2))


class TestBilinearExport:
    def test_decodes_to_the_relit_tile_at_the_nodes(self, client, object_id):
        info, values = _export(client, object_id, type="bln", format="png", resolution=8)
        assert info["type"] == "bilinear" and info["colorspace"] == "mrgb"
        assert (info["width"], info["height"]) == (WIDTH, HEIGHT)
        assert info["nplanes"] % 3 == 0 and len(info["materials"][0]["scale"]) == info["nplanes"]
        scale = info["exposure"]["scale"]
        errors = []
        for i, j in [(1, 1), (3, 4), (4, 4), (6, 2), (2, 6), (5, 5)]:
            light = _node(info, i, j)
            decoded = np.clip(_decode_bilinear(info, values, light) * 255, 0, 255)
            tile = _tile(client, object_id, light, scale)
            for k in range(3):  # a grey object is grey in every colour
                errors.append(decoded[..., k] - tile)
        errors = np.array(errors)
        assert np.max(np.abs(errors)) <= NODE_MAX_CODES, np.max(np.abs(errors))
        assert np.sqrt(np.mean(errors**2)) <= NODE_RMS_CODES

    def test_between_nodes_interpolates_the_relit_tiles(self, client, object_id):
        info, values = _export(client, object_id, type="bln", format="png", resolution=12)
        scale = info["exposure"]["scale"]
        rng = np.random.default_rng(19)
        for _ in range(5):
            xy = rng.uniform(-0.6, 0.6, 2)
            light = np.array([xy[0], xy[1], math.sqrt(1 - xy @ xy)])
            decoded = np.clip(_decode_bilinear(info, values, light)[..., 0] * 255, 0, 255)
            tile = _tile(client, object_id, light, scale)
            assert _psnr(decoded, tile) > 35.0, (light, _psnr(decoded, tile))

    def test_jpeg_planes_stay_close(self, client, object_id):
        info, values = _export(client, object_id, type="bln", format="jpg", quality=95)
        assert info["format"] == "jpg" and info["quality"] == 95
        light = _node(info, info["resolution"] // 2, info["resolution"] // 2)
        decoded = np.clip(_decode_bilinear(info, values, light)[..., 0] * 255, 0, 255)
        tile = _tile(client, object_id, light, info["exposure"]["scale"])
        assert _psnr(decoded, tile) > 30.0

    def test_the_reader_renders_the_export_as_the_formula_does(self, client, object_id):
        response = client.get(
            f"/v1/objects/{object_id}/export/relight",
            params={"type": "bln", "format": "png", "resolution": 8},
        )
        image = read_rti_file(response.content)
        info, values = _export(client, object_id, type="bln", format="png", resolution=8)
        lights = np.array([_node(info, 2, 3), [0.3, -0.2, math.sqrt(0.87)]])
        rendered = image.render(lights)
        for t, light in enumerate(lights):
            expected = _decode_bilinear(info, values, light)
            np.testing.assert_allclose(rendered[t], expected, rtol=1e-5, atol=1e-5)


class TestBasisExports:
    @pytest.mark.parametrize("kind", ["ptm", "hsh"])
    def test_coefficients_are_the_least_squares_fit_of_the_relit_tiles(
        self, client, object_id, kind
    ):
        info, values = _export(client, object_id, type=kind, format="png")
        assert info["type"] == kind and info["colorspace"] == "rgb"
        terms = 6 if kind == "ptm" else 9
        assert info["nplanes"] == 3 * terms
        lights = np.array(info["lights"]).reshape(-1, 3)
        scale = info["exposure"]["scale"]
        relit = np.stack([_tile(client, object_id, d, scale, "tif") for d in lights]) / 255.0
        B = np.array([_ptm(d) if kind == "ptm" else _hsh(d) for d in lights])  # (N, terms)
        fit, *_ = np.linalg.lstsq(B, relit.reshape(len(lights), -1), rcond=None)
        fit = fit.reshape(terms, HEIGHT, WIDTH)
        step = np.array(info["materials"][0]["scale"]) / 510
        for j in range(terms):
            for k in range(3):
                plane = 3 * j + k
                error = np.abs(values[..., plane] - fit[j])
                assert np.all(error <= step[plane] + FIT_RTOL * np.abs(fit[j]).max()), (j, k)

    def test_hsh_with_four_terms(self, client, object_id):
        info, values = _export(client, object_id, type="hsh", terms=4, format="png")
        assert info["nplanes"] == 12 and values.shape[-1] == 12

    @pytest.mark.parametrize("kind", ["ptm", "hsh"])
    def test_lrgb_decodes_as_the_rgb_export(self, client, object_id, kind):
        # lrgb (planes 0-2 a colour, 3 .. the luminance coefficients): colour k at light l
        # is value_k * sum_j b_j(l) value_{3 + j}; the object is grey, so its lrgb export
        # decodes to its rgb export within the two quantisations
        info, values = _export(client, object_id, type=kind, format="png", colorspace="lrgb")
        terms = 6 if kind == "ptm" else 9
        assert (info["colorspace"], info["nplanes"]) == ("lrgb", 3 + terms)
        rgb_info, rgb = _export(client, object_id, type=kind, format="png")
        basis = _ptm if kind == "ptm" else _hsh
        rgb_terms = rgb.reshape(HEIGHT, WIDTH, terms, 3)
        for light in np.array(info["lights"]).reshape(-1, 3)[::40]:
            b = np.array(basis(light))
            decoded = values[..., :3] * (values[..., 3:] @ b)[..., None]
            expected = np.einsum("j,hwjk->hwk", b, rgb_terms)
            step = (np.abs(b) @ np.array(rgb_info["materials"][0]["scale"]).reshape(-1, 3)) / 255
            assert np.all(np.abs(decoded - expected) <= 2 * step.max()), light


def _ptm(light):
    lx, ly = light[0], light[1]
    return [1.0, lx, ly, lx * lx, lx * ly, ly * ly]


def _hsh(light):
    # OpenLIME's HSH: pi = 3.1415, theta clamped at pi/2 - 0.15
    pi = 3.1415
    phi = math.atan2(light[1], light[0])
    if phi < 0:
        phi += 2 * pi
    theta = min(math.acos(light[2]), pi / 2 - 0.15)
    c = math.cos(theta)
    r = math.sqrt(c - c * c)
    return [
        1 / math.sqrt(2 * pi),
        math.sqrt(6 / pi) * math.cos(phi) * r,
        math.sqrt(3 / (2 * pi)) * (2 * c - 1),
        math.sqrt(6 / pi) * r * math.sin(phi),
        math.sqrt(30 / pi) * math.cos(2 * phi) * (c * c - c),
        math.sqrt(30 / pi) * math.cos(phi) * (2 * c - 1) * r,
        math.sqrt(5 / (2 * pi)) * (1 - 6 * c + 6 * c * c),
        math.sqrt(30 / pi) * (2 * c - 1) * r * math.sin(phi),
        math.sqrt(30 / pi) * (c * c - c) * math.sin(2 * phi),
    ]


class TestErrors:
    def _problem(self, response, status):
        assert response.status_code == status, response.text
        assert response.headers["content-type"] == PROBLEM
        body = response.json()
        assert body["status"] == status and body["detail"]
        return body

    def test_unknown_object_is_404(self, client):
        self._problem(client.get(f"/v1/objects/{'f' * 64}/export/relight?type=ptm"), 404)

    def test_bad_options(self, client, object_id):
        url = f"/v1/objects/{object_id}/export/relight"
        self._problem(client.get(url, params={"type": "sh"}), 422)
        self._problem(client.get(url, params={"type": "bln", "colorspace": "lrgb"}), 422)
        self._problem(client.get(url, params={"type": "ptm", "colorspace": "ycc"}), 422)
        self._problem(client.get(url), 422)
        self._problem(client.get(url, params={"type": "bln", "planes": 4}), 422)
        self._problem(client.get(url, params={"type": "hsh", "terms": 6}), 422)
        self._problem(client.get(url, params={"type": "ptm", "scale": "-1"}), 400)
        self._problem(client.get(url, params={"type": "ptm", "format": "gif"}), 422)


class TestPlanesThroughIIIF:
    """Each plane image of an export is a IIIF image service (OpenLIME's iiif layout)."""

    def test_planes_are_the_zip_planes(self, client, object_id):
        base = f"/v1/objects/{object_id}/rti/bln"
        info = client.get(f"{base}/info.json")
        assert info.status_code == 200, info.text
        header = info.json()
        assert header["type"] == "bilinear" and header["resolution"] == 24
        zipped = zipfile.ZipFile(
            io.BytesIO(
                client.get(f"/v1/objects/{object_id}/export/relight?type=bln&format=png").content
            )
        )
        assert json.loads(zipped.read("info.json"))["materials"] == header["materials"]
        plane_info = client.get(f"{base}/plane_1/info.json").json()
        assert (plane_info["width"], plane_info["height"]) == (WIDTH, HEIGHT)
        assert plane_info["id"].endswith(f"{base}/plane_1")
        assert plane_info["tiles"][0]["scaleFactors"][0] == 1
        full = client.get(f"{base}/plane_1/full/max/0/default.png")
        assert full.status_code == 200 and full.headers["content-type"] == "image/png"
        expected = imagecodecs.png_decode(zipped.read("plane_1.png"))
        np.testing.assert_array_equal(imagecodecs.png_decode(full.content), expected)
        crop = client.get(f"{base}/plane_1/8,4,16,12/16,/0/default.png")
        np.testing.assert_array_equal(imagecodecs.png_decode(crop.content), expected[4:16, 8:24])
        half = imagecodecs.png_decode(client.get(f"{base}/plane_0/full/32,/0/gray.png").content)
        assert half.shape == (HEIGHT // 2, WIDTH // 2)

    def test_errors(self, client, object_id):
        base = f"/v1/objects/{object_id}/rti"
        assert client.get(f"{base}/sh/info.json").status_code == 404
        assert client.get(f"{base}/ptm/plane_9/info.json").status_code == 404  # 6 images
        response = client.get(f"{base}/ptm/plane_0/0,0,0,0/max/0/default.png")
        assert response.status_code == 400
        assert response.headers["content-type"] == PROBLEM
        assert client.get(f"{base}/ptm/plane_0/full/max/0/bitonal.png").status_code == 400
