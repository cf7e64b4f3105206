"""Estimates on hemisphere rigs: reflectance fields, normals, albedo and Ward maps.

An estimator trained on a hemisphere rig (issue 18, DESIGN 5) estimates per pixel the
reflectance field f(w) = rho(w; c, n) max(0, n . w) on its rig's directions. The answer
of ``POST /v1/estimators/{id}/estimate`` then holds ``field`` (P, n), ``normals`` (P, 3)
and ``albedo`` (P,) (`models.field_refine.refine_normals`: Lambertian least squares on
the directions the rig's lights reach, the mirror cone left out), with ``?include=kd,ks,gloss``
the isotropic Ward maps (`models.field_maps.ward_maps`) and, for a mixture, its
``weights`` and ``error_std``.

Offers:

- `FIELD_INCLUDES`: what ``?include=`` adds on a hemisphere rig (the Ward maps).
- `estimate_field(estimator_id, estimator, rig, pixels, settings, include, ...)`.

Colour: on a rig whose lights have per-channel intensities (``[r, g, b]``), H holds each
light's mean intensity; pixel values of channel c are divided by each light's gain of
that channel (`models.domain.channel_gains`) before estimating, so ``?channel=c`` must
say which channel the pixel vectors are.
"""

from __future__ import annotations

import numpy as np

from models.estimators import BrdfEstimator
from models.field_maps import ward_maps
from models.field_refine import refine_normals
from service.errors import Unprocessable
from service.estimators.schemas import EstimateOut
from service.estimators.service import INCLUDES, check_answer_size, pixel_count
from service.rigs.service import Rig
from service.settings import Settings

__all__ = ["FIELD_INCLUDES", "estimate_field"]

FIELD_INCLUDES = ("kd", "ks", "gloss")
"""The Ward maps ``?include=`` adds to a hemisphere estimate."""

_MAP_WIDTH = 3 + 1  # normals and albedo, in every hemisphere answer


def _gained(pixels: np.ndarray, rig: Rig, channel: int | None) -> np.ndarray:
    """Pixel values of one colour channel divided by the lights' gains of that channel."""
    gains = rig.channel_gains
    if gains is None:
        if channel is not None:
            raise Unprocessable(
                f"channel applies to rigs whose lights have per-channel intensities; rig "
                f"{rig.id!r} has scalar intensities (give no channel)"
            )
        return pixels
    channels = int(gains.shape[1])
    if channel is None:
        raise Unprocessable(
            f"rig {rig.id!r} has per-channel light intensities ({channels} channels): give "
            f"?channel=c (0 to {channels - 1}), the colour channel of these pixel values, so "
            "each value is divided by its light's gain of that channel"
        )
    if not 0 <= channel < channels:
        raise Unprocessable(f"channel must lie in 0 to {channels - 1}, got {channel}")
    return pixels / gains[:, channel].astype(pixels.dtype)


