"""Image stacks through a wiener_mixture estimator (issue 10): BRDF maps, and the
``class``, ``class_npy``, ``weights`` and ``uncertainty`` outputs.

Every test runs on the in-plane synthetic object and on its hemisphere twin (issue 18:
both kinds of rig pass the same suite; ``kind_scene`` is parametrised by the conftest),
whose mixture is trained on reflectance fields facing the camera.
"""

from __future__ import annotations

import io

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from models.domain import training_samples
from models.estimators import MixtureEstimator, train
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig
from tests.service._images_synthetic import (
    GRID,
    NOISE_RELATIVE,
    TRAINING,
    VIEW_DEG,
    make_object,
    png_bytes,
    tiff_bytes,
)
from tests.service.conftest import assert_problem

RIG_ID = "d" * 64
MIXTURE_ID = "e" * 64
WIENER_ID = "f" * 64


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    return make_object(hemisphere=request.param == "hemisphere")


@pytest.fixture(scope="module")
def scene(kind_scene):
    return kind_scene


def _ward(scene) -> np.ndarray:
    """The object's Ward family on its rig's domain (fields facing +z on the dome)."""
    if scene.hemisphere:
        return training_samples(sample_set({"model": WARD, "parameters": TRAINING}), scene.domain)
    return sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)


def _white(scene) -> np.ndarray:
    """A white diffuser's vector on the domain: 1 on a grid, max(0, w_z) on a dome."""
    if scene.hemisphere:
        return np.maximum(scene.domain.vectors[:, 2], 0.0)
    return np.ones(GRID.n)


def _angles(scene):
    return None if scene.hemisphere else GRID.degrees


@pytest.fixture(scope="module")
def mixture(scene) -> MixtureEstimator:
    """Two components: the object's own Ward family, and a matte (Lambertian) one."""
    matte = np.linspace(0.02, 1.0, 50)[:, None] * _white(scene)[None, :]
    estimator = train(
        "wiener_mixture",
        scene.H,
        [_ward(scene), matte],
        RelativeNoise(NOISE_RELATIVE),
        _angles(scene),
        labels=["ward", "matte"],
    )
    assert isinstance(estimator, MixtureEstimator)
    return estimator


@pytest.fixture
def client(tmp_path, scene, mixture):
    app = create_app(Settings(data_dir=tmp_path))
    with TestClient(app) as client:
        store = app.state.store
        store.put_rig(StoredRig(RIG_ID, "synthetic", scene.rig_definition(), "", scene.H))
        arrays, metadata = mixture.to_stored()
        store.put_estimator(
            StoredEstimator(MIXTURE_ID, RIG_ID, {"method": "wiener_mixture"}, metadata, "", arrays)
        )
        linear = train(
            "wiener", scene.H, _ward(scene), RelativeNoise(NOISE_RELATIVE), _angles(scene)
        )
        arrays, metadata = linear.to_stored()
        store.put_estimator(
            StoredEstimator(WIENER_ID, RIG_ID, {"method": "wiener"}, metadata, "", arrays)
        )
        yield client


def _files(scene):
    return [
        ("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff")),
        ("dark", ("dark.png", png_bytes(scene.dark), "image/png")),
        ("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")),
    ]


def _post(client, scene, estimator_id=MIXTURE_ID, **data):
    return client.post(
        f"/v1/estimators/{estimator_id}/estimate/images", files=_files(scene), data=data
    )


def _pixels(scene) -> np.ndarray:
    """The flat-fielded pixel vectors (H, W, m), as the pipeline computes them: the white
    target's response is H f_white (`_white`)."""
    raw = scene.raw.astype(np.float64)
    dark = scene.dark.astype(np.float64)
    ratio = (raw - dark) / (scene.white.astype(np.float64) - dark)
    return np.moveaxis(ratio * (scene.H @ _white(scene))[:, None, None], 0, -1)


class TestMixtureImages:
    def test_brdf_maps_are_the_estimators(self, client, scene, mixture) -> None:
        response = _post(client, scene)
        assert response.status_code == 200, response.text
        maps = np.load(io.BytesIO(response.content))
        expected = mixture.estimate(_pixels(scene))
        assert maps.shape == expected.shape
        assert_allclose(maps, expected, atol=1e-4 * np.abs(expected).max())
        # a Ward object: the Ward component's estimate is close to the truth
        assert np.sqrt(np.mean((maps - scene.brdf) ** 2)) < 0.1

    def test_weights_class_and_uncertainty(self, client, scene, mixture) -> None:
        posterior = mixture.posterior(_pixels(scene))
        weights = _post(client, scene, format="weights")
        assert weights.status_code == 200, weights.text
        assert weights.headers["x-components"] == "ward,matte"
        w = np.load(io.BytesIO(weights.content))
        assert w.shape == (*scene.raw.shape[1:], 2) and w.dtype == np.float32
        assert_allclose(w, posterior.weights, atol=1e-4)
        png = _post(client, scene, format="class")
        assert png.headers["content-type"] == "image/png"
        classes = imagecodecs.png_decode(png.content)
        assert classes.dtype == np.uint8
        assert_array_equal(classes, np.argmax(w, axis=-1))
        npy = np.load(io.BytesIO(_post(client, scene, format="class_npy").content))
        assert_array_equal(npy, classes)
        uncertainty = np.load(io.BytesIO(_post(client, scene, format="uncertainty").content))
        assert_allclose(uncertainty, posterior.error_std.mean(axis=-1), rtol=1e-3, atol=1e-6)

    def test_relighting_goes_through_the_mixture(self, client, scene, mixture) -> None:
        target = {"distant": {"theta_deg": 20.0}}
        if scene.hemisphere:
            target = {"directional": {"direction": [0.3, -0.2, 0.87**0.5]}}
        response = client.post(
            f"/v1/estimators/{MIXTURE_ID}/relight",
            files=_files(scene),
            data={"targets": f"[{__import__('json').dumps(target)}]", "format": "npy"},
        )
        assert response.status_code == 200, response.text
        assert np.all(np.isfinite(np.load(io.BytesIO(response.content))))

    def test_mixture_formats_need_a_mixture(self, client, scene) -> None:
        response = _post(client, scene, estimator_id=WIENER_ID, format="class")
        assert_problem(response, 422, "wiener_mixture")
        response = _post(client, scene, format="coefficients")
        assert_problem(response, 422, "linear")
        response = _post(client, scene, format="parameters")
        assert_problem(response, 422, "model_fit")
