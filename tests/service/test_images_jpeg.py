"""JPEG frames in image stacks (issue 18: most RTI captures are 8-bit JPEG).

Real JPEG files written by imagecodecs (libjpeg-turbo) from the synthetic object of
tests/service/test_images_api.py, uploaded through HTTP: a JPEG stack is used as decoded,
so its estimate is the estimate of the decoded samples sent as ``.npy``; a damaged or
unsupported JPEG is a problem+json naming the file.

The tests of ``kind_client`` run on the in-plane object and on its hemisphere twin
(`make_object(hemisphere=True)`): the dome's JPEG stack answers the reflectance fields
and, with ``output=normals``, the normals of those fields (`models.field_refine`). The
damaged-file tests are the decoder's, the same for both kinds of rig.
"""

from __future__ import annotations

import io

import imagecodecs
import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.estimators import train
from models.field_refine import refine_normals
from models.noise import RelativeNoise
from models.reflectance import WARD, sample_brdfs
from service.images.decode import FrameSource, read_header, sniff_format
from tests.service._images_synthetic import (
    GRID,
    NOISE_RELATIVE,
    TRAINING,
    VIEW_DEG,
    make_object,
    npy_bytes,
    train_estimator,
)
from tests.service.conftest import assert_problem
from tests.service.test_images_api import FLOAT32_ATOL, FLOAT32_RTOL, _app, _estimate


@pytest.fixture(scope="module")
def scene():
    return make_object()


@pytest.fixture
def client(tmp_path, scene):
    samples = sample_brdfs(WARD, GRID, VIEW_DEG, TRAINING)
    wiener = train("wiener", scene.H, samples, RelativeNoise(NOISE_RELATIVE), GRID.degrees)
    client = _app(tmp_path, scene, wiener)
    yield client
    client.__exit__(None, None, None)


@pytest.fixture(scope="module")
def kind_scene(request):
    """The in-plane object, then its hemisphere twin (parametrised by the conftest)."""
    if request.param == "plane":
        return request.getfixturevalue("scene")
    return make_object(hemisphere=True)


@pytest.fixture(scope="module")
def kind_estimator(kind_scene):
    """The Wiener estimator of ``kind_scene`` (the dome's: Ward fields facing +z)."""
    return train_estimator(kind_scene)


@pytest.fixture
def kind_client(tmp_path, kind_scene, kind_estimator):
    client = _app(tmp_path, kind_scene, kind_estimator)
    yield client
    client.__exit__(None, None, None)


def _eight_bit(scene) -> np.ndarray:
    """The object's frames (m, H, W) scaled to 8 bits, as a camera's JPEG would hold."""
    raw = np.asarray(scene.raw, dtype=np.float64)
    return np.clip(np.rint(raw * (255.0 / raw.max())), 0, 255).astype(np.uint8)


def _jpegs(frames: np.ndarray) -> list[bytes]:
    return [bytes(imagecodecs.jpeg8_encode(frame, level=90)) for frame in frames]


