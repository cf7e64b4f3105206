"""HTTP tests of RTI imports: ``POST /v1/objects`` with a relight zip, a .ptm or a .rti.

An imported object relights by its file's formula (decoded here from the format, as in
tests.service.test_rti_export): its tile at ``scale=255`` under a directional light shows
sum_j b_j(l) c_j in 8-bit codes, and export -> import -> export gives the same planes
within the 8-bit quantisation of both exports.
"""

# ruff: noqa: F811 (the fixtures of test_rti_export are imported)

from __future__ import annotations

import io
import json
import math
import zipfile

import imagecodecs
import numpy as np
import pytest

from tests.service.test_rti_export import (  # noqa: F401 (fixtures)
    PROBLEM,
    _decode_bilinear,
    _export,
    _hsh,
    _psnr,
    _ptm,
    client,
    estimator,
    object_id,
    scene,
)
from tests.service.test_rti_formats import _ptm_file

ZIP, PTM, RTI = "application/zip", "application/x-ptm", "application/x-rti"
#: Held-out lights (azimuth, elevation in degrees), none of the export's sample lights.
LIGHTS_DEG = [(0.0, 90.0), (37.0, 61.0), (150.0, 43.0), (-100.0, 28.0), (250.0, 52.0)]
#: A tile against the file's formula at a light: the formula's value rounded to a code,
#: plus the interpolation of the basis over the rig's 3-degree triangles.
TILE_MAX_CODES = 2.0
#: Export -> import -> export: both exports quantise planes to 8 bits, and the second
#: is a least-squares fit of the first's relighting (interpolated on the rig).
ROUND_TRIP_MAX_CODES = 3.0
ROUND_TRIP_MIN_PSNR_DB = 45.0
#: A bilinear export of the imported bilinear object samples its relighting at the nodes,
#: where the file's function has kinks that the rig's 3-degree interpolation rounds off
#: (5.6 codes at most, 41.6 dB at the worst of LIGHTS_DEG when measured).
BILINEAR_ROUND_TRIP_MAX_CODES = 7.0
BILINEAR_ROUND_TRIP_MIN_PSNR_DB = 40.0


def _direction(azimuth_deg, elevation_deg):
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _import(client, content, media_type, status=201, **params):
    response = client.post(
        "/v1/objects", content=content, headers={"Content-Type": media_type}, params=params
    )
    assert response.status_code == status, response.text
    return response.json()


def _tile(client, object_id, light_deg):
    azimuth, elevation = light_deg
    info = client.get(f"/v1/objects/{object_id}").json()
    response = client.get(
        f"/v1/objects/{object_id}/tiles/{info['max_level']}/0/0.png",
        params={"azimuth_deg": azimuth, "elevation_deg": elevation, "scale": 255},
    )
    assert response.status_code == 200, response.text
    return imagecodecs.png_decode(response.content).astype(np.float64)


def _decode(values, basis, light):
    """sum_j b_j(l) value_{3 j + k} (colour space rgb), in codes (H, W, 3)."""
    b = np.asarray(basis(light))
    terms = values.reshape(*values.shape[:2], len(b), 3)
    return 255.0 * np.einsum("hwjk,j->hwk", terms, b)


def _zip_bytes(client, object_id, **params):
    response = client.get(f"/v1/objects/{object_id}/export/relight", params=params)
    assert response.status_code == 200, response.text
    return response.content


