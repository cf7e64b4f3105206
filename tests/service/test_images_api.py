"""HTTP tests of the image endpoints: estimate/images and relight.

Real files written by tifffile, imagecodecs and numpy from a synthetic object
(`tests.service._images_synthetic`): a Ward map rendered through the rig's ray-exact
forward model with a known fall-off, dark level and noise. The rig and a Wiener
estimator (trained in process with `models.estimators.train`) are put into the app's
real SQLite store; everything else goes through HTTP.

The tests whose fixtures are ``kind_client``, ``kind_scene`` and ``kind_estimator`` run
on the in-plane object and on its hemisphere twin (`make_object(hemisphere=True)`: the
same map under seven directional lights, its fields on a 15-degree domain).
"""

from __future__ import annotations

import io
import json
import struct
import zipfile

import imagecodecs
import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from brdf_client.client import BRDFClient
from models.domain import training_samples
from models.estimators import train
from models.lights import illumination_to_spec
from models.model_fit import train_model_fit
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from models.sample_sets import sample_set
from service.app import create_app
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig
from tests.service._images_synthetic import (
    DOME_DOMAIN,
    GRID,
    ILLUMINATIONS,
    NOISE_RELATIVE,
    TRAINING,
    VIEW_DEG,
    make_object,
    npy_bytes,
    png_bytes,
    tiff_bytes,
)
from tests.service.conftest import assert_problem

RIG_ID = "a" * 64
ESTIMATOR_ID = "b" * 64
#: float32 outputs against float64 in-process estimates (BRDF values of order 1).
FLOAT32_RTOL = 2e-5
FLOAT32_ATOL = 2e-5
#: The flat-fielded map's RMSE may exceed the predicted RMSE (a prior-average figure) by
#: this factor; it is well below it for this object.
PREDICTED_RMSE_FACTOR = 1.5
#: RMS errors within which a model fit recovers the object's Ward parameters (0.5 %
#: camera noise; alpha is loosest where the specular lobe is faint).
FIT_PARAMETER_RMSE = {"rho_d": 0.005, "rho_s": 0.005, "alpha": 0.01}
#: Relit images may differ from the observed ones by this many predicted RMS errors.
RELIGHT_FACTOR = 2.0


@pytest.fixture(scope="module")
def scene():
    return make_object()


@pytest.fixture(scope="module")
def estimator(scene):
    samples = sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)
    return train(
        "wiener",
        scene.H,
        samples=samples,
        noise=RelativeNoise(NOISE_RELATIVE),
        angles_deg=GRID.degrees,
    )


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_object(hemisphere=True)


@pytest.fixture(scope="module")
def kind_estimator(request, kind_scene):
    """The Wiener estimator of ``kind_scene`` (the hemisphere's: Ward fields facing +z)."""
    if not kind_scene.hemisphere:
        return request.getfixturevalue("estimator")
    fields = training_samples(sample_set({"model": WARD, "parameters": TRAINING}), DOME_DOMAIN)
    return train("wiener", kind_scene.H, samples=fields, noise=RelativeNoise(NOISE_RELATIVE))


@pytest.fixture
def kind_client(tmp_path, kind_scene, kind_estimator):
    client = _app(tmp_path, kind_scene, kind_estimator)
    yield client
    client.__exit__(None, None, None)


def _app(tmp_path, scene, estimator, **settings):
    app = create_app(Settings(data_dir=tmp_path, **settings))
    client = TestClient(app)
    client.__enter__()
    store = app.state.store
    store.put_rig(StoredRig(RIG_ID, "synthetic", scene.rig_definition(), "", scene.H))
    arrays, metadata = estimator.to_stored()
    store.put_estimator(
        StoredEstimator(ESTIMATOR_ID, RIG_ID, {"method": "wiener"}, metadata, "", arrays)
    )
    return client


@pytest.fixture
def client(tmp_path, scene, estimator):
    client = _app(tmp_path, scene, estimator)
    yield client
    client.__exit__(None, None, None)


def _parts(scene, *, images="tiff", dark=True, white=True):
    if images == "tiff":
        files = [("images", ("stack.tif", tiff_bytes(scene.raw), "image/tiff"))]
    elif images == "png":
        files = [
            ("images", (f"obj_{i + 1:02d}.png", png_bytes(f), "image/png"))
            for i, f in enumerate(scene.raw)
        ]
    else:
        files = [("images", ("stack.npy", npy_bytes(scene.raw), "application/x-npy"))]
    if dark:
        files.append(("dark", ("dark.png", png_bytes(scene.dark), "image/png")))
    if white:
        files.append(("white", ("white.tif", tiff_bytes(scene.white), "image/tiff")))
    return files


def _estimate(client, files, **data):
    return client.post(f"/v1/estimators/{ESTIMATOR_ID}/estimate/images", files=files, data=data)