class TestJpegStacks:
    def test_a_jpeg_stack_is_estimated_as_decoded(self, kind_client, kind_scene, kind_estimator):
        client, scene = kind_client, kind_scene
        frames = _eight_bit(scene)
        jpegs = _jpegs(frames)
        decoded = np.stack([imagecodecs.jpeg8_decode(data) for data in jpegs])
        assert not np.array_equal(decoded, frames)  # lossy: the decoded samples count
        files = [
            ("images", (f"IMG_{i + 1:04d}.jpg", data, "image/jpeg")) for i, data in enumerate(jpegs)
        ]
        answer = _estimate(client, files)
        assert answer.status_code == 200, answer.text
        as_npy = _estimate(
            client, [("images", ("stack.npy", npy_bytes(decoded), "application/x-npy"))]
        )
        assert as_npy.status_code == 200, as_npy.text
        got = np.load(io.BytesIO(answer.content))
        expected = np.load(io.BytesIO(as_npy.content))
        assert got.shape == expected.shape == (*frames.shape[1:], scene.H.shape[1])
        scale = float(np.abs(expected).max())
        assert_allclose(got, expected, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL * scale)
        # and both are the estimator's own estimate of the decoded samples (the field
        # on the dome's directions, the BRDF on the grid)
        in_process = kind_estimator.estimate(np.moveaxis(decoded, 0, -1).astype(np.float64))
        assert_allclose(got, in_process, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL * scale)

    def test_a_jpeg_dome_stack_gives_the_normals_of_its_fields(
        self, kind_client, kind_scene, kind_estimator
    ):
        jpegs = _jpegs(_eight_bit(kind_scene))
        files = [("images", (f"IMG_{i}.jpg", data, "image/jpeg")) for i, data in enumerate(jpegs)]
        answer = _estimate(kind_client, files, output="normals")
        if not kind_scene.hemisphere:  # normals are the hemisphere's output
            assert_problem(answer, 422, "hemisphere rig")
            return
        assert answer.status_code == 200, answer.text
        normals = np.load(io.BytesIO(answer.content))
        decoded = np.stack([imagecodecs.jpeg8_decode(data) for data in jpegs])
        field = kind_estimator.estimate(np.moveaxis(decoded, 0, -1).astype(np.float64))
        # the moment's normals refined by Lambertian least squares (`refine_normals`) on
        # the directions the rig's lights reach
        seen = kind_scene.H.sum(axis=0) > 0
        expected, _ = refine_normals(field, kind_scene.domain, seen=seen)
        assert normals.shape == expected.shape == (*decoded.shape[1:], 3)
        assert normals.dtype == np.float32
        cosine = np.clip(np.sum(normals * expected, axis=-1), -1.0, 1.0)
        assert np.degrees(np.arccos(cosine)).max() < 0.05  # float32 against float64

    def test_rgb_jpeg_frames_keep_their_channels(self, kind_client, kind_scene):
        client, scene = kind_client, kind_scene
        grey = _eight_bit(scene)
        rgb = np.stack([grey, grey // 2, grey // 4], axis=-1)
        files = [
            ("images", (f"rgb_{i}.jpeg", data, "image/jpeg")) for i, data in enumerate(_jpegs(rgb))
        ]
        answer = _estimate(client, files)
        assert answer.status_code == 200, answer.text
        maps = np.load(io.BytesIO(answer.content))
        assert maps.shape == (*grey.shape[1:], 3, scene.H.shape[1])

    def test_a_truncated_jpeg_is_a_400_naming_the_file(self, client, scene):
        jpegs = _jpegs(_eight_bit(scene))
        jpegs[2] = jpegs[2][:40]  # the frame header is cut off
        files = [("images", (f"IMG_{i}.jpg", data, "image/jpeg")) for i, data in enumerate(jpegs)]
        assert_problem(_estimate(client, files), 400, "IMG_2.jpg")

    def test_a_damaged_jpeg_body_is_a_400(self, client, scene):
        jpegs = _jpegs(_eight_bit(scene))
        damaged = bytearray(jpegs[0])
        del damaged[len(damaged) // 2 :]  # header intact, scan data cut in the middle
        jpegs[0] = bytes(damaged) + b"\xff\xd9"
        files = [("images", (f"IMG_{i}.jpg", data, "image/jpeg")) for i, data in enumerate(jpegs)]
        response = _estimate(client, files)
        # libjpeg-turbo fills a truncated scan with grey and warns, or refuses it: either the
        # decoded frame is estimated (200) or the file is named (400); never a 500
        assert response.status_code in (200, 400), response.text


class TestJpegHeader:
    def test_the_header_gives_the_frame_without_decoding(self):
        data = bytes(imagecodecs.jpeg8_encode(np.zeros((5, 7, 3), np.uint8), level=90))
        assert sniff_format(data[:16]) == "jpeg"
        header = read_header(FrameSource("f.jpg", io.BytesIO(data)))
        assert (header.height, header.width, header.channels, header.dtype) == (
            5,
            7,
            3,
            np.dtype(np.uint8),
        )
        assert header.channel_axis

    @pytest.mark.parametrize(
        "data",
        [b"\xff\xd8\xff", b"\xff\xd8\xff\xe0\x00\x01", b"\xff\xd8\xff\xda\x00\x02\x00"],
        ids=["no segment", "length below 2", "scan before frame"],
    )
    def test_a_header_without_a_frame_is_corrupt(self, data):
        from service.images.decode import CorruptImageError

        with pytest.raises(CorruptImageError, match="JPEG header"):
            read_header(FrameSource("bad.jpg", io.BytesIO(data)))
