"""HTTP tests of an upload that hashes its pixels once (real files, real store).

Full resolution's chunks are hashed before anything is written
(`service.storage.chunks.chunk_digests`, BLAKE3): they are the row's checksums and give
the object's id (`service.objects.service.object_id_of`), so an upload of a stored
object answers 200 without writing a chunk, and the chunks written are the bytes that
were hashed (what Zarr reads back, edge chunks padded as Zarr pads them).
"""

from __future__ import annotations

import hashlib
import io
import os
import threading
import time

import numpy as np
import zarr
from numpy.testing import assert_allclose

from service.storage.chunks import BLAKE3_PREFIX, ChunkStore, digest_of
from tests.service._images_synthetic import ESTIMATOR_ID, object_fixtures
from tests.service._images_synthetic import open_object_client as _open
from tests.service._images_synthetic import upload_object as _upload

#: 600 x 520: full resolution is 3 x 3 chunks, the last row and column partial.
HEIGHT, WIDTH = 520, 600
MAX_LEVEL = 10
#: Polls of the level built behind (a bound, not a timing).
POLLS = 600

scene, estimator, client = object_fixtures(HEIGHT, WIDTH)


def _upload_frames(client, frames):
    """The frames (m, H, W) as one .npy body, no dark or white frames."""
    out = io.BytesIO()
    np.save(out, frames)
    return client.post(
        "/v1/objects",
        content=out.getvalue(),
        params={"estimator_id": ESTIMATOR_ID},
        headers={"content-type": "application/x-npy"},
    )


def _files(data_dir):
    root = data_dir / "objects"
    return {
        str(path.relative_to(root)): path.stat().st_mtime_ns
        for path in root.rglob("*")
        if path.is_file()
    }


class _CountedWrites:
    """Counts the group writes of the app's real `ChunkStore` (each still runs)."""

    def __init__(self, monkeypatch):
        self.calls = 0
        write = ChunkStore.write

        def counted(store, *args, **kwargs):
            self.calls += 1
            return write(store, *args, **kwargs)

        monkeypatch.setattr(ChunkStore, "write", counted)


