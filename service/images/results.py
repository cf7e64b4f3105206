"""The answers of the image endpoints: maps, coefficients, parameters and relit images
encoded as ``.npy``, ``.npz``, TIFF, PNG or zip, streamed from memory or a temporary file.

- `ImageRequestError` (422): an option of an image request that cannot be honoured.
- `FORMAT_MAPS`, `MAP_GIVERS`: the estimator map each output format answers, and which
  estimators give it (for messages).
- `EncodedResult`: media type, file name, body chunks, headers, length.
- `npy_result`, `npz_result`, `file_result`: the three ways an answer is written.
- `map_result(...)`: the answer of estimate/images for an output format, from the maps
  of the estimator's `models.estimators.PixelMap`.
- `relit_result(...)`: the answer of relight for an output format.
- `physical_range_warning(rho)`, `PHYSICAL_BRDF_LIMIT`: BRDFs far outside a physical range.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from brdf_client.wire import (
    NPY_MEDIA_TYPE,
    NPZ_MEDIA_TYPE,
    PNG_MEDIA_TYPE,
    TIFF_MEDIA_TYPE,
    ZIP_MEDIA_TYPE,
)
from models.estimators import PixelMap
from service.arrays import npy_chunks, npy_length, npz_chunks
from service.errors import Unprocessable
from service.images import encode
from service.images.decode import ImageError

__all__ = [
    "FORMAT_MAPS",
    "MAP_GIVERS",
    "PHYSICAL_BRDF_LIMIT",
    "EncodedResult",
    "ImageRequestError",
    "file_result",
    "map_result",
    "npy_result",
    "npz_result",
    "physical_range_warning",
    "relit_result",
]

_FILE_CHUNK = 1 << 22
#: A median |BRDF| beyond this is almost surely raw counts read as rig units: luminance
#: factors of real surfaces are about 0..1, specular peaks a few tens.
PHYSICAL_BRDF_LIMIT = 20.0
_WARNING_SAMPLE = 20_000


#: The map of the estimator's `PixelMap` each image output format answers.
FORMAT_MAPS = {
    "npy": "brdf",
    "tiff": "brdf",
    "npz": "brdf",
    "coefficients": "coefficients",
    "parameters": "parameters",
    "class": "class",
    "class_npy": "class",
    "weights": "weights",
    "uncertainty": "uncertainty",
}
#: Which estimators give a map besides the BRDF (for the message of a 422).
MAP_GIVERS = {
    "coefficients": "a linear estimator (one dot product per pixel: inverse, "
    "pseudo_inverse, wiener, wiener_affine)",
    "parameters": "a model_fit estimator (fitted reflectance parameters)",
    "class": "a wiener_mixture estimator (posterior weights of its components)",
    "weights": "a wiener_mixture estimator (posterior weights of its components)",
    "uncertainty": "a wiener_mixture estimator (its posterior error)",
}


class ImageRequestError(ImageError, Unprocessable):
    """An option of an image request that cannot be honoured (422)."""


@dataclass
class EncodedResult:
    """An encoded answer.

    Attributes
    ----------
    media_type : str
        Its content type.
    filename : str
        A file name for Content-Disposition.
    chunks : iterator of bytes or memoryview
        The body (consumed once; temporary files are removed when it ends).
    headers : dict
        Extra response headers (e.g. ``X-Targets``).
    length : int or None
        The body's length in bytes, when known before streaming.
    """

    media_type: str
    filename: str
    chunks: Iterator[bytes | memoryview]
    headers: dict[str, str] = field(default_factory=dict)
    length: int | None = None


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


def map_result(
    output_format: str,
    maps: np.ndarray,
    pixel_map: PixelMap,
    *,
    estimator_id: str,
    angles_deg: np.ndarray,
    H: np.ndarray,
    white_frames: bool,
) -> EncodedResult:
    """The answer of estimate/images: the maps ``(H, W, [C,] k)`` in ``output_format``.

    Parameters
    ----------
    output_format : str
        A key of `brdf_client.wire.ESTIMATE_FORMATS`.
    maps : (H, W, [C,] k) float32 ndarray
        The outputs of ``pixel_map`` per pixel.
    pixel_map : PixelMap
        What they are (names and metadata).
    estimator_id, angles_deg, H
        The estimator's id, the selected grid angles and the rig's system matrix.
    white_frames : bool
        Whether the stack was flat-fielded (no physical-range warning then).
    """
    short = estimator_id[:12]
    if output_format == "parameters":
        return _parameters_result(maps, pixel_map, short)
    if output_format in ("class", "class_npy", "weights", "uncertainty"):
        return _component_result(output_format, maps, pixel_map, short)
    # The angles are in the npz and TIFF metadata (never a header: one array of them can
    # be longer than a client reads in a header line); an .npy holds those asked for.
    headers: dict[str, str] = {}
    coefficients = output_format == "coefficients"
    if not white_frames and not coefficients:
        warning = physical_range_warning(maps)
        if warning:
            headers["X-BRDF-Warning"] = warning
    stem = f"brdf-{short}"
    if output_format == "npy":
        return npy_result(f"{stem}.npy", maps, headers)
    if output_format == "npz":
        return npz_result(f"{stem}.npz", {"brdf": maps, "angles_deg": angles_deg}, headers)
    if coefficients:
        arrays = {"v": maps, **pixel_map.metadata, "H": H, "angles_deg": angles_deg}
        return npz_result(f"coefficients-{short}.npz", arrays, headers)
    pages = (maps[..., t] for t in range(angles_deg.size))
    descriptions = [
        {"angle_deg": float(a), "index": t, "estimator_id": estimator_id}
        | ({"angles_deg": angles_deg.tolist()} if t == 0 else {})
        for t, a in enumerate(angles_deg)
    ]
    return file_result(
        TIFF_MEDIA_TYPE, f"{stem}.tif", headers, encode.write_tiff_pages, pages, descriptions
    )


def _parameters_result(maps: np.ndarray, pixel_map: PixelMap, short: str) -> EncodedResult:
    """The npz of a fit's parameter maps, residual, converged flags and families."""
    names = tuple(pixel_map.metadata["parameters"])
    columns = pixel_map.names
    arrays = {name: maps[..., j] for j, name in enumerate(names)}
    arrays |= {"residual": maps[..., -2], "converged": maps[..., -1] > 0.5}
    arrays["family"] = np.array(pixel_map.metadata["family"])
    families = tuple(pixel_map.metadata.get("families", ()))
    if families:
        arrays["family_index"] = maps[..., columns.index("family_index")].astype(np.int8)
        arrays["families"] = np.array(families)
    return EncodedResult(
        NPZ_MEDIA_TYPE,
        f"parameters-{short}.npz",
        npz_chunks(arrays),
        {"X-Parameters": ",".join(names)},
    )


