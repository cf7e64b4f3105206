"""The deep-zoom pyramid of an object: level sizes and the levels of a stack.

Level ``max_level`` is full resolution, ceil(log2(max(W, H))); each level below is the
2 x 2 mean of the one above (an odd last row or column repeated, as Deep Zoom sizes
them), down to 1 x 1. Every level is stored in chunks of ``TILE_SIZE`` x ``TILE_SIZE``
pixels holding all channels and illuminations.

- `level_name(level)`, `max_level_of(W, H)`, `level_shape(W, H, level)`.
- `level_window(W, H, level, box, channels)`, `sample_window(W, H, level, index, channels)`:
  where pixels of a level lie in the full image (`models.estimators.PixelWindow`), for
  estimators that vary across it (near lights).
- `halve(v)`, `pyramid_levels(v, dtype)`: the levels of a stack ``(h, w, C, m)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from models.estimators import PixelWindow
from service.objects.schemas import TILE_SIZE

__all__ = [
    "coarser_levels",
    "direct_level",
    "halve",
    "level_name",
    "level_shape",
    "level_window",
    "max_level_of",
    "pyramid_levels",
    "sample_window",
]


def level_name(level: int) -> str:
    return f"level_{level}"


def max_level_of(width: int, height: int) -> int:
    """Deep-zoom level of full resolution: ceil(log2(max(W, H)))."""
    return max(0, math.ceil(math.log2(max(width, height))))


def level_shape(width: int, height: int, level: int) -> tuple[int, int]:
    """``(w, h)`` of a level: ceil(W / 2^(max_level - level)) and the same for H."""
    factor = 2 ** (max_level_of(width, height) - level)
    return -(-width // factor), -(-height // factor)


def level_window(
    width: int, height: int, level: int, box: tuple[int, int, int, int], channels: int
) -> PixelWindow:
    """Where the pixels of ``box`` (x0, y0, x1, y1) of a level lie in the full image."""
    x0, y0, x1, y1 = box
    step = 2 ** (max_level_of(width, height) - level)
    return PixelWindow((height, width), y0, x0, y1 - y0, x1 - x0, step, channels)


def sample_window(
    width: int, height: int, level: int, index: np.ndarray, channels: int
) -> PixelWindow:
    """Where the pixels of a level at flat (row-major) indices ``index`` lie in the image."""
    step = 2 ** (max_level_of(width, height) - level)
    rows, cols = np.divmod(np.asarray(index), level_shape(width, height, level)[0])
    centres = np.column_stack(((cols + 0.5) * step - 0.5, (rows + 0.5) * step - 0.5))
    return PixelWindow.scattered((height, width), centres, channels)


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


def _axis_weights(n: int, steps: int) -> np.ndarray:
    """Weight of each of ``n`` samples in the one it reduces to after ``steps`` halvings.

    Sample ``i`` always ends in ``i >> steps``; each halving weighs it 1/2, or 1 when it
    is the repeated last sample of an odd length.
    """
    weights = np.ones(n, dtype=np.float64)
    position = np.arange(n)
    length = n
    for _ in range(steps):
        weights *= np.where((length % 2 == 1) & (position == length - 1), 1.0, 0.5)
        position >>= 1
        length = -(-length // 2)
    return weights


def _reduce_axis(v: np.ndarray, axis: int, steps: int) -> np.ndarray:
    """``steps`` halvings of one axis in one pass: block sums, the ragged last block weighed."""
    n = v.shape[axis]
    block = 1 << steps
    weights = _axis_weights(n, steps)
    shape = list(v.shape)
    shape[axis] = -(-n // block)
    out = np.empty(shape, dtype=np.float32)
    # one sum per block (np.add.reduceat over the first axis of a uint16 stack was
    # measured 25 times slower: it casts element by element)
    source, target = [slice(None)] * v.ndim, [slice(None)] * v.ndim
    for i in range(shape[axis]):
        source[axis], target[axis] = slice(i * block, (i + 1) * block), i
        np.sum(v[tuple(source)], axis=axis, dtype=np.float32, out=out[tuple(target)])
    out *= np.float32(0.5**steps)
    last = (n - 1) >> steps
    if not np.all(weights[last * block :] == 0.5**steps):
        tail = np.take(v, np.arange(last * block, n), axis=axis).astype(np.float32)
        shape = [1] * v.ndim
        shape[axis] = n - last * block
        edge = (tail * weights[last * block :].astype(np.float32).reshape(shape)).sum(axis=axis)
        index = [slice(None)] * v.ndim
        index[axis] = last
        out[tuple(index)] = edge
    return out


def direct_level(v: np.ndarray, level: int) -> np.ndarray:
    """Level ``level`` of the stack ``v`` (h, w, C, m) in one pass, float32.

    The same means as `halve` repeated down to it (equal to float32 rounding: the order
    of the sums differs), without the intermediate levels: what an upload computes
    before the pyramid is built (`coarser_levels`).
    """
    height, width = v.shape[:2]
    steps = max_level_of(width, height) - level
    if steps <= 0:
        return np.asarray(v, dtype=np.float32)
    return _reduce_axis(_reduce_axis(v, 0, steps), 1, steps)


def coarser_levels(
    v: np.ndarray, dtype: np.dtype[Any], known: dict[int, np.ndarray]
) -> Iterator[tuple[int, np.ndarray]]:
    """The levels below full resolution of ``v`` (h, w, C, m) not in ``known``, as ``dtype``.

    Finest first; it stops where every level left is known (an upload stores the
    exposure level and every level below it, `service.objects.building.first_levels`).
    """
    height, width = v.shape[:2]
    current = v
    for level in range(max_level_of(width, height) - 1, -1, -1):
        if all(lower in known for lower in range(level + 1)):
            return
        current = halve(current)
        yield level, current.astype(dtype, copy=False)
