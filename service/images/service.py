"""The work of the image endpoints: stacks in, BRDF maps, coefficients or relit images out.

Framework-free: the router hands over the uploaded files as `FrameSource` lists and the
parsed options; this module checks every header against the estimator and the limits
before decoding anything, decodes, normalises (dark, flat-field, channel gains), runs
the estimator in tiles (`service.images.pipeline`) and encodes the answer
(`service.images.encode`).

Offers:

- `ImageContext` and `load_context(store, cache, rigs, estimator_id)`: the estimator (W and b of a
  linear one, or a model fit) and its grid with the rig's system matrix, sensitivity and
  per-channel sensitivities.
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

Model-fit estimators (``kind`` ``"model_fit"``) run their per-pixel fit on each tile:
BRDF maps, parameter maps (``format=parameters``) and relighting work with them;
``coefficients`` is for linear estimators only (a fit is not one product per pixel).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from brdf_client.wire import (
    ESTIMATE_FORMATS,
    NPY_MEDIA_TYPE,
    NPZ_MEDIA_TYPE,
    PNG_MEDIA_TYPE,
    RELIGHT_FORMATS,
    TIFF_MEDIA_TYPE,
    ZIP_MEDIA_TYPE,
)
from models.errors import BRDFModelError, InvalidInputError
from models.estimators import Estimator, MixtureEstimator
from models.grid import AngleGrid
from models.lights import illumination_from_spec
from models.relighting import relight_brdf, relighting_operator
from models.system import system_matrix, white_response
from service.arrays import npy_chunks, npy_length, npz_chunks
from service.errors import Unprocessable
from service.estimators.service import load_estimator
from service.images import encode
from service.images.decode import (
    FrameSource,
    ImageError,
    ImageLimits,
    ImageShapeError,
    ImageTooLargeError,
    StackHeader,
    decode_stack,
    probe_stack,
)
from service.images.pipeline import (
    Normalisation,
    TileFunction,
    checked_product,
    linear_map,
    map_tiles,
)
from service.rigs.service import check_illumination_limits, load_rig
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
_FILE_CHUNK = 1 << 22


class ImageRequestError(ImageError, Unprocessable):
    """An option of an image request that cannot be honoured (422)."""


class ImageOutputTooLargeError(ImageTooLargeError):
    """An output larger than the configured limit (413)."""


@dataclass(frozen=True)
class ImageContext:
    """What an image request needs of an estimator and its rig.

    Attributes
    ----------
    estimator_id : str
        The estimator's id.
    W : (n, m) ndarray or None
        The estimation matrix of a linear estimator (None for a model fit).
    b : (n,) ndarray or None
        Its offset (zeros except ``wiener_affine``; None for a model fit).
    angles_deg : (n,) ndarray
        The grid angles of the BRDF's components.
    H : (m, n) ndarray
        The rig's system matrix ``s L``.
    sensitivity : float
        The camera sensitivity s H was built with.
    channel_sensitivity : tuple of float or None
        The rig's relative per-channel sensitivities g_c = s_c / s, if it gives them.
    model_fit : models.model_fit.ModelFitEstimator or None
        The estimator when it is a model fit (then W and b are None).
    mixture : models.estimators.MixtureEstimator or None
        The estimator when it is a wiener_mixture one (then W and b are None).
    """

    estimator_id: str
    W: np.ndarray | None
    b: np.ndarray | None
    angles_deg: np.ndarray
    H: np.ndarray
    sensitivity: float = 1.0
    channel_sensitivity: tuple[float, ...] | None = None
    model_fit: Any = None
    mixture: MixtureEstimator | None = None

    @property
    def m(self) -> int:
        """Number of illuminations."""
        return int(self.H.shape[0])

    @property
    def linear(self) -> bool:
        """Whether the estimator is linear (W, b) rather than a model fit."""
        return self.model_fit is None and self.mixture is None

    @property
    def grid(self) -> AngleGrid:
        """The angle grid."""
        return AngleGrid.from_list([float(a) for a in self.angles_deg])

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
    store: Store, cache: ValueCache[Any], rigs: ValueCache[Any], estimator_id: str
) -> ImageContext:
    """Load an estimator and its rig (each through its cache).

    Parameters
    ----------
    store : service.storage.base.Store
        The store.
    cache : service.storage.cache.ValueCache
        The application's cache of loaded estimators.
    rigs : service.storage.cache.ValueCache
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
    estimator = loaded.estimator
    common = {
        "estimator_id": estimator_id,
        "angles_deg": np.asarray(estimator.angles_deg, dtype=np.float64),
        "H": rig.H,
        "sensitivity": rig.sensitivity,
        "channel_sensitivity": rig.channel_sensitivity,
    }
    if isinstance(estimator, Estimator):
        return ImageContext(W=np.asarray(estimator.W), b=np.asarray(estimator.b), **common)
    if isinstance(estimator, MixtureEstimator):
        return ImageContext(W=None, b=None, mixture=estimator, **common)
    return ImageContext(W=None, b=None, model_fit=estimator, **common)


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


