"""HTTP tests of an object's pyramid built behind its upload (real files, real store).

Full resolution (and the exposure level with every level below it) is stored before the
201; the levels in between are built after it (`service.objects.building`). A tile of
a level not built yet is the documented 503; once built it is the 2 x 2 mean of the
level above; a restart in the middle of a build leaves no row naming a missing chunk
and finishes the build.

The tests of ``kind_client`` run on the in-plane object and on a hemisphere twin
(`make_object(hemisphere=True)`) of the same width but 40 rows: the same levels (max
level 10, exposure level 8, level 9 built behind) at a fraction of the pixels. On the
dome the layers ``normals`` and ``albedo`` of the level built behind are those of the
estimated fields of its 2 x 2 means (`models.field_refine`). Restarts, deletes and kept
frames are the store's, the same for both kinds of rig: they run in the plane.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import imagecodecs
import numpy as np
import pytest
import tifffile
from numpy.testing import assert_allclose

from models.field_refine import refine_normals
from service.objects.pyramid import direct_level, halve, max_level_of
from tests.service._images_synthetic import (
    ESTIMATOR_ID,
    make_object,
    object_fixtures,
    train_estimator,
)
from tests.service._images_synthetic import open_object_client as _open
from tests.service._images_synthetic import upload_object as _upload
from tests.service.conftest import both_stores
from tests.service.test_objects_api import FLOAT32_RTOL, PROBLEM, _flat_fielded
from tests.service.test_objects_api import _halve as _halve64

pytestmark = both_stores

#: Full resolution 600 x 520: max_level 10, exposure level 8, level 9 built behind.
HEIGHT, WIDTH = 520, 600
MAX_LEVEL = 10
#: Polls of a level being built before the test gives up (a bound, not a timing).
POLLS = 600
#: float32 means of values of order 1e4, summed in another order.
MEAN_RTOL = 1e-5
#: The hemisphere twin's rows (its width is WIDTH: the same levels).
DOME_HEIGHT = 40
#: Normals as RGB and albedo from float32 stored vectors against float64 in process.
LAYER_ATOL = 1e-3


scene, estimator, client = object_fixtures(HEIGHT, WIDTH)


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its 40-row hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_object(height=DOME_HEIGHT, width=WIDTH, hemisphere=True)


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


def _tile(client, object_id, level, col=0, row=0, ext="png", **params):
    url = f"/v1/objects/{object_id}/tiles/{level}/{col}/{row}.{ext}"
    return client.get(url, params=params)


def _tiff(response):
    assert response.status_code == 200, response.text
    return tifffile.imread(io.BytesIO(response.content))


def _served_or_building(response, level):
    """A tile of a level being built: 200, or the documented 503 naming what is served."""
    if response.status_code == 200:
        return True
    assert response.status_code == 503, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    assert response.headers["retry-after"] == "1"
    body = response.json()
    assert body["type"].endswith("/level-not-built")
    assert body["title"] == "Level not built yet"
    assert body["level"] == level
    assert MAX_LEVEL in body["levels"] and 8 in body["levels"] and level not in body["levels"]
    return False


def _wait_served(client, object_id, level, **params):
    for _ in range(POLLS):
        response = _tile(client, object_id, level, ext="tif", **params)
        if _served_or_building(response, level):
            return response
        time.sleep(0.2)
    raise AssertionError(f"level {level} was never built")


def _npy(array):
    out = io.BytesIO()
    np.save(out, array)
    return out.getvalue()


def _upload_frames(client, frames):
    """The frames (m, H, W) as the body, no dark or white frames."""
    return client.post(
        "/v1/objects",
        content=_npy(frames),
        params={"estimator_id": ESTIMATOR_ID},
        headers={"content-type": "application/x-npy"},
    )


def _checksummed_files_exist(data_dir: Path, row) -> None:
    group = data_dir / "objects" / row.location
    missing = [key for key in row.checksums if not (group / key).is_file()]
    assert not missing, f"the row names chunks that do not exist: {missing[:5]}"


class TestUploadToView:
    def test_full_resolution_and_the_overview_are_served_right_after_the_201(
        self, kind_client, kind_scene
    ):
        client, scene = kind_client, kind_scene
        response = _upload(client, scene)
        assert response.status_code == 201, response.text
        object_id = response.json()["id"]
        assert response.json()["max_level"] == MAX_LEVEL
        layers = ["relit"] + (["normals", "albedo"] if scene.hemisphere else [])
        assert set(layers) <= set(response.json()["layers"])
        for level in (MAX_LEVEL, 8, 3, 0):  # full resolution, exposure level and below
            for layer in layers:
                tile = _tile(client, object_id, level, layer=layer)
                assert tile.status_code == 200, (level, layer, tile.text)
                assert imagecodecs.png_decode(tile.content).max() > 0
        # level 9 is either served already or the documented answer
        _served_or_building(_tile(client, object_id, 9), 9)

    def test_the_level_built_behind_is_the_mean_of_full_resolution(
        self, kind_client, kind_scene, kind_estimator
    ):
        client, scene = kind_client, kind_scene
        height = scene.raw.shape[1]
        object_id = _upload(client, scene).json()["id"]
        built = tifffile.imread(io.BytesIO(_wait_served(client, object_id, 9).content))
        full = np.concatenate(
            [
                np.concatenate(
                    [_tiff(_tile(client, object_id, MAX_LEVEL, c, r, "tif")) for c in range(3)],
                    axis=1,
                )
                for r in range(-(-height // 256))
            ],
            axis=0,
        )
        assert full.shape[:2] == (height, WIDTH)
        # relighting is linear per pixel: the relit mean is the mean of the relit pixels
        expected = halve(full.reshape(height, WIDTH, 1, 1))[:256, :256, 0, 0]
        assert_allclose(built.reshape(expected.shape), expected, rtol=MEAN_RTOL, atol=1e-3)
        if not scene.hemisphere:
            return
        # the dome's layers of the built level: normals and albedo of the fields estimated
        # from its means (not means of full resolution's normals)
        field = kind_estimator.estimate(_halve64(_flat_fielded(scene))[:256, :256])
        normals, albedo = refine_normals(field, scene.domain, seen=scene.H.sum(axis=0) > 0)
        rgb = _tiff(_tile(client, object_id, 9, ext="tif", layer="normals"))
        assert_allclose(rgb.reshape(normals.shape), (normals + 1) / 2, atol=LAYER_ATOL)
        served = _tiff(_tile(client, object_id, 9, ext="tif", layer="albedo"))
        assert_allclose(served.reshape(albedo.shape), albedo, rtol=LAYER_ATOL, atol=LAYER_ATOL)

    @pytest.mark.parametrize("kept", [False, True], ids=["float32", "uint16-frames-kept"])
    def test_a_restart_mid_build_names_no_missing_chunk_and_finishes(
        self, store_settings, scene, estimator, data_dir, kept
    ):
        client = _open(store_settings, scene, estimator)
        upload = _upload_frames(client, scene.raw) if kept else _upload(client, scene)
        assert upload.status_code == 201, upload.text
        object_id = upload.json()["id"]
        _wait_served(client, object_id, 9)
        store = client.app.state.store
        row = store.get_object(object_id)
        # what a crash mid-build leaves: a row naming the upload's levels only, and the
        # level being written half there (its array document and some chunks)
        built = row.metadata["level_arrays"]["9"]
        first = {k: v for k, v in row.metadata["level_arrays"].items() if k != "9"}
        metadata = {**row.metadata, "level_arrays": first}
        checksums = {k: v for k, v in row.checksums.items() if not k.startswith(built + "/")}
        assert len(checksums) < len(row.checksums)
        assert store.update_object(object_id, row.metadata, metadata, checksums)
        group = data_dir / "objects" / row.location
        chunks = [p for p in sorted((group / built).rglob("*")) if p.name != "zarr.json"]
        chunk = next(p for p in chunks if p.is_file())
        chunk.write_bytes(chunk.read_bytes()[:100])  # half written
        client.__exit__(None, None, None)
        restarted = _open(store_settings, scene, estimator)
        try:
            # the first requests after the restart: served, or the documented 503
            _checksummed_files_exist(data_dir, restarted.app.state.store.get_object(object_id))
            tile = _wait_served(restarted, object_id, 9)
            assert tile.status_code == 200
            after = restarted.app.state.store.get_object(object_id)
            _checksummed_files_exist(data_dir, after)
            assert after.metadata["level_arrays"]["9"] != built  # written again, not reused
            for level in range(MAX_LEVEL + 1):
                assert _tile(restarted, object_id, level).status_code == 200
        finally:
            restarted.__exit__(None, None, None)

    def test_delete_while_building_leaves_no_chunks(self, client, scene, data_dir):
        object_id = _upload(client, scene).json()["id"]
        assert client.delete(f"/v1/objects/{object_id}").status_code == 204
        assert _tile(client, object_id, MAX_LEVEL).status_code == 404
        assert list((data_dir / "objects").iterdir()) == []


class TestIntegerFramesKept:
    """uint16 frames without dark or white frames are stored as they came (their float32
    values exactly: `service.images.pipeline.kept_frames`), every level below as float32."""

    def test_an_object_of_kept_frames_serves_what_its_float32_values_serve(
        self, client, scene, data_dir
    ):
        # the float32 object first: its pixel and tiles, then it is deleted
        floats = _upload_frames(client, scene.raw.astype(np.float32))
        assert floats.status_code == 201, floats.text
        float_id, x, y = floats.json()["id"], 123, 201
        float_pixel = client.get(f"/v1/objects/{float_id}/pixels/{x},{y}").json()["v"]
        levels = (MAX_LEVEL, 9, 8, 0)
        float_tiles = {level: _tiff(_wait_served(client, float_id, level)) for level in levels}
        float_png = _tile(client, float_id, MAX_LEVEL, 1, 1).content
        assert client.delete(f"/v1/objects/{float_id}").status_code == 204

        kept = _upload_frames(client, scene.raw)
        assert kept.status_code == 201, kept.text
        kept_id = kept.json()["id"]
        assert kept_id == float_id  # the id hashes the values as float32, not as kept
        assert kept.json()["dtype"] == "float32"
        assert kept.json()["bytes"] < floats.json()["bytes"]
        kept_row = client.app.state.store.get_object(kept_id)
        assert kept_row.metadata["frames_dtype"] == "uint16"
        group = data_dir / "objects" / kept_row.location
        assert '"uint16"' in (group / f"level_{MAX_LEVEL}" / "zarr.json").read_text()
        # the group names its object, hashed while its chunks were written
        attributes = json.loads((group / "zarr.json").read_text())["attributes"]
        assert attributes["brdf_object"] == kept_id
        # the pixel vectors are the samples; tiles of every level, built ones included
        pixel = client.get(f"/v1/objects/{kept_id}/pixels/{x},{y}").json()
        assert pixel["v"] == [scene.raw[:, y, x].astype(float).tolist()] == float_pixel
        for level in levels:
            tile = _tiff(_wait_served(client, kept_id, level))
            assert_allclose(tile, float_tiles[level], rtol=FLOAT32_RTOL, atol=1e-3)
        png = _tile(client, kept_id, MAX_LEVEL, 1, 1).content
        steps = np.abs(
            np.subtract(*(imagecodecs.png_decode(p).astype(int) for p in (png, float_png)))
        )
        assert steps.max() <= 1  # an 8-bit step at most (float32 rounding at the half)
        # the same values as float32 again: the stored object, not a second one
        again = _upload_frames(client, scene.raw.astype(np.float32))
        assert again.status_code == 200 and again.json()["id"] == kept_id, again.text

    def test_dark_frames_normalise_to_float32_as_before(self, client, scene):
        object_id = _upload(client, scene, white=False).json()["id"]
        row = client.app.state.store.get_object(object_id)
        assert "frames_dtype" not in row.metadata and row.metadata["dark"]


class TestDirectLevel:
    @pytest.mark.parametrize("shape", [(520, 600), (513, 257), (1, 300), (4099, 37), (256, 256)])
    def test_one_pass_equals_the_repeated_halving(self, shape):
        rng = np.random.default_rng(7)
        v = rng.random((*shape, 2, 3), dtype=np.float32)
        top = max_level_of(shape[1], shape[0])
        expected = v
        for level in range(top - 1, -1, -1):
            expected = halve(expected)
            assert_allclose(direct_level(v, level), expected, rtol=MEAN_RTOL, atol=1e-6)


def test_the_row_names_each_level_by_its_array(client, scene):
    """Levels stored by the upload keep their plain names; built ones a unique one."""
    object_id = _upload(client, scene).json()["id"]
    _wait_served(client, object_id, 9)
    names = client.app.state.store.get_object(object_id).metadata["level_arrays"]
    assert sorted(map(int, names)) == list(range(MAX_LEVEL + 1))
    assert names[str(MAX_LEVEL)] == f"level_{MAX_LEVEL}" and names["0"] == "level_0"
    assert names["9"].startswith("level_9-")