class TestImportRelightZip:
    @pytest.mark.parametrize(("kind", "basis"), [("ptm", _ptm), ("hsh", _hsh)])
    def test_round_trip_and_relit_tiles(self, client, object_id, kind, basis):
        content = _zip_bytes(client, object_id, type=kind, format="png")
        info, first = _export(client, object_id, type=kind, format="png")
        imported = _import(client, content, ZIP, label="round trip")
        assert imported["method"] == f"rti_{kind}" and imported["label"] == "round trip"
        assert (imported["width"], imported["height"]) == (info["width"], info["height"])
        again = _import(client, content, ZIP, status=200)
        assert again["id"] == imported["id"]
        _, second = _export(client, imported["id"], type=kind, format="png", scale=255)
        for light_deg in LIGHTS_DEG:
            light = _direction(*light_deg)
            expected = _decode(first, basis, light)
            tile = _tile(client, imported["id"], light_deg)
            assert np.max(np.abs(tile - np.clip(np.rint(expected), 0, 255))) <= TILE_MAX_CODES
            exported = _decode(second, basis, light)
            assert np.max(np.abs(exported - expected)) <= ROUND_TRIP_MAX_CODES
            assert _psnr(exported, expected) >= ROUND_TRIP_MIN_PSNR_DB

    def test_the_lights_become_the_rig_illuminations(self, client, object_id):
        content = _zip_bytes(client, object_id, type="ptm", format="png")
        info = json.loads(zipfile.ZipFile(io.BytesIO(content)).read("info.json"))
        imported = _import(client, content, ZIP)
        # the stored rig definition, as the import wrote it
        definition = client.app.state.store.get_rig(imported["rig_id"]).definition
        lights = np.reshape(info["lights"], (-1, 3))
        directions = [spec["directional"]["direction"] for spec in definition["illuminations"]]
        kept = lights[lights[:, 2] > 0.02]
        assert np.allclose(directions, kept / np.linalg.norm(kept, axis=1, keepdims=True))

    def test_iiif_serves_the_imported_object(self, client, object_id):
        content = _zip_bytes(client, object_id, type="ptm", format="png")
        imported = _import(client, content, ZIP)
        response = client.get(f"/v1/objects/{imported['id']}/iiif/default/info.json")
        assert response.status_code == 200, response.text
        assert response.json()["width"] == imported["width"]


class TestImportFiles:
    scale = (0.8, 0.9, 1.1, 1.5, 1.4, 1.0)
    bias = (120, 130, 128, 110, 125, 0)
    H, W = 5, 7

    def test_ptm_lrgb(self, client):
        rng = np.random.default_rng(5)
        luminance = rng.integers(0, 256, (self.H, self.W, 6))
        colour = rng.integers(0, 256, (self.H, self.W, 3))
        raw = np.concatenate([luminance.ravel(), colour.ravel()])
        content = _ptm_file("PTM_FORMAT_LRGB", raw, self.scale, self.bias)
        imported = _import(client, content, PTM)
        assert imported["method"] == "rti_ptm" and imported["channels"] == 3
        a = (luminance - np.array(self.bias)) * self.scale  # (H, W, 6), file rows bottom first
        for light_deg in LIGHTS_DEG:
            u, v, _ = _direction(*light_deg)
            lum = a @ np.array([u * u, v * v, u * v, u, v, 1.0]) / 255.0
            expected = np.clip(lum[..., None] * colour, 0, 255)[::-1]
            tile = _tile(client, imported["id"], light_deg)
            assert np.max(np.abs(tile - np.rint(expected))) <= TILE_MAX_CODES

    def test_hsh_rti(self, client):
        terms = 9
        rng = np.random.default_rng(6)
        scale = rng.uniform(0.2, 0.6, terms).astype("<f4")
        bias = rng.uniform(-0.3, 0.0, terms).astype("<f4")
        raw = rng.integers(0, 256, (self.H, self.W, 3, terms)).astype(np.uint8)
        header = f"#HSH1.2\n3\n{self.W} {self.H} 3\n{terms} 2 1\n".encode()
        content = header + scale.tobytes() + bias.tobytes() + raw.tobytes()
        imported = _import(client, content, RTI)
        assert imported["method"] == "rti_legacy-hsh"
        coefficients = raw / 255.0 * scale.astype(float) + bias.astype(float)
        for light_deg in LIGHTS_DEG[:3]:
            b = _legacy_hsh(_direction(*light_deg))
            expected = np.clip(255.0 * coefficients @ b, 0, 255)
            tile = _tile(client, imported["id"], light_deg)
            assert np.max(np.abs(tile - np.rint(expected))) <= TILE_MAX_CODES


