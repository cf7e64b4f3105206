"""OpenLIME BRDF exports: Ward maps in OpenLIME's conventions, and the route's refusals.

The zip of `service.rti.brdf.openlime_brdf_zip` is read back here as OpenLIME's LayerBRDF
would (8-bit PNGs of linear values, normals (n + 1) / 2, gloss linear in alpha^(1/4)
between info.json's alphaLimits: alpha = (a1^(1/4) - gloss (a1^(1/4) - a0^(1/4)))^4) and
compared with the Ward materials the fields were made of.
"""

from __future__ import annotations

import io
import json
import zipfile

import imagecodecs
import numpy as np

from models.directions import hemisphere
from models.reflectance.hemisphere import reflectance_field
from service.rti.brdf import openlime_brdf_zip
from tests.service.test_rti_export import client, estimator, object_id, scene  # noqa: F401

#: 8-bit rounding of a value in [0, 1], and the Ward fit on a 6-degree domain.
CODE = 0.5 / 255
FIT = 0.01


def _read(content):
    archive = zipfile.ZipFile(io.BytesIO(content))
    info = json.loads(archive.read("info.json"))
    maps = {
        name: imagecodecs.png_decode(archive.read(file)) / 255.0
        for name, file in info["channels"].items()
    }
    return info, maps


def test_maps_of_ward_fields():
    domain = hemisphere(6.0)
    tilt = np.radians(20.0)
    normal = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    rho_d = np.array([[0.2, 0.5], [0.7, 0.3]])
    rho_s = np.array([[0.1, 0.3], [0.05, 0.2]])
    alpha = np.array([[0.1, 0.2], [0.3, 0.15]])
    fields = reflectance_field(
        "ward", domain.vectors, normal, rho_d=rho_d[..., None], rho_s=rho_s[..., None],
        alpha=alpha[..., None],
    )  # fmt: skip
    fields = fields.reshape(2, 2, 1, domain.n)  # (H, W, C = 1, n)
    info, maps = _read(openlime_brdf_zip(fields, domain, alpha_limits=(0.01, 0.5)))
    assert info["alphaLimits"] == [0.01, 0.5]
    assert info["colorspaces"] == {"kd": "linear", "ks": "linear"}
    assert np.all(np.abs(maps["kd"] - rho_d[..., None]) <= CODE + FIT)
    assert np.all(np.abs(maps["ks"] - rho_s) <= CODE + FIT)
    a0, a1 = 0.01**0.25, 0.5**0.25
    decoded_alpha = (a1 - maps["gloss"] * (a1 - a0)) ** 4
    assert np.all(np.abs(decoded_alpha - alpha) <= 0.02 * alpha + 4 * CODE)
    n = maps["normals"] * 2 - 1
    assert np.all(np.abs(n - normal) <= 2 * CODE + FIT)


class TestRoute:
    def test_an_in_plane_object_is_409(self, client, object_id):  # noqa: F811
        response = client.get(f"/v1/objects/{object_id}/export/openlime-brdf")
        assert response.status_code == 409, response.text
        assert response.headers["content-type"] == "application/problem+json"
        assert "in-plane" in response.json()["detail"]

    def test_unknown_object_and_bad_limits(self, client, object_id):  # noqa: F811
        response = client.get(f"/v1/objects/{'e' * 64}/export/openlime-brdf")
        assert response.status_code == 404
        response = client.get(
            f"/v1/objects/{object_id}/export/openlime-brdf",
            params={"alpha_min": 0.5, "alpha_max": 0.1},
        )
        assert response.status_code == 422