@dataclass
class EncodedResult:
    """An encoded answer.

    Attributes
    ----------
    media_type : str
        Its content type.
    filename : str
        A file name for Content-Disposition.
    chunks : iterator of bytes
        The body (consumed once; temporary files are removed when it ends).
    headers : dict
        Extra response headers (e.g. ``X-Targets``).
    length : int or None
        The body's length in bytes, when known before streaming.
    """

    media_type: str
    filename: str
    chunks: Iterator[bytes]
    headers: dict[str, str] = field(default_factory=dict)
    length: int | None = None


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
        target_response = white_response(context.H, white_reflectance)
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
) -> EncodedResult:
    """Estimate the BRDF of every pixel of an image stack.

    Parameters
    ----------
    context : ImageContext
        The estimator and its rig.
    uploads : Uploads
        Images (m frames), optional dark (1 or m) and white (m) frames.
    output_format : {"npy", "tiff", "npz", "coefficients", "parameters"}
        ``npy``: ``(H, W, [C,] k)`` float32; ``tiff``: one float32 page per angle with
        the angle in its description; ``npz``: ``brdf`` and ``angles_deg``;
        ``coefficients`` (linear estimators): npz of the normalised stack ``v``
        ``(H, W, [C,] m)`` with ``W``, ``b``, ``H`` and ``angles_deg`` (BRDF at any angle:
        ``W v + b``); ``parameters`` (model-fit estimators): npz of the fitted parameter
        maps ``(H, W, [C])`` by name, ``residual``, ``converged`` and ``family``.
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

    Returns
    -------
    EncodedResult
    """
    if output_format not in ESTIMATE_FORMATS:
        raise ImageRequestError(
            f"format {output_format!r} is not offered; expected one of {list(ESTIMATE_FORMATS)}"
        )
    selection = _select(context, angles_deg)
    coefficients = output_format == "coefficients"
    parameters = output_format == "parameters"
    if coefficients and not context.linear:
        raise ImageRequestError(
            f"format=coefficients needs a linear estimator, but {context.estimator_id} is a "
            "model fit (not one dot product per pixel); ask for npy, tiff, npz or parameters"
        )
    posterior = output_format in _MIXTURE_FORMATS
    if posterior and context.mixture is None:
        raise ImageRequestError(
            f"format={output_format} needs a wiener_mixture estimator (posterior weights of "
            f"its components); {context.estimator_id} is not one: ask for npy, tiff or npz"
        )
    if parameters and context.model_fit is None:
        raise ImageRequestError(
            "format=parameters needs a model_fit estimator (fitted reflectance parameters); "
            f"{context.estimator_id} is linear: ask for npy, tiff, npz or coefficients"
        )
    names = tuple(context.model_fit.parameter_names) if parameters else ()
    # model selection ("auto") adds the chosen family's index per pixel
    families = tuple(getattr(context.model_fit, "families", ())) if parameters else ()
    extra = 2 + (1 if families else 0)
    if posterior:
        k = context.mixture.K if output_format == "weights" else 1
    elif coefficients:
        k = context.m
    else:
        k = len(names) + extra if parameters else selection.size
    prepared = _prepare(
        context,
        uploads,
        limits or ImageLimits(),
        output_values=lambda h: h.height * h.width * h.channels * k,
        max_output_values=max_output_values,
        suggestion=(
            "ask for fewer angles with angles_deg, or for format=coefficients (the m-channel "
            "stack from which any angle is one dot product per pixel)"
            if not coefficients
            else "split the images into smaller crops"
        ),
        white_reflectance=white_reflectance,
    )
    channel_axis = prepared.header.channel_axis
    white_frames = prepared.normalisation.white is not None
    angles = context.angles_deg[selection]
    if coefficients:
        maps = linear_map(
            prepared.stack,
            prepared.normalisation,
            np.eye(context.m),
            np.zeros(context.m),
            tile_pixels=tile_pixels,
        )
    elif context.mixture is not None:
        maps = map_tiles(
            prepared.stack,
            prepared.normalisation,
            _mixture_function(context.mixture, output_format, selection),
            k,
            tile_pixels=tile_pixels,
        )
    elif context.linear:
        maps = linear_map(
            prepared.stack,
            prepared.normalisation,
            context.W[selection].T,
            context.b[selection],
            tile_pixels=tile_pixels,
        )
    else:
        function = (
            _fit_parameters(context, names, families)
            if parameters
            else _fit_brdf(context, selection)
        )
        maps = map_tiles(
            prepared.stack, prepared.normalisation, function, k, tile_pixels=tile_pixels
        )
    del prepared
    maps = _maps_view(maps, channel_axis, leading=False)
    if parameters:
        arrays = {name: maps[..., j] for j, name in enumerate(names)}
        arrays |= {"residual": maps[..., -2], "converged": maps[..., -1] > 0.5}
        arrays["family"] = np.array(str(context.model_fit.family))
        if families:
            arrays["family_index"] = maps[..., len(names)].astype(np.int8)
            arrays["families"] = np.array(families)
        return EncodedResult(
            NPZ_MEDIA_TYPE,
            f"parameters-{context.estimator_id[:12]}.npz",
            npz_chunks(arrays),
            {"X-Parameters": ",".join(names)},
        )
    if posterior:
        return _mixture_result(context, output_format, maps)
    # The angles are in the npz and TIFF metadata (never a header: one array of them can
    # be longer than a client reads in a header line); an .npy holds those asked for.
    headers: dict[str, str] = {}
    if not white_frames and not coefficients:
        warning = physical_range_warning(maps)
        if warning:
            headers["X-BRDF-Warning"] = warning
    stem = f"brdf-{context.estimator_id[:12]}"
    if output_format == "npy":
        return _npy_result(f"{stem}.npy", maps, headers)
    if output_format == "npz":
        arrays = {"brdf": maps, "angles_deg": angles}
        return EncodedResult(NPZ_MEDIA_TYPE, f"{stem}.npz", npz_chunks(arrays), headers)
    if coefficients:
        arrays = {
            "v": maps,
            "W": context.W[selection],
            "b": context.b[selection],
            "H": context.H,
            "angles_deg": angles,
        }
        return EncodedResult(
            NPZ_MEDIA_TYPE,
            f"coefficients-{context.estimator_id[:12]}.npz",
            npz_chunks(arrays),
            headers,
        )
    pages = (maps[..., t] for t in range(angles.size))
    descriptions = [
        {"angle_deg": float(a), "index": t, "estimator_id": context.estimator_id}
        | ({"angles_deg": angles.tolist()} if t == 0 else {})
        for t, a in enumerate(angles)
    ]
    return _file_result(
        TIFF_MEDIA_TYPE, f"{stem}.tif", headers, encode.write_tiff_pages, pages, descriptions
    )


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
    """Render an image stack under new illuminations: ``s l_new^t (W v + b)`` per pixel.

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
    illuminations = []
    for index, spec in enumerate(targets):
        try:
            illuminations.append(illumination_from_spec(spec))
        except InvalidInputError as exc:
            raise type(exc)(f"target {index}: {exc}") from None
    h_new = system_matrix(illuminations, context.grid, context.sensitivity)  # (T, n)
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
    if context.mixture is not None:
        images = map_tiles(
            prepared.stack,
            prepared.normalisation,
            _mixture_relit(context.mixture, h_new),
            T,
            layout="first",
            out_gain=gain,
            tile_pixels=tile_pixels,
        )
    elif context.linear:
        # s l_new^t W (T, m): one dot product per target with the pixel vector itself
        A, c = relighting_operator(h_new, context.W, context.b)
        images = linear_map(
            prepared.stack,
            prepared.normalisation,
            A.T,
            c,
            layout="first",
            out_gain=gain,
            tile_pixels=tile_pixels,
        )
    else:
        images = map_tiles(
            prepared.stack,
            prepared.normalisation,
            _fit_relit(context, h_new),
            T,
            layout="first",
            out_gain=gain,
            tile_pixels=tile_pixels,
        )
    del prepared
    images = _maps_view(images, channel_axis, leading=True)
    stem = f"relit-{context.estimator_id[:12]}"
    headers = {"X-Targets": str(T)}
    if output_format == "npy":
        return _npy_result(f"{stem}.npy", images, headers)
    if output_format == "tiff":
        descriptions = [
            {"target": t, "illumination": dict(targets[t]), "estimator_id": context.estimator_id}
            for t in range(T)
        ]
        return _file_result(
            TIFF_MEDIA_TYPE,
            f"{stem}.tif",
            headers,
            encode.write_tiff_pages,
            list(images),
            descriptions,
        )

    def factor(t: int) -> float:
        if scale != "auto":
            return float(scale)
        reference = encode.highlight_reference(images[t])
        if reference is None:  # nothing lit: a perfect diffuser under the target
            reference = float(white_response(h_new)[t]) * (
                1.0 if gain is None else float(np.max(gain))
            )
        return 65535.0 / reference if reference > 0 else 1.0

    if T == 1:
        png = encode.encode_png16(images[0], factor(0))
        return EncodedResult(PNG_MEDIA_TYPE, f"{stem}.png", iter([png]), headers, len(png))
    members = (
        (f"target_{t + 1:02d}.png", encode.encode_png16(images[t], factor(t))) for t in range(T)
    )
    return _file_result(ZIP_MEDIA_TYPE, f"{stem}.zip", headers, encode.write_zip, members)


@dataclass(frozen=True)
class NormalisedStack:
    """The normalised pixel vectors of one upload.

    Attributes
    ----------
    v : (H, W, C, m) float32 ndarray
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
) -> NormalisedStack:
    """Check, decode and normalise an upload exactly as `estimate_images` does.

    A linear estimator's map is applied to every tile under the overflow rule of
    `estimate_images` (`service.images.pipeline.checked_product`): a stack that estimation
    refuses (422) is refused here too.

    Parameters
    ----------
    context : ImageContext
        The estimator and its rig.
    uploads : Uploads
        Images (m frames), optional dark (1 or m) and white (m) frames.
    white_reflectance, limits, max_output_values, tile_pixels
        As in `estimate_images` (the output is the m-channel stack).

    Returns
    -------
    NormalisedStack
    """

    # the stack is estimated later as estimate/images estimates it: refuse here what the
    # estimator's map would refuse there (results beyond the float32 range, 422)
    check, k = checked_product(context.W.T, context.b) if context.linear else (None, 0)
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
    v = map_tiles(prepared.stack, prepared.normalisation, copy, context.m, tile_pixels=tile_pixels)
    normalisation = prepared.normalisation
    return NormalisedStack(
        v=v,
        channel_axis=prepared.header.channel_axis,
        dark=normalisation.dark is not None,
        white=normalisation.white is not None,
        channel_gain=normalisation.channel_gain,
    )


