"""OpenLIME BRDF layer exports: kd, ks, normals and gloss maps of an object, as PNGs.

OpenLIME's ``LayerBRDF`` shades isotropic Ward from four maps (``channels`` kd, ks,
normals, gloss) with its ``alphaLimits``; `models.field_maps.ward_fit` fits Ward and the
normal to each pixel's reflectance field and `models.reflectance.hemisphere.ward_to_rti`
maps the fit to OpenLIME's conventions (kd = rho_d, ks = rho_s, gloss linear in
alpha^(1/4) between the limits). This module only encodes:

- ``kd.png`` (RGB: rho_d of the channel-mean field, times each channel's share of the
  field's energy), ``ks.png`` and ``gloss.png`` (grey), ``normals.png`` ((n + 1) / 2 in
  RGB), all 8-bit, linear values clipped to [0, 1];
- ``info.json``: ``width``, ``height``, ``channels`` (file names, as LayerBRDF takes
  them), ``colorspaces`` (``linear`` for kd and ks), ``alphaLimits``, and the fraction of
  pixels whose kd or ks was clipped.

Offers `openlime_brdf_zip(fields, domain, ...)` and `fields_of(loaded, definition)`.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from typing import Any

import imagecodecs
import numpy as np

from models.directions import DirectionSet
from models.domain import domain_of, is_hemisphere
from models.field_maps import ward_fit
from models.reflectance.hemisphere import OPENLIME_ALPHA_LIMITS, ward_to_rti
from service.budget import check_time
from service.errors import Conflict
from service.objects.service import LoadedObject

__all__ = ["fields_of", "openlime_brdf_zip"]

#: Pixels fitted at once (the Levenberg-Marquardt fit's temporaries stay one block's).
_BLOCK = 4096


def _png(values: np.ndarray) -> bytes:
    codes = np.rint(np.clip(np.nan_to_num(values), 0.0, 1.0) * 255.0).astype(np.uint8)
    return bytes(imagecodecs.png_encode(np.ascontiguousarray(codes), level=6))


def openlime_brdf_zip(
    fields: np.ndarray,
    domain: DirectionSet,
    *,
    camera: Any = (0.0, 0.0, 1.0),
    alpha_limits: tuple[float, float] = OPENLIME_ALPHA_LIMITS,
    extra: Mapping[str, Any] | None = None,
) -> bytes:
    """The zip of OpenLIME's BRDF channels for fields (H, W, C, n) on a domain."""
    height, width, channels, n = fields.shape
    mean = fields.mean(axis=2).reshape(-1, n)
    fitted: dict[str, list[np.ndarray]] = {k: [] for k in ("normals", "rho_d", "rho_s", "alpha")}
    for start in range(0, mean.shape[0], _BLOCK):
        check_time()
        fit = ward_fit(mean[start : start + _BLOCK], domain, camera)
        for key, chunks in fitted.items():
            chunks.append(fit[key])
    fit = {key: np.concatenate(chunks) for key, chunks in fitted.items()}
    kd, ks, gloss = ward_to_rti(fit["rho_d"], fit["rho_s"], fit["alpha"], alpha_limits)
    energy = fields.reshape(-1, channels, n).sum(axis=-1)  # (P, C)
    share = energy / np.maximum(energy.mean(axis=1, keepdims=True), 1e-300)
    kd_rgb = kd[:, None] * (share if channels == 3 else np.ones((1, 3)))
    normals = (fit["normals"] + 1.0) / 2.0
    info = {
        "width": width,
        "height": height,
        "channels": {
            "kd": "kd.png",
            "ks": "ks.png",
            "normals": "normals.png",
            "gloss": "gloss.png",
        },
        "colorspaces": {"kd": "linear", "ks": "linear"},
        "alphaLimits": list(alpha_limits),
        "normals": "(n + 1) / 2 in RGB, n in the frame x right, y up the image, z out",
        "clipped": {
            "kd": float(np.mean(np.any(kd_rgb > 1.0, axis=1))),
            "ks": float(np.mean(ks > 1.0)),
        },
        **(extra or {}),
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        archive.writestr("info.json", json.dumps(info, indent=1))
        archive.writestr("kd.png", _png(kd_rgb.reshape(height, width, 3)))
        archive.writestr("ks.png", _png(ks.reshape(height, width)))
        archive.writestr("normals.png", _png(normals.reshape(height, width, 3)))
        archive.writestr("gloss.png", _png(gloss.reshape(height, width)))
    return buffer.getvalue()


def fields_of(loaded: LoadedObject, definition: Mapping[str, Any]) -> tuple[np.ndarray, Any]:
    """The reflectance fields (H, W, C, n) of an object on a hemisphere rig, and its domain.

    Raises
    ------
    Conflict
        The rig is in-plane (no fields over the hemisphere), or the estimator not linear.
    """
    domain = domain_of(definition)
    if not is_hemisphere(domain):
        raise Conflict(
            "OpenLIME's BRDF layer needs reflectance fields over the hemisphere; this "
            "object's rig is in-plane (a hemisphere rig has directions)"
        )
    field = loaded.context.estimator.pixel_map("brdf")
    if not field.linear:
        raise Conflict("the BRDF export needs a linear estimator (fields W v + b)")
    v = np.asarray(loaded.levels[loaded.max_level][...], dtype=np.float32)  # (H, W, C, m)
    fields = field.rows(v.reshape(-1, v.shape[-1])).reshape(*v.shape[:-1], field.k)
    return fields, domain
