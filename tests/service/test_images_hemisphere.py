"""Image stacks of a hemisphere rig (DESIGN 5 in the issue 18 contract): a synthetic dome.

A sphere of a known Ward material on a flat background of the same material, photographed
under 40 directional lights from all over the hemisphere: its reflectance fields are
rendered by the test with the models' own functions (`SampleSet.fields` on the rig's
`models.directions` domain, ``v = H f`` with `models.system.system_matrix`), written as
16-bit PNG frames, and estimated by the service's image path (`estimate_images`,
`relight_images`) with a Wiener estimator trained on Ward fields times normals.

Checked: the normals map (``output=normals``) is within a stated angle of the sphere's
true normals; a relit image under a held-out light matches the image rendered there;
outputs that cannot be answered are 422 (through HTTP on an in-plane rig too).

The service functions are tested on an image context built from models values, and the
whole path through HTTP (a rig with directions, a trained estimator, estimate/images,
an object, its tile under the azimuth/elevation shorthand, a pixel).
"""

from __future__ import annotations

import io

import imagecodecs
import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient

from models.directions import hemisphere
from models.domain import training_samples
from models.estimators import train
from models.lights import illumination_to_spec
from models.lights.hemisphere import directional_from_angles
from models.sample_sets import sample_set
from models.system import system_matrix
from service.app import create_app
from service.images.decode import FrameSource
from service.images.results import ImageRequestError
from service.images.service import ImageContext, Uploads, estimate_images, relight_images
from service.objects.lights import Light, parse_light
from service.objects.service import LoadedObject, _layers, pixel, render_region
from service.settings import Settings
from service.storage.base import StoredObject
from tests.service.conftest import assert_problem
from tests.service.test_images_api import _estimate, _parts
from tests.service.test_images_jpeg import client, scene  # noqa: F401 (fixtures)

DOMAIN = hemisphere(10.0)
#: 40 lights: elevations 20 to 75 degrees, azimuths on the golden angle
LIGHTS = [directional_from_angles((137.508 * i) % 360.0, 20.0 + 55.0 * i / 39.0) for i in range(40)]
HELD_OUT = directional_from_angles(200.0, 47.0)
SENSITIVITY = 20_000.0  # counts of a white diffuser lit head-on: 16-bit PNG frames
MATERIAL = {"rho_d": [0.6], "rho_s": [0.04], "alpha": [0.3]}
SIZE, RADIUS = 28, 12.0
#: The prior: Ward materials times normals up to 75 degrees of tilt
TRAINING = {
    "model": "ward",
    "ranges": {"rho_d": [0.05, 0.95], "rho_s": [0.0, 0.3], "alpha": [0.1, 0.5]},
    "count": 40,
    "seed": 3,
    "normals": {"max_tilt_deg": 75.0, "count": 80, "seed": 4},
}
#: Mean and 95th percentile of the normals' angular error on the sphere where its tilt is
#: below 60 degrees (measured 3.1 and 5.8 degrees: the moment of Wiener fields on a
#: 10-degree domain, the prior's spread of tilts and materials; by tilt 1.7 / 4.5 / 2.4
#: degrees in 0-20 / 20-40 / 40-60; the background's +z within 0.6). A wrong axis or sign
#: of the frame gives tens of degrees.
NORMAL_MEAN_DEG, NORMAL_P95_DEG = 4.5, 8.0
#: Relative RMS of the relit image against the rendered one (measured 0.8 %).
RELIT_RMS = 0.03