_MIXTURE_FORMATS = ("class", "class_npy", "weights", "uncertainty")
"""Image outputs of wiener_mixture estimators only."""


def _mixture_function(
    mixture: MixtureEstimator, output_format: str, selection: np.ndarray
) -> TileFunction:
    """Tile function of a mixture estimator: the BRDF at the selected angles, or the
    argmax component, the posterior weights or the mean posterior error std."""

    def function(v: np.ndarray, out: np.ndarray) -> None:
        pixels = v.T  # (Q, m)
        if output_format in ("class", "class_npy"):
            weights = mixture.posterior(pixels, error_std=False, workers=1).weights
            out[0] = np.argmax(weights, axis=1)
        elif output_format == "weights":
            out[...] = mixture.posterior(pixels, error_std=False, workers=1).weights.T
        elif output_format == "uncertainty":
            std = mixture.posterior(pixels, weights=False, workers=1).error_std
            out[0] = std.mean(axis=1)
        else:
            out[...] = mixture.estimate(pixels, workers=1)[:, selection].T

    return function


def _mixture_relit(mixture: MixtureEstimator, h_new: np.ndarray) -> TileFunction:
    """Tile function of a mixture estimator: ``s l_new^t rho_hat`` per target."""
    h32 = np.asarray(h_new, dtype=np.float32)

    def function(v: np.ndarray, out: np.ndarray) -> None:
        np.matmul(h32, mixture.estimate(v.T, workers=1).T, out=out)

    return function


