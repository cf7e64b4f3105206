"""Objects under near LEDs over HTTP (issue 18 item 3): each pixel its own estimate.

An object built on an estimator of kind ``near_field`` (a hemisphere rig with
``camera.pixel_size_cm`` and point LEDs 30-36 cm from a 13 cm object) estimates every
pixel at its own point, as estimate/images does on the same frames: the pixel endpoint's
field, normals and albedo, its relit and normals tiles (full resolution, and a coarser
level whose pixels lie at their centres) and its IIIF images. Each test also checks that
the principal point's estimator everywhere would be far off, so it fails when the object
falls back to it.
"""

from __future__ import annotations

import base64
import io
import json
import zipfile

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient

from models.directions import direction_weights, hemisphere
from models.domain import system_matrix, training_samples
from models.estimators import train
from models.lights import PointLight, illumination_from_spec, illumination_to_spec
from models.near_field import pixel_points, train_near_field
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings
from tests.service.test_near_lights import _leds
from tests.service.test_rti_export import _decode_bilinear, _hsh, _node, _ptm
from tests.service.test_rti_export import _export as _export_planes

DOMAIN = hemisphere(20.0)
ROWS, COLS = 24, 32
PIXEL_CM = 13.0 / (COLS - 1)
NOISE = {"relative": 0.02}
TRAINING = {"model": "ward", "count": 30, "seed": 0,
            "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.3], "alpha": [0.15, 0.4]},
            "normals": {"max_tilt_deg": 30.0, "count": 3, "seed": 1}}  # fmt: skip
MATERIAL = {"rho_d": [0.5], "rho_s": [0.1], "alpha": [0.3]}
TARGET = {"directional": {"direction": [0.3, 0.2, 0.93]}}
#: The same computation two ways (a pixel alone, a tile, a whole image): float32 answers
SAME = 1e-4
#: Relative deviation allowed from each pixel's own exact estimate
TOLERANCE = 0.01
#: Pixels probed: the corners (farthest from the principal point) and two inside
PROBES = [(0, 0), (COLS - 1, 0), (0, ROWS - 1), (COLS - 1, ROWS - 1), (16, 11), (5, 17)]


def _files(frames):
    return [
        ("images", (f"led_{i:02d}.png", bytes(imagecodecs.png_encode(f)), "image/png"))
        for i, f in enumerate(frames)
    ]


def _npy(answer) -> np.ndarray:
    assert answer.status_code == 200, answer.text
    return np.load(io.BytesIO(answer.content))


def _tiff(answer) -> np.ndarray:
    assert answer.status_code == 200, answer.text
    return np.asarray(imagecodecs.tiff_decode(answer.content), dtype=np.float64)


def _deviation(answer: np.ndarray, exact: np.ndarray) -> float:
    """The worst |a - e| / |e| over the last axis."""
    return float((np.linalg.norm(answer - exact, axis=-1) / np.linalg.norm(exact, axis=-1)).max())


def _relative(answer: np.ndarray, exact: np.ndarray) -> float:
    """The worst |a - e| relative to the largest |e| (relit images, maps)."""
    return float(np.max(np.abs(answer - exact)) / np.max(np.abs(exact)))


def _pixel_values(leds: list[PointLight], field: np.ndarray, points: np.ndarray) -> np.ndarray:
    """v (P, m) of a field at P points: each LED's irradiance there (docs/method.md,
    'Hemisphere rigs') times the field split over the directions around its ray."""
    S = np.array([led.position_cm for led in leds])  # (m, 3)
    axis = np.array([led.resolved_axis() for led in leds])
    d = S[None] - points[:, None]  # (P, m, 3), from each point towards each LED
    r = np.linalg.norm(d, axis=-1)
    w = d / r[..., None]
    mu = np.array([led.mu for led in leds])
    E = np.array([led.intensity for led in leds]) * np.maximum(-(w * axis).sum(-1), 0) ** mu
    f = direction_weights(DOMAIN, w.reshape(-1, 3)) @ field
    return E / r**2 * f.reshape(r.shape)


@pytest.fixture(scope="module")
def capture():
    leds = _leds()
    points = pixel_points((ROWS, COLS), PIXEL_CM).reshape(-1, 3)
    field = sample_set({"model": "ward", "parameters": MATERIAL}).fields(DOMAIN.vectors)[0]
    v = _pixel_values(leds, field, points)  # (P, m)
    corner = system_matrix(leds, DOMAIN, point_cm=points[0]) @ field  # the models' own H(x)
    np.testing.assert_allclose(v[0], corner, rtol=1e-12)
    assert v.max() < 65535 and v.min() > 100
    frames = np.ascontiguousarray(np.rint(v.T.reshape(len(leds), ROWS, COLS)), np.uint16)
    return {"leds": leds, "frames": frames}


