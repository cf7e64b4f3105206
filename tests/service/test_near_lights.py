"""Near LEDs across the image over HTTP (issue 18 item 3): each pixel its own estimator.

A hemisphere rig with ``camera.pixel_size_cm`` and point LEDs 30-36 cm from a 13 cm
object trains the estimator that varies across the image (`models.estimators.varying`);
estimate/images and relight answer each pixel's own estimate, which the test computes
with `models.near_field` (every pixel's own exact Wiener estimator), and the pixel-vector
estimate answers the principal point's (docs/http.md).
"""

from __future__ import annotations

import io
import json
import math

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient

from models.directions import hemisphere
from models.domain import system_matrix, training_samples
from models.lights import PointLight, illumination_from_spec, illumination_to_spec
from models.near_field import pixel_points, train_near_field
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings

DOMAIN = hemisphere(30.0)
SIZE = 12
PIXEL_CM = 13.0 / (SIZE - 1)
NOISE = {"relative": 0.02}
TRAINING = {"model": "ward", "count": 30, "seed": 0,
            "ranges": {"rho_d": [0.05, 0.9], "rho_s": [0.0, 0.3], "alpha": [0.15, 0.4]},
            "normals": {"max_tilt_deg": 30.0, "count": 3, "seed": 1}}  # fmt: skip
MATERIAL = {"rho_d": [0.5], "rho_s": [0.1], "alpha": [0.3]}
#: Relative deviation allowed from each pixel's own estimate (float32 answers)
TOLERANCE = 0.01


def _leds() -> list[PointLight]:
    leds = [PointLight((0.0, 0.0, 35.0), mu=1.0, intensity=2.0e7)]
    for ring, (elevation, distance) in enumerate([(30, 30.0), (60, 36.0)]):
        for k in range(6):
            az, el = math.radians(60 * k + 30 * ring), math.radians(elevation)
            S = distance * np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            leds.append(PointLight(tuple(S), mu=1.0, intensity=2.0e7))
    return leds


@pytest.fixture(scope="module")
def capture():
    leds = _leds()
    points = pixel_points((SIZE, SIZE), PIXEL_CM).reshape(-1, 3)
    field = sample_set({"model": "ward", "parameters": MATERIAL}).fields(DOMAIN.vectors)[0]
    v = np.stack([system_matrix(leds, DOMAIN, point_cm=x) @ field for x in points])  # (P, m)
    assert v.max() < 65535 and v.min() > 100
    frames = np.ascontiguousarray(np.rint(v.T.reshape(len(leds), SIZE, SIZE)), np.uint16)
    samples = training_samples(sample_set(TRAINING), DOMAIN)
    near = train_near_field("wiener", leds, DOMAIN, samples, NOISE)
    quantised = frames.reshape(len(leds), -1).T.astype(np.float64)
    return {"leds": leds, "frames": frames, "points": points, "near": near, "v": quantised}


@pytest.fixture(scope="module")
def served(capture, tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("near")))
    with TestClient(app) as http:
        rig = {"label": "near LEDs", "directions": {"hemisphere": {"resolution_deg": 30.0}},
               "camera": {"pixel_size_cm": PIXEL_CM},
               "illuminations": [illumination_to_spec(led) for led in capture["leds"]]}  # fmt: skip
        created = http.post("/v1/rigs", json=rig)
        assert created.status_code == 201, created.text
        rig_id = created.json()["id"]
        training = {"method": "wiener", "samples": TRAINING, "noise": NOISE}
        trained = http.post(f"/v1/rigs/{rig_id}/estimators", json=training)
        assert trained.status_code == 201, trained.text
        yield http, trained.json()


def _files(frames):
    return [
        ("images", (f"led_{i:02d}.png", bytes(imagecodecs.png_encode(f)), "image/png"))
        for i, f in enumerate(frames)
    ]


def _deviation(answer: np.ndarray, exact: np.ndarray) -> float:
    return float((np.linalg.norm(answer - exact, axis=-1) / np.linalg.norm(exact, axis=-1)).max())


class TestNearLightsOverHttp:
    def test_the_estimator_varies_across_the_image(self, served):
        _, body = served
        assert body["kind"] == "near_field" and body["method"] == "wiener"

    def test_estimate_images_are_each_pixels_own(self, served, capture):
        http, body = served
        url = f"/v1/estimators/{body['id']}/estimate/images"
        answer = http.post(url, files=_files(capture["frames"]), data={"format": "npy"})
        assert answer.status_code == 200, answer.text
        fields = np.load(io.BytesIO(answer.content)).reshape(SIZE * SIZE, DOMAIN.n)
        exact = capture["near"].estimate(capture["v"], capture["points"])
        assert _deviation(fields, exact) <= TOLERANCE
        # the principal point's estimator everywhere is far off at the corners
        centre = capture["near"].estimate(capture["v"], np.zeros_like(capture["points"]))
        assert _deviation(centre, exact) > 5 * TOLERANCE

    def test_relight_is_each_pixels_relit_field(self, served, capture):
        http, body = served
        target = {"directional": {"direction": [0.3, 0.2, 0.93]}}
        url = f"/v1/estimators/{body['id']}/relight"
        data = {"targets": json.dumps([target]), "format": "npy"}
        answer = http.post(url, files=_files(capture["frames"]), data=data)
        assert answer.status_code == 200, answer.text
        relit = np.load(io.BytesIO(answer.content)).reshape(-1)
        h_new = system_matrix([illumination_from_spec(target)], DOMAIN)[0]
        exact = capture["near"].estimate(capture["v"], capture["points"]) @ h_new
        assert np.max(np.abs(relit - exact)) <= TOLERANCE * np.max(np.abs(exact))

    def test_a_pixel_vector_is_the_principal_points(self, served, capture):
        http, body = served
        v = capture["v"][:2]
        answer = http.post(f"/v1/estimators/{body['id']}/estimate", json={"pixels": v.tolist()})
        assert answer.status_code == 200, answer.text
        exact = capture["near"].estimate(v, np.zeros((2, 3)))
        assert _deviation(np.asarray(answer.json()["field"]), exact) <= TOLERANCE