def _flat_fielded(scene):
    """The pixel vectors (H, W, m) of the raw files, flat-fielded by the module's formula.

    The white target's response is H f_white: f_white = 1 on a grid (H.sum(axis=1)), the
    field max(0, w_z) of a diffuser facing the camera on the hemisphere.
    """
    raw = scene.raw.astype(np.float64)
    dark = scene.dark.astype(np.float64)
    ratio = (raw - dark) / (scene.white.astype(np.float64) - dark)
    if scene.hemisphere:
        response = scene.H @ np.maximum(scene.domain.vectors[:, 2], 0.0)
    else:
        response = scene.H.sum(axis=1)
    return np.moveaxis(ratio * response[:, None, None], 0, -1)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def _relight_tolerance(scene, estimator, i, observed, gain=1.0):
    """Twice the predicted RMS error of flat-fielded image i rebuilt from the estimate.

    The estimator's error in pixel units is sqrt(h_i^t E h_i) (E its error covariance),
    times the channel gain, beside the camera noise of the observed image.
    """
    h = scene.H[i]
    predicted = gain * np.sqrt(h @ estimator.error_covariance @ h)
    noise = NOISE_RELATIVE * np.sqrt(np.mean(observed**2))
    return RELIGHT_FACTOR * np.hypot(predicted, noise)


