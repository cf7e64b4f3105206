"""Deep-zoom tiling of RTI export planes: OpenLIME's ``deepzoom`` layout.

OpenLIME's ``LayoutTiles`` of type ``deepzoom`` reads ``plane_j.dzi`` (its ``TileSize``,
``Overlap``, ``Format`` and ``Size``) and fetches tile ``(col, row)`` of level ``l`` at
``plane_j_files/l/col_row.<format>``. Its levels start at the *root tile*: with
``n = ceil(log2(max(W, H) / TileSize)) + 1`` levels, level ``n - 1`` is full resolution
and level ``l`` has ``ceil(W / 2^(n - 1 - l))`` x ``ceil(H / 2^(n - 1 - l))`` pixels, level 0
one tile (the numbering of libvips' ``dzsave --depth onetile``; a standard Deep Zoom
pyramid down to one pixel is OpenLIME's ``deepzoom1px``). Tiles do not overlap here.

Each level is the 2 x 2 mean of the one above (an odd last row or column repeated, as the
objects' own pyramid, `service.objects.pyramid.halve`): decoding is linear in the plane
values, so a coarser level decodes to the mean of the finer one's decoded values.

Offers `level_count`, `level_size`, `dzi_document`, and `walk_tiles(width, height, tile,
full_tile, emit)`: every tile's plane values, level by level from a callback that computes
full-resolution tiles, holding one tile per level in memory at a time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from service.objects.pyramid import halve

__all__ = ["DZI_NAMESPACE", "dzi_document", "level_count", "level_size", "walk_tiles"]

DZI_NAMESPACE = "http://schemas.microsoft.com/deepzoom/2008"


def level_count(width: int, height: int, tile: int) -> int:
    """OpenLIME's level count: the root level is one tile (at least one level)."""
    return max(1, math.ceil(math.log2(max(width, height) / tile)) + 1)


def level_size(width: int, height: int, tile: int, level: int) -> tuple[int, int]:
    """``(w, h)`` in pixels of a level (0: the root tile)."""
    factor = 2 ** (level_count(width, height, tile) - 1 - level)
    return -(-width // factor), -(-height // factor)


def dzi_document(width: int, height: int, tile: int, image_format: str) -> str:
    """The ``.dzi`` XML of a plane image."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<Image xmlns="{DZI_NAMESPACE}" Format="{image_format}" Overlap="0" '
        f'TileSize="{tile}">\n'
        f'  <Size Width="{width}" Height="{height}"/>\n'
        "</Image>\n"
    )


def walk_tiles(
    width: int,
    height: int,
    tile: int,
    full_tile: Callable[[int, int, int, int], np.ndarray],
    emit: Callable[[int, int, int, np.ndarray], None],
) -> None:
    """Call ``emit(level, col, row, values (h, w, k))`` for every tile of every level.

    ``full_tile(x0, y0, x1, y1)`` gives the plane values of a full-resolution region.
    Coarser tiles are the 2 x 2 means of their four children's, each child halved on its
    own (children start at even offsets, so no 2 x 2 block straddles two): one halved
    child per level is held at a time. ``tile`` must be even.
    """
    if tile % 2:
        raise ValueError(f"the tile size must be even, got {tile}")
    top = level_count(width, height, tile) - 1

    def visit(level: int, col: int, row: int) -> np.ndarray:
        if level == top:
            x0, y0 = col * tile, row * tile
            values = full_tile(x0, y0, min(x0 + tile, width), min(y0 + tile, height))
        else:
            child_w, child_h = level_size(width, height, tile, level + 1)
            rows = []
            for r in (2 * row, 2 * row + 1):
                if r * tile >= child_h:
                    break
                cols = [
                    halve(visit(level + 1, c, r))
                    for c in (2 * col, 2 * col + 1)
                    if c * tile < child_w
                ]
                rows.append(np.concatenate(cols, axis=1))
            values = np.concatenate(rows, axis=0)
        emit(level, col, row, values)
        return values

    visit(0, 0, 0)