def estimate_field(
    estimator_id: str,
    estimator: BrdfEstimator,
    rig: Rig,
    pixels: np.ndarray,
    settings: Settings,
    include: frozenset[str] = frozenset(),
    *,
    channel: int | None = None,
    json_answer: bool = False,
    field_only: bool = False,
    saturation: float | None = None,
) -> EstimateOut:
    """Estimate reflectance fields, normals and albedo (and Ward maps) from pixel vectors.

    A model fit (``model_fit``) gives its own fitted normals, albedo (its ``rho_d``) and
    Ward maps (`models.model_fit.hemisphere`) beside the fitted field, its parameters,
    residual and flags; the other kinds' normals and albedo come from their fields.

    Parameters
    ----------
    estimator_id : str
        For the response.
    estimator : models.estimators.BrdfEstimator
        An estimator trained on ``rig`` (a hemisphere rig).
    rig : Rig
        Its rig: the directions (domain), the camera and the lights' channel gains.
    pixels : (P, m) or (m,) ndarray
        float32 or float64 pixel vectors.
    settings : Settings
        The limits.
    include : frozenset of str
        ``kd``, ``ks``, ``gloss`` (`FIELD_INCLUDES`) and, for a mixture, ``weights``,
        ``error_std``.
    channel : int, optional
        The colour channel of the pixel values (rigs with per-channel intensities).
    json_answer : bool
        Whether the answer is JSON (its own, smaller limit).
    field_only : bool
        Whether only the field is answered (``.npy``): no normals, albedo or maps made.
    saturation : float, optional
        model_fit only: flag pixels with a value at or above it.

    Returns
    -------
    EstimateOut
        ``field``, ``normals``, ``albedo`` (and what ``include`` asks for) as ndarrays.

    Raises
    ------
    PayloadTooLarge
        Over ``max_pixels_per_request`` or the result-value limits.
    Unprocessable
        An unknown include, or a channel missing, given or out of range; a saturation
        level for an estimator that is not a model fit.
    """
    maps = include & frozenset(FIELD_INCLUDES)
    extras = include - maps
    if "normals" in estimator.outputs:
        return _fitted_field(estimator_id, estimator, rig, pixels, settings, include,
                             channel=channel, json_answer=json_answer, field_only=field_only,
                             saturation=saturation)  # fmt: skip
    if saturation is not None:
        raise Unprocessable("saturation applies to model_fit estimators")
    unknown = sorted(extras - set(INCLUDES))
    if unknown:
        raise Unprocessable(
            f"include {unknown} is not one of {', '.join((*FIELD_INCLUDES, *INCLUDES))}"
        )
    count = pixel_count(pixels, settings)
    if field_only:
        width = estimator.answer_values(frozenset())
        check_answer_size(count, count * width, f"the field's {rig.n}", settings, json_answer)
        result = estimator.estimation(_gained(pixels, rig, channel))
        return EstimateOut.model_construct(estimator_id=estimator_id, field=result.brdf)
    width = estimator.answer_values(extras) + _MAP_WIDTH + len(maps)
    what = f"{width} values: the field's {rig.n}, normals, albedo" + "".join(
        f", {name}" for name in sorted(include)
    )
    check_answer_size(count, count * width, what, settings, json_answer)
    result = estimator.estimation(_gained(pixels, rig, channel), include=extras)
    field = result.brdf
    seen = np.asarray(rig.H).sum(axis=0) > 0  # the directions the rig's lights reach
    normals, albedo = refine_normals(
        field.reshape(-1, rig.n), rig.domain, seen=seen, camera=rig.camera
    )
    answer: dict[str, np.ndarray] = {
        "normals": normals.reshape((*field.shape[:-1], 3)),
        "albedo": albedo.reshape(field.shape[:-1]),
    }
    if maps:
        ward = ward_maps(field.reshape(-1, rig.n), rig.domain, rig.camera)
        answer.update({name: ward[name].reshape(field.shape[:-1]) for name in sorted(maps)})
    return EstimateOut.model_construct(
        estimator_id=estimator_id, field=field, **answer, **dict(result.extras)
    )


def _fitted_field(
    estimator_id: str,
    estimator: BrdfEstimator,
    rig: Rig,
    pixels: np.ndarray,
    settings: Settings,
    include: frozenset[str],
    *,
    channel: int | None,
    json_answer: bool,
    field_only: bool,
    saturation: float | None,
) -> EstimateOut:
    """`estimate_field` of a model fit: its normals, albedo and maps are its own."""
    unknown = sorted(include - set(FIELD_INCLUDES))
    if unknown:
        raise Unprocessable(
            f"include {unknown} is not one of {', '.join(FIELD_INCLUDES)} (model_fit gives "
            "its parameters, residual, converged, normals and albedo always)"
        )
    count = pixel_count(pixels, settings)
    asked = frozenset() if field_only else include
    width = estimator.answer_values(asked)
    what = f"{width} values: the field's {rig.n}, the fit's parameters, normals, albedo" + "".join(
        f", {name}" for name in sorted(asked)
    )
    check_answer_size(count, count * width, what, settings, json_answer)
    result = estimator.estimation(
        _gained(pixels, rig, channel), include=asked, saturation=saturation
    )
    if field_only:
        return EstimateOut.model_construct(estimator_id=estimator_id, field=result.brdf)
    fields = dict(result.extras)
    if "family" in fields:  # model selection: the chosen family per pixel
        names = fields["family"].tolist()
        fields["family"] = (
            (names or None) if fields["family"].ndim == 0 else [name or None for name in names]
        )
    return EstimateOut.model_construct(estimator_id=estimator_id, field=result.brdf, **fields)