def _component_result(
    output_format: str, maps: np.ndarray, pixel_map: PixelMap, short: str
) -> EncodedResult:
    """Encode the class, weights or uncertainty maps of a mixture's components."""
    headers = {"X-Components": ",".join(pixel_map.metadata["labels"])}
    stem = f"{output_format.removesuffix('_npy')}-{short}"
    if output_format == "weights":
        return npy_result(f"{stem}.npy", maps, headers)
    image = maps[..., 0]
    if output_format == "uncertainty":
        return npy_result(f"{stem}.npy", image, headers)
    classes = image.astype(np.uint8)
    if output_format == "class_npy":
        return npy_result(f"{stem}.npy", classes, headers)
    if classes.ndim == 3 and classes.shape[-1] not in (1, 3):
        raise ImageRequestError(
            f"format=class writes 1 or 3 channels as PNG; these images have "
            f"{classes.shape[-1]}: ask for class_npy"
        )
    grey = classes.ndim == 3 and classes.shape[-1] == 1
    content = encode.encode_png8(classes[..., 0] if grey else classes)
    return EncodedResult(PNG_MEDIA_TYPE, f"{stem}.png", iter([content]), headers, len(content))


def relit_result(
    output_format: str,
    images: np.ndarray,
    targets: Sequence[Mapping[str, Any]],
    *,
    estimator_id: str,
    factor: Callable[[int], float],
) -> EncodedResult:
    """The answer of relight: images ``(T, H, W, [C])`` in ``output_format``.

    ``factor(t)`` is the PNG exposure of target t (65535 / its reference for auto).
    """
    T = images.shape[0]
    stem = f"relit-{estimator_id[:12]}"
    headers = {"X-Targets": str(T)}
    if output_format == "npy":
        return npy_result(f"{stem}.npy", images, headers)
    if output_format == "tiff":
        descriptions = [
            {"target": t, "illumination": dict(targets[t]), "estimator_id": estimator_id}
            for t in range(T)
        ]
        return file_result(
            TIFF_MEDIA_TYPE,
            f"{stem}.tif",
            headers,
            encode.write_tiff_pages,
            list(images),
            descriptions,
        )
    if T == 1:
        png = encode.encode_png16(images[0], factor(0))
        return EncodedResult(PNG_MEDIA_TYPE, f"{stem}.png", iter([png]), headers, len(png))
    members = (
        (f"target_{t + 1:02d}.png", encode.encode_png16(images[t], factor(t))) for t in range(T)
    )
    return file_result(ZIP_MEDIA_TYPE, f"{stem}.zip", headers, encode.write_zip, members)


def npy_result(filename: str, array: np.ndarray, headers: dict[str, str]) -> EncodedResult:
    """An ``.npy`` answer of one array (its length known before streaming)."""
    array = np.asarray(array, order="C")
    length = npy_length(array)
    return EncodedResult(NPY_MEDIA_TYPE, filename, npy_chunks(array), headers, length)


def npz_result(
    filename: str, arrays: Mapping[str, np.ndarray], headers: dict[str, str]
) -> EncodedResult:
    """An ``.npz`` answer of named arrays."""
    return EncodedResult(NPZ_MEDIA_TYPE, filename, npz_chunks(dict(arrays)), headers)


def file_result(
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