class TestEstimateImages:
    def test_flat_fielded_maps_equal_the_in_process_estimate_and_approach_the_truth(
        self, kind_client, kind_scene, kind_estimator
    ):
        response = _estimate(kind_client, _parts(kind_scene))
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "application/x-npy"
        maps = np.load(io.BytesIO(response.content), allow_pickle=False)
        assert maps.shape == (32, 48, kind_scene.domain.n)
        assert maps.dtype == np.float32
        assert_allclose(
            maps,
            kind_estimator.estimate(_flat_fielded(kind_scene)),
            rtol=FLOAT32_RTOL,
            atol=FLOAT32_ATOL,
        )
        assert "x-angles-deg" not in response.headers  # issue 8 item 6: no array in a header
        assert _rmse(maps, kind_scene.brdf) < PREDICTED_RMSE_FACTOR * kind_estimator.predicted_rmse

    def test_flat_field_beats_no_flat_field(self, kind_client, kind_scene):
        flat = np.load(io.BytesIO(_estimate(kind_client, _parts(kind_scene)).content))
        plain = np.load(io.BytesIO(_estimate(kind_client, _parts(kind_scene, white=False)).content))
        assert _rmse(flat, kind_scene.brdf) < 0.5 * _rmse(plain, kind_scene.brdf)

    def test_png_parts_npy_stack_and_multi_page_tiff_agree(self, kind_client, kind_scene):
        results = [
            np.load(io.BytesIO(_estimate(kind_client, _parts(kind_scene, images=kind)).content))
            for kind in ("tiff", "png", "npy")
        ]
        assert_allclose(results[1], results[0], rtol=0, atol=0)
        assert_allclose(results[2], results[0], rtol=0, atol=0)

    def test_rgb_channels_are_estimated_each(self, client, scene, estimator):
        tint = np.array([1.0, 0.8, 0.6])
        raw = scene.dark[None, :, :, None] + (
            (scene.raw.astype(np.float64) - scene.dark)[..., None] * tint
        )
        rgb = np.rint(raw).astype(np.uint16)
        files = [
            ("images", ("rgb.tif", tiff_bytes(rgb), "image/tiff")),
            (
                "dark",
                (
                    "dark.npy",
                    npy_bytes(np.repeat(scene.dark[None, :, :, None], 3, -1)),
                    "application/x-npy",
                ),
            ),
        ]
        response = _estimate(client, files)
        assert response.status_code == 200, response.text
        maps = np.load(io.BytesIO(response.content))
        assert maps.shape == (32, 48, 3, GRID.n)
        v = np.moveaxis(rgb.astype(np.float64) - scene.dark[None, :, :, None], 0, -1)  # H W C m
        assert_allclose(maps, estimator.estimate(v), rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL)
        assert_allclose(maps[:, :, 2], maps[:, :, 0] * 0.6, rtol=0.02, atol=0.01)

    def test_angle_subset_as_tiff_pages_with_angles_in_metadata(self, client, scene):
        full = np.load(io.BytesIO(_estimate(client, _parts(scene)).content))
        response = _estimate(client, _parts(scene), format="tiff", angles_deg="[-20, 0, 40]")
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "image/tiff"
        with tifffile.TiffFile(io.BytesIO(response.content)) as tif:
            pages = [page.asarray() for page in tif.pages]
            descriptions = [json.loads(page.description) for page in tif.pages]
        assert [d["angle_deg"] for d in descriptions] == [-20.0, 0.0, 40.0]
        assert descriptions[0]["angles_deg"] == [-20.0, 0.0, 40.0]
        for page, angle in zip(pages, (-20.0, 0.0, 40.0), strict=True):
            assert page.dtype == np.float32
            assert_allclose(page, full[:, :, GRID.degrees.tolist().index(angle)])

    def test_npz_and_coefficients_reproduce_the_maps(self, client, scene):
        full = np.load(io.BytesIO(_estimate(client, _parts(scene)).content))
        with np.load(io.BytesIO(_estimate(client, _parts(scene), format="npz").content)) as npz:
            assert_allclose(npz["brdf"], full)
            assert_allclose(npz["angles_deg"], GRID.degrees)
        response = _estimate(client, _parts(scene), format="coefficients")
        assert response.status_code == 200, response.text
        with np.load(io.BytesIO(response.content), allow_pickle=False) as npz:
            v, W, b = npz["v"], npz["W"], npz["b"]
            assert v.shape == (32, 48, len(ILLUMINATIONS))
            assert_allclose(v, _flat_fielded(scene), rtol=FLOAT32_RTOL)
            assert_allclose(npz["H"], scene.H)
        assert_allclose(v @ W.T + b, full, rtol=1e-4, atol=1e-4)

    def test_white_reflectance_scales_the_flat_fielded_maps(self, kind_client, kind_scene):
        full = np.load(io.BytesIO(_estimate(kind_client, _parts(kind_scene)).content))
        half = np.load(
            io.BytesIO(_estimate(kind_client, _parts(kind_scene), white_reflectance="0.5").content)
        )
        assert_allclose(half, 0.5 * full, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL)

    def test_dark_frame_count_must_be_one_or_m(self, kind_client, kind_scene):
        files = _parts(kind_scene, dark=False)
        dark = np.repeat(kind_scene.dark[None], 3, axis=0)
        files.append(("dark", ("dark.tif", tiff_bytes(dark), "image/tiff")))
        assert_problem(_estimate(kind_client, files), 422, "3 dark frame(s)", "expected 1 or 7")

    def test_not_multipart_is_415(self, kind_client):
        assert_problem(
            kind_client.post(f"/v1/estimators/{ESTIMATOR_ID}/estimate/images", json={}),
            415,
            "multipart/form-data",
        )

    def test_malformed_multipart_is_400_saying_what_is_expected(self, kind_client):
        files = [("images", ("s.npy", npy_bytes(np.ones((2, 2, 2), np.float32)), "x/y"))]
        fields = {f"field_{i}": "1" for i in range(30)}  # over the 16 text fields allowed
        body = assert_problem(_estimate(kind_client, files, **fields), 400, "multipart")
        assert "text fields" in body["detail"] and "JSON" not in body["detail"]
        response = kind_client.post(
            f"/v1/estimators/{ESTIMATOR_ID}/estimate/images",
            content=b"--x\r\n",
            headers={"content-type": "multipart/form-data"},  # no boundary
        )
        assert "JSON" not in assert_problem(response, 400, "multipart/form-data with")["detail"]

    def test_unknown_format_is_415_listing_the_accepted_ones(self, kind_client):
        files = [("images", ("photo.gif", b"GIF89a data", "image/gif"))]
        body = assert_problem(
            _estimate(kind_client, files), 415, "photo.gif", "TIFF", "PNG", ".npy"
        )
        assert body["accepted"] == ["image/tiff", "image/png", "image/jpeg", "application/x-npy"]

    def test_mismatched_shapes_are_422_naming_the_odd_image(self, kind_client, kind_scene):
        files = _parts(kind_scene, images="png", dark=False, white=False)
        files[4] = (
            "images",
            ("obj_05.png", png_bytes(kind_scene.raw[4, :, :40].copy()), "image/png"),
        )
        assert_problem(_estimate(kind_client, files), 422, "obj_05.png", "32 x 40")

    def test_wrong_number_of_images_is_422_naming_m(self, kind_client, kind_scene):
        files = [("images", ("stack.tif", tiff_bytes(kind_scene.raw[:5]), "image/tiff"))]
        assert_problem(_estimate(kind_client, files), 422, "m = 7")
        files = [
            (
                "images",
                ("stack.tif", tiff_bytes(np.concatenate([kind_scene.raw] * 2)), "image/tiff"),
            )
        ]
        assert_problem(_estimate(kind_client, files), 422, "m = 7")

    def test_truncated_png_is_400_and_the_server_keeps_serving(self, kind_client, kind_scene):
        files = _parts(kind_scene, images="png", dark=False, white=False)
        name, (filename, data, media) = files[2]
        files[2] = (name, (filename, data[: len(data) // 2], media))
        assert_problem(_estimate(kind_client, files), 400, "obj_03.png")
        assert _estimate(kind_client, _parts(kind_scene)).status_code == 200

    def test_decompression_bomb_header_is_413_before_decoding(self, kind_client, kind_scene):
        bomb = bytearray(png_bytes(np.zeros((8, 8), np.uint16)))
        bomb[16:24] = struct.pack(">II", 300_000, 300_000)
        files = [("images", ("bomb.png", bytes(bomb), "image/png"))]
        body = assert_problem(_estimate(kind_client, files), 413, "300000 x 300000", "bomb.png")
        assert body["setting"] == "image_max_frame_pixels"
        assert _estimate(kind_client, _parts(kind_scene)).status_code == 200

    def test_unknown_estimator_is_404(self, kind_client, kind_scene):
        response = kind_client.post(
            "/v1/estimators/" + "c" * 64 + "/estimate/images", files=_parts(kind_scene)
        )
        assert_problem(response, 404)

    def test_a_deleted_estimator_is_404_though_it_was_cached(self, kind_client, kind_scene):
        assert _estimate(kind_client, _parts(kind_scene)).status_code == 200  # now in the cache
        assert kind_client.delete(f"/v1/estimators/{ESTIMATOR_ID}").status_code == 204
        assert_problem(_estimate(kind_client, _parts(kind_scene)), 404, ESTIMATOR_ID)

    def test_angle_off_the_grid_is_422(self, client, scene):
        assert_problem(_estimate(client, _parts(scene), angles_deg="0,41"), 422, "41", "grid")

    def test_bad_format_option_is_422(self, kind_client, kind_scene):
        assert_problem(_estimate(kind_client, _parts(kind_scene), format="jpeg"), 422, "format")

    def test_white_not_brighter_than_dark_is_422(self, kind_client, kind_scene):
        files = _parts(kind_scene, white=False)
        white = kind_scene.white.copy()
        white[3, 4, 5] = 0
        files.append(("white", ("white.tif", tiff_bytes(white), "image/tiff")))
        assert_problem(_estimate(kind_client, files), 422, "white frame 4", "row 4, column 5")


class _CountingStore:
    """A store that counts the reads of estimators (the rest passes through)."""

    def __init__(self, store) -> None:
        self._store = store
        self.estimator_reads = 0

    def get_estimator(self, estimator_id: str):
        self.estimator_reads += 1
        return self._store.get_estimator(estimator_id)

    def __getattr__(self, name: str):
        return getattr(self._store, name)


class TestHotPath:
    def test_image_requests_load_the_estimator_once_through_the_cache(self, client, scene):
        client.app.state.cache.clear()
        counting = _CountingStore(client.app.state.store)
        client.app.state.store = counting
        try:
            for _ in range(3):
                assert _estimate(client, _parts(scene, dark=False, white=False)).status_code == 200
            targets = json.dumps([illumination_to_spec(ILLUMINATIONS[0])])
            relit = client.post(
                f"/v1/estimators/{ESTIMATOR_ID}/relight",
                files=_parts(scene, dark=False, white=False),
                data={"targets": targets, "format": "npy"},
            )
            assert relit.status_code == 200, relit.text
        finally:
            client.app.state.store = counting._store
        assert counting.estimator_reads == 1


class TestChannelSensitivity:
    GAINS = (1.0, 0.5, 0.8)

    @pytest.fixture
    def colour(self, tmp_path, scene, estimator):
        client = _app(tmp_path, scene, estimator)
        definition = scene.rig_definition() | {"channel_sensitivity": list(self.GAINS)}
        store = client.app.state.store
        store.put_rig(StoredRig("f" * 64, "colour", definition, "", scene.H))
        arrays, metadata = estimator.to_stored()
        store.put_estimator(StoredEstimator("9" * 64, "f" * 64, {}, metadata, "", arrays))
        yield client
        client.__exit__(None, None, None)

    def _rgb(self, frames, scene):
        signal = frames.astype(np.float64) - scene.dark
        return np.rint(signal[..., None] * np.array(self.GAINS)).astype(np.uint16)

    def test_each_channel_is_divided_by_its_relative_sensitivity(self, colour, scene, estimator):
        rgb = self._rgb(scene.raw, scene)
        files = [("images", ("rgb.npy", npy_bytes(rgb), "application/x-npy"))]
        response = colour.post("/v1/estimators/" + "9" * 64 + "/estimate/images", files=files)
        assert response.status_code == 200, response.text
        maps = np.load(io.BytesIO(response.content))
        grey = estimator.estimate(np.moveaxis(scene.raw.astype(np.float64) - scene.dark, 0, -1))
        for c in range(3):  # the same BRDF in every channel, up to 16-bit rounding
            assert_allclose(maps[:, :, c], grey, rtol=0, atol=0.01 * np.abs(grey).max())

    def test_relit_channels_carry_the_sensitivity_again(self, colour, scene, estimator):
        files = [
            ("images", ("rgb.npy", npy_bytes(self._rgb(scene.raw, scene)), "application/x-npy")),
            ("white", ("white.npy", npy_bytes(self._rgb(scene.white, scene)), "application/x-npy")),
        ]
        target = json.dumps([illumination_to_spec(ILLUMINATIONS[1])])
        response = colour.post(
            "/v1/estimators/" + "9" * 64 + "/relight",
            files=files,
            data={"targets": target, "format": "npy"},
        )
        assert response.status_code == 200, response.text
        relit = np.load(io.BytesIO(response.content))[0]
        for c, gain in enumerate(self.GAINS):
            observed = gain * _flat_fielded(scene)[..., 1]
            tolerance = _relight_tolerance(scene, estimator, 1, observed, gain)
            assert _rmse(relit[:, :, c], observed) < tolerance

    def test_grey_images_on_a_colour_rig_are_422(self, colour, scene):
        files = [("images", ("grey.tif", tiff_bytes(scene.raw), "image/tiff"))]
        response = colour.post("/v1/estimators/" + "9" * 64 + "/estimate/images", files=files)
        assert_problem(response, 422, "3 channel sensitivities", "1 channel")


class TestLimits:
    @pytest.fixture
    def small(self, tmp_path, scene, estimator):
        client = _app(
            tmp_path,
            scene,
            estimator,
            image_max_frame_pixels=1000,
            image_max_output_values=32 * 48 * 10,
        )
        yield client
        client.__exit__(None, None, None)

    def test_too_many_pixels_per_image_is_413(self, small, scene):
        body = assert_problem(_estimate(small, _parts(scene)), 413, "1536 pixels", "limit of 1000")
        assert body["limit"] == 1000

    def test_image_bodies_have_their_own_limit(self, tmp_path, scene, estimator):
        files = _parts(scene)
        size = sum(len(data) for _, (_, data, _) in files)
        client = _app(
            tmp_path, scene, estimator, max_body_bytes=1024, image_max_body_bytes=4 * size
        )
        try:  # far over max_body_bytes, under image_max_body_bytes
            assert _estimate(client, files).status_code == 200
            # other paths that merely contain "images" or "relight" keep max_body_bytes
            for path in ("/v1/rigs/images/estimators", "/v1/rigs/relight/estimators"):
                response = client.post(path, files=files)
                assert assert_problem(response, 413, "max_body_bytes")["limit"] == 1024
        finally:
            client.__exit__(None, None, None)
        client = _app(tmp_path / "small", scene, estimator, image_max_body_bytes=size // 2)
        try:
            body = assert_problem(_estimate(client, files), 413, "image_max_body_bytes")
            assert body["limit"] == size // 2
        finally:
            client.__exit__(None, None, None)

    def test_output_over_the_limit_is_413_suggesting_subset_or_coefficients(
        self, tmp_path, scene, estimator
    ):
        client = _app(tmp_path, scene, estimator, image_max_output_values=32 * 48 * 10)
        try:
            body = assert_problem(
                _estimate(client, _parts(scene)),
                413,
                "angles_deg",
                "coefficients",
                "limit of 15360",
            )
            assert body["setting"] == "image_max_output_values"
            assert _estimate(client, _parts(scene), angles_deg="0,20,40").status_code == 200
            assert _estimate(client, _parts(scene), format="coefficients").status_code == 200
        finally:
            client.__exit__(None, None, None)


class TestRelight:
    def _relight(self, client, files, targets, **data):
        return client.post(
            f"/v1/estimators/{ESTIMATOR_ID}/relight",
            files=files,
            data={"targets": json.dumps(targets), **data},
        )

    def test_the_own_illuminations_reproduce_the_input_images(
        self, kind_client, kind_scene, kind_estimator
    ):
        targets = [spec for spec in kind_scene.lights]
        response = self._relight(kind_client, _parts(kind_scene), targets, format="npy")
        assert response.status_code == 200, response.text
        relit = np.load(io.BytesIO(response.content))
        assert relit.shape == (len(kind_scene.lights), 32, 48)
        inputs = _flat_fielded(kind_scene)  # the input images in the rig's units
        for i in range(len(kind_scene.lights)):
            observed = inputs[..., i]
            error = _rmse(relit[i], observed)
            assert error < _relight_tolerance(kind_scene, kind_estimator, i, observed)
            # and far closer than the neighbouring illumination's image
            assert error < 0.2 * _rmse(inputs[..., (i + 1) % len(kind_scene.lights)], observed)

    def test_png_is_the_rounded_clipped_16_bit_value(self, kind_client, kind_scene):
        target = [kind_scene.lights[2]]
        files = _parts(kind_scene, white=False)
        exact = np.load(io.BytesIO(self._relight(kind_client, files, target, format="npy").content))
        response = self._relight(kind_client, files, target, scale="1.5")
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "image/png"
        png = imagecodecs.png_decode(response.content)
        assert png.dtype == np.uint16
        assert np.array_equal(png, np.rint(np.clip(1.5 * exact[0], 0, 65535)).astype(np.uint16))

    def test_several_targets_as_zip_and_tiff(self, client, scene):
        targets = [
            {"distant": {"theta_deg": 10.0}},
            {"source_array": {"centre_deg": 30.0, "distance_cm": 12.0}},
        ]
        files = _parts(scene)
        archive = self._relight(client, files, targets, scale="20000")
        assert archive.headers["content-type"] == "application/zip"
        with zipfile.ZipFile(io.BytesIO(archive.content)) as zipped:
            assert zipped.namelist() == ["target_01.png", "target_02.png"]
            first = imagecodecs.png_decode(zipped.read("target_01.png"))
        tiff = self._relight(client, files, targets, format="tiff")
        with tifffile.TiffFile(io.BytesIO(tiff.content)) as tif:
            pages = [page.asarray() for page in tif.pages]
            # the page records the target as validated: defaults filled in
            assert json.loads(tif.pages[1].description)["illumination"] == {
                "source_array": {
                    **targets[1]["source_array"],
                    "count": 5,
                    "spacing_cm": 0.17,
                    "intensity": 1.0,
                    "anisotropy": 0.0,
                }
            }
        assert len(pages) == 2
        assert np.array_equal(first, np.rint(np.clip(20000 * pages[0], 0, 65535)).astype(np.uint16))

    def test_invalid_target_and_ray_off_the_grid_are_422(self, client, scene):
        files = _parts(scene)
        assert_problem(
            self._relight(client, files, [{"laser": {}}]), 422, "targets[0]", "source_array"
        )
        assert_problem(
            self._relight(client, files, [{"distant": {"theta_deg": 10}}, {"distant": {}}]),
            422,
            "targets[1].distant.theta_deg",
        )
        assert_problem(self._relight(client, files, [{"distant": {"theta_deg": 85.0}}]), 422, "85")
        assert_problem(
            client.post(
                f"/v1/estimators/{ESTIMATOR_ID}/relight", files=files, data={"targets": "not json"}
            ),
            422,
            "targets",
        )

    def test_targets_are_numbered_from_0_in_every_message(self, client, scene):
        """Validation errors say targets[1]; the models' refusal says target 1 too."""
        zero_axis = {"point_sources": [{"x_cm": 1.0, "z_cm": 5.0, "axis": [0.0, 0.0]}]}
        body = assert_problem(
            self._relight(client, _parts(scene), [{"distant": {"theta_deg": 10}}, zero_axis]),
            422,
            "target 1: ",
            "zero vector",
        )
        assert "target 2" not in body["detail"]

    def test_a_target_over_max_sources_is_413_naming_the_limit(self, tmp_path, scene, estimator):
        client = _app(tmp_path, scene, estimator, max_sources=10)
        try:
            target = {"source_array": {"centre_deg": 0, "distance_cm": 10, "count": 11}}
            body = assert_problem(
                self._relight(client, _parts(scene), [target]), 413, "max_sources"
            )
            assert body["limit"] == 10
        finally:
            client.__exit__(None, None, None)


#: Pixels (a fraction) whose flag may differ between the service's fit and one in-process
#: fit of the same image. The flags are thresholds on float64 quantities (the stopping test
#: of the damped Newton iteration, the argmin of the families' criteria), and the service's
#: pixels equal the test's flat-field formula only to float32 rounding; a pixel whose
#: quantity sits at its threshold or tie can flip with its last bits, and which one
#: depends on the CPU's BLAS kernels. Measured here: 0 of 1536 flip, also for a 1-ulp
#: perturbation of every other value, a transposed layout and two tiles instead of one.
#: A wrong flag or mapping flips most pixels.
FLAG_FLIP_FRACTION = 0.01


def _assert_flags_mostly_equal(flags: np.ndarray, expected: np.ndarray, what: str) -> np.ndarray:
    """Assert ``flags`` equal ``expected`` but for a few threshold pixels; return where equal."""
    assert flags.shape == expected.shape
    same = flags == expected
    flipped = int(np.count_nonzero(~same))
    bound = max(1, int(FLAG_FLIP_FRACTION * same.size))
    assert flipped <= bound, f"{what}: {flipped} of {same.size} pixels differ (bound {bound})"
    return same


@pytest.fixture(scope="module")
def fit(scene):
    return train_model_fit(
        "ward",
        ILLUMINATIONS,
        GRID,
        VIEW_DEG,
        scene.sensitivity,
        parameters=TRAINING,
        noise=RelativeNoise(NOISE_RELATIVE),
    )


class TestModelFit:
    """A model-fit estimator: BRDF maps, parameter maps and relighting by per-pixel fits."""

    @pytest.fixture
    def fitted(self, tmp_path, scene, estimator, fit):
        client = _app(tmp_path, scene, estimator)
        arrays, metadata = fit.to_stored()
        client.app.state.store.put_estimator(
            StoredEstimator("7" * 64, RIG_ID, {"method": "model_fit"}, metadata, "", arrays)
        )
        yield client
        client.__exit__(None, None, None)

    def _post(self, client, path, files, **data):
        return client.post("/v1/estimators/" + "7" * 64 + path, files=files, data=data)

    def test_parameter_maps_equal_the_in_process_fit_and_recover_the_object(
        self, fitted, scene, fit
    ):
        response = self._post(fitted, "/estimate/images", _parts(scene), format="parameters")
        assert response.status_code == 200, response.text
        expected = fit.estimate(_flat_fielded(scene).astype(np.float32))
        with np.load(io.BytesIO(response.content), allow_pickle=False) as npz:
            assert str(npz["family"]) == "ward"
            assert npz["converged"].dtype == bool
            _assert_flags_mostly_equal(npz["converged"], expected.converged, "converged")
            assert_allclose(npz["residual"], expected.residual, rtol=1e-4, atol=1e-6)
            for name, tolerance in FIT_PARAMETER_RMSE.items():
                assert npz[name].shape == (32, 48)
                assert_allclose(npz[name], expected.parameters[name], rtol=1e-5, atol=1e-6)
                assert _rmse(npz[name], scene.params[name]) < tolerance

    def test_brdf_maps_equal_the_in_process_fit(self, fitted, scene, fit):
        response = self._post(fitted, "/estimate/images", _parts(scene), angles_deg="0,40")
        assert response.status_code == 200, response.text
        maps = np.load(io.BytesIO(response.content))
        expected = fit.estimate(_flat_fielded(scene).astype(np.float32)).brdf
        columns = [GRID.degrees.tolist().index(a) for a in (0.0, 40.0)]
        assert_allclose(maps, expected[..., columns], rtol=1e-5, atol=1e-6)

    def test_relighting_by_the_fit_reproduces_an_input_image(self, fitted, scene):
        target = json.dumps([illumination_to_spec(ILLUMINATIONS[2])])
        response = self._post(fitted, "/relight", _parts(scene), targets=target, format="npy")
        assert response.status_code == 200, response.text
        relit = np.load(io.BytesIO(response.content))[0]
        observed = _flat_fielded(scene)[..., 2]
        assert _rmse(relit, observed) < 3 * NOISE_RELATIVE * np.sqrt(np.mean(observed**2))

    def test_coefficients_need_a_linear_estimator(self, fitted, scene):
        response = self._post(fitted, "/estimate/images", _parts(scene), format="coefficients")
        assert_problem(response, 422, "linear estimator")

    def test_model_selection_maps_the_chosen_family(self, tmp_path, scene, estimator):
        auto = train_model_fit(
            "auto", ILLUMINATIONS, GRID, VIEW_DEG, scene.sensitivity, families=["ggx", "ward"],
            noise=RelativeNoise(NOISE_RELATIVE), predict=False,
        )  # fmt: skip
        client = _app(tmp_path, scene, estimator)
        try:
            arrays, metadata = auto.to_stored()
            client.app.state.store.put_estimator(
                StoredEstimator("6" * 64, RIG_ID, {"method": "model_fit"}, metadata, "", arrays)
            )
            response = client.post(
                "/v1/estimators/" + "6" * 64 + "/estimate/images",
                files=_parts(scene),
                data={"format": "parameters"},
            )
            assert response.status_code == 200, response.text
            assert response.headers["x-parameters"] == "rho_d,rho_s,alpha,f0"
            expected = auto.estimate(_flat_fielded(scene).astype(np.float32))
            with np.load(io.BytesIO(response.content), allow_pickle=False) as npz:
                assert str(npz["family"]) == "auto"
                assert npz["families"].tolist() == ["ggx", "ward"]
                index = npz["family_index"]
                assert index.dtype == np.int8 and index.shape == (32, 48)
                family = np.array(["ggx", "ward"])[index]
                same = _assert_flags_mostly_equal(family, expected.family, "family")
                # a pixel may change family only at a near-tie: both fits explain it as well
                assert_allclose(npz["residual"][~same], expected.residual[~same], rtol=1e-3)
                assert_allclose(
                    npz["alpha"][same], expected.parameters["alpha"][same], rtol=1e-5, atol=1e-6
                )
                _assert_flags_mostly_equal(npz["converged"], expected.converged, "converged")
        finally:
            client.__exit__(None, None, None)

    def test_parameters_need_a_model_fit(self, client, scene):
        assert_problem(_estimate(client, _parts(scene), format="parameters"), 422, "model_fit")


# -- the stack as the request body (issue 9 section 6) ---------------------------------------
# ``Content-Type: image/tiff`` (a multi-page TIFF) or ``application/x-npy`` (m, H, W[, C]),
# options in the query: the answers of the multipart form of the same stack, the same checks.

STACK_ESTIMATE = f"/v1/estimators/{ESTIMATOR_ID}/estimate/images"
STACK_RELIGHT = f"/v1/estimators/{ESTIMATOR_ID}/relight"
STACK_TARGETS = (
    '[{"distant": {"theta_deg": 20}}, {"source_array": {"centre_deg": 35, "distance_cm": 10}}]'
)


def _stack_form(client, url, stack_bytes, media_type, **data):
    files = [("images", ("stack", stack_bytes, media_type))]
    return client.post(url, files=files, data=data)


def _stack_body(client, url, stack_bytes, media_type, **params):
    return client.post(
        url, content=stack_bytes, headers={"content-type": media_type}, params=params
    )


@pytest.mark.parametrize(
    ("encode", "media_type"), [(npy_bytes, "application/x-npy"), (tiff_bytes, "image/tiff")]
)
class TestStackBody:
    def test_estimate_answers_as_the_multipart_form(self, client, scene, encode, media_type):
        stack = encode(scene.raw)
        options = {"format": "npy", "angles_deg": "-20,0,40"}  # strictly increasing (issue 8)
        body = _stack_body(client, STACK_ESTIMATE, stack, media_type, **options)
        form = _stack_form(client, STACK_ESTIMATE, stack, media_type, **options)
        assert body.status_code == 200, body.text
        assert "x-angles-deg" not in body.headers and "x-angles-deg" not in form.headers
        assert body.headers["content-length"] == form.headers["content-length"]
        assert body.content == form.content
        assert np.load(io.BytesIO(body.content)).shape == (*scene.raw.shape[1:], 3)

    def test_relight_answers_as_the_multipart_form(self, client, scene, encode, media_type):
        stack = encode(scene.raw)
        body = _stack_body(
            client, STACK_RELIGHT, stack, media_type, targets=STACK_TARGETS, format="npy"
        )
        form = _stack_form(
            client, STACK_RELIGHT, stack, media_type, targets=STACK_TARGETS, format="npy"
        )
        assert body.status_code == 200, body.text
        assert_array_equal(np.load(io.BytesIO(body.content)), np.load(io.BytesIO(form.content)))


class TestStackBodyProblems:
    def test_options_are_validated_in_the_query(self, client, scene):
        stack = npy_bytes(scene.raw)
        response = _stack_body(client, STACK_ESTIMATE, stack, "application/x-npy", format="jpeg")
        body = assert_problem(response, 422)
        assert body["errors"][0]["loc"][:2] == ["query", "format"]
        assert_problem(
            _stack_body(client, STACK_ESTIMATE, stack, "application/x-npy", colour="red"), 422
        )
        response = _stack_body(
            client, STACK_RELIGHT, stack, "application/x-npy", targets='[{"laser": {}}]'
        )
        assert assert_problem(response, 422)["errors"][0]["loc"][:3] == ["query", "targets", 0]

    def test_dark_or_white_frames_need_the_multipart_form(self, client, scene):
        response = _stack_body(
            client, STACK_ESTIMATE, npy_bytes(scene.raw), "application/x-npy", dark="x"
        )
        assert_problem(response, 422, "multipart")

    def test_an_empty_or_wrong_stack_is_refused(self, client, scene):
        assert_problem(_stack_body(client, STACK_ESTIMATE, b"", "image/tiff"), 422, "empty")
        assert_problem(
            _stack_body(client, STACK_ESTIMATE, npy_bytes(scene.raw[:2]), "application/x-npy"), 422
        )
        assert_problem(
            _stack_body(client, STACK_ESTIMATE, b"\x89PNG not a tiff", "image/tiff"), 415
        )

    def test_another_media_type_is_415_listing_the_accepted_ones(self, client, scene):
        body = assert_problem(
            _stack_body(client, STACK_ESTIMATE, b"1,2,3", "text/csv"), 415, "image/tiff"
        )
        assert body["accepted"] == ["multipart/form-data", "image/tiff", "application/x-npy"]


class TestClientStackBody:
    def test_the_client_sends_one_stack_as_the_body(self, client, scene, tmp_path, monkeypatch):
        sent = []
        original = client.request

        def recording(method, url, **kwargs):
            sent.append(kwargs.get("headers", {}).get("Content-Type"))
            return original(method, url, **kwargs)

        path = tmp_path / "stack.npy"
        np.save(path, scene.raw)
        brdf = BRDFClient("http://testserver", retries=0)
        monkeypatch.setattr(brdf, "_http", client)
        monkeypatch.setattr(client, "request", recording)
        body = brdf.estimate_images(ESTIMATOR_ID, path, angles_deg=[0, 40])
        form = brdf.estimate_images(ESTIMATOR_ID, path, angles_deg=[0, 40], transfer="multipart")
        assert sent == ["application/x-npy", None]
        assert_array_equal(body.decode(), form.decode())