def _mixture_result(context: ImageContext, output_format: str, maps: np.ndarray) -> EncodedResult:
    """Encode the class, weights or uncertainty maps of a mixture estimator."""
    assert context.mixture is not None
    headers = {"X-Components": ",".join(context.mixture.labels)}
    stem = f"{output_format.removesuffix('_npy')}-{context.estimator_id[:12]}"
    if output_format == "weights":
        return _npy_result(f"{stem}.npy", maps, headers)
    image = maps[..., 0]
    if output_format == "uncertainty":
        return _npy_result(f"{stem}.npy", image, headers)
    classes = image.astype(np.uint8)
    if output_format == "class_npy":
        return _npy_result(f"{stem}.npy", classes, headers)
    if classes.ndim == 3 and classes.shape[-1] not in (1, 3):
        raise ImageRequestError(
            f"format=class writes 1 or 3 channels as PNG; these images have "
            f"{classes.shape[-1]}: ask for class_npy"
        )
    content = encode.encode_png8(classes[..., 0] if classes.ndim == 3 and classes.shape[-1] == 1
                                 else classes)  # fmt: skip
    return EncodedResult(PNG_MEDIA_TYPE, f"{stem}.png", iter([content]), headers, len(content))


#: A median |BRDF| beyond this is almost surely raw counts read as rig units: luminance
#: factors of real surfaces are about 0..1, specular peaks a few tens.
PHYSICAL_BRDF_LIMIT = 20.0
_WARNING_SAMPLE = 20_000