def _normals() -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (SIZE, SIZE, 3) of the sphere (+z outside it) and its tilt mask."""
    row, col = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    centre = (SIZE - 1) / 2
    x, y = (col - centre) / RADIUS, (centre - row) / RADIUS  # y towards the top row
    inside = x * x + y * y < 1.0
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))
    normals = np.where(inside[..., None], np.stack([x, y, z], axis=-1), [0.0, 0.0, 1.0])
    return normals, inside & (z > np.cos(np.radians(60.0)))


@pytest.fixture(scope="module")
def dome():
    normals, mask = _normals()
    fields = sample_set({"model": "ward", "parameters": MATERIAL}).fields(
        DOMAIN.vectors, normals.reshape(-1, 3)
    )  # (P, n)
    H = system_matrix(LIGHTS, DOMAIN, SENSITIVITY)
    v = fields @ H.T  # (P, m) counts
    assert v.max() < 65535
    frames = np.ascontiguousarray(np.rint(v.T.reshape(len(LIGHTS), SIZE, SIZE)), np.uint16)
    training = training_samples(sample_set(TRAINING), DOMAIN)
    estimator = train("wiener", H, training, {"relative": 0.005})
    context = ImageContext("d" * 64, estimator, H=H, sensitivity=SENSITIVITY, domain=DOMAIN)
    return {"context": context, "frames": frames, "normals": normals, "mask": mask,
            "fields": fields}  # fmt: skip


def _uploads(frames: np.ndarray) -> Uploads:
    return Uploads(
        [
            FrameSource(f"dome_{i:02d}.png", io.BytesIO(bytes(imagecodecs.png_encode(frame))))
            for i, frame in enumerate(frames)
        ]
    )


def _npy(result) -> np.ndarray:
    return np.load(io.BytesIO(b"".join(result.chunks)))


class TestDomeCapture:
    def test_the_normals_are_the_spheres(self, dome):
        result = estimate_images(dome["context"], _uploads(dome["frames"]), output="normals")
        normals = _npy(result)
        assert normals.shape == (SIZE, SIZE, 3) and normals.dtype == np.float32
        assert np.allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-5)
        cosine = np.clip(np.sum(normals * dome["normals"], axis=-1), -1.0, 1.0)
        error = np.degrees(np.arccos(cosine))[dome["mask"]]
        assert error.mean() < NORMAL_MEAN_DEG, error.mean()
        assert np.percentile(error, 95) < NORMAL_P95_DEG, np.percentile(error, 95)

    def test_the_albedo_map_is_one_per_pixel(self, dome):
        albedo = _npy(estimate_images(dome["context"], _uploads(dome["frames"]), output="albedo"))
        assert albedo.shape == (SIZE, SIZE)
        # the sphere is one material: its albedo varies little over the well-lit part
        inner = albedo[dome["mask"]]
        assert inner.std() < 0.1 * inner.mean()

    def test_a_relit_image_under_a_held_out_light_is_the_rendered_one(self, dome):
        target = illumination_to_spec(HELD_OUT)
        result = relight_images(
            dome["context"], _uploads(dome["frames"]), [target], output_format="npy"
        )
        relit = _npy(result)[0]
        h_new = system_matrix([HELD_OUT], DOMAIN, SENSITIVITY)[0]
        expected = (dome["fields"] @ h_new).reshape(SIZE, SIZE)
        rms = np.sqrt(np.mean((relit - expected) ** 2)) / np.sqrt(np.mean(expected**2))
        assert rms < RELIT_RMS, rms


class TestOutputErrors:
    def test_an_output_asks_for_npy(self, dome):
        with pytest.raises(ImageRequestError, match="format=npy"):
            estimate_images(
                dome["context"], _uploads(dome["frames"]), output="normals", output_format="tiff"
            )

    def test_an_unknown_output_is_refused(self, dome):
        with pytest.raises(ImageRequestError, match="not offered"):
            estimate_images(dome["context"], _uploads(dome["frames"]), output="curvature")

    def test_an_in_plane_rig_has_no_normals_over_http(self, client, scene):  # noqa: F811
        response = _estimate(client, _parts(scene), output="normals")
        assert_problem(response, 422, "hemisphere rig")


def _loaded_object(dome) -> LoadedObject:
    """The dome as a stored object would be opened: its full-resolution level in memory."""
    v = (dome["fields"] @ dome["context"].H.T).astype(np.float32).reshape(SIZE, SIZE, 1, -1)
    metadata = {"width": SIZE, "height": SIZE, "channels": 1, "max_level": 0,
                "exposure_reference": 1.0}  # fmt: skip
    stored = StoredObject("o" * 64, "d" * 64, "r" * 64, None, "here", metadata, {}, "now")
    lights = tuple(Light(illumination_to_spec(light)) for light in LIGHTS)
    return LoadedObject(stored, dome["context"], {0: v}, lights, None)


class TestDomeObject:
    def test_the_normals_layer_is_the_spheres_as_rgb(self, dome):
        loaded = _loaded_object(dome)
        assert {"normals", "albedo"} <= set(_layers(loaded.context))
        light = loaded.default_light
        values, reference = render_region(loaded, 0, (0, 0, SIZE, SIZE), light, "normals")
        assert values.shape == (SIZE, SIZE, 3) and reference == 1.0
        normals = 2.0 * values - 1.0
        cosine = np.clip(np.sum(normals * dome["normals"], axis=-1), -1.0, 1.0)
        assert np.degrees(np.arccos(cosine))[dome["mask"]].mean() < NORMAL_MEAN_DEG

    def test_a_tile_under_the_azimuth_elevation_shorthand_is_the_rendered_image(self, dome):
        loaded = _loaded_object(dome)
        light = parse_light(None, {"azimuth_deg": "200", "elevation_deg": "47"}, None, Settings())
        relit, _ = render_region(loaded, 0, (0, 0, SIZE, SIZE), light)
        h_new = system_matrix([HELD_OUT], DOMAIN, SENSITIVITY)[0]
        expected = (dome["fields"] @ h_new).reshape(SIZE, SIZE)
        rms = np.sqrt(np.mean((relit[..., 0] - expected) ** 2)) / np.sqrt(np.mean(expected**2))
        assert rms < RELIT_RMS, rms

    def test_the_pixel_answers_its_field_normal_and_albedo(self, dome):
        loaded = _loaded_object(dome)
        row, col = SIZE // 2 - 4, SIZE // 2 + 5
        answer = pixel(loaded, col, row)
        assert len(answer.field) == DOMAIN.n and answer.field == answer.brdf
        truth = dome["normals"][row, col]
        angle = np.degrees(np.arccos(np.clip(np.dot(answer.normals, truth), -1.0, 1.0)))
        assert angle < NORMAL_P95_DEG, angle
        assert len(answer.albedo) == 1 and answer.albedo[0] > 0


class TestOverHttp:
    """The same dome through HTTP: a hemisphere rig registered and trained by the API."""

    def test_rig_estimator_normals_object_tile_and_pixel(self, dome, tmp_path):
        app = create_app(Settings(data_dir=tmp_path))
        files = [
            ("images", (f"dome_{i:02d}.png", bytes(imagecodecs.png_encode(f)), "image/png"))
            for i, f in enumerate(dome["frames"])
        ]
        with TestClient(app) as http:
            rig = {"label": "dome", "directions": {"hemisphere": {"resolution_deg": 10.0}},
                   "sensitivity": SENSITIVITY,
                   "illuminations": [illumination_to_spec(light) for light in LIGHTS]}  # fmt: skip
            rig_id = http.post("/v1/rigs", json=rig).json()["id"]
            training = {"method": "wiener", "samples": TRAINING, "noise": {"relative": 0.005}}
            trained = http.post(f"/v1/rigs/{rig_id}/estimators", json=training)
            assert trained.status_code == 201, trained.text
            estimator_id = trained.json()["id"]
            url = f"/v1/estimators/{estimator_id}/estimate/images"
            answer = http.post(url, files=files, data={"output": "normals"})
            assert answer.status_code == 200, answer.text
            normals = np.load(io.BytesIO(answer.content))
            cosine = np.clip(np.sum(normals * dome["normals"], axis=-1), -1.0, 1.0)
            assert np.degrees(np.arccos(cosine))[dome["mask"]].mean() < NORMAL_MEAN_DEG
            assert_problem(http.post(url, files=files, data={"output": "curvature"}), 422)
            stored = http.post("/v1/objects", files=files, data={"estimator_id": estimator_id})
            assert stored.status_code == 201, stored.text
            body = stored.json()
            assert {"normals", "albedo"} <= set(body["layers"])
            tile = f"/v1/objects/{body['id']}/tiles/{body['max_level']}/0/0.tif"
            relit = http.get(tile, params={"azimuth_deg": 200, "elevation_deg": 47})
            assert relit.status_code == 200, relit.text
            values = tifffile.imread(io.BytesIO(relit.content))
            h_new = system_matrix([HELD_OUT], DOMAIN, SENSITIVITY)[0]
            expected = (dome["fields"] @ h_new).reshape(SIZE, SIZE)
            rms = np.sqrt(np.mean((values - expected) ** 2)) / np.sqrt(np.mean(expected**2))
            assert rms < RELIT_RMS, rms
            too_high = http.get(tile, params={"azimuth_deg": 0, "elevation_deg": 95})
            assert_problem(too_high, 422)
            point = http.get(f"/v1/objects/{body['id']}/pixels/14,10").json()
            assert len(point["field"]) == DOMAIN.n and len(point["normals"]) == 3