def _legacy_hsh(light):
    # RTIViewer's HSH: pi exact, theta clamped at pi/2 - 0.01
    phi = math.atan2(light[1], light[0]) % (2 * math.pi)
    c = math.cos(min(math.acos(light[2]), math.pi / 2 - 0.01))
    r = math.sqrt(c - c * c)
    pi = math.pi
    return np.array(
        [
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
    )


class TestImportErrors:
    def _problem(self, response, status, match):
        assert response.status_code == status, response.text
        assert response.headers["content-type"] == PROBLEM
        assert match in response.json()["detail"], response.json()

    def _post(self, client, content, media_type):
        return client.post("/v1/objects", content=content, headers={"Content-Type": media_type})

    def test_truncated_ptm(self, client):
        content = _ptm_file("PTM_FORMAT_RGB", np.zeros((3, 5, 7, 6)), (1,) * 6, (0,) * 6)
        self._problem(self._post(client, content[:-10], PTM), 422, "truncated")

    def test_wrong_magic(self, client):
        self._problem(self._post(client, b"GIF89a" + bytes(64), PTM), 422, "not an RTI file")

    def test_counts_that_disagree(self, client, object_id):
        content = _zip_bytes(client, object_id, type="ptm", format="png")
        archive = zipfile.ZipFile(io.BytesIO(content))
        info = json.loads(archive.read("info.json"))
        info["nplanes"] = 21
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as out:
            for name in archive.namelist():
                data = json.dumps(info) if name == "info.json" else archive.read(name)
                out.writestr(name, data)
        self._problem(self._post(client, buffer.getvalue(), ZIP), 422, "21 scales")

    def test_truncated_zip(self, client, object_id):
        content = _zip_bytes(client, object_id, type="ptm", format="png")
        self._problem(self._post(client, content[: len(content) // 2], ZIP), 422, "zip")

    def test_bilinear_zip_with_a_short_basis(self, client, object_id):
        content = _zip_bytes(client, object_id, type="bln", format="png", resolution=4)
        archive = zipfile.ZipFile(io.BytesIO(content))
        info = json.loads(archive.read("info.json"))
        info["basis"] = info["basis"][:-3]
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as out:
            for name in archive.namelist():
                out.writestr(name, json.dumps(info) if name == "info.json" else archive.read(name))
        self._problem(self._post(client, buffer.getvalue(), ZIP), 422, "basis")


class TestImportBilinear:
    """A bilinear (PCA, ``mrgb``) zip: colour k under l is sum_n w_n(l) (basis[0, n, k] +
    sum_p basis[p, n, k] value_{p - 1}) (tests.service.test_rti_export's decoder)."""

    def test_relights_by_the_files_formula_and_round_trips(self, client, object_id):
        params = {"type": "bln", "format": "png", "resolution": 8}
        content = _zip_bytes(client, object_id, **params)
        info, values = _export(client, object_id, **params)
        imported = _import(client, content, ZIP, label="bilinear")
        assert imported["method"] == "rti_bilinear"
        assert _import(client, content, ZIP, status=200)["id"] == imported["id"]
        again_info, again = _export(client, imported["id"], **params, scale=255)
        for light_deg in LIGHTS_DEG:
            light = _direction(*light_deg)
            expected = 255.0 * _decode_bilinear(info, values, light)
            tile = _tile(client, imported["id"], light_deg)
            assert np.max(np.abs(tile - np.clip(np.rint(expected), 0, 255))) <= TILE_MAX_CODES
            exported = 255.0 * _decode_bilinear(again_info, again, light)
            assert np.max(np.abs(exported - expected)) <= BILINEAR_ROUND_TRIP_MAX_CODES
            assert _psnr(exported, expected) >= BILINEAR_ROUND_TRIP_MIN_PSNR_DB
