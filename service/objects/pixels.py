"""One pixel of an object: its BRDF (or field) with what the estimator says about it.

- `pixel(loaded, x, y)`: the answer of ``GET /v1/objects/{id}/pixels/{x},{y}``.

The estimate is the estimator's at the pixel's place in the image
(`models.estimators.estimation_at`): an estimator that varies across the image (near
lights) answers the pixel's own estimate, as its tiles and estimate/images do.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from models.estimators import estimation_at
from service.errors import NotFound
from service.images import field_outputs
from service.objects.pyramid import level_window
from service.objects.schemas import PixelOut

if TYPE_CHECKING:
    from service.objects.service import LoadedObject

__all__ = ["pixel"]

#: The extra outputs of `models.estimators.BrdfEstimator.estimation` a pixel answers.
_PIXEL_INCLUDES = frozenset({"weights", "error_std"})


def pixel(loaded: LoadedObject, x: int, y: int) -> PixelOut:
    """The BRDF at column ``x``, row ``y`` (full resolution, from the top left), estimated
    at the pixel's place in the image.

    Raises
    ------
    NotFound
        If the pixel is outside the image.
    """
    if not (0 <= x < loaded.width and 0 <= y < loaded.height):
        raise NotFound(
            f"pixel ({x}, {y}) is outside the object, which is {loaded.width} x "
            f"{loaded.height} pixels (x 0 to {loaded.width - 1}, y 0 to {loaded.height - 1})"
        )
    v = np.asarray(loaded.levels[loaded.max_level][y, x], dtype=np.float64)  # (C, m)
    window = level_window(loaded.width, loaded.height, loaded.max_level, (x, y, x + 1, y + 1),
                          v.shape[0])  # fmt: skip
    context = loaded.context
    estimator = context.estimator
    body: dict[str, Any] = {
        "object_id": loaded.stored.id,
        "x": x,
        "y": y,
        "angles_deg": context.angles_deg.tolist(),
        "v": v.tolist(),
        "error_std": None if loaded.error_std is None else loaded.error_std.tolist(),
    }
    # every extra output the estimator gives (a mixture's posterior, a fit's parameters)
    include = frozenset(estimator.outputs) & _PIXEL_INCLUDES
    result = estimation_at(estimator, v, window, include=include)
    rho = np.asarray(result.brdf, dtype=np.float64)  # (C, n)
    if "error_std" in result:
        body["error_std"] = np.asarray(result["error_std"]).mean(axis=0).tolist()
    if "weights" in result:
        body["extra"] = {
            "weights": np.asarray(result["weights"]).tolist(),
            "labels": list(result["components"]),
        }
    if "parameters" in result:
        body["parameters"] = {k: np.asarray(p).tolist() for k, p in result["parameters"].items()}
        body["residual"] = np.asarray(result["residual"]).tolist()
        body["converged"] = np.asarray(result["converged"]).tolist()
    if context.hemisphere:  # the field over the rig's directions, and its normal, albedo
        normals, albedo = field_outputs.normals_albedo_of(
            context, v[None].astype(np.float32), window
        )
        body |= {"field": np.nan_to_num(rho.mean(axis=0)).tolist(), "normals": normals[0].tolist(),
                 "albedo": albedo[0].tolist()}  # fmt: skip
    body["brdf"] = np.nan_to_num(rho.mean(axis=0)).tolist()
    if rho.shape[0] > 1:
        body["brdf_channels"] = np.nan_to_num(rho).tolist()
    return PixelOut(**body)
