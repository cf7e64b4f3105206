"""Tests of service.images.decode: real files from tifffile and imagecodecs, header checks."""

from __future__ import annotations

import io
import struct
import tracemalloc
import zlib

import imagecodecs
import numpy as np
import pytest
import tifffile
from numpy.testing import assert_array_equal

from service.images.decode import (
    CorruptImageError,
    FrameSource,
    ImageLimits,
    ImageShapeError,
    ImageTooLargeError,
    UnsupportedImageError,
    decode_stack,
    probe_stack,
    sniff_format,
)

LIMITS = ImageLimits(max_frame_pixels=10_000, max_stack_bytes=1_000_000, max_frames=16)
#: A header-only refusal must not allocate anything near the announced size.
BOMB_ALLOCATION_BYTES = 1 << 20


def _source(data: bytes, label: str = "images[1]") -> FrameSource:
    return FrameSource(label, io.BytesIO(data))


def _tiff(array: np.ndarray, **kwargs) -> bytes:
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, array, **kwargs)
    return buffer.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def _decode(*blobs: bytes, limits: ImageLimits = LIMITS) -> np.ndarray:
    sources = [_source(blob, f"images[{i + 1}]") for i, blob in enumerate(blobs)]
    return decode_stack(sources, probe_stack(sources, limits))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(4)


