"""Fuzzing the image decoders on their own: mutated TIFF, PNG and .npy files (issue 8).

Hypothesis takes small valid files (TIFF: grey, RGB, float, multi-page, deflate, tiled,
BigTIFF; PNG: 8/16-bit grey and RGB; .npy: every accepted dtype, Fortran order) and
mutates their bytes: flips, overwrites with interesting words (0, all ones, small
offsets that point back into the file), truncations, deletions and duplicated slices.
Every mutated file must end, through `probe_stack` and `decode_stack`, in an array of the
announced shape or in an `ImageError` (the service's 400/413/415/422), nothing else;
within Hypothesis' deadline per file, and within `MEMORY_BOUND_BYTES` of Python-tracked
allocations (NumPy's arrays included), since the limits are checked before decoding.
"""

from __future__ import annotations

import io
import tracemalloc

import imagecodecs
import numpy as np
import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.images.decode import (
    FrameSource,
    ImageError,
    ImageLimits,
    decode_stack,
    probe_stack,
)

#: Small limits, so that a mutated header announcing a huge image is refused up front.
LIMITS = ImageLimits(
    max_frame_pixels=1 << 20, max_stack_bytes=16 << 20, max_frames=16, max_pages=64
)
#: Peak of traced allocations while one mutated file is probed and decoded.
MEMORY_BOUND_BYTES = 64 << 20
#: Per-file time bound (Hypothesis fails an example that takes longer).
DEADLINE_MS = 5000
EXAMPLES = 150


def _tiff(data: np.ndarray, **options) -> bytes:
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, data, **options)
    return buffer.getvalue()


def _npy(data: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, data, allow_pickle=False)
    return buffer.getvalue()


_RNG = np.random.default_rng(8)
_GREY16 = _RNG.integers(0, 65535, (3, 8, 6), dtype=np.uint16)
_RGB8 = _RNG.integers(0, 255, (5, 7, 3), dtype=np.uint8)

TIFF_SEEDS = [
    _tiff(_GREY16, photometric="minisblack"),
    _tiff(_GREY16[0], photometric="minisblack", metadata=None),
    _tiff(_RGB8, photometric="rgb"),
    _tiff(_GREY16.astype(np.float32) / 65535, photometric="minisblack"),
    _tiff(_GREY16, photometric="minisblack", compression="zlib"),
    _tiff(np.zeros((2, 32, 32), np.uint16), photometric="minisblack", tile=(16, 16)),
    _tiff(_GREY16, photometric="minisblack", bigtiff=True),
]
PNG_SEEDS = [
    imagecodecs.png_encode(_GREY16[0]),
    imagecodecs.png_encode(_RGB8),
    imagecodecs.png_encode(np.ascontiguousarray(_RGB8[..., 0])),
    imagecodecs.png_encode(_GREY16[:, :, :3].transpose(1, 2, 0).copy()),
]
NPY_SEEDS = [
    _npy(_GREY16),
    _npy(_RGB8[None]),
    _npy(_GREY16[0].astype(np.float64)),
    _npy(np.asfortranarray(_GREY16.astype(np.float32))),
    _npy(_GREY16.astype(">u2")),
]

_WORDS = [b"\x00" * 4, b"\xff" * 4, b"\x08\x00\x00\x00", b"\x00\x00\x00\x08", b"\x10\x00"]


@st.composite
def mutated(draw: st.DrawFn, seeds: list[bytes]) -> bytes:
    data = bytearray(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "word", "truncate", "delete", "duplicate"]))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "word":
            data[at : at + 4] = draw(st.sampled_from(_WORDS))
        elif kind == "truncate":
            del data[at:]
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 16))]
        else:
            size = draw(st.integers(1, 64))
            data[at:at] = data[at : at + size]
    return bytes(data)


def _decode(data: bytes) -> None:
    """Probe and decode one file: an array of the announced shape or an ImageError."""
    tracemalloc.start()
    try:
        sources = [FrameSource("fuzzed", io.BytesIO(data))]
        try:
            header = probe_stack(sources, LIMITS)
            stack = decode_stack(sources, header)
        except ImageError:
            return
        assert stack.shape == header.shape
        assert stack.dtype == header.dtype
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert peak < MEMORY_BOUND_BYTES, peak


_SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=DEADLINE_MS,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.mark.parametrize("seed", range(len(TIFF_SEEDS)))
def test_tiff_seeds_decode(seed: int) -> None:
    sources = [FrameSource("seed", io.BytesIO(TIFF_SEEDS[seed]))]
    stack = decode_stack(sources, probe_stack(sources, LIMITS))
    assert stack.size > 0


@_SETTINGS
@given(mutated(TIFF_SEEDS))
def test_mutated_tiff(data: bytes) -> None:
    _decode(data)


@_SETTINGS
@given(mutated(PNG_SEEDS))
def test_mutated_png(data: bytes) -> None:
    _decode(data)


@_SETTINGS
@given(mutated(NPY_SEEDS))
def test_mutated_npy(data: bytes) -> None:
    _decode(data)