class TestHashedOnce:
    def test_rows_of_before_with_sha256_checksums_are_still_verified(self, client, scene, data_dir):
        object_id = _upload_frames(client, scene.raw).json()["id"]
        for _ in range(POLLS):  # the pyramid built behind: the row changes no more
            if client.get(f"/v1/objects/{object_id}/tiles/9/0/0.png").status_code == 200:
                break
            time.sleep(0.2)
        store = client.app.state.store
        row = store.get_object(object_id)
        assert all(value.startswith(BLAKE3_PREFIX) for value in row.checksums.values())
        group = data_dir / "objects" / row.location
        sha256 = {k: hashlib.sha256((group / k).read_bytes()).hexdigest() for k in row.checksums}
        assert store.update_object(object_id, row.metadata, row.metadata, sha256)
        client.app.state.objects.invalidate(object_id)
        tile = f"/v1/objects/{object_id}/tiles/{MAX_LEVEL}"
        assert client.get(f"{tile}/0/0.png").status_code == 200
        chunk = group / f"level_{MAX_LEVEL}" / "c" / "1" / "0" / "0" / "0"
        data = bytearray(chunk.read_bytes())
        data[7] ^= 0xFF
        chunk.write_bytes(bytes(data))
        damaged = client.get(f"{tile}/0/1.png")
        assert damaged.status_code == 500 and "SHA-256" in damaged.text, damaged.text
        assert client.get(f"{tile}/1/0.png").status_code == 200

    def test_a_re_upload_answers_200_without_writing_a_chunk(
        self, client, scene, data_dir, monkeypatch
    ):
        first = _upload_frames(client, scene.raw)
        assert first.status_code == 201, first.text
        files = _files(data_dir)
        writes = _CountedWrites(monkeypatch)
        again = _upload_frames(client, scene.raw)
        assert again.status_code == 200, again.text
        assert again.json()["id"] == first.json()["id"]
        assert writes.calls == 0  # known to be stored before any group was begun
        assert {k: v for k, v in _files(data_dir).items() if k in files} == files
        # the multipart upload (dark and white frames: float32) likewise
        stored = _upload(client, scene)
        assert stored.status_code == 201, stored.text
        assert writes.calls == 1
        assert _upload(client, scene).json()["id"] == stored.json()["id"]
        assert writes.calls == 1

    def test_the_rows_checksums_are_the_files_and_zarr_reads_the_stack_back(
        self, client, scene, data_dir
    ):
        for response in (_upload_frames(client, scene.raw), _upload(client, scene)):
            assert response.status_code == 201, response.text
            row = client.app.state.store.get_object(response.json()["id"])
            group = data_dir / "objects" / row.location
            assert row.location.startswith(row.id)  # the id is known before the group
            for key, digest in row.checksums.items():
                assert digest_of((group / key).read_bytes()) == digest, key
            full = zarr.open_group(str(group), mode="r")[f"level_{MAX_LEVEL}"][...]
            assert full.shape == (HEIGHT, WIDTH, 1, scene.raw.shape[0])
            if "frames_dtype" in row.metadata:  # the frames as they came
                assert full.dtype == np.uint16
                assert np.array_equal(full[..., 0, :], np.moveaxis(scene.raw, 0, -1))
            else:  # dark-subtracted and flat-fielded: what the pixel endpoint reads
                x, y = WIDTH - 1, HEIGHT - 1  # in the last, partial chunk
                pixel = client.get(f"/v1/objects/{row.id}/pixels/{x},{y}").json()["v"]
                assert_allclose(full[y, x], pixel, rtol=1e-6)

    def test_values_off_the_integers_are_another_object(self, client, scene):
        integral = _upload_frames(client, scene.raw.astype(np.float32))
        offset = _upload_frames(client, scene.raw.astype(np.float32) + np.float32(0.5))
        assert (integral.status_code, offset.status_code) == (201, 201), offset.text
        assert integral.json()["id"] != offset.json()["id"]
        row = client.app.state.store.get_object(offset.json()["id"])
        assert row.metadata["dtype"] == "float32" and "frames_dtype" not in row.metadata


def test_a_crash_mid_write_is_swept_after_its_grace_and_the_upload_stores_again(
    store_settings, scene, estimator, data_dir, monkeypatch
):
    client = _open(store_settings, scene, estimator)
    putter = ChunkStore._putter
    written, lock = [], threading.Lock()

    def crashing(store, location):
        put = putter(store, location)

        def once_some_are_written(key, data):
            with lock:  # chunks are written on threads
                if len(written) == 4:
                    raise RuntimeError("power cut")
                written.append(key)
            put(key, data)

        return once_some_are_written

    # a process that dies mid-write removes nothing: its group stays, no row names it
    monkeypatch.setattr(ChunkStore, "_putter", crashing)
    monkeypatch.setattr(ChunkStore, "delete", lambda store, location: False)
    crashed = _upload_frames(client, scene.raw)
    assert crashed.status_code == 500
    assert client.get("/v1/objects").json()["total"] == 0
    (orphan,) = os.listdir(data_dir / "objects")
    assert len(written) == 4
    client.__exit__(None, None, None)
    monkeypatch.undo()
    stale = time.time() - 7200
    os.utime(data_dir / "objects" / orphan / "zarr.json", (stale, stale))
    restarted = _open(store_settings, scene, estimator)
    try:
        assert not (data_dir / "objects" / orphan).exists()  # swept at the start
        again = _upload_frames(restarted, scene.raw)
        assert again.status_code == 201, again.text  # not mistaken for a stored one
        tile = restarted.get(f"/v1/objects/{again.json()['id']}/tiles/{MAX_LEVEL}/2/2.png")
        assert tile.status_code == 200
    finally:
        restarted.__exit__(None, None, None)
