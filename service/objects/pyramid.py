"""The deep-zoom pyramid of an object: level sizes and the levels of a stack.

Level ``max_level`` is full resolution, ceil(log2(max(W, H))); each level below is the
2 x 2 mean of the one above (an odd last row or column repeated, as Deep Zoom sizes
them), down to 1 x 1. Every level is stored in chunks of ``TILE_SIZE`` x ``TILE_SIZE``
pixels holding all channels and illuminations.

- `level_name(level)`, `max_level_of(W, H)`, `level_shape(W, H, level)`.
- `halve(v)`, `pyramid_levels(v, dtype)`: the levels of a stack ``(h, w, C, m)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from service.objects.schemas import TILE_SIZE

__all__ = ["halve", "level_name", "level_shape", "max_level_of", "pyramid_levels"]


def level_name(level: int) -> str:
    return f"level_{level}"


def max_level_of(width: int, height: int) -> int:
    """Deep-zoom level of full resolution: ceil(log2(max(W, H)))."""
    return max(0, math.ceil(math.log2(max(width, height))))


def level_shape(width: int, height: int, level: int) -> tuple[int, int]:
    """``(w, h)`` of a level: ceil(W / 2^(max_level - level)) and the same for H."""
    factor = 2 ** (max_level_of(width, height) - level)
    return -(-width // factor), -(-height // factor)


def halve(v: np.ndarray) -> np.ndarray:
    """2 x 2 mean of (h, w, C, m), an odd last row or column repeated (Deep Zoom sizes)."""
    h, w = v.shape[:2]
    if h % 2:
        v = np.concatenate([v, v[-1:]], axis=0)
    if w % 2:
        v = np.concatenate([v, v[:, -1:]], axis=1)
    out = v[0::2, 0::2].astype(np.float32)
    out += v[1::2, 0::2]
    out += v[0::2, 1::2]
    out += v[1::2, 1::2]
    out *= 0.25
    return out


def pyramid_levels(v: np.ndarray, dtype: np.dtype[Any]) -> Iterator[tuple[str, np.ndarray, tuple]]:
    """Every level from full resolution down to 1 x 1, in tiles (chunks of all C, m)."""
    height, width, channels, m = v.shape
    level = max_level_of(width, height)
    current = v
    while True:
        yield (
            level_name(level),
            current.astype(dtype, copy=False),
            (TILE_SIZE, TILE_SIZE, channels, m),
        )
        if level == 0:
            return
        current = halve(current)
        level -= 1