@pytest.fixture(scope="module")
def served(capture, tmp_path_factory):
    """The estimator, its object and estimate/images' answers on the same frames."""
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("near-objects")))
    with TestClient(app) as http:
        rig = {"label": "near LEDs", "directions": {"hemisphere": {"resolution_deg": 20.0}},
               "camera": {"pixel_size_cm": PIXEL_CM},
               "illuminations": [illumination_to_spec(led) for led in capture["leds"]]}  # fmt: skip
        created = http.post("/v1/rigs", json=rig)
        assert created.status_code == 201, created.text
        training = {"method": "wiener", "samples": TRAINING, "noise": NOISE}
        trained = http.post(f"/v1/rigs/{created.json()['id']}/estimators", json=training)
        assert trained.status_code == 201, trained.text
        estimator = trained.json()
        assert estimator["kind"] == "near_field"
        files = _files(capture["frames"])
        built = http.post("/v1/objects", files=files, data={"estimator_id": estimator["id"]})
        assert built.status_code == 201, built.text
        images = f"/v1/estimators/{estimator['id']}/estimate/images"
        fields = _npy(http.post(images, files=files, data={"format": "npy"}))
        normals = _npy(http.post(images, files=files, data={"format": "npy", "output": "normals"}))
        albedo = _npy(http.post(images, files=files, data={"format": "npy", "output": "albedo"}))
        v = capture["frames"].reshape(len(capture["leds"]), -1).T.astype(np.float64)
        centre = http.post(
            f"/v1/estimators/{estimator['id']}/estimate", json={"pixels": v.tolist()}
        )
        assert centre.status_code == 200, centre.text
        yield {
            "http": http,
            "estimator": estimator,
            "object": built.json(),
            "fields": fields.reshape(ROWS, COLS, DOMAIN.n),
            "normals": normals,
            "albedo": albedo,
            "centre": np.asarray(centre.json()["field"]).reshape(ROWS, COLS, DOMAIN.n),
        }


class TestObjectPixel:
    def test_the_field_is_estimate_images_at_the_pixel(self, served):
        http, obj, fields = served["http"], served["object"], served["fields"]
        for x, y in PROBES:
            answer = http.get(f"/v1/objects/{obj['id']}/pixels/{x},{y}")
            assert answer.status_code == 200, answer.text
            body = answer.json()
            assert _deviation(np.asarray(body["field"]), fields[y, x]) <= SAME, (x, y)
            assert _deviation(np.asarray(body["brdf"]), fields[y, x]) <= SAME, (x, y)
        # the principal point's estimator at the corners is far from each pixel's own
        corners = np.array([fields[y, x] for x, y in PROBES[:4]])
        centre = np.array([served["centre"][y, x] for x, y in PROBES[:4]])
        assert _deviation(centre, corners) > 5 * TOLERANCE

    def test_normals_and_albedo_are_estimate_images_at_the_pixel(self, served):
        http, obj = served["http"], served["object"]
        for x, y in PROBES:
            body = http.get(f"/v1/objects/{obj['id']}/pixels/{x},{y}").json()
            assert np.max(np.abs(np.asarray(body["normals"]) - served["normals"][y, x])) <= SAME
            albedo = served["albedo"][y, x]
            assert abs(body["albedo"][0] - albedo) <= SAME * abs(albedo), (x, y)


class TestErrorStd:
    def test_the_pixels_error_std_is_its_own_estimators(self, served, capture):
        """The pixel endpoint's ``error_std`` is the posterior error std of the estimator
        trained for that pixel's point, not the principal point's."""
        http, obj = served["http"], served["object"]
        samples = training_samples(sample_set(TRAINING), DOMAIN)
        points = pixel_points((ROWS, COLS), PIXEL_CM)
        centre = np.asarray(served["estimator"]["predicted_error"]["error_std"])
        worst = 0.0
        for x, y in PROBES:
            body = http.get(f"/v1/objects/{obj['id']}/pixels/{x},{y}").json()
            H = system_matrix(capture["leds"], DOMAIN, point_cm=points[y, x])
            own = train("wiener", H, samples, NOISE).error_std
            std = np.asarray(body["error_std"])
            np.testing.assert_allclose(std, own, rtol=1e-6, atol=1e-6 * own.max())
            worst = max(worst, float(np.abs(centre - own).max() / own.max()))
        assert worst > 5 * TOLERANCE

    def test_the_estimate_of_vectors_without_a_place_is_the_principal_points(self, served, capture):
        """``estimate`` has no pixel positions: its field and ``error_std`` are those of
        the principal point's estimator (JSON with include=error_std, and the .npz)."""
        http, estimator = served["http"], served["estimator"]
        body = {"pixels": [[200.0] * len(capture["leds"])] * 2}
        url = f"/v1/estimators/{estimator['id']}/estimate"
        answer = http.post(url, json=body, params={"include": "error_std"})
        assert answer.status_code == 200, answer.text
        centre = np.asarray(estimator["predicted_error"]["error_std"])
        std = np.asarray(answer.json()["error_std"])
        assert std.shape == (2, DOMAIN.n)
        np.testing.assert_allclose(std, np.tile(centre, (2, 1)), rtol=1e-6)
        npz = http.post(f"{url}.npz", json=body)
        assert npz.status_code == 200, npz.text
        np.testing.assert_allclose(np.load(io.BytesIO(npz.content))["error_std"], std, rtol=1e-6)


