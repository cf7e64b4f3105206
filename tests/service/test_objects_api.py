"""HTTP tests of objects: stored captures, relit tiles, pixels (real files, real store).

The synthetic object of `tests.service._images_synthetic` (a Ward map rendered through
the rig's ray-exact forward model, with fall-off, dark level and noise, as 16-bit TIFF
and PNG files) is uploaded through ``POST /v1/objects``; tiles and pixels are compared
with the flat-fielded pixel vectors and `models` computed in process.

The tests whose fixtures are ``kind_client``, ``kind_scene``, ``kind_estimator`` and
``kind_object_id`` run on the in-plane object and on its hemisphere twin
(`make_object(hemisphere=True)`).
"""

from __future__ import annotations

import io
import json
import multiprocessing
import os
import time
from pathlib import Path

import imagecodecs
import numpy as np
import pytest
import tifffile
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose

from models.estimators import train
from models.lights import illumination_from_spec
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from models.system import system_matrix
from service.app import create_app
from service.images.encode import HIGHLIGHT_PERCENTILE
from service.settings import Settings
from service.storage.base import StoredEstimator, StoredRig
from tests.service._images_synthetic import (
    ESTIMATOR_ID,
    GRID,
    ILLUMINATIONS,
    NOISE_RELATIVE,
    RIG_ID,
    TRAINING,
    VIEW_DEG,
    make_object,
    rig_definition,
    tiff_bytes,
    train_estimator,
)
from tests.service._images_synthetic import object_files as _files
from tests.service._images_synthetic import open_object_client as _open
from tests.service._images_synthetic import upload_object as _upload
from tests.service.conftest import both_stores

#: Every test here that uses a store runs on SQLite and on PostgreSQL.
pytestmark = both_stores

#: float32 storage and products against float64 in-process values (values of order 1e4).
FLOAT32_RTOL = 1e-5
#: An 8/16-bit PNG sample may differ from the rounded in-process value by one step
#: (float32 against float64 rounding at the half).
QUANTUM = 1
#: Auto exposure's reference is a float32 percentile in the server, float64 here: one
#: count of rounding on top of the quantum.
AUTO_COUNTS = 2
HEIGHT, WIDTH = 260, 300  # 2 x 2 tiles at full resolution, max_level 9
PROBLEM = "application/problem+json"


def make_scene(*, hemisphere: bool = False):
    """The synthetic object of these tests (2 x 2 tiles at full resolution)."""
    return make_object(height=HEIGHT, width=WIDTH, hemisphere=hemisphere)


@pytest.fixture(scope="module")
def scene():
    return make_scene()


@pytest.fixture(scope="module")
def estimator(scene):
    return train_estimator(scene)


def _start_up(settings: dict, barrier, outcomes) -> None:
    """One worker's start-up and shut-down (the application's lifespan), in a process."""
    app = create_app(Settings(**settings))
    barrier.wait()
    try:
        with TestClient(app):
            pass
    except BaseException as exc:  # the outcome is the test's to judge
        outcomes.put(repr(exc))
    else:
        outcomes.put("started")


@pytest.fixture
def data_dir(tmp_path):
    return tmp_path / "data"


@pytest.fixture
def client(store_settings, scene, estimator):
    client = _open(store_settings, scene, estimator)
    yield client
    client.__exit__(None, None, None)


@pytest.fixture
def object_id(client, scene):
    response = _upload(client, scene)
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_scene(hemisphere=True)


@pytest.fixture(scope="module")
def kind_estimator(request, kind_scene):
    if not kind_scene.hemisphere:
        return request.getfixturevalue("estimator")
    return train_estimator(kind_scene)


@pytest.fixture
def kind_client(store_settings, kind_scene, kind_estimator):
    client = _open(store_settings, kind_scene, kind_estimator)
    yield client
    client.__exit__(None, None, None)


