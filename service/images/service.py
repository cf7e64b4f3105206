"""The work of the image endpoints: stacks in, BRDF maps, coefficients or relit images out.

Framework-free: the router hands over the uploaded files as `FrameSource` lists and the
parsed options; this module checks every header against the estimator and the limits
before decoding anything, decodes, normalises (dark, flat-field, channel gains), runs
the estimator's per-pixel map in tiles (`service.images.pipeline`) and encodes the answer
(`service.images.results`). It never asks which kind of estimator it holds: the
estimator's `models.estimators.PixelMap` (its BRDF, coefficients, parameters or posterior
maps) and its relighting are asked of it (`models.estimators.BrdfEstimator`).

- `ImageContext` and `load_context(store, cache, rigs, estimator_id)`: the estimator and
  its grid with the rig's system matrix, sensitivity and per-channel sensitivities.
- `Uploads`: the image, dark and white files of one request.
- `estimate_images(...)`, `relight_images(...)`: one request each, returning an
  `EncodedResult` (media type, file name, body chunks).
- `normalised_stack(...)`: the checked, decoded, dark-subtracted and flat-fielded stack
  of one upload in the rig's pixel units, ``(H, W, C, m)`` float32 (what stored objects
  keep).
- `check_targets(targets, settings)`: validated targets against the rig limits.
- `ImageRequestError` (422) and `ImageOutputTooLargeError` (413).

Per-channel sensitivity: a rig definition may carry ``channel_sensitivity``, the relative
sensitivity g_c of each colour channel (the camera's sensitivity in channel c is
s_c = g_c s, with s the ``sensitivity`` H was built with). Without white frames channel c
is divided by g_c before estimation, and a relit image is multiplied by g_c (the camera's
response in that channel); with white frames the sensitivities cancel in the flat-field
ratio.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from brdf_client.wire import ESTIMATE_FORMATS, RELIGHT_FORMATS
from models.domain import Domain, domain_of, is_hemisphere
from models.errors import BRDFModelError, InvalidInputError
from models.estimators import BrdfEstimator, Estimator, PixelMap
from models.grid import AngleGrid
from models.lights import illumination_from_spec
from models.reflectance.geometry import unit_vectors
from models.system import system_matrix, white_response
from service.estimators.service import LoadedEstimator, load_estimator
from service.images import encode, field_outputs
from service.images.decode import (
    FrameSource,
    ImageLimits,
    ImageShapeError,
    ImageTooLargeError,
    StackHeader,
    decode_stack,
    probe_stack,
)
from service.images.pipeline import Normalisation, kept_frames, map_tiles
from service.images.results import (
    FORMAT_MAPS,
    MAP_GIVERS,
    PHYSICAL_BRDF_LIMIT,
    EncodedResult,
    ImageRequestError,
    map_result,
    npy_result,
    physical_range_warning,
    relit_result,
)
from service.rigs.service import Rig, check_illumination_limits, load_rig
from service.settings import DEFAULT_TILE_PIXELS, Settings
from service.storage.base import Store
from service.storage.cache import ValueCache

__all__ = [
    "ANGLE_TOLERANCE_DEG",
    "PHYSICAL_BRDF_LIMIT",
    "EncodedResult",
    "ImageContext",
    "ImageOutputTooLargeError",
    "ImageRequestError",
    "NormalisedStack",
    "Uploads",
    "check_targets",
    "estimate_images",
    "load_context",
    "normalised_stack",
    "physical_range_warning",
    "relight_images",
]

ANGLE_TOLERANCE_DEG = 1e-6


class ImageOutputTooLargeError(ImageTooLargeError):
    """An output larger than the configured limit (413)."""


@dataclass(frozen=True, init=False)
class ImageContext:
    """What an image request needs of an estimator and its rig.

    ``ImageContext(estimator_id, estimator, H=..., sensitivity=..., channel_sensitivity=...)``;
    a bare linear map may stand for its estimator: ``ImageContext(estimator_id, W, b,
    angles_deg, H)`` is the context of the linear estimator ``W v + b`` on that grid.

    Attributes
    ----------
    estimator_id : str
        The estimator's id.
    estimator : models.estimators.BrdfEstimator
        The estimator (any kind): its maps, layers and relighting are asked of it.
    H : (m, n) ndarray
        The rig's system matrix ``s L``.
    sensitivity : float
        The camera sensitivity s H was built with.
    channel_sensitivity : tuple of float or None
        The rig's relative per-channel sensitivities g_c = s_c / s, if it gives them.
    domain : models.domain.Domain
        The rig's incidence domain (`models.domain.domain_of`): the angle grid of an
        in-plane rig (default: the estimator's grid), the directions of a hemisphere rig.
    camera : (3,) tuple of float
        The unit direction towards the camera (hemisphere rigs; +z by default).
    """

    estimator_id: str
    estimator: BrdfEstimator
    H: np.ndarray
    sensitivity: float
    channel_sensitivity: tuple[float, ...] | None
    domain: Domain
    camera: tuple[float, float, float]

    def __init__(
        self,
        estimator_id: str,
        estimator: BrdfEstimator | np.ndarray,
        b: np.ndarray | None = None,
        angles_deg: np.ndarray | None = None,
        H: np.ndarray | None = None,
        sensitivity: float = 1.0,
        channel_sensitivity: tuple[float, ...] | None = None,
        *,
        domain: Domain | None = None,
        camera: tuple[float, float, float] = (0.0, 0.0, 1.0),
    ) -> None:
        if isinstance(estimator, np.ndarray):  # a bare linear map W, with b and the grid
            W = np.asarray(estimator, dtype=np.float64)
            n = W.shape[0]
            offset = np.zeros(n) if b is None else b
            estimator = Estimator(
                W, offset, angles_deg, "pseudo_inverse", None, {}, np.zeros((n, n))
            )
        if H is None:
            raise ImageRequestError("an image context needs the rig's system matrix H")
        set_ = object.__setattr__
        set_(self, "estimator_id", estimator_id)
        set_(self, "estimator", estimator)
        set_(self, "H", np.asarray(H, dtype=np.float64))
        set_(self, "sensitivity", float(sensitivity))
        set_(self, "channel_sensitivity", channel_sensitivity)
        if domain is None:
            domain = AngleGrid.from_list([float(a) for a in estimator.angles_deg])
        set_(self, "domain", domain)
        set_(self, "camera", tuple(float(c) for c in camera))

    @property
    def m(self) -> int:
        """Number of illuminations."""
        return int(self.H.shape[0])

    @property
    def W(self) -> np.ndarray:  # noqa: N802 (the patent's symbol)
        """The matrix of the estimator the context was made of (``ImageContext(id, W, ...)``)."""
        return np.asarray(self.estimator.W)

    @property
    def angles_deg(self) -> np.ndarray:
        """The grid angles (n,) of the BRDF's components."""
        return np.asarray(self.estimator.angles_deg, dtype=np.float64)

    @property
    def grid(self) -> Domain:
        """The domain (`domain`; the angle grid of an in-plane rig)."""
        return self.domain

    @property
    def hemisphere(self) -> bool:
        """Whether the rig lights the object from the hemisphere (a `DirectionSet`)."""
        return is_hemisphere(self.domain)

    def channel_gain(self, channels: int) -> np.ndarray | None:
        """The relative sensitivities ``g_c`` for ``channels`` channels (None: all 1).

        Raises
        ------
        ImageRequestError
            The rig gives per-channel sensitivities for another number of channels.
        """
        if self.channel_sensitivity is None:
            return None
        if len(self.channel_sensitivity) != channels:
            raise ImageRequestError(
                f"the rig gives {len(self.channel_sensitivity)} channel sensitivities but "
                f"the images have {channels} channel(s); expected images with "
                f"{len(self.channel_sensitivity)} channels"
            )
        return np.asarray(self.channel_sensitivity, dtype=np.float64)


def load_context(
    store: Store,
    cache: ValueCache[LoadedEstimator],
    rigs: ValueCache[Rig],
    estimator_id: str,
) -> ImageContext:
    """Load an estimator and its rig (each through its cache).

    Parameters
    ----------
    store : service.storage.base.Store
        The store.
    cache : service.storage.cache.ValueCache of LoadedEstimator
        The application's cache of loaded estimators.
    rigs : service.storage.cache.ValueCache of Rig
        The application's cache of rig values.
    estimator_id : str
        The estimator.

    Returns
    -------
    ImageContext

    Raises
    ------
    EstimatorNotFound, RigNotFound
        If the estimator (or its rig) is not stored.
    """
    loaded = load_estimator(store, cache, estimator_id)
    rig = load_rig(store, rigs, loaded.rig_id)
    camera = (rig.definition.get("camera") or {}).get("direction", (0.0, 0.0, 1.0))
    return ImageContext(
        estimator_id,
        loaded.estimator,
        H=rig.H,
        sensitivity=rig.sensitivity,
        channel_sensitivity=rig.channel_sensitivity,
        domain=domain_of(rig.definition),
        camera=tuple(np.asarray(unit_vectors(camera, "camera direction"), float).ravel()),
    )


@dataclass(frozen=True)
class Uploads:
    """The files of one request.

    Attributes
    ----------
    images : list of FrameSource
        The m frames in illumination order (several files, or one multi-page file).
    dark : list of FrameSource
        Dark frame(s): none, one frame, or m frames.
    white : list of FrameSource
        White-target frames: none or m frames.
    """

    images: Sequence[FrameSource]
    dark: Sequence[FrameSource] = ()
    white: Sequence[FrameSource] = ()


@dataclass(frozen=True)
class _Prepared:
    stack: np.ndarray
    normalisation: Normalisation
    header: StackHeader


def check_targets(targets: Sequence[Any], settings: Settings) -> list[dict[str, Any]]:
    """Check validated targets (`service.rigs.schemas.Illumination`) against the limits.

    Parameters
    ----------
    targets : sequence
        The illuminations of ``RelightOptions.targets`` (validated by pydantic).
    settings : Settings
        ``max_sources`` and ``max_angles``, as for a rig's illuminations.

    Returns
    -------
    list of dict
        The targets in their canonical JSON form.

    Raises
    ------
    PayloadTooLarge
        A target over ``max_sources`` or ``max_angles``.
    """
    check_illumination_limits(targets, settings, "target")
    return [target.model_dump(mode="json", exclude_none=True) for target in targets]


def _select(context: ImageContext, angles_deg: Sequence[float] | None) -> np.ndarray:
    """Indices of the requested grid angles (all when None)."""
    grid = context.angles_deg
    if angles_deg is None:
        return np.arange(grid.size)
    indices = []
    for angle in angles_deg:
        hits = np.flatnonzero(np.abs(grid - angle) <= ANGLE_TOLERANCE_DEG)
        if hits.size == 0:
            raise ImageRequestError(
                f"angle {angle} deg is not on the estimator's grid of {grid.size} angles "
                f"from {grid[0]:g} to {grid[-1]:g} deg; expected angles among "
                f"{_short_list(grid)}"
            )
        indices.append(int(hits[0]))
    return np.asarray(indices)


def _short_list(values: np.ndarray, limit: int = 12) -> str:
    text = ", ".join(f"{v:g}" for v in values[:limit])
    return f"[{text}{', ...' if values.size > limit else ''}]"


def _prepare(
    context: ImageContext,
    uploads: Uploads,
    limits: ImageLimits,
    *,
    output_values: Callable[[StackHeader], int],
    max_output_values: int,
    suggestion: str,
    white_reflectance: float,
) -> _Prepared:
    """Check every header, then decode the stacks and build their normalisation."""
    m = context.m
    frame_limits = dataclasses.replace(limits, max_frames=max(m, 1))
    header = _probe_frames(uploads.images, frame_limits, "images", m)
    if header.frames != m:
        raise ImageShapeError(
            f"{header.frames} image frame(s) were uploaded but the estimator's rig has m = {m} "
            f"illuminations; expected {m} images in illumination order"
        )
    dark_header = _probe_calibration(uploads.dark, header, frame_limits, "dark", (1, m))
    white_header = _probe_calibration(uploads.white, header, frame_limits, "white", (m,))
    try:
        target_response = white_response(context.H, white_reflectance, domain=context.domain)
    except BRDFModelError:
        raise ImageRequestError(
            f"white_reflectance {white_reflectance} is not a positive number; expected the "
            "white target's luminance factor (1 for a perfect diffuser)"
        ) from None
    values = output_values(header)
    if values > max_output_values:
        raise ImageOutputTooLargeError(
            f"the output would hold {values} values ({header.height} x {header.width} pixels x "
            f"{header.channels} channel(s) x outputs), over the limit of {max_output_values} "
            f"values per request; {suggestion}",
            max_output_values,
            "max_output_values",
        )
    # Memory: the decoded stacks stay while the float32 output is written (tiles are small).
    needed = sum(h.nbytes for h in (header, dark_header, white_header) if h) + 4 * values
    if needed > limits.max_request_bytes:
        raise ImageTooLargeError(
            f"the request needs about {needed} bytes of memory ({header.nbytes} for the "
            f"decoded images, {4 * values} for the output), over the budget of "
            f"{limits.max_request_bytes} bytes per request; {suggestion}",
            limits.max_request_bytes,
            "max_request_bytes",
        )
    gain = context.channel_gain(header.channels)
    stack = decode_stack(uploads.images, header)
    dark = decode_stack(uploads.dark, dark_header) if dark_header else None
    white = decode_stack(uploads.white, white_header) if white_header else None
    normalisation = Normalisation(
        white_response=target_response,
        dark=dark,
        white=white,
        channel_gain=gain,
    )
    return _Prepared(stack, normalisation, header)


def _probe_frames(
    sources: Sequence[FrameSource], limits: ImageLimits, role: str, m: int
) -> StackHeader:
    """`probe_stack` with more than m frames reported as a wrong count (422), not a size."""
    try:
        return probe_stack(sources, limits, role=role)
    except ImageTooLargeError as exc:
        if exc.limit_name != "max_frames":
            raise
        raise ImageShapeError(
            f"more than {m} {role} frames were uploaded but the estimator's rig has m = {m} "
            f"illuminations; expected {m} {role} frames in illumination order"
        ) from None


def _probe_calibration(
    sources: Sequence[FrameSource],
    images: StackHeader,
    limits: ImageLimits,
    role: str,
    counts: tuple[int, ...],
) -> StackHeader | None:
    if not sources:
        return None
    header = _probe_frames(sources, limits, role, limits.max_frames)
    if header.files[0].frame_shape != images.files[0].frame_shape or (
        header.channel_axis != images.channel_axis
    ):
        raise ImageShapeError(
            f"{role} frames are {header.height} x {header.width} x {header.channels} but the "
            f"images are {images.height} x {images.width} x {images.channels}; expected {role} "
            "frames of the images' shape"
        )
    if header.frames not in counts:
        expected = " or ".join(str(c) for c in counts)
        raise ImageShapeError(
            f"{header.frames} {role} frame(s) were uploaded; expected {expected} "
            f"(one per illumination{' or one for all' if 1 in counts else ''})"
        )
    return header


def _maps_view(array: np.ndarray, channel_axis: bool, leading: bool) -> np.ndarray:
    """Drop the channel axis of grey results (``(H, W, 1, k)`` -> ``(H, W, k)``)."""
    if channel_axis:
        return array
    return array[..., 0] if leading else array[:, :, 0, :]


def _image_map(
    context: ImageContext, output_format: str, selection: np.ndarray
) -> tuple[PixelMap, str]:
    """The estimator's map an output format answers, and how to ask for less of it."""
    if output_format not in ESTIMATE_FORMATS:
        raise ImageRequestError(
            f"format {output_format!r} is not offered; expected one of {list(ESTIMATE_FORMATS)}"
        )
    estimator = context.estimator
    name = FORMAT_MAPS[output_format]
    if name not in estimator.maps:
        offered = [f for f, n in FORMAT_MAPS.items() if n in estimator.maps]
        raise ImageRequestError(
            f"format={output_format} needs {MAP_GIVERS.get(name, name)}; "
            f"{context.estimator_id} uses method {estimator.method}, which "
            f"{estimator.describe}: ask for {', '.join(offered)}"
        )
    if name == "brdf":
        suggestion = "ask for fewer angles with angles_deg" + (
            ", or for format=coefficients (the m-channel stack from which any angle is "
            "one dot product per pixel)"
            if "coefficients" in estimator.maps
            else ""
        )
        return estimator.pixel_map("brdf", selection), suggestion
    rows = selection if name == "coefficients" else None
    return estimator.pixel_map(name, rows), "split the images into smaller crops"


def estimate_images(
    context: ImageContext,
    uploads: Uploads,
    *,
    output_format: str = "npy",
    angles_deg: Sequence[float] | None = None,
    white_reflectance: float = 1.0,
    limits: ImageLimits | None = None,
    max_output_values: int = 512_000_000,
    tile_pixels: int = DEFAULT_TILE_PIXELS,
    output: str | None = None,
) -> EncodedResult:
    """Estimate the BRDF of every pixel of an image stack (or another map of the estimator).

    Parameters
    ----------
    context : ImageContext
        The estimator and its rig.
    uploads : Uploads
        Images (m frames), optional dark (1 or m) and white (m) frames.
    output_format : str
        A key of `brdf_client.wire.ESTIMATE_FORMATS`. ``npy``: ``(H, W, [C,] k)``
        float32; ``tiff``: one float32 page per angle with the angle in its description;
        ``npz``: ``brdf`` and ``angles_deg``; ``coefficients`` (linear estimators): npz
        of the normalised stack ``v`` ``(H, W, [C,] m)`` with ``W``, ``b``, ``H`` and
        ``angles_deg`` (BRDF at any angle: ``W v + b``); ``parameters`` (model-fit
        estimators): npz of the fitted parameter maps ``(H, W, [C])`` by name,
        ``residual``, ``converged`` and ``family``; ``class``, ``class_npy``,
        ``weights``, ``uncertainty`` (wiener_mixture estimators): the posterior's. The
        estimator says which it gives (`models.estimators.BrdfEstimator.maps`).
    angles_deg : sequence of float, optional
        Subset of grid angles (all when omitted).
    white_reflectance : float
        Luminance factor of the white target.
    limits : ImageLimits, optional
        Header limits (defaults of `ImageLimits`).
    max_output_values : int
        Most output values.
    tile_pixels : int
        Pixels per tile.
    output : {"normals", "albedo", "kd", "ks", "gloss"}, optional
        Hemisphere rigs: a map of the fields instead (`service.images.field_outputs`),
        as float32 ``.npy`` (``format=npy``).

    Returns
    -------
    EncodedResult
    """
    if output is not None:
        return _field_output(
            context,
            uploads,
            output,
            output_format,
            limits or ImageLimits(),
            white_reflectance=white_reflectance,
            max_output_values=max_output_values,
            tile_pixels=tile_pixels,
        )
    selection = _select(context, angles_deg)
    pixel_map, suggestion = _image_map(context, output_format, selection)
    prepared = _prepare(
        context,
        uploads,
        limits or ImageLimits(),
        output_values=lambda h: h.height * h.width * h.channels * pixel_map.k,
        max_output_values=max_output_values,
        suggestion=suggestion,
        white_reflectance=white_reflectance,
    )
    channel_axis = prepared.header.channel_axis
    white_frames = prepared.normalisation.white is not None
    maps = map_tiles(
        prepared.stack,
        prepared.normalisation,
        pixel_map.columns,
        pixel_map.k,
        tile_pixels=tile_pixels,
        located=lambda window: pixel_map.at(window).columns,
    )
    del prepared
    return map_result(
        output_format,
        _maps_view(maps, channel_axis, leading=False),
        pixel_map,
        estimator_id=context.estimator_id,
        angles_deg=context.angles_deg[selection],
        H=context.H,
        white_frames=white_frames,
    )


def _field_output(
    context: ImageContext,
    uploads: Uploads,
    output: str,
    output_format: str,
    limits: ImageLimits,
    *,
    white_reflectance: float,
    max_output_values: int,
    tile_pixels: int,
) -> EncodedResult:
    """``?output=`` of estimate/images: normals, albedo or a Ward map of the fields."""
    field_outputs.check_output(output, output_format, context.hemisphere, context.estimator_id)
    per_pixel = field_outputs.values_per_pixel(output)
    prepared = _prepare(
        context,
        uploads,
        limits,
        output_values=lambda h: h.height * h.width * h.channels * per_pixel,
        max_output_values=max_output_values,
        suggestion="split the images into smaller crops",
        white_reflectance=white_reflectance,
    )
    maps = field_outputs.field_map_tiles(
        context,
        prepared.stack,
        prepared.normalisation,
        output,
        channel_axis=prepared.header.channel_axis,
        tile_pixels=tile_pixels,
    )
    return npy_result(f"{output}-{context.estimator_id[:12]}.npy", maps, {})


def _relight_targets(context: ImageContext, targets: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """The system-matrix rows ``s l_new^t`` (T, n) of the targets on the rig's domain."""
    illuminations = []
    for index, spec in enumerate(targets):
        try:
            illuminations.append(illumination_from_spec(spec))
        except InvalidInputError as exc:
            raise type(exc)(f"target {index}: {exc}") from None
    return system_matrix(illuminations, context.domain, context.sensitivity)


def relight_images(
    context: ImageContext,
    uploads: Uploads,
    targets: Sequence[Mapping[str, Any]],
    *,
    output_format: str = "png",
    scale: float | str = "auto",
    white_reflectance: float = 1.0,
    limits: ImageLimits | None = None,
    max_output_values: int = 512_000_000,
    tile_pixels: int = DEFAULT_TILE_PIXELS,
) -> EncodedResult:
    """Render an image stack under new illuminations: ``s l_new^t rho_hat`` per pixel.

    The estimator's relighting (`models.estimators.BrdfEstimator.relighting`): for a
    linear estimator one dot product with the pixel vector, ``(h_new W) v + h_new b``.

    Parameters
    ----------
    context : ImageContext
        The estimator and its rig.
    uploads : Uploads
        Images, optional dark and white frames.
    targets : sequence of mapping
        Illuminations in the rig's JSON forms (`models.lights.illumination_from_spec`).
    output_format : {"png", "tiff", "npy"}
        ``png``: 16-bit PNG of ``scale`` times the value (a zip of one PNG per target
        when there are several); ``tiff``: one float32 page per target; ``npy``:
        ``(T, H, W, [C])`` float32.
    scale : float or "auto"
        PNG exposure: a factor applied before quantising to 16 bits, or ``auto``: each
        target's `encode.highlight_reference` maps to 65535 (a perfect diffuser's relit
        value when nothing is lit).
    white_reflectance, limits, max_output_values, tile_pixels
        As in `estimate_images`.

    Returns
    -------
    EncodedResult

    Raises
    ------
    models.errors.BRDFModelError
        A target that is not a valid illumination or has rays off the grid.
    """
    if output_format not in RELIGHT_FORMATS:
        raise ImageRequestError(
            f"format {output_format!r} is not offered; expected one of {list(RELIGHT_FORMATS)}"
        )
    if scale != "auto" and not (
        isinstance(scale, int | float) and math.isfinite(scale) and scale > 0
    ):
        raise ImageRequestError(f"scale {scale!r} is neither 'auto' nor a positive number")
    h_new = _relight_targets(context, targets)  # (T, n)
    T = h_new.shape[0]
    prepared = _prepare(
        context,
        uploads,
        limits or ImageLimits(),
        output_values=lambda h: h.height * h.width * h.channels * T,
        max_output_values=max_output_values,
        suggestion="send fewer targets per request",
        white_reflectance=white_reflectance,
    )
    channel_axis = prepared.header.channel_axis
    gain = prepared.normalisation.channel_gain
    peak_gain = 1.0 if gain is None else float(np.max(np.abs(gain)))
    relighting = context.estimator.relighting(h_new, headroom=max(peak_gain, 1.0))
    images = map_tiles(
        prepared.stack,
        prepared.normalisation,
        relighting.columns,
        T,
        layout="first",
        out_gain=gain,
        tile_pixels=tile_pixels,
        located=lambda window: relighting.at(window).columns,
    )
    del prepared
    images = _maps_view(images, channel_axis, leading=True)

    def factor(t: int) -> float:
        if scale != "auto":
            return float(scale)
        reference = encode.highlight_reference(images[t])
        if reference is None:  # nothing lit: a perfect diffuser under the target
            reference = float(white_response(h_new, domain=context.domain)[t]) * (
                1.0 if gain is None else float(np.max(gain))
            )
        return 65535.0 / reference if reference > 0 else 1.0

    return relit_result(
        output_format, images, targets, estimator_id=context.estimator_id, factor=factor
    )


@dataclass(frozen=True)
class NormalisedStack:
    """The normalised pixel vectors of one upload.

    Attributes
    ----------
    v : (H, W, C, m) float32 (or integer frames' dtype) ndarray
        Pixel vectors in the rig's units (dark-subtracted, flat-fielded or divided by the
        channel gains), one per pixel and channel.
    channel_axis : bool
        Whether the images had a channel axis (RGB) rather than being grey (C = 1).
    dark : bool
        Whether dark frames were subtracted.
    white : bool
        Whether white frames flat-fielded the stack.
    channel_gain : (C,) ndarray or None
        The rig's relative channel sensitivities for these channels (None: all 1).
    """

    v: np.ndarray
    channel_axis: bool
    dark: bool
    white: bool
    channel_gain: np.ndarray | None


def normalised_stack(
    context: ImageContext,
    uploads: Uploads,
    *,
    white_reflectance: float = 1.0,
    limits: ImageLimits | None = None,
    max_output_values: int = 512_000_000,
    tile_pixels: int = DEFAULT_TILE_PIXELS,
    keep_frames: bool = False,
) -> NormalisedStack:
    """Check, decode and normalise an upload exactly as `estimate_images` does.

    A linear estimator's map is applied to every tile under the overflow rule of
    `estimate_images` (`models.estimators.LinearOperator`'s): a stack that estimation
    refuses (422) is refused here too.

    Parameters
    ----------
    context : ImageContext
        The estimator and its rig.
    uploads : Uploads
        Images (m frames), optional dark (1 or m) and white (m) frames.
    white_reflectance, limits, max_output_values, tile_pixels
        As in `estimate_images` (the output is the m-channel stack).
    keep_frames : bool
        Integer frames that normalising leaves as they are come back in their own
        dtype, with the same values (`service.images.pipeline.kept_frames`).

    Returns
    -------
    NormalisedStack
        ``v`` float32, or the frames' integer dtype with ``keep_frames``.
    """

    # the stack is estimated later as estimate/images estimates it: refuse here what the
    # estimator's map would refuse there (results beyond the float32 range, 422); a map
    # that is no one product per pixel has no such bound and is not run here
    brdf = context.estimator.pixel_map("brdf")
    check = brdf.columns if brdf.linear else None
    k = brdf.k
    scratch = np.empty(0, dtype=np.float32)

    def copy(v: np.ndarray, out: np.ndarray) -> None:
        nonlocal scratch
        if check is not None:
            if scratch.size < k * v.shape[1]:
                scratch = np.empty(k * v.shape[1], dtype=np.float32)
            check(v, scratch[: k * v.shape[1]].reshape(k, v.shape[1]))
        out[...] = v

    prepared = _prepare(
        context,
        uploads,
        limits or ImageLimits(),
        output_values=lambda h: h.height * h.width * h.channels * context.m,
        max_output_values=max_output_values,
        suggestion="split the images into smaller crops",
        white_reflectance=white_reflectance,
    )
    normalisation = prepared.normalisation
    v = kept_frames(prepared.stack, normalisation, brdf.affine) if keep_frames else None
    if v is None:
        v = map_tiles(prepared.stack, normalisation, copy, context.m, tile_pixels=tile_pixels)
    return NormalisedStack(
        v=v,
        channel_axis=prepared.header.channel_axis,
        dark=normalisation.dark is not None,
        white=normalisation.white is not None,
        channel_gain=normalisation.channel_gain,
    )