class TestObjectTiles:
    def test_the_relit_tile_is_relighting_each_pixels_estimate(self, served):
        http, obj, fields = served["http"], served["object"], served["fields"]
        light = json.dumps(TARGET)
        url = f"/v1/objects/{obj['id']}/tiles/{obj['max_level']}/0/0.tif"
        tile = _tiff(http.get(url, params={"light": light}))
        assert tile.shape == (ROWS, COLS)
        h_new = system_matrix([illumination_from_spec(TARGET)], DOMAIN)[0]
        exact = fields @ h_new
        assert _relative(tile, exact) <= SAME
        assert _relative(served["centre"] @ h_new, exact) > 5 * TOLERANCE

    def test_the_normals_layer_is_estimate_images_normals(self, served):
        http, obj = served["http"], served["object"]
        url = f"/v1/objects/{obj['id']}/tiles/{obj['max_level']}/0/0.tif"
        tile = _tiff(http.get(url, params={"layer": "normals"}))
        assert tile.shape == (ROWS, COLS, 3)
        assert np.max(np.abs(tile - (served["normals"] + 1.0) / 2.0)) <= SAME

    def test_a_coarser_level_estimates_each_pixel_at_its_centre(self, served, capture):
        http, obj = served["http"], served["object"]
        level = obj["max_level"] - 1
        url = f"/v1/objects/{obj['id']}/tiles/{level}/0/0.tif"
        tile = _tiff(http.get(url, params={"light": json.dumps(TARGET)}))
        assert tile.shape == (ROWS // 2, COLS // 2)
        frames = capture["frames"].astype(np.float64)
        halved = (frames[:, 0::2, 0::2] + frames[:, 1::2, 0::2] + frames[:, 0::2, 1::2]
                  + frames[:, 1::2, 1::2]) / 4  # fmt: skip
        v = halved.reshape(len(frames), -1).T
        # level pixel (i, j) is full-resolution pixels 2i..2i+1, 2j..2j+1: its centre
        cx, cy = (COLS - 1) / 2, (ROWS - 1) / 2
        cols, rows = np.meshgrid(np.arange(COLS // 2) * 2 + 0.5, np.arange(ROWS // 2) * 2 + 0.5)
        points = np.column_stack(((cols.ravel() - cx) * PIXEL_CM,
                                  (cy - rows.ravel()) * PIXEL_CM, np.zeros(cols.size)))  # fmt: skip
        samples = training_samples(sample_set(TRAINING), DOMAIN)
        near = train_near_field("wiener", capture["leds"], DOMAIN, samples, NOISE)
        h_new = system_matrix([illumination_from_spec(TARGET)], DOMAIN)[0]
        exact = (near.estimate(v, points) @ h_new).reshape(tile.shape)
        assert _relative(tile, exact) <= TOLERANCE
        centre = (near.estimate(v, np.zeros_like(points)) @ h_new).reshape(tile.shape)
        assert _relative(centre, exact) > 5 * TOLERANCE


class TestObjectIiif:
    def test_iiif_serves_each_pixels_relit_estimate(self, served):
        http, obj, fields = served["http"], served["object"], served["fields"]
        view = base64.urlsafe_b64encode(json.dumps({"light": TARGET}).encode()).decode()
        view = view.rstrip("=")
        image = _tiff(http.get(f"/v1/objects/{obj['id']}/iiif/{view}/full/max/0/default.tif"))
        h_new = system_matrix([illumination_from_spec(TARGET)], DOMAIN)[0]
        exact = fields @ h_new
        assert image.shape[:2] == (ROWS, COLS)
        assert _relative(image.reshape(ROWS, COLS), exact) <= SAME
        assert _relative(served["centre"] @ h_new, exact) > 5 * TOLERANCE

    def test_the_auto_exposure_is_the_per_pixel_images(self, served):
        """``scale=auto`` maps the 99.5th percentile of the per-pixel relit values to full
        scale: an 8-bit tile's brightest pixels are near 255, not off by the principal
        point's error."""
        http, obj, fields = served["http"], served["object"], served["fields"]
        url = f"/v1/objects/{obj['id']}/tiles/{obj['max_level']}/0/0.png"
        png = http.get(url, params={"light": json.dumps(TARGET)})
        assert png.status_code == 200, png.text
        pixels = np.asarray(imagecodecs.png_decode(png.content), dtype=np.float64)
        h_new = system_matrix([illumination_from_spec(TARGET)], DOMAIN)[0]
        exact = fields @ h_new
        expected = np.clip(np.rint(exact * 255.0 / np.percentile(exact, 99.5)), 0, 255)
        assert np.max(np.abs(pixels.reshape(ROWS, COLS) - expected)) <= 1.0
        # exposed by the principal point's relit values, the same pixels would be off
        centre = served["centre"] @ h_new
        other = np.clip(np.rint(exact * 255.0 / np.percentile(centre, 99.5)), 0, 255)
        assert np.max(np.abs(other - expected)) > 5.0


def _relit_at(fields: np.ndarray, lights: np.ndarray) -> np.ndarray:
    """Fields (H, W, n) relit under directional lights (N, 3) of intensity 1: (N, H, W)."""
    targets = [illumination_from_spec({"directional": {"direction": list(d)}}) for d in lights]
    return np.moveaxis(fields @ system_matrix(targets, DOMAIN).T, -1, 0)


class TestRtiExport:
    """The RTI exports fit each pixel's own relit estimate (the principal point's relit
    values would be far off)."""

    @pytest.mark.parametrize("kind", ["ptm", "hsh"])
    def test_basis_planes_fit_each_pixels_relit_estimate(self, served, kind):
        http, obj = served["http"], served["object"]
        info, values = _export_planes(http, obj["id"], type=kind, format="png")
        lights = np.array(info["lights"]).reshape(-1, 3)
        factor = info["exposure"]["scale"] / 255.0
        B = np.array([_ptm(d) if kind == "ptm" else _hsh(d) for d in lights])  # (N, terms)

        def fit(fields):
            relit = _relit_at(fields, lights).reshape(len(lights), -1) * factor
            return np.linalg.lstsq(B, relit, rcond=None)[0].reshape(-1, ROWS, COLS)

        exact, centre = fit(served["fields"]), fit(served["centre"])
        step = np.array(info["materials"][0]["scale"]) / 510  # half a code of each plane
        for j in range(B.shape[1]):
            for k in range(3):  # a grey object: the same in every colour
                error = np.abs(values[..., 3 * j + k] - exact[j])
                assert np.all(error <= step[3 * j + k] + SAME * np.abs(exact[j]).max()), (j, k)
        assert np.abs(centre - exact).max() > 5 * TOLERANCE * np.abs(exact).max()

    def test_bilinear_planes_decode_to_each_pixels_relit_estimate_at_the_nodes(self, served):
        http, obj = served["http"], served["object"]
        info, values = _export_planes(http, obj["id"], type="bln", format="png", resolution=8)
        scale = info["exposure"]["scale"]
        lights = np.array([_node(info, i, j) for i, j in [(1, 1), (3, 4), (4, 4), (6, 2)]])
        exact = np.clip(_relit_at(served["fields"], lights) * scale, 0, 255)
        centre = np.clip(_relit_at(served["centre"], lights) * scale, 0, 255)
        for light, expected in zip(lights, exact, strict=True):
            decoded = np.clip(_decode_bilinear(info, values, light) * 255, 0, 255)
            assert np.max(np.abs(decoded - expected[..., None])) <= 3.0, light
        assert np.abs(centre - exact).max() > 5 * TOLERANCE * 255

    def test_deepzoom_tiles_are_the_image_planes(self, served):
        http, obj = served["http"], served["object"]
        url = f"/v1/objects/{obj['id']}/export/relight"
        image = http.get(url, params={"type": "ptm", "format": "png"})
        tiles = http.get(url, params={"type": "ptm", "format": "png", "layout": "deepzoom"})
        assert image.status_code == 200 and tiles.status_code == 200, tiles.text
        flat = zipfile.ZipFile(io.BytesIO(image.content))
        zoom = zipfile.ZipFile(io.BytesIO(tiles.content))
        top = json.loads(zoom.read("info.json"))["deepzoom"]["levels"] - 1
        planes = imagecodecs.png_decode(flat.read("plane_0.png")).astype(int)
        tile = imagecodecs.png_decode(zoom.read(f"plane_0_files/{top}/0_0.png")).astype(int)
        assert tile.shape == planes.shape == (ROWS, COLS, 3)
        assert np.max(np.abs(tile - planes)) <= 1