@pytest.fixture
def kind_object_id(kind_client, kind_scene):
    response = _upload(kind_client, kind_scene)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _flat_fielded(scene):
    """(H, W, m) pixel vectors of the raw files flat-fielded by the documented formula.

    The white target's response is H f_white: f_white = 1 on a grid, the field
    max(0, w_z) of a diffuser facing the camera on the hemisphere.
    """
    raw = scene.raw.astype(np.float64)
    dark = scene.dark.astype(np.float64)
    ratio = (raw - dark) / (scene.white.astype(np.float64) - dark)
    if scene.hemisphere:
        response = scene.H @ np.maximum(scene.domain.vectors[:, 2], 0.0)
    else:
        response = scene.H.sum(axis=1)
    return np.moveaxis(ratio * response[:, None, None], 0, -1)


def _h_new(scene, spec):
    return system_matrix([illumination_from_spec(spec)], scene.domain, scene.sensitivity)[0]


def _relit(scene, estimator, v, spec):
    """In-process relit values ``(h_new W) v + h_new b`` of pixel vectors (..., m)."""
    h = _h_new(scene, spec)
    return v @ (h @ estimator.W) + h @ estimator.b


def _halve(v):
    h, w = v.shape[:2]
    if h % 2:
        v = np.concatenate([v, v[-1:]], axis=0)
    if w % 2:
        v = np.concatenate([v, v[:, -1:]], axis=1)
    return 0.25 * (v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2])