def physical_range_warning(rho: np.ndarray) -> str | None:
    """A warning when estimated BRDFs lie far outside a physical range, else None.

    Parameters
    ----------
    rho : (..., k) ndarray
        Estimated BRDF values (luminance factors); at most about 20,000 values along the
        leading axes are looked at.

    Returns
    -------
    str or None
        What is wrong and what to do (one line, ASCII: it may travel as a header).
    """
    flat = np.asarray(rho).reshape(-1)
    step = max(1, flat.size // _WARNING_SAMPLE)
    sample = np.abs(flat[::step].astype(np.float64))
    sample = sample[np.isfinite(sample)]
    median = float(np.median(sample)) if sample.size else 0.0
    if median <= PHYSICAL_BRDF_LIMIT:
        return None
    # short: it travels as a header too, and headers stay under 200 characters
    return (
        f"median BRDF {median:.3g} is far outside the physical range (0 to about 1): raw "
        "counts without white frames? Upload white and dark frames, or register the rig's "
        "camera sensitivity"
    )


def _fit_brdf(context: ImageContext, selection: np.ndarray) -> TileFunction:
    """Tile function of a model fit: the fitted BRDF at the selected angles."""

    def function(v: np.ndarray, out: np.ndarray) -> None:
        out[...] = context.model_fit.estimate(v.T).brdf[:, selection].T

    return function


def _fit_parameters(
    context: ImageContext, names: Sequence[str], families: Sequence[str] = ()
) -> TileFunction:
    """Tile function of a model fit: its parameters, (with model selection) the index of
    the chosen family in ``families`` (-1: no signal), RMS residual and convergence flag."""

    def function(v: np.ndarray, out: np.ndarray) -> None:
        result = context.model_fit.estimate(v.T)
        for j, name in enumerate(names):
            out[j] = result.parameters[name]
        if families:
            index = np.full(result.family.shape, -1.0)
            for position, family in enumerate(families):
                index[result.family == family] = position
            out[len(names)] = index
        out[-2] = result.residual
        out[-1] = result.converged

    return function


def _fit_relit(context: ImageContext, h_new: np.ndarray) -> TileFunction:
    """Tile function of a model fit: ``s l_new^t rho_fit`` per target."""

    def function(v: np.ndarray, out: np.ndarray) -> None:
        out[...] = relight_brdf(context.model_fit.estimate(v.T).brdf, h_new).T

    return function


def _npy_result(filename: str, array: np.ndarray, headers: dict[str, str]) -> EncodedResult:
    array = np.asarray(array, order="C")
    length = npy_length(array)
    return EncodedResult(NPY_MEDIA_TYPE, filename, npy_chunks(array), headers, length)


def _file_result(
    media_type: str,
    filename: str,
    headers: dict[str, str],
    writer: Callable[..., None],
    *args: Any,
) -> EncodedResult:
    """Encode into a temporary file now (for seeking writers); stream it, then it is gone."""
    file: IO[bytes] = tempfile.NamedTemporaryFile(prefix="brdf-images-")  # noqa: SIM115
    try:
        writer(file, *args)
        file.flush()
        length = file.tell()
        file.seek(0)
    except BaseException:
        file.close()
        raise
    return EncodedResult(media_type, filename, _stream_file(file), headers, length)


def _stream_file(file: IO[bytes]) -> Iterator[bytes]:
    with file:
        while chunk := file.read(_FILE_CHUNK):
            yield chunk
