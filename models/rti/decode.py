"""Decoding RTI coefficient planes: the display value of every pixel under a light.

The formula of each format (relight's writer, RTIViewer's files, OpenLIME's shaders): the
value under a light direction l is ``sum_j b_j(l) c_j`` per colour channel, with b the
format's light basis (`models.rti.bases`):

- ``rgb`` planes (PTM, HSH): coefficients ``c_j`` per channel, planes ``3 j + k``;
- ``lrgb`` (PTM): an RGB colour times a luminance ``sum_j b_j(l) c_j``;
- ``bilinear`` (relight's ``mrgb`` over OpenLIME's bilinear light nodes): a mean plus PCA
  planes, each weighted by the basis interpolated at l between the nodes.

Offers `decode_planes` (used by the readers of imported files and by their tests).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array
from models.errors import InvalidInputError, ShapeError
from models.rti.bases import bilinear_weights, hsh_basis, legacy_hsh_basis, ptm_basis

__all__ = ["decode_planes"]


def _basis(kind: str, colorspace: str, terms: int, directions: NDArray[np.float64]) -> Any:
    if kind == "ptm":
        return ptm_basis(directions)
    if kind in ("hsh", "legacy-hsh"):
        order = 2 if terms == 4 else 3
        basis = hsh_basis if kind == "hsh" else legacy_hsh_basis
        return basis(directions, order)
    raise InvalidInputError(f"RTI type {kind!r} has no light basis here; expected ptm or hsh")


def decode_planes(
    kind: str,
    colorspace: str,
    planes: ArrayLike,
    directions: ArrayLike,
    extra: Mapping[str, Any] | None = None,
) -> NDArray[np.float64]:
    """Display values (T, H, W, 3) of coefficient planes under light directions (T, 3).

    Parameters
    ----------
    kind : {"ptm", "hsh", "legacy-hsh", "bilinear"}
        The format's basis.
    colorspace : {"rgb", "lrgb", "mrgb"}
        How the planes hold the channels (see the module docstring).
    planes : (H, W, k) array_like
        The coefficients (after the format's scale and bias).
    directions : (T, 3) or (3,) array_like
        Unit light directions.
    extra : mapping, optional
        For ``bilinear``: ``basis`` (k + 1, R^2, 3) and ``resolution`` R.

    Returns
    -------
    (T, H, W, 3) ndarray
        Unclipped display values.

    Examples
    --------
    >>> planes = np.zeros((1, 1, 18)); planes[..., :3] = 0.5  # PTM: the constant term
    >>> decode_planes("ptm", "rgb", planes, [0.0, 0.0, 1.0]).ravel().tolist()
    [0.5, 0.5, 0.5]
    """
    d = np.atleast_2d(finite_array(directions, "light directions"))
    c = finite_array(planes, "planes")
    if c.ndim != 3 or d.shape[-1] != 3:
        raise ShapeError(
            f"planes must be (H, W, k) and directions (T, 3), got {c.shape} and {d.shape}"
        )
    if kind == "bilinear":
        if not extra or "basis" not in extra or "resolution" not in extra:
            raise InvalidInputError("a bilinear RTI needs its basis and resolution")
        w = np.einsum("tn,pnk->tpk", bilinear_weights(d, extra["resolution"]), extra["basis"])
        return w[:, None, None, 0] + np.einsum("hwp,tpk->thwk", c, w[:, 1:])
    if colorspace == "lrgb":
        b = _basis(kind, colorspace, c.shape[-1] - 3, d)
        luminance = np.einsum("hwj,tj->thw", c[..., 3:], b)
        return luminance[..., None] * c[None, ..., :3]
    if colorspace != "rgb" or c.shape[-1] % 3:
        raise InvalidInputError(
            f"colour space {colorspace!r} with {c.shape[-1]} planes: expected rgb (3 per "
            "term) or lrgb"
        )
    terms = c.shape[-1] // 3
    b = _basis(kind, colorspace, terms, d)
    coefficients = c.reshape(*c.shape[:2], terms, 3)
    return np.einsum("hwjk,tj->thwk", coefficients, b)