def _auto_reference(scene, estimator, spec):
    """What ``scale=auto`` maps to full scale under a light, computed as documented: the
    99.5th percentile of the relit values of the level of at most 256 px a side (2 x 2
    means of full resolution), on a strided sample of at most 20,000 pixels."""
    v = _flat_fielded(scene)
    while max(v.shape[:2]) > 256:
        v = _halve(v)
    flat = v.reshape(-1, v.shape[-1])
    relit = _relit(scene, estimator, flat[:: max(1, flat.shape[0] // 20_000)], spec)
    return np.percentile(relit[relit > 0], HIGHLIGHT_PERCENTILE)


def _png(content):
    return imagecodecs.png_decode(content)


def _tile(client, object_id, level, col, row, ext="png", **params):
    return client.get(f"/v1/objects/{object_id}/tiles/{level}/{col}/{row}.{ext}", params=params)


def _problem(response, status, *fragments):
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    body = response.json()
    assert body["status"] == status
    for fragment in fragments:
        assert fragment in body["detail"], body["detail"]
    return body


FIRST = {"source_array": {"centre_deg": -55.0, "distance_cm": 10.0}}


def _uncalibrated_estimator(client):
    """A newcomer's rig (sensitivity 1: raw 16-bit counts read as rig units), stored."""
    H = system_matrix(ILLUMINATIONS, GRID, 1.0)
    unit_rig, unit_estimator = "1" * 64, "2" * 64
    store = client.app.state.store
    store.put_rig(StoredRig(unit_rig, "s = 1", rig_definition(1.0), "", H))
    samples = sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)
    trained = train("wiener", H, samples=samples, noise=RelativeNoise(0.02), angles_deg=GRID)
    arrays, metadata = trained.to_stored()
    store.put_estimator(
        StoredEstimator(unit_estimator, unit_rig, {"method": "wiener"}, metadata, "", arrays)
    )
    return unit_estimator


def test_estimate_images_warns_of_raw_counts_without_white_frames(client, scene):
    uncalibrated = _uncalibrated_estimator(client)
    path = f"/v1/estimators/{uncalibrated}/estimate/images"
    raw = client.post(path, files=_files(scene, white=False), data={"angles_deg": "44"})
    assert raw.status_code == 200, raw.text
    assert "white frames" in raw.headers["x-brdf-warning"]
    flat = client.post(path, files=_files(scene), data={"angles_deg": "44"})
    assert "x-brdf-warning" not in flat.headers
    calibrated = client.post(
        f"/v1/estimators/{ESTIMATOR_ID}/estimate/images",
        files=_files(scene, white=False),
        data={"angles_deg": "44"},
    )
    assert "x-brdf-warning" not in calibrated.headers


class TestCreateObject:
    def test_201_then_200_for_the_same_upload_with_its_metadata(self, kind_client, kind_scene):
        client, scene = kind_client, kind_scene
        first = _upload(client, scene, label="vase")
        assert first.status_code == 201, first.text
        body = first.json()
        assert first.headers["location"] == f"/v1/objects/{body['id']}"
        assert len(body["id"]) == 64
        assert (body["width"], body["height"], body["channels"], body["m"]) == (
            WIDTH,
            HEIGHT,
            1,
            len(ILLUMINATIONS),
        )
        assert (body["estimator_id"], body["rig_id"], body["method"]) == (
            ESTIMATOR_ID,
            RIG_ID,
            "wiener",
        )
        assert (body["dtype"], body["dark"], body["white"]) == ("float32", True, True)
        assert (body["tile_size"], body["max_level"]) == (256, 9)
        assert body["warnings"] == []
        assert body["bytes"] > HEIGHT * WIDTH * len(ILLUMINATIONS) * 4
        again = _upload(client, scene, label="another label")
        assert again.status_code == 200, again.text
        assert again.json()["id"] == body["id"]
        assert again.json()["label"] == "vase"
        other = _upload(client, scene, dark=False)  # another normalisation, another object
        assert other.status_code == 201 and other.json()["id"] != body["id"]

    def test_the_same_stack_under_two_estimators_is_two_objects(self, client, scene, estimator):
        # an object is its stack relit through one estimator: another estimator of the
        # same rig (here another noise level) must not answer with the first one's object
        other_id = "e" * 64
        trained = train(
            "wiener", scene.H, samples=sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING),
            noise=RelativeNoise(4 * NOISE_RELATIVE), angles_deg=GRID.degrees,
        )  # fmt: skip
        arrays, metadata = trained.to_stored()
        client.app.state.store.put_estimator(
            StoredEstimator(other_id, RIG_ID, {"method": "wiener"}, metadata, "", arrays)
        )
        first = _upload(client, scene)
        second = _upload(client, scene, estimator_id=other_id)
        assert (first.status_code, second.status_code) == (201, 201), second.text
        assert first.json()["id"] != second.json()["id"]
        assert (first.json()["estimator_id"], second.json()["estimator_id"]) == (
            ESTIMATOR_ID,
            other_id,
        )
        assert client.get("/v1/objects").json()["total"] == 2

    def test_get_and_list(self, kind_client, kind_object_id):
        client, object_id = kind_client, kind_object_id
        got = client.get(f"/v1/objects/{object_id}")
        assert got.status_code == 200
        assert got.json()["id"] == object_id
        assert got.json()["created_at"].endswith("Z")
        page = client.get("/v1/objects", params={"limit": 10})
        assert page.status_code == 200
        assert page.json()["total"] == 1
        assert [item["id"] for item in page.json()["items"]] == [object_id]

    def test_float16_setting_halves_the_chunks(self, tmp_path, scene, estimator):
        client = _open({"data_dir": tmp_path / "f16"}, scene, estimator, object_dtype="float16")
        try:
            body = _upload(client, scene).json()
            assert body["dtype"] == "float16"
            pixel = client.get(f"/v1/objects/{body['id']}/pixels/7,5").json()
            assert_allclose(pixel["v"][0], _flat_fielded(scene)[5, 7], rtol=1e-3)
        finally:
            client.__exit__(None, None, None)

    def test_unknown_estimator_is_422(self, client, scene):
        response = client.post("/v1/objects", files=_files(scene), data={"estimator_id": "e" * 64})
        _problem(response, 422, "estimator_id", "no stored estimator")

    def test_missing_estimator_id_is_422(self, client, scene):
        response = client.post("/v1/objects", files=_files(scene))
        _problem(response, 422, "estimator_id")

    def test_a_file_part_named_image_names_the_images_field(self, client, scene):
        files = [("image", ("stack.tif", tiff_bytes(scene.raw), "image/tiff"))]
        response = client.post("/v1/objects", files=files, data={"estimator_id": ESTIMATOR_ID})
        _problem(response, 422, "'image'", "images")

    def test_wrong_frame_count_is_422_and_nothing_is_stored(self, kind_client, kind_scene):
        client, scene = kind_client, kind_scene
        files = [("images", ("stack.tif", tiff_bytes(scene.raw[:3]), "image/tiff"))]
        response = client.post("/v1/objects", files=files, data={"estimator_id": ESTIMATOR_ID})
        _problem(response, 422, "m = 7")
        assert client.get("/v1/objects").json()["total"] == 0

    def test_raw_counts_without_white_frames_carry_a_warning_and_auto_is_not_black(
        self, client, scene
    ):
        unit_estimator = _uncalibrated_estimator(client)
        response = client.post(
            "/v1/objects",
            files=_files(scene, white=False),
            data={"estimator_id": unit_estimator},
        )
        body = response.json()
        assert body["white"] is False
        assert _upload(client, scene, white=False).json()["warnings"] == []  # s calibrated
        assert len(body["warnings"]) == 1 and "white frames" in body["warnings"][0]
        assert body["exposure_reference"] > 1
        tile = _png(_tile(client, body["id"], 9, 0, 0).content)
        assert 50 < np.percentile(tile, 99) <= 255

    def test_a_crash_before_the_row_leaves_nothing_visible(self, client, scene, data_dir):
        store = client.app.state.store
        original = store.put_object

        def crash(obj):
            raise RuntimeError("power cut")

        store.put_object = crash
        try:
            response = _upload(client, scene)
        finally:
            store.put_object = original
        assert response.status_code == 500
        assert client.get("/v1/objects").json()["total"] == 0
        assert os.listdir(data_dir / "objects") == []

    def test_orphaned_chunks_are_swept_at_start(
        self, data_dir, store_settings, scene, estimator, client
    ):
        orphan = data_dir / "objects" / ("f" * 64 + "-0123456789abcdef")
        orphan.mkdir(parents=True)
        (orphan / "zarr.json").write_text("{}")
        old = time.time() - 7200
        os.utime(orphan / "zarr.json", (old, old))
        fresh = data_dir / "objects" / ("f" * 64 + "-fedcba9876543210")
        fresh.mkdir()
        (fresh / "zarr.json").write_text("{}")  # an upload still running: kept
        client.__exit__(None, None, None)
        restarted = _open(store_settings, scene, estimator)
        try:
            assert not orphan.exists()
            assert fresh.exists()
        finally:
            restarted.__exit__(None, None, None)

    def test_two_workers_starting_together_both_sweep_the_same_orphans(
        self, data_dir, store_settings, client
    ):
        # as uvicorn --workers 2 starts over the orphans of a crash: each worker's
        # lifespan sweeps the same groups, and the slower one finds files gone
        client.__exit__(None, None, None)
        stale = time.time() - 7200
        for number in range(30):
            group = data_dir / "objects" / f"{number:064x}-0123456789abcdef"
            (group / "c").mkdir(parents=True)
            for name in ("zarr.json", *(f"c/{chunk}" for chunk in range(10))):
                (group / name).write_text("{}")
            os.utime(group / "zarr.json", (stale, stale))
        context = multiprocessing.get_context("fork")  # the workers' start-ups, not imports
        barrier, outcomes = context.Barrier(2), context.Queue()
        workers = [
            context.Process(target=_start_up, args=(store_settings, barrier, outcomes))
            for _ in range(2)
        ]
        for worker in workers:
            worker.start()
        try:
            assert [outcomes.get(timeout=120) for _ in workers] == ["started"] * 2
        finally:
            for worker in workers:
                worker.join(timeout=30)
        assert os.listdir(data_dir / "objects") == []


class TestDeleteObject:
    def test_delete_removes_row_and_chunks(self, kind_client, kind_object_id, data_dir):
        client, object_id = kind_client, kind_object_id
        assert len(os.listdir(data_dir / "objects")) == 1
        assert client.delete(f"/v1/objects/{object_id}").status_code == 204
        assert os.listdir(data_dir / "objects") == []
        _problem(client.get(f"/v1/objects/{object_id}"), 404, object_id)
        _problem(client.delete(f"/v1/objects/{object_id}"), 404, object_id)
        _problem(_tile(client, object_id, 9, 0, 0), 404, object_id)

    def test_the_estimator_and_rig_cannot_be_deleted_while_an_object_uses_them(
        self, client, object_id
    ):
        body = _problem(client.delete(f"/v1/estimators/{ESTIMATOR_ID}"), 409, "object")
        assert body["object_count"] == 1
        _problem(client.delete(f"/v1/rigs/{RIG_ID}", params={"cascade": "true"}), 409, "object")
        assert client.get(f"/v1/estimators/{ESTIMATOR_ID}").status_code == 200


class TestTiles:
    def test_full_resolution_tile_is_the_relit_flat_fielded_stack(
        self, kind_client, kind_scene, kind_estimator, kind_object_id
    ):
        client, scene, estimator, object_id = (
            kind_client,
            kind_scene,
            kind_estimator,
            kind_object_id,
        )
        spec = {"source_array": {"centre_deg": 20, "distance_cm": 12}}
        if scene.hemisphere:
            spec = {"directional": {"direction": [0.3, 0.2, 0.9]}}
        response = _tile(client, object_id, 9, 1, 0, "tif", light=json.dumps(spec))
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "image/tiff"
        tile = tifffile.imread(io.BytesIO(response.content))
        expected = _relit(scene, estimator, _flat_fielded(scene)[0:256, 256:300], spec)
        assert tile.shape == (256, 44)  # an edge tile
        assert_allclose(tile, expected, rtol=FLOAT32_RTOL, atol=FLOAT32_RTOL * expected.max())

    def test_png_scale_and_bits(self, client, scene, estimator, object_id):
        expected = _relit(scene, estimator, _flat_fielded(scene)[256:260, 0:256], FIRST)
        scale = 200.0 / expected.max()
        eight = _png(_tile(client, object_id, 9, 0, 1, scale=scale).content)
        assert eight.dtype == np.uint8 and eight.shape == (4, 256)
        assert np.abs(eight - np.clip(np.rint(expected * scale), 0, 255)).max() <= QUANTUM
        sixteen = _png(_tile(client, object_id, 9, 0, 1, scale=scale * 256, bits=16).content)
        assert sixteen.dtype == np.uint16
        reference = np.clip(np.rint(expected * scale * 256), 0, 65535)
        assert np.abs(sixteen.astype(float) - reference).max() <= QUANTUM

    def test_auto_exposure_maps_the_objects_highlights_to_full_scale(
        self, client, scene, estimator, object_id
    ):
        # auto: the 99.5th percentile of the whole object's relit values under the light
        # maps to 255 (issue 16: a perfect diffuser's value clipped a glossy object's
        # highlights), measured on a sample of the object, the same for every tile
        tile = _png(_tile(client, object_id, 9, 0, 0).content).astype(float)
        relit = _relit(scene, estimator, _flat_fielded(scene), FIRST)  # (H, W)
        highlight = _auto_reference(scene, estimator, FIRST)
        expected = np.clip(np.rint(relit[:256, :256] / highlight * 255), 0, 255)
        assert np.abs(tile - expected).max() <= AUTO_COUNTS
        # and the whole object's highlights are in range (its sample is representative)
        whole = np.percentile(relit[relit > 0], HIGHLIGHT_PERCENTILE)
        assert highlight == pytest.approx(whole, rel=0.02)
        assert np.mean(tile >= 255) <= 1 - HIGHLIGHT_PERCENTILE / 100 + 0.01
        assert tile.max() > 20  # never a black default

    def test_lower_levels_are_relit_means(self, client, scene, estimator, object_id):
        response = _tile(client, object_id, 8, 0, 0, "tif")
        tile = tifffile.imread(io.BytesIO(response.content))
        half = _halve(_flat_fielded(scene))
        assert tile.shape == half.shape[:2] == (130, 150)
        expected = _relit(scene, estimator, half, FIRST)
        assert_allclose(tile, expected, rtol=FLOAT32_RTOL, atol=FLOAT32_RTOL * expected.max())
        top = _png(_tile(client, object_id, 0, 0, 0).content)
        assert top.shape == (1, 1)

    def test_default_light_index_json_and_shorthand_agree(self, client, object_id):
        default = _tile(client, object_id, 9, 0, 0)
        by_index = _tile(client, object_id, 9, 0, 0, illumination=0)
        by_json = _tile(client, object_id, 9, 0, 0, light=json.dumps(FIRST))
        by_query = _tile(client, object_id, 9, 0, 0, centre_deg=-55, distance_cm=10)
        tags = {r.headers["etag"] for r in (default, by_index, by_json, by_query)}
        assert len(tags) == 1
        assert default.content == by_index.content == by_json.content == by_query.content
        other = _tile(client, object_id, 9, 0, 0, illumination=3)
        assert other.headers["etag"] not in tags and other.content != default.content

    def test_etags_differ_across_layers_and_angles(self, client, object_id):
        renderings = {
            "relit at 44": {"angle_deg": 44},
            "relit under another light": {"illumination": 3},
            "brdf at 44": {"layer": "brdf", "angle_deg": 44},
            "brdf at 40": {"layer": "brdf", "angle_deg": 40},
        }
        responses = {name: _tile(client, object_id, 9, 0, 0, **q) for name, q in renderings.items()}
        assert all(r.status_code == 200 for r in responses.values())
        tags = {name: r.headers["etag"] for name, r in responses.items()}
        assert len(set(tags.values())) == len(tags), tags
        assert len({r.content for r in responses.values()}) == len(tags)  # tags name bytes
        # a client holding one rendering is never told (304) it holds another
        url = f"/v1/objects/{object_id}/tiles/9/0/0.png"
        for name, query in renderings.items():
            for other, tag in tags.items():
                if other != name:
                    again = client.get(url, params=query, headers={"If-None-Match": tag})
                    assert again.status_code == 200, (name, other)

    def test_etag_immutable_caching_and_304(self, client, object_id):
        first = _tile(client, object_id, 9, 0, 0, theta_deg=10)
        assert first.headers["cache-control"] == "public, max-age=31536000, immutable"
        tag = first.headers["etag"]
        again = client.get(
            f"/v1/objects/{object_id}/tiles/9/0/0.png",
            params={"theta_deg": 10},
            headers={"If-None-Match": tag},
        )
        assert again.status_code == 304 and again.content == b""
        assert again.headers["etag"] == tag

    @pytest.mark.parametrize("form", ['"x", W/{tag}', '{tag} , "y"', "*"])
    def test_if_none_match_lists_weak_tags_and_star(self, kind_client, kind_object_id, form):
        client, object_id = kind_client, kind_object_id
        tag = _tile(client, object_id, 9, 0, 0).headers["etag"]
        again = client.get(
            f"/v1/objects/{object_id}/tiles/9/0/0.png",
            headers={"If-None-Match": form.format(tag=tag)},
        )
        assert again.status_code == 304 and again.content == b""
        assert again.headers["etag"] == tag
        assert again.headers["cache-control"] == "public, max-age=31536000, immutable"
        other = client.get(
            f"/v1/objects/{object_id}/tiles/9/0/0.png", headers={"If-None-Match": '"x"'}
        )
        assert other.status_code == 200 and other.headers["etag"] == tag

    def test_brdf_layer_at_a_grid_angle(self, client, scene, estimator, object_id):
        response = _tile(client, object_id, 9, 0, 0, "tif", layer="brdf", angle_deg=44)
        tile = tifffile.imread(io.BytesIO(response.content))
        k = int(np.flatnonzero(np.isclose(GRID.degrees, 44))[0])
        expected = _flat_fielded(scene)[:256, :256] @ estimator.W[k] + estimator.b[k]
        assert_allclose(tile, expected, rtol=1e-4, atol=1e-5)

    def test_errors(self, client, object_id):
        _problem(_tile(client, "0" * 64, 9, 0, 0), 404, "no object")
        _problem(_tile(client, object_id, 10, 0, 0), 404, "levels 0 to 9")
        _problem(_tile(client, object_id, 9, 2, 0), 404, "2 x 2 tiles")
        _problem(_tile(client, object_id, 8, 0, 1), 404, "1 x 1 tiles")
        _problem(_tile(client, object_id, 9, 0, 0, light="{not json"), 400, "not valid JSON")
        _problem(_tile(client, object_id, 9, 0, 0, light='{"lamp": 1}'), 422, "illumination")
        _problem(_tile(client, object_id, 9, 0, 0, theta_deg=10, illumination=1), 400, "2 ways")
        _problem(_tile(client, object_id, 9, 0, 0, illumination=7), 422, "0 to 6")
        _problem(_tile(client, object_id, 9, 0, 0, centre_deg=10), 422, "distance_cm")
        _problem(_tile(client, object_id, 9, 0, 0, scale="bright"), 400, "auto")
        _problem(_tile(client, object_id, 9, 0, 0, layer="albedo"), 422, "albedo")
        _problem(_tile(client, object_id, 9, 0, 0, layer="brdf", angle_deg=3), 422, "grid")
        _problem(_tile(client, object_id, 9, 0, 0, "jpg"), 422)
        _problem(_tile(client, object_id, 9, 0, 0, bits=12), 422)
        off_grid = {"distant": {"theta_deg": 85}}
        _problem(_tile(client, object_id, 9, 0, 0, light=json.dumps(off_grid)), 422, "grid")

    def test_a_corrupted_chunk_is_a_500_naming_the_object_never_wrong_pixels(
        self, client, object_id, data_dir
    ):
        (location,) = os.listdir(data_dir / "objects")
        chunk = data_dir / "objects" / location / "level_9" / "c" / "0" / "1" / "0" / "0"
        data = bytearray(chunk.read_bytes())
        data[1000] ^= 0xFF
        chunk.write_bytes(bytes(data))
        body = _problem(_tile(client, object_id, 9, 1, 0, theta_deg=5), 500, object_id, "BLAKE3")
        assert body["title"] == "Internal server error"
        assert _tile(client, object_id, 9, 0, 0, theta_deg=5).status_code == 200


class TestPixels:
    def test_brdf_error_and_values_at_a_pixel(self, client, scene, estimator, object_id):
        response = client.get(f"/v1/objects/{object_id}/pixels/17,201")
        assert response.status_code == 200, response.text
        body = response.json()
        v = _flat_fielded(scene)[201, 17]
        assert_allclose(body["v"][0], v, rtol=FLOAT32_RTOL)
        assert_allclose(body["brdf"], estimator.W @ v + estimator.b, rtol=1e-4, atol=1e-6)
        assert_allclose(body["error_std"], estimator.error_std)
        assert_allclose(body["angles_deg"], GRID.degrees)
        assert body.get("brdf_channels") is None
        # and the estimate is near the truth there
        assert np.sqrt(np.mean((np.asarray(body["brdf"]) - scene.brdf[201, 17]) ** 2)) < 0.1

    def test_errors(self, kind_client, kind_object_id):
        client, object_id = kind_client, kind_object_id
        _problem(client.get(f"/v1/objects/{object_id}/pixels/300,0"), 404, "x 0 to 299")
        _problem(client.get(f"/v1/objects/{object_id}/pixels/0,260"), 404, "y 0 to 259")
        _problem(client.get(f"/v1/objects/{object_id}/pixels/a,b"), 422)
        _problem(client.get(f"/v1/objects/{'0' * 64}/pixels/1,1"), 404, "no object")


def test_chunks_at_an_fsspec_url(tmp_path, scene, estimator):
    client = _open(
        {"data_dir": tmp_path / "mem"}, scene, estimator, objects_location="memory://brdf-objects"
    )
    try:
        body = _upload(client, scene).json()
        tile = _tile(client, body["id"], 9, 1, 1)
        assert tile.status_code == 200, tile.text
        assert _png(tile.content).shape == (4, 44)
        assert client.delete(f"/v1/objects/{body['id']}").status_code == 204
        assert not Path(tmp_path / "mem" / "objects").exists()
    finally:
        client.__exit__(None, None, None)