class TestTiff:
    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
    def test_multi_page_grey_round_trips_exactly(self, rng, dtype):
        info = np.iinfo(dtype) if np.dtype(dtype).kind == "u" else None
        if info is None:
            frames = rng.normal(size=(5, 12, 9)).astype(dtype)
        else:
            frames = rng.integers(0, info.max, size=(5, 12, 9), endpoint=True).astype(dtype)
        stack = _decode(_tiff(frames, photometric="minisblack"))
        assert stack.shape == (5, 12, 9, 1)
        assert stack.dtype == dtype
        assert_array_equal(stack[..., 0], frames)

    def test_rgb_16_bit_contiguous_planar_compressed_and_big_endian(self, rng):
        rgb = rng.integers(0, 65535, size=(12, 9, 3), endpoint=True).astype(np.uint16)
        blobs = [
            _tiff(rgb, photometric="rgb"),
            _tiff(np.moveaxis(rgb, -1, 0), photometric="rgb", planarconfig="separate"),
            _tiff(rgb, photometric="rgb", compression="zlib"),
            _tiff(rgb, photometric="rgb", byteorder=">"),
        ]
        stack = _decode(*blobs)
        assert stack.shape == (4, 12, 9, 3)
        assert stack.dtype == np.uint16
        for frame in stack:
            assert_array_equal(frame, rgb)

    def test_several_single_page_files_concatenate_in_order(self, rng):
        frames = rng.integers(0, 65535, size=(3, 6, 7)).astype(np.uint16)
        stack = _decode(*(_tiff(f) for f in frames))
        assert_array_equal(stack[..., 0], frames)

    def test_signed_integers_are_unsupported(self):
        with pytest.raises(UnsupportedImageError, match="int16"):
            _decode(_tiff(np.zeros((4, 4), np.int16)))

    def test_alpha_is_unsupported(self):
        rgba = np.zeros((4, 4, 4), np.uint8)
        with pytest.raises(UnsupportedImageError, match="4 samples per pixel"):
            _decode(_tiff(rgba, photometric="rgb", extrasamples=["unassalpha"]))

    def test_truncated_file_is_refused_from_the_header(self, rng):
        blob = _tiff(rng.integers(0, 65535, size=(40, 40)).astype(np.uint16))
        with pytest.raises(CorruptImageError, match="truncated"):
            probe_stack([_source(blob[: len(blob) // 2])], LIMITS)

    def test_truncated_multi_page_file_is_not_a_shorter_stack(self, rng):
        blob = _tiff(rng.integers(0, 65535, size=(7, 8, 8)).astype(np.uint16))
        with pytest.raises(CorruptImageError, match="truncated: page 1 links"):
            probe_stack([_source(blob[: len(blob) // 2])], LIMITS)

    def test_damaged_compressed_data_is_corrupt(self, rng):
        frame = rng.integers(0, 65535, size=(40, 40)).astype(np.uint16)
        blob = bytearray(_tiff(frame, compression="zlib"))
        with tifffile.TiffFile(io.BytesIO(bytes(blob))) as tif:
            offset = tif.pages[0].dataoffsets[0]
        blob[offset : offset + 16] = b"\xff" * 16
        sources = [_source(bytes(blob))]
        header = probe_stack(sources, LIMITS)
        with pytest.raises(CorruptImageError, match="cannot be decoded"):
            decode_stack(sources, header)

    def test_pages_of_different_shapes_name_the_page(self):
        buffer = io.BytesIO()
        with tifffile.TiffWriter(buffer) as writer:
            writer.write(np.zeros((4, 4), np.uint16))
            writer.write(np.zeros((4, 5), np.uint16))
        with pytest.raises(ImageShapeError, match="page 2"):
            probe_stack([_source(buffer.getvalue())], LIMITS)

    def test_decompression_bomb_header_is_refused_before_allocation(self):
        bomb = _tiff_bomb(width=200_000, height=200_000)
        tracemalloc.start()
        try:
            with pytest.raises(ImageTooLargeError, match="200000 x 200000"):
                probe_stack([_source(bomb)], LIMITS)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak < BOMB_ALLOCATION_BYTES


def _tiff_bomb(width: int, height: int) -> bytes:
    """A tiny deflate TIFF whose header announces a huge 16-bit grey image."""
    strip = zlib.compress(b"\x00" * 65536)
    entries = [  # tag, type (3 short, 4 long), count, value
        (256, 4, 1, width),
        (257, 4, 1, height),
        (258, 3, 1, 16),
        (259, 3, 1, 8),
        (262, 3, 1, 1),
        (273, 4, 1, 0),  # strip offset, patched below
        (277, 3, 1, 1),
        (278, 4, 1, height),
        (279, 4, 1, len(strip)),
    ]
    ifd_size = 2 + 12 * len(entries) + 4
    data_offset = 8 + ifd_size
    ifd = struct.pack("<H", len(entries))
    for tag, kind, count, value in entries:
        if tag == 273:
            value = data_offset
        packed = struct.pack("<H", value) + b"\0\0" if kind == 3 else struct.pack("<I", value)
        ifd += struct.pack("<HHI", tag, kind, count) + packed
    ifd += struct.pack("<I", 0)
    return b"II*\x00" + struct.pack("<I", 8) + ifd + strip


class TestPng:
    def test_16_bit_rgb_stays_16_bit(self, rng):
        rgb = rng.integers(0, 65535, size=(12, 9, 3), endpoint=True).astype(np.uint16)
        rgb[0, 0] = (65535, 257, 1)  # values that 8 bits cannot hold, odd low bytes
        stack = _decode(imagecodecs.png_encode(rgb))
        assert stack.dtype == np.uint16
        assert_array_equal(stack[0], rgb)

    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    def test_grey_round_trips(self, rng, dtype):
        grey = rng.integers(0, np.iinfo(dtype).max, size=(7, 11)).astype(dtype)
        stack = _decode(imagecodecs.png_encode(grey), imagecodecs.png_encode(grey[::-1].copy()))
        assert stack.shape == (2, 7, 11, 1)
        assert_array_equal(stack[1, ..., 0], grey[::-1])

    @pytest.mark.parametrize(
        ("array", "match"),
        [
            (np.zeros((4, 4, 4), np.uint8), "RGB with alpha"),
            (np.zeros((4, 4, 2), np.uint8), "grey with alpha"),
        ],
    )
    def test_alpha_is_unsupported(self, array, match):
        with pytest.raises(UnsupportedImageError, match=match):
            _decode(imagecodecs.png_encode(array))

    def test_truncated_data_is_corrupt(self, rng):
        blob = imagecodecs.png_encode(rng.integers(0, 65535, size=(30, 30)).astype(np.uint16))
        sources = [_source(blob[: len(blob) // 2])]
        header = probe_stack(sources, LIMITS)  # the header alone is intact
        with pytest.raises(CorruptImageError, match="images\\[1\\]"):
            decode_stack(sources, header)

    def test_decompression_bomb_header_is_refused_before_allocation(self):
        blob = bytearray(imagecodecs.png_encode(np.zeros((8, 8), np.uint16)))
        blob[16:24] = struct.pack(">II", 300_000, 300_000)  # IHDR width, height
        tracemalloc.start()
        try:
            with pytest.raises(ImageTooLargeError, match="300000 x 300000"):
                probe_stack([_source(bytes(blob))], LIMITS)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak < BOMB_ALLOCATION_BYTES


class TestNpy:
    @pytest.mark.parametrize(
        "array",
        [
            np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7),
            np.asfortranarray(np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7)),
            np.arange(5 * 6 * 7, dtype=">u2").reshape(5, 6, 7),
            np.linspace(0, 1, 3 * 6 * 7 * 3).reshape(3, 6, 7, 3),
        ],
        ids=["c-order", "fortran-order", "big-endian", "rgb-float64"],
    )
    def test_round_trips(self, array):
        stack = _decode(_npy(array))
        assert stack.shape[:3] == array.shape[:3]
        assert_array_equal(stack.reshape(array.shape), array)

    def test_object_arrays_are_refused(self):
        with pytest.raises(UnsupportedImageError, match="object"):
            probe_stack([_source(_npy(np.array([[None, 1]], dtype=object)))], LIMITS)

    def test_truncated_file_is_refused_from_the_header(self):
        blob = _npy(np.zeros((3, 8, 8), np.uint16))
        with pytest.raises(CorruptImageError, match="truncated"):
            probe_stack([_source(blob[:-10])], LIMITS)

    @pytest.mark.parametrize(
        "blob",
        [
            b"\x93NUMPY",  # magic only
            b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f4'\n",  # unterminated header dict
            b"\x93NUMPY\x01\x00\x10\x00{'descr': 3}   \n",  # not a dtype
            b"\x93NUMPY\x09\x00\x10\x00{}",  # unknown version
        ],
        ids=["magic-only", "unterminated", "bad-dtype", "version-9"],
    )
    def test_malformed_headers_are_corrupt(self, blob):
        with pytest.raises(CorruptImageError, match="header cannot be read"):
            probe_stack([_source(blob)], LIMITS)

    def test_a_negative_extent_is_corrupt(self):
        blob = _npy(np.zeros((3, 8, 8), np.uint16)).replace(b"(3, 8, 8)", b"(-3, 8, 8)")
        with pytest.raises(CorruptImageError, match="non-negative"):
            probe_stack([_source(blob)], LIMITS)

    def test_version_3_is_read(self):
        array = np.arange(3 * 4 * 5, dtype=np.uint16).reshape(3, 4, 5)
        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, array, version=(3, 0))
        assert_array_equal(_decode(buffer.getvalue())[..., 0], array)

    def test_five_dimensions_are_not_a_stack(self):
        with pytest.raises(ImageShapeError, match="\\(m, H, W, C\\)"):
            probe_stack([_source(_npy(np.zeros((1, 2, 2, 2, 2), np.uint8)))], LIMITS)


class TestStackChecks:
    def test_unknown_format_lists_the_accepted_ones(self):
        with pytest.raises(UnsupportedImageError, match="accepted are TIFF") as info:
            probe_stack([_source(b"GIF89a a GIF, not accepted")], LIMITS)
        assert "PNG" in str(info.value)
        assert ".npy" in str(info.value)

    def test_sniff_format(self):
        assert sniff_format(b"II*\x00....") == "tiff"
        assert sniff_format(b"\x89PNG\r\n\x1a\n") == "png"
        assert sniff_format(b"\x93NUMPY\x01\x00") == "npy"

    def test_mismatched_shape_names_the_odd_image(self):
        blobs = [imagecodecs.png_encode(np.zeros((6, 7), np.uint16)) for _ in range(3)]
        blobs[2] = imagecodecs.png_encode(np.zeros((6, 8), np.uint16))
        sources = [
            _source(blob, f"images[{i + 1}] ('obj_{i + 1:02d}.png')")
            for i, blob in enumerate(blobs)
        ]
        with pytest.raises(ImageShapeError, match=r"obj_03\.png"):
            probe_stack(sources, LIMITS)

    def test_mismatched_dtype_names_the_odd_image(self):
        sources = [
            _source(imagecodecs.png_encode(np.zeros((6, 7), np.uint16)), "first"),
            _source(imagecodecs.png_encode(np.zeros((6, 7), np.uint8)), "second"),
        ]
        with pytest.raises(ImageShapeError, match="second has uint8"):
            probe_stack(sources, LIMITS)

    def test_too_many_pixels_per_frame(self):
        with pytest.raises(ImageTooLargeError, match="limit of 10000 pixels"):
            probe_stack([_source(_tiff(np.zeros((101, 100), np.uint8)))], LIMITS)

    def test_stack_bytes_limit(self):
        blob = _npy(np.zeros((16, 100, 100), np.float32))  # 640 kB per file
        with pytest.raises(ImageTooLargeError, match="1000000 bytes"):
            probe_stack([_source(blob), _source(blob)], ImageLimits(10_000, 1_000_000, 64))

    def test_frame_count_limit(self):
        blob = _tiff(np.zeros((3, 4, 4), np.uint8), photometric="minisblack")
        with pytest.raises(ImageTooLargeError, match="limit of 4"):
            probe_stack([_source(blob), _source(blob)], ImageLimits(10_000, 1_000_000, 4))

    def test_no_files(self):
        with pytest.raises(ImageShapeError, match="no images"):
            probe_stack([], LIMITS)
